import base64
import json

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.io import read_cloud, write_cloud
from crossdomain.io.runs import find_run_manifest, read_run_manifest, view_entry, write_run_manifest
from crossdomain.report import build_report, report_data
from crossdomain.report.data import stage_metrics


def _decode(attr):
    return np.frombuffer(base64.b64decode(attr["data"]), dtype=attr["dtype"])


def _tiny_run(tmp_path, n=50):
    rng = np.random.default_rng(1)
    xyz = rng.uniform(0, 2, (n, 3)) + [500_000.0, 5_400_000.0, 100.0]   # survey coordinates
    labels = rng.integers(-1, 3, n).astype(np.int32)
    cloud = PointCloud(xyz, {"labels": labels, "confidence": rng.uniform(0, 1, n).astype(np.float32),
                             "views": rng.integers(0, 4, n).astype(np.int32)})
    cm = ClassMap(("background", "wall", "board"))
    write_cloud(cloud, tmp_path / "labelled.ply")
    write_run_manifest(tmp_path / "run.json", command="transfer", class_map=cm, cloud=tmp_path / "labelled.ply",
                       inputs=[{"path": "scan.las", "points": n}], timings_s={"voting": 0.25})
    return cloud, cm


def test_the_page_embeds_the_written_cloud_with_its_class_names_and_counts(demo_run):
    data = report_data(demo_run)
    cloud = read_cloud(demo_run / "labelled.ply")
    manifest = read_run_manifest(demo_run)
    assert data["classes"]["names"] == manifest["class_map"]["names"] == ["background", "abutment", "deck", "railing",
                                                                          "column"]
    pts = data["points"]
    assert pts["total"] == pts["shown"] == len(cloud)
    labels = _decode(pts["attributes"]["labels"])
    np.testing.assert_array_equal(labels, cloud.fields["labels"])
    C = len(data["classes"]["names"])
    counts = [int((cloud.fields["labels"] == c).sum()) for c in range(C)] + [int((cloud.fields["labels"] < 0).sum())]
    assert data["counts"]["final"] == counts
    # per-stage counts come from the stage fields of the cloud, and the stages' scores from metrics.json
    assert set(data["counts"]) >= {"gt_masks_projected", "predicted_projected", "region_growing", "filtered", "truth"}
    assert list(data["stages"]) == ["gt_masks_projected", "predicted_projected", "outlier_removal", "region_growing",
                                    "filtered"]
    # positions are relative to the centre and come back to the cloud's coordinates
    xyz = np.frombuffer(base64.b64decode(pts["positions"]), "<f4").reshape(-1, 3) + np.array(pts["centre"])
    np.testing.assert_allclose(xyz, cloud.xyz, atol=1e-5)
    # every photo is there with its frustum parameters, photo and mask
    assert len(data["views"]) == 6
    for v in data["views"]:
        assert v["image"].startswith("data:image/jpeg;base64,") and v["mask"].startswith("data:image/png;base64,")
        assert np.allclose(np.asarray(v["rotation"]) @ np.asarray(v["rotation"]).T, np.eye(3), atol=1e-9)
    titles = {p["file"]: p["title"] for p in data["pictures"]}
    assert set(titles) == {"confusion.png", "feature_histograms.png", "render_aerial.png", "render_side.png",
                           "truth_aerial.png", "photos.png"}
    assert set(data["timings_s"]) >= {"scene", "refinement"} and all(t >= 0 for t in data["timings_s"].values())
    assert "scene" in data["config"]


