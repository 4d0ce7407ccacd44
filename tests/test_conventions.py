"""Named conventions of the terms that other codes compute differently (issue 23): rolling friction
``RollingConstantTorque(convention="edem" | "liggghts")`` and the Coulomb limit of
``TangentialMindlin(sliding="edem" | "liggghts" | "lammps")``.

Each option is checked on single contacts against the peer's formula, written out here from the peer's
source (LIGGGHTS-PUBLIC 3.8 ``src/rolling_model_cdt.h``, ``src/tangential_model_history.h``,
``src/normal_model_hertz.h``, ``src/surface_model_default.h``; LAMMPS ``src/GRANULAR/pair_granular.cpp``,
``tangential mindlin``), through the public API (Scene, Simulation, snapshot) and, where the stored
spring must be read, on one hand-made contact record (``term_probe.TermProbe``, the record the engine
builds). SI units.
"""
import math

import numpy as np
import pytest

import taichidem as td
from helpers import effective_modulus
from sphere_plane import DT, G, R as R_PLANE, hm, sphere_on_plane
from term_probe import TermProbe

M = td.models
RHO, E_Y, NU = 7800.0, 2.1e9, 0.3            # [kg/m^3], [Pa], [-]
E_STAR = effective_modulus(E_Y, NU)          # sphere–sphere and sphere–wall, one material [Pa]
G_STAR = 1.0 / (2 * (2 - NU) / (E_Y / (2 * (1 + NU))))    # Mindlin G* [Pa]
MU_R = 0.1
R1, R2 = 12e-6, 19e-6                        # [m]


def _mat(mu=0.3, e=0.5):
    return td.Material("steel", density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, restitution=e, friction=mu,
                       rolling_friction=MU_R)


def _mass(r):
    return 4 / 3 * math.pi * r ** 3 * RHO


# ---------------------------------------------------------------------------------------------- rolling
# Pairs along x (sphere j at +x of sphere i, so n = -x̂), far apart from each other, plus one sphere on
# the floor z = 0. (radius i, radius j, ω_i, ω_j, v_x of i (j gets -v_x)) [m, m, rad/s, rad/s, m/s]
PAIRS = [
    ("equal", R1, R1, (0.0, 3e4, 0.0), (0.0, -1e4, 2e4), 0.0),
    ("unequal", R1, R2, (0.0, 2e4, -1e4), (0.0, 0.0, 1e4), 0.0),
    ("approaching", R1, R2, (0.0, 0.0, 2e4), (0.0, 1e4, 0.0), 0.25),   # damping: total ≠ elastic force
    ("twist", R1, R2, (1e4, 1e4, 0.0), (0.0, 0.0, 0.0), 0.0),          # w has a part along n
]
W_SPIN = (2e4, 0.0, 1e4)          # the wall sphere's ω [rad/s] (a part along the wall normal too)
DT_ROLL = 1e-12                    # [s]


def _rolling_run(convention):
    """One step of the pairs and the wall sphere; returns (snapshot, sim). No gravity, no tangential
    term: each particle's torque is the rolling torque alone."""
    mat = _mat()
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1.2e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    for k, (_, ri, rj, wi, wj, vx) in enumerate(PAIRS):
        rs = ri * rj / (ri + rj)
        d = 0.01 * rs
        xi = np.array([2e-4, 2e-4 + 2e-4 * k, 5e-4])
        xj = xi + np.array([ri + rj - d, 0.0, 0.0])
        sc.add_particles(positions=[xi], radii=ri, material=mat, velocities=[[vx, 0, 0]], angular_velocities=[wi])
        sc.add_particles(positions=[xj], radii=rj, material=mat, velocities=[[-vx, 0, 0]], angular_velocities=[wj])
    sc.add_particles(positions=[[6e-4, 6e-4, R2 - 0.01 * R2]], radii=R2, material=mat, angular_velocities=[W_SPIN])
    model = M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(),
                           rolling=M.RollingConstantTorque(convention=convention))
    sim = td.Simulation(sc, model, dt=DT_ROLL)
    sim.run(steps=1)
    return sim.snapshot(), sim


