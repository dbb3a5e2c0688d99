"""Option parsing shared by the subcommands: class maps, rigs."""

from __future__ import annotations

import json
from pathlib import Path

import click

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError


#: ``--bin-layout``: how the commands that read clouds read a headerless ``.bin`` file.
bin_layout_option = click.option(
    "--bin-layout", "bin_layout", default=None, metavar="LAYOUT",
    help=".bin clouds: kitti (4 float32: x y z reflectance), nuscenes (5: x y z intensity ring) or the column "
         "names, e.g. 'x y z r g b' (ScanNet, SUN RGB-D); default: nuscenes for *.pcd.bin, else kitti when the "
         "values look like a KITTI scan (else one line asks for this option).")


def output_path(value: str, option: str = "--out") -> Path:
    """An output file path whose folder exists or can be made: refused in one line when an
    ancestor is a file, or the nearest existing folder cannot be written. Nothing is created
    here (:func:`make_parent` does, once the inputs are checked)."""
    import os

    path = Path(value)
    if path.is_dir():
        raise ValidationError(f"{option}: {path} is a folder; expected a file path")
    for ancestor in path.absolute().parents:
        if ancestor.exists():
            if not ancestor.is_dir():
                raise ValidationError(f"{option}: {ancestor} is a file, not a folder")
            if not os.access(ancestor, os.W_OK | os.X_OK):
                raise ValidationError(f"{option}: cannot write in {ancestor} (permission denied)")
            break
    return path


def make_parent(path: Path) -> Path:
    """Create the folder of an output file (and its parents) when missing; returns ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def echo_warnings(caught) -> None:
    """Warnings recorded while reading an input, one ``crossdomain: warning:`` line each on stderr."""
    for w in caught:
        text = " ".join(str(w.message).split())
        click.echo(f"crossdomain: warning: {text}", err=True)


def read_with_warnings(read, *args, **kwargs):
    """``read(*args, **kwargs)`` with its warnings printed as one line each (:func:`echo_warnings`)
    instead of Python's two-line form with a source line."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = read(*args, **kwargs)
    echo_warnings(caught)
    return out


def parse_classes(value: str | None) -> ClassMap | None:
    """``--classes``: a JSON/YAML file (a list of names, or ``{"names": [...], "colors": ..., "asprs_codes": ...}``)
    or a comma-separated list of names, background first."""
    if value is None:
        return None
    p = Path(value)
    if p.suffix.lower() in (".json", ".yaml", ".yml"):
        if not p.is_file():
            raise FileNotFoundError(f"--classes: {p}: no such file")
        text = p.read_text()
        if p.suffix.lower() == ".json":
            try:
                doc = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValidationError(f"--classes: {p}: not valid JSON ({exc})") from None
        else:
            import yaml
            doc = yaml.safe_load(text)
        if isinstance(doc, list):
            return ClassMap(tuple(doc))
        if isinstance(doc, dict) and "class_map" in doc:
            doc = doc["class_map"]
        return ClassMap.from_dict(doc)
    names = [n.strip() for n in value.split(",") if n.strip()]
    if len(names) < 2:
        raise ValidationError(f"--classes: expected a file or at least two comma-separated names (background first), got {value!r}")
    return ClassMap(tuple(names))


def parse_remap(value: str | None) -> dict[str, str] | None:
    """``--remap``: a JSON/YAML file mapping the segmenter's class names to names of ``--classes``
    (``{"wall": "abutment", "building": "abutment"}``)."""
    if value is None:
        return None
    p = Path(value)
    if not p.is_file():
        raise FileNotFoundError(f"--remap: {p}: no such file")
    text = p.read_text(encoding="utf-8")
    try:
        if p.suffix.lower() == ".json":
            doc = json.loads(text)
        else:
            import yaml
            doc = yaml.safe_load(text)
    except Exception as exc:  # json.JSONDecodeError, yaml.YAMLError
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValidationError(f"--remap: {p}: not valid JSON/YAML ({first})") from None
    if not isinstance(doc, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in doc.items()):
        raise ValidationError(f"--remap: {p}: expected a mapping of model class name -> your class name, got {type(doc).__name__}")
    return doc


def read_views(rig: str):
    """``--rig``: a rig file (JSON/YAML) or a COLMAP sparse model folder -> list of views."""
    from crossdomain.io.cameras import read_rig
    from crossdomain.io.colmap import read_colmap

    p = Path(rig)
    if p.is_dir():  # read_colmap names the missing files of a folder that is no model
        return read_colmap(p)
    return list(read_rig(p).views)


def seeded(segmenter, cloud, seed_field: str | None, instance_field: str | None, grid: int, *, config, cloud_path: str):
    """A ``sam:`` segmenter prompted per view by the ``--seeds`` (and ``--seed-instances``) fields of the cloud."""
    from dataclasses import replace

    from crossdomain.segmenters.sam import SAMSegmenter
    from crossdomain.transfer.prompts import SeededSegmenter

    if seed_field is None:
        raise ValidationError("--seeds: sam: segmenters need a field of --cloud with a few labelled points (class ids, -1 = not labelled)")
    for option, name in (("--seeds", seed_field), ("--seed-instances", instance_field)):
        if name is not None and name not in cloud.fields:
            raise ValidationError(f"{option}: {cloud_path} has no field {name!r} (it has {sorted(cloud.fields)})")
    if isinstance(segmenter, SAMSegmenter) and grid:
        segmenter.config = replace(segmenter.config, grid_points_per_side=int(grid))
    return SeededSegmenter(segmenter, cloud.xyz, cloud.fields[seed_field],
                           instance_ids=None if instance_field is None else cloud.fields[instance_field],
                           normals=cloud.fields.get("normals"), config=config)


def mask_summary(segmenter) -> str | None:
    """The line a ``masks:`` segmenter (wrapped or not) has on its ambiguous JPEG pixels, or None."""
    while segmenter is not None and not hasattr(segmenter, "ambiguity_summary"):
        segmenter = getattr(segmenter, "inner", None)
    return None if segmenter is None else segmenter.ambiguity_summary()
