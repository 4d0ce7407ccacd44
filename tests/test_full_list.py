"""Pair buffer (each pair evaluated once, gathered with ± by both partners) against brute force and
against the evaluation from both sides."""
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
    kw.setdefault("half_list", False)       # without the pair buffer: the two-sided full list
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


def test_static_forces_equal_brute_force_and_both_sides(f64):
    x, r = _box()
    Fref, fscale, npairs = _brute_hertz(x, r)
    assert npairs > 500
    got = {}
    for pb in (True, False):
        sim = _sim(x, r, pair_buffer=pb)
        assert sim.engine.pairbuf is pb
        s = sim.snapshot()
        got[pb] = s
        np.testing.assert_allclose(s["force"], Fref, rtol=0, atol=1e-11 * fscale)
        assert np.abs(s["torque"]).max() == 0.0
    np.testing.assert_allclose(got[True]["force"], got[False]["force"], rtol=0, atol=1e-13 * fscale)


def test_dynamic_run_with_rebuilds_matches_both_sides(f64):
    """Moving, rotating, frictional spheres between two walls: the pair buffer and the two-sided
    evaluation agree to round-off, with neighbour rebuilds (history carried over) on the way."""
    x, r = _box(seed=5, grow=1.02, n=1400)
    rng = np.random.default_rng(1)
    v = rng.normal(0, 0.5, x.shape)
    w = rng.normal(0, 2e4, x.shape)
    out = {}
    for pb in (True, False):
        sim = _sim(x, r, v, w, walls=True, pair_buffer=pb, serial_below=0)
        sim.run(steps=600)
        assert sim.n_rebuilds > 2
        out[pb] = (sim.snapshot(contacts=True), sim)
    a, b = out[True][0], out[False][0]
    assert np.abs(a["position"] - b["position"]).max() < 1e-9 * r.min()
    fs = np.abs(b["contact_normal_force"]).max()
    assert fs > 0
    oa = np.lexsort(a["contact_pairs"].T[::-1])     # the order of the list rows may differ
    ob = np.lexsort(b["contact_pairs"].T[::-1])
    np.testing.assert_array_equal(a["contact_pairs"][oa], b["contact_pairs"][ob])
    np.testing.assert_allclose(a["contact_normal_force"][oa], b["contact_normal_force"][ob], rtol=0,
                               atol=1e-6 * fs)
    # the tangential history of the reported side (mirrored from the pair owner) is the same
    assert np.abs(b["contact_tangential_force"]).max() > 0
    np.testing.assert_allclose(a["contact_tangential_force"][oa], b["contact_tangential_force"][ob], rtol=0,
                               atol=1e-6 * fs)


@pytest.mark.parametrize("pair_buffer", [True, False])
def test_serial_multi_step_path_bit_identical(f64, pair_buffer):
    x, r = _box(seed=9, grow=1.02, n=1000)
    rng = np.random.default_rng(2)
    v = rng.normal(0, 0.5, x.shape)
    snaps = []
    for serial_below in (10_000, 0):
        sim = _sim(x, r, v, walls=True, serial_below=serial_below, pair_buffer=pair_buffer)
        assert sim.engine.pairbuf is pair_buffer
        assert sim.serial_steps is (serial_below > 0)
        sim.run(steps=400)
        assert sim.n_rebuilds > 1
        snaps.append(sim.snapshot())
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        np.testing.assert_array_equal(snaps[0][k], snaps[1][k])


def test_models_with_per_side_torque_use_two_sided_evaluation(f64):
    x, r = _box(seed=4, grow=1.0, n=300)
    model = td.models.ContactModel(normal=td.models.NormalHertz(), damping=td.models.DampingRestitution(),
                                   tangential=td.models.TangentialMindlin(),
                                   rolling=td.models.RollingConstantTorque())
    assert not model.pair_symmetric
    mat = td.Material("m", density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, restitution=0.5, friction=0.5,
                      rolling_friction=0.1)
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, True), gravity=(0, 0, 0))
    sc.add_particles(positions=x, radii=r, material=mat)
    assert not td.Simulation(sc, model, dt=2e-8).engine.pairbuf
    assert not td.Simulation(sc, td.models.hertz_mindlin(), dt=2e-8).engine.pairbuf   # off by default
    with pytest.raises(ValueError, match="pair-symmetric"):
        td.Simulation(sc, model, dt=2e-8, pair_buffer=True)
    assert td.models.hertz_mindlin().history_parity() == (-1, -1, -1)


