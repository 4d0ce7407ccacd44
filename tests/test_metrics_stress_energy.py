"""Love-Weber particle stresses, bin stresses, kinetic energies and overlaps."""

import numpy as np
import pytest

from taichidem.metrics import (
    axial_stresses,
    bin_stress,
    contact_overlaps,
    max_relative_overlap,
    particle_stress,
    rotational_kinetic_energy,
    translational_kinetic_energy,
)


def _compressed_sc(n, a, force):
    """n^3 simple-cubic lattice loaded along z by plates: every vertical contact carries `force`."""
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    p = (g + 0.5) * a
    idx = np.arange(len(p)).reshape(n, n, n)
    below = idx[:, :, :-1].ravel()
    above = idx[:, :, 1:].ravel()
    # force on the lower particle from the upper one pushes it down
    pairs = [np.column_stack([below, above])]
    forces = [np.tile([0.0, 0.0, -force], (below.size, 1))]
    points = [0.5 * (p[below] + p[above])]
    top, bottom = idx[:, :, -1].ravel(), idx[:, :, 0].ravel()
    pairs += [np.column_stack([top, -np.ones_like(top)]), np.column_stack([bottom, -np.ones_like(bottom)])]
    forces += [np.tile([0.0, 0.0, -force], (top.size, 1)), np.tile([0.0, 0.0, force], (bottom.size, 1))]
    points += [p[top] + [0, 0, a / 2], p[bottom] - [0, 0, a / 2]]
    return p, np.concatenate(pairs), np.concatenate(forces), np.concatenate(points)


def test_uniaxially_compressed_lattice_stress_equals_load_per_area():
    # each column of particles carries F through an area a^2, so sigma_zz = F / a^2 (compression
    # positive) and every other component vanishes; the bin holds whole particles and whole unit
    # cells, so the equality is exact to round-off
    n, a, force = 5, 40e-6, 3e-5
    r = a / 2
    p, pairs, f, pts = _compressed_sc(n, a, force)
    s = particle_stress(p, r, pairs, f, contact_points=pts)
    expected_p = force * a / (4 / 3 * np.pi * r ** 3)  # per particle: F a / V_p
    np.testing.assert_allclose(s[:, 2, 2], expected_p, rtol=1e-12)
    s_other = s.copy()
    s_other[:, 2, 2] = 0.0
    assert np.abs(s_other).max() < 1e-12 * expected_p
    sig = bin_stress(p, r, s, lo=[0, 0, 0], hi=[n * a] * 3)
    load_per_area = force * n * n / (n * a) ** 2
    assert sig[2, 2] == pytest.approx(load_per_area, rel=1e-12)
    assert np.abs(sig - np.diag([0, 0, sig[2, 2]])).max() < 1e-12 * load_per_area
    np.testing.assert_allclose(axial_stresses(sig), [0, 0, load_per_area], atol=1e-12 * load_per_area)
    # EDEM's sign (seed 004 eq 4.5): tension positive
    s_t = particle_stress(p, r, pairs, f, contact_points=pts, convention="tension_positive")
    np.testing.assert_allclose(s_t, -s, rtol=1e-14)
    # an interior bin (3 x 3 x 3 particles): the same stress
    sig_in = bin_stress(p, r, s, lo=[a, a, a], hi=[4 * a] * 3)
    assert sig_in[2, 2] == pytest.approx(load_per_area, rel=1e-12)


