"""``crossdomain demo``: the bridge workflow on the built-in synthetic bridge."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("demo")
@click.option("--out", "out_dir", default=None, type=click.Path(),
              help="Output folder (must be new or empty); default: crossdomain-demo-N in the current folder.")
@click.option("--small", is_flag=True, help="A reduced scene (a tenth of the points, 6 photos) that runs in seconds.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@click.option("--report/--no-report", default=True, show_default=True,
              help="Write report.html (interactive 3D viewer, scores, pictures) beside the outputs.")
def demo(out_dir, small, progress, report) -> None:
    """Label a synthetic bridge from its photos and show what each stage gains.

    Builds the bridge (deck, abutments, columns, railings, ground, vegetation) sampled like a
    laser scan, renders photos from scanner-mounted camera positions, trains a pixel classifier
    on two photos' ground-truth masks, segments every photo, projects the masks through the
    z-buffer with multi-view voting, refines with region growing and quantile filtering, and
    scores every stage against the ground truth.
    """
    from crossdomain.core.errors import ValidationError
    from crossdomain.pipelines.bridge.demo import DemoConfig, run_demo, small_demo_config

    if out_dir is not None and Path(out_dir).exists():
        if not Path(out_dir).is_dir():
            raise ValidationError(f"--out: {out_dir} is a file; give a folder (new or empty)")
        if any(Path(out_dir).iterdir()):
            raise ValidationError(f"--out: {out_dir} exists and is not empty; choose a new folder")
    if out_dir is None:
        i = 1
        while Path(f"crossdomain-demo-{i}").exists():
            i += 1
        out_dir = f"crossdomain-demo-{i}"
    res = run_demo(out_dir, config=small_demo_config() if small else DemoConfig(), progress=progress, say=click.echo)
    click.echo("")
    click.echo(res.table)
    click.echo("")
    if report:
        from crossdomain.report import build_report

        res.files.append(build_report(res.out_dir))
    click.echo(f"wrote {len(res.files)} files to {res.out_dir}/ in {res.seconds:.0f} s:")
    for f in res.files:
        click.echo(f"  {f.name}")
