"""Parametric recoater and bed meshes, rough substrate and STL export.

Tolerances: meshes are built from O(1e-3 m) float64 coordinates, so volumes
(computed by trimesh as sums of signed tetrahedra) carry relative round-off
~1e-15; RTOL_V = 1e-10 is far below any geometric error (a misplaced vertex
of even 1 nm in a 1 mm part changes the volume by ~1e-6 relative).
"""

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from taichidem.geometry.builders import (
    blade_mesh,
    export_stl,
    feed_box_mesh,
    plate_mesh,
    rough_substrate,
    roller_mesh,
    stepped_bed_mesh,
)

RTOL_V = 1e-10  # see module docstring
ATOL_X = 1e-15  # [m]: bounds are exact sums/differences of the inputs


def check_closed(mesh: trimesh.Trimesh, convex: bool):
    assert isinstance(mesh, trimesh.Trimesh)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0.0  # negative signed volume would mean inward normals
    if convex:
        c = mesh.vertices.mean(axis=0)
        out = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center - c)
        assert np.all(out > 0.0)


def face_area(mesh, normal, coord_axis, coord_value, tol=1e-12):
    """Total area [m^2] of faces with unit normal ``normal`` lying in the plane x[coord_axis] = coord_value."""
    n = np.asarray(normal, float)
    sel = (mesh.face_normals @ n > 1 - 1e-9) & (np.abs(mesh.triangles[:, :, coord_axis] - coord_value).max(axis=1) < tol)
    return float(mesh.area_faces[sel].sum())


# ----------------------------------------------------------------------------
# blade
# ----------------------------------------------------------------------------
def test_blade_square():
    t, h, w = 1e-3, 5e-3, 2e-3
    m = blade_mesh(thickness=t, height=h, width=w)
    check_closed(m, convex=True)
    assert m.volume == pytest.approx(t * h * w, rel=RTOL_V)
    np.testing.assert_allclose(m.bounds, [[-t, -w / 2, 0], [0, w / 2, h]], atol=ATOL_X)
    assert face_area(m, (1, 0, 0), 0, 0.0) == pytest.approx(h * w, rel=RTOL_V)  # leading face x = 0
    assert face_area(m, (0, 0, -1), 2, 0.0) == pytest.approx(t * w, rel=RTOL_V)  # bottom z = 0


@pytest.mark.parametrize("bevel", ["trailing", "leading"])
def test_blade_bevel(bevel):
    t, h, w, ang = 1e-3, 5e-3, 2e-3, math.radians(30)
    rise = t / math.tan(ang)
    m = blade_mesh(thickness=t, height=h, width=w, edge_angle=ang, bevel=bevel)
    check_closed(m, convex=True)
    assert m.volume == pytest.approx(t * (h - rise / 2) * w, rel=RTOL_V)
    np.testing.assert_allclose(m.bounds, [[-t, -w / 2, 0], [0, w / 2, h]], atol=ATOL_X)
    low = m.vertices[np.abs(m.vertices[:, 2]) < 1e-15]
    edge_x = 0.0 if bevel == "trailing" else -t
    np.testing.assert_allclose(low[:, 0], edge_x, atol=ATOL_X)  # the knife edge is the only line at z = 0
    # interior angle at the edge: the vertical face and the bevel face
    heel_x = -t if bevel == "trailing" else 0.0
    heel = m.vertices[np.abs(m.vertices[:, 0] - heel_x) < 1e-15][:, 2].min()
    assert heel == pytest.approx(rise, rel=1e-12)


@pytest.mark.parametrize("n", [1, 4, 8])
def test_blade_rounded_square_volume(n):
    """Each rounded corner removes r^2 - (n/2) r^2 sin(pi / 2n) (square minus the faceted quarter fan)."""
    t, h, w, r = 1e-3, 5e-3, 2e-3, 2e-4
    m = blade_mesh(thickness=t, height=h, width=w, edge_radius=r, edge_segments=n)
    check_closed(m, convex=True)
    removed = r * r - 0.5 * n * r * r * math.sin(math.pi / (2 * n))
    assert m.volume == pytest.approx((t * h - 2 * removed) * w, rel=RTOL_V)
    np.testing.assert_allclose(m.bounds, [[-t, -w / 2, 0], [0, w / 2, h]], atol=1e-15)
    # bottom flat between the two tangent points
    assert face_area(m, (0, 0, -1), 2, 0.0) == pytest.approx((t - 2 * r) * w, rel=RTOL_V)