@pytest.fixture(scope="module")
def rolled():
    return {c: _rolling_run(c) for c in ("edem", "liggghts")}


def _hertz(rs, d):
    return 4 / 3 * E_STAR * math.sqrt(rs) * d ** 1.5


def _perp(w, n):
    w = np.asarray(w, float)
    return w - w.dot(n) * n


# Tolerance of the torque checks: the reference is evaluated with the snapshot's ω, the torque with the
# predicted ω of the step, which differ by ½ dt T/I; for these spheres T/I ≤ 1e11 rad/s² (μ_r F R / I,
# F ≤ 2e-4 N), so over dt = 1e-12 s the change is ≤ 0.1 rad/s against |ω| ≥ 1e4 rad/s: ≤ 1e-5.
# Positions and the normal force are those of the evaluation exactly (snapshot after the step).
RTOL = 1e-4


@pytest.mark.parametrize("k", range(len(PAIRS)))
def test_rolling_pair_torque_matches_the_peer_formula(rolled, k):
    name, ri, rj, *_ = PAIRS[k]
    for conv in ("edem", "liggghts"):
        s, _ = rolled[conv]
        i, j = 2 * k, 2 * k + 1
        x, w = s["position"], s["angular_velocity"]
        d = x[i] - x[j]
        n = d / np.linalg.norm(d)
        delta = ri + rj - np.linalg.norm(d)
        rs = ri * rj / (ri + rj)
        wrel = w[i] - w[j]
        if conv == "edem":
            # τ_i = -μ_r |F_n| R_i ω̂_r with the total normal force (the snapshot force: no other force acts)
            fn = np.linalg.norm(s["force"][i])
            wr = _perp(wrel, n)
            ti = -MU_R * fn * ri * wr / np.linalg.norm(wr)
            tj = +MU_R * fn * rj * wr / np.linalg.norm(wr)
        else:
            # rolling_model_cdt.h: r = μ_r kn δn R_eff w/|w|, minus its normal part; i gets -r, j +r
            r = MU_R * _hertz(rs, delta) * rs * wrel / np.linalg.norm(wrel)
            r = _perp(r, n)
            ti, tj = -r, r
        np.testing.assert_allclose(s["torque"][i], ti, rtol=RTOL, atol=RTOL * np.linalg.norm(ti))
        np.testing.assert_allclose(s["torque"][j], tj, rtol=RTOL, atol=RTOL * np.linalg.norm(tj))


def test_rolling_conventions_differ_as_documented(rolled):
    se, sim_e = rolled["edem"]
    sl, sim_l = rolled["liggghts"]
    # equal spheres at rest (total = elastic force): the EDEM torque is twice LIGGGHTS's (R_i against R/2)
    np.testing.assert_allclose(se["torque"][0], 2 * sl["torque"][0], rtol=RTOL)
    # unequal pair: EDEM's lever arm is each particle's radius, LIGGGHTS's R* = R_iR_j/(R_i+R_j) for both
    np.testing.assert_allclose(se["torque"][2], sl["torque"][2] * R1 / (R1 * R2 / (R1 + R2)), rtol=RTOL)
    np.testing.assert_allclose(se["torque"][3], sl["torque"][3] * R2 / (R1 * R2 / (R1 + R2)), rtol=RTOL)
    # approaching pair: EDEM uses the total force (damping included), LIGGGHTS the elastic part only
    f_tot = np.linalg.norm(se["force"][4])
    d = R1 + R2 - np.linalg.norm(se["position"][4] - se["position"][5])
    f_el = _hertz(R1 * R2 / (R1 + R2), d)
    assert f_tot > 1.2 * f_el                 # the damping is a sizeable part of the total here
    # the LIGGGHTS form is pair-symmetric (exactly opposite torques) and runs on the half list
    for k in range(len(PAIRS)):
        np.testing.assert_array_equal(sl["torque"][2 * k], -sl["torque"][2 * k + 1])
    assert sim_l.model.pair_symmetric and sim_l.engine.half
    # the EDEM form is not pair-symmetric, but per side: the half list applies it to both sides of a pair
    assert not sim_e.model.pair_symmetric and sim_e.model.once_per_pair and sim_e.engine.half


