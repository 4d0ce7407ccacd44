"""Tests of taichidem.insertion (overlap-free insertion, pure numpy).

Overlaps are checked by brute force with scipy's cKDTree (periodic axes via ``boxsize``, i.e. a
true minimum-image search): any pair closer than r_i + r_j + min_gap fails, with no tolerance
(the insertion code keeps a 1e-12 relative safety margin, so exact float comparisons hold).
"""
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from taichidem.insertion import (InsertionJammedError, InsertionTooDenseError, PourSource, fill_box,
                                 heap_box, lattice_fill, rain_source, rsa_fraction_bound)
from taichidem.psd import Discrete, Monodisperse, Tabulated, TruncatedNormal

UM = 1e-6
SEED003 = TruncatedNormal(30 * UM, 10 * UM, 7 * UM, 70 * UM)
SEED001 = TruncatedNormal(90 * UM, 18 * UM, 60 * UM, 120 * UM)


def min_clearance(pos, r, lo, hi, periodic, gap=0.0):
    """Smallest (centre distance - r_i - r_j - gap) over all pairs that could conflict, by a
    minimum-image k-d tree search; +inf if no pair is within reach."""
    lo = np.asarray(lo, float)
    L = np.asarray(hi, float) - lo
    per = np.asarray(periodic, bool)
    p = np.where(per, np.mod(pos - lo, L), pos - lo)
    p = np.where(per, np.minimum(p, np.nextafter(L, 0)), p)
    big = 10 * (L.max() + np.abs(p).max())
    tree = cKDTree(p + np.where(per, 0.0, big / 2), boxsize=np.where(per, L, 2 * big))
    pairs = tree.query_pairs(2 * r.max() + gap + 1e-12, output_type="ndarray")
    if len(pairs) == 0:
        return math.inf
    dv = p[pairs[:, 0]] - p[pairs[:, 1]]
    dv -= np.where(per, L * np.round(dv / L), 0.0)
    d = np.linalg.norm(dv, axis=1)
    return float(np.min(d - r[pairs[:, 0]] - r[pairs[:, 1]] - gap))


def inside(pos, r, lo, hi, periodic):
    lo, hi, per = np.asarray(lo), np.asarray(hi), np.asarray(periodic)
    ok_w = (pos - r[:, None] >= lo) & (pos + r[:, None] <= hi)
    ok_p = (pos >= lo) & (pos < hi)
    return bool(np.all(np.where(per, ok_p, ok_w)))


def box_for(n, psd, phi, aspect=(1.0, 1.0, 1.0)):
    v = n * psd.mean_volume() / phi
    s = (v / np.prod(aspect)) ** (1 / 3)
    return (0.0, 0.0, 0.0), tuple(s * a for a in aspect)


# --------------------------------------------------------------------------------------------
# fill_box
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, False),
                                      (True, True, True)])
def test_fill_box_monodisperse_no_overlap_and_fraction(periodic):
    psd = Monodisperse(50 * UM)
    lo, hi = box_for(3000, psd, 0.32)
    pos, r = fill_box(lo, hi, psd, volume_fraction=0.32, rng=1, periodic=periodic)
    assert pos.shape == (r.size, 3)
    assert min_clearance(pos, r, lo, hi, periodic) >= 0.0
    assert inside(pos, r, lo, hi, periodic)
    V = np.prod(np.subtract(hi, lo))
    vol = np.sum(4 / 3 * np.pi * r ** 3)
    # the drawn total is the nearest to φV: within one particle's volume
    assert abs(vol - 0.32 * V) <= 4 / 3 * np.pi * r.max() ** 3


def test_periodic_minimum_image_is_respected():
    # a thin periodic slab: many pairs interact only through the boundary
    psd = Monodisperse(40 * UM)
    lo, hi = (0, 0, 0), (400 * UM, 400 * UM, 200 * UM)
    per = (True, True, False)
    pos, r = fill_box(lo, hi, psd, volume_fraction=0.3, rng=7, periodic=per)
    assert min_clearance(pos, r, lo, hi, per) >= 0.0
    # the check is meaningful: particles straddle both periodic faces ...
    for ax in (0, 1):
        assert np.any(pos[:, ax] < lo[ax] + r) and np.any(pos[:, ax] > hi[ax] - r)
    # ... and a check that ignores periodicity would not see all pairs that matter
    d_naive = cKDTree(pos).query_pairs(2 * r.max() + 2e-6)
    d_mi = cKDTree(pos, boxsize=[400e-6, 400e-6, 1.0]).query_pairs(2 * r.max() + 2e-6)
    assert len(d_mi) > len(d_naive)


