"""Prescribed wall motion: velocities against finite differences of positions.

Velocity tolerance: body points move at ~0.1 m/s at ~1e-3 m from the axes with
|omega| <= 30 rad/s. Central differences with h = 1e-6 s have truncation error
h^2 |p'''| / 6 <= 1e-12 * (30^3 * 1e-2) / 6 ~ 5e-11 m/s and round-off
~ 1e-16 * 1e-2 m / 1e-6 s = 1e-12 m/s, so ATOL_V = 1e-8 m/s is safe yet ~1e-7 of
the speeds: any wrong sign or missing term (errors of order 1e-3..1 m/s) fails.
"""

import dataclasses
import math

import numpy as np
import pytest

from taichidem.geometry.motion import (
    Motion,
    MotionCompose,
    MotionFunction,
    MotionLinear,
    MotionRotation,
    MotionSequence,
    MotionStatic,
    Pose,
    return_stroke,
    roller_motion,
    rotation_matrix,
)

H = 1e-6  # finite-difference step [s]
ATOL_V = 1e-8  # [m/s], see module docstring
ATOL_X = 1e-12  # [m]: positions are sums of a few O(1e-2 m) float64 terms (~1e-18 m round-off)

RNG = np.random.default_rng(12345)
BODY_POINTS = RNG.uniform(-2e-3, 2e-3, size=(5, 3))  # [m], non-collinear