def test_rolling_on_a_wall(rolled):
    """Sphere on the floor: EDEM -μ_r |F_n| R_i ω̂_r (ω_r = ω_i − ω_wall, tangential part); LIGGGHTS
    -μ_r kn δn cri ω̂_i, minus the normal part, with cri = R_i − δ/2 (surface_model_default.h)."""
    n = np.array([0.0, 0.0, 1.0])
    for conv in ("edem", "liggghts"):
        s, _ = rolled[conv]
        i = 2 * len(PAIRS)
        w = s["angular_velocity"][i]
        delta = R2 - s["position"][i][2]
        if conv == "edem":
            wr = _perp(w, n)
            ref = -MU_R * np.linalg.norm(s["force"][i]) * R2 * wr / np.linalg.norm(wr)
        else:
            ref = -_perp(MU_R * _hertz(R2, delta) * (R2 - 0.5 * delta) * w / np.linalg.norm(w), n)
        np.testing.assert_allclose(s["torque"][i], ref, rtol=RTOL, atol=RTOL * np.linalg.norm(ref))


def test_rolling_liggghts_hooke_uses_the_elastic_force_k_delta():
    """With a linear spring the elastic force is k δ (LIGGGHTS normal_model hooke: Fn_contact = kn δn):
    the term takes the exponent p = 1 from the normal term (bound by ContactModel) and uses kn δ / p."""
    k = 500.0
    mat = td.Material("lin", density=RHO, youngs_modulus=E_Y, poisson_ratio=NU, stiffness=k, restitution=0.5,
                      friction=0.3, rolling_friction=MU_R)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_particles(positions=[[0, 0, 0]], radii=R1, material=mat)
    model = M.ContactModel(normal=M.NormalHooke(), rolling=M.RollingConstantTorque(convention="liggghts"))
    probe = TermProbe(model, sc)
    d, rs = 1e-8, R1 / 2
    out = probe(d, rs, wrel=(0.0, 3.0, 4.0), Ri=R1)       # n = +z: w⊥ = (0, 3, 0), |w| = 5
    assert out["torque"] == pytest.approx([0.0, -MU_R * k * d * rs * 3 / 5, 0.0], rel=1e-12)


