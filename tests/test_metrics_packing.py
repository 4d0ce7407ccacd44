"""Exact sphere-box volumes and grid packing fractions (taichidem.metrics.packing)."""

import numpy as np
import pytest
from scipy import integrate

from taichidem.metrics import (
    packing_fraction_box,
    packing_fraction_grid,
    packing_fraction_profile,
    sphere_box_volume,
    void_fraction_box,
)
from taichidem.metrics.packing import _octant_volume

SPHERE = 4.0 / 3.0 * np.pi


def _slice_area(z, c, r, lo, hi):
    """Area of the disc (sphere slice at height z) inside the rectangle, by 1-D quadrature."""
    rho2 = r * r - (z - c[2]) ** 2
    if rho2 <= 0.0:
        return 0.0
    rho = np.sqrt(rho2)

    def chord(x):
        h = np.sqrt(max(rho2 - (x - c[0]) ** 2, 0.0))
        return max(0.0, min(hi[1], c[1] + h) - max(lo[1], c[1] - h))

    a, b = max(lo[0], c[0] - rho), min(hi[0], c[0] + rho)
    if b <= a:
        return 0.0
    # kinks of the chord: where the circle crosses the rectangle's y edges
    kinks = [c[0] + s * np.sqrt(rho2 - (y - c[1]) ** 2) for y in (lo[1], hi[1]) for s in (-1, 1)
             if rho2 > (y - c[1]) ** 2]
    kinks = [k for k in kinks if a < k < b]
    return integrate.quad(chord, a, b, points=kinks or None, epsabs=1e-14, epsrel=1e-13, limit=200)[0]


def _reference_box_volume(c, r, lo, hi):
    """Independent reference: nested adaptive quadrature of the slice area (scipy)."""
    a, b = max(lo[2], c[2] - r), min(hi[2], c[2] + r)
    if b <= a:
        return 0.0
    # kinks of the slice area: where the slice radius reaches an edge line or a corner of the rectangle
    dists = [abs(x - c[0]) for x in (lo[0], hi[0])] + [abs(y - c[1]) for y in (lo[1], hi[1])]
    dists += [np.hypot(x - c[0], y - c[1]) for x in (lo[0], hi[0]) for y in (lo[1], hi[1])]
    kinks = [c[2] + s * np.sqrt(r * r - d * d) for d in dists if d < r for s in (-1, 1)]
    kinks = [k for k in kinks if a < k < b]
    return integrate.quad(_slice_area, a, b, args=(c, r, lo, hi), points=kinks or None, epsabs=1e-13,
                          epsrel=1e-12, limit=200)[0]


def test_octant_closed_form_matches_quadrature():
    # W(a,b,c) against scipy.quad of its own slice-area integrand; 1e-12 is ~100x the round-off
    # of the closed form and far below any error in the antiderivative (which would be O(1e-3)).
    rng = np.random.default_rng(3)
    abc = rng.uniform(0.0, 0.75, size=(60, 3))
    abc = abc[np.sum(abc ** 2, axis=1) < 1.0]
    for a, b, c in abc:
        def q(z):
            rho2 = 1.0 - z * z
            if a * a + b * b >= rho2:
                return 0.0
            rho = np.sqrt(rho2)
            return (a * b - 0.5 * b * np.sqrt(rho2 - b * b) - 0.5 * a * np.sqrt(rho2 - a * a)
                    + 0.5 * rho2 * (np.pi / 2 - np.arcsin(a / rho) - np.arcsin(b / rho)))
        ref = integrate.quad(q, c, np.sqrt(1 - a * a - b * b), epsabs=1e-14, epsrel=1e-13, limit=200)[0]
        got = _octant_volume(np.array([a]), np.array([b]), np.array([c]))[0]
        assert got == pytest.approx(ref, abs=1e-12)
    # symmetry in its arguments and the closed forms of the quarter cap and the octant
    w = [_octant_volume(np.array([x]), np.array([y]), np.array([z]))[0]
         for x, y, z in ((0.1, 0.3, 0.5), (0.5, 0.1, 0.3), (0.3, 0.5, 0.1))]
    assert max(w) - min(w) < 1e-14
    c = 0.37
    assert _octant_volume(np.zeros(1), np.zeros(1), np.array([c]))[0] == pytest.approx(
        np.pi * (1 - c) ** 2 * (2 + c) / 12, abs=1e-15)
    assert _octant_volume(np.zeros(1), np.zeros(1), np.zeros(1))[0] == pytest.approx(np.pi / 6, abs=1e-15)


