"""Random sequential addition (RSA) of spheres: the core that places spheres largest first in batches over a
cell grid, with coverage voxels late in the fill; the errors it raises when a fill jams or is refused as
too dense; :func:`rsa_fraction_bound`, the densest fill it is asked for. Lengths in metres [m].
"""
from __future__ import annotations

import math

import numpy as np

from .. import checks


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
        # (clipped to +-2**62 before the cast: a degenerate walled axis, one voxel 1e-300 m thin, gives huge
        # ratios there)
        big = float(2 ** 62)
        i0 = np.ceil(np.clip((rel - R[:, None]) / self.c - 1e-9, -big, big)).astype(np.int64)
        i1 = np.floor(np.clip((rel + R[:, None]) / self.c + 1e-9, -big, big)).astype(np.int64) - 1
        # walled axes: only the voxels inside the grid (the rest would be dropped below); a degenerate axis
        # (one voxel thin, as a slab of centres one diameter thick) then spans one voxel, not R / c
        i0 = np.where(self.periodic, i0, np.maximum(i0, 0))
        i1 = np.where(self.periodic, i1, np.minimum(i1, self.n - 1))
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