def test_rolling_liggghts_decelerates_pure_rolling_at_five_sevenths_mu_r_g():
    """The LIGGGHTS form on a plane also gives (5/7) μ_r g, up to its lever arm R − δ/2 (a 3e-4 relative
    change here) and its elastic normal force (m g at rest). Same tolerance and fit window as the EDEM
    check in test_rolling.py (0.5 %: elastic transients and the time step)."""
    v0 = 0.05
    sim, n, t = sphere_on_plane(hm(rolling=M.RollingConstantTorque(convention="liggghts")), mu_r=MU_R, v0=v0,
                                omega=(0.0, v0 / R_PLANE, 0.0))
    t_stop = v0 / (5 / 7 * MU_R * G)
    ts, vs = [0.0], [v0]
    for _ in range(int(0.9 * t_stop / DT) // 25):
        sim.run(steps=25)
        s = sim.snapshot()
        ts.append(s["time"])
        vs.append(s["velocity"][0, 0])
    ts, vs = np.array(ts), np.array(vs)
    sel = (vs > 0.2 * v0) & (vs < 0.8 * v0)
    slope = np.polyfit(ts[sel], vs[sel], 1)[0]
    assert -slope == pytest.approx(5 / 7 * MU_R * G, rel=5e-3)


def test_rolling_convention_is_validated_and_described():
    with pytest.raises(ValueError, match="convention"):
        M.RollingConstantTorque(convention="EDEM")
    assert M.RollingConstantTorque().convention == "edem"
    assert not M.RollingConstantTorque().pair_symmetric and M.RollingConstantTorque().per_side_torque
    d = M.RollingConstantTorque(convention="liggghts").describe()
    assert d["convention"] == "liggghts" and "pair_symmetric" not in d and "per_side_torque" not in d


def test_toml_passes_the_options():
    import os
    from taichidem.app.config import ConfigError, load_config
    box = os.path.join(os.path.dirname(__file__), "..", "examples", "configs", "box_settle.toml")
    st = load_config(box, {"model.rolling": {"type": "RollingConstantTorque", "convention": "liggghts"},
                           "model.tangential": {"type": "TangentialMindlin", "sliding": "lammps"}})
    assert st.model.rolling.convention == "liggghts" and st.model.pair_symmetric
    assert st.model.tangential.sliding == "lammps"
    with pytest.raises(ConfigError, match="convention"):
        load_config(box, {"model.rolling": {"type": "RollingConstantTorque", "convention": "cdt"}})


# ------------------------------------------------------------------------------------------- tangential
def _liggghts_history(shear, vt, dt, kt, gt, mu, fn):
    """tangential_model_history.h for a tangential v_t in a fixed tangent plane (the projection of the
    spring is then the identity): returns (F_t, shear)."""
    shear = shear + vt * dt
    ft = -kt * shear
    if kt * np.linalg.norm(shear) > mu * abs(fn):
        ft = ft * (mu * abs(fn) / (kt * np.linalg.norm(shear)))
        shear = -ft / kt
    else:
        ft = ft - gt * vt
    return ft, shear


def _lammps_mindlin(hist, vt, dt, kt, gt, mu, fn):
    """pair_granular.cpp, tangential mindlin (history = displacement): returns (F_s, history)."""
    hist = hist + vt * dt
    fs = -kt * hist - gt * vt
    fscrit = mu * abs(fn)
    if np.linalg.norm(fs) > fscrit:
        m = np.linalg.norm(fs)
        hist = -1.0 / kt * (fscrit * fs / m + gt * vt)
        fs = fs * fscrit / m
    return fs, hist


def _edem(s, vt, dt, kt, gt, mu, fn):
    s = s + vt * dt
    ft = -kt * s - gt * vt
    if np.linalg.norm(ft) > mu * abs(fn):
        ft = ft * (mu * abs(fn) / np.linalg.norm(ft))
        s = -ft / kt
    return ft, s


PEER = {"edem": _edem, "liggghts": _liggghts_history, "lammps": _lammps_mindlin}


@pytest.mark.parametrize("sliding", ["edem", "liggghts", "lammps"])
def test_mindlin_sliding_step_by_step_against_the_peer(sliding):
    """A contact loaded tangentially past the Coulomb limit, then reversed: every step's tangential
    force and stored spring against the peer's code (same arithmetic order up to rounding: 1e-10)."""
    mu = 0.3
    mat = _mat(mu=mu)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_particles(positions=[[0, 0, 0]], radii=R2, material=mat)
    model = M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(),
                           tangential=M.TangentialMindlin(sliding=sliding))
    probe = TermProbe(model, sc)
    rs, ms, dt = R2 / 2, _mass(R2) / 2, 2e-8
    d = 0.01 * rs
    a = math.sqrt(rs * d)
    kt = 8 * G_STAR * a
    ct = float(probe.tables[2][0, 0, 2])
    gt = ct * math.sqrt(kt * ms)
    fn = probe(d, rs, ms=ms, dt=0.0)["fn"]
    probe.reset()
    lim = mu * fn
    # v_t [m/s]. Here μF_n = 4.2e-5 N, k_t v dt = 7.2e-7 N a step at 0.02 m/s (dashpot 3.5e-6 N) and the
    # dashpot reaches μF_n at 0.24 m/s: a slow load (sticks, then slides after ~58 steps), a slow
    # unloading (sticks), a fast step with the spring below the limit (dashpot 1.7 μF_n), a fast reversal
    vts = [0.02] * 80 + [-0.02] * 40 + [0.4] + [-0.02] * 5 + [-1.0] * 3
    s_ref = np.zeros(3)
    seen = set()
    for v in vts:
        vt = np.array([v, 0.0, 0.0])
        out = probe(d, rs, ms=ms, vt=v, dt=dt)
        f_ref, s_ref = PEER[sliding](s_ref, vt, dt, kt, gt, mu, fn)
        np.testing.assert_allclose(out["ft"], f_ref, rtol=1e-10, atol=1e-10 * lim)
        np.testing.assert_allclose(probe.history, s_ref, rtol=1e-10, atol=1e-10 * lim / kt)
        ftm = np.linalg.norm(f_ref)
        if ftm > lim * (1 + 1e-9):
            seen.add("over")
        if math.isclose(ftm, lim, rel_tol=1e-9):
            seen.add("at limit")
    assert {"at limit"} <= seen
    # the states after sliding that tell the conventions apart (v_t > 0, spring along -x̂ force)
    if sliding == "liggghts":
        assert "over" in seen     # spring + dashpot above the limit while the spring sticks
    else:
        assert "over" not in seen