def test_polydisperse_seed003_no_overlap_fraction_and_min_gap():
    lo, hi = box_for(4000, SEED003, 0.33, aspect=(2, 1, 1))
    per = (True, True, False)
    gap = 1 * UM
    pos, r = fill_box(lo, hi, SEED003, volume_fraction=0.33, rng=3, periodic=per, min_gap=gap)
    assert min_clearance(pos, r, lo, hi, per, gap) >= 0.0
    assert inside(pos, r, lo, hi, per)
    V = np.prod(np.subtract(hi, lo))
    assert abs(np.sum(4 / 3 * np.pi * r ** 3) - 0.33 * V) <= 4 / 3 * np.pi * r.max() ** 3
    assert r.min() >= 3.5 * UM and r.max() <= 35 * UM


def test_positions_uniform_in_periodic_box():
    # RSA (with voxel-accelerated sampling late in the fill) must not bias where particles go:
    # counts in 10 slabs along x. For independent uniform centres the SD of a slab count is
    # √(n·0.1·0.9); packing makes counts *more* even, so a 5-SD band is conservative.
    psd = Monodisperse(30 * UM)
    lo, hi = box_for(6000, psd, 0.34)
    pos, r = fill_box(lo, hi, psd, volume_fraction=0.34, rng=11, periodic=(True,) * 3)
    n = r.size
    counts = np.histogram(pos[:, 0], bins=10, range=(lo[0], hi[0]))[0]
    assert np.all(np.abs(counts - n / 10) < 5 * math.sqrt(n * 0.09))


def test_count_mode_exact_and_deterministic():
    lo, hi = (0, 0, 0), (1e-3, 0.5e-3, 0.5e-3)
    a = fill_box(lo, hi, SEED001, count=100, rng=5)
    b = fill_box(lo, hi, SEED001, count=100, rng=5)
    c = fill_box(lo, hi, SEED001, count=100, rng=6)
    assert a[1].size == 100
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    assert min_clearance(*a, lo, hi, (False,) * 3) >= 0.0


def test_explicit_diameter_list_placed_as_given():
    d = np.array([80, 60, 60, 40, 40, 40, 20] * 20) * UM
    lo, hi = (0, 0, 0), (0.6e-3, 0.6e-3, 0.6e-3)
    pos, r = fill_box(lo, hi, d, rng=2)
    assert np.array_equal(np.sort(2 * r), np.sort(d))
    assert min_clearance(pos, r, lo, hi, (False,) * 3) >= 0.0


def test_avoids_existing_particles():
    # a fixed rough plate of 30 µm spheres below and into the box (seed 003 style)
    g = np.arange(15e-6, 600e-6, 30e-6)
    X, Y = np.meshgrid(g, g, indexing="ij")
    plate = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 5e-6)], axis=1)
    pr = np.full(X.size, 14.5e-6)  # not touching each other (30 µm pitch)
    lo, hi = (0, 0, 0), (600e-6, 600e-6, 300e-6)
    per = (True, True, False)
    pos, r = fill_box(lo, hi, SEED003, volume_fraction=0.25, rng=4, periodic=per,
                      avoid_positions=plate, avoid_radii=pr)
    allp, allr = np.vstack([pos, plate]), np.concatenate([r, pr])
    assert min_clearance(allp, allr, lo, hi, per) >= 0.0


def test_impossible_fraction_raises_with_maximum_reached():
    psd = Monodisperse(50 * UM)
    lo, hi = box_for(1500, psd, 0.42)
    # 0.42: above RSA's jamming limit (0.384) but below the up-front bound (0.45), so RSA tries
    with pytest.raises(InsertionJammedError) as info:
        fill_box(lo, hi, psd, volume_fraction=0.42, rng=1, periodic=(True,) * 3)
    e = info.value
    # RSA of monodisperse spheres jams at 0.384; a finite max_attempts stops a little earlier
    assert 0.30 < e.reached_fraction < 0.385
    assert e.placed < e.total
    msg = str(e)
    assert "jammed at volume fraction" in msg and "pour" in msg and "settle" in msg
    assert f"{e.reached_fraction:.4f}" in msg


