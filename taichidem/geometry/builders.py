"""Parametric recoater and bed geometry (pure numpy + trimesh, no Taichi).

All lengths are in metres. Every mesh builder returns a watertight
:class:`trimesh.Trimesh` with consistent winding and outward normals, in a
body frame with

* ``x`` = spreading direction (the recoater moves towards ``+x``),
* ``y`` = width (across the bed; usually the periodic axis),
* ``z`` = up.

Place a body-frame mesh in the world with a pose from
:mod:`taichidem.geometry.motion` (e.g. ``MotionStatic(translation=...)``).
STL files carry no units, so :func:`export_stl` requires them.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .. import checks
import trimesh

__all__ = [
    "blade_mesh",
    "roller_mesh",
    "plate_mesh",
    "feed_box_mesh",
    "stepped_bed_mesh",
    "rough_substrate",
    "export_stl",
    "STL_UNITS",
]

#: scale factors from metres to the units accepted by :func:`export_stl`
STL_UNITS = {"m": 1.0, "mm": 1e3, "um": 1e6}


# ----------------------------------------------------------------------------
# polygon helpers (profiles in the x-z plane)
# ----------------------------------------------------------------------------
def _signed_area(poly: np.ndarray) -> float:
    x, z = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z))


def _ear_clip(poly: np.ndarray) -> np.ndarray:
    """Triangulate a simple counter-clockwise polygon (M, 2) -> (M-2, 3) vertex indices."""
    idx = list(range(len(poly)))
    tris: list[tuple[int, int, int]] = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3:
        n = len(idx)
        clipped = False
        for k in range(n):
            i0, i1, i2 = idx[(k - 1) % n], idx[k], idx[(k + 1) % n]
            a, b, c = poly[i0], poly[i1], poly[i2]
            if cross(a, b, c) <= 0.0:  # reflex or degenerate corner
                continue
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = poly[j]
                if cross(a, b, p) >= 0.0 and cross(b, c, p) >= 0.0 and cross(c, a, p) >= 0.0:
                    inside = True
                    break
            if inside:
                continue
            tris.append((i0, i1, i2))
            idx.pop(k)
            clipped = True
            break
        guard += 1
        if not clipped or guard > 10 * len(poly):
            raise RuntimeError("builders: profile polygon could not be triangulated (self-intersecting?)")
    tris.append((idx[0], idx[1], idx[2]))
    return np.array(tris, dtype=np.int64)


def _extrude_xz(profile: np.ndarray, width: float) -> trimesh.Trimesh:
    """Prism of a simple (x, z) profile [m] extruded over y in [-width/2, width/2] [m]."""
    prof = np.asarray(profile, dtype=float)
    if _signed_area(prof) < 0.0:
        prof = prof[::-1]
    m = len(prof)
    tri2d = _ear_clip(prof)
    y0, y1 = -0.5 * width, 0.5 * width
    v0 = np.column_stack([prof[:, 0], np.full(m, y0), prof[:, 1]])
    v1 = np.column_stack([prof[:, 0], np.full(m, y1), prof[:, 1]])
    verts = np.vstack([v0, v1])
    # Counter-clockwise in (x, z) seen with y pointing away from the viewer:
    # the (x, z) basis is left-handed about +y ((x cross z) = -y), so a CCW
    # (x, z) triangle has its normal along -y. That is the outward normal of the
    # y0 cap; the y1 cap is reversed.
    cap0 = tri2d
    cap1 = tri2d[:, ::-1] + m
    i = np.arange(m)
    j = (i + 1) % m
    # side quad (i, j) on y0 and (i, j) on y1; outward for a CCW profile
    side_a = np.column_stack([i, i + m, j])
    side_b = np.column_stack([j, i + m, j + m])
    faces = np.vstack([cap0, cap1, side_a, side_b])
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
    return _finish(mesh, "builders")


def _finish(mesh: trimesh.Trimesh, owner: str) -> trimesh.Trimesh:
    """Check the mesh is closed with consistent winding; make normals outward."""
    if not mesh.is_watertight or not mesh.is_winding_consistent:
        raise RuntimeError(f"{owner}: internal error, generated mesh is not watertight")
    if mesh.volume <= 0.0:
        raise RuntimeError(f"{owner}: internal error, generated mesh has inward normals")
    return mesh


def _arc(center, radius, a0, a1, n):
    """n+1 points on an arc [m] from angle a0 to a1 [rad] (counter-clockwise in x-z if a1 > a0)."""
    a = np.linspace(a0, a1, n + 1)
    return np.column_stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)])


def _round_corners(poly: np.ndarray, corners: list[int], radius: float, segments: int, owner: str) -> np.ndarray:
    """Replace convex corners ``corners`` of a CCW polygon by tangent arcs of ``radius`` [m]."""
    m = len(poly)
    out = []
    cut = np.zeros(m)  # distance cut from each corner along its two edges
    for k in corners:
        p, a, b = poly[k], poly[(k - 1) % m], poly[(k + 1) % m]
        ua = (a - p) / np.linalg.norm(a - p)
        ub = (b - p) / np.linalg.norm(b - p)
        phi = math.acos(max(-1.0, min(1.0, float(np.dot(ua, ub)))))
        cut[k] = radius / math.tan(phi / 2.0)
    for k in range(m):
        e = np.linalg.norm(poly[(k + 1) % m] - poly[k])
        if cut[k] + cut[(k + 1) % m] > e * (1.0 + 1e-12):
            checks.fail(owner, "edge_radius", radius, "m", f"is too large for the blade profile: an edge of length "
                        f"{float(e):.6g} m would need {float(cut[k] + cut[(k + 1) % m]):.6g} m; must be smaller")
    for k in range(m):
        p = poly[k]
        if cut[k] == 0.0:
            out.append(p)
            continue
        a, b = poly[(k - 1) % m], poly[(k + 1) % m]
        ua = (a - p) / np.linalg.norm(a - p)
        ub = (b - p) / np.linalg.norm(b - p)
        ta, tb = p + cut[k] * ua, p + cut[k] * ub
        bis = (ua + ub) / np.linalg.norm(ua + ub)
        phi = math.acos(max(-1.0, min(1.0, float(np.dot(ua, ub)))))
        c = p + bis * (radius / math.sin(phi / 2.0))
        a0 = math.atan2(ta[1] - c[1], ta[0] - c[0])
        a1 = math.atan2(tb[1] - c[1], tb[0] - c[0])
        # CCW polygon: the arc from ta to tb turns counter-clockwise
        while a1 < a0:
            a1 += 2.0 * math.pi
        out.extend(_arc(c, radius, a0, a1, segments))
    pts = np.array(out)
    # drop coincident consecutive points (a tangent point that meets the next one)
    keep = np.linalg.norm(pts - np.roll(pts, -1, axis=0), axis=1) > 1e-12 * max(1.0, float(np.abs(pts).max()))
    return pts[keep]


# ----------------------------------------------------------------------------
# builders
# ----------------------------------------------------------------------------
def blade_mesh(*, thickness: float, height: float, width: float, edge_angle: float = math.pi / 2,
               bevel: str = "trailing", edge_radius: float = 0.0, edge_segments: int = 8) -> trimesh.Trimesh:
    """Recoater blade, a prism of its (x, z) profile over the width.

    Parameters
    ----------
    thickness : blade thickness along x [m].
    height : blade height along z [m].
    width : blade width along y [m].
    edge_angle : interior angle [rad] of the knife edge between the vertical face
        and the bottom face, in (0, pi/2]; pi/2 (default) is a square blade.
        Below pi/2 the bottom face rises away from the edge by
        ``thickness / tan(edge_angle)`` [m], which must be < ``height``.
    bevel : ``"trailing"`` (default): the edge is on the leading face (x = 0)
        and the relief rises towards -x; ``"leading"``: mirror image, the edge is
        on the trailing face (x = -thickness) and the leading face is bevelled.
    edge_radius : radius [m] of the rounded lower corners (0 = sharp). The
        rounded corners are the two lower corners of the profile (for a bevelled
        blade: the knife edge and the heel), each faceted with ``edge_segments``
        segments; the rounded profile is placed so that it still spans
        z in [0, height] (lowest point of the rounding at z = 0).
    edge_segments : facets per rounded corner (>= 1).

    Body frame: the blade occupies x in [-thickness, 0] (leading face, the face
    that pushes powder when moving towards +x, in the plane x = 0),
    y in [-width/2, width/2], and z in [0, height]; its lowest edge touches
    z = 0. For a square or trailing-bevel blade without rounding the body origin
    is on the lower leading edge, so the gap is the z of the origin above the bed.
    """
    owner = "blade_mesh"
    th = checks.number(owner, "thickness", thickness, "m", lo=0.0, lo_open=True)
    h = checks.number(owner, "height", height, "m", lo=0.0, lo_open=True)
    w = checks.number(owner, "width", width, "m", lo=0.0, lo_open=True)
    ang = checks.number(owner, "edge_angle", edge_angle, "rad")
    if not (0.0 < ang <= math.pi / 2 + 1e-12):
        checks.fail(owner, 'edge_angle', ang, 'rad', 'must lie in (0, pi/2]')
    if bevel not in ("trailing", "leading"):
        checks.fail(owner, 'bevel', bevel, None, "must be 'trailing' or 'leading'")
    r = checks.number(owner, "edge_radius", edge_radius, "m")
    if r < 0.0:
        checks.fail(owner, 'edge_radius', r, 'm', 'must be >= 0')
    nseg = checks.integer(owner, "edge_segments", edge_segments, lo=1)
    rise = 0.0 if abs(ang - math.pi / 2) <= 1e-12 else th / math.tan(ang)
    if rise >= h:
        checks.fail(owner, "edge_angle", ang, "rad", f"gives a bevel rise {rise!r} m >= height {h!r} m; must be smaller")
    # CCW in (x, z): edge, top front, top back, heel
    prof = np.array([[0.0, 0.0], [0.0, h], [-th, h], [-th, rise]])
    if r > 0.0:
        # rounding lifts the lowest point by `lift`; rebuild with the top raised
        # by the same amount, then shift down, so z spans exactly [0, height]
        lift = float(_round_corners(prof, [0, 3], r, nseg, owner)[:, 1].min())
        prof = np.array([[0.0, 0.0], [0.0, h + lift], [-th, h + lift], [-th, rise]])
        prof = _round_corners(prof, [0, 3], r, nseg, owner)
        prof[:, 1] -= lift
    if bevel == "leading":
        prof = np.column_stack([-th - prof[:, 0], prof[:, 1]])
    return _extrude_xz(prof, w)


def roller_mesh(*, diameter: float, length: float, segments: int = 64) -> trimesh.Trimesh:
    """Faceted roller for STL export and the viewer (the engine uses an exact analytic cylinder).

    Parameters
    ----------
    diameter : roller diameter [m] (the polygon is inscribed: vertices on the circle).
    length : roller length along y [m].
    segments : number of facets around the axis (>= 3).

    Body frame: axis along y, centre at the origin; y in [-length/2, length/2].
    Volume ``segments/2 * R^2 * sin(2 pi / segments) * length`` [m^3] (R = diameter/2);
    the faceted surface lies up to ``R (1 - cos(pi / segments))`` [m] inside the circle.
    """
    owner = "roller_mesh"
    d = checks.number(owner, "diameter", diameter, "m", lo=0.0, lo_open=True)
    ln = checks.number(owner, "length", length, "m", lo=0.0, lo_open=True)
    n = checks.integer(owner, "segments", segments, lo=3)
    a = 2.0 * math.pi * np.arange(n) / n
    prof = 0.5 * d * np.column_stack([np.cos(a), np.sin(a)])
    return _extrude_xz(prof, ln)


def plate_mesh(*, length: float, width: float, thickness: float) -> trimesh.Trimesh:
    """Flat build plate (a box).

    Parameters
    ----------
    length : along x [m]; width : along y [m]; thickness : along z [m].

    Body frame: x in [0, length], y in [-width/2, width/2], z in [-thickness, 0];
    the top face (the surface powder is spread on) is z = 0.
    """
    owner = "plate_mesh"
    ln = checks.number(owner, "length", length, "m", lo=0.0, lo_open=True)
    w = checks.number(owner, "width", width, "m", lo=0.0, lo_open=True)
    th = checks.number(owner, "thickness", thickness, "m", lo=0.0, lo_open=True)
    prof = np.array([[0.0, -th], [ln, -th], [ln, 0.0], [0.0, 0.0]])
    return _extrude_xz(prof, w)


def feed_box_mesh(*, length: float, width: float, depth: float, wall_thickness: float,
                  floor_thickness: float | None = None) -> trimesh.Trimesh:
    """Open-topped box (feed or build chamber) as one closed solid.

    Parameters
    ----------
    length, width, depth : inner cavity size along x, y, z [m].
    wall_thickness : thickness of the four side walls [m].
    floor_thickness : thickness of the floor [m] (default ``wall_thickness``).

    Body frame: the cavity is x in [-length/2, length/2], y in [-width/2, width/2],
    z in [-depth, 0]; the rim (top of the walls) is the plane z = 0; the outside
    spans x in [-length/2 - wall_thickness, length/2 + wall_thickness] (same in y)
    and z in [-depth - floor_thickness, 0]. Surfaces: the cavity floor
    (z = -depth, normal +z), the four inner wall faces (normals towards the
    cavity), the rim ring (z = 0, normal +z), the outer faces and the bottom.
    Volume ``(L+2w)(W+2w)(D+f) - L W D`` [m^3].
    """
    owner = "feed_box_mesh"
    ln = checks.number(owner, "length", length, "m", lo=0.0, lo_open=True)
    w = checks.number(owner, "width", width, "m", lo=0.0, lo_open=True)
    d = checks.number(owner, "depth", depth, "m", lo=0.0, lo_open=True)
    wt = checks.number(owner, "wall_thickness", wall_thickness, "m", lo=0.0, lo_open=True)
    ft = wt if floor_thickness is None else checks.number(owner, "floor_thickness", floor_thickness, "m",
                                                            lo=0.0, lo_open=True)
    xi, yi = ln / 2, w / 2
    xo, yo = xi + wt, yi + wt
    zb = -d - ft
    # rectangles listed counter-clockwise seen from +z
    def rect(x, y, z):
        return [[-x, -y, z], [x, -y, z], [x, y, z], [-x, y, z]]

    verts = np.array(rect(xo, yo, zb) + rect(xo, yo, 0.0) + rect(xi, yi, 0.0) + rect(xi, yi, -d), dtype=float)
    ob, ot, it, ib = 0, 4, 8, 12
    faces = []
    faces += [[ob + 0, ob + 2, ob + 1], [ob + 0, ob + 3, ob + 2]]  # outer bottom, normal -z
    for k in range(4):
        j = (k + 1) % 4
        faces += [[ob + k, ob + j, ot + j], [ob + k, ot + j, ot + k]]  # outer walls
        faces += [[ot + k, ot + j, it + j], [ot + k, it + j, it + k]]  # rim ring, normal +z
        faces += [[it + k, it + j, ib + j], [it + k, ib + j, ib + k]]  # inner walls, towards cavity
    faces += [[ib + 0, ib + 1, ib + 2], [ib + 0, ib + 2, ib + 3]]  # cavity floor, normal +z
    mesh = trimesh.Trimesh(vertices=verts, faces=np.array(faces), process=False)
    return _finish(mesh, owner)


def stepped_bed_mesh(*, plate_length: float, width: float, step_height: float, heap_length: float,
                     base_thickness: float | None = None) -> trimesh.Trimesh:
    """Stepped bed for blade spreading (Amrapurkar, EDEM thesis; the GranOO IN718 paper): a raised heap
    region and a lower plate.

    Parameters
    ----------
    plate_length : length of the lower plate along x [m] (the spread layer).
    width : along y [m].
    step_height : height of the heap region above the plate [m]; a blade whose
        lower edge slides on the heap level leaves a gap ``step_height`` above the plate.
    heap_length : length of the raised heap region along x [m], where the powder
        heap is deposited in front of the blade.
    base_thickness : thickness below the plate [m] (default ``step_height``).

    Body frame and surfaces (an L-shaped profile in x-z extruded over
    y in [-width/2, width/2]):

    * heap surface: z = step_height for x in [-heap_length, 0] (normal +z);
    * step riser: x = 0 for z in [0, step_height] (normal +x, facing the plate);
    * plate surface: z = 0 for x in [0, plate_length] (normal +z);
    * end faces x = -heap_length and x = plate_length, side faces y = +-width/2
      (usually inside a periodic boundary) and the bottom z = -base_thickness.
    """
    owner = "stepped_bed_mesh"
    pl = checks.number(owner, "plate_length", plate_length, "m", lo=0.0, lo_open=True)
    w = checks.number(owner, "width", width, "m", lo=0.0, lo_open=True)
    sh = checks.number(owner, "step_height", step_height, "m", lo=0.0, lo_open=True)
    hl = checks.number(owner, "heap_length", heap_length, "m", lo=0.0, lo_open=True)
    bt = sh if base_thickness is None else checks.number(owner, "base_thickness", base_thickness, "m",
                                                            lo=0.0, lo_open=True)
    prof = np.array([[-hl, -bt], [pl, -bt], [pl, 0.0], [0.0, 0.0], [0.0, sh], [-hl, sh]])
    return _extrude_xz(prof, w)


def rough_substrate(*, length: float, width: float, sphere_diameter: float, pattern: str = "regular",
                    seed: int | None = None, z: float = 0.0, periodic_y: bool = True,
                    grid_step: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fixed spheres making a rough plate (the GranOO IN718 paper: 7, 30 or 50 um spheres).

    Parameters
    ----------
    length : plate length along x [m]; sphere centres lie in [r, length - r].
    width : plate width along y [m]; the plate spans y in [-width/2, width/2).
    sphere_diameter : diameter of the (monodisperse) spheres [m].
    pattern : ``"regular"``: a hexagonal (triangular) lattice with nearest-neighbour
        spacing >= diameter, stretched to fit the plate (rows stretched in y so
        that an even row count tiles a periodic width); ``"random"``: random
        sequential addition (the core of :mod:`taichidem.insertion`) until saturation (about 55 % of the area covered by
        the sphere footprints), then a deterministic gap-filling pass on a grid of
        step ``grid_step``.
    seed : random seed for ``"random"`` (numpy Generator).
    z : height of the plane the spheres rest on [m]; centres are at ``z + r``.
    periodic_y : if True, non-overlap and coverage hold across y = +-width/2
        (periodic images); otherwise centres stay in [-width/2 + r, width/2 - r].
    grid_step : gap-filling grid step [m] for ``"random"`` (default diameter / 8).
        After it no point of the allowed centre region farther than
        ``grid_step / sqrt(2)`` from a grid node can host another sphere.

    Returns ``(positions (N, 3) [m], radii (N,) [m])``. Spheres do not overlap
    (centre distances >= diameter, periodic in y if requested).
    """
    owner = "rough_substrate"
    ln = checks.number(owner, "length", length, "m", lo=0.0, lo_open=True)
    w = checks.number(owner, "width", width, "m", lo=0.0, lo_open=True)
    d = checks.number(owner, "sphere_diameter", sphere_diameter, "m", lo=0.0, lo_open=True)
    z0 = checks.number(owner, "z", z, "m")
    r = 0.5 * d
    if ln < d:
        checks.fail(owner, 'length', ln, 'm', f"must be >= sphere_diameter ({d!r} m)")
    if w < d:
        checks.fail(owner, 'width', w, 'm', f"must be >= sphere_diameter ({d!r} m)")
    if pattern == "regular":
        xy = _hex_lattice(ln, w, d, periodic_y)
    elif pattern == "random":
        gs = d / 8.0 if grid_step is None else checks.number(owner, "grid_step", grid_step, "m", lo=0.0, lo_open=True)
        xy = _random_discs(ln, w, d, periodic_y, np.random.default_rng(seed), gs)
    else:
        checks.fail(owner, 'pattern', pattern, None, "must be 'regular' or 'random'")
    pos = np.column_stack([xy, np.full(len(xy), z0 + r)])
    return pos, np.full(len(xy), r)


