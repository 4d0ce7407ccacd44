"""The kernels of one Sleep check (taichidem.sleep_check) against the numpy reference of the same rules
(``Sleep(reference=True)``): the same masks, counts and at-rest counters at every check of a blade
pushing into a sleeping bed, on the half and the full neighbour list; and the kernel's wall distances
against ``sleep.wall_distance`` for every wall shape. SI units."""
import math
import os

import numpy as np
import pytest
import taichi as ti

import taichidem as td
from taichidem.sleep_check import _k_near, wall_shape, wall_table

R = 50e-6                 # [m]
NX, NZ = 6, 3


class _Compare:
    """An operation fired just before ``op`` (same trigger): classifies the current state with the
    kernels and with the reference, each on its own copy of the counters, and records both."""

    def __init__(self, op):
        self.op, self.rows = op, []

    def __call__(self, sim):
        op = self.op
        op._grow(sim.next_particle_id)
        plan = op._wall_plan(sim)
        out = []
        for ref in (True, False):
            saved, op.count = op.count, op.count.copy()
            go, wake, counts, _, _ = op._classify(sim, plan, reference=ref)
            out.append((go.copy(), wake.copy(), counts, op.count.copy()))
            op.count = saved
        self.rows.append(out)


@pytest.mark.parametrize("half,precision", [(True, "f64"), (False, "f64"), (True, "f32")],
                         ids=["half-list", "full-list", "f32"])
def test_kernel_check_equals_reference(f64, half, precision):
    # free-standing columns (pitch 2.2 R) of a simple-cubic bed on a floor; a blade (solid box, edge at
    # 2 R) moves in along +x at 0.05 m/s. The bed falls asleep, the window and the pushed spheres wake
    # it, wake_hops 3 spreads along the frozen contacts of each column.
    if precision != "f64":
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision=precision)
    mat = td.Material("steel", density=7800.0, youngs_modulus=2.1e8, poisson_ratio=0.3, restitution=0.3,
                      friction=0.5, rolling_friction=0.1)
    pitch = 2.2 * R
    g = (np.arange(NX) + 0.5) * pitch
    X, Y, Z = np.meshgrid(g, g, R + 2 * R * np.arange(NZ), indexing="ij")
    x = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    Ly = NX * pitch
    sc = td.Scene(bounds=([-1e-3, 0.0, -2 * R], [Ly + 1e-3, Ly, 30 * R]), periodic=(False, True, False),
                  gravity=(0, 0, -9.81))
    sc.add_particles(positions=x, radii=np.full(len(x), R), material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    blade = td.geometry.WallBox(lo=[-0.6e-3, -math.inf, 2 * R], hi=[-1.5 * R, math.inf, 40 * R], inside=False)
    sc.add_wall(blade, material=mat, motion=td.geometry.MotionLinear([0.05, 0.0, 0.0], start_time=0.0),
                name="blade")
    sim = td.Simulation(sc, td.models.hertz_mindlin(rolling=td.models.RollingEPSD()), half_list=half)
    assert sim.half_list == half
    op = td.Sleep(speed=2e-4, checks=2, recoater="blade", window=0.5 * R, lookahead=R, wake_hops=3)
    cmp_ = _Compare(op)
    sim.add_operation(cmp_, td.Every(steps=100))          # fires before op: the same state
    sim.add_operation(op, td.Every(steps=100))
    sim.run(steps=6000)
    assert len(cmp_.rows) == 60
    for k, (ref, ker) in enumerate(cmp_.rows):
        for a, b, name in zip(ref, ker, ("go", "wake", "counts", "count")):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f"check {k}: {name}")
    # not vacuous: spheres fell asleep and woke, by the window and by the pushed spheres
    assert sum(h[3] for h in op.history) > 50 and sum(h[4] for h in op.history) > 5
    assert max(h[2] for h in op.history) > 50


@pytest.mark.parametrize("wall", [
    td.geometry.WallPlane(origin=[0.1, 0, 0.2], normal=[0, 0.6, 0.8]),
    td.geometry.WallBox(lo=[0, -math.inf, 0], hi=[1, math.inf, 1], inside=False),
    td.geometry.WallBox(lo=[-1, -1, -1], hi=[1, 2, 1.5], inside=True),
    td.geometry.WallCylinder(center=[0, 0, 0], axis=[0, 1, 0], radius=0.5),
    td.geometry.WallCylinder(center=[0, 0, 0], axis=[0, 0, 1], radius=0.7, length=1.0),
    td.geometry.WallCylinder(center=[0.1, 0, 0], axis=[1, 0, 0], radius=1.2, inside=True),
], ids=["plane", "box", "box-inside", "cylinder", "cylinder-capped", "cylinder-inside"])
def test_kernel_wall_distance_matches_reference(f64, wall):
    from taichidem.sleep import wall_distance
    rng = np.random.default_rng(3)
    n = 400
    x = rng.uniform(-2.0, 2.0, (n, 3))
    r = rng.uniform(0.0, 0.5, n)
    # poses: a rotation with translations along a line (the kernel skips poses by the 1-Lipschitz
    # bound), and two different rotations (every pose evaluated)
    c, s_ = math.cos(0.4), math.sin(0.4)
    Rm = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    R2 = np.array([[1.0, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]])
    t0 = np.array([0.2, -0.1, 0.3])
    line = t0 + np.linspace(0.0, 1.0, 20)[:, None] * np.array([0.8, 0.0, -0.3])
    xf, rf = ti.Vector.field(3, ti.f64, n), ti.field(ti.f64, n)
    xf.from_numpy(x)
    rf.from_numpy(r)
    code, par = wall_shape(wall)
    for Rs, ts in ((np.repeat(Rm[None], len(line), 0), line), (np.stack([Rm, R2]), np.stack([t0, -t0]))):
        d = np.min([wall_distance(wall, Rk, tk, x) for Rk, tk in zip(Rs, ts)], axis=0)
        for reach in (0.0, 0.3):
            near = np.zeros(n, np.int8)
            # mode 1: a hit where distance < (reach + r) + 0 at one of the poses
            _k_near(n, xf, rf, *wall_table([(code, par, Rs, ts, 1, reach, 0.0, 0.0)]), near)
            want = d < reach + r
            # the kernel and numpy sum R^T (x - t) in possibly different orders: a point within 1e-12 of
            # the threshold could fall on either side (none does with this seed: the test stays exact)
            assert np.abs(d - (reach + r)).min() > 1e-12
            np.testing.assert_array_equal(near != 0, want)
            assert 0 < want.sum() < n                 # both outcomes occur
