"""Figures that README.md and docs/ quote from the demo are what the demo gives now
(tools/doc_figures.py regenerates them)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("doc_figures", ROOT / "tools" / "doc_figures.py")
doc_figures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(doc_figures)


def test_fill_replaces_only_the_figure_blocks():
    text = "a\n<!-- figure:x -->\nold\n<!-- /figure -->\nb <!-- figure:y -->\n<!-- /figure --> c\n"
    out = doc_figures.fill(text, {"x": "new 1", "y": "new 2"})
    assert out == "a\n<!-- figure:x -->\nnew 1\n<!-- /figure -->\nb <!-- figure:y -->\nnew 2\n<!-- /figure --> c\n"
    assert doc_figures.blocks(out) == {"x": "new 1", "y": "new 2"}
    with pytest.raises(KeyError, match="z"):
        doc_figures.fill("<!-- figure:z -->\n<!-- /figure -->", {})


def test_quoted_demo_figures_are_what_the_demo_gives(tmp_path):
    figures = doc_figures.demo_figures(doc_figures.run_default_demo(tmp_path / "demo"))
    quoted = [(path, name, body) for path in doc_figures.DOCS for name, body in doc_figures.blocks(path.read_text()).items()]
    assert {"demo-table", "demo-scene", "demo-headline", "demo-curvature"} <= {name for _, name, _ in quoted}
    stale = [f"{path.relative_to(ROOT)}: {name}" for path, name, body in quoted if body != figures[name]]
    assert not stale, f"stale figures (run `python tools/doc_figures.py`): {stale}"
