"""Rolling resistance: constant directional torque (``RollingConstantTorque``, default ``convention="edem"``:
EDEM type A; the ``liggghts`` convention, LIGGGHTS cdt, is tested in test_conventions.py) and EPSD (type C).

Analytic references (physics-notes §5): pure rolling on a plane decelerates at (5/7) μ_r g and stops
after 7 v0²/(10 μ_r g); a sphere on an incline stays put iff tan θ ≤ μ_r. Tolerance 0.5 %: the only
departures from the rigid-body result are the elastic transients of the normal and tangential springs
(periods ~1e-3 s against a 0.07 s deceleration) and the time discretisation (dt = 2e-5 s, 3600 steps).
"""
import math

import numpy as np
import pytest

import taichidem as td
from sphere_plane import DT, G, INERTIA, MASS, R, hm, sphere_on_plane

MU_R = 0.1
V0 = 0.05


def roll_out(rolling, steps, chunk=25):
    sim, n, t = sphere_on_plane(hm(rolling=rolling), mu_r=MU_R, v0=V0, omega=(0.0, V0 / R, 0.0))
    x0 = sim.snapshot()["position"][0, 0]
    ts, vs = [0.0], [V0]
    for _ in range(steps // chunk):
        sim.run(steps=chunk)
        s = sim.snapshot()
        ts.append(s["time"])
        vs.append(s["velocity"][0, 0])
    return sim, x0, np.array(ts), np.array(vs)


def test_constant_torque_rolling_deceleration_and_stop_distance():
    t_stop = V0 / (5 / 7 * MU_R * G)
    sim, x0, ts, vs = roll_out(td.models.RollingConstantTorque(), int(1.25 * t_stop / DT))
    sel = (vs > 0.2 * V0) & (vs < 0.8 * V0)
    slope = np.polyfit(ts[sel], vs[sel], 1)[0]
    assert -slope == pytest.approx(5 / 7 * MU_R * G, rel=5e-3)
    s = sim.snapshot()
    dist = s["position"][0, 0] - x0
    assert dist == pytest.approx(7 * V0 ** 2 / (10 * MU_R * G), rel=5e-3)
    # stopped, and at rest afterwards: no sign-flipping torque (chatter amplitude would be
    # Δω = μ_r m g R dt / I ≈ 0.05 rad/s)
    assert abs(s["velocity"][0, 0]) < 1e-4 * V0
    assert np.abs(s["angular_velocity"][0]).max() < 1e-3


def test_constant_torque_ball_at_rest_does_not_chatter():
    sim, n, t = sphere_on_plane(hm(rolling=td.models.RollingConstantTorque()), mu_r=MU_R, omega=(2e-4, 1e-4, 0.0))
    chatter = MU_R * MASS * G * R * DT / INERTIA     # per-step flip of an uncapped torque [rad/s]
    wmax = []
    for _ in range(40):
        sim.run(steps=50)
        wmax.append(np.abs(sim.snapshot()["angular_velocity"][0]).max())
    assert max(wmax) <= 2.3e-4                    # never spun up beyond the initial |ω|
    assert max(wmax[20:]) < 1e-6 * chatter        # settled: far below the chatter amplitude


def test_constant_torque_creeps_on_incline_as_documented():
    """Type A cannot hold a static torque: with tan θ < μ_r the capped torque lets the sphere creep at
    the documented rate |ω| = T dt / (s I), T = m g sin θ R, s = 1/2 for a wall (→ 0 with dt)."""
    th = math.atan(0.05)
    sim, n, t = sphere_on_plane(hm(rolling=td.models.RollingConstantTorque()), mu_r=MU_R, incline=th)
    sim.run(steps=2500)
    w = np.linalg.norm(sim.snapshot()["angular_velocity"][0])
    assert w == pytest.approx(MASS * G * math.sin(th) * R * DT / (0.5 * INERTIA), rel=0.02)


def test_epsd_reaches_static_state_on_plane():
    t_stop = V0 / (5 / 7 * MU_R * G)
    sim, x0, ts, vs = roll_out(td.models.RollingEPSD(), int(1.6 * t_stop / DT) + 2500, chunk=100)
    s = sim.snapshot()
    # the sliding EPSD torque is μ_r R* F_n (R* = R on a wall): the same stop distance as type A, up
    # to the elastic wind-up of the spring (θ = M/k_r ~ 1e-3 rad, i.e. ~1e-6 m of 1.8e-3 m)
    assert s["position"][0, 0] - x0 == pytest.approx(7 * V0 ** 2 / (10 * MU_R * G), rel=5e-3)
    assert abs(s["velocity"][0, 0]) < 1e-6 * V0
    assert np.abs(s["angular_velocity"][0]).max() < 1e-6 * V0 / R


@pytest.mark.parametrize("tan_theta,stays", [(0.05, True), (0.15, False)])
def test_epsd_incline_stays_iff_tan_below_mu_r(tan_theta, stays):
    """Static iff tan θ ≤ μ_r. The drift criterion is 1e-6 R per second of simulated time, checked over
    0.25 s: once the elastic transients have decayed the EPSD state is a fixed point (the spring torque
    depends only on the accumulated rolling angle, there is no creep mechanism, unlike type A), so the
    drift cannot grow faster than linearly and 0.25 s with a 4× tighter bound is equivalent."""
    th = math.atan(tan_theta)
    sim, n, t = sphere_on_plane(hm(rolling=td.models.RollingEPSD()), mu_r=MU_R, incline=th)
    sim.run(steps=2500 if stays else 1000)   # 0.05 s: elastic transients (period <= 1e-2 s, ζ = 0.3) decay
    x1 = sim.snapshot()["position"][0]
    if stays:
        sim.run(steps=int(round(0.25 / DT)))
        drift = np.linalg.norm(sim.snapshot()["position"][0] - x1)
        assert drift < 0.25e-6 * R
    else:
        sim.run(steps=1000)    # rolls away at (5/7) g (sin θ - μ_r cos θ) ≈ 0.34 m/s²
        assert np.linalg.norm(sim.snapshot()["position"][0] - x1) > 0.1 * R
