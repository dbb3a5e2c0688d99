"""Input features beyond geometry: named fields of a cloud as extra network channels (NumPy only).

The network always sees the four geometric channels of :mod:`crossdomain.learn3d.blocks`; with
``features=("intensity", "colors", "normals")`` (``crossdomain train3d --features ...``) each
named field of the cloud adds its columns after them, in the order given: ``intensity`` one,
``colors`` three, ``normals`` three, any other field its own width ((N,) one, (N, K) K).

Normalisation per sensor scale: each field is divided by its nominal full scale, the smallest
of 1, 100, 255 and 65535 that holds the 99.9th percentile of its absolute values
(:func:`~crossdomain.core.sensor_scale.intensity_full_scale`, the rule the lane pipeline reads
intensity by), then clipped to [-1, 1]. So a KITTI intensity (0-1), the lane paper's (0-100),
an 8-bit and a 16-bit LAS intensity, 8-bit colours and 16-bit LAS colours all enter as 0-1, and
unit normals as they are. The scale is found per cloud (one scan of one sensor): nothing about
it is stored in the weights file, and a model trained on one sensor reads another's values on
the same 0-1 footing. Non-finite values (a normal that could not be estimated) enter as 0. A
field that no full scale holds (GPS time, raw coordinates) is refused: it is not a sensor value.

The weights file records each feature's name and width (:class:`FeatureSpec`); labelling a
cloud without one of them is a :class:`~crossdomain.core.errors.ValidationError` naming the
missing fields (one line and exit 2 in ``crossdomain predict3d``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.sensor_scale import FULL_SCALES, intensity_full_scale


@dataclass(frozen=True)
class FeatureSpec:
    """One input feature: the cloud's field ``name`` and its ``channels`` (columns).

    Examples
    --------
    >>> FeatureSpec("colors", 3)
    FeatureSpec(name='colors', channels=3)
    """

    name: str
    channels: int


def parse_feature_names(text: str | Sequence[str] | None) -> tuple[str, ...]:
    """``"intensity,colors"`` (or a sequence of names) -> ``("intensity", "colors")``.

    Examples
    --------
    >>> parse_feature_names("intensity, colors"), parse_feature_names(None)
    (('intensity', 'colors'), ())
    >>> parse_feature_names("intensity,intensity")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: features: 'intensity' named twice in ['intensity', 'intensity']
    """
    if text is None:
        return ()
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    if any(not n for n in names):
        raise ValidationError(f"features: expected comma-separated field names, got {text!r}")
    for n in names:
        if names.count(n) > 1:
            raise ValidationError(f"features: {n!r} named twice in {names}")
    return tuple(names)


def feature_channels(specs: Sequence[FeatureSpec]) -> int:
    """Columns the features add to the network's input.

    Examples
    --------
    >>> feature_channels([FeatureSpec("intensity", 1), FeatureSpec("colors", 3)]), feature_channels(())
    (4, 0)
    """
    return sum(s.channels for s in specs)


def normalised_field(values: Any, *, name: str) -> np.ndarray:
    """(N, K) float32 of a field (N,) or (N, K), divided by its nominal full scale (module notes).

    Examples
    --------
    >>> normalised_field(np.array([0, 51, 204], np.uint8), name="intensity").ravel().tolist()
    [0.0, 0.20000000298023224, 0.800000011920929]
    >>> normalised_field(np.array([[0, 51, 255]] * 3, np.uint8), name="colors")[0].tolist()  # dark, one saturated
    [0.0, 0.20000000298023224, 1.0]
    >>> normalised_field(np.array([[0.0, 0.0, -1.0], [np.nan, 0.6, 0.8]]), name="normals").tolist()
    [[0.0, 0.0, -1.0], [0.0, 0.6000000238418579, 0.800000011920929]]
    """
    arr = np.asarray(values)
    if arr.dtype.kind not in "biuf":
        raise ValidationError(f"features: field {name!r} is not numeric (dtype {arr.dtype})")
    a = arr.astype(np.float64).reshape(len(arr), -1)
    a[~np.isfinite(a)] = 0.0
    top = float(np.percentile(np.abs(a), 99.9)) if a.size else 0.0
    if top > FULL_SCALES[-1]:
        raise ValidationError(f"features: field {name!r} reaches {top:.6g}, beyond every sensor full scale "
                              f"{list(FULL_SCALES)}; it is not a sensor value (intensity, colour, normal)")
    # 8-bit storage has one full scale (colours, 8-bit intensity): a dark channel with a few
    # saturated 255s must not be read as a 0-100 sensor
    scale = 255.0 if arr.dtype == np.uint8 else intensity_full_scale(np.abs(a).ravel())
    return np.clip(a / scale, -1.0, 1.0).astype(np.float32)


def feature_specs(fields: dict, names: Sequence[str], *, what: str) -> tuple[FeatureSpec, ...]:
    """The specs of ``names`` as the fields of a (training) cloud hold them.

    Examples
    --------
    >>> fields = {"intensity": np.zeros(5), "colors": np.zeros((5, 3), np.uint8)}
    >>> feature_specs(fields, ["colors", "intensity"], what="train.ply")
    (FeatureSpec(name='colors', channels=3), FeatureSpec(name='intensity', channels=1))
    >>> feature_specs(fields, ["normals"], what="train.ply")
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: train.ply: no field 'normals' for the input features (it has ['colors', 'intensity'])
    """
    missing = [n for n in names if n not in fields]
    if missing:
        raise ValidationError(f"{what}: no field {', '.join(map(repr, missing))} for the input features "
                              f"(it has {sorted(fields)})")
    return tuple(FeatureSpec(n, int(np.asarray(fields[n]).reshape(len(fields[n]), -1).shape[1])) for n in names)


def feature_matrix(fields: dict, specs: Sequence[FeatureSpec], *, what: str, n: int) -> np.ndarray | None:
    """(N, F) float32 normalised input features of a cloud's ``fields``, or None without features.

    Raises
    ------
    ValidationError
        A feature missing from ``fields`` (the message names the fields the model needs and
        those the cloud has) or of another width than the model was trained with.

    Examples
    --------
    >>> specs = (FeatureSpec("intensity", 1),)
    >>> feature_matrix({"intensity": np.array([10.0, 100.0])}, specs, what="scan", n=2).ravel().tolist()
    [0.10000000149011612, 1.0]
    >>> feature_matrix({}, specs, what="scan.ply", n=2)
    Traceback (most recent call last):
    ...
    crossdomain.core.errors.ValidationError: scan.ply: the model reads the field 'intensity' (trained with --features intensity); the cloud has no such field (it has [])
    """
    if not specs:
        return None
    missing = [s.name for s in specs if s.name not in fields]
    if missing:
        used = ",".join(s.name for s in specs)
        raise ValidationError(f"{what}: the model reads the field {', '.join(map(repr, missing))} (trained with "
                              f"--features {used}); the cloud has no such field (it has {sorted(fields)})")
    cols = []
    for s in specs:
        col = normalised_field(fields[s.name], name=s.name)
        if col.shape != (n, s.channels):
            raise ValidationError(f"{what}: field {s.name!r} has shape {col.shape}, the model was trained on "
                                  f"{s.channels} column(s) per point")
        cols.append(col)
    return np.concatenate(cols, axis=1)
