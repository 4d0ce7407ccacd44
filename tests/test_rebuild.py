"""The parallel neighbour rebuild (atomic counting sort + block prefix sums, the GPU path) against the
serial one (the CPU path): the same permutation, lists and trajectories bit for bit."""
import numpy as np
import pytest

import taichidem as td
from taichidem.engine import EngineOptions
from taichidem.insertion import fill_box

L = np.array([0.6e-3, 0.5e-3, 0.55e-3])


def _run(parallel, steps=1500, **options):
    # blocks of 64 entries: the 1,000-odd particles and cells span many blocks of the scan
    opts = EngineOptions(parallel_rebuild=parallel, scan_block=64, **options)
    rng = np.random.default_rng(5)
    d = rng.uniform(20e-6, 60e-6, 1400)               # D90/D10 ~ 2.5: cells hold 0 to ~10 spheres
    x, r = fill_box([0, 0, 0], L, d, rng=5, periodic=(True, True, False))
    v = rng.normal(0.0, 0.6, (len(r), 3))            # fast enough for tens of rebuilds
    mat = td.Material("m", density=2500.0, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5,
                      friction=0.5)
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, False), gravity=(0, 0, -9.81))
    sc.add_particles(positions=x, radii=r, material=mat, velocities=v)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, L[2]], normal=[0, 0, -1]), material=mat)
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=2e-8, engine_options=opts)
    assert sim.engine.parallel_rebuild is parallel
    sim.run(steps=steps)
    e = sim.engine
    n = sim.n_particles
    tot = int(e.total[None])
    return {"snap": sim.snapshot(), "rebuilds": sim.n_rebuilds, "perm": e.perm.to_numpy()[:n],
            "nb_start": e.nb_start.to_numpy()[: n + 1], "j": sim._store.j.to_numpy()[:tot],
            "cell_start": e.cell_start.to_numpy()}


def test_parallel_rebuild_matches_serial_bit_for_bit():
    a = _run(False)
    b = _run(True)
    assert a["rebuilds"] == b["rebuilds"] >= 10
    for k in ("perm", "nb_start", "j", "cell_start"):
        assert np.array_equal(a[k], b[k]), k
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        assert np.array_equal(a["snap"][k], b["snap"][k]), k


@pytest.mark.gpu_path          # the parallel rebuild's block scans (the GPU path)
def test_block_scan_totals():
    """nb_start is the exclusive prefix sum of the row lengths and ends at the list size."""
    b = _run(True, steps=10)
    st = b["nb_start"]
    assert st[0] == 0 and np.all(np.diff(st) >= 0) and st[-1] == len(b["j"])
    cs = b["cell_start"]
    assert cs[0] == 0 and np.all(np.diff(cs) >= 0) and cs[-1] <= len(b["perm"])


def test_rebuild_shortcuts_match_plain_scan_bit_for_bit():
    """The partner cache of the counting scan (rows longer than ``EngineOptions.candidate_cache`` are
    scanned again) and the
    z-column ranges (z not periodic here) must build the same lists in the same order as a plain
    cell-by-cell scan that rescans every row: the same trajectories bit for bit. A cache of 3 sends
    almost every row (about 10-40 partners) down the rescan path."""
    a = _run(False, steps=1200, candidate_cache=64, z_column=True)
    b = _run(False, steps=1200, candidate_cache=3, z_column=False)
    lens = np.diff(a["nb_start"])
    assert lens.max() > 3 and (lens <= 64).all()      # a: every row from the cache; b: nearly all rescanned
    assert a["rebuilds"] == b["rebuilds"] >= 8
    for k in ("perm", "nb_start", "j", "cell_start"):
        assert np.array_equal(a[k], b[k]), k
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        assert np.array_equal(a["snap"][k], b["snap"][k]), k


@pytest.mark.parametrize("half_list", [False, True])
def test_contact_history_is_carried_over_rebuilds(f64, half_list):
    """Issue #2: per-contact history persists across neighbour rebuilds (carried over by partner id).
    Three spheres in a row, pressed together (overlap 0.5 % of R) and sheared: the middle one moves along
    y against the outer two. The tangential springs grow every step; a run with a forced rebuild every
    7 steps (the list is rebuilt, particles are re-sorted and the histories found by partner id) must
    give the same velocities as a run without rebuilds, to the bit: two contacts per sphere at most and
    the same summation order. A history lost at a rebuild would reset a spring to one step's increment
    (the check compares the springs after 200 steps: a reset one would be 7x too small or less)."""
    R = 30e-6
    mat = td.Material("m", density=2500.0, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5,
                      friction=0.9)
    x = np.array([[1e-4, 1e-4, 1e-4], [1e-4 + 1.99 * R, 1e-4, 1e-4], [1e-4 + 3.98 * R, 1e-4, 1e-4]])
    v = np.array([[0.0, -0.005, 0.0], [0.0, 0.01, 0.0], [0.0, -0.005, 0.0]])
    out = []
    for forced in (False, True):
        sc = td.Scene(bounds=([0, 0, 0], [4e-4, 3e-4, 2e-4]), periodic=(False, True, False), gravity=(0, 0, 0))
        sc.add_particles(positions=x, radii=[R] * 3, material=mat, velocities=v)
        model = td.models.ContactModel(normal=td.models.NormalHertz(),
                                       tangential=td.models.TangentialMindlin(damping=False))
        sim = td.Simulation(sc, model, dt=1e-9, skin=0.5 * R, half_list=half_list)
        for _ in range(200 // 7):
            sim.run(steps=7)
            if forced:
                sim._rebuild()
        sim.run(steps=200 - 7 * (200 // 7))
        s = sim.snapshot(contacts=True)
        out.append((s, sim.n_rebuilds))
    (a, na), (b, nb) = out
    assert nb >= na + 28                          # the forced run rebuilt 28 more times
    np.testing.assert_array_equal(a["velocity"], b["velocity"])
    ft = np.linalg.norm(b["contact_tangential_force"], axis=1)
    fn = np.abs(b["contact_normal_force"])
    assert (fn > 0).sum() == 2                    # two contacts (each pair listed once)
    # sticking springs (no tangential damping): |F_t| = k_t |s|, |s| ~ 200 dt |v_rel| = 3e-9 m, well below
    # the Coulomb limit; k_t = 8 G* a, a = sqrt(R* δ), G* = G/(2(2-ν)) for a pair of equal spheres. The springs
    # themselves slow the relative sliding (linear and spin, ~5 % less displacement in 200 steps), hence
    # 15 %; a spring reset at a rebuild would hold at most 7 of the 200 steps' displacement (-96 %)
    G = 1e8 / (2 * 1.3)
    Gs = G / (2 * (2 - 0.3))
    a_c = np.sqrt(0.5 * R * 0.01 * R)
    kt = 8 * Gs * a_c
    touching = fn > 0
    np.testing.assert_allclose(ft[touching], kt * 200 * 1e-9 * 0.015, rtol=0.15)
