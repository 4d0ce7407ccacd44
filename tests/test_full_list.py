"""The full neighbour list (every pair in both partners' rows, evaluated from both sides): against brute
force, serial against parallel drivers, and on request for models with per-side torques. Also the
packings shared by the half-list tests."""
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import taichidem as td
from taichidem.insertion import fill_box

E_Y, NU, RHO = 1e8, 0.3, 2500.0
L = np.array([0.6e-3, 0.5e-3, 0.55e-3])


def _mat(mu=0.5):
    return td.Material("m", density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, restitution=0.5, friction=mu)


def _box(seed=3, grow=1.08, n=2500):
    """A random polydisperse periodic packing, radii then grown by ``grow`` so that many pairs overlap."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(20e-6, 50e-6, n)
    x, r = fill_box([0, 0, 0], L, d, rng=seed, periodic=(True, True, True))
    return x, r * grow


def _sim(x, r, v=None, w=None, model=None, walls=False, **kw):
    mat = _mat()
    per = (True, True, not walls)
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=per, gravity=(0, 0, -9.81 if walls else 0.0))
    sc.add_particles(positions=x, radii=r, material=mat, velocities=v, angular_velocities=w)
    if walls:
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, L[2]], normal=[0, 0, -1]), material=mat)
    kw.setdefault("half_list", False)       # the two-sided full list
    # the packings overlap on purpose (radii grown by 8 %, up to 0.24 of the smaller radius): the start
    # check (which refuses overlaps above 0.05 R) and the running guards are off here
    kw.setdefault("guards", "off")
    return td.Simulation(sc, model or td.models.hertz_mindlin(), dt=2e-8, **kw)


def _brute_hertz(x, r):
    """Net Hertz force on every sphere of a static periodic configuration (zero velocity, zero history:
    damping and friction vanish), by brute force over all overlapping pairs."""
    Es = E_Y / (2 * (1 - NU ** 2))
    tree = cKDTree(np.mod(x, L), boxsize=L)
    pairs = tree.query_pairs(2 * r.max(), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = x[i] - x[j]
    d -= L * np.round(d / L)
    dist = np.linalg.norm(d, axis=1)
    delta = r[i] + r[j] - dist
    t = delta > 0
    i, j, d, dist, delta = i[t], j[t], d[t], dist[t], delta[t]
    Rs = r[i] * r[j] / (r[i] + r[j])
    fn = 4.0 / 3.0 * Es * np.sqrt(Rs) * delta ** 1.5
    fv = (fn / dist)[:, None] * d
    F = np.zeros_like(x)
    np.add.at(F, i, fv)
    np.add.at(F, j, -fv)
    return F, float(fn.max()), int(t.sum())


def test_static_forces_equal_brute_force(f64):
    """Zero velocities and history: only the Hertz springs act, so the net force on every sphere is the
    brute-force sum. 1e-11 of the largest pair force: f64 round-off of sums of ~10 terms."""
    x, r = _box()
    Fref, fscale, npairs = _brute_hertz(x, r)
    assert npairs > 500
    sim = _sim(x, r)
    assert not sim.engine.half
    s = sim.snapshot()
    np.testing.assert_allclose(s["force"], Fref, rtol=0, atol=1e-11 * fscale)
    assert np.abs(s["torque"]).max() == 0.0


def test_serial_multi_step_path_bit_identical(f64):
    """The serial block kernel and the parallel per-step kernels, full list, with rebuilds: each
    particle gathers over its own row in the same order, so the runs agree to the bit."""
    x, r = _box(seed=9, grow=1.02, n=1000)
    rng = np.random.default_rng(2)
    v = rng.normal(0, 0.5, x.shape)
    snaps = []
    for serial_below in (10_000, 0):
        sim = _sim(x, r, v, walls=True, serial_below=serial_below)
        assert sim.serial_steps is (serial_below > 0)
        sim.run(steps=400)
        assert sim.n_rebuilds > 1
        snaps.append(sim.snapshot())
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        np.testing.assert_array_equal(snaps[0][k], snaps[1][k])


def test_models_with_per_side_torque_take_the_full_list_on_request(f64):
    """Constant-torque rolling (a per-side torque) gets the half list by default
    (``tests/test_per_side_torque.py``); the two-sided full list stays available for it."""
    x, r = _box(seed=4, grow=1.0, n=300)
    model = td.models.ContactModel(normal=td.models.NormalHertz(), damping=td.models.DampingRestitution(),
                                   tangential=td.models.TangentialMindlin(),
                                   rolling=td.models.RollingConstantTorque())
    assert not model.pair_symmetric and model.once_per_pair
    mat = td.Material("m", density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, restitution=0.5, friction=0.5,
                      rolling_friction=0.1)
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, True), gravity=(0, 0, 0))
    sc.add_particles(positions=x, radii=r, material=mat)
    assert td.Simulation(sc, model, dt=2e-8).engine.half
    assert not td.Simulation(sc, model, dt=2e-8, half_list=False).engine.half
    assert td.models.hertz_mindlin().history_parity() == (-1, -1, -1)