def test_survey_coordinates_keep_their_precision_and_the_sample_is_stated(tmp_path):
    cloud, cm = _tiny_run(tmp_path)
    data = report_data(tmp_path, max_points=20)
    pts = data["points"]
    assert pts["shown"] == 20 and pts["total"] == 50
    assert pts["sampling"] == "a uniform random sample of 20 of 50 points (seed 0)"
    xyz = np.frombuffer(base64.b64decode(pts["positions"]), "<f4").reshape(-1, 3) + np.array(pts["centre"])
    labels = _decode(pts["attributes"]["labels"])
    # each sampled point is a point of the cloud, with its own label, within float32 of a 2 m extent
    d = np.linalg.norm(xyz[:, None] - cloud.xyz[None], axis=2)
    nearest = d.argmin(axis=1)
    assert d.min(axis=1).max() < 1e-5 and len(set(nearest)) == 20
    np.testing.assert_array_equal(labels, cloud.fields["labels"][nearest])
    conf = _decode(pts["attributes"]["confidence"])
    np.testing.assert_array_equal(conf, np.rint(cloud.fields["confidence"][nearest] * 255).astype(np.uint8))


def test_stage_metrics_reads_both_layouts():
    scores = {"miou": 0.5, "per_class": {}, "oa": 0.9}
    assert stage_metrics({"stages": {"a": scores}, "classes": []}) == {"a": scores}
    assert stage_metrics({"projected": scores, "config": {"transfer": {}}}) == {"projected": scores}
    assert stage_metrics([1, 2]) == {}


def test_manifest_paths_are_relative_so_a_run_folder_can_move(tmp_path):
    class V:
        name = "cam0/000001.png"
        from crossdomain.core.camera import PinholeCamera
        from crossdomain.core.rigid import Rigid3
        camera = PinholeCamera(width=4, height=3, fx=2.0, fy=2.0, cx=1.5, cy=1.0)
        cam_from_world = Rigid3.identity()

    (tmp_path / "views").mkdir()
    p = write_run_manifest(tmp_path / "a.run.json", command="transfer", class_map=ClassMap(("background",)),
                           cloud=tmp_path / "a.las", views=[view_entry(V, image=tmp_path / "views" / "x.jpg")],
                           pictures=[(tmp_path / "c.png", "Confusion")])
    m = read_run_manifest(p)
    assert m["cloud"] == "a.las" and m["views"][0]["image"] == "views/x.jpg"
    assert m["pictures"] == [{"file": "c.png", "title": "Confusion"}]
    assert m["views"][0]["camera"]["fx"] == 2.0 and m["up"] == [0.0, 0.0, 1.0]
    assert find_run_manifest(tmp_path) == p


def test_manifest_errors_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run manifest"):
        find_run_manifest(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(FileFormatError, match="not a run manifest"):
        read_run_manifest(tmp_path)
    (tmp_path / "b.run.json").write_text("{")
    with pytest.raises(ValidationError, match="holds 2 run manifests"):
        find_run_manifest(tmp_path)
    with pytest.raises(FileFormatError, match="invalid JSON"):
        read_run_manifest(tmp_path / "b.run.json")


def test_report_command_writes_one_self_contained_page(tmp_path, capsys):
    _tiny_run(tmp_path)
    assert main(["report", str(tmp_path)]) == 0
    html = (tmp_path / "report.html").read_text()
    # nothing fetched at view time: no external script, style or image
    assert "src=\"http" not in html and "href=\"http" not in html and "<script src" not in html
    assert "window.THREE" in html and 'id="crossdomain-data"' in html
    payload = html.split('<script id="crossdomain-data" type="application/json">')[1].split("</script>")[0]
    data = json.loads(payload)
    assert data["classes"]["names"] == ["background", "wall", "board"] and data["timings_s"] == {"voting": 0.25}
    assert "report.html" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["report", "{tmp}/nope"], "no such file or folder"),
    (["report", "{tmp}"], "no run manifest"),
    (["report", "{tmp}", "--max-points", "0"], "--max-points"),
])
def test_report_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    code = main([a.format(tmp=tmp_path) for a in args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1


def test_demo_writes_its_report(demo_run):
    path = build_report(demo_run)
    assert path == demo_run / "report.html" and path.stat().st_size < 30e6