def test_rolling_and_twisting_terms_use_the_pair_buffer(f64):
    """EPSD rolling and SDS twisting torques are exactly opposite on the two spheres of a pair, so the
    pair buffer evaluates them once (the torque stored for the partner). Moving, spinning spheres
    between two walls with rebuilds: the pair buffer and the two-sided evaluation agree to round-off
    (the two differ only in the order of the sums; 600 steps keep that far below the tolerances)."""
    x, r = _box(seed=6, grow=1.02, n=1400)
    rng = np.random.default_rng(3)
    v = rng.normal(0, 0.5, x.shape)
    w = rng.normal(0, 2e4, x.shape)
    model = td.models.ContactModel(normal=td.models.NormalHertz(), damping=td.models.DampingRestitution(),
                                   tangential=td.models.TangentialMindlin(), rolling=td.models.RollingEPSD(),
                                   twisting=td.models.TwistingSDS())
    assert model.pair_symmetric and model.applies_torque
    assert model.history_parity() == (-1, -1, -1, -1, -1, -1, 1)
    mat = td.Material("m", density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, restitution=0.5, friction=0.5,
                      rolling_friction=0.2)
    out = {}
    for pb in (True, False):
        sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, False), gravity=(0, 0, -9.81))
        sc.add_particles(positions=x, radii=r, material=mat, velocities=v, angular_velocities=w)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, L[2]], normal=[0, 0, -1]), material=mat)
        sim = td.Simulation(sc, model, dt=2e-8, pair_buffer=pb, serial_below=0, half_list=False)
        assert sim.engine.pairbuf is pb
        sim.run(steps=600)
        assert sim.n_rebuilds > 2
        out[pb] = sim.snapshot()
    a, b = out[True], out[False]
    assert np.abs(a["position"] - b["position"]).max() < 1e-9 * r.min()
    ws = np.abs(b["angular_velocity"]).max()
    assert np.abs(a["angular_velocity"] - b["angular_velocity"]).max() < 1e-7 * ws
    ts = np.abs(b["torque"]).max()
    assert ts > 0
    assert np.abs(a["torque"] - b["torque"]).max() < 1e-6 * ts


def _shell_scene(n_small=32, seed=0):
    """One big sphere (R = 100 µm) added last, with ``n_small`` small spheres (r = 20 µm) around it on a
    shell, half of them overlapping it and half a few µm out (within the skin), all moving radially in
    or out at 0.3-0.6 m/s so that contacts begin and end during the run. The box holds one cell per
    axis, so the cell sort keeps the order of addition: every partner of the big sphere has a smaller
    index, and its row holds exactly ``n_small`` non-owned entries."""
    rng = np.random.default_rng(seed)
    R, r = 100e-6, 20e-6
    c = np.array([150e-6, 150e-6, 150e-6])
    u = rng.normal(size=(n_small, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    # spread the directions (repel on the unit sphere) so that the small spheres do not overlap each other
    for _ in range(200):
        d = u[:, None, :] - u[None, :, :]
        q = np.linalg.norm(d, axis=2) + np.eye(n_small)
        u += 0.01 * (d / q[:, :, None] ** 3).sum(axis=1)
        u /= np.linalg.norm(u, axis=1)[:, None]
    gap = np.where(np.arange(n_small) % 2 == 0, -1.0e-6, 2.0e-6)
    x = np.vstack([c + (R + r + gap)[:, None] * u, c])
    radii = np.r_[np.full(n_small, r), R]
    speed = rng.uniform(0.3, 0.6, n_small) * np.where(gap < 0, 1.0, -1.0)   # overlapping ones move out
    v = np.vstack([speed[:, None] * u, np.zeros(3)])
    mat = _mat()
    sc = td.Scene(bounds=([0, 0, 0], [300e-6] * 3), periodic=(False, False, False), gravity=(0, 0, 0))
    sc.add_particles(positions=x, radii=radii, material=mat, velocities=v,
                     angular_velocities=rng.normal(0, 1e4, (n_small + 1, 3)))
    return sc


def test_active_entry_mask_is_bit_identical_to_the_flag_scan(f64):
    """Pass 2 of the pair buffer visits a row's active non-owned entries through a bit mask (rows of up
    to ``EngineOptions.pair_mask_bits`` such entries) or by scanning the ``in_contact`` flags (longer rows).
    Both give the same sums in the same order, so a run must be bit-identical to the flag scan alone
    (pair_mask_bits = -1).
    Two scenes: moving, spinning polydisperse spheres between walls with a limit of 1 (rows on both
    sides of it, rebuilds on the way), and the big sphere whose row holds exactly 32 non-owned entries
    (every bit of the mask in use) with contacts beginning and ending."""
    from taichidem.engine import EngineOptions
    model = td.models.ContactModel(normal=td.models.NormalHertz(), damping=td.models.DampingRestitution(),
                                   tangential=td.models.TangentialMindlin(), rolling=td.models.RollingEPSD())
    x, r = _box(seed=5, grow=1.02, n=1400)
    rng = np.random.default_rng(4)
    v, w = rng.normal(0, 0.5, x.shape), rng.normal(0, 2e4, x.shape)
    cases = (("box", 1, lambda o: _sim(x, r, v, w, model=model, walls=True, pair_buffer=True, serial_below=0,
                                       engine_options=o), 300),
             ("shell", 32, lambda o: td.Simulation(_shell_scene(), model, dt=2e-9, pair_buffer=True,
                                                   serial_below=0, engine_options=o), 150))
    for name, mask_bits, make, steps in cases:
        snaps = []
        for bits in (mask_bits, -1):
            sim = make(EngineOptions(pair_mask_bits=bits))
            e, n = sim.engine, sim.n_particles
            start = e.nb_start.to_numpy()
            nn = start[1:n + 1] - start[:n] - e.nb_own.to_numpy()[:n]
            if name == "shell":
                assert nn.max() == 32
            else:
                assert (nn > 1).sum() > 50 and (nn == 1).sum() > 50
            sim.run(steps=steps)
            snaps.append((sim.snapshot(), sim.n_rebuilds))
        (a, ra), (b, rb) = snaps
        assert ra == rb and (name == "shell" or ra > 1)
        assert np.abs(a["force"]).max() > 0
        for k in ("position", "velocity", "angular_velocity", "force", "torque"):
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{name}: {k}")
