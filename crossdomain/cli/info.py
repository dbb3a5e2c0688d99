"""``crossdomain info FILE``: point count, fields with dtypes, bounds and CRS of a cloud file."""

from __future__ import annotations

import json

import click


def cloud_info(cloud) -> dict:
    """The summary ``crossdomain info --json`` prints: points, fields, bounds (None when empty), crs.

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
        "bounds": cloud.bounds().tolist() if len(cloud) else None,
        "crs": label(cloud.crs),
    }


@click.command("info")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--columns", default=None, metavar="SPEC",
              help="Text files: column names, e.g. 'x y z intensity' or 'lat lon alt intensity'.")
def info(file: str, as_json: bool, columns: str | None) -> None:
    """Point count, fields with dtypes, bounds and CRS of FILE (.ply .pcd .las .laz .e57 .xyz
    .txt .csv .pts .bin)."""
    from crossdomain.io._crs import describe
    from crossdomain.io.clouds import read_cloud

    cloud = read_cloud(file, columns=columns)
    summary = cloud_info(cloud)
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