@pytest.mark.parametrize("kwargs, words", [
    (dict(lo=(0, 0, 1e-3), hi=(1e-3, 1e-3, 1e-3)), ["fill_box", "hi[2]", "0.001", "m"]),
    (dict(volume_fraction=0.0), ["fill_box", "volume_fraction", "0.0"]),
    (dict(volume_fraction=-0.1), ["fill_box", "volume_fraction", "-0.1"]),
    (dict(volume_fraction=0.74), ["fill_box", "volume_fraction", "0.74"]),
    (dict(volume_fraction=None, count=0), ["fill_box: count=0 [count] must be >= 1"]),
    (dict(volume_fraction=None, count=-3), ["fill_box", "count", "-3"]),
    (dict(count=10), ["fill_box", "exactly one"]),
    (dict(volume_fraction=None), ["fill_box", "exactly one"]),
    (dict(min_gap=-1e-6), ["fill_box", "min_gap", "-1e-06", "m"]),
    (dict(domain=((0, 0, 0), (0.5e-3, 1e-3, 1e-3))), ["fill_box", "domain", "m"]),
    (dict(hi=(1e-3, 1e-3, 60e-6)), ["fill_box", "axis 2", "m"]),
])
def test_fill_box_invalid_input(kwargs, words):
    args = dict(lo=(0, 0, 0), hi=(1e-3, 1e-3, 1e-3), volume_fraction=0.2)
    args.update(kwargs)
    lo, hi = args.pop("lo"), args.pop("hi")
    with pytest.raises(ValueError) as info:
        fill_box(lo, hi, Monodisperse(100 * UM), **args)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


# --------------------------------------------------------------------------------------------
# lattice_fill
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("periodic", [(False,) * 3, (True, True, False)])
def test_lattice_fill_reaches_half_without_overlap(periodic):
    psd = Monodisperse(50 * UM)
    lo, hi = (0, 0, 0), (1e-3, 1e-3, 0.5e-3)
    pos, r = lattice_fill(lo, hi, psd, volume_fraction=0.55, rng=3, periodic=periodic)
    V = 0.5e-9
    assert abs(np.sum(4 / 3 * np.pi * r ** 3) - 0.55 * V) <= 4 / 3 * np.pi * r.max() ** 3
    assert min_clearance(pos, r, lo, hi, periodic) >= 0.0
    assert inside(pos, r, lo, hi, periodic)
    again = lattice_fill(lo, hi, psd, volume_fraction=0.55, rng=3, periodic=periodic)
    assert np.array_equal(pos, again[0])


def test_lattice_fill_polydisperse_and_too_dense():
    lo, hi = (0, 0, 0), (2e-3, 1e-3, 1e-3)
    pos, r = lattice_fill(lo, hi, SEED001, volume_fraction=0.2, rng=1, periodic=(True, True,
                                                                                  False))
    assert min_clearance(pos, r, lo, hi, (True, True, False)) >= 0.0
    with pytest.raises(ValueError, match="lattice_fill: the box holds"):
        lattice_fill(lo, hi, SEED001, volume_fraction=0.45, rng=1)


# --------------------------------------------------------------------------------------------
# pour source and heap
# --------------------------------------------------------------------------------------------
def test_pour_source_batches_avoid_each_other_and_existing():
    dom = ((0, 0, 0), (2e-3, 1e-3, 3e-3))
    src = rain_source(*dom, SEED001, z_bottom=2e-3, thickness=0.8e-3, seed=4,
                      periodic=(True, True, False), velocity=(0, 0, -0.2))
    assert isinstance(src, PourSource)
    assert src.lo == (0.0, 0.0, 2e-3) and src.hi == (2e-3, 1e-3, 2.8e-3)
    b0 = src.batch(0)
    assert b0.count > 100
    assert np.all(b0.velocities == np.array([0, 0, -0.2]))
    assert inside(b0.positions, b0.radii, src.lo, src.hi, src.periodic)
    # the engine has not moved the first batch yet: the second must avoid it
    b1 = src.batch(1, existing_positions=b0.positions, existing_radii=b0.radii)
    allp = np.vstack([b0.positions, b1.positions])
    allr = np.concatenate([b0.radii, b1.radii])
    assert min_clearance(allp, allr, src.lo, src.hi, src.periodic) >= 0.0
    # deterministic per batch index, different between indices
    assert np.array_equal(src.batch(0).positions, b0.positions)
    assert not np.array_equal(src.batch(2).positions[:10], b0.positions[:10])


