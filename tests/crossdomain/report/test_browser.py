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
def page(demo_run):
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is not installed (pip install '.[test]')")
    if not Path(CHROMIUM).is_file():
        pytest.skip("no Chromium executable (apt-get install chromium); .ci/run installs it")
    html = build_report(demo_run)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1280, "height": 900})
        errors: list[str] = []
        pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(html.resolve().as_uri())
        pg.wait_for_function("window.crossdomainReport && window.crossdomainReport.ready", timeout=120_000)
        pg.errors = errors
        yield pg
        browser.close()


def test_the_report_loads_from_file_without_errors_and_lists_the_classes(page):
    assert page.errors == []
    legend = page.inner_text("#legend")
    for name in ("background", "abutment", "deck", "railing", "column", "unlabelled"):
        assert name in legend
    assert page.evaluate("window.crossdomainReport.colorModes") == ["labels", "truth", "error", "confidence", "views",
                                                                   "colors"]
    assert page.locator("#scores-table tr").count() == 5   # header + four stages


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
