"""The figures that README.md and docs/ quote from the demo, generated from a run of the demo.

Markdown files hold each generated figure between ``<!-- figure:NAME -->`` and ``<!-- /figure -->``.
``python tools/doc_figures.py`` runs the default demo in a temporary folder and rewrites every such
block; ``tests/test_doc_figures.py`` runs the same demo and fails when a block differs from what the
code gives now, so a quoted figure cannot go stale.
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_BLOCK = re.compile(r"(<!-- figure:(?P<name>[a-z0-9-]+) -->\n)(?P<body>.*?)(<!-- /figure -->)", re.S)

_STAGE_ROWS = (
    ("gt_masks_projected", "ground-truth masks projected (idealised)"),
    ("predicted_projected", "predicted masks projected"),
    ("outlier_removal", "+ outlier check (nearest point within 1 m)"),
    ("region_growing", "+ region growing"),
    ("filtered", "+ quantile filtering"),
)


def demo_figures(doc: dict) -> dict[str, str]:
    """``{figure name: markdown}`` from the demo's ``metrics.json`` document."""
    stages, classes = doc["stages"], list(doc["mean_over"])
    head = "| stage | " + " | ".join(classes) + " | mean precision | mean recall | mIoU |"
    rows = [head, "|" + "---|" * (len(classes) + 4)]
    for key, title in _STAGE_ROWS:
        s = stages[key]
        cells = [f"{s['per_class'][c]['iou']:.3f}" for c in classes]
        cells += [f"{s['mean']['precision']:.3f}", f"{s['mean']['recall']:.3f}", f"{s['mean']['iou']:.3f}"]
        rows.append(f"| {title} | " + " | ".join(cells) + " |")
    final = stages["filtered"]
    curvature = [r for r in final.get("filter_removals", []) if r["feature"] == "surface_variation" and r["removed"]]
    removed = "; ".join(f"{r['removed']:,} {r['class']} points, {r['right']:,} of them wrongly labelled"
                        for r in curvature) or "nothing"
    return {
        "demo-table": "\n".join(rows),
        "demo-scene": f"{doc['points']:,} points, {doc['views']} photos, "
                      f"{final['coverage']:.0%} of the points seen by a photo".replace("%", " %"),
        "demo-curvature": f"The curvature rule removed {removed}.",
        "demo-headline": f"On the default scene ({doc['points']:,} points) the mIoU is "
                         f"{stages['predicted_projected']['mean']['iou']:.2f} after projecting the predicted masks and "
                         f"{stages['region_growing']['mean']['iou']:.2f} after region growing.",
    }


def blocks(text: str) -> dict[str, str]:
    """``{figure name: body}`` of the figure blocks in a Markdown text."""
    return {m["name"]: m["body"].rstrip("\n") for m in _BLOCK.finditer(text)}


def fill(text: str, figures: dict[str, str]) -> str:
    """``text`` with each figure block's body replaced by ``figures[name]``."""
    def body(m: re.Match) -> str:
        if m["name"] not in figures:
            raise KeyError(f"no generated figure {m['name']!r}")
        return m.group(1) + figures[m["name"]] + "\n" + m.group(4)
    return _BLOCK.sub(body, text)


def run_default_demo(out_dir: Path) -> dict:
    """The ``metrics.json`` document of the default demo, run into ``out_dir``."""
    import json

    from crossdomain.pipelines.bridge.demo import DemoConfig, run_demo

    run_demo(out_dir, config=DemoConfig(), progress=False, say=lambda _: None)
    return json.loads((out_dir / "metrics.json").read_text())


def main(argv: list[str]) -> int:
    """``doc_figures.py [METRICS_JSON]``: the figures of a default demo run's ``metrics.json``
    (run here when not given)."""
    import json

    if argv:
        figures = demo_figures(json.loads(Path(argv[0]).read_text()))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            figures = demo_figures(run_default_demo(Path(tmp) / "demo"))
    for path in DOCS:
        text = path.read_text()
        new = fill(text, figures)
        if new != text:
            path.write_text(new)
            print(f"updated {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