def test_pour_source_count_and_carry_over():
    src = PourSource((0, 0, 0), (1e-3, 1e-3, 0.5e-3), Monodisperse(60 * UM), count=50, seed=1)
    b = src.batch(0, carry_over=[60 * UM] * 5)
    assert b.count == 50 and b.unplaced_diameters.size == 0


def test_pour_source_full_region_reports_unplaced():
    src = PourSource((0, 0, 0), (0.5e-3, 0.5e-3, 0.5e-3), Monodisperse(50 * UM), count=20,
                     seed=2, max_attempts=50)
    # fill the region first: the batch cannot place all of its particles and says so
    pos, r = lattice_fill((0, 0, 0), (0.5e-3,) * 3, Monodisperse(50 * UM), volume_fraction=0.55,
                          rng=1, jitter=0.0)
    b = src.batch(0, existing_positions=pos, existing_radii=r)
    assert b.count + b.unplaced_diameters.size == 20
    assert b.unplaced_diameters.size > 0
    if b.count:
        allp, allr = np.vstack([pos, b.positions]), np.concatenate([r, b.radii])
        assert min_clearance(allp, allr, (0, 0, 0), (0.5e-3,) * 3, (False,) * 3) >= 0.0


@pytest.mark.parametrize("make, words", [
    (lambda: PourSource((0, 0, 1e-3), (1e-3, 1e-3, 1e-3), SEED001), ["PourSource", "hi[2]"]),
    (lambda: PourSource((0, 0, 0), (1e-3, 1e-3, 1e-3), SEED001, volume_fraction=0.8),
     ["PourSource", "volume_fraction", "0.8"]),
    (lambda: PourSource((0, 0, 0), (1e-3, 1e-3, 1e-3), SEED001, count=0),
     ["PourSource", "count", "0"]),
    (lambda: PourSource((0, 0, 0), (1e-3, 1e-3, 4e-3), SEED001,
                        domain=((0, 0, 0), (1e-3, 1e-3, 3e-3))), ["PourSource", "domain"]),
    (lambda: rain_source((0, 0, 0), (1e-3, 1e-3, 3e-3), SEED001, z_bottom=2.5e-3,
                         thickness=1e-3), ["rain_source", "domain", "m"]),
    (lambda: rain_source((0, 0, 0), (1e-3, 1e-3, 3e-3), SEED001, z_bottom=1e-3,
                         thickness=-1e-3), ["rain_source", "thickness", "m"]),
    (lambda: heap_box(SEED001, blade_x=0.0, z_bottom=0.0, length=0.0, height=1e-3,
                      y_range=(0, 1e-3)), ["heap_box", "length", "m"]),
    (lambda: heap_box(SEED001, blade_x=0.0, z_bottom=0.0, length=1e-3, height=1e-3,
                      y_range=(0, 1e-3), volume_fraction=1.0), ["volume_fraction", "1.0"]),
])
def test_sources_invalid_input(make, words):
    with pytest.raises(ValueError) as info:
        make()
    for w in words:
        assert w in str(info.value), (w, str(info.value))


@pytest.mark.parametrize("direction", [1, -1])
def test_heap_box_ahead_of_blade(direction):
    pos, r = heap_box(SEED001, blade_x=1e-3, z_bottom=0.2e-3, length=1e-3, height=0.6e-3,
                      y_range=(0, 1e-3), direction=direction, clearance=50e-6,
                      periodic=(False, True, False), rng=3)
    if direction == 1:
        lo, hi = (1.05e-3, 0, 0.2e-3), (2.05e-3, 1e-3, 0.8e-3)
    else:
        lo, hi = (-0.05e-3, 0, 0.2e-3), (0.95e-3, 1e-3, 0.8e-3)
    assert inside(pos, r, lo, hi, (False, True, False))
    assert min_clearance(pos, r, lo, hi, (False, True, False)) >= 0.0
    V = 1e-3 * 1e-3 * 0.6e-3
    assert abs(np.sum(4 / 3 * np.pi * r ** 3) - 0.3 * V) <= 4 / 3 * np.pi * r.max() ** 3


