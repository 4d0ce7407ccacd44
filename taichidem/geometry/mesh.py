"""Triangle-mesh walls (STL via trimesh) with sphere–triangle contact.

Contact: for every candidate triangle the closest point to the sphere centre is found and classified
(face, edge or vertex region, Ericson's Voronoi-region method). Contacts are two-sided: the normal points
from the closest point to the sphere centre (thin plates and open meshes work). Candidate triangles are
collected per particle at each neighbour rebuild from a uniform grid of triangle bins in the mesh's body
frame, so the cost scales with the nearby triangles, not the total.

One touch gives one contact, for any tessellation. Triangles smaller than the contact patch (radius
about sqrt(R delta)) each see the sphere: on a finely faceted curved surface several facets' planes are
penetrated with the closest point in each facet's face region, and on any mesh neighbouring triangles
report the shared edge or vertex. Of the contacts in reach of one particle with one mesh, a contact is
dropped when a deeper one (smaller centre distance; the lower slot on an exact tie) belongs to the same
touch:

* its normal lies within ``feature_angle`` (default 20 deg) of the deeper contact's and the two contact
  points lie within one sphere radius of each other (every point of one patch lies within the patch
  radius sqrt(2 R delta) << R of the others), or
* the deeper contact is a face contact whose plane holds this contact's point (to 1e-6 R; 1e-3 R in
  float32): an edge or vertex of the same flat surface, however far its normal is tilted (a sphere on a
  flat plate with an overlap or reach where the tilt of an edge contact exceeds the feature angle).

The test is against every deeper contact, kept or dropped, so a smooth faceted surface, whose
contacts chain by small normal steps towards the deepest facet, keeps one contact, along the deepest
facet's normal (Hertz of the sphere against that facet's plane: R* = R, as for the analytic walls); so
does a flat mesh (exactly one contact, as on a plane). A genuine edge or corner, whose faces' normals
differ by more than the feature angle (a sphere in a concave 90 deg corner or a V-groove, not opening
wider than 180 - feature_angle deg), keeps one contact per face. Kinks below the feature angle are
taken as a smooth surface (the CAD notion of a feature edge: an STL export's angular tolerance is
typically 5-15 deg); a convex sharp edge has one touch anyway (its edge contacts lie in the face's
plane, or share one point). This is the one-contact-per-patch rule of the literature (Kremmer & Favier
2001; Su et al. 2011; Hu et al. 2013). Work per pair of contacts in reach: two dot products, one norm
and one square root, none with a single contact in reach (the rule it replaced ran a closest-point
search per pair of an edge contact and a face contact). On 2,025 spheres on a plate of 6,158 (80,158)
triangles, one thread: 1.00-1.05 (12.2) ms a step against 1.13-1.51 (13.3) before, on a loaded VM.

Tangential history follows the touch across triangles: a kept contact without history takes over the
history of a contact that is no longer kept in this step (ended, or dropped because a neighbouring
facet became the deepest), the one whose normal is nearest within the feature angle; the history of
contacts that are not kept is cleared.

Candidate capacity grows by itself (like the particle neighbour store): the per-particle slots are
sized by ``slots=`` at first, and a rebuild that finds more triangles near one particle reallocates
them with at least twice as many (``WallMesh._grow``), restores the previous lists and their
contact history, and builds the candidates again, before any force of the step is computed; no
contact is dropped and the physics of the step is that of a mesh built large enough. A grown size
means new fields, so the kernels that read them are recompiled once (``_drop_compiled_kernels``).
"""
import math
import os
import time
import warnings
import weakref

import numpy as np
import taichi as ti

from .. import checks
from .walls import Wall

__all__ = ["WallMesh", "UNITS", "merge_vertices"]


