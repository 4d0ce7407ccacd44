"""Numpy geometry of mesh walls for the start-state checks and the lost-particle guard.

Mesh contacts are two-sided (``geometry.WallMesh``), so a mesh has no powder side of its own. Here:

* a closed mesh (watertight once coincident vertices are merged, as an STL's are not): a centre inside
  the solid is *inside* (ray parity: the number of faces a ray from the centre crosses is odd);
* an open mesh (a plate): a centre that projects onto its nearest face (edges included), on the other
  side of that face than most of the particles that project onto their nearest faces, is *behind* it.

Closest points on triangles after Ericson, Real-Time Collision Detection (2005), 5.1.5; ray and segment
crossings after Moller and Trumbore, J. Graphics Tools 2 (1997) 21-28. Work is (points x faces) in chunks
of about 1e6 pairs; only points within the mesh's bounding box grown by ``pad`` are tested.
"""
import numpy as np

CHUNK = 1 << 20


def _closest(p, a, b, c):
    """Closest points on triangles (a, b, c) (T,3) to points p (K,3): q (K,T,3) and the region
    (K,T): 0 inside the face, 1 on an edge, 2 at a vertex."""
    K, T = len(p), len(a)
    P = p[:, None, :]
    A, B, C = (np.broadcast_to(v[None], (K, T, 3)) for v in (a, b, c))
    ab, ac = B - A, C - A
    dot = lambda u, v: np.einsum("ktj,ktj->kt", u, v)  # noqa: E731
    d1, d2 = dot(ab, P - A), dot(ac, P - A)
    d3, d4 = dot(ab, P - B), dot(ac, P - B)
    d5, d6 = dot(ab, P - C), dot(ac, P - C)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = 1.0 / (va + vb + vc)
        q = A + ab * (vb * den)[..., None] + ac * (vc * den)[..., None]
        kind = np.zeros((K, T), np.int8)
        # Ericson's early returns in reverse order: a later region overrides an earlier one
        cases = (((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), 1,
                  lambda: B + ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[..., None] * (C - B)),
                 ((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1, lambda: A + (d2 / (d2 - d6))[..., None] * ac),
                 ((d6 >= 0) & (d5 <= d6), 2, lambda: C),
                 ((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1, lambda: A + (d1 / (d1 - d3))[..., None] * ab),
                 ((d3 >= 0) & (d4 <= d3), 2, lambda: B),
                 ((d1 <= 0) & (d2 <= 0), 2, lambda: A))
        for cond, k, point in cases:
            if cond.any():
                q = np.where(cond[..., None], point(), q)
                kind = np.where(cond, k, kind)
    return q, kind


def _crossings(o, d, a, b, c, tmax):
    """Per segment o + s d (K,3), s in (0, tmax]: the number of faces crossed (K,) and the first face
    crossed (-1 for none)."""
    e1, e2 = (b - a)[None], (c - a)[None]
    pv = np.cross(d[:, None, :], e2)
    det = np.einsum("ktj,ktj->kt", np.broadcast_to(e1, pv.shape), pv)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = o[:, None, :] - a[None]
    u = np.einsum("ktj,ktj->kt", tv, pv) * inv
    qv = np.cross(tv, np.broadcast_to(e1, tv.shape))
    v = np.einsum("kj,ktj->kt", d, qv) * inv
    s = np.einsum("ktj,ktj->kt", np.broadcast_to(e2, qv.shape), qv) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (s > 0) & (s <= tmax)
    first = np.where(hit.any(1), np.argmax(hit, 1), -1)
    return hit.sum(1), first


def _tris(wall):
    v, f = wall.vertices, wall.faces
    return v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]


def is_closed(wall) -> bool:
    """Whether the mesh is watertight once coincident vertices are merged (cached on the wall)."""
    c = getattr(wall, "_guard_closed", None)
    if c is None:
        try:
            import trimesh
            from ..geometry.mesh import merge_vertices
            vm, fm = merge_vertices(wall.vertices, wall.faces)
            c = bool(trimesh.Trimesh(vm, fm, process=False).is_watertight)
        except ImportError:                 # pragma: no cover
            c = False
        wall._guard_closed = c
    return c


def _chunks(k, T):
    step = max(1, CHUNK // max(T, 1))
    return [slice(s, min(k, s + step)) for s in range(0, k, step)]


def mesh_gaps(wall, xb, pad, *, closest=False):
    """Distance [m] from points ``xb`` (body frame, (N,3)) to the mesh and whether each is inside (a
    closed mesh) or behind (an open one; module docstring): ``(dist, back)``. Points farther than
    ``pad`` [m] from the mesh's bounding box get ``inf`` and ``False``. With ``closest``, also the
    closest point on the mesh [m] (body frame; NaN where ``dist`` is inf) and the unit normal of the
    face it lies on (as the mesh orders the face's vertices): ``(dist, back, q, normal)``."""
    a, b, c = _tris(wall)
    lo, hi = wall.vertices.min(0) - pad, wall.vertices.max(0) + pad
    near = np.nonzero(np.all((xb >= lo) & (xb <= hi), 1))[0]
    dist = np.full(len(xb), np.inf)
    back = np.zeros(len(xb), bool)
    qout = np.full((len(xb), 3), np.nan)
    nout = np.full((len(xb), 3), np.nan)
    if not len(near):
        return (dist, back, qout, nout) if closest else (dist, back)
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    side = np.zeros(len(near))                   # +1 / -1: side of the nearest face (face region only)
    closed = is_closed(wall)
    T = len(a)
    for sl in _chunks(len(near), T):
        p = xb[near[sl]]
        q, _ = _closest(p, a, b, c)
        d2 = np.einsum("ktj,ktj->kt", p[:, None] - q, p[:, None] - q)
        k = np.argmin(d2, 1)
        rows = np.arange(len(p))
        dist[near[sl]] = np.sqrt(d2[rows, k])
        qout[near[sl]] = q[rows, k]
        nout[near[sl]] = nrm[k]
        if closed:
            # ray parity along a direction off every axis and diagonal
            ray = np.array([0.5377, 0.6215, 0.5697])
            cnt, _ = _crossings(p, np.broadcast_to(ray, p.shape), a, b, c, np.inf)
            back[near[sl]] = (cnt % 2) == 1
        else:
            # the side of the nearest face where the centre projects onto it (its edges included)
            s = np.einsum("kj,kj->k", p - q[rows, k], nrm[k])
            side[sl] = np.where(np.abs(s) >= (1 - 1e-9) * dist[near[sl]], np.sign(s), 0.0)
    if not closed:
        front = 1.0 if (side > 0).sum() >= (side < 0).sum() else -1.0
        back[near] = side == -front
    return (dist, back, qout, nout) if closest else (dist, back)


def segments_cross(wall, x0, x1):
    """Index of the first face of the mesh each segment x0 -> x1 (body frame, (K,3)) crosses, or -1."""
    a, b, c = _tris(wall)
    out = np.full(len(x0), -1)
    d = x1 - x0
    for sl in _chunks(len(x0), len(a)):
        _, first = _crossings(x0[sl], d[sl], a, b, c, 1.0)
        out[sl] = first
    return out
