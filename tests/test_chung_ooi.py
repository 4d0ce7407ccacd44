"""Chung & Ooi (2011) benchmark tests 1-4 through the public API, with walls of their own material.

Chung, Y.C., Ooi, J.Y. (2011) "Benchmark tests for verifying discrete element modelling codes at
particle impact level", Granular Matter 13:643-656. Each test is checked against its exact value:

1. elastic head-on impact of two equal spheres (glass; limestone), ±10 m/s: Hertz δ_max, F_max, t_c;
2. elastic impact of a sphere on a rigid plane (aluminium alloy; magnesium alloy spheres of 0.1 m at
   0.2 m/s, the plane a rigid steel of ``youngs_modulus=inf``) and on an elastic plate of another material
   (1/E* mixes both): Hertz δ_max, F_max, t_c;
3. normal impacts on a plane with set restitutions: the rebound speed is e v0, for e given by the pair
   (``Scene.set_pair``) or mixed from the particle's and the wall's (geometric mean);
4. oblique impacts at a constant speed of 3.9 m/s with μ = 0.092 (wall friction set by ``set_pair`` or
   mixed): in gross sliding (tan θ > 3.5 μ (1 + e)) the rebound tangential speed is
   v_t - μ (1 + e) v_n and the spin 5 μ (1 + e) v_n / (2 R), exactly.

0.5 % is the issue's tolerance; at 200 steps per contact the measured velocity-Verlet error is ~1e-4.
Marked ``gpu_path``: the same tests run on the accelerator backend in CI (Vulkan through lavapipe).
"""
import math

import numpy as np
import pytest

import taichidem as td
from helpers import hertz_reference, peak_and_duration

pytestmark = pytest.mark.gpu_path

TOL = 5e-3
RIGID = td.Material("rigid_steel", density=7800, youngs_modulus=math.inf, poisson_ratio=0.3, restitution=0.5,
                    friction=0.5)


def _e_star(*mats):
    return 1.0 / sum(0.0 if math.isinf(m.youngs_modulus) else (1 - m.poisson_ratio ** 2) / m.youngs_modulus
                     for m in mats)


def _record(sim, steps):
    """Positions [m] and forces [N] of every particle at every step, with the times [s]."""
    t, x, f = [], [], []
    for _ in range(steps):
        sim.run(steps=1)
        s = sim.snapshot()
        t.append(s["time"]); x.append(s["position"]); f.append(s["force"])
    return np.array(t), np.array(x), np.array(f)


def _elastic(**kw):
    """A frictionless elastic material (e = 1: no damping, so Hertz is exact)."""
    return td.Material(restitution=1.0, friction=0.0, **kw)


def _check_hertz(t, d, fmag, ref):
    dmax, fmax, tc = ref
    d_meas, tc_meas = peak_and_duration(t, d)
    f_meas, _ = peak_and_duration(t, fmag)
    assert abs(d_meas / dmax - 1) < TOL, (d_meas, dmax)
    assert abs(f_meas / fmax - 1) < TOL, (f_meas, fmax)
    assert abs(tc_meas / tc - 1) < TOL, (tc_meas, tc)


def test_1_sphere_sphere_head_on():
    R, v0 = 0.010, 10.0
    mats = [_elastic(name="glass", density=2800, youngs_modulus=4.8e10, poisson_ratio=0.20),
            _elastic(name="limestone", density=2500, youngs_modulus=2.0e10, poisson_ratio=0.25)]
    sc = td.Scene(bounds=([0, 0, 0], [0.2, 0.2, 0.1]), gravity=(0, 0, 0))
    refs = []
    for k, m in enumerate(mats):
        mass = 4 / 3 * math.pi * R ** 3 * m.density
        ref = hertz_reference(mass / 2, R / 2, _e_star(m, m), 2 * v0)
        gap = 0.05 * ref[2] * 2 * v0
        y = 0.05 + 0.1 * k
        sc.add_particles(positions=[[0.1 - R - gap / 2, y, 0.05], [0.1 + R + gap / 2, y, 0.05]], radii=R, material=m,
                         velocities=[[v0, 0, 0], [-v0, 0, 0]])
        refs.append(ref)
    dt = min(r[2] for r in refs) / 200
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=dt)
    t, x, f = _record(sim, int(1.3 * max(r[2] for r in refs) / dt))
    for k, ref in enumerate(refs):
        d = 2 * R - (x[:, 2 * k + 1, 0] - x[:, 2 * k, 0])
        _check_hertz(t, d, np.abs(f[:, 2 * k, 0]), ref)
        # equal and opposite forces at every step
        assert np.allclose(f[:, 2 * k], -f[:, 2 * k + 1], rtol=0, atol=1e-9 * ref[1])


