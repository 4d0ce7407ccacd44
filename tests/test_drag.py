"""One-way Gidaspow gas drag (physics-notes §7).

Terminal velocity: a single sphere (d = 5 µm, ρ_p = 1000 kg/m³) in argon at rest relative to a uniform
flow reaches u_f + v_t, v_t = ρ_p g d² / (18 μ) (Stokes). Corrections at these parameters: Re = 2.6e-4
gives 0.15 Re^0.687 = 5e-4; the sphere's own cell (0.2 mm)³ has ε_s = 8e-9. Tolerance 0.2 % covers both
(the exact Gidaspow balance is also checked to 1e-6). After 15 response times the transient is e^-15.
"""
import math

import numpy as np
import pytest

import taichidem as td
from taichidem.models.drag import ARGON_DENSITY, ARGON_KINEMATIC_VISCOSITY, GasDrag, gidaspow_beta

MU = ARGON_DENSITY * ARGON_KINEMATIC_VISCOSITY


def soft(rho=1000.0):
    return td.Material("p", density=rho, youngs_modulus=1e5, poisson_ratio=0.3, restitution=0.5, friction=0.3)


def test_terminal_velocity_stokes():
    d, rho, g, U = 5e-6, 1000.0, 9.81, 0.02
    tau = rho * d ** 2 / (18 * MU)
    vt = tau * g
    L = 1e-3
    sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, -g))
    sc.add_particles(positions=[[L / 2, L / 2, L / 2]], radii=[d / 2], material=soft(rho))
    drag = GasDrag.argon(velocity=(U, 0.0, 0.0), cell_size=2e-4)
    assert drag.gas_viscosity == pytest.approx(2.0956e-5, rel=1e-12)
    # a lone sphere in the gas never touches anything: the step follows the drag relaxation time tau, not
    # the contact's critical step (4 x above it here), so the dt guard is off deliberately
    sim = td.Simulation(sc, td.models.ContactModel(normal=td.models.NormalHertz()), dt=tau / 50, body_forces=[drag],
                        guards={"dt": "off"})
    sim.run(steps=750)                                   # 15 τ
    v = sim.snapshot()["velocity"][0]
    assert v[0] == pytest.approx(U, rel=1e-6)
    assert -v[2] == pytest.approx(vt, rel=2e-3)
    # exact balance of the implemented law: m g = V β/(1-ε) v_t at the sphere's cell voidage
    eps = 1 - (math.pi / 6 * d ** 3) / (2e-4) ** 3
    V = math.pi / 6 * d ** 3
    f = lambda w: V * gidaspow_beta(eps, d, w, ARGON_DENSITY, MU) / (1 - eps) * w - rho * V * g  # noqa: E731
    from scipy.optimize import brentq
    assert -v[2] == pytest.approx(brentq(f, 0.5 * vt, 2 * vt, xtol=1e-16), rel=1e-6)
    assert eps == pytest.approx(drag.voidage_grid()[2, 2, 2], rel=1e-14)


def test_voidage_of_a_lattice_and_ergun_force():
    """Simple-cubic lattice of touching spheres, cells of 2×2×2 lattice sites: every cell holds 8 whole
    spheres, so ε_s = π/6 exactly (either sampling method); the dense cell uses the Ergun branch."""
    r = 10e-6
    n = 4
    L = 2 * r * n
    xs = (2 * np.arange(n) + 1) * r
    P = np.array(np.meshgrid(xs, xs, xs, indexing="ij")).reshape(3, -1).T
    sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, 0))
    sc.add_particles(positions=P, radii=r, material=soft())
    U = np.array([0.05, 0.0, 0.0])
    for samples in (27, 1):
        drag = GasDrag(velocity=U, gas_density=1.69, gas_viscosity=MU, cell_size=4 * r, samples=samples)
        sim = td.Simulation(sc, td.models.ContactModel(normal=td.models.NormalHertz()), dt=1e-7, body_forces=[drag])
        eps = drag.voidage_grid()
        assert eps.shape == (2, 2, 2)
        np.testing.assert_allclose(eps, 1 - math.pi / 6, rtol=1e-13)
        f = sim.snapshot()["force"]   # drag only: no gravity; touching spheres give round-off Hertz
        # forces ~1e-29 N (overlaps ~1e-21 m), hence atol = 1e-20 N against a 1.8e-9 N drag
        d = 2 * r
        V = math.pi / 6 * d ** 3
        ef = 1 - math.pi / 6
        ref = V * gidaspow_beta(ef, d, 0.05, 1.69, MU) / (1 - ef) * U
        np.testing.assert_allclose(f, np.tile(ref, (len(P), 1)), rtol=1e-12, atol=1e-20)
        # Ergun: β = 150 ε_s² μ / (ε_f d²) + 1.75 ε_s ρ |u-v| / d
        es = math.pi / 6
        beta = 150 * es ** 2 * MU / (ef * d * d) + 1.75 * es * 1.69 * 0.05 / d
        assert ref[0] == pytest.approx(V * beta / es * 0.05, rel=1e-14)


