"""The HTML report of a run: one self-contained page with an interactive 3D viewer.

``build_report(run_dir)`` reads the run's manifest (``run.json``, :mod:`crossdomain.io.runs`)
and writes ``report.html``: the labelled cloud in a three.js viewer (colour by class,
confidence, views, ground truth or error; camera frusta that show their photo and mask when
clicked), the per-stage scores, confusion matrices and per-class counts, inputs, timings,
config and the run's pictures.
"""

from __future__ import annotations

from crossdomain._lazy import lazy_exports

_EXPORTS = {
    "build_report": "crossdomain.report.page",
    "render_report": "crossdomain.report.page",
    "report_data": "crossdomain.report.data",
    "DEFAULT_MAX_POINTS": "crossdomain.report.data",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
