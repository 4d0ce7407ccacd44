"""Cohesive normal laws (JKR, DMT) and cohesion terms (constant adhesion, sjkr), plus properties every
new term must have (compiles alone, nothing beyond its reach, finite at tiny overlaps, action = reaction).

References are analytic (physics-notes §4): with δ_s = (πγR*²/E*)^{2/3}/R* and s = sqrt(a/a_s) the JKR
law is δ/δ_s = s⁴ - 2s, F/(πγR*) = (4/3)s⁶ - 4s³. Tolerances: the implementation solves for a by
closed form plus a Newton step, ~1e-14 relative in float64 (a cube root), so 1e-9 relative on forces at hand-set overlaps
leaves a wide margin for round-off; the engine-driven curve uses positions (|x| ~ 1e-3 m, overlap
error ~1e-19 m), hence 1e-6 relative plus a 1e-9 πγR* floor where the force crosses zero.
"""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import taichidem as td
from taichidem.models.cohesion import (JKR_CRITICAL_DELTA, JKR_FIXED_GRIP_DELTA, CohesionConstantAdhesion,
                                       CohesionSJKR, NormalDMT, NormalJKR, jkr_curve)
from term_probe import TermProbe

PARAMS = [  # (E [Pa], nu, R_i [m], gamma [J/m^2])
    (1e7, 0.3, 50e-6, 0.05),
    (2.1e9, 0.25, 15e-6, 0.3),
]


def material(E, nu, gamma, name="p"):
    return td.Material(name, density=7800.0, youngs_modulus=E, poisson_ratio=nu, restitution=0.5,
                       friction=0.3, rolling_friction=0.05, twisting_friction=0.02, surface_energy=gamma,
                       surface_tension=0.072, contact_angle=0.1, liquid_volume=1e-15)


def scene_of(mat):
    sc = td.Scene(bounds=((0, 0, 0), (1e-3, 1e-3, 1e-3)), gravity=(0, 0, 0))
    sc.add_particles(positions=[[5e-4, 5e-4, 5e-4]], radii=[5e-5], material=mat)
    return sc


def scales(E, nu, R, g):
    Es = E / (2 * (1 - nu ** 2))
    a_s = (math.pi * g * R * R / Es) ** (1 / 3)
    return Es, a_s, a_s ** 2 / R, math.pi * g * R


def stable_s(dh):
    """Reference root of s⁴ - 2s = dh on the stable branch (independent: bracketing)."""
    s_fg = 0.5 ** (1 / 3)
    return brentq(lambda s: s ** 4 - 2 * s - dh, s_fg, 10 + abs(dh) ** 0.25 + 2, xtol=1e-15, rtol=1e-15)


@pytest.fixture(scope="module", params=range(len(PARAMS)))
def jkr_probe(request):
    E, nu, R, g = PARAMS[request.param]
    sc = scene_of(material(E, nu, g))
    probe = TermProbe(td.models.ContactModel(normal=NormalJKR()), sc)
    Es, a_s, d_s, Fs = scales(E, nu, R / 2, g)
    return probe, R / 2, Es, a_s, d_s, Fs, g