def test_parameter_validation_and_profile():
    with pytest.raises(ValueError):
        GasDrag(gas_density=1.69, gas_viscosity=MU, cell_size=1e-4)          # no velocity
    with pytest.raises(ValueError):
        GasDrag(velocity=(1, 0, 0), gas_density=1.69, gas_viscosity=MU, kinematic_viscosity=1e-5, cell_size=1e-4)
    import taichi as ti

    @ti.func
    def shear(x):
        return ti.Vector([1e3 * x[2], 0.0, 0.0])          # u_x = (1000 1/s) z

    d = 5e-6
    L = 1e-3
    sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, 0))
    sc.add_particles(positions=[[L / 2, L / 2, 2e-4], [L / 2, L / 2, 6e-4]], radii=[d / 2, d / 2], material=soft())
    drag = GasDrag.argon(profile=shear, cell_size=L)
    sim = td.Simulation(sc, td.models.ContactModel(normal=td.models.NormalHertz()), dt=1e-7, body_forces=[drag])
    f = sim.snapshot()["force"]
    eps = 1 - 2 * math.pi / 6 * d ** 3 / L ** 3
    for k, z in enumerate((2e-4, 6e-4)):
        V = math.pi / 6 * d ** 3
        ref = V * gidaspow_beta(eps, d, 1e3 * z, ARGON_DENSITY, MU) / (1 - eps) * 1e3 * z
        assert f[k, 0] == pytest.approx(ref, rel=1e-12)


def test_checkpoint_with_gas_drag_continues_bit_for_bit():
    """The voidage grid is recomputed at neighbour rebuilds, so at a checkpoint between two rebuilds it
    belongs to the positions of the last rebuild: the checkpoint carries it (GasDrag.state_dict). Spheres
    drifting across cells of one diameter with the gas (a rebuild every ~250 steps) are checkpointed
    between rebuilds; the restored run must end bit for bit where the uninterrupted one does, and a run
    restored without the grid (the state before) must not, so the test can fail."""
    r, L = 10e-6, 0.24e-3
    xs = (np.arange(4) + 0.5) * (L / 4)
    P = np.array(np.meshgrid(xs, xs, xs, indexing="ij")).reshape(3, -1).T
    P += np.random.default_rng(3).uniform(-15e-6, 15e-6, P.shape)

    def build():
        sc = td.Scene(bounds=((0, 0, 0), (L, L, L)), gravity=(0, 0, 0), periodic=(True, True, True))
        sc.add_particles(positions=P, radii=r, material=soft(), velocities=np.tile([1.0, 0.4, 0.0], (len(P), 1)))
        drag = GasDrag(velocity=(3.0, 0.0, 0.0), gas_density=1.69, gas_viscosity=MU, cell_size=2 * r)
        return td.Simulation(sc, td.models.ContactModel(normal=td.models.NormalHertz()), dt=2e-8,
                             body_forces=[drag]), drag

    a, da = build()
    a.run(steps=700)
    st = a.state_dict()
    assert a.n_rebuilds > 1                         # the grid at the checkpoint is not the start's
    grid = da.voidage_grid()
    a.run(steps=150)
    ref = a.snapshot()["position"]
    b, db = build()
    b.load_state_dict(st)
    np.testing.assert_array_equal(db.voidage_grid(), grid)
    b.run(steps=150)
    np.testing.assert_array_equal(b.snapshot()["position"], ref)
    c, _ = build()
    c.load_state_dict(dict(st, body_forces=None))    # the start's grid: not the same trajectory
    c.run(steps=150)
    assert np.abs(c.snapshot()["position"] - ref).max() > 0
