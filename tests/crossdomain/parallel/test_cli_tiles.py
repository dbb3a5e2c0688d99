"""``crossdomain transfer --tile-size`` as a user runs it: the labels of the in-memory run, kill -9
resumes to the same file, a lost worker changes nothing, memory bounded by the tile."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.io import read_cloud, write_cloud, write_image
from crossdomain.io.cameras import Rig, RigView, write_rig

@pytest.fixture(scope="module")
def survey(tmp_path_factory, write_survey):
    # the LAZ keeps the normals (NormalX..Z) and colours
    return write_survey(tmp_path_factory.mktemp("tiles"), "cloud.laz", {"fast": 0, "slow": 0.4})


def _args(d, out, *extra, seg="fast"):
    return ["transfer", "--cloud", str(d / "cloud.laz"), "--rig", str(d / "rig.json"), "--images", str(d / "photos"),
            "--segmenter", f"python:{d / (seg + '.py')}:segment", "--classes", "background,red,blue",
            "--out", str(out), "--no-progress", "--no-report", *extra]


@pytest.fixture(scope="module")
def untiled(survey, tmp_path_factory):
    out = tmp_path_factory.mktemp("untiled") / "labelled.laz"
    assert main(_args(survey, out)) == 0
    return read_cloud(out)


@pytest.fixture(scope="module")
def tiled(survey, tmp_path_factory):
    out = tmp_path_factory.mktemp("tiled") / "labelled.laz"
    assert main(_args(survey, out, "--tile-size", "4")) == 0
    return out


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_tiled_output_has_the_untiled_labels_and_keeps_every_input_dimension(survey, untiled, tiled):
    got, src = read_cloud(tiled), read_cloud(survey / "cloud.laz")
    for name in ("labels", "confidence", "votes", "views", "classification"):
        assert np.array_equal(got.fields[name], untiled.fields[name]), name
    assert np.array_equal(got.xyz, src.xyz) and np.array_equal(got.fields["normals"], src.fields["normals"])
    assert np.array_equal(got.fields["colors"], src.fields["colors"])
    assert (got.fields["labels"] >= 1).sum() > 1000


def test_tiled_refine_writes_the_untiled_stages(survey, tmp_path):
    assert main(_args(survey, tmp_path / "untiled.laz", "--refine")) == 0
    assert main(_args(survey, tmp_path / "tiled.laz", "--refine", "--tile-size", "6", "--scheduler", "threads")) == 0
    a, b = read_cloud(tmp_path / "untiled.laz"), read_cloud(tmp_path / "tiled.laz")
    stages = ("labels", "labels_projected", "labels_outlier_removal", "labels_region_growing", "labels_filtered")
    for name in stages:
        assert np.array_equal(a.fields[name], b.fields[name]), name
    assert (a.fields["labels"] != a.fields["labels_projected"]).sum() > 100


@pytest.mark.parametrize("scheduler", [[], ["--scheduler", "local", "--workers", "2"]], ids=["sync", "local"])
def test_kill_9_mid_run_then_the_same_command_gives_the_same_file(survey, tiled, tmp_path, scheduler):
    # local: the next batch's views run while a batch merges, so the kill finds views done past the checkpoint
    out, ck = tmp_path / "labelled.laz", tmp_path / "ck"
    args = _args(survey, out, "--tile-size", "4", "--checkpoint", str(ck), "--batch-size", "2", *scheduler, seg="slow")
    code = "import sys; from crossdomain.cli.main import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, *args], env=os.environ.copy())
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            state = ck / "state.json"
            if state.is_file() and json.loads(state.read_text())["merged"] >= 4:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    merged = json.loads((ck / "state.json").read_text())["merged"]
    assert 4 <= merged < 12 and not out.exists()
    assert main(args) == 0
    assert _sha(out) == _sha(tiled)


def test_a_worker_killed_mid_run_changes_nothing(survey, tiled, tmp_path, run_killing_a_worker):
    out = tmp_path / "labelled.laz"
    rc, killed = run_killing_a_worker(lambda address: main(_args(
        survey, out, "--tile-size", "4", "--scheduler", address, "--batch-size", "12", seg="slow")))
    assert rc == 0
    assert killed and _sha(out) == _sha(tiled)


def test_wrong_arguments_are_one_line_and_exit_2(survey, tmp_path, capsys):
    write_cloud(read_cloud(survey / "cloud.laz"), tmp_path / "c.ply")
    cases = [
        (_args(survey, tmp_path / "o.laz", "--tile-size", "4")[:2] + [str(tmp_path / "c.ply")] +
         _args(survey, tmp_path / "o.laz", "--tile-size", "4")[3:], "--tile-size"),
        (_args(survey, tmp_path / "o.laz", "--tile-size", "0"), "--tile-size"),
        (_args(survey, tmp_path / "o.laz", "--halo", "2"), "--halo"),
        (_args(survey, tmp_path / "o.laz", "--tile-size", "4", "--halo", "2"), "--halo"),
        (_args(survey, tmp_path / "o.laz", "--tile-size", "4", "--visibility", "tracks"), "--visibility"),
        (_args(survey, tmp_path / "o.ply", "--tile-size", "4"), "--tile-size"),   # LAS/LAZ out only
        ([a if not a.startswith("python:") else f"sam:{tmp_path}" for a in _args(survey, tmp_path / "o.laz",
                                                                                  "--tile-size", "4")], "--tile-size"),
    ]
    for args, flag in cases:
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and flag in err, err


MEMORY_RUN = """
import json, resource, sys
import crossdomain.parallel.tiles as tiles
from crossdomain.cli.main import main
tiles.CHUNK_POINTS = 50_000
common = ["--segmenter", "python:{d}/bands.py:segment", "--classes", "a,b", "--no-progress", "--no-report",
          "--rig", "{d}/rig.json", "--images", "{d}/photos", "--tile-size", "{tile}"]
