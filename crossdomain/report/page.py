"""One self-contained HTML page per run: the data of :mod:`crossdomain.report.data`, three.js and our viewer.

The page needs no network and no server: the three.js build (MIT, bundled with OrbitControls
into one script by ``vendor/build.sh``), the viewer, the styles, the photos and pictures (data
URIs) and the point data (base64 typed arrays) are all inlined, so it opens from the file system
in any current browser and can be mailed or archived as one file.
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

from crossdomain.io.atomic import write_atomic
from crossdomain.report.data import DEFAULT_MAX_POINTS, report_data


def _static(name: str) -> str:
    return resources.files("crossdomain.report").joinpath(name).read_text(encoding="utf-8")


def render_report(data: dict) -> str:
    """The HTML text of the report page for ``data`` (from :func:`~crossdomain.report.data.report_data`).

    Examples
    --------
    The title is HTML-escaped, and no ``</`` of the data can end the page's script early:

    >>> html = render_report({"run": {"command": "transfer", "cloud": "a<b>.ply"}, "notes": "</b>"})
    >>> html.startswith("<!DOCTYPE html>"), "<title>crossdomain transfer: a&lt;b&gt;.ply</title>" in html
    (True, True)
    >>> "</b>" in html
    False
    """
    from crossdomain import __version__

    # "</" inside the JSON would end the <script> element early
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    title = f"crossdomain {data['run']['command']}: {data['run']['cloud']}"
    html = _static("static/report.html")
    for key, value in (("__CSS__", _static("static/report.css")), ("__TITLE__", _escape(title)),
                       ("__VERSION__", __version__), ("__THREE__", _static("vendor/three.bundle.min.js")),
                       ("__VIEWER__", _static("static/viewer.js")), ("__DATA__", payload)):
        html = html.replace(key, value)
    return html


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def build_report(run: str | os.PathLike, out: str | os.PathLike | None = None, *,
                 max_points: int = DEFAULT_MAX_POINTS) -> Path:
    """Write the report page of a run (atomically) and return its path.

    Parameters
    ----------
    run : a run folder holding one ``*run.json`` manifest, or the manifest file.
    out : the HTML file; default ``report.html`` beside the manifest (``NAME.report.html`` for a
        manifest named ``NAME.run.json``).
    max_points : most points in the 3D viewer (a uniform random sample above it, stated on the page).

    Examples
    --------
    >>> import tempfile
    >>> import numpy as np
    >>> from crossdomain.core import ClassMap, PointCloud
    >>> from crossdomain.io import write_cloud
    >>> from crossdomain.io.runs import write_run_manifest
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = write_cloud(PointCloud(np.zeros((2, 3)), {"labels": np.array([1, 0], np.int32)}), d / "c.ply")
    >>> _ = write_run_manifest(d / "demo.run.json", command="transfer", class_map=ClassMap(("background", "deck")),
    ...                        cloud=d / "c.ply")
    >>> page = build_report(d)
    >>> page.name, page.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    ('demo.report.html', True)
    """
    from crossdomain.io.runs import find_run_manifest

    manifest = find_run_manifest(run)
    if out is None:
        stem = manifest.name[: -len("run.json")]
        out = manifest.with_name(f"{stem}report.html")
    html = render_report(report_data(manifest, max_points=max_points))
    return write_atomic(Path(out), lambda tmp: tmp.write_text(html, encoding="utf-8"))


__all__ = ["build_report", "render_report"]
