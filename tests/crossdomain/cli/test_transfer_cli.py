"""``crossdomain transfer`` on files, as a user runs it: rig JSON or COLMAP folder, masks, refine."""

import json

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.io import read_cloud, write_cloud, write_image, write_mask
from crossdomain.io.cameras import Rig, RigView, write_rig
from crossdomain.metrics import validate_metrics
from crossdomain.pipelines.bridge.demo import small_demo_config
from crossdomain.synthetic.bridge import BRIDGE_CLASSES, make_bridge_scene

CLASSES = ",".join(BRIDGE_CLASSES.names)


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    d = tmp_path_factory.mktemp("survey")
    scene = make_bridge_scene(small_demo_config().scene)
    (d / "photos").mkdir()
    (d / "masks").mkdir()
    views = []
    for v in scene.views:
        write_image(d / "photos" / f"{v.name}.png", v.image)
        write_mask(d / "masks" / f"{v.name}.png", v.mask)
        views.append(RigView(f"{v.name}.png", v.camera, v.cam_from_world))
    write_rig(d / "rig.json", Rig(tuple(views)))
    write_cloud(scene.cloud, d / "cloud.ply")
    return d, scene


def _run(capsys, *args):
    code = main(["transfer", *map(str, args), "--no-progress"])
    return code, capsys.readouterr()


def test_transfer_with_masks_labels_what_the_photos_see(survey, capsys, tmp_path):
    d, scene = survey
    out = tmp_path / "labelled.las"
    code, io = _run(capsys, "--cloud", d / "cloud.ply", "--rig", d / "rig.json", "--images", d / "photos",
                    "--segmenter", f"masks:{d / 'masks'}", "--classes", CLASSES, "--out", out,
                    "--truth-field", "labels", "--votes", tmp_path / "votes.npz")
    assert code == 0, io.err
    labelled = read_cloud(out)  # labels from the int32 label dimension (exact, -1 kept)
    assert len(labelled) == len(scene.cloud)
    seen = labelled.fields["views"] > 0
    truth = scene.cloud.fields["labels"]
    lab = labelled.fields["labels"]
    assert 0.05 < seen.mean() < 0.9
    assert (lab[~seen] == -1).all()
    agree = (lab[seen & (lab > 0)] == truth[seen & (lab > 0)]).mean()
    assert agree > 0.95
    metrics = json.loads(out.with_suffix(".metrics.json").read_text())
    assert metrics["stages"]["projected"]["per_class"]["deck"]["precision"] > 0.9
    assert (tmp_path / "votes.npz").is_file()
    # resuming with the saved table: every view is already in it, the labels do not change
    code, io = _run(capsys, "--cloud", d / "cloud.ply", "--rig", d / "rig.json", "--images", d / "photos",
                    "--segmenter", f"masks:{d / 'masks'}", "--classes", CLASSES, "--out", tmp_path / "again.las",
                    "--votes", tmp_path / "votes.npz")
    assert code == 0 and "6 views (6 of them resumed from --votes)" in io.out, io.out
    np.testing.assert_array_equal(read_cloud(tmp_path / "again.las").fields["labels"], labelled.fields["labels"])


def test_transfer_reads_a_colmap_model_and_refines(survey, capsys, tmp_path):
    import pycolmap

    from crossdomain.geometry.convert import camera_to_colmap, rigid_to_colmap

    d, scene = survey
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(camera_to_colmap(scene.views[0].camera, camera_id=1))
    for i, v in enumerate(scene.views, start=1):
        image = pycolmap.Image(name=f"{v.name}.png", camera_id=1, image_id=i)
        rec.add_image_with_trivial_frame(image, rigid_to_colmap(v.cam_from_world))
    model = tmp_path / "sparse"
    model.mkdir()
    rec.write_binary(str(model))
    out = tmp_path / "refined.ply"
    code, io = _run(capsys, "--cloud", d / "cloud.ply", "--rig", model, "--images", d / "photos",
                    "--segmenter", f"masks:{d / 'masks'}", "--classes", CLASSES, "--out", out, "--refine",
                    "--truth-field", "labels")
    assert code == 0, io.err
    m = json.loads(out.with_suffix(".metrics.json").read_text())
    assert set(m["stages"]) >= {"projected", "region_growing", "filtered"} and "bridge" in m["config"]
    validate_metrics(m)
    for stage in m["stages"].values():  # the one definition of the means: every class but background
        ious = [stage["per_class"][n]["iou"] for n in m["mean_over"] if stage["per_class"][n]["iou"] is not None]
        assert m["mean_over"] == list(BRIDGE_CLASSES.names[1:]) and stage["miou"] == pytest.approx(np.mean(ious))
    m = m["stages"]
    assert m["region_growing"]["per_class"]["deck"]["recall"] > m["projected"]["per_class"]["deck"]["recall"] + 0.2
    # the default rules do not erase the thin railing (issue 13: IoU 0.459 -> 0.004 before)
    railing = [m[s]["per_class"]["railing"]["iou"] for s in ("region_growing", "filtered")]
    assert railing[1] >= 0.85 * railing[0] and railing[0] > 0.2, railing
    rail = [r for r in m["filtered"]["filter_removals"] if r["class"] == "railing" and r["feature"] == "surface_variation"]
    assert rail and rail[0]["removed"] == 0 and rail[0]["breaking"] > 0.5 * rail[0]["labelled"]
    for r in m["filtered"]["filter_removals"]:
        assert 0 <= r["right"] <= r["removed"] <= r["breaking"] <= r["labelled"]
    assert "surface_variation" in io.err and "railing kept" in io.err
    counts = [line for line in io.out.splitlines() if line.startswith("railing ")]
    assert len(counts) == 1 and len(counts[0].split()) == 5   # projected and three refinement stages