def test_blade_rounded_bevel_spans_height():
    t, h, w = 1e-3, 5e-3, 2e-3
    m = blade_mesh(thickness=t, height=h, width=w, edge_angle=math.radians(45), edge_radius=1e-4, edge_segments=6)
    check_closed(m, convex=True)
    np.testing.assert_allclose(m.bounds[:, 2], [0, h], atol=1e-15)
    # the knife-edge vertices (near x = 0, z = 0) lie on one circle of radius r in the x-z plane
    v = m.vertices[(np.abs(m.vertices[:, 1] + w / 2) < 1e-15) & (m.vertices[:, 0] > -t / 2) & (m.vertices[:, 2] < t / 2)]
    assert len(v) == 7  # edge_segments + 1 points on the arc
    a, b, c = v[0][[0, 2]], v[3][[0, 2]], v[6][[0, 2]]
    # circumcentre of three arc points
    mat = 2 * np.array([b - a, c - a])
    centre = np.linalg.solve(mat, [b @ b - a @ a, c @ c - a @ a])
    np.testing.assert_allclose(np.hypot(v[:, 0] - centre[0], v[:, 2] - centre[1]), 1e-4, rtol=1e-9)
    assert centre[0] == pytest.approx(-1e-4, rel=1e-9)  # tangent to the leading face x = 0


# ----------------------------------------------------------------------------
# roller, plate, feed box, stepped bed
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 16, 64])
def test_roller(n):
    d, ln = 4e-3, 3e-3
    m = roller_mesh(diameter=d, length=ln, segments=n)
    check_closed(m, convex=True)
    radius = d / 2
    assert m.volume == pytest.approx(n / 2 * radius**2 * math.sin(2 * math.pi / n) * ln, rel=RTOL_V)
    rad = np.hypot(m.vertices[:, 0], m.vertices[:, 2])
    np.testing.assert_allclose(rad, radius, rtol=1e-14)  # inscribed polygon: vertices on the circle
    np.testing.assert_allclose(m.bounds[:, 1], [-ln / 2, ln / 2], atol=ATOL_X)
    assert np.abs(m.vertices.mean(axis=0)).max() < 1e-18  # centred on the origin


def test_plate():
    ln, w, th = 4e-3, 3e-4, 1e-4
    m = plate_mesh(length=ln, width=w, thickness=th)
    check_closed(m, convex=True)
    assert m.volume == pytest.approx(ln * w * th, rel=RTOL_V)
    np.testing.assert_allclose(m.bounds, [[0, -w / 2, -th], [ln, w / 2, 0]], atol=ATOL_X)
    assert face_area(m, (0, 0, 1), 2, 0.0) == pytest.approx(ln * w, rel=RTOL_V)


@pytest.mark.parametrize("floor", [None, 3e-4])
def test_feed_box(floor):
    ln, w, d, wt = 2e-3, 1e-3, 1.5e-3, 1e-4
    f = wt if floor is None else floor
    m = feed_box_mesh(length=ln, width=w, depth=d, wall_thickness=wt, floor_thickness=floor)
    check_closed(m, convex=False)
    assert m.volume == pytest.approx((ln + 2 * wt) * (w + 2 * wt) * (d + f) - ln * w * d, rel=RTOL_V)
    np.testing.assert_allclose(m.bounds, [[-ln / 2 - wt, -w / 2 - wt, -d - f], [ln / 2 + wt, w / 2 + wt, 0]], atol=ATOL_X)
    assert face_area(m, (0, 0, 1), 2, -d) == pytest.approx(ln * w, rel=RTOL_V)  # cavity floor
    assert face_area(m, (0, 0, 1), 2, 0.0) == pytest.approx((ln + 2 * wt) * (w + 2 * wt) - ln * w, rel=RTOL_V)  # rim
    assert face_area(m, (-1, 0, 0), 0, ln / 2) == pytest.approx(w * d, rel=RTOL_V)  # inner wall faces the cavity
    assert face_area(m, (0, 0, -1), 2, -d - f) == pytest.approx((ln + 2 * wt) * (w + 2 * wt), rel=RTOL_V)
    assert m.body_count == 1 and m.euler_number == 2  # one closed genus-0 solid


def test_stepped_bed():
    pl, w, sh, hl, bt = 6e-3, 3e-4, 1e-4, 2e-3, 2e-4
    m = stepped_bed_mesh(plate_length=pl, width=w, step_height=sh, heap_length=hl, base_thickness=bt)
    check_closed(m, convex=False)
    assert m.volume == pytest.approx(w * (hl * (sh + bt) + pl * bt), rel=RTOL_V)
    np.testing.assert_allclose(m.bounds, [[-hl, -w / 2, -bt], [pl, w / 2, sh]], atol=ATOL_X)
    assert face_area(m, (0, 0, 1), 2, sh) == pytest.approx(hl * w, rel=RTOL_V)  # heap surface
    assert face_area(m, (1, 0, 0), 0, 0.0) == pytest.approx(sh * w, rel=RTOL_V)  # riser facing the plate
    assert face_area(m, (0, 0, 1), 2, 0.0) == pytest.approx(pl * w, rel=RTOL_V)  # plate surface
    default = stepped_bed_mesh(plate_length=pl, width=w, step_height=sh, heap_length=hl)
    assert default.bounds[0, 2] == pytest.approx(-sh, abs=ATOL_X)