def test_mindlin_sliding_state_after_one_sliding_step():
    """One step of gross sliding from a loaded spring, with the dashpot 0.4 of the limit: LIGGGHTS
    keeps |k_t δ_t| = μF_n and drops the dashpot (|F_t| = μF_n, force = spring); EDEM caps spring +
    dashpot and stores the cap in the spring; LAMMPS caps the total and stores cap − dashpot."""
    mu = 0.3
    mat = _mat(mu=mu)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_particles(positions=[[0, 0, 0]], radii=R2, material=mat)
    rs, ms, dt = R2 / 2, _mass(R2) / 2, 2e-9
    d = 0.01 * rs
    kt = 8 * G_STAR * math.sqrt(rs * d)
    out = {}
    for sliding in ("edem", "liggghts", "lammps"):
        model = M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(),
                               tangential=M.TangentialMindlin(sliding=sliding))
        probe = TermProbe(model, sc)
        fn = probe(d, rs, ms=ms, dt=0.0)["fn"]
        probe.reset()
        gt = float(probe.tables[2][0, 0, 2]) * math.sqrt(kt * ms)
        lim = mu * fn
        v = 0.4 * lim / gt
        probe.hist.from_numpy(np.array([2 * lim / kt, 0.0, 0.0]))   # spring force -2 lim along x
        r = probe(d, rs, ms=ms, vt=v, dt=dt)
        out[sliding] = (r["ft"][0], kt * probe.history[0], lim, gt * v)
    f, ks, lim, fd = out["liggghts"]
    assert f == pytest.approx(-lim, rel=1e-12) and ks == pytest.approx(lim, rel=1e-12)   # F_t = -k_t δ_t
    f, ks, lim, fd = out["edem"]
    assert f == pytest.approx(-lim, rel=1e-12) and ks == pytest.approx(lim, rel=1e-12)
    f, ks, lim, fd = out["lammps"]
    assert f == pytest.approx(-lim, rel=1e-12) and ks == pytest.approx(lim - fd, rel=1e-12)


