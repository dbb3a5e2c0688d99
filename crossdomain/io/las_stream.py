"""Stream a LAS/LAZ file through, chunk by chunk, adding per-point fields: output of any size in
the memory of one chunk.

The output keeps the input's point records as they are (every standard and extra dimension,
raw: no rescaling, no colour conversion), its version, point format, scales, offsets, global
encoding (GPS time type), VLRs and EVLRs (not a COPC input's octree records: the output is a
plain LAS/LAZ in the input's point order), and adds each new field as an extra dimension of
its dtype (an existing extra dimension of that name is overwritten). With a ``class_map`` the
``labels`` field also sets the ASPRS classification
(:meth:`~crossdomain.core.classmap.ClassMap.to_asprs`) and the input's classification is kept
in the extra dimension ``classification_in``, as :func:`~crossdomain.io.las.write_las` does. The file is written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.io.atomic import write_atomic

_CLASS_IN = "classification_in"


def _extra_type(dim) -> str:
    base = dim.dtype.base if dim.dtype.subdtype else dim.dtype
    code = base.str.lstrip("<>|=")
    return f"{dim.num_elements}{code}" if dim.num_elements > 1 else code


def stream_las_fields(source: str | os.PathLike, target: str | os.PathLike,
                      chunks: Iterable[Mapping[str, np.ndarray]], *, fields: Mapping[str, str],
                      class_map: ClassMap | None = None, chunk_points: int = 1_000_000) -> Path:
    """Copy ``source`` to ``target`` (LAZ when it ends in ``.laz``) adding ``fields``.

    Parameters
    ----------
    source : LAS/LAZ file, read ``chunk_points`` points at a time.
    target : output path.
    chunks : per chunk of ``chunk_points`` input points, in order, a mapping field name ->
        (n,) array of that chunk's values.
    fields : field name -> numpy dtype string of its extra dimension (``{"labels": "i4"}``).
    class_map : with a ``labels`` field, sets the ASPRS classification (module docstring).

    Examples
    --------
    >>> import tempfile
    >>> from crossdomain.core import PointCloud
    >>> from crossdomain.io import read_cloud, write_cloud
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = write_cloud(PointCloud(np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)]), d / "in.las")
    >>> parts = [{"labels": np.array([1, 1, 0], np.int32)}, {"labels": np.array([2, -1], np.int32)}]
    >>> _ = stream_las_fields(d / "in.las", d / "out.laz", parts, fields={"labels": "i4"}, chunk_points=3)
    >>> read_cloud(d / "out.laz").fields["labels"].tolist()
    [1, 1, 0, 2, -1]
    """
    import laspy

    from crossdomain.io.las import _dimension_range, _template_header, refuse_copc_target

    refuse_copc_target(target, "target")
    source, target = Path(source), Path(target)
    try:
        reader = laspy.open(str(source))
    except Exception as exc:  # laspy and lazrs raise their own types for bad bytes
        raise FileFormatError(f"{source}: not a readable LAS/LAZ file ({type(exc).__name__}: {exc})") from None
    with reader:
        src = reader.header
        header = _template_header(source, colors=False, gps_time=False)
        extra = list(src.point_format.extra_dimensions)
        have = {d.name for d in extra}
        params = [laspy.ExtraBytesParams(d.name, _extra_type(d), d.description or "", d.offsets, d.scales)
                  for d in extra]
        new = dict(fields)
        if class_map is not None and "labels" in new and _CLASS_IN not in have:
            new[_CLASS_IN] = "u1"
        params += [laspy.ExtraBytesParams(name, dtype) for name, dtype in new.items() if name not in have]
        header.add_extra_dims(params)
        copied = list(src.point_format.dtype().names)
        cls_dim = header.point_format.dimension_by_name("classification")
        cls_range = _dimension_range(cls_dim)

        def write(tmp: Path) -> None:
            with laspy.open(str(tmp), mode="w", header=header, do_compress=target.suffix.lower() == ".laz") as w:
                n_chunks = 0
                parts = iter(chunks)
                for pts in reader.chunk_iterator(chunk_points):
                    try:
                        values = next(parts)
                    except StopIteration:
                        raise ValidationError(f"chunks: ended before {source}'s points did") from None
                    n = len(pts)
                    out = laspy.ScaleAwarePointRecord.zeros(n, header=header)
                    for name in copied:   # the input's raw record fields (bit fields packed as they are)
                        out.array[name] = pts.array[name]
                    for name in fields:
                        v = np.asarray(values[name])
                        if v.shape[0] != n:
                            raise ValidationError(f"chunks: field {name!r} of chunk {n_chunks} holds {v.shape[0]} "
                                                  f"values, the chunk {n} points")
                        out[name] = v
                    if class_map is not None and "labels" in fields:
                        if _CLASS_IN in new:
                            out[_CLASS_IN] = np.asarray(pts["classification"]).astype(np.uint8)
                        codes = class_map.to_asprs(np.asarray(values["labels"]))
                        if codes.size and (codes.min() < cls_range[0] or codes.max() > cls_range[1]):
                            raise ValidationError(f"class_map: ASPRS codes {codes.min()}..{codes.max()} do not fit "
                                                  f"the classification of point format {header.point_format.id}")
                        out["classification"] = codes
                    w.write_points(out)
                    n_chunks += 1
                if header.evlrs:   # after the points: a LAS 1.4 CRS in an EVLR, waveforms, ...
                    w.write_evlrs(header.evlrs)
        return write_atomic(target, write)


__all__ = ["stream_las_fields"]