def test_sphere_box_volume_matches_independent_quadrature():
    # random spheres against random boxes that cut them; the nested scipy quadrature (split at every
    # kink) is good to ~1e-12 of r^3, so 1e-9 r^3 leaves margin while any wrong term would be >> 1e-4 r^3
    rng = np.random.default_rng(11)
    for _ in range(8):
        r = rng.uniform(0.5, 2.0)
        c = rng.uniform(-1.0, 1.0, 3)
        lo = c + rng.uniform(-1.5, 0.5, 3) * r
        hi = lo + rng.uniform(0.3, 2.0, 3) * r
        got = sphere_box_volume(c[None, :], [r], lo=lo, hi=hi)[0]
        assert got == pytest.approx(_reference_box_volume(c, r, lo, hi), abs=1e-9 * r ** 3)


def test_cap_and_symmetric_splits_are_exact():
    r = 2.0e-5
    c = np.array([[1e-4, 2e-4, 3e-4]])
    h = 0.3 * r  # cap of height h above the plane z = c_z + r - h
    lo = c[0] + np.array([-5 * r, -5 * r, r - h])
    cap = sphere_box_volume(c, [r], lo=lo, hi=c[0] + 5 * r)[0]
    assert cap == pytest.approx(np.pi * h * h * (3 * r - h) / 3, rel=1e-12)
    # centre on a corner / edge / face of the grid: 8 / 4 / 2 equal parts, each exact
    for shift, parts in (((0, 0, 0), 8), ((0, 0, 0.5), 4), ((0, 0.5, 0.5), 2)):
        e = np.array([-1.0, 0.0, 1.0]) * 3 * r
        pos = np.array([[0.0, 0.0, 0.0]]) + np.array(shift) * 3 * r
        g = packing_fraction_grid(pos, [r], x_edges=e, y_edges=e, z_edges=e)
        nonzero = g.solid_volume[g.solid_volume > 0]
        assert nonzero.size == parts
        np.testing.assert_allclose(nonzero, SPHERE * r ** 3 / parts, rtol=1e-12)


@pytest.mark.parametrize("case", ["inside", "touching_faces", "corner", "random"])
def test_single_sphere_split_over_many_cells_sums_to_its_volume(case):
    # the parts in all cells must add up to 4/3 pi r^3 to 1e-9 (round-off is ~1e-15 per cell)
    rng = np.random.default_rng({"inside": 1, "touching_faces": 2, "corner": 3, "random": 4}[case])
    for _ in range(20):
        r = rng.uniform(5e-6, 60e-6)
        edges = [np.sort(np.concatenate([[-1e-3, 1e-3], rng.uniform(-2 * r, 2 * r, rng.integers(1, 9))]))
                 for _ in range(3)]
        if case == "inside":
            edges = [np.array([-1e-3, -0.2e-3, 0.3e-3, 1e-3]) for _ in range(3)]
            c = rng.uniform(-0.2e-3 + r, 0.3e-3 - r, 3)
        elif case == "touching_faces":
            # sphere tangent to cell faces on every axis, from either side
            c = np.array([e[rng.integers(1, e.size - 1)] for e in edges]) + rng.choice([-r, r], 3)
        elif case == "corner":
            c = np.array([e[rng.integers(1, e.size - 1)] for e in edges])  # centre on a grid vertex
        else:
            c = rng.uniform(-2 * r, 2 * r, 3)
        g = packing_fraction_grid(c[None, :], [r], x_edges=edges[0], y_edges=edges[1], z_edges=edges[2])
        assert g.solid_volume.sum() == pytest.approx(SPHERE * r ** 3, rel=1e-9)
        assert np.all(g.solid_volume >= 0.0)


