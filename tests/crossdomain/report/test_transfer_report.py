"""The report of a ``crossdomain transfer`` run says what happened: settings (segmenter, classes,
visibility mode), each view's line, inputs once and relative to the run folder, no empty
sections; the viewer takes up from the cameras and frames the cloud, not its stray points."""

import json
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from crossdomain.cli.main import main
from crossdomain.core.rigid import Rigid3
from crossdomain.io import write_image
from crossdomain.synthetic.occlusion import sfm_spheres_scene, write_colmap_model

from .test_browser import _open, browser  # noqa: F401  (the module fixture)


def _colmap_frame(scene, strays=6):
    """The scene in a COLMAP-like world (up = -y, as a model whose frame is its first camera's),
    with a few stray points 60 m out along the first camera's axis (SfM's far mismatches)."""
    rot = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])          # z up -> -y up
    new_from_old = Rigid3(rot, np.zeros(3))
    poses = [p @ new_from_old.inverse() for p in scene.poses]
    points = scene.points @ rot.T
    world_from_cam0 = poses[0].inverse()
    offsets = np.random.default_rng(0).normal(0, 3, (strays, 3)) * [1, 1, 0] + [0, 0, 60]
    stray = offsets @ np.asarray(world_from_cam0.rotation).T + world_from_cam0.translation
    visible = np.hstack([scene.visible, np.zeros((len(poses), strays), bool)])
    visible[0, -strays:] = True
    return replace(scene, points=np.vstack([points, stray]), poses=poses, visible=visible,
                   truth=np.concatenate([scene.truth, np.zeros(strays, scene.truth.dtype)]), normals=None)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("transfer_report")
    write_colmap_model(_colmap_frame(sfm_spheres_scene(400, views=4)), d / "sparse" / "0")
    (d / "images").mkdir()
    (d / "masks").mkdir()
    for k in range(4):
        write_image(d / "images" / f"view{k:03d}.png", np.full((600, 800, 3), 120, np.uint8))
        mask = np.zeros((600, 800), np.uint8)
        mask[:, 400:] = 255
        Image.fromarray(mask).save(d / "masks" / f"view{k:03d}.png")
    out = d / "out" / "labelled.ply"
    assert main(["transfer", "--cloud", str(d / "sparse" / "0"), "--rig", str(d / "sparse" / "0"), "--images",
                 str(d / "images"), "--segmenter", f"masks:{d / 'masks'}", "--classes", "background,sphere",
                 "--out", str(out), "--no-progress"]) == 0
    return out


def test_run_json_records_the_settings_each_view_and_inputs_once_relative(run):
    doc = json.loads(run.with_name("labelled.run.json").read_text())
    s = doc["settings"]
    assert s["visibility"] == "tracks (auto)" and s["segmenter"].startswith("masks:")
    assert s["classes"] == ["background", "sphere"] and "splat radius px" not in s    # no z-buffer in tracks mode
    assert [(i["path"], i["role"]) for i in doc["inputs"]] == [("../sparse/0", "cloud and rig"), ("../images", "photos")]
    assert all(v["report"].startswith(f"{v['name']}: ") and "observed in this photo" in v["report"] for v in doc["views"])
    assert np.dot(doc["up"], [0, -1, 0]) > 0.95                   # the cameras' up, not z


def test_the_page_shows_what_happened_and_frames_the_cloud_upright(browser, run, tmp_path):  # noqa: F811
    page = _open(browser, run.with_name("labelled.report.html"))
    try:
        assert page.errors == []
        settings = page.inner_text("#settings-table")
        for text in ("masks:", "tracks (auto)", "background, sphere", "min agreement"):
            assert text in settings
        assert page.locator("#inputs-table tr").count() == 3           # header, sparse/0 once, the photos
        assert "relative to the run folder" in page.inner_text("#inputs-table")
        assert page.locator("#views-table tr").count() == 5 and "observed in this photo" in page.inner_text("#views-table")
        assert page.is_hidden("#confusion-section") and page.is_hidden("#config-section")
        up = page.evaluate("window.crossdomainReport.screenUp()")
        assert up["dy"] < -20 and abs(up["dx"]) < 0.3 * abs(up["dy"])   # the scene's up points up on screen
        shot = tmp_path / "canvas.png"
        page.locator("#canvas").screenshot(path=str(shot))
        img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
        ink = np.argwhere((img < 235).any(axis=2))                       # points and frusta on white
        height, width = img.shape[:2]
        span = (ink.max(axis=0) - ink.min(axis=0)) / [height, width]
        assert span.max() > 0.35, span                                   # framed: not a small blob
    finally:
        page.close()
