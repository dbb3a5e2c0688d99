"""Option parsing shared by the subcommands: class maps, rigs."""

from __future__ import annotations

import json
from pathlib import Path

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError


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


def read_views(rig: str):
    """``--rig``: a rig file (JSON/YAML) or a COLMAP sparse model folder -> list of views."""
    from crossdomain.io.cameras import read_rig
    from crossdomain.io.colmap import read_colmap

    p = Path(rig)
    if p.is_dir():  # read_colmap names the missing files of a folder that is no model
        return read_colmap(p)
    return list(read_rig(p).views)
