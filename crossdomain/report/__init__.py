"""The HTML report of a run: one self-contained page with an interactive 3D viewer.

``build_report(run_dir)`` reads the run's manifest (``run.json``, :mod:`crossdomain.io.runs`)
and writes ``report.html``: the labelled cloud in a three.js viewer (colour by class,
confidence, views, ground truth or error; camera frusta that show their photo and mask when
clicked), the per-stage scores, confusion matrices and per-class counts, inputs, timings,
config and the run's pictures.
"""

from __future__ import annotations

import lazy_loader


# the public names and their modules are in __init__.pyi (one list for the type checker and the loader)
__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