def _round8(k: int) -> int:
    return -(-int(k) // 8) * 8


def _refers_to(key, owners) -> bool:
    if isinstance(key, weakref.ref):
        obj = key()
        return obj is not None and any(obj is o for o in owners)
    if isinstance(key, tuple):
        return any(_refers_to(k, owners) for k in key)
    return False


def _drop_compiled_kernels(*owners) -> int:
    """Forget the compiled instances of every Taichi kernel instantiated with one of ``owners`` (data-
    oriented objects) as a template argument, so that each is compiled again at its next launch and
    reads the fields the owners hold now. Taichi binds a kernel to the fields it read when it was
    compiled and keys its instances on the identity of the template arguments, so fields replaced on
    the same object would otherwise go unseen. Relies on Taichi 1.7's kernel cache
    (``Kernel.mapper.mapping``: argument key -> instance id; ``Kernel.compiled_kernels``: (func, instance id,
    autodiff mode) -> compiled kernel); kernels that do not read the replaced fields compile to the same
    code and come from Taichi's offline cache. Returns the number of instances dropped."""
    from taichi.lang import impl
    try:
        kernels = list(impl.get_runtime().kernels)
        dropped = 0
        for kern in kernels:
            for key, inst in list(kern.mapper.mapping.items()):
                if _refers_to(key, owners):
                    if kern.compiled_kernels.pop((kern.func, inst, kern.autodiff_mode), None) is not None:
                        dropped += 1
    except AttributeError as exc:  # pragma: no cover  (another Taichi version)
        raise RuntimeError(f"WallMesh: cannot make Taichi recompile the kernels after growing the candidate "
                           f"storage (Taichi's kernel cache differs from 1.7's: {exc}); build the WallMesh with a "
                           f"larger slots= value") from exc
    return dropped

def merge_vertices(vertices: np.ndarray, faces: np.ndarray, rel_tol: float = 1e-9):
    """Vertices closer than ``rel_tol`` times the mesh extent merged into one: (unique vertices [m],
    faces re-indexed). The mesh geometry is unchanged; only shared edges become shared."""
    v = np.asarray(vertices, float)
    scale = max(float(np.ptp(v, axis=0).max()), 1e-30)
    key = np.round(v / (rel_tol * scale)).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return v[first], inv.reshape(-1)[np.asarray(faces, np.int64)]


#: length units accepted by :meth:`WallMesh.from_stl` (factor to metres)
UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "cm": 1e-2, "in": 0.0254}


