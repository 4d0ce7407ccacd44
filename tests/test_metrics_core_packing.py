"""The layer's interior packing fraction (metrics.core_packing_fraction, bed_metrics' phi_core)."""

import math

import numpy as np
import pytest

from taichidem.metrics import core_packing_fraction

FCC = math.pi / (3 * math.sqrt(2))
SC = math.pi / 6


def _fcc_slab(a, nx, ny, z_lo, z_hi):
    """FCC lattice points (constant a) with centres in [z_lo, z_hi], x over -2a..(nx+2)a, y periodic
    over ny periods; touching spheres (R = a sqrt(2) / 4)."""
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    nz = int(z_hi / a) + 2
    g = np.stack(np.meshgrid(np.arange(-2, nx + 2), np.arange(ny), np.arange(-2, nz), indexing="ij"),
                 axis=-1).reshape(-1, 3)
    pts = (g[:, None, :] + basis[None]).reshape(-1, 3) * a
    pts = pts[(pts[:, 2] >= z_lo) & (pts[:, 2] <= z_hi)]
    return pts, a * math.sqrt(2) / 4


def test_fcc_slab_cut_between_two_planes_gives_the_lattice_fraction():
    # an FCC slab between the planes z = base and z = surface; the core (one diameter D = a/sqrt(2) in
    # from each plane, by default: the number-mean diameter) is 3 lattice periods high and 4 x 2 periods
    # wide, so by translation invariance it holds exactly the lattice's fraction pi/(3 sqrt 2): only
    # round-off (1e-12 of it) separates the two
    a = 40e-6
    D = a / math.sqrt(2)
    base = 0.3 * a                              # a plane that cuts no lattice symmetry
    surface = base + 2 * D + 3 * a
    pts, r = _fcc_slab(a, 4, 2, base, surface)
    kw = dict(x_range=(0.1 * a, 4.1 * a), y_range=(0.0, 2 * a), base=base, surface=surface, periodic_y=2 * a)
    assert core_packing_fraction(pts, r, **kw) == pytest.approx(FCC, abs=1e-12)
    # grains within D/2 of the base reach less than D above it: taking them out (a loose boundary
    # layer) leaves the core exactly as it was, while the whole slab loses solid
    keep = pts[:, 2] > base + 0.5 * D
    assert keep.sum() < len(pts)
    assert core_packing_fraction(pts[keep], r, **kw) == pytest.approx(FCC, abs=1e-12)
    whole = dict(kw, margin=0.0)
    assert core_packing_fraction(pts[keep], r, **whole) < core_packing_fraction(pts, r, **whole) - 0.01


def test_default_margin_is_one_number_mean_diameter():
    # one sphere of radius R centred at z = 0, base 2R below it: the core starts at z = base + 2R = 0,
    # so it holds the upper half of the sphere, (2/3) pi R^3, in a box 1 mm x 1 mm x 3R
    R = 20e-6
    kw = dict(x_range=(-0.5e-3, 0.5e-3), y_range=(-0.5e-3, 0.5e-3), base=-2 * R, surface=5 * R)
    vol = 1e-3 * 1e-3 * 3 * R
    got = core_packing_fraction(np.zeros((1, 3)), [R], **kw)
    assert got == pytest.approx(2 / 3 * math.pi * R ** 3 / vol, rel=1e-12)
    # a margin of R instead: the core [-R, 4R] holds the whole sphere
    got = core_packing_fraction(np.zeros((1, 3)), [R], margin=R, **kw)
    assert got == pytest.approx(4 / 3 * math.pi * R ** 3 / (1e-3 * 1e-3 * 5 * R), rel=1e-12)
    # a sphere outside the lateral range does not set the margin (its 10x larger diameter would
    # leave no core at all)
    pts = np.array([[0.0, 0.0, 0.0], [2e-3, 0.0, 0.0]])
    got = core_packing_fraction(pts, [R, 10 * R], **kw)
    assert got == pytest.approx(2 / 3 * math.pi * R ** 3 / vol, rel=1e-12)


