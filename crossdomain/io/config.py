"""Pipeline configurations: dataclasses to and from YAML/JSON, by one generic function pair.

Every pipeline has a frozen config dataclass whose defaults are its paper's values; the same
dataclass is written into each output's metadata, so a result says how it was made.
"""

from __future__ import annotations

import dataclasses
import json
import os
import typing
from pathlib import Path
from typing import Any, TypeVar

from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io.atomic import write_atomic

T = TypeVar("T")


def config_to_dict(config: Any) -> Any:
    """Plain JSON-able data of a (nested) dataclass: tuples become lists.

    Examples
    --------
    >>> @dataclasses.dataclass(frozen=True)
    ... class C:
    ...     k: int = 20
    ...     names: tuple = ("a", "b")
    >>> config_to_dict(C())
    {'k': 20, 'names': ['a', 'b']}
    """
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return {f.name: config_to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, (list, tuple)):
        return [config_to_dict(v) for v in config]
    if isinstance(config, dict):
        return {str(k): config_to_dict(v) for k, v in config.items()}
    return config


def _build(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return config_from_dict(tp, value, where=where)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _build(a, value, where)
            except (ValidationError, TypeError, ValueError):
                continue
        raise ValidationError(f"{where}: {value!r} does not fit {tp}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValidationError(f"{where}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        return tuple(value) if not args else tuple(_build(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def config_from_dict(cls: type[T], data: Any, *, where: str = "config") -> T:
    """Build the dataclass ``cls`` from plain data; unknown keys are an error naming them.

    Examples
    --------
    >>> @dataclasses.dataclass(frozen=True)
    ... class Voting:
    ...     min_views: int = 2
    ...     weights: tuple[float, ...] = (1.0,)
    >>> config_from_dict(Voting, {"weights": [1, 0.5]})
    Voting(min_views=2, weights=(1.0, 0.5))
    >>> config_from_dict(Voting, {"min_view": 3})
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: config: unknown keys ['min_view']; expected some of ['min_views', 'weights']
    """
    if not isinstance(data, dict):
        raise ValidationError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValidationError(f"{where}: unknown keys {unknown}; expected some of {sorted(names)}")
    kwargs = {k: _build(hints[k], v, f"{where}.{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValidationError(f"{where}: {exc}") from None


def save_config(config: Any, path: str | os.PathLike) -> Path:
    """Write a config dataclass as YAML (``.yaml``/``.yml``) or JSON (``.json``), atomically.

    Examples
    --------
    >>> import tempfile
    >>> @dataclasses.dataclass(frozen=True)
    ... class Grid:
    ...     voxel_m: float = 0.05
    ...     axes: tuple = ("x", "y")
    >>> print(save_config(Grid(), Path(tempfile.mkdtemp()) / "grid.yaml").read_text().strip())
    voxel_m: 0.05
    axes:
    - x
    - y
    """
    p = Path(path)
    data = config_to_dict(config)
    if p.suffix.lower() in (".yaml", ".yml"):
        import yaml
        text = yaml.safe_dump(data, sort_keys=False)
    elif p.suffix.lower() == ".json":
        text = json.dumps(data, indent=2) + "\n"
    else:
        raise ValidationError(f"{p}: config files are .yaml, .yml or .json")
    return write_atomic(p, lambda tmp: tmp.write_text(text))


def load_config(cls: type[T], path: str | os.PathLike) -> T:
    """Read a config dataclass from YAML or JSON; missing keys take the defaults.

    Examples
    --------
    A key the file leaves out keeps its default; an integer given for a float becomes a float:

    >>> import tempfile
    >>> @dataclasses.dataclass(frozen=True)
    ... class Clustering:
    ...     eps_m: float = 0.1
    ...     min_points: int = 10
    >>> path = Path(tempfile.mkdtemp()) / "clustering.json"
    >>> _ = path.write_text('{"eps_m": 1}')
    >>> load_config(Clustering, path)
    Clustering(eps_m=1.0, min_points=10)
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such config file")
    text = p.read_text()
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml
            data = yaml.safe_load(text) or {}
        elif p.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            raise ValidationError(f"{p}: config files are .yaml, .yml or .json")
    except (json.JSONDecodeError, ValueError) as exc:
        if isinstance(exc, ValidationError):
            raise
        raise FileFormatError(f"{p}: not valid {p.suffix[1:].upper()} ({exc})") from None
    except Exception as exc:  # yaml.YAMLError
        raise FileFormatError(f"{p}: not valid YAML ({' '.join(str(exc).split())})") from None
    return config_from_dict(cls, data, where=str(p))


class ConfigFile:
    """``to_dict`` / ``from_dict`` / ``load`` / ``save`` for a pipeline's config dataclass, through
    :func:`config_to_dict`, :func:`config_from_dict`, :func:`load_config` and :func:`save_config`.

    Examples
    --------
    >>> @dataclasses.dataclass(frozen=True)
    ... class Refine(ConfigFile):
    ...     iterations: int = 3
    >>> Refine.from_dict({"iterations": 5}), Refine().to_dict()
    (Refine(iterations=5), {'iterations': 3})
    """

    def to_dict(self) -> dict:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: typing.Mapping) -> Any:
        return config_from_dict(cls, dict(data))

    @classmethod
    def load(cls, path: str | os.PathLike) -> Any:
        return load_config(cls, path)

    def save(self, path: str | os.PathLike) -> Path:
        return save_config(self, path)
