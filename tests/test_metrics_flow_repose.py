"""Mass flow rate, heap mass, counts and angle of repose (taichidem.metrics.flow / repose)."""

import numpy as np
import pytest

from taichidem.metrics import (
    count_in_box,
    heap_mass,
    heap_repose_angle,
    mass_flow_rate,
    mass_in_box,
    recoater_heap_repose_angle,
    removed_fraction,
    slope_angle,
    surface_profile,
)


def test_mass_flow_of_a_moving_column_is_exact():
    # a column of particles spaced a apart along x, each of mass m, moving at U: the sensor of length
    # l = 3a (any offset) holds exactly 3 particles, so M_dot = 3 m U / (3 a) = m U / a exactly
    a, m, U = 60e-6, 2.5e-9, 0.08
    x = a * np.arange(-50, 50) + 0.37 * a
    p = np.column_stack([x, np.zeros_like(x), np.full_like(x, 40e-6)])
    v = np.tile([U, 0.0, 0.0], (x.size, 1))
    rng = np.random.default_rng(1)
    for off in rng.uniform(-10 * a, 10 * a, 5):
        lo, hi = [off, -1e-4, 0.0], [off + 3 * a, 1e-4, 1e-4]
        assert mass_flow_rate(p, v, m, lo=lo, hi=hi) == pytest.approx(m * U / a, rel=1e-12)
        # sensor attached to a recoater moving at u: the flux is relative to it
        u = np.array([0.05, 0.0, 0.0])
        assert mass_flow_rate(p, v, m, lo=lo, hi=hi, sensor_velocity=u) == pytest.approx(m * (U - u[0]) / a,
                                                                                         rel=1e-12)
    # the sign follows l_hat: flow towards -x is negative
    assert mass_flow_rate(p, -v, m, lo=[0, -1, -1], hi=[3 * a, 1, 1]) == pytest.approx(-m * U / a, rel=1e-12)
    # velocity components across l_hat do not count
    vz = np.tile([0.0, 0.0, U], (x.size, 1))
    assert mass_flow_rate(p, vz, m, lo=[0, -1, -1], hi=[3 * a, 1, 1]) == 0.0


def test_mass_flow_of_a_block_equals_rho_v_a():
    # simple-cubic block of spacing a: bulk density rho_b = m / a^3; the flux through the gap area A
    # is rho_b U A (seed 001 eq 5.1). Sensor: 4a long, 5a x 2a cross-section -> exact counts.
    a, m, U = 50e-6, 1e-9, 0.1
    g = np.stack(np.meshgrid(np.arange(-10, 10), np.arange(0, 5), np.arange(0, 2), indexing="ij"), -1)
    p = (g.reshape(-1, 3) + 0.5) * a
    v = np.tile([U, 0, 0], (len(p), 1))
    area = 5 * a * 2 * a
    got = mass_flow_rate(p, v, m, lo=[0.1 * a, 0, 0], hi=[4.1 * a, 5 * a, 2 * a])
    assert got == pytest.approx(m / a ** 3 * U * area, rel=1e-12)


def test_counts_masses_and_heap():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 2.0], [2.0, 0.5, 3.0], [3.0, 0.2, 0.5], [-1.0, 0.0, 4.0]]) * 1e-4
    m = np.array([1.0, 2.0, 4.0, 8.0, 16.0]) * 1e-9
    assert count_in_box(p, lo=[-1e-5, -1e-5, -1e-5], hi=[2.5e-4, 1e-4, 1e-3]) == 3
    assert mass_in_box(p, m, lo=[-1e-5, -1e-5, -1e-5], hi=[2.5e-4, 1e-4, 1e-3]) == pytest.approx(7e-9)
    # recoater front at x = 0.5e-4 moving +x, layer top at z = 1e-4: particles 1, 2 (not 3: below)
    assert heap_mass(p, m, x_front=0.5e-4, layer_height=1e-4) == pytest.approx(6e-9)
    assert heap_mass(p, m, x_front=0.5e-4, layer_height=1e-4, length=1e-4) == pytest.approx(2e-9)
    # moving -x: the heap is at x < front
    assert heap_mass(p, m, x_front=0.5e-4, layer_height=1e-4, direction=-1) == pytest.approx(16e-9)
    assert heap_mass(p, m, x_front=0.5e-4, layer_height=1e-4, y_range=(0.4e-4, 1e-4)) == pytest.approx(4e-9)
    # periodic y: a particle stored at y + period counts
    q = p.copy()
    q[2, 1] += 3e-4
    assert heap_mass(q, m, x_front=0.5e-4, layer_height=1e-4, y_range=(0.4e-4, 1e-4),
                     periodic_y=3e-4) == pytest.approx(4e-9)
    assert removed_fraction(25, initial_count=100) == 0.25
    with pytest.raises(ValueError, match="removed_count"):
        removed_fraction(101, initial_count=100)