def _lattice(kind, a, n):
    basis = {"sc": [[0, 0, 0]],
             "bcc": [[0, 0, 0], [0.5, 0.5, 0.5]],
             "fcc": [[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]}[kind]
    g = np.stack(np.meshgrid(*[np.arange(-2, n + 2)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = (g[:, None, :] + np.array(basis, dtype=float)[None, :, :]).reshape(-1, 3) * a
    r = {"sc": a / 2, "bcc": a * np.sqrt(3) / 4, "fcc": a * np.sqrt(2) / 4}[kind]
    return pts, r


@pytest.mark.parametrize("kind,phi", [("sc", np.pi / 6), ("bcc", np.pi * np.sqrt(3) / 8),
                                      ("fcc", np.pi / (3 * np.sqrt(2)))])
def test_lattices_give_their_packing_fraction(kind, phi):
    a = 50e-6
    pts, r = _lattice(kind, a, 8)
    rng = np.random.default_rng(5)
    # (1) cells that are integer multiples of the lattice period, at random offsets that cut spheres:
    # phi is exact by translation invariance, so only round-off (1e-12) separates it from the value
    off = rng.uniform(0, a, 3)
    g = packing_fraction_grid(pts, np.full(len(pts), r), x_edges=off[0] + a * np.arange(0, 7, 2),
                              y_edges=off[1] + a * np.arange(0, 7, 3), z_edges=off[2] + a * np.array([0, 1, 5]))
    np.testing.assert_allclose(g.phi, phi, atol=1e-9)
    # (2) a region of whole periods cut into cells that are not aligned with the lattice: each cell
    # differs from phi by its partial periods, but the mean over the equal cells is exact
    off = rng.uniform(0, a, 3)
    # (cell sizes 1.2a, 0.857a, 0.75a: not multiples of a/2, the shortest period of any projection)
    g = packing_fraction_grid(pts, r, x_edges=off[0] + np.linspace(0, 6 * a, 6),
                              y_edges=off[1] + np.linspace(0, 6 * a, 8), z_edges=off[2] + np.linspace(0, 3 * a, 5))
    assert g.mean == pytest.approx(phi, abs=1e-9)
    assert g.std > 1e-4  # the unaligned cells really do cut spheres unevenly
    # the single-box helpers agree on a box of whole periods
    lo = off
    assert packing_fraction_box(pts, r, lo=lo, hi=lo + 6 * a) == pytest.approx(phi, abs=1e-9)
    assert void_fraction_box(pts, r, lo=lo, hi=lo + 6 * a) == pytest.approx(1 - phi, abs=1e-9)


def _random_bed(rng, n, lx, ly, lz, rmin, rmax):
    r = rng.uniform(rmin, rmax, n)
    p = np.column_stack([rng.uniform(0, lx, n), rng.uniform(0, ly, n), rng.uniform(0, lz, n)])
    return p, r


def test_random_bed_independent_of_grid_offset():
    # Poisson spheres: E[phi] = sum v / V_domain for any region away from the x/z walls.
    # The std of phi in a region of volume V is sqrt(<v^2> n / V_dom) / sqrt(V) (shot noise);
    # 4 sigma bounds a false failure below 1e-4 per offset.
    rng = np.random.default_rng(7)
    lx, ly, lz = 4e-3, 1e-3, 1e-3
    p, r = _random_bed(rng, 40000, lx, ly, lz, 15e-6, 35e-6)
    v = SPHERE * r ** 3
    expected = v.sum() / (lx * ly * lz)
    region = (2e-3, 1e-3, 0.5e-3)
    sigma = np.sqrt(np.sum(v ** 2) / (lx * ly * lz) / np.prod(region))
    means = []
    for _ in range(6):
        off = rng.uniform(0, 0.5e-3, 3)
        g = packing_fraction_grid(p, r, x_edges=0.5e-3 + off[0] + np.linspace(0, region[0], 9),
                                  y_edges=off[1] + np.linspace(0, region[1], 5),
                                  z_edges=0.2e-3 + off[2] * 0.5 + np.linspace(0, region[2], 3), periodic_y=ly)
        assert g.mean == pytest.approx(expected, abs=4 * sigma)
        means.append(g.mean)
    assert np.ptp(means) < 8 * sigma


def test_periodic_y_counts_wrapped_parts():
    # with the grid spanning one full period in y and all of x, z, every sphere's volume is counted
    # exactly once, including those crossing y = 0 or y = ly and those stored outside [0, ly)
    rng = np.random.default_rng(8)
    lx, ly, lz = 1e-3, 0.4e-3, 0.3e-3
    p, r = _random_bed(rng, 3000, lx, ly, lz, 10e-6, 30e-6)
    p[:, 1] += rng.integers(-2, 3, p.shape[0]) * ly  # unwrapped images
    g = packing_fraction_grid(p, r, x_edges=np.linspace(-0.1e-3, 1.1e-3, 7), y_edges=np.linspace(0, ly, 4),
                              z_edges=np.linspace(-0.1e-3, 0.4e-3, 3), periodic_y=ly)
    assert g.solid_volume.sum() == pytest.approx(np.sum(SPHERE * r ** 3), rel=1e-10)
    # without the periodic wrap, the parts beyond y = 0 and y = ly are lost
    g2 = packing_fraction_grid(p, r, x_edges=g.x_edges, y_edges=g.y_edges, z_edges=g.z_edges)
    assert g2.solid_volume.sum() < 0.9 * g.solid_volume.sum()
    with pytest.raises(ValueError, match="periodic_y"):
        packing_fraction_grid(p, r, x_edges=g.x_edges, y_edges=np.linspace(0, 2 * ly, 3), z_edges=g.z_edges,
                              periodic_y=ly)


def test_mean_and_std_follow_seed002_eqs_13_14():
    rng = np.random.default_rng(9)
    p, r = _random_bed(rng, 5000, 10e-3, 2e-3, 0.15e-3, 20e-6, 30e-6)
    g = packing_fraction_grid(p, r, x_edges=500e-6 * np.arange(21), y_edges=500e-6 * np.arange(5),
                              z_edges=[0.0, 0.15e-3], periodic_y=2e-3)
    assert g.phi.shape == (20, 4, 1)
    phi = g.phi.ravel()
    assert g.mean == pytest.approx(phi.sum() / 80, rel=1e-14)
    assert g.std == pytest.approx(np.sqrt(np.sum((phi - phi.mean()) ** 2) / 79), rel=1e-12)


def test_vertical_profile_of_a_square_monolayer():
    # spheres of radius r on a square lattice of spacing 2r: a slab [z0, z1] of the unit cell holds
    # pi (r^2 (z1 - z0) - (z1^3 - z0^3)/3) (centre at z = 0), exact
    r = 25e-6
    g = np.stack(np.meshgrid(np.arange(-1, 11), np.arange(-1, 11), indexing="ij"), -1).reshape(-1, 2) * 2 * r
    p = np.column_stack([g, np.zeros(len(g))])
    ze = np.linspace(-r, r, 9)
    zc, phi = packing_fraction_profile(p, r, z_edges=ze, x_range=(0.3 * r, 0.3 * r + 16 * r),
                                       y_range=(1.1 * r, 1.1 * r + 12 * r))
    expected = np.pi * (r * r * np.diff(ze) - np.diff(ze ** 3) / 3) / (4 * r * r * np.diff(ze))
    np.testing.assert_allclose(phi, expected, rtol=1e-10)
    np.testing.assert_allclose(zc, 0.5 * (ze[1:] + ze[:-1]))


def test_input_validation_names_the_argument():
    p = np.zeros((2, 3))
    with pytest.raises(ValueError, match="radii"):
        packing_fraction_grid(p, [1e-5, -1e-5], x_edges=[0, 1], y_edges=[0, 1], z_edges=[0, 1])
    with pytest.raises(ValueError, match="positions"):
        packing_fraction_grid(np.zeros((2, 2)), 1e-5, x_edges=[0, 1], y_edges=[0, 1], z_edges=[0, 1])
    with pytest.raises(ValueError, match="y_edges"):
        packing_fraction_grid(p, 1e-5, x_edges=[0, 1], y_edges=[1, 0], z_edges=[0, 1])
    with pytest.raises(ValueError, match="hi"):
        packing_fraction_box(p, 1e-5, lo=[0, 0, 0], hi=[1, 0, 1])


@pytest.mark.parametrize("kind,phi", [("sc", np.pi / 6), ("bcc", np.pi * np.sqrt(3) / 8),
                                      ("fcc", np.pi / (3 * np.sqrt(2)))])
def test_centre_count_of_lattices_in_whole_periods(kind, phi):
    # a box of n^3 whole periods at a random offset holds exactly n^3 x (atoms per cell) centres
    # (no centre on a face: the offset is generic), so count="centre" gives the lattice fraction
    # exactly, as count="exact" does by translation invariance; only round-off separates them
    a = 50e-6
    pts, r = _lattice(kind, a, 8)
    off = np.random.default_rng(11).uniform(0, a, 3)
    lo, hi = off, off + 5 * a
    for count in ("centre", "exact"):
        assert packing_fraction_box(pts, r, lo=lo, hi=hi, count=count) == pytest.approx(phi, abs=1e-12)
    g = packing_fraction_grid(pts, r, x_edges=off[0] + a * np.arange(0, 7, 2), y_edges=off[1] + a * np.arange(0, 7, 3),
                              z_edges=off[2] + a * np.array([0, 1, 5]), count="centre")
    np.testing.assert_allclose(g.phi, phi, atol=1e-12)


def test_centre_and_exact_counts_differ_by_the_cut_top_layer():
    # m layers of a simple-cubic packing (spacing a = 2r) resting on a plate at z = 0, centres at
    # z = (k + 1/2) a; a box from the plate to just above the top layer's centres, z1 = (m - 1/2) a.
    # count="exact" holds half of the top layer: phi = (pi/6) (m - 1/2) a^3 / ((m - 1/2) a^3) = pi/6.
    # count="centre" holds the whole top layer: phi = (pi/6) m / (m - 1/2).
    a, m = 40e-6, 4
    g = np.stack(np.meshgrid(np.arange(-1, 9), np.arange(-1, 9), np.arange(m), indexing="ij"), -1).reshape(-1, 3)
    p = (g + 0.5) * a
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([6 * a, 6 * a, (m - 0.5) * a + 1e-15])  # 1e-15 m above the centres: phi moves by ~1e-11
    assert packing_fraction_box(p, a / 2, lo=lo, hi=hi) == pytest.approx(np.pi / 6, rel=1e-9)
    assert packing_fraction_box(p, a / 2, lo=lo, hi=hi, count="centre") == pytest.approx(
        np.pi / 6 * m / (m - 0.5), rel=1e-9)


def test_centre_count_puts_a_straddling_sphere_in_one_cell():
    # a sphere centred on the face x = 0 between two cells: the exact count splits it 1/2 : 1/2, the
    # centre count puts all of it in [0, 1) (cells are half-open); a centre outside the grid counts nowhere
    edges = dict(x_edges=[-1.0, 0.0, 1.0], y_edges=[-2.0, 2.0], z_edges=[-2.0, 2.0])
    ex = packing_fraction_grid([[0.0, 0.0, 0.0]], 1.0, **edges).solid_volume.ravel()
    ce = packing_fraction_grid([[0.0, 0.0, 0.0]], 1.0, **edges, count="centre").solid_volume.ravel()
    np.testing.assert_allclose(ex, [SPHERE / 2, SPHERE / 2], rtol=1e-12)
    np.testing.assert_allclose(ce, [0.0, SPHERE], rtol=1e-15)
    out = packing_fraction_grid([[1.5, 0.0, 0.0]], 1.0, **edges, count="centre").solid_volume
    assert out.sum() == 0.0
    # periodic y: a centre stored one period away is wrapped into its cell
    per = packing_fraction_grid([[0.5, 3.0 + 4.0, 0.0]], 1.0, x_edges=[0.0, 1.0], y_edges=[-2.0, 0.0, 2.0],
                                z_edges=[-2.0, 2.0], periodic_y=4.0, count="centre").solid_volume.ravel()
    np.testing.assert_allclose(per, [SPHERE, 0.0], rtol=1e-15)   # y = 7 -> -1


def test_count_option_is_validated():
    with pytest.raises(ValueError, match="count='whole'"):
        packing_fraction_grid(np.zeros((1, 3)), 1e-5, x_edges=[0, 1], y_edges=[0, 1], z_edges=[0, 1], count="whole")
    with pytest.raises(ValueError, match="packing_fraction_box: count"):
        packing_fraction_box(np.zeros((1, 3)), 1e-5, lo=[0, 0, 0], hi=[1, 1, 1], count=None)
