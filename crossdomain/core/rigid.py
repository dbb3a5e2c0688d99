"""Rigid transforms ``dst_from_src``: a rotation and a translation, frozen.

A transform is named for the frames it maps between (``cam_from_world``, ``world_from_scan``) and
composes like matrices: ``cam_from_scan = cam_from_world @ world_from_scan``. A point ``p_src``
maps to ``p_dst = R @ p_src + t``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crossdomain.core.errors import ValidationError
from crossdomain.core.validation import as_array, as_points

#: Largest accepted deviation of a rotation from orthonormality, max |R^T R - I| entrywise.
#: Calibration files print matrices to about 7 significant digits (KITTI's ``R0_rect`` and
#: ``Tr_velo_to_cam`` deviate by ~1e-6); 1e-4 accepts those and still rejects a scaled or sheared
#: matrix. Accepted rotations are replaced by the nearest orthonormal matrix (SVD).
ORTHONORMAL_TOLERANCE = 1e-4


def _nearest_rotation(m: np.ndarray, name: str) -> np.ndarray:
    deviation = float(np.abs(m.T @ m - np.eye(3)).max())
    if deviation > ORTHONORMAL_TOLERANCE:
        raise ValidationError(
            f"{name}: not orthonormal (max |R^T R - I| = {deviation:.3g}, tolerance {ORTHONORMAL_TOLERANCE:g})")
    if np.linalg.det(m) < 0:
        raise ValidationError(f"{name}: a reflection (det = {np.linalg.det(m):.6f}), not a rotation")
    u, _, vt = np.linalg.svd(m)
    return u @ vt


def _axis_rotation(axis: int, angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


@dataclass(frozen=True, eq=False)
class Rigid3:
    """A rigid transform ``dst_from_src`` (rotation (3, 3) float64, translation (3,) float64).

    The rotation is checked for orthonormality (tolerance :data:`ORTHONORMAL_TOLERANCE`) and
    re-orthonormalised on construction.

    Examples
    --------
    >>> world_from_cam = Rigid3.from_rotvec([0, 0, np.pi / 2], translation=[1, 0, 0])
    >>> world_from_cam.apply(np.array([[1.0, 0, 0]])).round(12).tolist()
    [[1.0, 1.0, 0.0]]
    >>> cam_from_world = world_from_cam.inverse()
    >>> np.allclose((cam_from_world @ world_from_cam).matrix(), np.eye(4))
    True
    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        r = _nearest_rotation(as_array(self.rotation, name="rotation", shape=(3, 3)), "rotation")
        t = as_array(self.translation, name="translation", shape=(3,)).copy()
        r.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    # construction -------------------------------------------------------------------------
    @classmethod
    def identity(cls) -> "Rigid3":
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, matrix: Any, *, name: str = "matrix") -> "Rigid3":
        """From a (4, 4) homogeneous or (3, 4) ``[R | t]`` matrix."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape == (4, 4):
            if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
                raise ValidationError(f"{name}: last row of a rigid 4x4 must be [0, 0, 0, 1], got {m[3].tolist()}")
        elif m.shape != (3, 4):
            raise ValidationError(f"{name}: expected shape (4, 4) or (3, 4), got {m.shape}")
        if not np.isfinite(m).all():
            raise ValidationError(f"{name}: contains NaN or inf")
        return cls(_checked(m[:3, :3], name), m[:3, 3])

    @classmethod
    def from_quaternion(cls, quaternion_wxyz: Any, translation: Any = (0, 0, 0)) -> "Rigid3":
        """From a unit quaternion in COLMAP's (w, x, y, z) order (normalised here)."""
        q = as_array(quaternion_wxyz, name="quaternion_wxyz", shape=(4,))
        n = np.linalg.norm(q)
        if n < 1e-12:
            raise ValidationError("quaternion_wxyz: zero quaternion")
        w, x, y, z = q / n
        r = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])
        return cls(r, translation)

    @classmethod
    def from_rotvec(cls, rotvec: Any, translation: Any = (0, 0, 0)) -> "Rigid3":
        """From a rotation vector (axis * angle in radians, OpenCV's ``rvec``)."""
        v = as_array(rotvec, name="rotvec", shape=(3,))
        theta = np.linalg.norm(v)
        if theta < 1e-15:
            return cls(np.eye(3), translation)
        k = v / theta
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        r = np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * (kx @ kx)
        return cls(r, translation)

    @classmethod
    def from_euler_zyx(cls, angle_z_rad: float, angle_y_rad: float, angle_x_rad: float,
                       translation: Any = (0, 0, 0)) -> "Rigid3":
        """From the chain ``R = Rz(angle_z) @ Ry(angle_y) @ Rx(angle_x)``, angles in radians.

        This is the chain of the GPCP paper (its matrices are labelled θx, θy, θz from the left
        but the left one rotates about z and the right one about x: the matrices are what counts).
        """
        r = _axis_rotation(2, angle_z_rad) @ _axis_rotation(1, angle_y_rad) @ _axis_rotation(0, angle_x_rad)
        return cls(r, translation)

    # views --------------------------------------------------------------------------------
    def matrix(self) -> np.ndarray:
        """(4, 4) float64 homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def quaternion_wxyz(self) -> np.ndarray:
        """(4,) unit quaternion (w, x, y, z) with w >= 0."""
        r = self.rotation
        # Shepperd's method: pick the largest diagonal term for numerical stability.
        tr = np.trace(r)
        cands = np.array([tr, r[0, 0], r[1, 1], r[2, 2]])
        i = int(np.argmax(cands))
        if i == 0:
            s = 2 * np.sqrt(1 + tr)
            q = [s / 4, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        elif i == 1:
            s = 2 * np.sqrt(1 + r[0, 0] - r[1, 1] - r[2, 2])
            q = [(r[2, 1] - r[1, 2]) / s, s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        elif i == 2:
            s = 2 * np.sqrt(1 + r[1, 1] - r[0, 0] - r[2, 2])
            q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s]
        else:
            s = 2 * np.sqrt(1 + r[2, 2] - r[0, 0] - r[1, 1])
            q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4]
        q = np.asarray(q)
        return q if q[0] >= 0 else -q

    def rotvec(self) -> np.ndarray:
        """(3,) rotation vector (axis * angle in radians)."""
        q = self.quaternion_wxyz()
        s = np.linalg.norm(q[1:])
        if s < 1e-15:
            return np.zeros(3)
        angle = 2 * np.arctan2(s, q[0])
        return q[1:] / s * angle

    @property
    def center(self) -> np.ndarray:
        """(3,) origin of the source frame expressed in the destination frame's inverse, i.e.
        for ``cam_from_world`` the camera centre in world coordinates: ``-R^T t``."""
        return -self.rotation.T @ self.translation

    # algebra ------------------------------------------------------------------------------
    def inverse(self) -> "Rigid3":
        """``src_from_dst``."""
        rt = self.rotation.T
        return Rigid3(rt, -rt @ self.translation)

    def __matmul__(self, other: "Rigid3") -> "Rigid3":
        """Composition: ``(a_from_b @ b_from_c)`` is ``a_from_c``."""
        if not isinstance(other, Rigid3):
            return NotImplemented
        return Rigid3(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def apply(self, points: Any) -> np.ndarray:
        """Map (N, 3) points from the source frame into the destination frame (float64)."""
        p = as_points(points, name="points")
        return p @ self.rotation.T + self.translation

    def apply_direction(self, vectors: Any) -> np.ndarray:
        """Rotate (N, 3) direction vectors (normals); no translation."""
        v = as_points(vectors, name="vectors")
        return v @ self.rotation.T

    def allclose(self, other: "Rigid3", *, atol: float = 1e-9) -> bool:
        return bool(np.allclose(self.matrix(), other.matrix(), atol=atol))

    def to_dict(self) -> dict:
        return {"rotation": self.rotation.tolist(), "translation": self.translation.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Rigid3":
        if not isinstance(d, dict):
            raise ValidationError(f"transform: expected a mapping, got {type(d).__name__}")
        if "matrix" in d:
            return cls.from_matrix(d["matrix"])
        try:
            return cls(d["rotation"], d["translation"])
        except KeyError as exc:
            raise ValidationError(f"transform: missing key {exc}; expected 'rotation' and 'translation' or 'matrix'") from None

    def __repr__(self) -> str:
        return f"Rigid3(rotvec={np.round(self.rotvec(), 6).tolist()}, translation={np.round(self.translation, 6).tolist()})"


def _checked(r: np.ndarray, name: str) -> np.ndarray:
    _nearest_rotation(r, f"{name} rotation")
    return r
