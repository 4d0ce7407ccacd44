"""Mikami liquid bridge (physics-notes §6, seed 004) and the moisture helpers.

The term is compared with the python transcription of the fits (models.liquid.mikami_force) to 1e-12
relative: both evaluate the same closed form in float64 (different operation order only), so round-off
is ~1e-15. Capillary limit: θ = 0 and small V̂ give F → 2πRγ (sphere–sphere) and 4πRγ (sphere–plane);
the fits are regressions, the notes ask for 10 %. Seed 004 Table 2.1 is matched to 0.5 %: the seed does
not state its e_w and ρ_w; Buck's e_w(25 °C) = 3168.6 Pa with ρ_w = 997.05 kg/m³ gives values 0.28 %
below the table (the table corresponds to e_w/ρ_w ≈ 3.187 Pa m³/kg).
"""
import math

import numpy as np
import pytest

import taichidem as td
from taichidem.models.liquid import (mikami_coefficients, mikami_force, moisture_to_bridge_volume,
                                     relative_humidity_to_moisture)
from term_probe import TermProbe

R = 30e-6
GAMMA_L = 0.072


def probe_for(theta, V):
    mat = td.Material("p", density=7900.0, youngs_modulus=2e9, poisson_ratio=0.3, restitution=0.5, friction=0.3,
                      surface_tension=GAMMA_L, contact_angle=theta, liquid_volume=V)
    sc = td.Scene(bounds=((0, 0, 0), (1e-3, 1e-3, 1e-3)))
    sc.add_particles(positions=[[5e-4, 5e-4, 5e-4]], radii=[R], material=mat)
    model = td.models.ContactModel(normal=td.models.NormalHertz(), cohesion=td.models.CohesionLiquidBridge())
    return TermProbe(model, sc), sc


@pytest.fixture(scope="module")
def probe():
    return probe_for(0.1, 1e-3 * R ** 3)


def set_props(p, sc, theta, V):
    sc.set_pair("p", "p", contact_angle=theta, liquid_volume=V)
    tables = p.model._tables(sc.pair_properties())
    for t, tab in zip(p.model.terms, tables):
        t._fill(tab)
    p.tables = tables


def bridge_force(p, gap, Rs, wall):
    """Attractive bridge force at ``gap`` after forming the bridge at contact."""
    p.reset()
    p(0.0, Rs, Ri=R, is_wall=wall)              # form (Hertz is zero at δ = 0)
    r = p(-gap, Rs, Ri=R, is_wall=wall)
    return -r["fn"], r


@pytest.mark.parametrize("wall", [0, 1])
def test_force_equals_fitted_formula(probe, wall):
    p, sc = probe
    Rs = R if wall else R / 2          # equal spheres: R_eff = 2R* = R
    for theta in np.radians([0.0, 5.0, 10.0, 20.0]):
        for Vh in np.geomspace(1e-4, 1e-1, 7):
            V = Vh * R ** 3
            set_props(p, sc, theta, V)
            hc = mikami_coefficients(Vh, theta, wall=bool(wall))[3] * R
            for gap in np.array([0.0, 0.01, 0.3, 0.7, 0.999]) * hc:
                f, r = bridge_force(p, gap, Rs, wall)
                ref = mikami_force(gap, R, V, GAMMA_L, theta, wall=bool(wall))
                assert f == pytest.approx(ref, rel=1e-12), (theta, Vh, gap)
                assert r["bond"] == 1 and r["fn_off"] == pytest.approx(ref, rel=1e-12)
    set_props(p, sc, 0.1, 1e-3 * R ** 3)


def test_formula_transcription():
    """The python fits themselves, spelled out once more against the notes' coefficients."""
    Vh, th = 3e-3, 0.2
    lv = math.log(Vh)
    A, B, C, hc = mikami_coefficients(Vh, th)
    assert (A, B, C, hc) == pytest.approx((-1.1 * Vh ** -0.53, (-0.34 * lv - 0.96) * th ** 2 - 0.019 * lv + 0.48,
                                           0.0042 * lv + 0.078, (0.62 * th + 0.99) * Vh ** 0.34), rel=1e-15)
    A, B, C, hc = mikami_coefficients(Vh, th, wall=True)
    assert (A, B, C, hc) == pytest.approx((-1.9 * Vh ** -0.51, (-0.016 * lv - 0.76) * th ** 2 - 0.012 * lv + 1.2,
                                           0.013 * lv + 0.18, (0.22 * th + 0.95) * Vh ** 0.32), rel=1e-15)


@pytest.mark.parametrize("wall,limit", [(0, 2.0), (1, 4.0)])
def test_capillary_limit_at_contact(probe, wall, limit):
    p, sc = probe
    Rs = R if wall else R / 2
    for Vh in (1e-4, 3e-4, 1e-3):
        set_props(p, sc, 0.0, Vh * R ** 3)
        f, _ = bridge_force(p, 0.0, Rs, wall)
        assert f / (math.pi * R * GAMMA_L) == pytest.approx(limit, rel=0.10)
    set_props(p, sc, 0.1, 1e-3 * R ** 3)


