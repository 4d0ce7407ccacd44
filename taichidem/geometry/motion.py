"""Prescribed rigid-body motion of walls (pure numpy, no Taichi).

A :class:`Pose` maps body coordinates to world coordinates,
``x_world = R @ x_body + t``, and carries the velocities needed by the contact
code: ``v`` [m/s] is ``dt/dtime`` (the velocity of the body origin) and
``omega`` [rad/s] is the angular velocity in the world frame, so that the
velocity of the body material point that sits at world position ``p`` [m] is::

    u(p) = v + omega x (p - t)

A :class:`Motion` is a function of time [s] returning a :class:`Pose`;
:meth:`Motion.poses` evaluates a whole block of times at once (shapes
``(K, 3, 3)``, ``(K, 3)``, ``(K, 3)``, ``(K, 3)``) so the engine can precompute
many steps with one call.

Any motion can also be given velocity-free jumps while a run goes on
(:meth:`Motion.add_jump`): from its time on, a jump adds its displacement to
the translation ``t`` and leaves ``v`` and ``omega`` as they were, so contacts
see the body at its new place and never a huge speed. That is how a wall is
moved out of the way (a gate lifted off a settled heap) or put back without
a new engine (``Simulation.remove_wall``/``add_wall`` recompile).

Sign conventions
----------------
* Rotations are right-handed about their (unit-normalised) axis: a positive
  ``angular_velocity`` about ``+y`` turns ``+z`` towards ``+x``.
* A roller with its axis along ``+y`` that traverses in ``+x`` at speed
  ``V_s`` [m/s] and spins at signed ``angular_velocity`` ``w`` [rad/s] about
  ``+y`` has, at its lowest point (the contact with the bed), the surface
  velocity ``V_s - w R`` along ``x``. ``w = +V_s / R`` is rolling without slip;
  *counter-rotation* (the recoater case of the Al2O3 roller-spreading paper, surface at the bottom
  moving forward, against the powder) is ``w < 0``, giving ``V_s + |w| R``.
  :func:`roller_motion` follows this convention.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from .. import checks
from .pose import (_EYE, Pose, _compose_arrays, _positive, _rotvec_from_matrix, _scalar, _skew,  # noqa: F401
                   _times, _unit, _vec3, _window, rotation_matrix)

__all__ = [
    "Pose",
    "Motion",
    "MotionStatic",
    "MotionLinear",
    "MotionRotation",
    "MotionCompose",
    "MotionSequence",
    "MotionFunction",
    "return_stroke",
    "roller_motion",
    "rotation_matrix",
]


# ----------------------------------------------------------------------------
# Motion base class
# ----------------------------------------------------------------------------
class Motion:
    """Prescribed rigid motion: a function of time [s] returning a :class:`Pose`.

    Subclasses implement :meth:`_poses` (vectorised); :meth:`pose` and
    :meth:`poses` validate the times and wrap the result.
    """

    #: ``True`` in a subclass whose :meth:`_poses` adds :attr:`jumps` itself (``spreading.RecoaterMotion``)
    _applies_jumps = False

    @property
    def jumps(self) -> list:
        """The velocity-free jumps of this motion, in the order added: ``[(time [s], displacement (3,) [m]),
        ...]`` (see :meth:`add_jump`)."""
        return self.__dict__.setdefault("_jumps", [])

    @jumps.setter
    def jumps(self, value) -> None:
        self.__dict__["_jumps"] = list(value)

    def add_jump(self, *, time: float, displacement) -> None:
        """Move the body by ``displacement`` (3,) [m], in the world frame, at ``time`` [s] without a
        velocity: for every time >= ``time`` the translation is ``t + displacement`` and ``v``, ``omega``
        are unchanged. Jumps add up; a jump may be added while the run goes on (a wall taken out of the
        way, or put back: ``add_jump(time=sim.time, displacement=[0, 0, lift])``; a wall built without a
        motion first needs one, ``Simulation.set_wall_motion(name, MotionStatic())``). The forces of the
        current step are those of the old pose: the jump acts from the next step's forces on."""
        o = f"{type(self).__name__}.add_jump"
        tj = _scalar(o, "time", time, "s")
        d = _vec3(o, "displacement", displacement, "m")
        self.jumps.append((tj, d))

    def _jump_offsets(self, times: np.ndarray) -> np.ndarray:
        """Sum [m] of the displacements of the jumps at or before each of ``times`` (K,) [s], shape (K, 3)."""
        disp = np.zeros((times.shape[0], 3))
        for tj, dj in self.jumps:
            disp += (times >= tj)[:, None] * dj
        return disp

    def _poses_at(self, times: np.ndarray):
        """:meth:`_poses` with this motion's jumps applied (what every caller of a motion evaluates)."""
        out = self._poses(times)
        if not self.jumps or self._applies_jumps:
            return out
        r, t, v, w = out
        return r, t + self._jump_offsets(times), v, w

    def pose(self, time: float) -> Pose:
        """Pose at ``time`` [s] (finite)."""
        t = _scalar(type(self).__name__, "time", time, "s")
        r, tt, v, w = self._poses_at(np.array([t]))
        return Pose(R=r[0], t=tt[0], v=v[0], omega=w[0])

    def poses(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised poses at ``times`` [s], shape (K,).

        Returns ``(R (K, 3, 3), t (K, 3) [m], v (K, 3) [m/s], omega (K, 3) [rad/s])``,
        fresh float64 arrays (C-contiguous).
        """
        tt = _times(type(self).__name__, times)
        out = self._poses_at(tt)
        return tuple(np.ascontiguousarray(a, dtype=float) for a in out)  # type: ignore[return-value]

    def max_point_speed(self, times, *, radius: float) -> float:
        """Upper bound [m/s] on the speed of any body point within ``radius`` [m] of the body origin.

        Evaluated at ``times`` [s]: ``max_k (|v_k| + |omega_k| * radius)``. Useful
        to size a neighbour-list skin for a moving wall.
        """
        rad = _scalar(type(self).__name__, "radius", radius, "m")
        if rad < 0.0:
            checks.fail(type(self).__name__, "radius", rad, "m", "must be >= 0")
        _, _, v, w = self.poses(times)
        return float(np.max(np.linalg.norm(v, axis=1) + np.linalg.norm(w, axis=1) * rad))

    def __mul__(self, inner: "Motion") -> "MotionCompose":
        """``outer * inner`` is :class:`MotionCompose` (``inner`` applied first)."""
        if not isinstance(inner, Motion):
            return NotImplemented
        return MotionCompose(self, inner)

    def _poses(self, times: np.ndarray):  # pragma: no cover - abstract
        raise NotImplementedError


def _rest(k: int, r=None, t=None):
    rr = np.broadcast_to(_EYE if r is None else r, (k, 3, 3)).copy()
    tt = np.broadcast_to(np.zeros(3) if t is None else t, (k, 3)).copy()
    return rr, tt, np.zeros((k, 3)), np.zeros((k, 3))


class MotionStatic(Motion):
    """A fixed pose (identity by default).

    Parameters
    ----------
    rotation : optional (3, 3) rotation matrix (dimensionless), body -> world.
    translation : optional (3,) world position of the body origin [m].

    ``v = omega = 0`` at all times. With options it places a body-frame mesh in
    the world, e.g. ``motion * MotionStatic(translation=c)``.
    """

    def __init__(self, *, rotation=None, translation=None):
        if rotation is None:
            r = _EYE.copy()
        else:
            r = np.array(rotation, dtype=float)
            if r.shape != (3, 3) or not np.all(np.isfinite(r)):
                checks.fail('MotionStatic', 'rotation', rotation, '-', 'must be a finite (3, 3) matrix')
            if not np.allclose(r.T @ r, _EYE, atol=1e-9) or np.linalg.det(r) < 0:
                checks.fail('MotionStatic', 'rotation', r.tolist(), '-', 'must be a proper rotation matrix')
        self.rotation = r
        self.translation = np.zeros(3) if translation is None else _vec3("MotionStatic", "translation", translation, "m")

    def _poses(self, times):
        return _rest(times.shape[0], self.rotation, self.translation)

    def __repr__(self):
        return f"MotionStatic(translation={self.translation.tolist()})"


class MotionLinear(Motion):
    """Constant-velocity translation inside a time window.

    Parameters
    ----------
    velocity : (3,) [m/s].
    start_time, end_time : window [s]; ``end_time`` may be ``inf``.

    ``t(time) = velocity * clamp(time - start_time, 0, end_time - start_time)`` [m];
    ``v = velocity`` for ``start_time <= time < end_time`` and 0 otherwise; ``R = I``.
    """

    def __init__(self, velocity, *, start_time: float = 0.0, end_time: float = math.inf):
        self.velocity = _vec3("MotionLinear", "velocity", velocity, "m/s")
        self.start_time, self.end_time = _window("MotionLinear", start_time, end_time)

    @classmethod
    def stroke(cls, distance: float, speed: float, *, start_time: float = 0.0, direction=(1.0, 0.0, 0.0)) -> "MotionLinear":
        """Move ``distance`` [m] at ``speed`` [m/s] along ``direction`` (normalised), starting at ``start_time`` [s], then stop."""
        d = _scalar("MotionLinear.stroke", "distance", distance, "m")
        s = _scalar("MotionLinear.stroke", "speed", speed, "m/s")
        if d <= 0.0:
            checks.fail('MotionLinear.stroke', 'distance', d, 'm', 'must be > 0')
        if s <= 0.0:
            checks.fail('MotionLinear.stroke', 'speed', s, 'm/s', 'must be > 0')
        u = _unit("MotionLinear.stroke", "direction", direction)
        st = _scalar("MotionLinear.stroke", "start_time", start_time, "s")
        return cls(u * s, start_time=st, end_time=st + d / s)

    def _poses(self, times):
        k = times.shape[0]
        tau = np.clip(times - self.start_time, 0.0, self.end_time - self.start_time)
        inside = (times >= self.start_time) & (times < self.end_time)
        r = np.broadcast_to(_EYE, (k, 3, 3)).copy()
        t = tau[:, None] * self.velocity
        v = np.where(inside[:, None], self.velocity, 0.0)
        return r, t, v, np.zeros((k, 3))

    def __repr__(self):
        return f"MotionLinear(velocity={self.velocity.tolist()}, start_time={self.start_time}, end_time={self.end_time})"


class MotionRotation(Motion):
    """Constant-rate rotation about a fixed world axis inside a time window.

    Parameters
    ----------
    axis : (3,) direction (dimensionless, normalised here; must be non-zero).
    center : (3,) a world point on the axis [m] (world position at time 0 of
        the motion, i.e. at segment start inside a :class:`MotionSequence`).
    angular_velocity : signed rate about ``axis`` [rad/s] (right-handed).
    start_time, end_time : window [s]; ``end_time`` may be ``inf``.

    Angle ``theta = angular_velocity * clamp(time - start_time, 0, end_time - start_time)``
    [rad]; ``R`` by Rodrigues, ``t = c - R c``; ``omega = angular_velocity * axis``
    inside ``[start_time, end_time)`` else 0; ``v = -omega x (R c)`` so the
    point at ``center`` stays fixed.
    """

    def __init__(self, axis, center, angular_velocity: float, *, start_time: float = 0.0, end_time: float = math.inf):
        self.axis = _unit("MotionRotation", "axis", axis)
        self.center = _vec3("MotionRotation", "center", center, "m")
        self.angular_velocity = _scalar("MotionRotation", "angular_velocity", angular_velocity, "rad/s")
        self.start_time, self.end_time = _window("MotionRotation", start_time, end_time)

    def _poses(self, times):
        tau = np.clip(times - self.start_time, 0.0, self.end_time - self.start_time)
        inside = (times >= self.start_time) & (times < self.end_time)
        r = rotation_matrix(self.axis, self.angular_velocity * tau)
        rc = r @ self.center
        t = self.center - rc
        w = np.where(inside[:, None], self.angular_velocity * self.axis, 0.0)
        v = -np.cross(w, rc)
        return r, t, v, w

    def __repr__(self):
        return (f"MotionRotation(axis={self.axis.tolist()}, center={self.center.tolist()}, "
                f"angular_velocity={self.angular_velocity}, start_time={self.start_time}, end_time={self.end_time})")


class MotionCompose(Motion):
    """Composition: apply ``inner`` first, then ``outer`` (also ``outer * inner``).

    With A = outer and B = inner at the same time::

        R = R_a R_b,  t = R_a t_b + t_a,
        omega = omega_a + R_a omega_b,
        v = v_a + omega_a x (R_a t_b) + R_a v_b.

    Example (roller translating while counter-rotating, see :func:`roller_motion`):
    ``MotionCompose(MotionLinear((V, 0, 0)), MotionRotation((0, 1, 0), c, -w))``.
    """

    def __init__(self, outer: Motion, inner: Motion):
        for name, m in (("outer", outer), ("inner", inner)):
            if not isinstance(m, Motion):
                checks.fail('MotionCompose', name, m, None, 'must be a Motion')
        self.outer = outer
        self.inner = inner

    def _poses(self, times):
        a = self.outer._poses_at(times)
        b = self.inner._poses_at(times)
        return _compose_arrays(*a, *b)

    def __repr__(self):
        return f"MotionCompose({self.outer!r}, {self.inner!r})"


class MotionSequence(Motion):
    """Piecewise motion: ``[(motion, duration [s]), ...]`` played one after the other.

    Segment k starts at ``T_k = sum(duration_0..k-1)``. Inside it the pose is
    ``motion_k.pose(time - T_k)`` composed (as outer) onto ``P_k``, the pose
    reached at the end of the previous segments (held at rest), so position is
    continuous across segments while velocities may jump. Each segment's motion
    is thus expressed in the world frame relative to the pose at segment start
    (e.g. a :class:`MotionRotation` centre is the world axis position at segment
    start). Segments are half-open ``[T_k, T_k + duration_k)``. Times before 0 are
    evaluated in segment 0 at negative local time. After the last segment the
    pose holds with ``v = omega = 0``. Only the last duration may be ``inf``.

    With ``repeat=True`` the sequence restarts every cycle ``T = sum(durations)``
    from the pose reached at the end of the previous cycle (``P_cycle^n`` after n
    cycles), so a stroke-and-return cycle repeats in place.
    """

    def __init__(self, segments: Sequence[tuple[Motion, float]], *, repeat: bool = False):
        segs = list(segments)
        if not segs:
            checks.fail("MotionSequence", "segments", [], None, "must not be empty")
        motions: list[Motion] = []
        durations: list[float] = []
        for i, seg in enumerate(segs):
            try:
                m, d = seg
            except (TypeError, ValueError):
                checks.fail('MotionSequence', f"segments[{i}]", seg, None, 'must be (motion, duration [s])')
            if not isinstance(m, Motion):
                checks.fail("MotionSequence", f"segments[{i}] motion", m, None, "must be a Motion")
            last = i == len(segs) - 1
            dd = _scalar("MotionSequence", f"segments[{i}] duration", d, "s", allow_inf=last)
            if dd <= 0.0:
                checks.fail("MotionSequence", f"segments[{i}] duration", dd, "s", "must be > 0")
            motions.append(m)
            durations.append(dd)
        self.repeat = bool(repeat)
        self.motions = motions
        self.durations = np.array(durations)
        if self.repeat and not np.isfinite(self.durations.sum()):
            checks.fail("MotionSequence", "repeat", True, None, "needs finite durations; a segment lasts inf s")
        self.starts = np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])
        self.total_duration = float(self.durations.sum())
        self._start_key = None
        self._start_poses()

    def _start_poses(self) -> None:
        """The start poses P_k (rest), k = 0..n (P_n = end of the cycle), evaluated again when a
        segment's motion has been given a jump since (:meth:`Motion.add_jump`)."""
        key = tuple((tj, tuple(dj)) for m in self.motions for tj, dj in m.jumps)
        if key == self._start_key:
            return
        rs = [_EYE.copy()]
        ts = [np.zeros(3)]
        for m, d in zip(self.motions, self.durations):
            if not np.isfinite(d):
                break
            r_m, t_m, _, _ = m._poses_at(np.array([d]))
            rs.append(r_m[0] @ rs[-1])
            ts.append(r_m[0] @ ts[-1] + t_m[0])
        self._start_r = rs
        self._start_t = ts
        self._start_key = key

    def _cycle_power(self, n: int):
        """(R, t) of the end-of-cycle pose applied n times (binary exponentiation)."""
        rc, tc = self._start_r[-1], self._start_t[-1]
        r_acc, t_acc = _EYE.copy(), np.zeros(3)
        base_r, base_t = rc, tc
        while n > 0:
            if n & 1:
                r_acc, t_acc = base_r @ r_acc, base_r @ t_acc + base_t
            base_r, base_t = base_r @ base_r, base_r @ base_t + base_t
            n >>= 1
        return r_acc, t_acc

    def _poses(self, times):
        self._start_poses()
        k = times.shape[0]
        r_out = np.empty((k, 3, 3))
        t_out = np.empty((k, 3))
        v_out = np.zeros((k, 3))
        w_out = np.zeros((k, 3))
        n_seg = len(self.motions)
        if self.repeat:
            cycles = np.floor(np.maximum(times, 0.0) / self.total_duration).astype(np.int64)
            local = times - cycles * self.total_duration
        else:
            cycles = np.zeros(k, dtype=np.int64)
            local = times
        seg = np.searchsorted(self.starts, local, side="right") - 1
        seg = np.clip(seg, 0, n_seg - 1)
        if self.repeat or not np.isfinite(self.total_duration):
            after = np.zeros(k, dtype=bool)
        else:
            after = local >= self.total_duration
        if np.any(after):
            r_out[after] = self._start_r[n_seg]
            t_out[after] = self._start_t[n_seg]
        for n in np.unique(cycles):
            rc, tc = self._cycle_power(int(n))
            for s in range(n_seg):
                mask = (cycles == n) & (seg == s) & ~after
                if not np.any(mask):
                    continue
                # start pose of segment s in cycle n: P_s o C^n
                r0 = self._start_r[s] @ rc
                t0 = self._start_r[s] @ tc + self._start_t[s]
                m = int(mask.sum())
                a = self.motions[s]._poses_at(local[mask] - self.starts[s])
                b = (np.broadcast_to(r0, (m, 3, 3)), np.broadcast_to(t0, (m, 3)), np.zeros((m, 3)), np.zeros((m, 3)))
                r, t, v, w = _compose_arrays(*a, *b)
                r_out[mask], t_out[mask], v_out[mask], w_out[mask] = r, t, v, w
        return r_out, t_out, v_out, w_out

    def __repr__(self):
        segs = ", ".join(f"({m!r}, {d})" for m, d in zip(self.motions, self.durations))
        return f"MotionSequence([{segs}], repeat={self.repeat})"


class MotionFunction(Motion):
    """Motion given by a user function of time.

    Parameters
    ----------
    func : callable ``func(time [s])`` returning one of

        * a :class:`Pose` (used as given, velocities included),
        * ``(R, t, v, omega)`` (used as given),
        * ``(R, t)`` with R (3, 3) and t (3,) [m],
        * ``t`` only, a (3,) translation [m] (R = I).

    fd_step : time step ``h`` [s] of the central finite differences used when
        velocities are not returned (default 1e-6 s):
        ``v = (t(time+h) - t(time-h)) / 2h`` and ``omega = log(R(time+h) R(time-h)^T) / 2h``
        (rotation vector of the relative rotation). Both are exact for constant
        velocities; the truncation error is O(h^2) times the third derivative and
        the round-off error about ``1e-16 |t| / h``, so 1e-6 s suits motions that
        vary on millisecond or longer time scales.
    """

    def __init__(self, func: Callable[[float], object], *, fd_step: float = 1e-6):
        if not callable(func):
            checks.fail('MotionFunction', 'func', func, None, 'must be callable')
        h = _scalar("MotionFunction", "fd_step", fd_step, "s")
        if h <= 0.0:
            checks.fail('MotionFunction', 'fd_step', h, 's', 'must be > 0')
        self.func = func
        self.fd_step = h

    def _call(self, time: float):
        out = self.func(float(time))
        if isinstance(out, Pose):
            return out.R, out.t, out.v, out.omega
        if isinstance(out, tuple) and len(out) in (2, 4):
            r = np.array(out[0], dtype=float)
            if r.shape != (3, 3) or not np.all(np.isfinite(r)):
                checks.fail("MotionFunction", f"func({float(time)!r} s) R", r, "-", "must be a finite (3, 3) matrix")
            t = _vec3("MotionFunction", f"func({time!r} s) t", out[1], "m")
            if len(out) == 4:
                return (r, t, _vec3("MotionFunction", f"func({time!r} s) v", out[2], "m/s"),
                        _vec3("MotionFunction", f"func({time!r} s) omega", out[3], "rad/s"))
            return r, t, None, None
        t = _vec3("MotionFunction", f"func({time!r} s) t", out, "m")
        return _EYE.copy(), t, None, None

    def _poses(self, times):
        k = times.shape[0]
        r_out = np.empty((k, 3, 3))
        t_out = np.empty((k, 3))
        v_out = np.empty((k, 3))
        w_out = np.empty((k, 3))
        h = self.fd_step
        for i, tm in enumerate(times):
            r, t, v, w = self._call(tm)
            if v is None:
                rp, tp, _, _ = self._call(tm + h)
                rm, tmn, _, _ = self._call(tm - h)
                v = (tp - tmn) / (2.0 * h)
                w = _rotvec_from_matrix(rp @ rm.T) / (2.0 * h)
            r_out[i], t_out[i], v_out[i], w_out[i] = r, t, v, w
        return r_out, t_out, v_out, w_out

    def __repr__(self):
        return f"MotionFunction({self.func!r}, fd_step={self.fd_step})"


# ----------------------------------------------------------------------------
# convenience constructors
# ----------------------------------------------------------------------------
def return_stroke(distance: float, speed: float, *, return_speed: float | None = None, dwell: float = 0.0,
                  start_time: float = 0.0, direction=(1.0, 0.0, 0.0), repeat: bool = False) -> MotionSequence:
    """Forward stroke, optional dwell, and return to the start position.

    Parameters
    ----------
    distance : stroke length [m] (> 0).
    speed : forward speed [m/s] (> 0) along ``direction`` (normalised).
    return_speed : speed of the return stroke [m/s] (default ``speed``).
    dwell : rest time between the strokes [s] (>= 0).
    start_time : rest time before the forward stroke [s] (>= 0).
    repeat : repeat the whole cycle (initial wait included) for ever, see :class:`MotionSequence`.

    Returns a :class:`MotionSequence` that holds at the start position afterwards.
    """
    owner = "return_stroke"
    d = _scalar(owner, "distance", distance, "m")
    s = _scalar(owner, "speed", speed, "m/s")
    rs = s if return_speed is None else _scalar(owner, "return_speed", return_speed, "m/s")
    dw = _scalar(owner, "dwell", dwell, "s")
    st = _scalar(owner, "start_time", start_time, "s")
    if d <= 0.0:
        checks.fail(owner, 'distance', d, 'm', 'must be > 0')
    if s <= 0.0:
        checks.fail(owner, 'speed', s, 'm/s', 'must be > 0')
    if rs <= 0.0:
        checks.fail(owner, 'return_speed', rs, 'm/s', 'must be > 0')
    if dw < 0.0:
        checks.fail(owner, 'dwell', dw, 's', 'must be >= 0')
    if st < 0.0:
        checks.fail(owner, 'start_time', st, 's', 'must be >= 0')
    u = _unit(owner, "direction", direction)
    segs: list[tuple[Motion, float]] = []
    if st > 0.0:
        segs.append((MotionStatic(), st))
    segs.append((MotionLinear(u * s), d / s))
    if dw > 0.0:
        segs.append((MotionStatic(), dw))
    segs.append((MotionLinear(-u * rs), d / rs))
    return MotionSequence(segs, repeat=repeat)


def roller_motion(*, center, speed: float, angular_velocity: float, direction=(1.0, 0.0, 0.0),
                  axis=(0.0, 1.0, 0.0), start_time: float = 0.0, end_time: float = math.inf) -> MotionCompose:
    """Roller translating at ``speed`` [m/s] along ``direction`` while spinning about its own axis.

    Parameters
    ----------
    center : (3,) world position of the roller axis at time 0 [m].
    speed : traverse speed [m/s] (signed along ``direction``).
    angular_velocity : signed spin rate about ``axis`` [rad/s]. For ``direction = +x``
        and ``axis = +y`` the bottom surface moves at ``speed - angular_velocity * R``
        along x: negative values counter-rotate (bottom surface moving forward,
        the Al2O3 roller-spreading paper); ``+speed / R`` rolls without slip. rpm -> rad/s: ``* 2 pi / 60``.
    axis : roller axis direction (normalised).
    start_time, end_time : common time window [s].

    Returns ``MotionCompose(MotionLinear, MotionRotation)``; the body frame is
    the world frame at time 0 (place a body-frame mesh with ``MotionStatic``).
    """
    u = _unit("roller_motion", "direction", direction)
    s = _scalar("roller_motion", "speed", speed, "m/s")
    lin = MotionLinear(u * s, start_time=start_time, end_time=end_time)
    rot = MotionRotation(axis, center, angular_velocity, start_time=start_time, end_time=end_time)
    return MotionCompose(lin, rot)
