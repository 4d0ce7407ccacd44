"""The recoater's motion in a spreading study: linear strokes appended while the run goes on (and, as
every ``geometry.Motion``, velocity-free jumps: ``Motion.add_jump``)."""
from __future__ import annotations

import numpy as np

from ..geometry.motion import Motion, rotation_matrix

__all__ = ["RecoaterMotion"]


class RecoaterMotion(Motion):
    """A motion made of linear strokes appended while the run goes on (start after settling, return
    strokes between layers). Each stroke ``(t0, t1, velocity (3,) [m/s], spin [rad/s])`` translates the
    body and spins it about ``axis`` through its moving ``center`` (a roller); before the first stroke
    and between strokes the body rests. Velocity-free jumps (:meth:`~taichidem.geometry.Motion.add_jump`,
    inherited) are added to the translation, as on every motion."""

    _applies_jumps = True          # _poses adds the jumps to the stroke displacements itself

    def __init__(self, *, center=(0.0, 0.0, 0.0), axis=(0.0, 1.0, 0.0)):
        self.center = np.asarray(center, float)
        a = np.asarray(axis, float)
        self.axis = a / np.linalg.norm(a)
        self.strokes: list[tuple[float, float, np.ndarray, float]] = []

    def add_stroke(self, *, start: float, duration: float, velocity, spin: float = 0.0):
        if duration <= 0:
            raise ValueError(f"RecoaterMotion.add_stroke: duration={duration} [s] must be > 0")
        if self.strokes and start < self.strokes[-1][1] - 1e-15:
            raise ValueError("RecoaterMotion.add_stroke: strokes must not overlap in time")
        self.strokes.append((float(start), float(start + duration), np.asarray(velocity, float), float(spin)))

    def end_time(self) -> float:
        return self.strokes[-1][1] if self.strokes else 0.0

    def _poses(self, times: np.ndarray):
        """Vectorised poses at ``times`` (K,) [s] (the base class validates and wraps them)."""
        T = np.asarray(times, float).reshape(-1)
        K = len(T)
        disp = np.zeros((K, 3))
        theta = np.zeros(K)
        v = np.zeros((K, 3))
        spin = np.zeros(K)
        for tj, dj in self.jumps:
            disp += (T >= tj)[:, None] * dj
        for t0, t1, vel, om in self.strokes:
            dt = np.clip(T - t0, 0.0, t1 - t0)
            disp += dt[:, None] * vel
            theta += om * dt
            act = (T >= t0) & (T < t1)
            v[act] = vel
            spin[act] = om
        R = rotation_matrix(self.axis, theta)                     # (K, 3, 3)
        Rc = R @ self.center                                      # (K, 3)
        t = self.center + disp - Rc
        omega = spin[:, None] * self.axis
        return R, t, v - np.cross(omega, Rc), omega