@pytest.mark.parametrize("change,message", [
    ({"--images": "nope"}, "--images"),
    ({"--rig": "missing.json"}, "missing.json"),
    ({"--segmenter": "segformer:b0"}, "unknown kind 'segformer'"),
    ({"--classes": "onlyone"}, "--classes"),
    ({"--out": "."}, "--out"),                          # a folder (a missing folder is made: test_transfer_inputs)
    ({"--truth-field": "nothing"}, "--truth-field"),
])
def test_bad_arguments_are_one_line_and_exit_2(survey, capsys, tmp_path, change, message):
    d, _ = survey
    args = {"--cloud": d / "cloud.ply", "--rig": d / "rig.json", "--images": d / "photos",
            "--segmenter": f"masks:{d / 'masks'}", "--classes": CLASSES, "--out": tmp_path / "x.las"}
    for k, v in change.items():
        args[k] = v if k in ("--segmenter", "--classes", "--truth-field") else tmp_path / v
    flat = [x for kv in args.items() for x in kv]
    code, io = _run(capsys, *flat)
    lines = io.err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message in lines[0], io.err
    assert not (tmp_path / "x.las").exists()


def test_refine_with_own_classes_drops_stray_points(survey, capsys, tmp_path):
    """The user's own class names (no bridge class among them) and isolated stray points metres
    away from every surface, in front of the photos: the paper's rules that name bridge classes
    are skipped with a warning, and the outlier check leaves the stray points unlabelled."""
    from scipy.spatial import cKDTree

    from crossdomain.core.pointcloud import PointCloud

    d, scene = survey
    # abutment, column -> wall; deck -> board; railing -> rail
    remap = np.array([0, 2, 1, 3, 2])
    cloud = scene.cloud
    rng = np.random.default_rng(5)
    view = scene.views[1]
    centre = view.cam_from_world.inverse().translation
    on_bridge = np.flatnonzero(cloud.fields["labels"] > 0)   # so that most photos paint a class there
    candidates = cloud.xyz[rng.choice(on_bridge, 3000, replace=False)]
    pulled = centre + (candidates - centre) * 0.55        # on the ray from the camera, well before the surface
    far = cKDTree(cloud.xyz).query(pulled)[0] > 1.5
    stray = []
    for p in pulled[far]:
        if all(np.linalg.norm(p - q) > 1.2 for q in stray):
            stray.append(p)
    stray = np.array(stray[:25])
    assert len(stray) >= 10
    truth = np.concatenate([remap[cloud.fields["labels"]], np.zeros(len(stray), np.int64)]).astype(np.int32)
    both = PointCloud(np.concatenate([cloud.xyz, stray]), {"truth": truth})
    write_cloud(both, tmp_path / "cloud.ply")
    (tmp_path / "masks").mkdir()
    for v in scene.views:
        write_mask(tmp_path / "masks" / f"{v.name}.png", remap[v.mask].astype(np.uint8))
    out = tmp_path / "own.las"
    base = ["--cloud", tmp_path / "cloud.ply", "--rig", d / "rig.json", "--images", d / "photos",
            "--segmenter", f"masks:{tmp_path / 'masks'}", "--classes", "background,board,wall,rail",
            "--out", out, "--truth-field", "truth"]
    code, io = _run(capsys, *base, "--no-refine")
    assert code == 0, io.err
    n = len(cloud)
    projected = read_cloud(out).fields["labels"][n:]
    assert (projected > 0).mean() > 0.5, "the stray points must be seen and labelled by the photos"
    code, io = _run(capsys, *base, "--refine")
    assert code == 0, io.err
    assert "rule 1 (verticality above its 0.75 quantile, abutment, railing) skipped" in io.err
    lab = read_cloud(out).fields["labels"]
    assert (lab[n:] <= 0).mean() >= 0.9
    m = json.loads(out.with_suffix(".metrics.json").read_text())["stages"]
    assert m["outlier_removal"]["outliers"] >= len(stray)
    assert m["filtered"]["class_counts"]["board"] == int((lab == 1).sum())
    assert {r["class"] for r in m["filtered"]["filter_removals"]} <= {"board", "wall", "rail"}
    assert "points per class after each stage" in io.out


def test_transfer_writes_a_report_with_each_photo_and_its_mask(survey, capsys, tmp_path):
    from crossdomain.report import report_data

    d, scene = survey
    out = tmp_path / "lab.ply"
    code, io = _run(capsys, "--cloud", d / "cloud.ply", "--rig", d / "rig.json", "--images", d / "photos",
                    "--segmenter", f"masks:{d / 'masks'}", "--classes", CLASSES, "--out", out,
                    "--truth-field", "labels")
    assert code == 0, io.err
    assert (tmp_path / "lab.report.html").is_file() and (tmp_path / "lab.run.json").is_file()
    data = report_data(tmp_path / "lab.run.json")
    assert [v["name"] for v in data["views"]] == [f"{v.name}.png" for v in scene.views]
    assert all(v["image"] and v["mask"] for v in data["views"])
    assert list(data["stages"]) == ["projected"] and data["classes"]["names"] == list(BRIDGE_CLASSES.names)
    code, io = _run(capsys, "--cloud", d / "cloud.ply", "--rig", d / "rig.json", "--images", d / "photos",
                    "--segmenter", f"masks:{d / 'masks'}", "--classes", CLASSES, "--out", tmp_path / "quiet.ply",
                    "--no-report")
    assert code == 0 and not (tmp_path / "quiet.report.html").exists() and not (tmp_path / "quiet_views").exists()
