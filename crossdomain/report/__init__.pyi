"""Static names of ``crossdomain.report`` for type checkers and IDEs; at run time ``lazy_loader`` reads
this file and imports each module on first access (see ``__init__.py``)."""

from .page import build_report, render_report
from .data import DEFAULT_MAX_POINTS, report_data

__all__ = [
    "DEFAULT_MAX_POINTS",
    "build_report",
    "render_report",
    "report_data",
]