@pytest.mark.parametrize("wall", [0, 1])
def test_rupture_and_reformation_only_on_contact(probe, wall):
    p, sc = probe
    Rs = R if wall else R / 2
    theta, Vh = 0.1, 1e-3
    set_props(p, sc, theta, Vh * R ** 3)
    hc = mikami_coefficients(Vh, theta, wall=bool(wall))[3] * R
    p.reset()
    assert p(-0.5 * hc, Rs, Ri=R, is_wall=wall)["fn"] == 0.0        # approach: no bridge before contact
    assert p(0.0, Rs, Ri=R, is_wall=wall)["fn"] < 0                 # forms at contact
    assert p(-0.9 * hc, Rs, Ri=R, is_wall=wall)["fn"] < 0           # persists while stretched
    r = p(-1.0001 * hc, Rs, Ri=R, is_wall=wall)                     # ruptures
    assert r["fn"] == 0.0 and r["bond"] == 0 and p.history[0] == 0.0
    assert p(-0.5 * hc, Rs, Ri=R, is_wall=wall)["fn"] == 0.0        # no re-forming at a gap
    assert p(1e-9, Rs, Ri=R, is_wall=wall)["bond"] == 1             # re-forms on re-contact
    # reach covers the largest rupture distance of either geometry
    assert p.reach(R) >= hc


def test_bridge_through_engine_persists_then_ruptures():
    """Two spheres separated step by step (positions set by hand, one engine step each so that the
    bridge history advances): the bond holds up to the rupture gap h_c and is gone beyond it."""
    theta, Vh = 0.0, 1e-2
    mat = td.Material("p", density=7900.0, youngs_modulus=2e9, poisson_ratio=0.3, restitution=0.5, friction=0.3,
                      surface_tension=GAMMA_L, contact_angle=theta, liquid_volume=Vh * R ** 3)
    L = 40 * R
    c = L / 2
    sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, 0))
    sc.add_particles(positions=[[c - R, c, c], [c + R, c, c]], radii=[R, R], material=mat)
    model = td.models.ContactModel(normal=td.models.NormalHertz(), cohesion=td.models.CohesionLiquidBridge())
    sim = td.Simulation(sc, model, dt=1e-8, skin=0.5 * R)
    hc = mikami_coefficients(Vh, theta)[3] * R
    assert sim.reach >= hc
    e = sim.engine
    seen = []
    for gap in np.linspace(0, 1.2 * hc, 25):
        x = e.x.to_numpy()
        pid = e.pid.to_numpy()[:2]
        x[pid == 0, 0] = c - R - 0.5 * gap
        x[pid == 1, 0] = c + R + 0.5 * gap
        e.x.from_numpy(x)
        sim.run(steps=1)                          # advance the history (the spheres barely move)
        s = sim.snapshot(contacts=True)
        seen.append((gap, len(s["contact_pairs"]) == 1 and bool(s["contact_bond"][0])))
    for gap, bonded in seen:
        # the bridge force moves the spheres by < 1e-10 m over the whole loop (|F| ~ 1e-5 N,
        # m ~ 1e-9 kg, 25 steps of 1e-8 s): negligible next to h_c ~ 6e-6 m
        if gap < 0.98 * hc:
            assert bonded, gap
        elif gap > 1.02 * hc:
            assert not bonded, gap


def test_relative_humidity_table_2_1():
    table = {0.05: 1.069e-4, 0.10: 2.138e-4, 0.50: 1.069e-3, 0.80: 1.711e-3, 1.00: 2.138e-3}   # percent
    for rh, pct in table.items():
        assert 100 * relative_humidity_to_moisture(rh, porosity=0.48, temperature=298.15) == pytest.approx(pct, rel=5e-3)
    with pytest.raises(ValueError):
        relative_humidity_to_moisture(50.0)


def test_moisture_to_bridge_volume():
    w, r = 2e-5, 30e-6
    L = w * 4 / 3 * math.pi * r ** 3
    assert moisture_to_bridge_volume(w, r) == pytest.approx(L * (1 - math.sqrt(3) / 2), rel=1e-14)
    assert moisture_to_bridge_volume(w, r, math.inf) == pytest.approx(L / 2, rel=1e-14)
    r2 = 2 * r
    L2 = w * 4 / 3 * math.pi * r2 ** 3
    ref = L / 2 * (1 - math.sqrt(1 - (r2 / (3 * r)) ** 2)) + L2 / 2 * (1 - math.sqrt(1 - (r / (3 * r)) ** 2))
    assert moisture_to_bridge_volume(w, r, r2) == pytest.approx(ref, rel=1e-14)