def test_jkr_characteristic_points(jkr_probe):
    p, R, Es, a_s, d_s, Fs, g = jkr_probe
    rel = 1e-9
    # zero force at a0³ = 9πγR²/E*
    a0 = (9 * math.pi * g * R * R / Es) ** (1 / 3)
    d0 = a0 ** 2 / R - 2 * math.sqrt(math.pi * g * a0 / Es)
    r = p(d0, R)
    assert abs(r["fn"]) < 1e-9 * Fs
    assert r["a"] == pytest.approx(a0, rel=1e-9)
    # first touch: -(8/3)πγR*
    assert p(0.0, R)["fn"] == pytest.approx(-8 / 3 * Fs, rel=rel)
    # maximum pull 3πγR* at δ/δ_s = s⁴ - 2s with s³ = 3/2, i.e. δ ≈ -1.2277 (R γ²/E²)^{1/3}
    s_m = 1.5 ** (1 / 3)
    d_m = (s_m ** 4 - 2 * s_m) * d_s
    assert d_m / (R * g * g / Es ** 2) ** (1 / 3) == pytest.approx(-1.2277, abs=1e-4)
    assert p(d_m, R)["fn"] == pytest.approx(-3 * Fs, rel=rel)
    grid = np.linspace(JKR_CRITICAL_DELTA * d_s * 0.9999, 0.0, 801)
    f = np.array([p(d, R)["fn"] for d in grid])
    assert f.min() >= -3 * Fs * (1 + 1e-12)
    assert f.min() == pytest.approx(-3 * Fs, rel=1e-4)        # grid spacing ~1e-3 δ_s: quadratic minimum
    # fixed-grip point and EDEM critical gap
    assert JKR_FIXED_GRIP_DELTA * d_s / (R * g * g / Es ** 2) ** (1 / 3) == pytest.approx(-2.5537, abs=1e-4)
    assert JKR_CRITICAL_DELTA / JKR_FIXED_GRIP_DELTA == pytest.approx(0.9965, abs=1e-4)
    xi_c = (4.5 * (0.75 - 1 / math.sqrt(2))) ** (1 / 3)
    assert (4 / 3 * xi_c ** 3 - 4 * xi_c ** 1.5) == pytest.approx(-1.5, rel=1e-12)   # "pull-out" on the unstable branch
    d_c = JKR_CRITICAL_DELTA * d_s
    s_c = stable_s(JKR_CRITICAL_DELTA)
    f_c = Fs * (4 / 3 * s_c ** 6 - 4 * s_c ** 3)
    assert f_c / Fs == pytest.approx(-1.83, abs=5e-3)   # notes: "about -1.83πγR*"
    inside = p(d_c * (1 - 1e-9), R)
    assert inside["fn"] == pytest.approx(f_c, rel=1e-6) and inside["bond"] == 1 and inside["touch"] == 1
    out = p(d_c * (1 + 1e-9), R)
    assert out["fn"] == 0.0 and out["bond"] == 0 and out["touch"] == 0
    # reach: |δ_c| for R* = radius_max (wall), the largest R*
    Rmax = 2 * R
    assert p.reach(Rmax) == pytest.approx(abs(JKR_CRITICAL_DELTA) * (math.pi * g * Rmax ** 2 / Es) ** (2 / 3) / Rmax,
                                          rel=1e-5)


@pytest.mark.gpu_path      # the closed-form solve and its cube roots take other code on gfx backends (fmath)
def test_jkr_branch_against_bracketing_solver(jkr_probe):
    p, R, Es, a_s, d_s, Fs, g = jkr_probe
    # from just inside the critical gap: exactly at it, whether the force acts turns on the last bit of
    # δ/δ_s (δ_s is a cube root, a few ulps); both sides of it are checked at 1e-9 in the test above
    for dh in np.concatenate([np.linspace(JKR_CRITICAL_DELTA * (1 - 1e-12), 0, 50), np.geomspace(1e-6, 1e4, 60)]):
        s = stable_s(dh)
        r = p(dh * d_s, R)
        assert r["fn"] == pytest.approx(Fs * (4 / 3 * s ** 6 - 4 * s ** 3), rel=1e-9, abs=1e-12 * Fs)
        assert r["a"] == pytest.approx(a_s * s * s, rel=1e-12)
        assert r["kn"] == pytest.approx(2 * Es * a_s * s * s, rel=1e-12)
        assert r["fn_off"] == pytest.approx(6 * Fs, rel=1e-12)
        assert r["fn"] + r["fn_off"] > 0           # the limits' force stays repulsive


