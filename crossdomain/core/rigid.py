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
#: Calibration files print matrices to about 7 significant digits: KITTI's ``R0_rect`` and
#: ``Tr_velo_to_cam`` (object frame 000008) deviate by 5.5e-8 and 8.2e-8, Redwood ``.log`` poses
#: printed to 6 digits by ~1e-6. 1e-4 accepts those with a wide margin and still rejects a matrix
#: scaled by 1.0001 (deviation 2e-4) or sheared. Accepted rotations are replaced by the nearest
#: orthonormal matrix (SVD, the orthogonal polar factor), so every stored rotation is orthonormal
#: to machine precision.
ORTHONORMAL_TOLERANCE = 1e-4


def _nearest_rotation(m: np.ndarray, name: str) -> np.ndarray:
    """Check ``m`` (3, 3) finite float64 and return the nearest rotation (raise if it is none)."""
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

    Parameters
    ----------
    rotation : (3, 3) array-like, converted to float64; orthonormal with det +1.
    translation : (3,) array-like, converted to float64, in the destination frame's units.

    Raises
    ------
    ValidationError
        Wrong shape, NaN or inf, a rotation that is not orthonormal or is a reflection.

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

    # NumPy must not try to broadcast ``array @ rigid``: defer to Python's TypeError instead.
    __array_ufunc__ = None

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
        """The identity transform (a frame to itself)."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, matrix: Any, *, name: str = "matrix") -> "Rigid3":
        """From a (4, 4) homogeneous or (3, 4) ``[R | t]`` matrix.

        ``name`` is the argument name used in error messages (``"Tr_velo_to_cam"``, ...).

        Examples
        --------
        >>> Rigid3.from_matrix([[1, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0]]).translation.tolist()
        [2.0, 0.0, 0.0]
        >>> Rigid3.from_matrix(np.diag([2.0, 2.0, 2.0, 1.0]), name="cam_from_world")
        Traceback (most recent call last):
        ...
        crossdomain.core.errors.ValidationError: cam_from_world rotation: not orthonormal (max |R^T R - I| = 3, tolerance 0.0001)
        """
        try:
            m = np.asarray(matrix, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValidationError(f"{name}: cannot convert to a float64 matrix ({exc})") from None
        if m.shape not in ((4, 4), (3, 4)):
            raise ValidationError(f"{name}: expected shape (4, 4) or (3, 4), got {m.shape}")
        if not np.isfinite(m).all():
            raise ValidationError(f"{name}: contains NaN or inf")
        if m.shape == (4, 4) and not np.allclose(m[3], [0, 0, 0, 1], rtol=0, atol=1e-9):
            raise ValidationError(f"{name}: last row of a rigid 4x4 must be [0, 0, 0, 1], got {m[3].tolist()}")
        return cls(_nearest_rotation(m[:3, :3], f"{name} rotation"), m[:3, 3])

    @classmethod
    def from_quaternion(cls, quaternion_wxyz: Any, translation: Any = (0, 0, 0)) -> "Rigid3":
        """From a quaternion in COLMAP's ``images.txt`` order (w, x, y, z), normalised here.

        pycolmap's ``Rotation3d.quat`` (and Eigen, SciPy) use (x, y, z, w): reorder those with
        ``np.roll(q_xyzw, 1)``.

        Examples
        --------
        >>> r = Rigid3.from_quaternion([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # 90 deg about z
        >>> r.apply([[1.0, 0.0, 0.0]]).round(12).tolist()
        [[0.0, 1.0, 0.0]]
        """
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
        """From a rotation vector (axis * angle in radians, OpenCV's ``rvec``).

        Examples
        --------
        >>> Rigid3.from_rotvec([0, 0, np.pi / 2]).rotation.round(12).tolist()
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        """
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
        The right-most rotation acts first: about x, then y, then z (extrinsic x-y-z, or
        intrinsic z-y'-x'', SciPy's ``Rotation.from_euler("ZYX", [z, y, x])``).

        Examples
        --------
        >>> r = Rigid3.from_euler_zyx(0.3, -0.2, 0.1)
        >>> np.round(r.euler_zyx(), 12).tolist()
        [0.3, -0.2, 0.1]
        """
        for name, v in (("angle_z_rad", angle_z_rad), ("angle_y_rad", angle_y_rad), ("angle_x_rad", angle_x_rad)):
            if not np.isfinite(float(v)):
                raise ValidationError(f"{name}: expected a finite angle in radians, got {v}")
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

    def euler_zyx(self) -> np.ndarray:
        """(3,) angles (z, y, x) in radians of :meth:`from_euler_zyx`, y in [-pi/2, pi/2].

        At gimbal lock (|y| = pi/2) only z - x (or z + x) is defined; x is then set to 0.
        """
        r = self.rotation
        sy = -r[2, 0]
        y = float(np.arcsin(np.clip(sy, -1.0, 1.0)))
        if abs(sy) < 1 - 1e-12:
            z = float(np.arctan2(r[1, 0], r[0, 0]))
            x = float(np.arctan2(r[2, 1], r[2, 2]))
        else:
            x = 0.0
            z = float(np.arctan2(-r[0, 1], r[1, 1]))
        return np.array([z, y, x])

    def rotvec(self) -> np.ndarray:
        """(3,) rotation vector (axis * angle in radians), angle in [0, pi]."""
        q = self.quaternion_wxyz()
        s = np.linalg.norm(q[1:])
        if s < 1e-15:
            return np.zeros(3)
        angle = 2 * np.arctan2(s, q[0])
        return q[1:] / s * angle

    @property
    def center(self) -> np.ndarray:
        """(3,) origin of the destination frame in source coordinates, ``-R^T t``.

        For ``cam_from_world`` it is the camera centre in the world (pycolmap's
        ``tgt_origin_in_src``).

        Examples
        --------
        >>> Rigid3(np.eye(3), [1.0, 2.0, 5.0]).center.tolist()
        [-1.0, -2.0, -5.0]
        """
        return -self.rotation.T @ self.translation

    # algebra ------------------------------------------------------------------------------
    def inverse(self) -> "Rigid3":
        """``src_from_dst``."""
        rt = self.rotation.T
        return Rigid3(rt, -rt @ self.translation)

    def __matmul__(self, other: "Rigid3") -> "Rigid3":
        """Composition: ``(a_from_b @ b_from_c)`` is ``a_from_c``."""
        if not isinstance(other, Rigid3):
            if isinstance(other, np.ndarray):
                raise TypeError("Rigid3 @ ndarray: use rigid.apply(points) for (N, 3) points "
                                "or Rigid3.from_matrix(m) for a 4x4 matrix")
            return NotImplemented
        return Rigid3(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def apply(self, points: Any) -> np.ndarray:
        """Map (N, 3) points from the source frame into the destination frame, (N, 3) float64.

        Raises ``ValidationError`` for a wrong shape or NaN / inf coordinates.
        """
        p = as_points(points, name="points")
        return p @ self.rotation.T + self.translation

    def apply_direction(self, vectors: Any) -> np.ndarray:
        """Rotate (N, 3) direction vectors (normals); no translation."""
        v = as_points(vectors, name="vectors")
        return v @ self.rotation.T

    def allclose(self, other: "Rigid3", *, atol: float = 1e-9) -> bool:
        """Whether both 4x4 matrices agree entrywise within ``atol``."""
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

