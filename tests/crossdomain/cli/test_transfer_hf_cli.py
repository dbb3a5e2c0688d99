"""``crossdomain transfer`` with hf: and sam: segmenters (tiny random models saved in the test)."""

import json
import sys

import numpy as np
import pytest

pytest.importorskip("transformers")

from crossdomain.cli.main import main  # noqa: E402
from crossdomain.io import read_cloud, write_cloud, write_image  # noqa: E402
from crossdomain.io.cameras import Rig, RigView, write_rig  # noqa: E402
from crossdomain.pipelines.bridge.demo import small_demo_config  # noqa: E402
from crossdomain.synthetic.bridge import BRIDGE_CLASSES, make_bridge_scene  # noqa: E402
from crossdomain.testing.hf_models import tiny_sam, tiny_segformer  # noqa: E402

CLASSES = ",".join(BRIDGE_CLASSES.names)


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    d = tmp_path_factory.mktemp("hf_survey")
    scene = make_bridge_scene(small_demo_config().scene)
    (d / "photos").mkdir()
    views = []
    for v in scene.views[:2]:
        write_image(d / "photos" / f"{v.name}.png", v.image)
        views.append(RigView(f"{v.name}.png", v.camera, v.cam_from_world))
    write_rig(d / "rig.json", Rig(tuple(views)))
    cloud = scene.cloud.copy()
    truth = cloud.fields["labels"]
    seeds = np.full(len(truth), -1, np.int32)
    pick = np.random.default_rng(0).choice(len(truth), len(truth) // 50, replace=False)
    seeds[pick] = truth[pick]
    cloud.set_field("seeds", seeds)
    write_cloud(cloud, d / "cloud.ply")
    tiny_segformer(d / "segformer", {0: "wall", 1: "building", 2: "tree"})
    tiny_sam(d / "sam")
    return d, scene


def _run(capsys, d, *args):
    code = main(["transfer", "--cloud", str(d / "cloud.ply"), "--rig", str(d / "rig.json"), "--images", str(d / "photos"),
                 *map(str, args), "--no-progress"])
    return code, capsys.readouterr()


def test_hf_model_classes_merge_into_the_users_by_a_remap_file(survey, capsys, tmp_path):
    d, _ = survey
    remap = tmp_path / "remap.yaml"
    remap.write_text("wall: abutment\nbuilding: deck\ntree: column\n")
    out = tmp_path / "hf.ply"
    code, io = _run(capsys, d, "--segmenter", f"hf:{d / 'segformer'}", "--classes", CLASSES, "--remap", remap, "--out", out)
    assert code == 0, io.err
    labels = read_cloud(out).fields["labels"]
    allowed = {-1} | {BRIDGE_CLASSES.index(n) for n in ("background", "abutment", "deck", "column")}
    assert set(np.unique(labels)) <= allowed and (labels > 0).any()
    code, io = _run(capsys, d, "--segmenter", f"hf:{d / 'segformer'}", "--out", tmp_path / "own.ply")
    assert code == 0, io.err                                               # the model's own four classes
    own = read_cloud(tmp_path / "own.ply").fields["labels"]
    lut = np.array([-1, 0, BRIDGE_CLASSES.index("abutment"), BRIDGE_CLASSES.index("deck"), BRIDGE_CLASSES.index("column")])
    np.testing.assert_array_equal(labels, lut[own + 1])                     # remapping commutes with voting here


def test_sam_is_prompted_by_the_seed_field(survey, capsys, tmp_path):
    d, _ = survey
    out = tmp_path / "sam.ply"
    args = ("--segmenter", f"sam:{d / 'sam'}", "--classes", CLASSES, "--seeds", "seeds", "--out", out)
    code, io = _run(capsys, d, *args)
    assert code == 0, io.err
    labels = read_cloud(out).fields["labels"]
    assert labels.min() >= -1 and labels.max() < len(BRIDGE_CLASSES) and (labels >= 0).any()
    code, io = _run(capsys, d, *args[:-1], tmp_path / "again.ply")
    assert code == 0
    np.testing.assert_array_equal(read_cloud(tmp_path / "again.ply").fields["labels"], labels)


@pytest.mark.parametrize("args, message", [
    (("--segmenter", "hf:{d}/nope"), "no such model folder"),
    (("--segmenter", "hf:{d}/photos"), "not a saved transformers model (no config.json)"),
    (("--segmenter", "hf:{d}/sam"), "holds a 'sam' model, which is used as sam:DIR"),
    (("--segmenter", "sam:{d}/segformer", "--classes", CLASSES, "--seeds", "seeds"), "holds a 'segformer' model"),
    (("--segmenter", "sam:{d}/sam", "--classes", CLASSES), "--seeds: sam: segmenters need a field"),
    (("--segmenter", "sam:{d}/sam", "--classes", CLASSES, "--seeds", "nope"), "has no field 'nope'"),
    (("--segmenter", "sam:{d}/sam", "--seeds", "seeds"), "SAM has no classes of its own"),
    (("--segmenter", "hf:{d}/segformer", "--classes", "background,a"), "has 4 classes"),
    (("--segmenter", "hf:{d}/segformer", "--seeds", "seeds"), "only for sam: segmenters"),
])
def test_bad_folders_and_options_are_one_line_exit_2(survey, capsys, tmp_path, args, message):
    d, _ = survey
    args = [a.format(d=d) for a in args]
    code, io = _run(capsys, d, *args, "--out", tmp_path / "x.ply")
    assert code == 2
    assert message in io.err and len(io.err.strip().splitlines()) == 1, io.err


def test_remap_file_errors(survey, capsys, tmp_path):
    d, _ = survey
    bad = tmp_path / "remap.json"
    bad.write_text(json.dumps({"wall": "nope"}))
    code, io = _run(capsys, d, "--segmenter", f"hf:{d / 'segformer'}", "--classes", CLASSES, "--remap", bad, "--out", tmp_path / "x.ply")
    assert code == 2 and "target class 'nope'" in io.err
    code, io = _run(capsys, d, "--segmenter", f"hf:{d / 'segformer'}", "--remap", bad, "--out", tmp_path / "x.ply")
    assert code == 2 and "--remap: give --classes" in io.err
    bad.write_text("[1, 2]")
    code, io = _run(capsys, d, "--segmenter", f"hf:{d / 'segformer'}", "--classes", CLASSES, "--remap", bad, "--out", tmp_path / "x.ply")
    assert code == 2 and "expected a mapping" in io.err


def test_missing_extra_is_one_line_exit_2(survey, capsys, tmp_path, monkeypatch):
    d, _ = survey
    monkeypatch.setitem(sys.modules, "transformers", None)
    code, io = _run(capsys, d, "--segmenter", f"hf:{d / 'segformer'}", "--out", tmp_path / "x.ply")
    assert code == 2 and "pip install 'crossdomain[hf]'" in io.err and len(io.err.strip().splitlines()) == 1