@pytest.mark.gpu_path
def test_jkr_branch_table_edges(jkr_probe):
    # the CPU's branch table (cohesion._TAB_*) has bins by the exponent and top mantissa bits of
    # y = δ/δ_s + 2: overlaps at and next to bin edges, at the table's end (δ/δ_s = 2^24 - 2) and beyond
    # it (the closed form again) give the analytic branch to the same tolerances as elsewhere
    from taichidem.models.cohesion import _TAB_BINS, _TAB_D_MAX
    p, R, Es, a_s, d_s, Fs, g = jkr_probe
    edges = [2.0 ** e * (1 + b / _TAB_BINS) - 2.0 for e in (1, 2, 5, 13, 23) for b in range(_TAB_BINS)]
    dhs = [x * f for x in edges for f in (1 - 1e-12, 1.0, 1 + 1e-12) if x * f >= 0]
    dhs += [_TAB_D_MAX * (1 - 1e-12), _TAB_D_MAX, 1e8]
    for dh in dhs:
        s = stable_s(dh)
        r = p(dh * d_s, R)
        assert r["a"] == pytest.approx(a_s * s * s, rel=1e-12), dh
        assert r["fn"] == pytest.approx(Fs * (4 / 3 * s ** 6 - 4 * s ** 3), rel=1e-9, abs=1e-12 * Fs), dh


def test_jkr_no_nan_near_fixed_grip():
    E, nu, R, g = PARAMS[0]
    p = TermProbe(td.models.ContactModel(normal=NormalJKR(hysteretic=True)), scene_of(material(E, nu, g)))
    Rs = R / 2
    Es, a_s, d_s, Fs = scales(E, nu, Rs, g)
    p(0.0, Rs)                                   # bond
    for dh in (JKR_CRITICAL_DELTA, JKR_CRITICAL_DELTA * (1 - 1e-15), JKR_FIXED_GRIP_DELTA * 0.999999):
        p.reset()
        p(0.0, Rs)
        r = p(dh * d_s, Rs)
        assert np.isfinite(r["fn"]) and np.isfinite(r["a"])


def test_jkr_quasistatic_pull_through_engine():
    """Two spheres driven through the force-overlap curve by setting positions (zero velocities, no
    damping term): contact_normal_force equals F(a) at δ(a) on the stable branch."""
    for E, nu, R, g in PARAMS:
        mat = material(E, nu, g)
        L = 40 * R
        sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, 0))
        c = L / 2
        sc.add_particles(positions=[[c - R, c, c], [c + R, c, c]], radii=[R, R], material=mat)
        sim = td.Simulation(sc, td.models.ContactModel(normal=NormalJKR()), dt=1e-9, skin=0.5 * R)
        Rs = R / 2
        Es, a_s, d_s, Fs = scales(E, nu, Rs, g)
        e = sim.engine
        a_fg = a_s * 0.25 ** (1 / 3)
        a = np.concatenate([np.linspace(a_fg * 1.02, 3 * a_s, 40), np.geomspace(3 * a_s, 0.1 * R, 20)])
        a = a[jkr_curve(a, Rs, Es, g)[0] > JKR_CRITICAL_DELTA * d_s]
        worst = 0.0
        for ai in a:
            d_ref, f_ref = jkr_curve(ai, Rs, Es, g)
            x = e.x.to_numpy()
            pid = e.pid.to_numpy()[:2]
            x[pid == 0, 0] = c - R + 0.5 * d_ref
            x[pid == 1, 0] = c + R - 0.5 * d_ref
            e.x.from_numpy(x)
            snap = sim.snapshot(contacts=True)
            assert len(snap["contact_normal_force"]) == 1
            d_real = snap["contact_overlap"][0]
            # reference at the overlap the engine actually sees (position round-off ~1e-19 m)
            s = stable_s(d_real / d_s)
            f_real = Fs * (4 / 3 * s ** 6 - 4 * s ** 3)
            assert abs(float(d_ref) - d_real) < 1e-15
            fn = snap["contact_normal_force"][0]
            assert abs(fn - f_real) <= 1e-6 * abs(f_real) + 1e-9 * Fs
            assert abs(fn - float(f_ref)) <= 1e-6 * abs(float(f_ref)) + 1e-9 * Fs
            worst = max(worst, abs(fn - f_real) / Fs)
        assert worst < 1e-9