def _hex_lattice(ln: float, w: float, d: float, periodic: bool) -> np.ndarray:
    dy_min = d * math.sqrt(3.0) / 2.0
    nx = int(math.floor(ln / d + 1e-9))
    sx = ln / nx
    if periodic:
        ny = int(math.floor(w / dy_min + 1e-9))
        if ny >= 2 and ny % 2 == 1:
            ny -= 1
        ny = max(ny, 1)
        sy = w / ny
        ys = -w / 2 + (np.arange(ny) + 0.5) * sy
    else:
        ny = int(math.floor((w - d) / dy_min + 1e-9)) + 1
        ys = np.array([0.0]) if ny == 1 else -w / 2 + d / 2 + np.arange(ny) * ((w - d) / (ny - 1))
    pts = []
    for j, y in enumerate(ys):
        if j % 2 == 0:
            xs = (np.arange(nx) + 0.5) * sx
        else:
            xs = (np.arange(nx - 1) + 1.0) * sx
        pts.append(np.column_stack([xs, np.full(len(xs), y)]))
    return np.vstack(pts) if pts else np.zeros((0, 2))


class _CellTable:
    """Accepted disc centres binned in square cells of side >= diameter (periodic in y if asked).

    ``free_mask`` tests many candidates at once (numpy); ``free``/``add`` are the
    exact sequential versions used to resolve candidates that conflict with
    each other inside one batch.
    """

    def __init__(self, ln, w, d, periodic):
        self.d, self.w, self.periodic = d, w, periodic
        self.nx = max(1, int(ln // d))
        self.ny = max(1, int(w // d))
        if periodic and self.ny < 3:
            # with fewer than 3 cells the 3x3 stencil would visit a cell twice;
            # one cell spanning the width is exact (all pairs are checked)
            self.ny = 1
        self.cx, self.cy = ln / self.nx, w / self.ny
        self.pts = np.zeros((0, 2))
        self._rebuild()

    def _cells(self, xy):
        i = np.clip((xy[:, 0] / self.cx).astype(np.int64), 0, self.nx - 1)
        j = np.clip(((xy[:, 1] + self.w / 2) / self.cy).astype(np.int64), 0, self.ny - 1)
        return i, j

    def _rebuild(self):
        n_cells = self.nx * self.ny
        i, j = self._cells(self.pts)
        cid = i * self.ny + j
        counts = np.bincount(cid, minlength=n_cells)
        occ = max(1, int(counts.max()) if len(cid) else 1)
        table = np.full((n_cells + 1, occ), -1, dtype=np.int64)  # last row: empty (outside)
        order = np.argsort(cid, kind="stable")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        slot = np.arange(len(cid)) - starts[cid[order]]
        table[cid[order], slot] = order
        self.table = table

    def _neigh_cells(self, i, j, di, dj):
        ii = i + di
        jj = j + dj
        if self.periodic:
            jj = jj % self.ny
            ok = (ii >= 0) & (ii < self.nx)
        else:
            ok = (ii >= 0) & (ii < self.nx) & (jj >= 0) & (jj < self.ny)
        cid = np.where(ok, ii * self.ny + jj, self.nx * self.ny)
        return cid

    def _hits(self, cand, earlier_only=False):
        """True where a candidate (M, 2) [m] overlaps a stored disc (with a lower index if ``earlier_only``)."""
        hit_any = np.zeros(len(cand), dtype=bool)
        if len(self.pts) == 0 or len(cand) == 0:
            return hit_any
        i, j = self._cells(cand)
        d2 = self.d * self.d * (1.0 - 1e-12)
        own = np.arange(len(cand))[:, None]
        offs = [(a, b) for a in (-1, 0, 1) for b in ((0,) if self.ny == 1 else (-1, 0, 1))]
        for di, dj in offs:
            ids = self.table[self._neigh_cells(i, j, di, dj)]  # (M, occ)
            valid = ids >= 0
            if earlier_only:
                valid &= ids < own
            p = self.pts[np.where(valid, ids, 0)]
            dx = cand[:, None, 0] - p[..., 0]
            dy = cand[:, None, 1] - p[..., 1]
            if self.periodic:
                dy = dy - self.w * np.round(dy / self.w)
            hit_any |= (valid & (dx * dx + dy * dy < d2)).any(axis=1)
        return hit_any

    def free_mask(self, cand):
        """True where a candidate centre (M, 2) [m] overlaps no accepted disc."""
        return ~self._hits(cand)

    def add_batch(self, cand):
        """Add the candidates (M, 2) [m] that fit; returns how many were added.

        A candidate is accepted if it overlaps no accepted disc and no earlier
        candidate of the batch (conservative: the result never overlaps).
        """
        cand = cand[self.free_mask(cand)]
        if len(cand) == 0:
            return 0
        own = _CellTable.__new__(_CellTable)
        own.d, own.w, own.periodic = self.d, self.w, self.periodic
        own.nx, own.ny, own.cx, own.cy = self.nx, self.ny, self.cx, self.cy
        own.pts = cand
        own._rebuild()
        kept = cand[~own._hits(cand, earlier_only=True)]
        self.pts = np.vstack([self.pts, kept])
        self._rebuild()
        return len(kept)


def _random_discs(ln, w, d, periodic, rng, grid_step) -> np.ndarray:
    from ..insertion.rsa import _rsa as rsa_core
    r = d / 2
    ylo, yhi = (-w / 2, w / 2) if periodic else (-w / 2 + r, w / 2 - r)
    table = _CellTable(ln, w, d, periodic)
    # random sequential addition of the discs with the insertion's core (taichidem.insertion.rsa): spheres
    # in a slab one diameter thick (centres on its mid-plane, a hair of 1e-9 d of play in z so that the
    # walled z range of the centres is not empty in round-off), as many as a hexagonal packing of the plate
    # holds, each given up after 64 rejected candidates (a partial fill: RSA saturates near 55 % covered)
    n_hex = int(ln * w / (0.5 * math.sqrt(3.0) * d * d)) + int(2 * (ln + w) / d) + 4
    lo = np.array([0.0, -w / 2, 0.0])
    hi = np.array([ln, w / 2, d * (1 + 1e-9)])
    pos, placed = rsa_core(lo, hi, np.full(n_hex, r), np.array([False, bool(periodic), False]), 0.0, rng, 64,
                           np.zeros((0, 3)), np.zeros(0), True)
    table.pts = pos[placed][:, :2]
    table._rebuild()
    # gap filling on a grid of nodes covering the allowed centre region (edges included)
    nxg = max(2, int(math.ceil((ln - d) / grid_step)) + 1)
    gx = np.linspace(r, ln - r, nxg) if ln > d else np.array([r])
    if periodic:
        nyg = max(1, int(math.ceil(w / grid_step)))
        gy = -w / 2 + np.arange(nyg) * (w / nyg)
    else:
        nyg = max(2, int(math.ceil((yhi - ylo) / grid_step)) + 1)
        gy = np.linspace(ylo, yhi, nyg) if yhi > ylo else np.array([0.0])
    nodes = np.column_stack([np.repeat(gx, len(gy)), np.tile(gy, len(gx))])
    nodes = nodes[rng.permutation(len(nodes))]
    while len(nodes):
        nodes = nodes[table.free_mask(nodes)]
        if len(nodes) == 0:
            break
        table.add_batch(nodes)
    return table.pts.copy()


def export_stl(mesh: trimesh.Trimesh, path, *, units: str) -> str:
    """Write ``mesh`` (vertices in metres) as a binary STL in ``units`` ("m", "mm" or "um").

    STL has no unit field, so ``units`` is required; vertices are multiplied by
    1, 1e3 or 1e6. The mesh passed in is not modified. Note that STL stores
    float32 coordinates (about 7 significant digits). Returns the path written.
    """
    owner = "export_stl"
    if not isinstance(mesh, trimesh.Trimesh):
        checks.fail(owner, 'mesh', mesh, None, 'must be a trimesh.Trimesh')
    if units not in STL_UNITS:
        checks.fail(owner, 'units', units, None, f"must be one of {sorted(STL_UNITS)}")
    out = mesh.copy()
    out.apply_scale(STL_UNITS[units])
    path = os.fspath(path)
    data = trimesh.exchange.stl.export_stl(out)
    with open(path, "wb") as fh:
        fh.write(data)
    return path
