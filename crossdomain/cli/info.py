"""``crossdomain info FILE``: point count, fields with dtypes, bounds and CRS of a cloud file."""

from __future__ import annotations

import json

import click

from crossdomain.cli.options import bin_layout_option, read_with_warnings


def rounded_bounds(bounds, scales=None) -> list[list[float]]:
    """(2, 3) bounds at the precision the file stores: LAS ``scales`` (the decimals of each axis's
    scale factor), else float32 values at their shortest float32 decimal, else float64 as is.

    Examples
    --------
    >>> rounded_bounds([[-227 * 0.001, 0.1, 2.0], [1.5, 3.0, 4.0]], scales=[0.001, 0.001, 0.01])
    [[-0.227, 0.1, 2.0], [1.5, 3.0, 4.0]]
    >>> import numpy as np
    >>> rounded_bounds(np.float32([[0.1, 0.2, 0.3], [1.1, 1.2, 1.3]]).astype(float))
    [[0.1, 0.2, 0.3], [1.1, 1.2, 1.3]]
    """
    import numpy as np

    b = np.asarray(bounds, dtype=np.float64)
    if scales is not None:
        decimals = [len(np.format_float_positional(float(s), trim="-").partition(".")[2]) for s in scales]
        return [[round(float(v), d) for v, d in zip(row, decimals)] for row in b]
    if np.array_equal(b.astype(np.float32).astype(np.float64), b):  # the file held float32 coordinates
        return [[float(np.format_float_positional(np.float32(v), unique=True)) for v in row] for row in b]
    return b.tolist()


def cloud_info(cloud, *, scales=None) -> dict:
    """The summary ``crossdomain info --json`` prints: points, fields, bounds (None when empty;
    rounded by :func:`rounded_bounds`), crs.

    Examples
    --------
    >>> from crossdomain.core import PointCloud
    >>> cloud_info(PointCloud([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]], {"labels": [1, 2]}))
    {'points': 2, 'fields': {'labels': 'int32'}, 'bounds': [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]], 'crs': None}
    """
    from crossdomain.core.pointcloud import field_summary
    from crossdomain.io._crs import label

    return {
        "points": len(cloud),
        "fields": field_summary(cloud.fields),
        "bounds": rounded_bounds(cloud.bounds(), scales) if len(cloud) else None,
        "crs": label(cloud.crs),
    }


def _las_scales(path: str):
    """The LAS header's scale factors, or None for other formats."""
    from pathlib import Path

    from crossdomain.io.clouds import cloud_format

    if Path(path).is_dir() or cloud_format(path) != "las":
        return None
    import laspy

    with laspy.open(path) as reader:
        return [float(s) for s in reader.header.scales]


@click.command("info")
@click.argument("file", type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--columns", default=None, metavar="SPEC",
              help="Text files: column names, e.g. 'x y z intensity' or 'lat lon alt intensity'.")
@bin_layout_option
def info(file: str, as_json: bool, columns: str | None, bin_layout: str | None) -> None:
    """Point count, fields with dtypes, bounds and CRS of FILE (.ply .pcd .las .laz .e57 .xyz
    .txt .csv .pts .bin, or a COLMAP sparse model folder)."""
    from crossdomain.io._crs import describe
    from crossdomain.io.clouds import read_cloud

    cloud = read_with_warnings(read_cloud, file, columns=columns, bin_layout=bin_layout)
    summary = cloud_info(cloud, scales=_las_scales(file))
    if as_json:
        click.echo(json.dumps(summary))
        return
    lines = [f"file:   {file}", f"points: {summary['points']:,}", "fields:" if summary["fields"] else "fields: none"]
    width = max((len(k) for k in summary["fields"]), default=0)
    lines += [f"  {name:<{width}}  {dtype}" for name, dtype in summary["fields"].items()]
    if summary["bounds"] is None:
        lines.append("bounds: none (no points)")
    else:
        lo, hi = summary["bounds"]
        lines.append("bounds: min " + " ".join(f"{v:.3f}" for v in lo))
        lines.append("        max " + " ".join(f"{v:.3f}" for v in hi))
    lines.append(f"crs:    {describe(cloud.crs)}")
    click.echo("\n".join(lines))