def test_pour_operation_inserts_batches_into_a_run():
    # a periodic box with a floor; 3 batches of 40 spheres poured from a region above it
    import taichidem as td
    from taichidem.insertion import Pour
    mat = td.Material("p", density=2500.0, youngs_modulus=5e7, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    sc = td.Scene(bounds=([0, 0, 0], [0.6e-3, 0.6e-3, 1.5e-3]), periodic=(True, True, False))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    sc.add_material(mat)                            # poured later: declare it so its pairs are compiled
    sim = td.Simulation(sc, td.models.hertz_mindlin(), capacity=200, max_radius=30 * UM)
    src = PourSource((0, 0, 0.9e-3), (0.6e-3, 0.6e-3, 1.4e-3), Monodisperse(50 * UM), count=40, seed=3,
                     periodic=(True, True, False))
    pour = sim.add_operation(Pour(src, material=mat, trigger=td.Every(time=2e-3), total=100))
    sim.run(until=9e-3)
    # triggers at 2, 4, 6, 8 ms: 40 + 40 + 20 (total reached) + nothing
    assert pour.batches == [40, 40, 20, 0][:len(pour.batches)] and pour.inserted == 100
    assert sim.n_particles + sim.n_removed == 100
    s = sim.snapshot()
    assert (s["position"][:, 2] > 0).all()          # nothing fell through the floor
    ids = np.concatenate(pour.ids)
    assert len(np.unique(ids)) == 100


def test_rsa_fraction_bound_values():
    # one size scale: 0.45; a factor 7 in size adds a scale: 1 - 0.55² = 0.6975; two: capped at 0.74
    assert rsa_fraction_bound(50 * UM, 50 * UM) == pytest.approx(0.45, rel=1e-15)
    assert rsa_fraction_bound(10 * UM, 69.9 * UM) == pytest.approx(0.45, rel=1e-15)
    assert rsa_fraction_bound(10 * UM, 70 * UM) == pytest.approx(1 - 0.55 ** 2, rel=1e-15)
    assert rsa_fraction_bound(1 * UM, 49 * UM) == 0.74


def test_too_dense_count_is_refused_before_any_attempt():
    import time
    d = 50 * UM
    side = 1e-3
    n = int(round(0.82 * side ** 3 / (math.pi / 6 * d ** 3)))     # a count that needs φ = 0.82
    t0 = time.perf_counter()
    with pytest.raises(InsertionTooDenseError) as info:
        fill_box((0, 0, 0), (side,) * 3, d, count=n, rng=1)
    # refused from the volume alone: no RSA attempt (which took 18 s to jam), so well under a second
    assert time.perf_counter() - t0 < 1.0
    e = info.value
    assert isinstance(e, ValueError) and isinstance(e, InsertionJammedError)
    assert e.placed == 0 and e.total == n
    msg = str(e)
    for w in (f"fill_box: count={n} [count]", "0.8200", "0.450"):
        assert w in msg
    # a volume fraction above the bound, and an explicit list, are refused the same way
    with pytest.raises(InsertionTooDenseError, match=r"^fill_box: volume_fraction=0\.5 \[-\] must give a solid fraction"):
        fill_box((0, 0, 0), (side,) * 3, d, volume_fraction=0.5, rng=1)
    with pytest.raises(InsertionTooDenseError, match=r"^fill_box: diameters_or_psd='\d+ diameters' \[m\] must give a solid fraction"):
        fill_box((0, 0, 0), (side,) * 3, np.full(n, d), rng=1)


def _solid(r):
    return float(np.sum(4 / 3 * math.pi * r ** 3))


@pytest.mark.parametrize("make", [
    lambda: Discrete([30 * UM, 50 * UM], [0.4, 0.6], basis="mass"),
    lambda: Tabulated([30 * UM, 40 * UM, 60 * UM], [0.0, 0.5, 1.0], basis="mass"),
    lambda: np.array([30, 30, 50]) * UM,                       # a list drawn from with replacement
])
def test_volume_fraction_from_any_distribution(make):
    spec = make()
    lo, hi = (0, 0, 0), (0.6e-3, 0.6e-3, 0.4e-3)
    V = 0.6e-3 * 0.6e-3 * 0.4e-3
    pos, r = fill_box(lo, hi, spec, volume_fraction=0.25, rng=3, periodic=(True, True, False))
    # diameters are drawn until the solid volume is the nearest to φ V: within one particle of it
    assert abs(_solid(r) - 0.25 * V) <= 4 / 3 * math.pi * r.max() ** 3
    assert min_clearance(pos, r, lo, hi, (True, True, False)) >= 0.0
    if isinstance(spec, np.ndarray):
        assert set(np.unique(2 * r)) <= set(spec)
        # number fractions 2/3 and 1/3; binomial 5-sigma band for this many draws
        f = np.mean(2 * r == 30 * UM)
        assert abs(f - 2 / 3) < 5 * math.sqrt(2 / 9 / r.size)