@pytest.mark.parametrize("sliding", ["edem", "liggghts", "lammps"])
def test_mindlin_onset_of_sliding_on_a_wall(sliding):
    """Through the engine: a sphere pressed on the floor (overlap 0.01 R) and launched along x at 2 m/s,
    where the tangential dashpot (C_t sqrt(k_t m) v ≈ 4 μF_n) dwarfs the one- or two-step spring
    (k_t v dt ≈ 4e-4 μF_n). EDEM and LAMMPS cap the total at μF_n; LIGGGHTS's spring is below the limit,
    so its force is spring + dashpot, uncapped. Reference from the snapshot (F_n = its force's z part,
    the evaluation's positions); tolerance 1e-3: the spring (≤ 2 k_t v dt, 2e-4 of the dashpot) and the
    velocity change within the step (3e-5 m/s of 2 m/s) are left out of the reference."""
    mu = 0.3
    mat = _mat(mu=mu)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    sc.add_particles(positions=[[5e-4, 5e-4, R2 * 0.99]], radii=R2, material=mat, velocities=[[2.0, 0, 0]])
    model = M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(),
                           tangential=M.TangentialMindlin(sliding=sliding))
    sim = td.Simulation(sc, model, dt=1e-11)
    sim.run(steps=1)
    s = sim.snapshot()
    f = s["force"][0]
    lim = mu * abs(f[2])
    delta = R2 - s["position"][0, 2]
    kt = 8 * G_STAR * math.sqrt(R2 * delta)
    ct = 2 * math.sqrt(5 / 6) * -math.log(0.5) / math.sqrt(math.log(0.5) ** 2 + math.pi ** 2)
    fd = ct * math.sqrt(kt * _mass(R2)) * s["velocity"][0, 0]
    assert fd > 3 * lim
    if sliding == "liggghts":
        assert -f[0] == pytest.approx(fd, rel=1e-3)
    else:
        assert -f[0] == pytest.approx(lim, rel=1e-9)
    assert abs(f[1]) < 1e-12 * lim


def test_mindlin_sliding_is_validated():
    with pytest.raises(ValueError, match="sliding"):
        M.TangentialMindlin(sliding="coulomb")
    assert M.TangentialMindlin().sliding == "edem"


def test_liggghts_conventions_half_list_matches_the_full_list(f64):
    """The ``liggghts`` rolling convention is pair-symmetric, so models using it run on the half list
    (each pair evaluated once, the partner given exactly minus the term torque). Against the two-sided
    full list in a spinning, frictional packing between two walls: the runs differ only in the order of
    the sums, so they agree to round-off (the bounds of test_half_list.py's run against the full list,
    1e-9 r_min in position and 1e-7 of the largest |ω|; a reaction with the wrong sign or a missing
    one gives differences of order the torque × dt / I, many orders larger)."""
    from test_full_list import L, _box
    x, r = _box(seed=5, grow=1.02, n=400)
    rng = np.random.default_rng(2)
    v = rng.normal(0, 0.5, x.shape)
    w = rng.normal(0, 2e4, x.shape)
    mat = td.Material("m", density=2500.0, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5, friction=0.5,
                      rolling_friction=0.2)
    snaps = {}
    for half in (True, False):
        sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, False), gravity=(0, 0, -9.81))
        sc.add_particles(positions=x, radii=r, material=mat, velocities=v, angular_velocities=w)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, L[2]], normal=[0, 0, -1]), material=mat)
        model = M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(),
                               tangential=M.TangentialMindlin(sliding="liggghts"),
                               rolling=M.RollingConstantTorque(convention="liggghts"))
        # the packing's radii are grown (overlaps above the start check's 5 % of R; the spheres are shot
        # apart): the guards are off, this compares two list layouts on the same violent start
        sim = td.Simulation(sc, model, dt=2e-8, half_list=half, guards="off")
        assert sim.engine.half is half
        sim.run(steps=300)
        snaps[half] = sim.snapshot()
    a, b = snaps[True], snaps[False]
    assert np.abs(a["position"] - b["position"]).max() < 1e-9 * r.min()
    assert np.abs(a["angular_velocity"] - b["angular_velocity"]).max() < 1e-7 * np.abs(b["angular_velocity"]).max()
    assert np.abs(b["torque"]).max() > 0