def test_jkr_hysteretic_forms_at_touch_breaks_at_critical_gap():
    E, nu, R, g = PARAMS[1]
    sc = scene_of(material(E, nu, g))
    Rs = R / 2
    Es, a_s, d_s, Fs = scales(E, nu, Rs, g)
    d_c = JKR_CRITICAL_DELTA * d_s
    hyst = TermProbe(td.models.ContactModel(normal=NormalJKR(hysteretic=True)), sc)
    plain = TermProbe(td.models.ContactModel(normal=NormalJKR()), sc)
    assert hyst.model.history_size == 1 and plain.model.history_size == 0
    # approach: the non-hysteretic (EDEM V1) law already pulls at a gap; the hysteretic one does not
    assert plain(0.5 * d_c, Rs)["fn"] < 0
    assert hyst(0.5 * d_c, Rs)["fn"] == 0.0 and hyst.history[0] == 0.0
    # touch forms the bond
    assert hyst(0.0, Rs)["fn"] == pytest.approx(-8 / 3 * Fs, rel=1e-9)
    assert hyst.history[0] == 1.0
    # pulled back: the bond holds down to δ_c (stable branch), and breaks just beyond
    for d in np.linspace(0, d_c * (1 - 1e-9), 20):
        r = hyst(d, Rs)
        assert r["bond"] == 1 and r["fn"] == pytest.approx(plain(d, Rs)["fn"], rel=1e-12)
    r = hyst(d_c * (1 + 1e-9), Rs)
    assert r["fn"] == 0.0 and r["bond"] == 0 and hyst.history[0] == 0.0
    # no re-forming on approach until touch
    assert hyst(0.5 * d_c, Rs)["fn"] == 0.0
    # report mode (dt = 0) never changes the history
    hyst.reset()
    hyst(0.0, Rs, dt=0.0)
    assert hyst.history[0] == 0.0


def test_jkr_pair_settles_at_zero_force_overlap():
    """Dynamic check through the engine: two spheres released at touch snap together and, with damping,
    come to rest at the zero-force overlap δ0 = a0²/R* - 2 sqrt(πγa0/E*), a0³ = 9πγR*²/E*."""
    E, nu, R, g = PARAMS[0]
    mat = material(E, nu, g).replace(restitution=0.2)
    L = 40 * R
    c = L / 2
    sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, 0))
    sc.add_particles(positions=[[c - R, c, c], [c + R, c, c]], radii=[R, R], material=mat)
    model = td.models.ContactModel(normal=NormalJKR(), damping=td.models.DampingRestitution())
    Rs = R / 2
    Es = E / (2 * (1 - nu ** 2))
    m = 4 / 3 * math.pi * R ** 3 * 7800.0
    a0 = (9 * math.pi * g * Rs * Rs / Es) ** (1 / 3)
    d0 = a0 ** 2 / Rs - 2 * math.sqrt(math.pi * g * a0 / Es)
    k0 = 2 * Es * a0
    T = 2 * math.pi * math.sqrt(0.5 * m / k0)   # small-oscillation period (order of magnitude)
    sim = td.Simulation(sc, model, dt=T / 200)
    sim.run(steps=6000)                          # ~30 periods, e = 0.2: the oscillation has died out
    s = sim.snapshot(contacts=True)
    assert s["contact_overlap"][0] == pytest.approx(d0, rel=1e-6)
    assert np.abs(s["velocity"]).max() < 1e-9
    np.testing.assert_array_equal(s["force"][0], -s["force"][1])


