"""Overlap-free insertion of spherical particles, in pure numpy.

Positions and radii are in metres [m], velocities in m/s, volume fractions dimensionless (solid
volume / region volume). Every function returns particles that do not overlap each other nor the
particles passed in ``avoid_positions``/``avoid_radii``: for every pair the centre distance is at
least ``r_i + r_j + min_gap`` (minimum image along periodic axes). Along a non-periodic axis a
particle lies entirely inside the region (``lo + r ≤ x ≤ hi - r``; ``min_gap`` does not apply to
the region's faces); along a periodic axis its centre lies in ``[lo, hi)``.

* :func:`fill_box` — random sequential addition (RSA), largest particles first, batched and
  vectorised over a cell grid, with coverage voxels that steer candidates away from excluded
  space late in the fill (1e5 particles at φ = 0.30 in about 8 s on one core, see
  ``benchmarks/bench_insertion.py``). RSA of spheres saturates near a volume fraction of 0.38
  (monodisperse; with the default ``max_attempts`` it stops at ≈ 0.36, ≈ 0.38 for seed 001's
  capped normal and ≈ 0.40 for seed 003's wide PSD; less in small walled boxes): above that it
  raises :class:`InsertionJammedError` with the fraction reached. For denser beds pour the particles (:class:`PourSource`) and let them settle under
  gravity, or start from :func:`lattice_fill`.
* :func:`lattice_fill` — jittered face-centred-cubic lattice, deterministic fractions up to
  ~0.6 for monodisperse powders (limited by the largest particle for wide PSDs).
* :class:`PourSource` / :func:`rain_source` — a region above the bed that generates batches of
  particles (positions, radii, downward velocities) for the engine to insert during a run.
* :func:`heap_box` — a box of powder ahead of a blade or roller.

Everything is deterministic for a given seed.
"""
from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass

import numpy as np

from .. import checks
from ..psd import Discrete, Monodisperse, ParticleSizeDistribution, as_generator

__all__ = [
    "fill_box",
    "lattice_fill",
    "heap_box",
    "PourSource",
    "Pour",
    "PourBatch",
    "rain_source",
    "InsertionJammedError",
    "InsertionTooDenseError",
    "MAX_VOLUME_FRACTION",
    "rsa_fraction_bound",
]

#: Upper bound accepted for any requested volume fraction (just below FCC, π/(3√2) ≈ 0.7405).
MAX_VOLUME_FRACTION = 0.74

_SUGGEST = ("Random sequential addition of spheres saturates near 0.30-0.38; for a denser bed "
            "pour the particles (PourSource / rain_source) and let them settle under gravity, "
            "or start from lattice_fill (jittered FCC, up to ~0.6 for narrow PSDs).")


class InsertionJammedError(RuntimeError):
    """Random sequential addition could not place every particle.

    Attributes: ``requested`` (volume fraction or count asked for), ``reached_fraction``
    (solid fraction placed before jamming, dimensionless), ``placed`` and ``total`` (counts).
    """

    def __init__(self, message, *, requested, reached_fraction, placed, total):
        super().__init__(message)
        self.requested = requested
        self.reached_fraction = reached_fraction
        self.placed = placed
        self.total = total


class InsertionTooDenseError(InsertionJammedError, ValueError):
    """The requested solid fraction is above :func:`rsa_fraction_bound`: refused before any
    particle is placed (``placed`` 0, ``reached_fraction`` 0). Also a ``ValueError``."""


#: Saturation fraction used by :func:`rsa_fraction_bound` for one size scale (dimensionless):
#: random sequential addition of equal spheres jams at 0.3841 (Zhang & Torquato 2013), and
#: ``fill_box`` with its default ``max_attempts`` stops at 0.36-0.40 for equal spheres and normal
#: PSDs capped at 60-120 µm and 7-70 µm (size ratios up to 10, ``benchmarks/bench_insertion.py``);
#: 0.45 leaves a margin over both.
RSA_SATURATION_BOUND = 0.45
#: Size ratio (dimensionless) per extra scale in :func:`rsa_fraction_bound`: a sphere smaller than
#: 0.155 D (1/6.46) passes the window between three touching spheres of diameter D, so spheres 7
#: times smaller can fill the voids left by the larger ones.
RSA_SCALE_RATIO = 7.0


def rsa_fraction_bound(d_min: float, d_max: float) -> float:
    """Largest solid fraction (dimensionless) :func:`fill_box` attempts for diameters in
    [``d_min``, ``d_max``] [m]: ``min(0.74, 1 - (1 - 0.45)^(1 + floor(log_7(d_max / d_min))))``.

    One size scale saturates below 0.45 (RSA of equal spheres jams at 0.384, Zhang & Torquato
    2013); each factor of 7 in size lets the smaller spheres fill the voids between the larger ones
    (they pass the 0.155 D window between three touching spheres), at most with the same
    saturation inside those voids; FCC (0.7405) caps everything. A request above the bound cannot
    succeed, and refusing it at once replaces seconds to minutes of failed attempts."""
    ratio = max(float(d_max) / float(d_min), 1.0)
    scales = 1 + int(math.floor(math.log(ratio) / math.log(RSA_SCALE_RATIO) + 1e-12))
    return min(MAX_VOLUME_FRACTION, 1.0 - (1.0 - RSA_SATURATION_BOUND) ** scales)


# ----------------------------------------------------------------------------------------------
# argument checking
# ----------------------------------------------------------------------------------------------
def _box(owner, lo, hi, domain=None, names=("lo", "hi")):
    """``(lo, hi)`` [m] as float arrays with ``hi > lo`` on every axis, inside ``domain`` if given."""
    lo = checks.vector(owner, names[0], lo, "m")
    hi = checks.vector(owner, names[1], hi, "m")
    for a in range(3):
        if not hi[a] > lo[a]:
            checks.fail(owner, f"{names[1]}[{a}]", float(hi[a]), "m",
                        f"must be > {names[0]}[{a}] = {float(lo[a])!r} m")
    if domain is not None:
        try:
            dlo, dhi = domain
        except (TypeError, ValueError):
            checks.fail(owner, "domain", domain, "m", "must be a pair (lo, hi)")
        dlo = checks.vector(owner, "domain lo", dlo, "m")
        dhi = checks.vector(owner, "domain hi", dhi, "m")
        tol = 1e-12 * float(np.max(dhi - dlo))
        for a in range(3):
            if lo[a] < dlo[a] - tol or hi[a] > dhi[a] + tol:
                checks.fail(owner, f"region [{names[0]}[{a}], {names[1]}[{a}]]",
                            (float(lo[a]), float(hi[a])), "m",
                            f"must lie inside the domain [{float(dlo[a])!r}, {float(dhi[a])!r}] m")
    return lo, hi


