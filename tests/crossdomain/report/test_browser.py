"""The demo's report in a real browser: headless Chromium driven by Playwright, from file://."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from crossdomain.report import build_report

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# software WebGL (no GPU), and none of Chromium's background connections (no network here)
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
        "--disable-quic"]


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is not installed (pip install '.[test]')")
    if not Path(CHROMIUM).is_file():
        pytest.skip("no Chromium executable (apt-get install chromium); .ci/run installs it")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _open(browser, html):
    pg = browser.new_page(viewport={"width": 1280, "height": 900})
    errors: list[str] = []
    pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(html.resolve().as_uri())
    pg.wait_for_function("window.crossdomainReport && window.crossdomainReport.ready", timeout=120_000)
    pg.errors = errors
    return pg


@pytest.fixture(scope="module")
def page(browser, demo_run):
    pg = _open(browser, build_report(demo_run))
    yield pg
    pg.close()


def test_the_report_loads_from_file_without_errors_and_lists_the_classes(page):
    assert page.errors == []
    legend = page.inner_text("#legend")
    for name in ("background", "abutment", "deck", "railing", "column", "unlabelled"):
        assert name in legend
    assert page.evaluate("window.crossdomainReport.colorModes") == ["labels", "truth", "error", "confidence", "views",
                                                                   "colors"]
    assert page.locator("#scores-table tr").count() == 6   # header + five stages


def test_the_3d_canvas_shows_the_class_colours(page, tmp_path):
    from crossdomain.io.images import read_image
    from crossdomain.synthetic.bridge import BRIDGE_CLASSES

    page.evaluate("window.crossdomainReport.setColorMode('labels')")
    shot = tmp_path / "canvas.png"
    page.locator("#canvas").screenshot(path=str(shot))
    img = read_image(shot).astype(np.int16)
    present = [name for name, colour in zip(BRIDGE_CLASSES.names, BRIDGE_CLASSES.colors)
               if (np.abs(img - np.asarray(colour, np.int16)).max(axis=2) <= 3).sum() >= 20]
    assert len(present) >= 3, present


def test_clicking_a_frustum_shows_its_photo_and_mask(page):
    assert page.is_hidden("#photo-panel")
    names = page.evaluate("window.crossdomainReport.views")
    clicked = None
    for i in range(len(names)):
        pos = page.evaluate(f"window.crossdomainReport.viewScreenPosition({i})")
        if not pos["visible"]:
            continue
        page.mouse.click(pos["x"], pos["y"])
        if page.evaluate("window.crossdomainReport.selected") == i:
            clicked = i
            break
    assert clicked is not None
    assert page.is_visible("#photo-panel")
    assert names[clicked] in page.inner_text("#photo-title")
    for img in ("#photo-image", "#photo-mask"):
        assert page.get_attribute(img, "src").startswith("data:image/")
        assert page.evaluate(f"document.querySelector('{img}').naturalWidth") > 0


def test_a_cloud_of_several_hundred_thousand_points_loads(browser, tmp_path):
    """Per-point arrays are reduced without spreading them into arguments (which overflows the stack)."""
    from crossdomain.core.classmap import ClassMap
    from crossdomain.core.pointcloud import PointCloud
    from crossdomain.io import write_cloud
    from crossdomain.io.runs import write_run_manifest

    rng = np.random.default_rng(0)
    n = 300_000
    cloud = PointCloud(rng.uniform(0, 10, (n, 3)), {"labels": rng.integers(-1, 2, n).astype(np.int32),
                                                    "views": rng.integers(0, 9, n).astype(np.int32),
                                                    "instance": rng.integers(-1, 5, n).astype(np.int32)})
    write_cloud(cloud, tmp_path / "c.ply")
    write_run_manifest(tmp_path / "run.json", command="transfer", class_map=ClassMap(("background", "a")),
                       cloud=tmp_path / "c.ply")
    pg = _open(browser, build_report(tmp_path))
    pg.evaluate("window.crossdomainReport.setColorMode('views')")
    assert pg.errors == [] and "1 … 8" in pg.inner_text("#legend")
    # by instance: one colour per id (five ids), the legend says how many
    pg.evaluate("window.crossdomainReport.setColorMode('instance')")
    assert "5 instances" in pg.inner_text("#legend")
    shot = tmp_path / "instances.png"
    pg.locator("#canvas").screenshot(path=str(shot))
    from crossdomain.io.images import read_image
    colours, counts = np.unique(read_image(shot).reshape(-1, 3), axis=0, return_counts=True)
    vivid = [tuple(c) for c, k in zip(colours, counts) if k >= 200 and int(c.max()) - int(c.min()) > 60]
    assert len(vivid) >= 5, vivid
    pg.close()
