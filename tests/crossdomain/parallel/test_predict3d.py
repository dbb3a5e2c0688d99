"""The 3D network over tiles with a halo: the whole cloud's labels, in the memory of one tile."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from crossdomain.cli.main import main  # noqa: E402
from crossdomain.core.classmap import ClassMap  # noqa: E402
from crossdomain.core.pointcloud import PointCloud  # noqa: E402
from crossdomain.io import read_cloud, write_cloud  # noqa: E402
from crossdomain.learn3d.config import BlockConfig, NetConfig  # noqa: E402
from crossdomain.learn3d.net import DGPointNet  # noqa: E402
from crossdomain.learn3d.predict import predict_labels  # noqa: E402
from crossdomain.learn3d.weights import ModelInfo, save_weights  # noqa: E402
from crossdomain.parallel.predict3d import predict_tiles  # noqa: E402
from crossdomain.parallel.tiled import result_chunks  # noqa: E402
from crossdomain.parallel.tiles import tile_points  # noqa: E402


def mixed_cloud(seed: int = 0) -> np.ndarray:
    """Irregular sampling at UTM coordinates: a sparse uniform field, a dense patch and a wall
    of scan lines, in scrambled order."""
    rng = np.random.default_rng(seed)
    field = np.c_[rng.uniform(0, 30, (800, 2)), rng.normal(0, 0.05, 800)]
    patch = np.c_[rng.normal([8, 20], 1.5, (700, 2)), rng.uniform(0, 2, 700)]
    t = rng.uniform(0, 25, 500)
    wall = np.c_[t, np.full(500, 12.0) + rng.normal(0, 0.01, 500), np.repeat(np.linspace(0.2, 4, 10), 50)]
    xyz = np.concatenate([field, patch, wall]) + [455_000.0, 5_400_000.0, 250.0]
    return xyz[rng.permutation(len(xyz))]


def tiny_net(num_classes: int = 3) -> DGPointNet:
    """An untrained network whose outputs vary from point to point (an untrained one's logits
    are its classifier's bias give or take 1e-3: the classifier is scaled up, its bias zeroed)."""
    torch.manual_seed(0)
    net = DGPointNet(NetConfig(num_classes=num_classes, k=6).scaled(0.125)).eval()
    with torch.no_grad():
        net.classifier.weight.mul_(1000.0)
        net.classifier.bias.zero_()
    return net


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: two on a loaded 2-core machine run several times slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_tiles_with_a_halo_give_the_whole_clouds_labels(tmp_path):
    xyz = mixed_cloud()
    net, blocks = tiny_net(), BlockConfig(block_size_m=4.0, num_points=96)
    whole = predict_labels(xyz, net, blocks=blocks, batch_size=16)
    ts = tile_points(xyz, tmp_path / "tiles", tile_size_m=6.5, chunk_points=700)   # tiles not on the block grid
    assert len(ts.tiles) == 25
    predict_tiles(ts, net, blocks=blocks, work=tmp_path, batch_size=16)
    tiled = np.concatenate(list(result_chunks(ts, tmp_path, "pred3d")))
    assert np.bincount(whole.labels).min() > 200   # the comparison is not between constant outputs
    assert np.array_equal(tiled["labels"], whole.labels)
    assert np.allclose(tiled["score"], whole.score, atol=1e-5)


def labelled_las(path, seed=0):
    xyz = mixed_cloud(seed)
    rng = np.random.default_rng(seed)
    labels = rng.integers(-1, 3, len(xyz)).astype(np.int32)
    truth = (xyz[:, 2] - 250.0 > 0.5).astype(np.int32) + (xyz[:, 1] - 5_400_000.0 > 15).astype(np.int32)
    write_cloud(PointCloud(xyz, {"labels": labels, "truth": truth}), path)
    return xyz, labels, truth


def model_file(path) -> ModelInfo:
    net = tiny_net()
    info = ModelInfo(net.config, BlockConfig(4.0, 96), ClassMap(("ground", "wall", "tree")), {})
    save_weights(path, net, info)
    return info


def test_predict3d_streamed_equals_in_memory(tmp_path, capsys):
    xyz, labels, _ = labelled_las(tmp_path / "in.las")
    model_file(tmp_path / "m.pt")
    base = ["predict3d", str(tmp_path / "in.las"), "--model", str(tmp_path / "m.pt"), "--no-progress",
            "--batch-size", "16", "--truth-field", "truth"]
    assert main(base + ["--out", str(tmp_path / "whole.ply")]) == 0
    whole_out = capsys.readouterr().out
    assert main(base + ["--out", str(tmp_path / "tiled.laz"), "--tile-size", "7"]) == 0
    tiled_out = capsys.readouterr().out
    assert "in 25 tiles of 7 m" in tiled_out
    whole, tiled = read_cloud(tmp_path / "whole.ply"), read_cloud(tmp_path / "tiled.laz")
    assert np.allclose(tiled.xyz, xyz, atol=1e-3) and len(tiled) == len(xyz)   # input order, LAS scale
    assert np.array_equal(tiled.fields["labels"], whole.fields["labels"])
    assert np.allclose(tiled.fields["score"], whole.fields["score"], atol=1e-5)
    assert np.array_equal(tiled.fields["labels_input"], labels)
    assert np.array_equal(tiled.fields["truth"], whole.fields["truth"])
    # the summary and the truth scores are the in-memory run's (mean score to 3 decimals)
    assert whole_out.splitlines()[-1] == tiled_out.splitlines()[-1] and "against truth: OA" in tiled_out
    assert whole_out.splitlines()[0].split("(")[1] == tiled_out.splitlines()[0].split("(")[1]


def test_predict3d_streams_a_large_las_without_being_asked(tmp_path, capsys, monkeypatch):
    import crossdomain.parallel.predict3d as streamed

    labelled_las(tmp_path / "in.las")
    model_file(tmp_path / "m.pt")
    args = ["predict3d", str(tmp_path / "in.las"), "--model", str(tmp_path / "m.pt"), "--no-progress",
            "--batch-size", "16"]
    monkeypatch.setattr(streamed, "AUTO_STREAM_POINTS", 1999)   # the file holds 2,000
    monkeypatch.setattr(streamed, "TILE_POINTS", 500)           # ~ 15 m tiles at its density
    assert main(args + ["--out", str(tmp_path / "auto.las")]) == 0
    assert "in 4 tiles of 16 m" in capsys.readouterr().out      # at least four 4 m blocks
    assert main(args + ["--out", str(tmp_path / "auto.ply")]) == 0   # PLY out: read whole
    out = capsys.readouterr().out
    assert "tiles" not in out
    assert np.array_equal(read_cloud(tmp_path / "auto.las").fields["labels"],
                          read_cloud(tmp_path / "auto.ply").fields["labels"])


def test_predict3d_tile_size_bad_values(tmp_path, capsys):
    labelled_las(tmp_path / "in.las")
    write_cloud(PointCloud(mixed_cloud()), tmp_path / "in.ply")
    model_file(tmp_path / "m.pt")
    m = ["--model", str(tmp_path / "m.pt"), "--no-progress"]
    cases = [
        (["predict3d", str(tmp_path / "in.las"), *m, "--out", str(tmp_path / "o.las"), "--tile-size", "0"], "--tile-size"),
        (["predict3d", str(tmp_path / "in.las"), *m, "--out", str(tmp_path / "o.las"), "--tile-size", "nan"], "--tile-size"),
        (["predict3d", str(tmp_path / "in.las"), *m, "--out", str(tmp_path / "o.ply"), "--tile-size", "5"], "--tile-size"),
        (["predict3d", str(tmp_path / "in.ply"), *m, "--out", str(tmp_path / "o.las"), "--tile-size", "5"], "--tile-size"),
        (["predict3d", str(tmp_path / "in.las"), *m, "--out", str(tmp_path / "o.las"), "--tile-size", "5",
          "--truth-field", "nope"], "--truth-field"),
        (["predict3d", str(tmp_path / "no.las"), *m, "--out", str(tmp_path / "o.las"), "--tile-size", "5"], "no.las"),
    ]
    for args, what in cases:
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and what in err, err
    assert not (tmp_path / "o.las").exists() and not (tmp_path / "o.ply").exists()


MEMORY_RUN = """
import json, resource, torch
import crossdomain.parallel.tiles as tiles
from crossdomain.core.classmap import ClassMap
from crossdomain.learn3d.config import BlockConfig, NetConfig
from crossdomain.learn3d.weights import ModelInfo
from crossdomain.parallel.predict3d import predict_las

class Linear(torch.nn.Module):   # a stand-in network: the streaming is under test, not the network's cost
    def __init__(self):
        super().__init__()
        self.config = NetConfig(num_classes=2)
        self.w = torch.nn.Linear(4, 2)

    def forward(self, x):
        return self.w(x - x.mean(dim=1, keepdim=True))

torch.manual_seed(0)
net, info = Linear(), ModelInfo(NetConfig(num_classes=2), BlockConfig(10.0, 512), ClassMap(("a", "b")), {{}})
tiles.CHUNK_POINTS = 50_000
for name in ("small", "big"):   # the small run: imports and the forward passes' buffers
    if name == "big":
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    predict_las("{d}/" + name + ".laz", "{d}/" + name + "_out.laz", net, info, tile_size_m=40.0, work="{d}/" + name,
                batch_size=64)
print(json.dumps({{"base_kib": base, "peak_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}}))
"""


def test_predict3d_on_a_laz_larger_than_the_memory_limit_runs_within_it(tmp_path):
    """1.5M points (36 MB of coordinates; a PointCloud with its fields and the in-memory
    inference's per-point arrays take ~100 MB): the streamed run may grow the process's peak RSS
    by at most a third of the coordinates alone."""
    from crossdomain.synthetic.survey import write_survey

    n = 1_500_000
    write_survey(tmp_path / "big.laz", points=n, extent_m=(400.0, 300.0), chunk_points=500_000)
    write_survey(tmp_path / "small.laz", points=40_000, extent_m=(100.0, 40.0))   # the same density
    script = textwrap.dedent(MEMORY_RUN.format(d=tmp_path))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=os.environ | {"OMP_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    rss = json.loads(done.stdout.strip().splitlines()[-1])
    grown = (rss["peak_kib"] - rss["base_kib"]) * 1024
    limit = n * 24 / 3
    print(f"grown {grown / 2**20:.1f} MiB limit {limit / 2**20:.1f} MiB")
    assert grown < limit, f"peak RSS grew by {grown / 2**20:.1f} MiB, limit {limit / 2**20:.1f} MiB"
    got = read_cloud(tmp_path / "big_out.laz")
    assert len(got) == n and ((got.fields["score"] >= 0.5) & (got.fields["score"] <= 1)).all()
    assert 0.05 < np.mean(got.fields["labels"] == 1) < 0.95