# ----------------------------------------------------------------------------
# STL export
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("units,scale", [("mm", 1e-3), ("um", 1e-6), ("m", 1.0)])
def test_stl_round_trip(tmp_path, units, scale):
    m = stepped_bed_mesh(plate_length=6e-3, width=3e-4, step_height=1e-4, heap_length=2e-3)
    before = m.vertices.copy()
    path = export_stl(m, tmp_path / f"bed_{units}.stl", units=units)
    np.testing.assert_array_equal(m.vertices, before)  # input mesh untouched
    raw = open(path, "rb").read()
    assert len(raw) == 84 + 50 * len(m.faces)  # binary STL: header + count + 50 bytes per triangle
    back = trimesh.load(path, file_type="stl", process=False)
    # STL stores float32: relative error <= 2^-24 ~ 6e-8 of the largest coordinate (6e-3 m)
    np.testing.assert_allclose(back.triangles * scale, m.triangles, rtol=0, atol=6e-3 * 1.2e-7)
    assert back.volume * scale**3 == pytest.approx(m.volume, rel=1e-5)


def test_stl_requires_units(tmp_path):
    m = plate_mesh(length=1e-3, width=1e-3, thickness=1e-4)
    with pytest.raises(TypeError):
        export_stl(m, tmp_path / "a.stl")  # units is required (STL has none)
    with pytest.raises(ValueError, match=r"export_stl: units='cm' must be one of \['m', 'mm', 'um'\]"):
        export_stl(m, tmp_path / "a.stl", units="cm")


# ----------------------------------------------------------------------------
# rough substrate
# ----------------------------------------------------------------------------
def nearest(xy, query, width, periodic):
    """Distances [m] from query points to the nearest centre (minimum image in y if periodic)."""
    shift = np.array([0.0, width / 2])
    if periodic:
        tree = cKDTree(np.mod(xy + shift, [1e9, width]), boxsize=[1e9, width])
        return tree.query(np.mod(query + shift, [1e9, width]), k=1)[0], tree
    tree = cKDTree(xy + shift)
    return tree.query(query + shift, k=1)[0], tree


def pair_min(tree):
    d, _ = tree.query(tree.data, k=2)
    return d[:, 1].min()


@pytest.mark.parametrize("pattern", ["regular", "random"])
@pytest.mark.parametrize("periodic", [True, False])
def test_rough_substrate(pattern, periodic):
    ln, w, dia, z0 = 1e-3, 3e-4, 3e-5, 1e-5
    pos, rad = rough_substrate(length=ln, width=w, sphere_diameter=dia, pattern=pattern, seed=7,
                               z=z0, periodic_y=periodic)
    r = dia / 2
    assert pos.shape == (len(rad), 3) and len(rad) > 50
    np.testing.assert_allclose(rad, r, rtol=0, atol=0)
    np.testing.assert_allclose(pos[:, 2], z0 + r, rtol=1e-15)  # resting on the plane z
    assert pos[:, 0].min() >= r - 1e-18 and pos[:, 0].max() <= ln - r + 1e-18
    if periodic:
        assert pos[:, 1].min() >= -w / 2 and pos[:, 1].max() < w / 2
    else:
        assert pos[:, 1].min() >= -w / 2 + r - 1e-18 and pos[:, 1].max() <= w / 2 - r + 1e-18
    # covering: sample the allowed centre region; nowhere is there room for one more sphere
    rng = np.random.default_rng(0)
    ylo, yhi = (-w / 2, w / 2) if periodic else (-w / 2 + r, w / 2 - r)
    q = np.column_stack([rng.uniform(r, ln - r, 20000), rng.uniform(ylo, yhi, 20000)])
    dist, tree = nearest(pos[:, :2], q, w, periodic)
    # non-overlap: centre distances >= diameter up to float64 round-off (1e-12 relative)
    assert pair_min(tree) >= dia * (1 - 1e-12)
    # random: gap filling on a grid of step d/8 leaves holes of at most d/8/sqrt(2) beyond d
    limit = dia * (1 + 1 / 8 / math.sqrt(2) + 1e-9) if pattern == "random" else dia
    assert dist.max() < limit
    # area fraction of footprints: hexagonal close packing 0.907 (stretched a little), RSA jamming ~0.547
    frac = len(rad) * math.pi * r * r / (ln * w)
    if pattern == "regular":
        assert 0.75 < frac < 0.91
    else:
        assert 0.45 < frac < 0.65