def test_flow_validation():
    p = np.zeros((3, 3))
    with pytest.raises(ValueError, match="velocities"):
        mass_flow_rate(p, np.zeros((2, 3)), 1.0, lo=[0, 0, 0], hi=[1, 1, 1])
    with pytest.raises(ValueError, match="masses"):
        mass_flow_rate(p, p, [-1.0, 1.0, 1.0], lo=[0, 0, 0], hi=[1, 1, 1])
    with pytest.raises(ValueError, match="axis"):
        mass_flow_rate(p, p, 1.0, lo=[0, 0, 0], hi=[1, 1, 1], axis="w")


def test_triangle_profiles_give_their_angles():
    x = np.linspace(-1e-3, 1e-3, 401)
    for deg in (20.0, 25.0, 35.0):
        t = np.tan(np.radians(deg))
        h = np.maximum(0.5e-3 - t * np.abs(x), 0.0)
        ang = heap_repose_angle(x, h, base_height=0.0)
        # straight flanks: the least-squares fit is exact to round-off
        assert ang.left == pytest.approx(deg, abs=1e-9) and ang.right == pytest.approx(deg, abs=1e-9)
        assert ang.mean == pytest.approx(deg, abs=1e-9)
        assert slope_angle(x, h, x_min=0.1e-3, x_max=0.5e-3) == pytest.approx(deg, abs=1e-9)
    # recoater heap: blade at x_front = -0.2 mm moving +x, powder piled against it and running down
    # onto a layer of height 0.1 mm; the part behind the blade is ignored
    t = np.tan(np.radians(24.0))
    h = np.where(x < -0.2e-3, 0.05e-3, np.maximum(0.6e-3 - t * (x + 0.2e-3), 0.1e-3))
    assert recoater_heap_repose_angle(x, h, x_front=-0.2e-3, layer_height=0.1e-3) == pytest.approx(24.0, abs=1e-9)
    # mirrored (moving -x)
    assert recoater_heap_repose_angle(x, h[::-1], x_front=0.2e-3, layer_height=0.1e-3,
                                      direction=-1) == pytest.approx(24.0, abs=1e-9)


def _cone_of_spheres(theta_deg, r, rng):
    """Jittered cubic packing of spheres filling a cone z <= H0 - tan(theta) rho (surface shell only)."""
    t = np.tan(np.radians(theta_deg))
    radius = 60 * 2 * r
    h0 = radius * t
    d = 2 * r
    g = np.arange(-radius, radius + d, d)
    zs = np.arange(0.0, h0 + d, d)
    X, Y, Z = np.meshgrid(g, g[np.abs(g) < 6 * d], zs, indexing="ij")
    p = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    p[:, :2] += rng.uniform(-0.25 * r, 0.25 * r, (len(p), 2))
    cone = h0 - t * np.hypot(p[:, 0], p[:, 1])
    keep = (p[:, 2] <= cone) & (p[:, 2] > cone - 3 * d)
    return p[keep], h0


@pytest.mark.parametrize("theta", [22.0, 30.0, 38.0])
def test_conical_heap_of_particles_returns_its_angle(theta):
    # spheres whose centres fill a cone of half-angle (90 - theta): the surface profile through the
    # apex (max over a 2r-wide strip) follows the cone up to the bumps of single spheres (< r); over
    # a flank ~100 diameters long these move the fitted slope by far less than the 1 deg tolerance
    r = 10e-6
    rng = np.random.default_rng(int(theta))
    p, h0 = _cone_of_spheres(theta, r, rng)
    x_edges = np.arange(-130 * r, 130 * r + 1e-12, r / 2)
    hx = surface_profile(p, r, x_edges=x_edges, y_edges=[-r, r], reduce="max", floor=0.0)
    xc = 0.5 * (x_edges[1:] + x_edges[:-1])
    ang = heap_repose_angle(xc, hx, base_height=0.0)
    assert ang.left == pytest.approx(theta, abs=1.0)
    assert ang.right == pytest.approx(theta, abs=1.0)
    # the same heap seen as pushed by a blade at its apex, moving +x
    assert recoater_heap_repose_angle(xc, hx, x_front=0.0, layer_height=0.0) == pytest.approx(theta, abs=1.0)