def test_too_thin_a_layer_has_no_core_and_bad_input_is_named():
    R = 20e-6
    kw = dict(x_range=(0.0, 1e-3), y_range=(0.0, 1e-3))
    # a layer 1.5 D high: nothing is more than one diameter from both its base and its surface
    assert math.isnan(core_packing_fraction(np.array([[5e-4, 5e-4, R]]), [R], base=0.0, surface=3 * R, **kw))
    # no grain in the layer: no diameter to take the margin from
    assert math.isnan(core_packing_fraction(np.array([[5e-4, 5e-4, 1.0]]), [R], base=0.0, surface=1e-3, **kw))
    with pytest.raises(ValueError, match=r"margin=-1e-06 \[m\]"):
        core_packing_fraction(np.zeros((1, 3)), [R], base=0.0, surface=1e-3, margin=-1e-6, **kw)
    with pytest.raises(ValueError, match=r"surface=nan \[m\]"):
        core_packing_fraction(np.zeros((1, 3)), [R], base=0.0, surface=float("nan"), **kw)
    with pytest.raises(ValueError, match=r"x_range=\(1.0, 0.0\) \[m\]"):
        core_packing_fraction(np.zeros((1, 3)), [R], base=0.0, surface=1e-3, x_range=(1.0, 0.0),
                              y_range=(0.0, 1e-3))


def _sc_bed(D, ncols, ny, nz, sparse_layers=()):
    """A simple-cubic bed (spacing D, touching spheres) nz layers high; the layers in ``sparse_layers``
    keep every other column in x only."""
    ix, iy, iz = np.meshgrid(np.arange(ncols), np.arange(ny), np.arange(nz), indexing="ij")
    ix, iy, iz = ix.ravel(), iy.ravel(), iz.ravel()
    keep = ~(np.isin(iz, sparse_layers) & (ix % 2 == 1))
    x = np.stack([(ix + 0.5) * D, -0.5 * ny * D + (iy + 0.5) * D, (iz + 0.5) * D], axis=1)[keep]
    return x, np.full(len(x), 0.5 * D)


def test_bed_metrics_phi_core_leaves_out_a_loose_bottom_layer():
    # a simple-cubic bed six layers high (mean surface at 6 D, as in the exact bed_metrics test) whose
    # two lowest layers hold every other column only: the core from D to 5 D holds layers 1-4, one of
    # them half full: (3 + 1/2) / 4 of pi/6 = 7 pi / 48, exact
    from taichidem.spreading import bed_metrics
    D = 50e-6
    W = 2 * D
    x, r = _sc_bed(D, 80, 2, 6, sparse_layers=(0, 1))
    kw = dict(x_range=(0.0, 80 * D), width=W, layer_top=8 * D, cells_x=20, periodic_y=W)
    m = bed_metrics({"position": x, "radius": r}, **kw)
    assert m["layer_height"] == pytest.approx(6 * D, rel=1e-12)
    assert m["phi_core"] == pytest.approx(7 * math.pi / 48, rel=1e-12)
    # the same bed on a plate whose rough substrate reaches z = D (its spheres are not in the
    # snapshot): the core starts at 2 D and holds the four dense layers alone
    m = bed_metrics({"position": x, "radius": r}, substrate_top=D, **kw)
    assert m["phi_core"] == pytest.approx(SC, rel=1e-12)
    # the fraction below the surface still counts the loose layers: 5/6 of pi/6
    assert m["phi_below_surface"] == pytest.approx(5 / 6 * SC, rel=1e-12)
    # a bed one layer (D) high has no interior
    x, r = _sc_bed(D, 80, 2, 1)
    assert math.isnan(bed_metrics({"position": x, "radius": r}, **kw)["phi_core"])


def test_phi_core_has_a_unit():
    from taichidem.metrics import METRIC_UNITS
    assert METRIC_UNITS["phi_core"] == "-"
