"""``crossdomain incremental``: object instances over a sequence of labelled, registered scans."""

from __future__ import annotations

import click


@click.command("incremental")
@click.argument("scans_dir", type=click.Path())
@click.option("--poses", "poses_path", required=True, type=click.Path(),
              help="KITTI poses.txt (12 numbers a line, world_from_scan row-major) or a CSV of name + 4x4.")
@click.option("--out", "out_dir", required=True, type=click.Path(), help="Output folder (created).")
@click.option("--resume", is_flag=True, help="Continue the run whose map state is in --out.")
@click.option("--calib", "calib_path", default=None, type=click.Path(),
              help="SemanticKITTI calib.txt: poses are camera-0 poses, conjugated by its Tr.")
@click.option("--config", "config_path", default=None, type=click.Path(), help="IncrementalConfig (YAML/JSON).")
@click.option("--ignore-labels", default=None,
              help="Comma-separated classes that get no instance (e.g. 0 for SemanticKITTI's unlabeled).")
@click.option("--truth-field", default=None, help="A field of ground-truth instance ids: scores NMI/AMI/ARI/V-measure.")
@click.option("--progress/--no-progress", default=True, show_default=True)
def incremental(scans_dir, poses_path, out_dir, resume, calib_path, config_path, ignore_labels, truth_field,
                progress) -> None:
    """Segment object instances scan by scan (the disaster-site paper's Algorithm 1).

    SCANS_DIR holds PLY/LAS/LAZ/PCD scans with a `labels` field, or KITTI .bin scans with
    SemanticKITTI .label files beside them (semantic id in the low 16 bits), in file-name order.
    Writes map.ply (x y z, labels, instance), instances.csv, scans.csv (one report per scan) and
    state/ (the map after every scan, so --resume continues a killed run).

    Example: crossdomain incremental sequences/08/velodyne --poses sequences/08/poses.txt
    --calib sequences/08/calib.txt --ignore-labels 0 --out map08/
    """
    import json
    from dataclasses import replace
    from pathlib import Path

    from crossdomain.core.errors import ValidationError
    from crossdomain.io.config import load_config
    from crossdomain.pipelines.incremental.map import IncrementalConfig
    from crossdomain.pipelines.incremental.sequence import (list_scans, poses_for, read_calib_tr, read_poses,
                                                            run_sequence)

    config = load_config(IncrementalConfig, config_path) if config_path is not None else IncrementalConfig()
    if ignore_labels is not None:
        try:
            values = tuple(int(v) for v in ignore_labels.split(",") if v.strip())
        except ValueError:
            raise ValidationError(f"--ignore-labels: expected comma-separated integers, got {ignore_labels!r}") from None
        config = replace(config, ignore_labels=values)
    scans = list_scans(scans_dir)
    calib = read_calib_tr(calib_path) if calib_path is not None else None
    poses = poses_for(scans, read_poses(poses_path, calib_tr=calib))
    res = run_sequence(scans, poses, out_dir, config=config, resume=resume, truth_field=truth_field, progress=progress)
    m = res.map
    line = (f"incremental: {len(scans)} scans ({res.resumed_from} resumed), {len(m):,} map points, "
            f"{len(m.instances()['id'])} instances -> {out_dir}")
    if res.truth is not None:
        from crossdomain.metrics import clustering_scores
        from crossdomain.io.atomic import write_atomic
        keep = m.instance_ids >= 0
        scores = clustering_scores(m.instance_ids[keep], res.truth[keep])
        write_atomic(Path(out_dir) / "metrics.json", lambda tmp: tmp.write_text(json.dumps(scores, indent=2) + "\n"))
        line += f"; NMI {scores['nmi']:.3f} AMI {scores['ami']:.3f} ARI {scores['ari']:.3f} V {scores['v_measure']:.3f}"
    click.echo(line)