def test_default_contact_point_and_action_reaction():
    # two unequal overlapping spheres along x pressed together by F: the contact point sits in the
    # middle of the overlap; sigma_xx = F s_i / V_i for each (branch lengths r - delta/2)
    ri, rj, delta, force = 30e-6, 20e-6, 1e-6, 2e-4
    p = np.array([[0.0, 0, 0], [ri + rj - delta, 0, 0]])
    s = particle_stress(p, [ri, rj], np.array([[0, 1]]), np.array([[-force, 0, 0]]))
    np.testing.assert_allclose(s[0, 0, 0], force * (ri - delta / 2) / (4 / 3 * np.pi * ri ** 3), rtol=1e-12)
    np.testing.assert_allclose(s[1, 0, 0], force * (rj - delta / 2) / (4 / 3 * np.pi * rj ** 3), rtol=1e-12)
    # across a periodic y boundary the partner is taken at its nearest image
    ly = 1e-3
    q = np.array([[0.0, 1e-6, 0], [0.0, ly - (ri + rj - delta) + 1e-6, 0]])
    sq = particle_stress(q, [ri, rj], np.array([[0, 1]]), np.array([[0, force, 0]]), periodic_y=ly)
    assert sq[0, 1, 1] == pytest.approx(s[0, 0, 0], rel=1e-9)
    with pytest.raises(ValueError, match="contact_points"):
        particle_stress(p, [ri, rj], np.array([[0, -1]]), np.array([[1.0, 0, 0]]))


def test_kinetic_part_of_bin_stress():
    # two particles moving at +-u along x about a zero mean: kinetic stress 2 m u^2 / V on xx
    p = np.array([[1e-4, 1e-4, 1e-4], [2e-4, 1e-4, 1e-4]])
    m, u = 1e-9, 0.1
    v = np.array([[u, 0, 0], [-u, 0, 0]]) + [0.05, 0, 0]  # common drift must not count
    lo, hi = [0, 0, 0], [3e-4, 2e-4, 2e-4]
    vol = 3e-4 * 2e-4 * 2e-4
    sig = bin_stress(p, 1e-5, np.zeros((2, 3, 3)), lo=lo, hi=hi, masses=m, velocities=v, include_kinetic=True)
    np.testing.assert_allclose(sig, np.diag([2 * m * u * u / vol, 0, 0]), rtol=1e-12, atol=1e-30)


def test_kinetic_energies():
    m = np.array([1e-9, 2e-9])
    v = np.array([[1.0, 2.0, 2.0], [0.0, 0.0, 0.5]])
    assert translational_kinetic_energy(m, v) == pytest.approx(0.5 * 1e-9 * 9 + 0.5 * 2e-9 * 0.25, rel=1e-14)
    r = np.array([10e-6, 20e-6])
    w = np.array([[0.0, 0.0, 100.0], [30.0, 40.0, 0.0]])
    expected = 0.5 * 0.4 * (1e-9 * 1e-10 * 1e4 + 2e-9 * 4e-10 * 2500)
    assert rotational_kinetic_energy(m, r, w) == pytest.approx(expected, rel=1e-14)
    np.testing.assert_allclose(translational_kinetic_energy(m, v, per_particle=True), [4.5e-9, 0.25e-9])
    # rolling without slip: rotational share is 2/7 of the total for a solid sphere
    vr = np.array([[0.3, 0, 0]])
    wr = np.array([[0, 0.3 / 10e-6, 0]])
    et = translational_kinetic_energy(1e-9, vr)
    er = rotational_kinetic_energy(1e-9, 10e-6, wr)
    assert er / (et + er) == pytest.approx(2 / 7, rel=1e-14)


def test_overlaps():
    p = np.array([[0.0, 0, 0], [19e-6, 0, 0], [0, 0, 25e-6], [0, 0.99e-3, 0]])
    r = np.array([10e-6, 10e-6, 10e-6, 12e-6])
    pairs = np.array([[0, 1], [0, 2], [0, 3]])
    d = contact_overlaps(p, r, pairs, periodic_y=1e-3)
    np.testing.assert_allclose(d, [1e-6, -5e-6, 12e-6], rtol=1e-9)
    assert max_relative_overlap(d, pairs, r) == pytest.approx(1.2, rel=1e-9)
    assert max_relative_overlap(d, pairs, r, radius="mean") == pytest.approx(12 / 11, rel=1e-9)
    wall = np.array([[1, -1]])
    assert max_relative_overlap(np.array([2e-6]), wall, r, radius="effective") == pytest.approx(0.2)