assert main(["transfer", "--cloud", "{d}/small.laz", "--out", "{d}/small_out.laz", *common]) == 0   # imports, kernels
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
assert main(["transfer", "--cloud", "{d}/big.laz", "--out", "{d}/big_out.laz", *common]) == 0
print(json.dumps({{"base_kib": base, "peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}}))
"""


def test_a_laz_larger_than_the_memory_limit_runs_within_it(tmp_path, peak_growth):
    """3M points (72 MB of coordinates, 200+ MB in memory as a PointCloud with its vote table): the
    tiled run may grow the process's peak RSS by at most a third of the coordinates alone."""
    from crossdomain.core import PinholeCamera
    from crossdomain.geometry.poses import look_at
    from crossdomain.synthetic.survey import write_survey

    n = 3_000_000
    write_survey(tmp_path / "big.laz", points=n, extent_m=(400.0, 200.0), chunk_points=500_000)
    write_survey(tmp_path / "small.laz", points=20_000, extent_m=(400.0, 200.0))
    cam = PinholeCamera(width=160, height=120, fx=150.0, fy=150.0, cx=79.5, cy=59.5)
    (tmp_path / "photos").mkdir()
    views = []
    for i, x in enumerate((100.0, 300.0)):
        write_image(tmp_path / "photos" / f"v{i}.png", np.zeros((120, 160, 3), np.uint8))
        views.append(RigView(f"v{i}.png", cam, look_at([x, -10.0, 60.0], [x, 60.0, 0.0])))
    write_rig(tmp_path / "rig.json", Rig(tuple(views)))
    (tmp_path / "bands.py").write_text("import numpy as np\ndef segment(image):\n"
                                       "    return np.broadcast_to((np.arange(image.shape[1]) // 40) % 2, "
                                       "image.shape[:2]).astype(np.int32)\n")
    grown = peak_growth(MEMORY_RUN.format(d=tmp_path, tile=20))
    limit = n * 24 / 3
    assert grown < limit, f"peak RSS grew by {grown / 2**20:.1f} MiB, limit {limit / 2**20:.1f} MiB"
    got = read_cloud(tmp_path / "big_out.laz")
    assert len(got) == n and (got.fields["views"] > 0).sum() > 10_000


def _write_copc(path, xyz):
    """``xyz`` as a COPC file written by copc-lib: every 8th point in the root node, the others
    in the depth-1 octant they fall in, so the file's order is not the input's."""
    copclib = pytest.importorskip("copclib")
    lo, hi = xyz.min(0), xyz.max(0)
    offset = np.floor(lo)
    cfg = copclib.CopcConfigWriter(6, copclib.Vector3(0.001, 0.001, 0.001), copclib.Vector3(*offset))
    cfg.las_header.min, cfg.las_header.max = copclib.Vector3(*lo), copclib.Vector3(*hi)
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2 + 0.01
    info = cfg.copc_info
    info.center_x, info.center_y, info.center_z = map(float, centre)
    info.halfsize, info.spacing = half, half / 64
    writer = copclib.FileWriter(str(path), cfg)
    octant = (xyz >= centre).astype(int)
    root = np.arange(len(xyz)) % 8 == 0
    nodes = {(0, 0, 0, 0): np.flatnonzero(root)}
    for key in {tuple(o) for o in octant[~root]}:
        nodes[(1, *key)] = np.flatnonzero(~root & (octant == key).all(1))
    for key, rows in nodes.items():
        points = copclib.Points(writer.copc_config.las_header)
        for x, y, z in xyz[rows]:
            p = points.CreatePoint()
            p.x, p.y, p.z = float(x), float(y), float(z)
            points.AddPoint(p)
        writer.AddNode(copclib.VoxelKey(*key), points)
    writer.Close()


def test_a_copc_input_tiles_like_any_laz_and_the_output_is_a_plain_laz(survey, tmp_path, capsys):
    import laspy
    from laspy.copc import CopcReader

    copc = tmp_path / "cloud.copc.laz"
    _write_copc(copc, read_cloud(survey / "cloud.laz").xyz)
    with CopcReader.open(str(copc)) as reader:   # a real COPC file: laspy's COPC reader opens it
        assert reader.header.point_count == len(reader.query()) > 10_000

    def args(out, *extra):
        a = _args(survey, out, *extra)
        a[a.index("--cloud") + 1] = str(copc)
        return a
    assert main(args(tmp_path / "untiled.laz")) == 0
    assert main(args(tmp_path / "tiled.laz", "--tile-size", "4")) == 0
    a, b, src = read_cloud(tmp_path / "untiled.laz"), read_cloud(tmp_path / "tiled.laz"), read_cloud(copc)
    for name in ("labels", "confidence", "votes", "views"):
        assert np.array_equal(a.fields[name], b.fields[name]), name
    assert np.array_equal(b.xyz, src.xyz)   # the COPC file's point order
    assert (b.fields["labels"] >= 1).sum() > 1000
    with laspy.open(str(tmp_path / "tiled.laz")) as f:
        assert not [v for v in f.header.vlrs if v.user_id == "copc"]   # no octree VLRs describing another layout
    with pytest.raises(Exception):
        CopcReader.open(str(tmp_path / "tiled.laz"))
    capsys.readouterr()
    assert main(args(tmp_path / "tiled.copc.laz", "--tile-size", "4")) == 2
    assert "--out" in capsys.readouterr().err and not (tmp_path / "tiled.copc.laz").exists()
