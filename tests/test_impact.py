"""Binary impacts against analytic Hertz, restitution and rigid-body results (physics-notes §2, §8)."""
import math

import numpy as np
import pytest

import taichidem as td
from helpers import MASS, RADIUS, effective_modulus, multi_impact, peak_and_duration


def _measure(rec, wall):
    """(δ_max [m], contact duration [s]) of the first impact in a recorder."""
    x = np.array(rec.x)
    d = RADIUS - (x[:, 0, 2] - 0.2e-3) if wall else 2 * RADIUS - (x[:, 1, 0] - x[:, 0, 0])
    return peak_and_duration(rec.t, d)


@pytest.mark.parametrize("wall", [False, True])
def test_hertz_elastic_impact(wall):
    sim, rec, (dmax, fmax, tc) = multi_impact([(1.0, 0.0, 0.0)], v0=0.5, wall=wall, steps_per_contact=50,
                                              record=True)
    d_meas, tc_meas = _measure(rec, wall)
    r_eff = RADIUS if wall else RADIUS / 2
    f_meas = 4 / 3 * effective_modulus() * math.sqrt(r_eff) * d_meas ** 1.5
    # 0.5 % is the tolerance at >= 50 steps per contact (measured Verlet error ~1e-3)
    assert abs(d_meas / dmax - 1) < 5e-3
    assert abs(f_meas / fmax - 1) < 5e-3
    assert abs(tc_meas / tc - 1) < 5e-3


def test_hertz_convergence_second_order():
    errs = []
    for n in (20, 40, 80):
        sim, rec, (dmax, fmax, tc) = multi_impact([(1.0, 0.0, 0.0)], v0=0.5, wall=False, steps_per_contact=n,
                                                  record=True)
        d_meas, tc_meas = _measure(rec, False)
        errs.append(abs(tc_meas / tc - 1))
    # second order: halving dt divides the error by about 4 (accept 2.5..8, the measurement interpolates)
    r1, r2 = errs[0] / errs[1], errs[1] / errs[2]
    assert 2.5 < r1 < 8 and 2.5 < r2 < 8, errs


RESTITUTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)


@pytest.mark.parametrize("wall", [False, True])
@pytest.mark.parametrize("v0", [0.2, 1.0])
def test_restitution(wall, v0):
    sim, rec, ref = multi_impact([(e, 0.0, 0.0) for e in RESTITUTIONS], v0=v0, wall=wall,
                                 steps_per_contact=200, extra=3.0)
    s = sim.snapshot()
    for k, e in enumerate(RESTITUTIONS):
        if wall:
            e_meas = s["velocity"][k, 2] / v0
        else:
            e_meas = (s["velocity"][2 * k + 1, 0] - s["velocity"][2 * k, 0]) / v0
        # the issue asks for 1 %; the calibrated damping law is exact, the residual is the O(dt²) error
        assert abs(e_meas / e - 1) < 1e-2, (e, e_meas)


def test_oblique_gross_sliding():
    e, mu, v0 = 0.5, 0.3, 0.5
    angles = [math.radians(a) for a in (65.0, 72.0, 80.0)]
    for th in angles:
        assert math.tan(th) > 3.5 * mu * (1 + e)        # gross sliding throughout the contact
    sim, rec, ref = multi_impact([(e, mu, th) for th in angles], v0=v0, wall=True, steps_per_contact=200,
                                 extra=1.8)
    s = sim.snapshot()
    for k, th in enumerate(angles):
        vt0, vn = v0 * math.sin(th), v0 * math.cos(th)
        et = s["velocity"][k, 0] / vt0
        w = np.linalg.norm(s["angular_velocity"][k])
        et_ref = 1 - mu * (1 + e) / math.tan(th)
        w_ref = 2.5 * mu * (1 + e) * vn / RADIUS
        # 0.5 % from the issue: friction impulse = μ × normal impulse when the force is never attractive
        assert abs(et / et_ref - 1) < 5e-3, (et, et_ref)
        assert abs(w / w_ref - 1) < 5e-3, (w, w_ref)
        # friction acts along -x at the bottom point (0, 0, -R): torque (0,0,-R) x (-f,0,0) is along +y,
        # the sense of forward rolling
        assert s["angular_velocity"][k, 1] > 0


@pytest.mark.parametrize("wall", [False, True])
def test_elastic_frictionless_conserves_energy(wall):
    angles = (0.0, 0.3, 0.9)
    sim, rec, ref = multi_impact([(1.0, 0.0, a) for a in angles], v0=0.5, wall=wall, steps_per_contact=100)
    s = sim.snapshot()
    ke1 = 0.5 * np.sum(s["mass"][:, None] * s["velocity"] ** 2)
    ke0 = 0.5 * s["mass"].sum() * (0.5 ** 2 if wall else 0.25 ** 2)
    assert abs(ke1 / ke0 - 1) < 1e-5


def test_friction_never_creates_energy():
    angles = [math.radians(a) for a in range(5, 90, 10)]
    sim, rec, ref = multi_impact([(0.9, 0.3, a) for a in angles], v0=0.5, wall=True, steps_per_contact=100,
                                 extra=2.0, record=True)
    m, r = MASS, RADIUS
    v, w = np.array(rec.v), np.array(rec.w)
    energy = 0.5 * m * np.sum(v ** 2, axis=2) + 0.2 * m * r ** 2 * np.sum(w ** 2, axis=2)   # (steps, particles)
    # no sphere ever holds more kinetic energy than at impact (1e-9: round-off), nor leaves with more
    assert np.all(energy <= energy[0][None, :] * (1 + 1e-9))


def test_momentum_conserved_periodic_gas():
    rng = np.random.default_rng(3)
    L = 1.2e-3
    n = 300
    sc = td.Scene(bounds=([0, 0, 0], [L, L, L]), periodic=(True, True, True), gravity=(0, 0, 0))
    from taichidem.insertion import fill_box
    x, r = fill_box([0, 0, 0], [L, L, L], rng.uniform(80e-6, 160e-6, n), rng=1, periodic=(True,) * 3)
    v = rng.normal(0, 0.5, (len(r), 3))
    mat = td.Material("glass", density=2500, youngs_modulus=5e8, poisson_ratio=0.25, restitution=0.6, friction=0.4)
    sc.add_particles(positions=x, radii=r, material=mat, velocities=v, angular_velocities=rng.normal(0, 1e3, (len(r), 3)))
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    s0 = sim.snapshot()
    p0 = (s0["mass"][:, None] * s0["velocity"]).sum(0)
    sim.run(steps=3000)
    s1 = sim.snapshot(contacts=True)
    p1 = (s1["mass"][:, None] * s1["velocity"]).sum(0)
    scale = np.sum(s0["mass"] * np.linalg.norm(s0["velocity"], axis=1))
    assert len(s1["contact_pairs"]) > 0 or sim.n_rebuilds > 1      # collisions did happen
    # forces are exactly antisymmetric (gather with identical arithmetic on both sides)
    assert np.all(np.abs(p1 - p0) < 1e-12 * scale)
