"""``crossdomain report``: the HTML page of a run folder."""

from __future__ import annotations

import click


@click.command("report")
@click.argument("run_dir", type=click.Path())
@click.option("--out", "out_path", default=None, type=click.Path(),
              help="HTML file to write; default: report.html beside the run's run.json.")
@click.option("--max-points", type=click.IntRange(min=1), default=2_000_000, show_default=True,
              help="Most points in the 3D viewer (a uniform random sample above it, stated on the page).")
def report(run_dir, out_path, max_points) -> None:
    """Write one self-contained HTML page for the run in RUN_DIR.

    RUN_DIR is the output folder of a run (demo, transfer, ...) holding its run.json, or that
    manifest file itself. The page opens from the file system with no network: the labelled
    cloud in an interactive 3D viewer (colour by class, confidence, views, ground truth, error;
    click a camera frustum to see its photo and mask), scores and confusion matrices per
    stage, points per class and stage, inputs, timings, config and the run's pictures.

    Example: crossdomain report crossdomain-demo-1/
    """
    from pathlib import Path

    from crossdomain.core.errors import ValidationError
    from crossdomain.report import build_report

    if out_path is not None and not Path(out_path).parent.is_dir():
        raise ValidationError(f"--out: folder {Path(out_path).parent} does not exist")
    path = build_report(run_dir, out_path, max_points=max_points)
    click.echo(f"{path}: {path.stat().st_size / 1e6:.1f} MB")