def _volume_fraction(owner, value) -> float:
    return checks.number(owner, "volume_fraction", value, "-", lo=0.0, hi=MAX_VOLUME_FRACTION,
                         lo_open=True, hi_open=True)


def _avoid(owner, positions, radii):
    if positions is None and radii is None:
        return np.zeros((0, 3)), np.zeros(0)
    if positions is None or radii is None:
        missing, given = ("avoid_radii", "avoid_positions") if radii is None else ("avoid_positions", "avoid_radii")
        checks.fail(owner, missing, None, "m", f"is required with {given} (shapes (M, 3) and (M,))")
    p = checks.array(owner, "avoid_positions", positions, "m", shape=(None, 3))
    r = checks.array(owner, "avoid_radii", np.asarray(radii, dtype=float).reshape(-1), "m", shape=(p.shape[0],),
                     why="one per avoid position")
    if np.any(r < 0):
        k = int(np.argmax(r < 0))
        checks.fail(owner, f"avoid_radii[{k}]", float(r[k]), "m", "must be >= 0")
    return p, r


def _diameters_spec(owner, spec):
    """Return ('psd', psd) or ('list', diameters array)."""
    if isinstance(spec, ParticleSizeDistribution) or hasattr(spec, "sample") and \
            hasattr(spec, "mean_volume"):
        return "psd", spec
    if np.ndim(spec) == 0:
        try:
            return "psd", Monodisperse(float(spec))
        except (TypeError, ValueError):
            checks.fail(owner, "diameters_or_psd", spec, "m",
                        "must be a positive diameter, an array of diameters or a PSD")
    d = np.asarray(spec, dtype=float).reshape(-1)
    if d.size == 0:
        checks.fail(owner, "diameters_or_psd", "[]", "m", "the diameter list is empty")
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        bad = d[~(np.isfinite(d) & (d > 0))][0]
        checks.fail(owner, "diameters_or_psd", float(bad), "m", "every diameter must be > 0")
    return "list", d


def _draw_diameters(owner, spec, volume_fraction, count, region_volume, gen):
    """Diameters [m] to place: a given list, ``count`` draws, or draws whose total volume is
    the nearest to ``volume_fraction · region_volume`` (within one particle's volume)."""
    kind, obj = _diameters_spec(owner, spec)
    if kind == "list":
        if volume_fraction is None and count is None:
            return obj.copy()
        # a list with a volume fraction or a count: the list is a sample of the powder, drawn from
        # with replacement (each entry one particle's worth of number fraction)
        vals, counts = np.unique(obj, return_counts=True)
        obj = Discrete(tuple(vals), tuple(counts / counts.sum()), basis="number")
    if (volume_fraction is None) == (count is None):
        checks.fail(owner, "volume_fraction, count", (volume_fraction, count), None,
                    "must give exactly one of them (volume_fraction [-] or count [count])")
    if count is not None:
        return np.asarray(obj.sample(checks.integer(owner, "count", count, lo=1), rng=gen), float)
    phi = _volume_fraction(owner, volume_fraction)
    target = phi * region_volume
    v_mean = float(obj.mean_volume())
    chunks, total = [], 0.0
    while total < target:
        n = int(max(64, 1.05 * (target - total) / v_mean + 4.0 * math.sqrt((target - total)
                                                                              / v_mean) + 1))
        d = np.asarray(obj.sample(n, rng=gen), float)
        chunks.append(d)
        total += float(np.sum(math.pi / 6.0 * d ** 3))
    d = np.concatenate(chunks)
    cum = np.cumsum(math.pi / 6.0 * d ** 3)
    n1 = int(np.searchsorted(cum, target, side="left"))  # cum[n1] >= target
    below = cum[n1 - 1] if n1 > 0 else 0.0
    n = n1 + 1 if (cum[n1] - target) <= (target - below) else n1
    if n == 0:
        checks.fail(owner, "volume_fraction", volume_fraction, "-",
                    "is smaller than half a particle's volume in this region; use count=")
    return d[:n]