def fd_check(motion: Motion, times):
    """dp/dt (central differences) of body points equals Pose.velocity_at at each time."""
    for tm in times:
        pose = motion.pose(tm)
        p = pose.transform(BODY_POINTS)
        pp = motion.pose(tm + H).transform(BODY_POINTS)
        pm = motion.pose(tm - H).transform(BODY_POINTS)
        fd = (pp - pm) / (2 * H)
        np.testing.assert_allclose(pose.velocity_at(p), fd, rtol=0, atol=ATOL_V, err_msg=f"time {tm} s")
        # R stays a rotation
        np.testing.assert_allclose(pose.R @ pose.R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(pose.R) == pytest.approx(1.0, abs=1e-12)


def vec_check(motion: Motion, times):
    """Vectorised poses equal the scalar pose, element by element (same arithmetic: 1e-14 relative)."""
    r, t, v, w = motion.poses(np.asarray(times))
    assert r.shape == (len(times), 3, 3) and t.shape == v.shape == w.shape == (len(times), 3)
    for k, tm in enumerate(times):
        p = motion.pose(tm)
        np.testing.assert_allclose(r[k], p.R, rtol=0, atol=1e-14)
        np.testing.assert_allclose(t[k], p.t, rtol=0, atol=1e-16)
        np.testing.assert_allclose(v[k], p.v, rtol=0, atol=1e-14)
        np.testing.assert_allclose(w[k], p.omega, rtol=0, atol=1e-13)


# times that avoid the window edges by >> H (velocities jump there)
TIMES = [0.0013, 0.0171, 0.0333, 0.0552, 0.081]


ROT = MotionRotation((0.3, 1.0, -0.2), (1e-3, 2e-3, -1e-3), 25.0, start_time=0.01, end_time=0.06)
LIN = MotionLinear((0.1, -0.02, 0.03), start_time=0.005, end_time=0.07)
ROT2 = MotionRotation((1.0, 0.0, 0.5), (-2e-3, 0.0, 1e-3), -17.0)

MOTIONS = {
    "static": MotionStatic(rotation=rotation_matrix((0, 0, 1), 0.4), translation=(1e-3, 0, 2e-3)),
    "linear": LIN,
    "rotation": ROT,
    "compose_lin_rot": MotionCompose(LIN, ROT),
    "compose_rot_lin": MotionCompose(ROT, LIN),
    "compose_rot_rot": MotionCompose(ROT2, ROT),
    "compose_nested": MotionCompose(ROT2, MotionCompose(LIN, ROT)),
    "operator": ROT2 * LIN,
    "roller": roller_motion(center=(0, 0, 2e-3), speed=0.08, angular_velocity=-20.0),
    "sequence": MotionSequence([(MotionCompose(LIN, ROT2), 0.02), (ROT, 0.03), (MotionLinear((-0.1, 0, 0)), 0.02)]),
    "sequence_repeat": MotionSequence([(ROT2, 0.015), (MotionLinear((0.05, 0, 0.01)), 0.011)], repeat=True),
    "function_t": MotionFunction(lambda tm: (1e-3 * math.sin(40 * tm), 0.05 * tm, 2e-3 * tm * tm)),
    "function_Rt": MotionFunction(lambda tm: (rotation_matrix((0, 1, 1), 10 * tm + 50 * tm * tm), (0.1 * tm, 0, 0))),
}


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_velocity_matches_finite_difference(name):
    fd_check(MOTIONS[name], TIMES)


@pytest.mark.parametrize("name", sorted(MOTIONS))
def test_vectorised_equals_scalar(name):
    vec_check(MOTIONS[name], TIMES + [-0.01, 0.5, 0.0, 0.02, 0.05])


def test_fd_check_detects_wrong_velocity():
    """The checker itself can fail: a motion that reports the wrong omega sign is caught."""

    class Wrong(MotionRotation):
        def _poses(self, times):
            r, t, v, w = super()._poses(times)
            return r, t, v, -w

    with pytest.raises(AssertionError):
        fd_check(Wrong((0, 1, 0), (1e-3, 0, 0), 10.0), [0.01])


def test_linear_window():
    m = MotionLinear((0.1, 0.0, 0.0), start_time=0.1, end_time=0.3)
    assert np.all(m.pose(0.05).t == 0) and np.all(m.pose(0.05).v == 0)
    np.testing.assert_allclose(m.pose(0.2).t, [0.01, 0, 0], atol=ATOL_X)
    np.testing.assert_allclose(m.pose(0.2).v, [0.1, 0, 0])
    np.testing.assert_allclose(m.pose(0.1).v, [0.1, 0, 0])  # [start, end)
    np.testing.assert_allclose(m.pose(0.3).v, [0, 0, 0])
    np.testing.assert_allclose(m.pose(1.0).t, [0.02, 0, 0], atol=ATOL_X)


def test_stroke():
    m = MotionLinear.stroke(0.004, 0.05, start_time=0.01, direction=(2, 0, 0))
    assert m.end_time == pytest.approx(0.01 + 0.08, rel=1e-15)
    np.testing.assert_allclose(m.pose(1.0).t, [0.004, 0, 0], atol=ATOL_X)
    np.testing.assert_allclose(m.pose(0.05).v, [0.05, 0, 0])


def test_rotation_fixes_center_and_angle():
    c = np.array([1e-3, -2e-3, 5e-4])
    m = MotionRotation((0, 0, 2.0), c, 3.0, start_time=0.1)
    p = m.pose(0.6)  # angle 1.5 rad
    np.testing.assert_allclose(p.transform(c), c, atol=ATOL_X)
    np.testing.assert_allclose(p.velocity_at(c), 0, atol=1e-15)
    np.testing.assert_allclose(p.omega, [0, 0, 3.0])
    # +z rotation turns +x towards +y (right-handed)
    np.testing.assert_allclose(p.R @ [1, 0, 0], [math.cos(1.5), math.sin(1.5), 0], atol=1e-15)
    assert np.all(m.pose(0.05).omega == 0) and np.allclose(m.pose(0.05).R, np.eye(3))


@pytest.mark.parametrize("speed,omega_rpm", [(0.04, 40.0), (0.16, 320.0), (0.1, 0.0)])
def test_roller_counter_rotation_bottom_velocity(speed, omega_rpm):
    """Sign convention: spin w about +y, traverse +x: bottom surface velocity = V_s - w R.

    Counter-rotation (w = -|w|) gives V_s + |w| R; w = +V_s / R rolls without slip.
    """
    radius = 2e-3
    w = omega_rpm * 2 * math.pi / 60
    m = roller_motion(center=(1e-3, 0.0, radius), speed=speed, angular_velocity=-w)
    for tm in (0.0, 0.013, 0.2):
        pose = m.pose(tm)
        centre = np.array([1e-3 + speed * tm, 0.0, radius])
        np.testing.assert_allclose(pose.transform([1e-3, 0.0, radius]), centre, atol=ATOL_X)  # axis translates
        u = pose.velocity_at(centre - [0, 0, radius])
        np.testing.assert_allclose(u, [speed + w * radius, 0, 0], rtol=0, atol=1e-15)
        u_top = pose.velocity_at(centre + [0, 0, radius])
        np.testing.assert_allclose(u_top, [speed - w * radius, 0, 0], rtol=0, atol=1e-15)
    fd_check(m, [0.0131, 0.2])
    rolling = roller_motion(center=(0, 0, radius), speed=speed, angular_velocity=speed / radius)
    pose = rolling.pose(0.05)
    np.testing.assert_allclose(pose.velocity_at([speed * 0.05, 0, 0]), 0, atol=1e-15)


def test_sequence_continuity_and_hold():
    seq = return_stroke(0.004, 0.05, return_speed=0.1, dwell=0.01, start_time=0.02)
    # segments: wait 0.02, forward 0.08, dwell 0.01, back 0.04 -> ends at 0.15 s
    assert seq.total_duration == pytest.approx(0.15, rel=1e-14)
    eps = 1e-9
    for tb in np.cumsum(seq.durations)[:-1]:
        a, b = seq.pose(tb - eps).t, seq.pose(tb + eps).t
        # velocities <= 0.1 m/s, so positions within 2 eps * 0.1 m/s = 2e-10 m
        assert np.linalg.norm(a - b) <= 2e-10
    np.testing.assert_allclose(seq.pose(0.1).t, [0.004, 0, 0], atol=ATOL_X)
    np.testing.assert_allclose(seq.pose(0.105).v, 0, atol=0)
    np.testing.assert_allclose(seq.pose(0.13).v, [-0.1, 0, 0])
    end = seq.pose(0.15 + 1.0)
    np.testing.assert_allclose(end.t, 0, atol=ATOL_X)
    assert np.all(end.v == 0) and np.all(end.omega == 0)


def test_sequence_composes_on_previous_pose():
    """A rotation segment after a translation turns about the world centre given for that segment start."""
    c = np.array([0.01, 0.0, 0.0])
    seq = MotionSequence([(MotionLinear((0.1, 0, 0)), 0.1), (MotionRotation((0, 0, 1), c, math.pi / 2), 1.0)])
    p = seq.pose(1.1)  # after translation by 0.01 m, rotated by pi/2 about (c, +z)
    np.testing.assert_allclose(p.transform([0.0, 0.0, 0.0]), c, atol=ATOL_X)  # origin moved onto the axis
    np.testing.assert_allclose(p.transform([-0.001, 0.0, 0.0]), c + [0, 0, 0] - [0, 0.001, 0], atol=ATOL_X)
    q = seq.pose(1.5)  # held after the end
    np.testing.assert_allclose(q.R, p.R, atol=1e-15)
    np.testing.assert_allclose(q.t, p.t, atol=ATOL_X)
    assert np.all(q.omega == 0)


def test_sequence_repeat_periodic():
    seq = return_stroke(0.002, 0.1, repeat=True)
    period = seq.total_duration
    for tm in (0.003, 0.021, 0.037):
        a, b = seq.pose(tm), seq.pose(tm + 3 * period)
        np.testing.assert_allclose(b.t, a.t, atol=1e-12)
        np.testing.assert_allclose(b.v, a.v, atol=0)
    # an open cycle accumulates: two cycles of a pure forward move travel twice as far
    fwd = MotionSequence([(MotionLinear((0.1, 0, 0)), 0.01)], repeat=True)
    np.testing.assert_allclose(fwd.pose(0.025).t, [0.0025, 0, 0], atol=ATOL_X)
    rot = MotionSequence([(MotionRotation((0, 0, 1), (0, 0, 0), 10.0), 0.01)], repeat=True)
    np.testing.assert_allclose(rot.pose(0.055).R, rotation_matrix((0, 0, 1), 0.55), atol=1e-13)


def test_function_velocity_modes():
    # (R, t, v, omega) used as given
    given = MotionFunction(lambda tm: (np.eye(3), (tm, 0, 0), (7.0, 0, 0), (0, 0, 0)))
    np.testing.assert_allclose(given.pose(0.1).v, [7.0, 0, 0])
    # Pose used as given
    posef = MotionFunction(lambda tm: Pose(R=np.eye(3), t=(0, tm, 0), v=(0, 3.0, 0), omega=(0, 0, 0)))
    np.testing.assert_allclose(posef.pose(0.1).v, [0, 3.0, 0])
    # finite differences reproduce an analytic rotation (constant rate: exact up to round-off)
    f = MotionFunction(lambda tm: (rotation_matrix((0, 0, 1), 5.0 * tm), (0, 0, 0)))
    np.testing.assert_allclose(f.pose(0.3).omega, [0, 0, 5.0], atol=1e-8)
    # large per-step angle near pi still recovers the rate (fd_step 0.3 s, 2h*w = 3.0 rad)
    g = MotionFunction(lambda tm: (rotation_matrix((1, 0, 0), 5.0 * tm), (0, 0, 0)), fd_step=0.3)
    np.testing.assert_allclose(g.pose(0.1).omega, [5.0, 0, 0], atol=1e-8)


def test_max_point_speed():
    m = roller_motion(center=(0, 0, 1e-3), speed=0.1, angular_velocity=-30.0)
    assert m.max_point_speed([0.0, 0.01], radius=2e-3) == pytest.approx(0.1 + 30.0 * 3e-3, rel=1e-3)


def test_pose_frozen_and_readonly():
    p = MotionLinear((1, 0, 0)).pose(0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.t = np.zeros(3)
    with pytest.raises(ValueError):
        p.t[0] = 1.0


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: MotionLinear((math.nan, 0, 0)), r"MotionLinear:\ velocity=\[nan,\ 0\.0,\ 0\.0\]\ \[m/s\]\ must\ be\ finite"),
        (lambda: MotionLinear((1, 0)), r"MotionLinear:\ velocity=\(1,\ 0\)\ \[m/s\]\ must\ be\ 3\ numbers\ \(shape\ \(3,\)\),\ got\ shape\ \(2,\)"),
        (lambda: MotionLinear((1, 0, 0), start_time=1.0, end_time=0.5), r"MotionLinear:\ end_time=0\.5\ \[s\]\ must\ be\ >=\ start_time\ \(1\.0\ s\)"),
        (lambda: MotionLinear((1, 0, 0), start_time=math.inf), r"MotionLinear:\ start_time=inf\ \[s\]\ must\ be\ finite"),
        (lambda: MotionRotation((0, 0, 0), (0, 0, 0), 1.0), r"MotionRotation:\ axis=\[0\.0,\ 0\.0,\ 0\.0\]\ \[\-\]\ must\ be\ non\-zero"),
        (lambda: MotionRotation((0, 0, 1), (0, 0, math.inf), 1.0), r"MotionRotation:\ center=\[0\.0,\ 0\.0,\ inf\]\ \[m\]\ must\ be\ finite"),
        (lambda: MotionRotation((0, 0, 1), (0, 0, 0), math.nan), r"MotionRotation:\ angular_velocity=nan\ \[rad/s\]\ must\ be\ finite"),
        (lambda: MotionSequence([]), r"MotionSequence:\ segments=\[\]\ must\ not\ be\ empty"),
        (lambda: MotionSequence([(MotionStatic(), 0.0)]), r"MotionSequence:\ segments\[0\]\ duration=0\.0\ \[s\]\ must\ be\ >\ 0"),
        (lambda: MotionSequence([(MotionStatic(), math.inf), (MotionStatic(), 1.0)]), r"MotionSequence:\ segments\[0\]\ duration=inf\ \[s\]\ must\ be\ finite"),
        (lambda: MotionSequence([(MotionStatic(), math.inf)], repeat=True), r"MotionSequence:\ repeat=True\ needs\ finite\ durations;\ a\ segment\ lasts\ inf\ s"),
        (lambda: MotionSequence([("x", 1.0)]), r"MotionSequence:\ segments\[0\]\ motion='x'\ must\ be\ a\ Motion"),
        (lambda: MotionLinear.stroke(-1e-3, 0.1), r"MotionLinear\.stroke:\ distance=\-0\.001\ \[m\]\ must\ be\ >\ 0"),
        (lambda: return_stroke(1e-3, 0.0), r"return_stroke:\ speed=0\.0\ \[m/s\]\ must\ be\ >\ 0"),
        (lambda: MotionFunction(lambda tm: 0, fd_step=0.0), r"MotionFunction:\ fd_step=0\.0\ \[s\]\ must\ be\ >\ 0"),
        (lambda: MotionLinear((1, 0, 0)).pose(math.nan), r"MotionLinear:\ time=nan\ \[s\]\ must\ be\ finite"),
        (lambda: MotionLinear((1, 0, 0)).poses([0.0, math.inf]), r"MotionLinear:\ times\[1\]=inf\ \[s\]\ must\ be\ finite"),
        (lambda: MotionStatic(rotation=2 * np.eye(3)), r"MotionStatic:\ rotation=\[\[2\.0,\ 0\.0,\ 0\.0\],\ \[0\.0,\ 2\.0,\ 0\.0\],\ \[0\.0,\ 0\.0,\ 2\.0\]\]\ \[\-\]\ must\ be\ a\ proper\ rotation\ matrix"),
        (lambda: MotionCompose(MotionStatic(), 3), r"MotionCompose:\ inner=3\ must\ be\ a\ Motion"),
        (lambda: MotionFunction(lambda tm: (1.0, 2.0)).pose(0.0), r"MotionFunction:\ func\(0\.0\ s\)\ R=1\.0\ \[\-\]\ must\ be\ a\ finite\ \(3,\ 3\)\ matrix"),
    ],
)
def test_invalid_inputs(make, match):
    with pytest.raises(ValueError, match=match):
        make()