def test_rough_substrate_regular_exact_count():
    # length = 33.33 d -> 33 per even row, 32 per odd row; width = 10 rows of d (>= d sqrt(3)/2, even)
    pos, _ = rough_substrate(length=1e-3, width=3e-4, sphere_diameter=3e-5)
    assert len(pos) == 5 * 33 + 5 * 32


def test_rough_substrate_seeded():
    kw = dict(length=5e-4, width=2e-4, sphere_diameter=3e-5, pattern="random")
    a, _ = rough_substrate(seed=1, **kw)
    b, _ = rough_substrate(seed=1, **kw)
    c, _ = rough_substrate(seed=2, **kw)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: blade_mesh(thickness=-1e-3, height=1e-3, width=1e-3), r"blade_mesh:\ thickness=\-0\.001\ \[m\]\ must\ be\ >\ 0"),
        (lambda: blade_mesh(thickness=1e-3, height=math.nan, width=1e-3), r"blade_mesh:\ height=nan\ \[m\]\ must\ be\ finite\ and\ >\ 0"),
        (lambda: blade_mesh(thickness=1e-3, height=1e-3, width=1e-3, edge_angle=2.0), r"blade_mesh:\ edge_angle=2\.0\ \[rad\]\ must\ lie\ in\ \(0,\ pi/2\]"),
        (lambda: blade_mesh(thickness=1e-3, height=1e-3, width=1e-3, edge_angle=0.5), r"blade_mesh:\ edge_angle=0\.5\ \[rad\]\ gives\ a\ bevel\ rise\ 0\.001830487721712452\ m\ >=\ height\ 0\.001\ m;\ must\ be\ smaller"),
        (lambda: blade_mesh(thickness=1e-3, height=1e-3, width=1e-3, edge_radius=6e-4), r"blade_mesh:\ edge_radius=0\.0006\ \[m\]\ is\ too\ large\ for\ the\ blade\ profile"),
        (lambda: blade_mesh(thickness=1e-3, height=1e-3, width=1e-3, edge_radius=-1.0), r"blade_mesh:\ edge_radius=\-1\.0\ \[m\]\ must\ be\ >=\ 0"),
        (lambda: blade_mesh(thickness=1e-3, height=1e-3, width=1e-3, bevel="front"), r"blade_mesh:\ bevel='front'\ must\ be\ 'trailing'\ or\ 'leading'"),
        (lambda: blade_mesh(thickness=1e-3, height=1e-3, width=1e-3, edge_segments=0), r"blade_mesh:\ edge_segments=0\ \[count\]\ must\ be\ >=\ 1"),
        (lambda: roller_mesh(diameter=0.0, length=1e-3), r"roller_mesh:\ diameter=0\.0\ \[m\]\ must\ be\ >\ 0"),
        (lambda: roller_mesh(diameter=1e-3, length=1e-3, segments=2), r"roller_mesh:\ segments=2\ \[count\]\ must\ be\ >=\ 3"),
        (lambda: roller_mesh(diameter=1e-3, length=1e-3, segments=8.0), r"roller_mesh:\ segments=8\.0\ \[count\]\ must\ be\ an\ integer\ >=\ 3"),
        (lambda: plate_mesh(length=1e-3, width=-1.0, thickness=1e-4), r"plate_mesh:\ width=\-1\.0\ \[m\]\ must\ be\ >\ 0"),
        (lambda: feed_box_mesh(length=1e-3, width=1e-3, depth=1e-3, wall_thickness=0), r"feed_box_mesh:\ wall_thickness=0\.0\ \[m\]\ must\ be\ >\ 0"),
        (lambda: stepped_bed_mesh(plate_length=1e-3, width=1e-3, step_height=math.inf, heap_length=1e-3), r"stepped_bed_mesh:\ step_height=inf\ \[m\]\ must\ be\ finite\ and\ >\ 0"),
        (lambda: rough_substrate(length=1e-3, width=1e-3, sphere_diameter=-3e-5), r"rough_substrate:\ sphere_diameter=\-3e\-05\ \[m\]\ must\ be\ >\ 0"),
        (lambda: rough_substrate(length=1e-3, width=1e-5, sphere_diameter=3e-5), r"rough_substrate:\ width=1e\-05\ \[m\]\ must\ be\ >=\ sphere_diameter\ \(3e\-05\ m\)"),
        (lambda: rough_substrate(length=1e-3, width=1e-3, sphere_diameter=3e-5, pattern="hex"), r"rough_substrate:\ pattern='hex'\ must\ be\ 'regular'\ or\ 'random'"),
        (lambda: export_stl("not a mesh", "x.stl", units="mm"), r"export_stl:\ mesh='not\ a\ mesh'\ must\ be\ a\ trimesh\.Trimesh"),
    ],
)
def test_invalid_inputs(make, match):
    with pytest.raises(ValueError, match=match):
        make()
