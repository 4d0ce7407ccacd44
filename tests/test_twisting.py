"""Twisting resistance (spring–dashpot–slider). A sphere spinning about the contact normal on a plane
is braked by the sliding torque M_max = (2/3) a μ m g (Marshall limit) and stops after I ω0 / M_max.
Tolerance 1 %: the spring first winds up to θ = M_max/k_tw ≈ 0.013 rad, which at ω0 = 30 rad/s costs
~0.2 ms of a 0.15 s stop, and the zero crossing is interpolated between samples 0.5 ms apart."""
import math

import numpy as np
import pytest

import taichidem as td
from sphere_plane import DT, G, INERTIA, MASS, R, equilibrium_overlap, hm, sphere_on_plane


@pytest.mark.parametrize("limit,kappa", [("marshall", 2 / 3), ("hertz", 3 * math.pi / 16)])
def test_spinning_sphere_stops_after_I_omega_over_Mmax(limit, kappa):
    mu, w0 = 0.5, 30.0
    sim, n, t = sphere_on_plane(hm(twisting=td.models.TwistingSDS(limit=limit)), mu=mu, omega=(0, 0, w0))
    a = math.sqrt(R * equilibrium_overlap(MASS * G))
    t_ref = INERTIA * w0 / (kappa * mu * a * MASS * G)
    ts, ws = [0.0], [w0]
    while ws[-1] > 0 and ts[-1] < 1.5 * t_ref:
        sim.run(steps=25)
        s = sim.snapshot()
        ts.append(s["time"])
        ws.append(s["angular_velocity"][0, 2])
    assert ws[-1] <= 0
    t0 = ts[-2] + (ts[-1] - ts[-2]) * ws[-2] / (ws[-2] - ws[-1])
    assert t0 == pytest.approx(t_ref, rel=1e-2)
    # then held by the spring: it only rebounds elastically, |ω| ≤ θ_lim ω_n = M_max / sqrt(k_tw I)
    # (k_tw = 0.5 · 8 G* a · a², G* of the sphere–wall pair), far below ω0, and never spins up again
    Gs = 1 / (2 * (2 - 0.3) / (1e7 / 2.6))
    k_tw = 4 * Gs * a ** 3
    rebound = kappa * mu * a * MASS * G / math.sqrt(k_tw * INERTIA)
    wmax = 0.0
    for _ in range(20):
        sim.run(steps=100)
        wmax = max(wmax, abs(sim.snapshot()["angular_velocity"][0, 2]))
    assert wmax <= 1.05 * rebound < 0.1 * w0


def test_twisting_friction_limit_uses_pair_coefficient():
    from term_probe import TermProbe
    mat = td.Material("g", density=RHO_, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5, friction=0.5,
                      twisting_friction=0.2)
    sc = td.Scene(bounds=((0, 0, 0), (1, 1, 1)))
    sc.add_particles(positions=[[0.5, 0.5, 0.5]], radii=[1e-3], material=mat)
    p = TermProbe(td.models.ContactModel(normal=td.models.NormalHertz(),
                                         twisting=td.models.TwistingSDS(limit="twisting_friction")), sc)
    r = p(1e-6, 1e-3, Ri=1e-3, w=(0, 0, 1e6), is_wall=1, dt=1e-3)     # huge twist: sliding
    a = math.sqrt(1e-3 * 1e-6)
    assert abs(r["torque"][2]) == pytest.approx(0.2 * a * r["fn"], rel=1e-12)
    assert r["torque"][2] < 0                       # opposes the spin


RHO_ = 2500.0