def test_dmt_pull_off():
    E, nu, R, g = PARAMS[0]
    sc = scene_of(material(E, nu, g))
    Rs = R / 2
    Es = E / (2 * (1 - nu ** 2))
    p = TermProbe(td.models.ContactModel(normal=NormalDMT()), sc)
    fd = 4 * math.pi * g * Rs
    for d in np.geomspace(1e-14, 1e-2, 30) * R:
        r = p(d, Rs)
        assert r["fn"] == pytest.approx(4 / 3 * Es * math.sqrt(Rs) * d ** 1.5 - fd, rel=1e-12, abs=1e-15 * fd)
        assert r["fn_off"] == pytest.approx(fd, rel=1e-12) and r["touch"] == 1
    # pull-off: the largest attraction is 4πγR*, reached as δ → 0⁺; nothing at a gap
    assert p(1e-300, Rs)["fn"] == pytest.approx(-fd, rel=1e-12)
    assert p(-1e-12, Rs)["fn"] == 0.0 and p.reach(2 * R) == 0.0
    pg = TermProbe(td.models.ContactModel(normal=NormalDMT(gap=1e-8)), sc)
    assert pg(-0.5e-8, Rs)["fn"] == pytest.approx(-fd, rel=1e-12)
    assert pg(-0.5e-8, Rs)["touch"] == 0
    assert pg(-1.01e-8, Rs)["fn"] == 0.0 and pg.reach(2 * R) == 1e-8


def test_constant_adhesion_and_sjkr():
    E, nu, R, g = PARAMS[0]
    sc = scene_of(material(E, nu, g))
    Rs = R / 2
    Es = E / (2 * (1 - nu ** 2))
    hertz = lambda d: 4 / 3 * Es * math.sqrt(Rs) * d ** 1.5  # noqa: E731
    ca = TermProbe(td.models.ContactModel(normal=td.models.NormalHertz(),
                                          cohesion=CohesionConstantAdhesion()), sc)
    for d in (1e-12, 1e-9, 1e-7):
        r = ca(d, Rs)
        assert r["fn"] == pytest.approx(hertz(d) - g * Rs, rel=1e-12)     # seed 003: F_a = γ R*
        assert r["fn_off"] == pytest.approx(g * Rs, rel=1e-12) and r["bond"] == 1
    assert ca(-1e-12, Rs)["fn"] == 0.0
    k = 3.0e5   # [J/m^3]
    for area, A in (("sjkr2", lambda d: 2 * math.pi * Rs * d), ("hertz", lambda d: math.pi * Rs * d)):
        sj = TermProbe(td.models.ContactModel(normal=td.models.NormalHertz(), cohesion=CohesionSJKR(k_coh=k, area=area)), sc)
        for d in (1e-12, 1e-9, 1e-7):
            assert sj(d, Rs)["fn"] == pytest.approx(hertz(d) - k * A(d), rel=1e-12)
        assert sj(-1e-12, Rs)["fn"] == 0.0


# ---------------------------------------------------------------------------------------------------
# properties of every new term
# ---------------------------------------------------------------------------------------------------
def _models():
    M = td.models
    H = M.NormalHertz
    return {
        "jkr": lambda: M.ContactModel(normal=NormalJKR()),
        "jkr_hyst": lambda: M.ContactModel(normal=NormalJKR(hysteretic=True)),
        "dmt": lambda: M.ContactModel(normal=NormalDMT(gap=1e-9)),
        "const_adh": lambda: M.ContactModel(normal=H(), cohesion=CohesionConstantAdhesion()),
        "sjkr": lambda: M.ContactModel(normal=H(), cohesion=CohesionSJKR(k_coh=1e5)),
        "rolling_cdt": lambda: M.ContactModel(normal=H(), rolling=M.RollingConstantTorque()),
        "rolling_epsd": lambda: M.ContactModel(normal=H(), rolling=M.RollingEPSD()),
        "twisting": lambda: M.ContactModel(normal=H(), twisting=M.TwistingSDS()),
        "liquid_bridge": lambda: M.ContactModel(normal=H(), cohesion=M.CohesionLiquidBridge()),
    }