def test_2_sphere_plane_rigid_and_elastic():
    R, v0 = 0.10, 0.2
    spheres = [_elastic(name="al_alloy", density=2699, youngs_modulus=7.0e10, poisson_ratio=0.33),
               _elastic(name="mg_alloy", density=1800, youngs_modulus=4.0e10, poisson_ratio=0.35)]
    plate = td.Material("steel_plate", density=7800, youngs_modulus=2.1e11, poisson_ratio=0.29, restitution=0.3,
                        friction=0.6)
    sc = td.Scene(bounds=([0, 0, 0], [2.0, 1.0, 0.5]), gravity=(0, 0, 0))
    # two floors side by side: the rigid one under x < 1 m, the elastic plate (an outside box) under x > 1 m
    sc.add_wall(td.geometry.WallBox(lo=[0.0, 0.0, -0.1], hi=[0.9, 1.0, 0.1], inside=False), material=RIGID,
                name="rigid")
    sc.add_wall(td.geometry.WallBox(lo=[1.1, 0.0, -0.1], hi=[2.0, 1.0, 0.1], inside=False), material=plate,
                name="plate")
    cases = []
    for k, m in enumerate(spheres):
        mass = 4 / 3 * math.pi * R ** 3 * m.density
        for x0, wall in ((0.45, RIGID), (1.55, plate)):
            # the pair's restitution and friction stay those of the sphere (1, 0): elastic and frictionless
            sc.set_pair(m, wall, restitution=1.0, friction=0.0)
            ref = hertz_reference(mass, R, _e_star(m, wall), v0)
            gap = 0.05 * ref[2] * v0
            sc.add_particles(positions=[[x0, 0.25 + 0.5 * k, 0.1 + R + gap]], radii=R, material=m,
                             velocities=[[0, 0, -v0]])
            cases.append(ref)
    # the rigid plane is 20-27 % stiffer than the steel plate: a wrong pair row cannot pass
    assert cases[0][0] < 0.9 * cases[1][0]
    dt = min(r[2] for r in cases) / 200
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=dt)
    t, x, f = _record(sim, int(1.3 * max(r[2] for r in cases) / dt))
    for k, ref in enumerate(cases):
        _check_hertz(t, R - (x[:, k, 2] - 0.1), np.abs(f[:, k, 2]), ref)


def test_3_restitution_set_by_the_pair():
    R, v0 = 2.55e-3, 3.9
    sphere = dict(density=4000, youngs_modulus=3.8e11, poisson_ratio=0.23, friction=0.0)
    wall = td.Material("cast_iron", density=7000, youngs_modulus=1.0e11, poisson_ratio=0.25, restitution=0.4,
                       friction=0.0)
    sc = td.Scene(bounds=([0, 0, 0], [0.2, 0.02, 0.02]), gravity=(0, 0, 0))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=wall, name="floor")
    expected = []
    mass = 4 / 3 * math.pi * R ** 3 * sphere["density"]
    tc = hertz_reference(mass, R, 1 / ((1 - 0.23 ** 2) / 3.8e11 + (1 - 0.25 ** 2) / 1.0e11), v0)[2]
    for k, e in enumerate((0.1, 0.3, 0.5, 0.7, 0.9, None)):
        m = td.Material(f"al_oxide_{k}", restitution=0.9, **sphere)
        if e is None:
            e = math.sqrt(0.9 * 0.4)           # mixed: geometric mean of the sphere's and the wall's
        else:
            sc.set_pair(m, wall, restitution=e)
        sc.add_particles(positions=[[0.01 + 0.03 * k, 0.01, R + 0.05 * tc * v0]], radii=R, material=m,
                         velocities=[[0, 0, -v0]])
        expected.append(e)
    dt = tc / 200
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=dt)
    sim.run(steps=int(1.5 * tc / dt))
    vz = sim.snapshot()["velocity"][:, 2]
    for e, v in zip(expected, vz):
        assert abs(v / (e * v0) - 1) < TOL, (e, v / v0)


def test_4_oblique_gross_sliding():
    R, v0, mu = 2.55e-3, 3.9, 0.092
    e = 0.5
    wall = td.Material("cast_iron", density=7000, youngs_modulus=1.0e11, poisson_ratio=0.25, restitution=e,
                       friction=0.3)
    sc = td.Scene(bounds=([0, 0, 0], [0.3, 0.02, 0.02]), gravity=(0, 0, 0))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=wall, name="floor")
    angles = [math.radians(a) for a in (45.0, 60.0, 75.0, 85.0)]
    mass = 4 / 3 * math.pi * R ** 3 * 4000
    tc = hertz_reference(mass, R, 1 / ((1 - 0.23 ** 2) / 3.8e11 + (1 - 0.25 ** 2) / 1.0e11), v0)[2]
    cases = []
    for k, th in enumerate(angles):
        assert math.tan(th) > 3.5 * mu * (1 + e)         # gross sliding throughout the contact
        by_pair = k % 2 == 0
        # the sphere's own friction: 0.092 by set_pair, or mixed: sqrt(mu_s * 0.3) = 0.092
        m = td.Material(f"al_oxide_{k}", density=4000, youngs_modulus=3.8e11, poisson_ratio=0.23, restitution=e,
                        friction=0.5 if by_pair else mu ** 2 / 0.3)
        if by_pair:
            sc.set_pair(m, wall, friction=mu)
        vn, vt = v0 * math.cos(th), v0 * math.sin(th)
        sc.add_particles(positions=[[0.02 + 0.07 * k, 0.01, R + 0.05 * tc * vn]], radii=R, material=m,
                         velocities=[[vt, 0, -vn]])
        cases.append((vn, vt))
    dt = tc / 200
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=dt)
    sim.run(steps=int(1.5 * tc / dt))
    s = sim.snapshot()
    for k, (vn, vt) in enumerate(cases):
        assert abs(s["velocity"][k, 2] / (e * vn) - 1) < TOL
        vt_ref = vt - mu * (1 + e) * vn
        w_ref = 2.5 * mu * (1 + e) * vn / R
        assert abs(s["velocity"][k, 0] / vt_ref - 1) < TOL, (k, s["velocity"][k, 0], vt_ref)
        assert abs(s["angular_velocity"][k, 1] / w_ref - 1) < TOL, (k, s["angular_velocity"][k], w_ref)
