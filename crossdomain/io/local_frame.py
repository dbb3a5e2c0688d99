"""The local metric frame of a georeferenced cloud (for the lane pipeline), and the way back.

Geographic input (a cloud whose CRS is geographic: longitude, latitude in degrees, height in
metres, as :func:`crossdomain.io.read_cloud` gives for ``lat lon alt`` text columns read with
``crs="EPSG:4326"``) goes to a local east-north-up frame whose origin is the mean position
(pyproj: geodetic -> geocentric -> topocentric on WGS 84), as the paper does with its "local
Cartesian coordinate based on the average position of all cloud points". The same pyproj
pipeline, run backwards, takes every result back to longitude / latitude / height.

Metric input (a projected CRS such as UTM, or none) is only shifted by its mean, so float64
survey coordinates (northings ~5e6 m) keep their millimetres in the float32 kernels; results go
back by adding the shift, in the input's CRS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.validation import as_points


def _is_geographic(crs: str | None) -> bool:
    if crs is None:
        return False
    from crossdomain.io._crs import parse
    return bool(parse(crs).is_geographic)


@dataclass(frozen=True)
class LocalFrame:
    """Input coordinates <-> the local metric frame of a lane run.

    Attributes
    ----------
    origin : (3,) float64; geographic: (lon deg, lat deg, height m) of the ENU origin; metric:
        the shift subtracted from the input coordinates.
    geographic : True for an east-north-up frame around ``origin``.
    crs : the input's CRS (``"EPSG:4326"`` for geographic text input), or None.

    Examples
    --------
    >>> frame = LocalFrame(np.array([7.1, 50.7, 60.0]), geographic=True, crs="EPSG:4326")
    >>> enu = frame.to_local(np.array([[7.1, 50.7, 60.0], [7.1, 50.70001, 60.0]]))
    >>> (np.round(enu, 3) + 0.0).tolist()
    [[0.0, 0.0, 0.0], [0.0, 1.112, 0.0]]
    >>> np.allclose(frame.from_local(enu), [[7.1, 50.7, 60.0], [7.1, 50.70001, 60.0]], atol=1e-9)
    True
    """

    origin: np.ndarray
    geographic: bool = False
    crs: str | None = None

    def _pipeline(self) -> Any:
        import pyproj

        lon, lat, h = (float(v) for v in self.origin)
        return pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lon_0={lon!r} +lat_0={lat!r} +h_0={h!r}")

    def to_local(self, xyz: Any) -> np.ndarray:
        """(N, 3) input coordinates -> (N, 3) float64 local metres (east, north, up when geographic)."""
        xyz = as_points(xyz, name="xyz")
        if not self.geographic:
            return xyz - self.origin
        e, n, u = self._pipeline().transform(xyz[:, 0], xyz[:, 1], xyz[:, 2])
        return np.column_stack([e, n, u]).astype(np.float64)

    def from_local(self, local: Any) -> np.ndarray:
        """(N, 3) local metres -> (N, 3) float64 input coordinates (lon, lat, height when geographic)."""
        local = as_points(local, name="local")
        if not self.geographic:
            return local + self.origin
        lon, lat, h = self._pipeline().transform(local[:, 0], local[:, 1], local[:, 2], direction="INVERSE")
        return np.column_stack([lon, lat, h]).astype(np.float64)

    def to_dict(self) -> dict:
        kind = "enu" if self.geographic else "shift"
        return {"kind": kind, "origin": [float(v) for v in self.origin], "crs": self.crs}


def local_frame(cloud: PointCloud) -> LocalFrame:
    """The frame of ``cloud``: ENU around its mean position when its CRS is geographic, else a shift
    by its mean (zeros for an empty cloud).

    Examples
    --------
    >>> local_frame(PointCloud([[10.0, 20.0, 1.0], [12.0, 20.0, 3.0]])).origin.tolist()
    [11.0, 20.0, 2.0]
    """
    origin = cloud.xyz.mean(axis=0) if len(cloud) else np.zeros(3)
    return LocalFrame(np.asarray(origin, np.float64), geographic=_is_geographic(cloud.crs), crs=cloud.crs)