@pytest.mark.parametrize("name", list(_models()))
def test_term_alone_probe(name):
    """Compiles alone; zero force and torque beyond its reach; finite at tiny overlaps and at touch."""
    E, nu, R, g = PARAMS[0]
    p = TermProbe(_models()[name](), scene_of(material(E, nu, g)))
    Rs = R / 2
    reach = p.reach(R)
    for w in ((0, 0, 0), (3.0, -2.0, 1.0)):
        for d in (-(1.0001 * reach + 1e-12), -(2 * reach + 1e-9)):
            p.reset()
            r = p(d, Rs, w=w, vt=1e-3, vn=-1e-3)
            assert r["fn"] == 0.0 and not r["ft"].any() and not r["torque"].any(), (d, r)
        for d in (0.0, 5e-324, 1e-300, 1e-30 * R, 1e-12 * R):
            for wall in (0, 1):
                p.reset()
                r = p(d, Rs if not wall else R, Ri=R, w=w, vt=1e-3, vn=-1e-3, is_wall=wall)
                assert all(np.isfinite(v).all() for v in r.values()), (d, r)
                assert np.isfinite(p.history).all()


def _composites():
    # each term alone is compiled by test_term_alone_probe; here they are grouped (3 engine compiles
    # instead of 9) with every slot filled at most once
    M = td.models
    return {
        "jkr_hyst+bridge+cdt+twist": lambda: M.ContactModel(
            normal=NormalJKR(hysteretic=True), damping=M.DampingRestitution(), tangential=M.TangentialMindlin(),
            cohesion=M.CohesionLiquidBridge(), rolling=M.RollingConstantTorque(), twisting=M.TwistingSDS()),
        "dmt+adh+sjkr+epsd": lambda: M.ContactModel(
            normal=NormalDMT(gap=1e-9), tangential=M.TangentialMindlin(),
            cohesion=(CohesionConstantAdhesion(), CohesionSJKR(k_coh=1e5)), rolling=M.RollingEPSD()),
        "jkr+bridge": lambda: M.ContactModel(normal=NormalJKR(), cohesion=M.CohesionLiquidBridge()),
    }


@pytest.mark.parametrize("name", list(_composites()))
def test_term_action_reaction_in_engine(name):
    """Two unequal spheres in contact, moving and spinning: the forces on the two are exactly opposite
    (both sides evaluate bit-identical arithmetic), over a few steps with history."""
    E, nu, R, g = PARAMS[0]
    mat = material(E, nu, g)
    L = 20 * R
    c = L / 2
    sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, 0))
    r1, r2 = R, 0.7 * R
    sc.add_particles(positions=[[c - r1, c, c], [c + r2 - 1e-3 * R, c + 1e-3 * R, c]], radii=[r1, r2], material=mat,
                     velocities=[[1e-3, 2e-3, 0], [-1e-3, 0, 1e-3]], angular_velocities=[[5, 1, 2], [-3, 4, 1]])
    sim = td.Simulation(sc, _composites()[name](), dt=1e-8)
    for _ in range(3):
        s = sim.snapshot(contacts=True)
        assert len(s["contact_pairs"]) == 1
        np.testing.assert_array_equal(s["force"][0], -s["force"][1])
        assert np.abs(s["force"][0]).max() > 0
        sim.run(steps=20)


def test_scene_without_cohesion_compiles_no_cohesion_code():
    model = td.models.hertz_mindlin()
    assert model.cohesion == () and not model.cohesive
    assert all(not t.cohesive for t in model.terms)
    assert not any(t.slot in ("cohesion", "rolling", "twisting") for t in model.terms)
    sim = td.Simulation(scene_of(material(*PARAMS[0][:2], 0.05)), model, dt=1e-8)
    assert sim.reach == 0.0   # no cohesion: the neighbour cut-off is not widened either
