"""Rigid poses (pure numpy): :class:`Pose` (rotation, translation and velocities of a body at one
instant), :func:`rotation_matrix` and the argument checks shared by the motions of
:mod:`taichidem.geometry.motion`.

``x_world = R @ x_body + t``; the material point at world position ``p`` [m] moves at
``v + omega x (p - t)`` [m/s] (``omega`` in the world frame, [rad/s]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import checks

__all__ = ["Pose", "rotation_matrix"]

_EYE = np.eye(3)


# ----------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------
def _vec3(owner: str, field: str, value, unit: str) -> np.ndarray:
    return checks.vector(owner, field, value, unit)


def _scalar(owner: str, field: str, value, unit: str, *, allow_inf: bool = False) -> float:
    return checks.number(owner, field, value, unit, allow_inf=allow_inf)


def _positive(owner: str, field: str, value, unit: str) -> float:
    return checks.number(owner, field, value, unit, lo=0.0, lo_open=True)


def _window(owner: str, start_time, end_time) -> tuple[float, float]:
    s = _scalar(owner, "start_time", start_time, "s")
    e = _scalar(owner, "end_time", end_time, "s", allow_inf=True)
    if e == -math.inf:
        checks.fail(owner, "end_time", e, "s", "must be finite or +inf")
    if e < s:
        checks.fail(owner, "end_time", e, "s", f"must be >= start_time ({s!r} s)")
    return s, e


def _times(owner: str, times) -> np.ndarray:
    arr = np.asarray(times, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    return checks.array(owner, "times", arr, "s", shape=(None,))


def _skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices of ``w`` (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, dtype=float)
    k = np.zeros(w.shape[:-1] + (3, 3))
    k[..., 0, 1] = -w[..., 2]
    k[..., 0, 2] = w[..., 1]
    k[..., 1, 0] = w[..., 2]
    k[..., 1, 2] = -w[..., 0]
    k[..., 2, 0] = -w[..., 1]
    k[..., 2, 1] = w[..., 0]
    return k


def rotation_matrix(axis, angle) -> np.ndarray:
    """Rodrigues rotation matrix about ``axis`` (any non-zero 3-vector, normalised here).

    ``angle`` [rad] is a scalar (returns (3, 3)) or an array of shape (K,)
    (returns (K, 3, 3)). Right-handed: positive angles turn counter-clockwise
    when viewed from the tip of ``axis``.
    """
    a = _vec3("rotation_matrix", "axis", axis, "dimensionless")
    n = np.linalg.norm(a)
    if n == 0.0:
        checks.fail("rotation_matrix", "axis", [0.0, 0.0, 0.0], "-", "must be non-zero")
    a = a / n
    th = np.asarray(angle, dtype=float)
    k = _skew(a)
    s = np.sin(th)[..., None, None]
    c = np.cos(th)[..., None, None]
    return _EYE + s * k + (1.0 - c) * (k @ k)


def _rotvec_from_matrix(r: np.ndarray) -> np.ndarray:
    """Rotation vector (unit axis * angle [rad], angle in [0, pi]) of one (3, 3) rotation matrix."""
    r = np.asarray(r, dtype=float)
    cos_th = min(1.0, max(-1.0, (float(np.trace(r)) - 1.0) / 2.0))
    theta = math.acos(cos_th)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-4:
        # theta / (2 sin theta) = 1/2 + theta^2/12 + O(theta^4)
        return w * (0.5 + theta * theta / 12.0)
    if theta < math.pi - 1e-4:
        return w * (theta / (2.0 * math.sin(theta)))
    # near pi: axis from the symmetric part, sign from the antisymmetric part
    b = (r + _EYE) / 2.0
    col = int(np.argmax(np.diag(b)))
    axis = b[:, col] / math.sqrt(max(b[col, col], 1e-300))
    if np.dot(axis, w) < 0.0:
        axis = -axis
    return axis * theta


# ----------------------------------------------------------------------------
# Pose
# ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Pose:
    """Rigid pose and velocities of a body at one instant.

    Parameters
    ----------
    R : (3, 3) rotation matrix (dimensionless), body -> world.
    t : (3,) translation [m]; world position of the body origin.
    v : (3,) velocity of the body origin, ``dt/dtime`` [m/s].
    omega : (3,) angular velocity in the world frame [rad/s].

    ``x_world = R @ x_body + t``; the material point at world position ``p``
    moves at ``v + omega x (p - t)`` [m/s]. Arrays are copied and made
    read-only.
    """

    R: np.ndarray
    t: np.ndarray
    v: np.ndarray
    omega: np.ndarray

    def __post_init__(self):
        r = np.array(self.R, dtype=float)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            checks.fail('Pose', 'R', self.R, '-', 'must be a finite (3, 3) rotation matrix')
        t = _vec3("Pose", "t", self.t, "m")
        v = _vec3("Pose", "v", self.v, "m/s")
        w = _vec3("Pose", "omega", self.omega, "rad/s")
        for name, arr in (("R", r), ("t", t), ("v", v), ("omega", w)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def identity(cls) -> "Pose":
        """Identity pose at rest (R = I, t = v = omega = 0)."""
        z = np.zeros(3)
        return cls(R=_EYE, t=z, v=z, omega=z)

    def transform(self, points_body) -> np.ndarray:
        """World positions [m] of body points ``points_body`` [m], shape (..., 3)."""
        p = np.asarray(points_body, dtype=float)
        return p @ self.R.T + self.t

    def velocity_at(self, points_world) -> np.ndarray:
        """Velocity [m/s] of the body material points at world positions ``points_world`` [m], (..., 3)."""
        p = np.asarray(points_world, dtype=float)
        return self.v + np.cross(self.omega, p - self.t)

    def compose(self, inner: "Pose") -> "Pose":
        """Pose of applying ``inner`` first, then ``self`` (see :class:`MotionCompose` for the formulas)."""
        r, t, v, w = _compose_arrays(
            self.R[None], self.t[None], self.v[None], self.omega[None],
            inner.R[None], inner.t[None], inner.v[None], inner.omega[None],
        )
        return Pose(R=r[0], t=t[0], v=v[0], omega=w[0])


def _compose_arrays(ra, ta, va, wa, rb, tb, vb, wb):
    """Vectorised composition x = A(B(x)); all arrays have a leading axis K (or 1)."""
    r = ra @ rb
    ra_tb = (ra @ tb[..., None])[..., 0]
    t = ra_tb + ta
    w = wa + (ra @ wb[..., None])[..., 0]
    v = va + np.cross(wa, ra_tb) + (ra @ vb[..., None])[..., 0]
    return r, t, v, w


def _unit(owner: str, field: str, value) -> np.ndarray:
    a = _vec3(owner, field, value, "dimensionless")
    n = float(np.linalg.norm(a))
    if n == 0.0:
        checks.fail(owner, field, a.tolist(), '-', 'must be non-zero')
    return a / n