# ----------------------------------------------------------------------------------------------
# cell grid: every sphere is registered in all cells its cube [c - r - g/2, c + r + g/2] touches;
# two spheres can only conflict if their cubes share a cell.
# ----------------------------------------------------------------------------------------------
class _Grid:
    def __init__(self, lo, hi, periodic, h, margin):
        self.periodic = periodic
        self.L = hi - lo
        self.origin = np.where(periodic, lo, lo - margin)
        ext = np.where(periodic, self.L, self.L + 2.0 * margin)
        self.n = np.maximum(1, np.floor(ext / h)).astype(np.int64)
        self.cs = ext / self.n
        self.ncell = int(np.prod(self.n))
        self.cap = 4
        self.table = np.full((self.ncell, self.cap), -1, dtype=np.int32)
        self.count = np.zeros(self.ncell, dtype=np.int32)

    def footprint(self, centres, half):
        """(owner index, linear cell index) for every cell a cube touches."""
        m = centres.shape[0]
        if m == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        i0 = np.floor((centres - half[:, None] - self.origin) / self.cs).astype(np.int64)
        i1 = np.floor((centres + half[:, None] - self.origin) / self.cs).astype(np.int64)
        span = i1 - i0 + 1
        for a in range(3):
            n = self.n[a]
            if self.periodic[a]:
                full = span[:, a] >= n
                i0[full, a] = 0
                span[full, a] = n
            else:
                lo_ = np.maximum(i0[:, a], 0)
                hi_ = np.minimum(i1[:, a], n - 1)
                i0[:, a] = lo_
                span[:, a] = np.maximum(hi_ - lo_ + 1, 0)
        cnt = span[:, 0] * span[:, 1] * span[:, 2]
        owner = np.repeat(np.arange(m), cnt)
        if owner.size == 0:
            return owner, owner
        start = np.cumsum(cnt) - cnt
        t = np.arange(owner.size) - start[owner]
        sx, sy = span[owner, 0], span[owner, 1]
        idx = np.empty((owner.size, 3), np.int64)
        idx[:, 0] = t % sx
        idx[:, 1] = (t // sx) % sy
        idx[:, 2] = t // (sx * sy)
        idx += i0[owner]
        for a in range(3):
            if self.periodic[a]:
                idx[:, a] %= self.n[a]
        cell = (idx[:, 0] * self.n[1] + idx[:, 1]) * self.n[2] + idx[:, 2]
        return owner, cell

    def insert(self, ids, centres, half):
        owner, cell = self.footprint(centres, half)
        if cell.size == 0:
            return
        order = np.argsort(cell, kind="stable")
        cs = cell[order]
        first = np.concatenate([[True], cs[1:] != cs[:-1]])
        gstart = np.maximum.accumulate(np.where(first, np.arange(cs.size), 0))
        slot = self.count[cs] + (np.arange(cs.size) - gstart)
        need = int(slot.max()) + 1
        if need > self.cap:
            new_cap = max(need, int(self.cap * 1.5) + 1)
            t = np.full((self.ncell, new_cap), -1, dtype=np.int32)
            t[:, : self.cap] = self.table
            self.table, self.cap = t, new_cap
        self.table[cs, slot] = ids[owner[order]]
        u, c = np.unique(cs, return_counts=True)
        self.count[u] += c.astype(np.int32)

    def cell_of(self, centres):
        """Linear index of the cell containing each point."""
        i = np.floor((centres - self.origin) / self.cs).astype(np.int64)
        for a in range(3):
            i[:, a] = np.mod(i[:, a], self.n[a]) if self.periodic[a] else \
                np.clip(i[:, a], 0, self.n[a] - 1)
        return (i[:, 0] * self.n[1] + i[:, 1]) * self.n[2] + i[:, 2]


class _Voxels:
    """Fine voxel grid over the admissible centre region; a voxel is marked covered when it lies
    entirely inside the exclusion sphere (radius r_j + r_min + gap) of some placed particle, so it
    can hold no admissible centre for any later particle. Sampling candidates from uncovered
    voxels keeps accepted positions uniform over the free space while wasting far fewer tries."""

    def __init__(self, lo, ext, periodic, c, max_voxels=1 << 24):
        c = max(c, (float(np.prod(ext)) / max_voxels) ** (1.0 / 3.0))
        self.lo = lo
        self.periodic = periodic
        self.n = np.maximum(1, np.floor(ext / c)).astype(np.int64)
        self.c = ext / self.n
        self.free = np.ones(int(np.prod(self.n)), dtype=bool)
        self._idx = None

    @property
    def free_fraction(self):
        return float(self.free_idx.size) / self.free.size

    @property
    def free_idx(self):
        if self._idx is None:
            self._idx = np.flatnonzero(self.free)
        return self._idx

    def sample(self, gen, count):
        idx = self.free_idx
        if idx.size == 0:
            return None
        pick = idx[gen.integers(0, idx.size, size=count)]
        nyz = self.n[1] * self.n[2]
        ijk = np.stack([pick // nyz, (pick // self.n[2]) % self.n[1], pick % self.n[2]], axis=1)
        return self.lo + (ijk + gen.random((count, 3))) * self.c

    def mark(self, centres, R, chunk_entries=1 << 21):
        if centres.shape[0] == 0:
            return
        rel = centres - self.lo
        i0 = np.ceil((rel - R[:, None]) / self.c - 1e-9).astype(np.int64)
        i1 = np.floor((rel + R[:, None]) / self.c + 1e-9).astype(np.int64) - 1
        span = np.maximum(i1 - i0 + 1, 0)
        span = np.where(self.periodic, np.minimum(span, self.n), span)
        keep = span.prod(axis=1) > 0
        if not keep.any():
            return
        rel, R, i0, span = rel[keep], R[keep], i0[keep], span[keep]
        # group spheres by span so that the voxel offsets broadcast
        key = (span[:, 0] * 4096 + span[:, 1]) * 4096 + span[:, 2]
        for kv in np.unique(key):
            grp = np.nonzero(key == kv)[0]
            sp = span[grp[0]]
            off = np.stack(np.meshgrid(np.arange(sp[0]), np.arange(sp[1]), np.arange(sp[2]),
                                       indexing="ij"), axis=-1).reshape(-1, 3)
            step = max(1, chunk_entries // off.shape[0])
            for c0 in range(0, grp.size, step):
                g = grp[c0:c0 + step]
                ijk = i0[g][:, None, :] + off[None, :, :]
                lo_c = ijk * self.c - rel[g][:, None, :]
                far = np.maximum(np.abs(lo_c), np.abs(lo_c + self.c))
                inside = np.einsum("ijk,ijk->ij", far, far) <= (R[g] ** 2)[:, None]
                ijk = ijk[inside]
                ok = np.ones(ijk.shape[0], dtype=bool)
                for a in range(3):
                    if self.periodic[a]:
                        ijk[:, a] %= self.n[a]
                    else:
                        ok &= (ijk[:, a] >= 0) & (ijk[:, a] < self.n[a])
                ijk = ijk[ok]
                self.free[(ijk[:, 0] * self.n[1] + ijk[:, 1]) * self.n[2] + ijk[:, 2]] = False
        self._idx = None


def _min_image(dv, L, periodic):
    if np.any(periodic):
        for a in np.nonzero(periodic)[0]:
            dv[..., a] -= L[a] * np.rint(dv[..., a] / L[a])
    return dv


def _conflicts(ca, pa, ra, cb, pb, rb, gap, L, periodic):
    """Boolean per pair: distance < ra + rb + gap (with a 1e-12 relative safety margin)."""
    dv = _min_image(pa[ca] - pb[cb], L, periodic)
    d2 = np.einsum("ij,ij->i", dv, dv)
    s = (ra[ca] + rb[cb] + gap) * (1.0 + 1e-12)
    return d2 < s * s


# ----------------------------------------------------------------------------------------------
# random sequential addition core
# ----------------------------------------------------------------------------------------------
def _rsa(lo, hi, radii, periodic, gap, gen, max_attempts, avoid_pos, avoid_rad, partial,
         budget=1 << 15):
    """Place spheres of ``radii`` largest first. Returns (positions, placed mask) in the input
    order. When ``partial`` is False raises _Jam(placed count) as soon as a particle exhausts
    ``max_attempts`` candidate positions, or when the measured insertion probability makes that
    certain (p · max_attempts < 0.5 with 20 or more particles left)."""
    n = radii.size
    L = hi - lo
    order = np.argsort(-radii, kind="stable")
    r_sorted = radii[order]
    r_max = float(r_sorted[0])
    r_min = float(r_sorted[-1])
    m_av = avoid_rad.size
    # point-query grid: particle j is registered in every cell its cube of half-width
    # r_j + r_future + gap touches (r_future = largest radius still unplaced), so a candidate
    # only has to look at the one cell holding its centre.
    h = 2.0 * float(np.median(radii)) + gap
    vol_grid = float(np.prod(L))
    h = max(h, (vol_grid / (4.0 * (n + m_av) + 64.0)) ** (1.0 / 3.0))
    grid = _Grid(lo, hi, periodic, h, margin=0.0)
    # coverage voxels over the admissible region of the smallest particle
    v_lo = np.where(periodic, lo, lo + r_min)
    v_ext = np.where(periodic, L, np.maximum(L - 2 * r_min, 1e-300))
    vox = _Voxels(v_lo, v_ext, periodic, (2 * r_min + gap) / 4.0,
                  max_voxels=int(min(1 << 24, max(1 << 16, 200 * (n + m_av)))))

    pos_all = np.zeros((m_av + n, 3))
    rad_all = np.concatenate([avoid_rad, r_sorted])
    if m_av:
        ap = np.where(periodic, lo + np.mod(avoid_pos - lo, L), avoid_pos)
        pos_all[:m_av] = ap
        grid.insert(np.arange(m_av, dtype=np.int32), ap, avoid_rad + r_max + gap)
    vox_on = False  # coverage voxels are only worth their cost once free space gets scarce

    placed = np.zeros(n, dtype=bool)
    attempts = np.zeros(n, dtype=np.int64)
    queue = np.arange(n)
    p_est = 1.0
    hi_open = np.nextafter(hi, -np.inf)
    lo_c = np.where(periodic[None, :], lo[None, :], lo[None, :] + r_sorted[:, None])
    hi_c = np.where(periodic[None, :], hi_open[None, :], hi[None, :] - r_sorted[:, None])
    while queue.size:
        m = int(min(max(1, math.ceil(1.0 / max(p_est, 1e-12))), max(1, budget // 8),
                    max_attempts))
        # a batch holds particles of similar size (within 15 % of the largest unplaced one), so
        # that the largest-first order survives batching; the queue stays sorted
        similar = int(np.searchsorted(-r_sorted[queue], -0.85 * r_sorted[queue[0]], side="right"))
        k = int(min(max(similar, 1), max(1, budget // m)))
        batch = queue[:k]
        if not vox_on and p_est < 0.25:
            vox_on = True
            vox.mark(pos_all[:m_av], avoid_rad + r_min + gap)
            done = np.nonzero(placed)[0]
            vox.mark(pos_all[m_av + done], r_sorted[done] + r_min + gap)
        use_vox = vox_on and vox.free_fraction < 0.7
        if use_vox:
            flat = vox.sample(gen, k * m)
            if flat is None:  # no free voxel left: nothing can be placed any more
                flat = np.full((k * m, 3), np.nan)
            flat = flat.reshape(k, m, 3)
            inreg = np.all((flat >= lo_c[batch][:, None, :]) & (flat <= hi_c[batch][:, None, :]),
                           axis=2)
            flat = np.where(inreg[..., None], flat, lo_c[batch][:, None, :])
            flat = flat.reshape(-1, 3)
        else:
            span = hi_c[batch] - lo_c[batch]
            cand = lo_c[batch][:, None, :] + gen.random((k, m, 3)) * span[:, None, :]
            flat = np.minimum(cand, hi_c[batch][:, None, :]).reshape(-1, 3)
            inreg = None
        cr = np.repeat(r_sorted[batch], m)
        # exact check against everything registered, dense over the candidate's cell
        cell = grid.cell_of(flat)
        cnt = grid.count[cell]
        width = int(cnt.max()) if cnt.size else 0
        bad = np.zeros(flat.shape[0], dtype=bool)
        if width:
            ids = grid.table[cell, :width].astype(np.int64)
            valid = ids >= 0
            ids = np.where(valid, ids, 0)
            dv = _min_image(pos_all[ids] - flat[:, None, :], L, periodic)
            d2 = np.einsum("ijk,ijk->ij", dv, dv)
            sr = (cr[:, None] + rad_all[ids] + gap) * (1.0 + 1e-12)
            bad = np.any(valid & (d2 < sr * sr), axis=1)
        if inreg is not None:
            bad |= ~inreg.reshape(-1)
        ok = ~bad.reshape(k, m)
        p_est = max(float(ok.sum()) / ok.size, 0.5 / ok.size)
        has = ok.any(axis=1)
        first = np.argmax(ok, axis=1)
        chosen = flat.reshape(k, m, 3)[np.arange(k), first]
        # conflicts inside the batch: reject the later (smaller) member of any conflicting pair
        sel = np.nonzero(has)[0]
        if sel.size > 1:
            ps = chosen[sel]
            rs = r_sorted[batch[sel]]
            own, cl = grid.footprint(ps, rs + 0.5 * gap)
            o = np.argsort(cl, kind="stable")
            own, cl = own[o], cl[o]
            pa_list, pb_list = [], []
            off = 1
            while off < cl.size:
                same = cl[off:] == cl[:-off]
                if not same.any():
                    break
                pa_list.append(own[:-off][same])
                pb_list.append(own[off:][same])
                off += 1
            if pa_list:
                pa_ = np.concatenate(pa_list)
                pb_ = np.concatenate(pb_list)
                keep = pa_ != pb_
                pa_, pb_ = pa_[keep], pb_[keep]
                if pa_.size:
                    hit = _conflicts(pa_, ps, rs, pb_, ps, rs, gap, L, periodic)
                    later = np.maximum(pa_[hit], pb_[hit])
                    has[sel[later]] = False
        acc = np.nonzero(has)[0]
        rej = batch[~has]
        rest = queue[k:]
        if acc.size:
            ids_new = batch[acc]
            pos_all[m_av + ids_new] = chosen[acc]
            placed[ids_new] = True
            r_future = max(float(r_sorted[rej].max()) if rej.size else 0.0,
                           float(r_sorted[rest[0]]) if rest.size else 0.0)
            grid.insert((m_av + ids_new).astype(np.int32), chosen[acc],
                        r_sorted[ids_new] + r_future + gap)
            if vox_on:
                vox.mark(chosen[acc], r_sorted[ids_new] + r_min + gap)
        attempts[rej] += m
        dead = attempts[rej] >= max_attempts
        left = rej.size + rest.size
        hopeless = (not partial and p_est * max_attempts < 0.5 and left >= 20
                    and k * m >= budget // 2)
        if np.any(dead) or hopeless:
            if not partial:
                raise _Jam(int(placed.sum()))
            rej = rej[~dead]
        queue = np.concatenate([rej, rest])
    out_pos = np.zeros((n, 3))
    out_pos[order] = pos_all[m_av:]
    out_placed = np.zeros(n, dtype=bool)
    out_placed[order] = placed
    return out_pos, out_placed


class _Jam(Exception):
    def __init__(self, placed):
        super().__init__(placed)
        self.placed = placed


def _check_fit(owner, lo, hi, periodic, d_max, gap):
    L = hi - lo
    for a in range(3):
        need = d_max + gap if periodic[a] else d_max
        if L[a] < need:
            kind = "periodic" if periodic[a] else "walled"
            checks.fail(owner, f"region size along axis {a}", float(L[a]), "m",
                        f"must be >= {need!r} m (largest diameter{' + min_gap' if periodic[a] else ''}"
                        f") for a {kind} axis")


def _check_reachable(owner, d, region_volume, volume_fraction, count):
    """Refuse at once a fill whose solid fraction exceeds :func:`rsa_fraction_bound`."""
    target = float(np.sum(math.pi / 6.0 * d ** 3)) / region_volume
    bound = rsa_fraction_bound(float(d.min()), float(d.max()))
    if target <= bound:
        return
    if volume_fraction is not None:
        what, value, unit = "volume_fraction", volume_fraction, "-"
    elif count is not None:
        what, value, unit = "count", count, "count"
    else:
        what, value, unit = "diameters_or_psd", f"{d.size} diameters", "m"
    raise InsertionTooDenseError(
        checks.message(owner, what, value, unit,
                       f"must give a solid fraction of the region ({region_volume:.4g} m^3) of at most "
                       f"{bound:.3f}, the most random sequential addition reaches for diameters "
                       f"{float(d.min()):.4g}-{float(d.max()):.4g} m (rsa_fraction_bound); it gives "
                       f"{target:.4f}. {_SUGGEST}"),
        requested=value, reached_fraction=0.0, placed=0, total=int(d.size))


# ----------------------------------------------------------------------------------------------
# public functions
# ----------------------------------------------------------------------------------------------
def fill_box(lo, hi, diameters_or_psd, *, volume_fraction=None, count=None, rng=None,
             periodic=(False, False, False), min_gap=0.0, max_attempts=20000,
             avoid_positions=None, avoid_radii=None, domain=None):
    """Fill the box [lo, hi] [m] with non-overlapping spheres by random sequential addition.

    Parameters
    ----------
    lo, hi : 3 floats [m]
        Box corners, ``hi > lo`` on every axis.
    diameters_or_psd :
        A :class:`~taichidem.psd.ParticleSizeDistribution` (any: ``Tabulated``, ``Discrete``, ...)
        or a single diameter [m] (monodisperse), then give ``volume_fraction`` or ``count``; or an
        array of diameters [m]: with neither it is placed as given, with ``volume_fraction`` or
        ``count`` it is a sample of the powder, drawn from with replacement (each entry counts as one
        particle's share by number).
    volume_fraction : float, keyword-only
        Solid volume / box volume (dimensionless, 0 < φ < 0.74): diameters are drawn until the
        total volume is the nearest to φ·V_box (so within one particle's volume of it).
    count : int, keyword-only
        Exact number of particles to draw.
    rng : None, int seed or numpy Generator
        Same seed, same result.
    periodic : 3 bools
        Periodic axes (minimum image; centres in [lo, hi)). Walled axes keep whole particles
        inside the box.
    min_gap : float [m]
        Extra clearance: centre distance ≥ r_i + r_j + min_gap.
    max_attempts : int
        Candidate positions tried for one particle before declaring the packing jammed.
    avoid_positions, avoid_radii : (M, 3), (M,) [m]
        Existing particles the new ones must not overlap (e.g. a fixed rough plate); they do not
        count toward ``volume_fraction``.
    domain : (lo, hi) [m], optional
        If given, the box must lie inside it.

    Returns
    -------
    positions : (N, 3) float array [m]
    radii : (N,) float array [m], in the order drawn (not sorted)

    Raises
    ------
    ValueError for invalid arguments; :class:`InsertionTooDenseError` (a ``ValueError`` and an
    ``InsertionJammedError``) at once when the particles' solid fraction exceeds
    :func:`rsa_fraction_bound`; :class:`InsertionJammedError` when RSA cannot place all
    particles (message gives the fraction reached and suggests pouring and settling).
    """
    owner = "fill_box"
    lo, hi = _box(owner, lo, hi, domain)
    per = np.array(checks.booleans(owner, "periodic", periodic), dtype=bool)
    gap = checks.number(owner, "min_gap", min_gap, "m", lo=0.0)
    max_attempts = checks.integer(owner, "max_attempts", max_attempts, lo=1)
    avp, avr = _avoid(owner, avoid_positions, avoid_radii)
    gen = as_generator(rng)
    vol = float(np.prod(hi - lo))
    d = _draw_diameters(owner, diameters_or_psd, volume_fraction, count, vol, gen)
    _check_fit(owner, lo, hi, per, float(d.max()), gap)
    _check_reachable(owner, d, vol, volume_fraction, count)
    radii = 0.5 * d
    try:
        pos, _ = _rsa(lo, hi, radii, per, gap, gen, max_attempts, avp, avr, partial=False)
    except _Jam as jam:
        order = np.argsort(-radii, kind="stable")
        reached = float(np.sum(4.0 / 3.0 * math.pi * radii[order][: jam.placed] ** 3)) / vol
        target = float(np.sum(4.0 / 3.0 * math.pi * radii ** 3)) / vol
        req = volume_fraction if volume_fraction is not None else (count or d.size)
        raise InsertionJammedError(
            f"fill_box: random sequential addition jammed at volume fraction {reached:.4f} "
            f"(placed {jam.placed} of {d.size} particles, requested "
            f"{'volume_fraction=' + repr(volume_fraction) if volume_fraction is not None else f'{d.size} particles = fraction {target:.4f}'}"
            f"; one particle failed {max_attempts} random positions). {_SUGGEST}",
            requested=req, reached_fraction=reached, placed=jam.placed, total=d.size) from None
    return pos, radii


def lattice_fill(lo, hi, diameters_or_psd, *, volume_fraction=None, count=None, rng=None,
                 periodic=(False, False, False), min_gap=0.0, jitter=1.0, domain=None):
    """Place spheres on a jittered face-centred-cubic lattice in [lo, hi] [m], without overlaps.

    The lattice is stretched to the box (commensurate with periodic axes) with the largest
    nearest-neighbour spacing ``a`` ≥ d_max + min_gap that still has a site per particle; the
    particles are assigned to a random subset of sites in random order and each is moved by a
    random vector of length ≤ ``jitter`` · (a - d_i - min_gap)/2 (``jitter`` in [0, 1],
    dimensionless), which can never create an overlap. Reaches volume fractions up to about
    0.6 for monodisperse powders (FCC, 0.74, at jitter 0 and a = d); for a PSD the ceiling is
    ≈ 0.74 · E[d³]/d_max³. Arguments as in :func:`fill_box` (``rng`` seeds diameters, site
    choice and jitter). Returns (positions (N, 3) [m], radii (N,) [m]); raises ValueError if
    the box has fewer sites than particles (message gives the largest feasible fraction).
    """
    owner = "lattice_fill"
    lo, hi = _box(owner, lo, hi, domain)
    per = np.array(checks.booleans(owner, "periodic", periodic), dtype=bool)
    gap = checks.number(owner, "min_gap", min_gap, "m", lo=0.0)
    j = checks.number(owner, "jitter", jitter, "-", lo=0.0, hi=1.0)
    gen = as_generator(rng)
    vol = float(np.prod(hi - lo))
    d = _draw_diameters(owner, diameters_or_psd, volume_fraction, count, vol, gen)
    d_max = float(d.max())
    _check_fit(owner, lo, hi, per, d_max, gap)
    n = d.size
    L = hi - lo
    a_min = d_max + gap
    avail = np.where(per, L, L - d_max)  # room for centres along each axis

    def layout(a):
        half = a / math.sqrt(2.0)  # half of the cubic cell edge
        m = np.empty(3, np.int64)
        s = np.empty(3)
        for ax in range(3):
            if per[ax]:
                cells = max(1, int(math.floor(L[ax] / (2.0 * half) + 1e-12)))
                m[ax] = 2 * cells
                s[ax] = L[ax] / m[ax]
            else:
                k = int(math.floor(avail[ax] / half + 1e-12))
                m[ax] = k + 1
                s[ax] = avail[ax] / k if k > 0 else np.inf
        return m, s

    def nsites(m):
        mx, my, mz = (int(v) for v in m)
        # sites with even index parity on an mx × my × mz grid
        ev = [(v + 1) // 2 for v in (mx, my, mz)]
        od = [v // 2 for v in (mx, my, mz)]
        even = (ev[0] * ev[1] * ev[2] + ev[0] * od[1] * od[2]
                + od[0] * ev[1] * od[2] + od[0] * od[1] * ev[2])
        return even

    m0, _ = layout(a_min)
    cap = nsites(m0)
    if cap < n:
        phi_max = float(np.sum(math.pi / 6 * d ** 3)) / vol * cap / n
        raise ValueError(
            f"lattice_fill: the box holds {cap} FCC sites at spacing d_max + min_gap = "
            f"{a_min!r} m but {n} particles were requested (volume fraction about "
            f"{phi_max:.3f} is the most this PSD reaches here); use a larger box or fewer "
            "particles")
    lo_a, hi_a = a_min, 3.0 * float(np.max(L)) + a_min
    for _ in range(60):  # largest spacing with enough sites (site count is monotone in a)
        mid = 0.5 * (lo_a + hi_a)
        if nsites(layout(mid)[0]) >= n:
            lo_a = mid
        else:
            hi_a = mid
    m, s = layout(lo_a)
    grids = np.meshgrid(*[np.arange(int(v)) for v in m], indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=1)
    idx = idx[(idx.sum(axis=1) % 2) == 0]
    origin = np.where(per, lo + 0.5 * s, lo + 0.5 * d_max)
    s_fin = np.where(np.isfinite(s), s, 0.0)
    sites = origin + idx * s_fin
    sites = np.where(np.isfinite(s), sites, lo + 0.5 * L)  # single layer: centre it
    # nearest distance between distinct sites of the stretched lattice: the shortest vectors of
    # a (stretched) FCC lattice are among the even-parity index offsets in {-2..2}³
    s0 = np.where(np.isfinite(s), s, 0.0)
    a_eff = np.inf
    for o in np.stack(np.meshgrid(*([np.arange(-2, 3)] * 3), indexing="ij"), -1).reshape(-1, 3):
        if not o.any() or o.sum() % 2:
            continue
        k = np.abs(o)
        feasible = True
        for ax in range(3):
            if per[ax]:
                k[ax] = min(k[ax] % m[ax], m[ax] - k[ax] % m[ax])
            elif k[ax] > m[ax] - 1:
                feasible = False
        if feasible and k.any():
            a_eff = min(a_eff, float(np.linalg.norm(k * s0)))
    if not np.isfinite(a_eff):  # a single site: only the box (and periodic self-images) limit
        a_eff = d_max + gap
    pick = gen.permutation(sites.shape[0])[:n]
    pos = sites[pick]
    perm = gen.permutation(n)
    d = d[perm]
    room = np.maximum(0.5 * (a_eff - d - gap), 0.0) * j
    vdir = gen.normal(size=(n, 3))
    vdir /= np.maximum(np.linalg.norm(vdir, axis=1, keepdims=True), 1e-300)
    rad = room * np.cbrt(gen.random(n))
    pos = pos + vdir * rad[:, None]
    r = 0.5 * d
    # walled axes: pull particles back inside (moves them toward their site: still safe)
    pos = np.where(per, lo + np.mod(pos - lo, L), np.clip(pos, lo + r[:, None], hi - r[:, None]))
    return pos, r


@dataclass(frozen=True)
class PourBatch:
    """One batch from a :class:`PourSource`: ``positions`` (N, 3) [m], ``radii`` (N,) [m],
    ``velocities`` (N, 3) [m/s], and ``unplaced_diameters`` (M,) [m] that did not fit this time
    (pass them back as ``carry_over`` to the next :meth:`PourSource.batch`)."""

    positions: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray
    unplaced_diameters: np.ndarray

    @property
    def count(self) -> int:
        """Number of particles in the batch."""
        return int(self.radii.size)


@dataclass(frozen=True)
class PourSource:
    """A region [lo, hi] [m] (usually above the bed) that generates batches of particles.

    The engine calls :meth:`batch` whenever it wants to insert (e.g. once the previous batch has
    fallen clear); each batch is an RSA fill of the region at ``volume_fraction`` (or ``count``
    particles) avoiding the particles passed in, with initial ``velocity`` [m/s] (default 0.1 m/s
    downward along -z; any vector is accepted). Batch ``i`` is seeded by ``(seed, i)`` so runs
    are reproducible whatever the call pattern. ``psd``: a PSD or one diameter [m].
    ``periodic``: periodic axes of the domain (applied to the region, which should then span the
    domain along them). ``domain`` (lo, hi) [m]: if given, the region must lie inside it.
    """

    lo: tuple
    hi: tuple
    psd: object
    _: KW_ONLY
    velocity: tuple = (0.0, 0.0, -0.1)
    volume_fraction: float | None = 0.15
    count: int | None = None
    seed: int = 0
    periodic: tuple = (False, False, False)
    min_gap: float = 0.0
    max_attempts: int = 500
    domain: tuple | None = None

    def __post_init__(self):
        o = "PourSource"
        lo, hi = _box(o, self.lo, self.hi, self.domain)
        object.__setattr__(self, "lo", tuple(float(v) for v in lo))
        object.__setattr__(self, "hi", tuple(float(v) for v in hi))
        object.__setattr__(self, "velocity", tuple(float(v) for v in checks.vector(o, "velocity", self.velocity,
                                                                                    "m/s")))
        object.__setattr__(self, "periodic", checks.booleans(o, "periodic", self.periodic))
        object.__setattr__(self, "min_gap", checks.number(o, "min_gap", self.min_gap, "m", lo=0.0))
        checks.integer(o, "max_attempts", self.max_attempts, lo=1)
        checks.integer(o, "seed", self.seed, lo=0, unit=None)
        kind, obj = _diameters_spec(o, self.psd)
        if kind != "psd":
            checks.fail(o, "psd", self.psd, "m", "must be a PSD or a single diameter")
        object.__setattr__(self, "psd", obj)
        if self.count is not None:
            checks.integer(o, "count", self.count, lo=1)
            object.__setattr__(self, "volume_fraction", None)
        else:
            if self.volume_fraction is None:
                checks.fail(o, "volume_fraction", None, "-", "is required when count is not given")
            _volume_fraction(o, self.volume_fraction)
        d_hi = obj.support()[1]
        if math.isfinite(d_hi):
            _check_fit(o, lo, hi, np.array(self.periodic), d_hi, self.min_gap)

    @property
    def volume(self) -> float:
        """Region volume [m³]."""
        return float(np.prod(np.subtract(self.hi, self.lo)))

    def batch(self, index: int, *, existing_positions=None, existing_radii=None,
              carry_over=None) -> PourBatch:
        """Generate batch number ``index`` (int ≥ 0).

        ``existing_positions`` (M, 3) [m] / ``existing_radii`` (M,) [m]: particles already in
        the simulation (only those near the region matter). ``carry_over`` [m]: diameters left
        unplaced by the previous batch; they are placed first and count toward this batch.
        Particles that cannot be placed after ``max_attempts`` tries are returned in
        ``unplaced_diameters`` instead of raising.
        """
        o = "PourSource.batch"
        checks.integer(o, "index", index, lo=0)
        gen = np.random.default_rng([int(self.seed), int(index)])
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        avp, avr = _avoid(o, existing_positions, existing_radii)
        carry = np.zeros(0) if carry_over is None else np.asarray(carry_over, float).reshape(-1)
        if carry.size and (not np.all(np.isfinite(carry)) or np.any(carry <= 0)):
            checks.fail(o, "carry_over", carry.tolist(), "m", "diameters must be > 0")
        if self.count is not None:
            n_new = max(self.count - carry.size, 0)
            fresh = np.asarray(self.psd.sample(n_new, rng=gen), float)
        else:
            target = self.volume_fraction * self.volume - float(np.sum(math.pi / 6 * carry ** 3))
            if target > 0.5 * self.psd.mean_volume():
                fresh = _draw_diameters(o, self.psd, target / self.volume, None, self.volume, gen) \
                    if target / self.volume < MAX_VOLUME_FRACTION else np.zeros(0)
            else:
                fresh = np.zeros(0)
        d = np.concatenate([carry, fresh])
        if d.size == 0:
            z = np.zeros((0, 3))
            return PourBatch(z, np.zeros(0), z.copy(), np.zeros(0))
        per = np.array(self.periodic)
        _check_fit(o, lo, hi, per, float(d.max()), self.min_gap)
        pos, ok = _rsa(lo, hi, 0.5 * d, per, self.min_gap, gen, int(self.max_attempts), avp, avr,
                       partial=True)
        vel = np.tile(np.asarray(self.velocity), (int(ok.sum()), 1))
        return PourBatch(pos[ok], 0.5 * d[ok], vel, d[~ok])


class Pour:
    """An operation that pours a :class:`PourSource` into a running simulation (``sim.add_operation``).

    At every ``trigger`` (default ``Every(time=1e-3)``, simulated seconds) it asks the source for its
    next batch, avoiding the particles already there, and inserts it with the source's velocity, until
    ``total`` particles (None: no limit) were inserted. Diameters that did not fit are carried over to
    the next batch. ``material`` must be one the simulation was built with; the simulation needs the
    room (``reserve=`` at construction), or insertion raises with the numbers. Attributes:
    ``inserted`` (particles so far), ``batches`` (list of counts), ``ids`` (new particle ids).
    """

    def __init__(self, source: PourSource, *, material, trigger=None, total: int | None = None):
        if not isinstance(source, PourSource):
            checks.fail("Pour", "source", source, None, "must be a PourSource", exc=TypeError)
        if total is not None:
            checks.integer("Pour", "total", total, lo=1)
        if trigger is None:
            from ..triggers import Every
            trigger = Every(time=1e-3)
        self.source, self.material, self.trigger = source, material, trigger
        self.total = None if total is None else int(total)
        self.inserted = 0
        self.batches: list[int] = []
        self.ids: list[np.ndarray] = []
        self._carry = np.zeros(0)

    @property
    def done(self) -> bool:
        """True once ``total`` particles were inserted."""
        return self.total is not None and self.inserted >= self.total

    def __call__(self, sim):
        if self.done:
            return
        snap = sim.snapshot()
        b = self.source.batch(len(self.batches), existing_positions=snap["position"],
                              existing_radii=snap["radius"], carry_over=self._carry)
        pos, rad, vel = b.positions, b.radii, b.velocities
        if self.total is not None and self.inserted + len(rad) > self.total:
            k = self.total - self.inserted
            pos, rad, vel = pos[:k], rad[:k], vel[:k]
        self._carry = b.unplaced_diameters
        if len(rad):
            self.ids.append(sim.insert_particles(positions=pos, radii=rad, material=self.material,
                                                 velocities=vel))
        self.inserted += len(rad)
        self.batches.append(int(len(rad)))


def rain_source(domain_lo, domain_hi, psd, *, z_bottom, thickness, x_range=None, y_range=None,
                velocity=(0.0, 0.0, -0.1), volume_fraction=0.15, count=None, seed=0,
                periodic=(False, False, False), min_gap=0.0, max_attempts=500) -> PourSource:
    """A :class:`PourSource` for raining powder onto a bed: a slab ``z_bottom ≤ z ≤ z_bottom +
    thickness`` [m] spanning the domain [domain_lo, domain_hi] [m] in x and y (or the given
    ``x_range``/``y_range`` (min, max) [m]). ``velocity`` [m/s] (default 0.1 m/s along -z),
    ``volume_fraction`` per batch (dimensionless) or ``count`` per batch, ``seed`` (int),
    ``periodic`` axes of the domain, ``min_gap`` [m]. The slab must lie inside the domain.
    """
    o = "rain_source"
    dlo, dhi = _box(o, domain_lo, domain_hi, names=("domain_lo", "domain_hi"))
    th = checks.number(o, "thickness", thickness, "m", lo=0.0, lo_open=True)
    zb = checks.number(o, "z_bottom", z_bottom, "m")
    lo = dlo.copy()
    hi = dhi.copy()
    for ax, rng_ in ((0, x_range), (1, y_range)):
        if rng_ is not None:
            try:
                a, b = (float(v) for v in rng_)
            except (TypeError, ValueError):
                checks.fail(o, "xy"[ax] + "_range", rng_, "m", "must be (min, max)")
            if not b > a:
                checks.fail(o, "xy"[ax] + "_range", rng_, "m", "needs max > min")
            lo[ax], hi[ax] = a, b
    lo[2], hi[2] = zb, zb + th
    _box(o, lo, hi, (dlo, dhi))
    return PourSource(tuple(lo), tuple(hi), psd, velocity=velocity,
                      volume_fraction=None if count is not None else volume_fraction,
                      count=count, seed=seed, periodic=periodic, min_gap=min_gap,
                      max_attempts=max_attempts, domain=(tuple(dlo), tuple(dhi)))


def heap_box(psd, *, blade_x, z_bottom, length, height, y_range, direction=1, clearance=0.0,
             volume_fraction=0.3, count=None, rng=None, periodic=(False, False, False),
             min_gap=0.0, method="rsa", jitter=1.0, avoid_positions=None, avoid_radii=None,
             domain=None):
    """A box of powder ahead of a blade or roller (the heap it will push).

    The box spans x from ``blade_x + clearance`` to ``blade_x + clearance + length`` when the
    spreader moves toward +x (``direction=1``; mirrored for ``direction=-1``), ``blade_x`` [m]
    being the spreader's front face; ``z_bottom ≤ z ≤ z_bottom + height`` [m] and ``y_range``
    (min, max) [m]. Filled at ``volume_fraction`` (default 0.3, within RSA's reach) or with
    ``count`` particles by ``method="rsa"`` (:func:`fill_box`) or ``"lattice"``
    (:func:`lattice_fill`, denser). A heap settles to ≈ 0.5–0.6 only after pouring/settling
    under gravity. Other arguments as in :func:`fill_box`. Returns (positions (N, 3) [m],
    radii (N,) [m]).
    """
    o = "heap_box"
    if direction not in (1, -1):
        checks.fail(o, "direction", direction, None, "must be +1 (spreading toward +x) or -1")
    length = checks.number(o, "length", length, "m", lo=0.0, lo_open=True)
    height = checks.number(o, "height", height, "m", lo=0.0, lo_open=True)
    c = checks.number(o, "clearance", clearance, "m", lo=0.0)
    try:
        y0, y1 = (float(v) for v in y_range)
    except (TypeError, ValueError):
        checks.fail(o, "y_range", y_range, "m", "must be (min, max)")
    bx = float(blade_x)
    if direction == 1:
        x0, x1 = bx + c, bx + c + float(length)
    else:
        x0, x1 = bx - c - float(length), bx - c
    lo = (x0, y0, float(z_bottom))
    hi = (x1, y1, float(z_bottom) + float(height))
    _box(o, lo, hi, domain)
    if method == "rsa":
        return fill_box(lo, hi, psd, volume_fraction=None if count is not None else volume_fraction,
                        count=count, rng=rng, periodic=periodic, min_gap=min_gap,
                        avoid_positions=avoid_positions, avoid_radii=avoid_radii, domain=domain)
    if method == "lattice":
        if avoid_positions is not None:
            checks.fail(o, "method", method, None, "must be 'rsa' with avoid_positions ('lattice' cannot avoid)")
        return lattice_fill(lo, hi, psd, volume_fraction=None if count is not None
                            else volume_fraction, count=count, rng=rng, periodic=periodic,
                            min_gap=min_gap, jitter=jitter, domain=domain)
    checks.choice(o, "method", method, ("rsa", "lattice"))
