"""mkdocs hook: the API reference, one page per package, generated from the modules on disk at
build time (so a new module is documented without editing a page). Each page renders every public
module of its package with mkdocstrings; ``mkdocs build --strict`` fails on a broken docstring
reference, a missing page or a broken link."""

from __future__ import annotations

import pkgutil
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]

#: API page -> (title, package); the order of the layers (DESIGN.md).
PAGES = {
    "api/crossdomain.md": ("crossdomain", "crossdomain"),
    "api/core.md": ("core: data types", "crossdomain.core"),
    "api/geometry.md": ("geometry: z-buffer, visibility, rendering", "crossdomain.geometry"),
    "api/io.md": ("io: files in and out, figures", "crossdomain.io"),
    "api/segmenters.md": ("segmenters", "crossdomain.segmenters"),
    "api/transfer.md": ("transfer: visibility and votes", "crossdomain.transfer"),
    "api/refine.md": ("refine: neighbourhoods, features, regions, filters", "crossdomain.refine"),
    "api/metrics.md": ("metrics", "crossdomain.metrics"),
    "api/synthetic.md": ("synthetic scenes", "crossdomain.synthetic"),
    "api/learn3d.md": ("learn3d: point networks", "crossdomain.learn3d"),
    "api/pipelines.md": ("pipelines: one per workflow", "crossdomain.pipelines"),
    "api/report.md": ("report: the HTML report", "crossdomain.report"),
    "api/parallel.md": ("parallel: tiles and workers", "crossdomain.parallel"),
    "api/calibration.md": ("calibration", "calibration"),
}


def public_modules(package: str) -> list[str]:
    """``package`` and its public submodules (no ``_private`` part, no ``testing``, no ``cli``),
    in file order; ``crossdomain`` itself stands alone (its packages have their own pages)."""
    if package == "crossdomain":
        return ["crossdomain", "crossdomain.errors"]
    path = ROOT.joinpath(*package.split("."))
    if not path.is_dir():
        return [package]
    names = [package]
    for info in pkgutil.walk_packages([str(path)], prefix=package + "."):
        parts = info.name.split(".")
        if any(p.startswith("_") or p in ("testing", "cli") for p in parts[1:]):
            continue
        names.append(info.name)
    return sorted(names, key=lambda n: (n.count("."), n) if n == package else (1, n))


def page_markdown(title: str, package: str) -> str:
    lines = [f"# {title}", "", "Generated from the docstrings (numpy style); the examples in them run as doctests.", ""]
    for module in public_modules(package):
        if module != package or package == "crossdomain":
            lines += [f"## `{module}`", ""]
        lines += [f"::: {module}", "    options:", "      show_root_heading: false", ""]
    return "\n".join(lines)


def on_files(files, config):  # noqa: D103 - mkdocs event
    for uri, (title, package) in PAGES.items():
        files.append(File.generated(config, uri, content=page_markdown(title, package)))
    return files