@ti.data_oriented
class WallMesh(Wall):
    """A wall made of triangles. ``vertices`` (V,3) [m] in the body frame, ``faces`` (F,3) int.

    ``slots``: the initial number of candidate triangles kept per particle. It is only a first size:
    when a neighbour rebuild finds more triangles within reach of one particle, the storage grows
    (at least doubling, so it happens a few times per run at most, each costing one recompilation of
    the kernels that read it) and the candidates are built again in the same step; nothing is
    dropped. ``slots`` then holds the current size, ``n_grown`` the number of growths and
    ``grow_seconds`` their host time [s] (recompilation not included: it happens at the next launch
    of each kernel). Degenerate triangles and empty meshes are errors; an inconsistent winding or a
    non-watertight mesh only warns (contacts are two-sided and do not need either).
    """
    kind = "mesh"
    n_features = 0

    def __init__(self, vertices, faces, *, slots: int = 16, feature_angle: float = 20.0, name: str = "mesh"):
        o = f"WallMesh {name!r}"
        v = checks.array(o, "vertices", vertices, "m", shape=(None, 3))
        f = np.asarray(faces)
        if len(v) == 0:
            checks.fail(o, "vertices", v, "m", "must hold at least one vertex (empty mesh)")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise ValueError(f"{o}: faces has shape {f.shape}; must have shape (F, 3) with F > 0 (empty mesh)")
        if not np.issubdtype(f.dtype, np.integer):
            checks.fail(o, "faces", f"<{f.dtype} array>", None, "must hold integer vertex indices", exc=TypeError)
        if f.min() < 0 or f.max() >= len(v):
            k = int(np.argmax((f < 0) | (f >= len(v))) // 3)
            checks.fail(o, f"faces[{k}]", f[k].tolist(), None, f"must be vertex indices in [0, {len(v) - 1}]")
        f = f.astype(np.int64)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        scale = max(float(np.ptp(v, axis=0).max()), 1e-30)
        bad = np.nonzero(area <= 1e-12 * scale ** 2)[0]
        if len(bad):
            raise ValueError(f"WallMesh {name!r}: triangle {int(bad[0])} is degenerate (area {area[bad[0]]:.3e} m^2)"
                             f"; {len(bad)} degenerate triangles in all")
        self.vertices, self.faces = v, f
        self.slots = checks.integer(o, "slots", slots, lo=1)
        self.feature_angle = checks.number(o, "feature_angle", feature_angle, "deg", lo=0.0, hi=90.0, lo_open=True,
                                           hi_open=True)
        self._cos_feature = math.cos(math.radians(self.feature_angle))
        self.n_grown = 0
        self.grow_seconds = 0.0
        self.name = name
        #: the length unit the mesh was read in (``from_stl``), None when given in metres
        self.units = None
        try:
            import trimesh
            # an STL stores each triangle with its own three vertices: merge coincident ones first, or
            # no mesh is ever closed (nor its winding compared across an edge)
            vm, fm = merge_vertices(v, f)
            tm = trimesh.Trimesh(vm, fm, process=False)
            if not tm.is_winding_consistent:
                warnings.warn(f"WallMesh {name!r}: inconsistent triangle winding (contacts are two-sided; "
                              f"exported normals may be wrong)")
            elif not tm.is_watertight:
                warnings.warn(f"WallMesh {name!r}: mesh is not watertight (fine for plates; a closed solid "
                              f"with holes can let spheres in)")
        except ImportError:  # pragma: no cover
            pass

    @classmethod
    def from_stl(cls, path, *, units: str, origin=(0.0, 0.0, 0.0), rotation=None, **kw) -> "WallMesh":
        """Load an STL file. ``units`` is required (STL carries none): one of ``UNITS``. The mesh is
        scaled to metres, rotated by ``rotation`` (3×3 matrix) and shifted by ``origin`` [m]."""
        import trimesh
        checks.choice("WallMesh.from_stl", "units", units, list(UNITS))
        if not os.path.isfile(path):
            raise FileNotFoundError(f"WallMesh.from_stl: no such file {path!r}")
        tm = trimesh.load(path, file_type="stl", force="mesh", process=False)
        if len(tm.faces) == 0:
            raise ValueError(f"WallMesh.from_stl: {path!r} holds no triangles (empty mesh)")
        v = np.asarray(tm.vertices, dtype=float) * UNITS[units]
        if rotation is not None:
            v = v @ np.asarray(rotation, dtype=float).T
        v = v + np.asarray(origin, dtype=float)
        kw.setdefault("name", os.path.splitext(os.path.basename(path))[0])
        mesh = cls(v, np.asarray(tm.faces), **kw)
        mesh.units = units
        return mesh

    @classmethod
    def from_trimesh(cls, mesh, **kw) -> "WallMesh":
        """From a ``trimesh.Trimesh`` whose vertices are in metres."""
        return cls(np.asarray(mesh.vertices), np.asarray(mesh.faces), **kw)

    def trimesh(self, extent=None):
        import trimesh
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def export_stl(self, path, *, units: str = "m"):
        """Write the mesh as binary STL in ``units``."""
        checks.choice("WallMesh.export_stl", "units", units, list(UNITS))
        tm = self.trimesh()
        tm.vertices = tm.vertices / UNITS[units]
        tm.export(path, file_type="stl")

    def describe(self) -> dict:
        return {"type": "WallMesh", "name": self.name, "n_triangles": int(len(self.faces)),
                "bounds": [self.vertices.min(0).tolist(), self.vertices.max(0).tolist()]}

    @property
    def bounding_radius(self) -> float:
        """Largest distance of a vertex from the body origin [m] (bounds the motion of any point)."""
        return float(np.linalg.norm(self.vertices, axis=1).max())

    # ------------------------------------------------------------------ engine side
    def _allocate(self, N: int, real, H: int, bin_size: float):
        F = len(self.faces)
        v = self.vertices
        tri = v[self.faces]                       # (F, 3, 3)
        self.F = F
        self.ta = ti.Vector.field(3, real, F)
        self.tb = ti.Vector.field(3, real, F)
        self.tc = ti.Vector.field(3, real, F)
        npr = np.float64 if real == ti.f64 else np.float32
        self.ta.from_numpy(tri[:, 0].astype(npr))
        self.tb.from_numpy(tri[:, 1].astype(npr))
        self.tc.from_numpy(tri[:, 2].astype(npr))
        lo = tri.min(axis=(0, 1)) - bin_size
        hi = tri.max(axis=(0, 1)) + bin_size
        nb = np.maximum(1, np.ceil((hi - lo) / bin_size).astype(int))
        while np.prod(nb) > 4_000_000:
            bin_size *= 1.5
            nb = np.maximum(1, np.ceil((hi - lo) / bin_size).astype(int))
        self.blo, self.bsize, self.nb = lo.tolist(), float(bin_size), nb.tolist()
        tlo = np.floor((tri.min(axis=1) - lo) / bin_size).astype(int)
        thi = np.floor((tri.max(axis=1) - lo) / bin_size).astype(int)
        cells, owners = [], []
        for k in range(F):
            rx = np.arange(tlo[k, 0], thi[k, 0] + 1)
            ry = np.arange(tlo[k, 1], thi[k, 1] + 1)
            rz = np.arange(tlo[k, 2], thi[k, 2] + 1)
            g = np.stack(np.meshgrid(rx, ry, rz, indexing="ij"), -1).reshape(-1, 3)
            cells.append((g[:, 0] * nb[1] + g[:, 1]) * nb[2] + g[:, 2])
            owners.append(np.full(len(g), k))
        cells = np.concatenate(cells)
        owners = np.concatenate(owners)
        order = np.argsort(cells, kind="stable")
        counts = np.bincount(cells, minlength=int(np.prod(nb)))
        start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self.bin_start = ti.field(ti.i32, len(start))
        self.bin_tri = ti.field(ti.i32, max(1, len(owners)))
        self.bin_start.from_numpy(start)
        self.bin_tri.from_numpy(owners[order].astype(np.int32) if len(owners) else np.zeros(1, np.int32))
        # first bin of each triangle: a particle's scan visits the bins of its query box in (i, j, k)
        # order, so a triangle's first visit is in bin max(tlo, query lo); later visits are skipped
        self.tlo = ti.Vector.field(3, ti.i32, F)
        self.tlo.from_numpy(tlo.astype(np.int32))
        #: after k_candidates: the largest candidate count of a particle (above ``slots``: did not fit)
        self.cmax = ti.field(ti.i32, ())
        self.N, self.H, self.real = N, H, real
        self._alloc_slots(self.slots)

    def _alloc_slots(self, K: int):
        """The per-particle candidate storage with K slots. A grown storage leaves the old fields
        allocated (less than the new ones in all, growth being geometric): Taichi frees fields only by
        destroying a whole field tree, which makes every kernel of the process recompile."""
        N, H, real = self.N, self.H, self.real
        self.cand = ti.field(ti.i32, (N, K))
        self.cnt = ti.field(ti.i32, N)
        self.hist = ti.Vector.field(H, real, (N, K))
        self.cand_old = ti.field(ti.i32, (N, K))
        self.hist_old = ti.Vector.field(H, real, (N, K))
        self.cnt_old = ti.field(ti.i32, N)
        self.qpt = ti.Vector.field(3, real, (N, K))
        self.qtype = ti.field(ti.i32, (N, K))
        self.slots = int(K)

    def _grow(self, engine, K_new: int, cand=None, cnt=None, hist=None):
        """Reallocate the candidate storage with ``K_new`` slots and put the given lists (default:
        the previous lists that the last k_candidates saved, cand_old/cnt_old/hist_old) in the current
        lists, so that the next k_candidates carries their history over as if nothing had happened.
        Makes every kernel compiled for the engine or this mesh recompile at its next launch."""
        t0 = time.perf_counter()
        if cand is None:
            cand, cnt, hist = self.cand_old.to_numpy(), self.cnt_old.to_numpy(), self.hist_old.to_numpy()
        cand, cnt, hist = np.asarray(cand), np.asarray(cnt), np.asarray(hist)
        K_new = int(K_new)
        if int(cnt.max(initial=0)) > K_new:
            raise ValueError(f"WallMesh {self.name!r}: {int(cnt.max())} candidates do not fit in {K_new} slots")
        k = min(cand.shape[1], K_new)
        c2 = np.zeros((self.N, K_new), np.int32)
        c2[:, :k] = cand[:, :k]
        h2 = np.zeros((self.N, K_new, self.H), hist.dtype)
        h2[:, :k] = hist[:, :k]
        self._alloc_slots(K_new)
        self.cand.from_numpy(c2)
        self.hist.from_numpy(h2)
        self.cnt.from_numpy(cnt.astype(np.int32))
        _drop_compiled_kernels(engine, self)
        self.n_grown += 1
        self.grow_seconds += time.perf_counter() - t0

    def build_candidates(self, engine, R, t, margin: float, initial: bool = False) -> None:
        """Candidate triangles of every particle (at a neighbour rebuild), growing the storage when a
        particle has more than ``slots`` of them (at least doubling: geometric growth, so a run
        recompiles a few times at most) and building again, so that no candidate is dropped.
        ``initial`` (the first build, before the step kernels are compiled, when growing is cheap):
        also grow to twice the largest count if that exceeds ``slots``, so that growing later, during
        the run, is rare."""
        args = (engine, np.asarray(R, np.float64), np.asarray(t, np.float64), float(margin))
        self.k_candidates(*args)
        need = int(self.cmax[None])
        if initial and 2 * need > self.slots:
            self._grow(engine, _round8(2 * need))
            self.k_candidates(*args)
            need = int(self.cmax[None])
        while need > self.slots:
            self._grow(engine, _round8(max(2 * self.slots, -(-5 * need // 4))))
            self.k_candidates(*args)
            need = int(self.cmax[None])

    def load_candidates(self, engine, cand, cnt, hist) -> None:
        """Restore candidate lists (a checkpoint's, of any slot count): grows to the saved size if it
        is larger than the current one."""
        cand, cnt, hist = np.asarray(cand), np.asarray(cnt), np.asarray(hist)
        if cand.shape[1] > self.slots:
            self._grow(engine, cand.shape[1], cand, cnt, hist)
            return
        c2 = np.zeros((self.N, self.slots), np.int32)
        c2[:, :cand.shape[1]] = cand
        h2 = np.zeros((self.N, self.slots, self.H), hist.dtype)
        h2[:, :cand.shape[1]] = hist
        self.cand.from_numpy(c2)
        self.cnt.from_numpy(cnt.astype(np.int32))
        self.hist.from_numpy(h2)

    @ti.func
    def closest(self, t, p):
        """Closest point on triangle t to p and its region: 0 face, 1 edge, 2 vertex (Ericson 5.1.5)."""
        a, b, c = self.ta[t], self.tb[t], self.tc[t]
        ab, ac, ap = b - a, c - a, p - a
        d1, d2 = ab.dot(ap), ac.dot(ap)
        q = a
        kind = 2
        done = 0
        if d1 <= 0 and d2 <= 0:
            q, kind, done = a, 2, 1
        bp = p - b
        d3, d4 = ab.dot(bp), ac.dot(bp)
        if done == 0 and d3 >= 0 and d4 <= d3:
            q, kind, done = b, 2, 1
        vc = d1 * d4 - d3 * d2
        if done == 0 and vc <= 0 and d1 >= 0 and d3 <= 0:
            q, kind, done = a + d1 / (d1 - d3) * ab, 1, 1
        cp = p - c
        d5, d6 = ab.dot(cp), ac.dot(cp)
        if done == 0 and d6 >= 0 and d5 <= d6:
            q, kind, done = c, 2, 1
        vb = d5 * d2 - d1 * d6
        if done == 0 and vb <= 0 and d2 >= 0 and d6 <= 0:
            q, kind, done = a + d2 / (d2 - d6) * ac, 1, 1
        va = d3 * d6 - d5 * d4
        if done == 0 and va <= 0 and (d4 - d3) >= 0 and (d5 - d6) >= 0:
            q, kind, done = b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b), 1, 1
        if done == 0:
            den = 1.0 / (va + vb + vc)
            q, kind = a + ab * (vb * den) + ac * (vc * den), 0
        return q, kind

    @ti.kernel
    def k_candidates(self, e: ti.template(), R: ti.types.matrix(3, 3, ti.f64), tw: ti.types.vector(3, ti.f64),
                     margin: ti.f64):
        """Rebuild the per-particle candidate triangles (after the engine permuted the particles).
        The previous lists are kept in cand_old/cnt_old/hist_old; ``cmax`` gets the largest count; a
        particle with more than ``slots`` candidates keeps the first ones (the host then grows the
        storage and builds again from the previous lists)."""
        self.cmax[None] = 0
        n = e.n_particles[None]
        K = ti.static(self.slots)
        ti.loop_config(serialize=e.serialize_all)
        for a in range(n):
            # keep the previous list and history of this particle to carry the history over
            co = self.cnt[a]
            self.cnt_old[a] = co
            for k in range(co):
                self.cand_old[a, k] = self.cand[a, k]
                self.hist_old[a, k] = self.hist[a, k]
            cnt = 0
            if e.fixed[a] == 0:
                xb = ti.cast(R.transpose() @ (ti.cast(e.x[a], ti.f64) - tw), self.real)
                reach = e.r[a] + margin
                lo = ti.cast(ti.floor((xb - ti.Vector(self.blo) - reach) / self.bsize), ti.i32)
                hi = ti.cast(ti.floor((xb - ti.Vector(self.blo) + reach) / self.bsize), ti.i32)
                for ax in ti.static(range(3)):
                    lo[ax] = ti.max(lo[ax], 0)
                    hi[ax] = ti.min(hi[ax], self.nb[ax] - 1)
                for i in range(lo[0], hi[0] + 1):
                    for j in range(lo[1], hi[1] + 1):
                        for k in range(lo[2], hi[2] + 1):
                            cid = (i * self.nb[1] + j) * self.nb[2] + k
                            for s in range(self.bin_start[cid], self.bin_start[cid + 1]):
                                t = self.bin_tri[s]
                                # counted in the first bin of the scan that lists it (no duplicates)
                                first = ti.max(self.tlo[t], lo)
                                if first[0] == i and first[1] == j and first[2] == k:
                                    q, kind = self.closest(t, xb)
                                    if (xb - q).norm() < reach:
                                        if cnt < K:
                                            self.cand[a, cnt] = t
                                            h = ti.Vector([0.0] * self.H)
                                            for m in range(co):
                                                if self.cand_old[a, m] == t:
                                                    h = self.hist_old[a, m]
                                            self.hist[a, cnt] = h
                                        cnt += 1
            ti.atomic_max(self.cmax[None], cnt)
            self.cnt[a] = ti.min(cnt, K)

    @ti.func
    def forces(self, e: ti.template(), a, pose_index, wi: ti.template()):
        """Force [N] and torque [N m] on particle a from this mesh at pose ``pose_index`` of the block (and the
        reaction on the wall)."""
        xa, va, ra = e.x[a], e.vp[a], e.r[a]
        wa = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(e.rotation):
            wa = e.wp[a]
        F = ti.Vector([0.0, 0.0, 0.0])
        T = ti.Vector([0.0, 0.0, 0.0])
        R = e.wR[pose_index, wi]
        tw = e.wt[pose_index, wi]
        xb = R.transpose() @ (xa - tw)
        cnt = self.cnt[a]
        reach = ra + e.reach
        # pass 1: closest points; qtype: the region (0 face, 1 edge, 2 vertex) in reach, -1 out of reach
        # (n_in of them, in the slots lo_in..hi_in: the passes below skip the rest)
        n_in, lo_in, hi_in = 0, cnt, -1
        for k in range(cnt):
            q, kind = self.closest(self.cand[a, k], xb)
            self.qpt[a, k] = q
            if (xb - q).norm() < reach:
                self.qtype[a, k] = kind
                n_in += 1
                lo_in = ti.min(lo_in, k)
                hi_in = k
            else:
                self.qtype[a, k] = -1
        # pass 2: one contact per touch (module docstring): a contact in reach is dropped (qtype -2 - kind)
        # when a deeper one (smaller distance; the lower slot on a tie) is the same touch: its normal
        # within the feature angle and its point within one radius, or (a face contact) its plane holds
        # this contact's point. Work per pair of contacts in reach: two dot products, one norm, one sqrt
        cosf = ti.static(self._cos_feature)
        tol = ti.static(1e-6 if self.real == ti.f64 else 1e-3) * ra
        for k in range(lo_in, hi_in + 1 if n_in > 1 else lo_in):
            if self.qtype[a, k] >= 0:
                q = self.qpt[a, k]
                dk = xb - q
                dk2 = dk.norm_sqr()
                drop = 0
                for m in range(lo_in, hi_in + 1):
                    tm = self.qtype[a, m]
                    if drop == 0 and m != k and tm != -1:
                        qm = self.qpt[a, m]
                        dm = xb - qm
                        dm2 = dm.norm_sqr()
                        if dm2 < dk2 or (dm2 == dk2 and m < k):
                            dq = q - qm
                            c = dk.dot(dm)
                            if c >= cosf * ti.sqrt(dk2 * dm2) and dq.norm_sqr() < ra * ra:
                                drop = 1
                            elif (tm == 0 or tm == -2) and ti.abs(dm.dot(dq)) <= tol * ti.sqrt(dm2):
                                drop = 1
                if drop == 1:
                    self.qtype[a, k] = -2 - self.qtype[a, k]
        # pass 3: a new contact (no history) takes over the history of a contact that is no longer kept
        # (ended or dropped in this step: the touch moved on to this triangle), the one of the nearest
        # normal within the feature angle (the same touch); then evaluate the kept contacts and clear the
        # history of the others
        if ti.static(e.has_history):
            for k in range(lo_in, hi_in + 1):
                if self.qtype[a, k] >= 0 and self.hist[a, k].norm_sqr() == 0:
                    dk = xb - self.qpt[a, k]
                    dkn = dk.norm()
                    best, bc = -1, cosf
                    for m in range(cnt):
                        if self.qtype[a, m] < 0 and self.hist[a, m].norm_sqr() > 0:
                            dm = xb - self.qpt[a, m]
                            c = dk.dot(dm)
                            if c >= bc * dkn * dm.norm():
                                best, bc = m, c / ti.max(dkn * dm.norm(), 1e-30)
                    if best >= 0:
                        self.hist[a, k] = self.hist[a, best]
                        self.hist[a, best] = ti.Vector([0.0] * self.H)
        for k in range(cnt):
            if self.qtype[a, k] >= 0:
                q = self.qpt[a, k]
                d = xb - q
                dist = d.norm()
                nb = d / dist if dist > 0 else ti.Vector([0.0, 0.0, 1.0])
                Fc, Tc, h = e._wall_contact(a, pose_index, wi, xa, va, ra, wa, 0.4 * e.m[a] * ra * ra, R @ nb, dist,
                                            self.hist[a, k])
                self.hist[a, k] = h
                F += Fc
                T += Tc
            else:
                if ti.static(e.has_history):
                    if self.hist[a, k].norm_sqr() > 0:
                        self.hist[a, k] = ti.Vector([0.0] * self.H)
        return F, T
