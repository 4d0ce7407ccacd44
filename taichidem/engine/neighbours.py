"""Neighbour list: the Verlet list of partners per particle, its entry storage and its rebuild.

Owns :class:`NeighbourList` (the entries: capacity, partner, partner id, contact history and the
``in_contact`` flag, for the current and the previous build) and, on the engine, the CSR row starts
``nb_start`` (and those of the previous build), the row lengths ``nb_cnt``, the candidate cache of the
counting scan, the half list's ``span``/``nchunk``, and the rebuild kernels: keep the old rows
(:meth:`NeighbourBuild.k_save_old`), count the partners within the cut-off r_i + r_j + skin + reach
(:meth:`NeighbourBuild.k_count`), fill the rows carrying each contact's history over by partner id
(:meth:`NeighbourBuild.k_fill`), and for the half list the chunk count of the coloured pass
(:meth:`NeighbourBuild.k_span`). :meth:`NeighbourBuild.rebuild` runs the whole sequence from the host and
grows the entry storage when the rows outgrow it (never drops a contact), as the neighbour lists of
JAX-MD do (Schoenholz and Cubuk, 2020).

Layouts: the full list holds every pair in both partners' rows; the half list holds each pair once, in
its owner's row (:meth:`NeighbourBuild._owns_pair`).
"""
import taichi as ti

__all__ = ["NeighbourList", "NeighbourBuild"]


@ti.data_oriented
class NeighbourList:
    """The entries of the CSR neighbour rows (current and previous build) with per-entry contact history.

    ``j``: the partner's index, ``pid``: its id, ``hist``: the contact history, ``in_contact``: 1 if the
    pair was in range at its last evaluation (then the history may be non-zero; 0: it is zero).
    ``pid_old``/``hist_old``/``in_contact_old``: the same at the last rebuild, searched by the fill.
    ``capacity`` [entries] is fixed; :meth:`NeighbourBuild.rebuild` replaces the list by a larger one when
    a build needs more (:meth:`overflows`, :meth:`grown_capacity`)."""

    def __init__(self, capacity: int, hsize: int, real):
        self.capacity = int(capacity)
        self.j = ti.field(ti.i32, self.capacity)
        self.pid = ti.field(ti.i32, self.capacity)
        self.hist = ti.Vector.field(hsize, real, self.capacity)
        self.pid_old = ti.field(ti.i32, self.capacity)
        self.hist_old = ti.Vector.field(hsize, real, self.capacity)
        self.in_contact_old = ti.field(ti.i8, self.capacity)
        self.in_contact = ti.field(ti.i8, self.capacity)

    def overflows(self, entries: int) -> bool:
        """Whether ``entries`` rows entries do not fit."""
        return int(entries) > self.capacity

    @staticmethod
    def grown_capacity(entries: int, particles: int) -> int:
        """Capacity [entries] of the list that replaces an outgrown one: 1.5 times the entries needed,
        at least 12 per particle of capacity and 1024."""
        return int(max(1.5 * entries, 12 * particles, 1024))


class NeighbourBuild:
    """Mixin of :class:`~taichidem.engine.Engine`: row fields and the rebuild kernels."""

    def _init_row_fields(self):
        N = self.N
        self.nb_cnt = ti.field(ti.i32, N)

    def _init_span_fields(self):
        # half list: the largest forward distance (cyclic, in the particle order) from an owner to its
        # partner, and the number of chunks (even) of the coloured pair pass
        self.span = ti.field(ti.i32, ())
        self.nchunk = ti.field(ti.i32, ())
        self.n_rowless = ti.field(ti.i32, ())     # fixed or sleeping particles at the last count
        self.n_rowless[None] = 1                  # (k_fill of long rows reads it; set by k_count)
        self.nb_start = ti.field(ti.i32, self.N + 1)
        self.nb_start_old = ti.field(ti.i32, self.N + 1)
        # partners found by the counting scan, options.candidate_cache per particle, so that the fill
        # needs no second scan of the cells (longer rows are scanned again)
        self.nb_cache = int(self.options.candidate_cache)
        self.cand = ti.field(ti.i32, max(1, self.N * self.nb_cache))

    def _init_build_counters(self):
        self.n_built = ti.field(ti.i32, ())       # particles with rows at the last build

    def _init_total(self):
        self.total = ti.field(ti.i32, ())         # entries of the last build

    def new_store(self, capacity: int) -> NeighbourList:
        """An empty :class:`NeighbourList` of ``capacity`` [entries] for this engine's layout."""
        from .. import runtime
        if runtime.is_gfx():
            # a multiple of 8 entries: the store's i8 and i32 fields then need no layout padding
            # (runtime.gfx_layout_pads would add up to 7 bytes per entry to the i8 ones)
            capacity = -(-int(capacity) // 8) * 8
        return NeighbourList(capacity, self.H, self.real)

    def rebuild(self, store: NeighbourList, initial: bool = False):
        """Rebuild the neighbour list: keep the old rows, sort and permute the particles by cell, drop
        those outside the box, count, grow the entry storage if need be, fill (history carried over).
        Returns ``(store, n_before, n_keep)``: the list (a new, larger one if the old one overflowed) and
        the particle counts before and after; particles ``n_keep..n_before-1`` (their slots still hold
        them) left the box. The caller records them and rebuilds the mesh candidate lists."""
        n_before = int(self.n_particles[None])
        old_total = int(self.total[None])
        # several CPU threads: the whole rebuild in one launch (k_rebuild_threaded), unless the rows
        # outgrow the store; then the fill goes on below as after k_count (the initial build always
        # does: its store holds one entry)
        fused = self.threaded_rebuild and not initial
        done = False
        if fused:
            done = bool(self.k_rebuild_threaded(store))
            n_keep = int(self.n_particles[None])
        else:
            self.k_save_old(store)
            n_keep = int(self.k_sort())
            self.k_permute()
            if n_keep < n_before:
                self.n_particles[None] = n_keep
        if not done:
            total = int(self.total[None]) if fused else int(self.k_count(store))
            if store.overflows(total):
                new = self.new_store(NeighbourList.grown_capacity(total, self.N))
                if old_total > 0 and store.capacity > 1:
                    self.k_copy_old(store, new, old_total)
                store = new
            self.k_fill(store)
            if self.half:
                self.k_span(store)
        return store, n_before, n_keep

    @ti.func
    def _save_old_start(self, a, nb):
        """Row start ``a`` (0..max(n, n_built)) of the last build, for the history search of the fill."""
        if a <= nb:
            self.nb_start_old[a] = self.nb_start[a]
        else:
            self.nb_start_old[a] = self.nb_start[nb]

    @ti.func
    def _save_old_entry(self, s: ti.template(), k):
        """Entry ``k`` of the last build kept for the fill: partner id, ``in_contact`` and (if set)
        history. An entry with ``in_contact`` 0 holds a zero history (it is cleared on leaving contact,
        and every entry is written with 1): only the others' histories need copying."""
        s.pid_old[k] = s.pid[k]
        ak = s.in_contact[k]
        s.in_contact_old[k] = ak
        if ti.static(self.has_history):
            if ak != 0:
                s.hist_old[k] = s.hist[k]

    @ti.kernel
    def k_save_old(self, s: ti.template()):
        """Keep the rows of the last build (starts and entries) for the history search of the fill."""
        n = self.n_particles[None]
        nb = self.n_built[None]
        ti.loop_config(serialize=self.serialize_light)
        for a in range(ti.max(n, nb) + 1):
            self._save_old_start(a, nb)
        ti.loop_config(serialize=self.serialize_light)
        for k in range(self.nb_start[nb]):
            self._save_old_entry(s, k)

    @ti.func
    def _owns_pair(self, a, b, n):
        """Half list: 1 if ``a`` owns the pair with ``b``: a fixed partner (no row), or ``b`` less than
        half the particle order ahead of ``a``, cyclically (ties: the greater index). The cyclic rule
        keeps the owner next to its partner in the order across a periodic boundary too."""
        d = b - a
        if d < 0:
            d += n
        return ti.select(self.fixed[b] != 0 or 2 * d < n or (2 * d == n and b > a), 1, 0)

    @ti.func
    def _fill_begin(self, a):
        """Row start and the particle's old row (start, length) for filling row ``a``."""
        base = self.nb_start[a]
        pa = self.perm[a]
        olo = self.nb_start_old[pa]
        return base, olo, self.nb_start_old[pa + 1] - olo

    @ti.func
    def _put(self, s: ti.template(), a, b, base, cnt, olo, no, hint):
        """Write candidate ``b`` as the ``cnt``-th entry of row ``a``, with the contact history carried
        over from the old row (``olo``, ``no``: its start and length). Returns the search hint for the
        next entry."""
        k = base + cnt
        s.j[k] = b
        pb = self.pid[b]
        s.pid[k] = pb
        h = ti.Vector([0.0] * self.H, dt=self.real)
        if ti.static(self.has_history):
            # the old row holds the same partners mostly in the same order: search from just after the
            # last match, wrapping round
            found = 0
            h0 = hint
            for t in range(no):
                ko = h0 + t
                if ko >= no:
                    ko -= no
                if s.pid_old[olo + ko] == pb:
                    found = 1
                    if s.in_contact_old[olo + ko] != 0:
                        h = s.hist_old[olo + ko]
                    hint = ko + 1
                    break
            if ti.static(self.half):
                # half list: the pair may have been owned by the partner at the last build (the order
                # changed); its entry there holds the history seen from the partner's side
                if found == 0 and self.fixed[b] == 0:
                    qb = self.perm[b]
                    plo = self.nb_start_old[qb]
                    pa = self.pid[a]
                    for ko in range(plo, self.nb_start_old[qb + 1]):
                        if s.pid_old[ko] == pa:
                            if s.in_contact_old[ko] != 0:
                                h = s.hist_old[ko]
                                for i in ti.static(range(len(self.parity))):
                                    if ti.static(self.parity[i] < 0):
                                        h[i] = -h[i]
                            break
        s.hist[k] = h
        s.in_contact[k] = ti.cast(1, ti.i8)    # may have a history (the first evaluation sets the true state)
        return hint

    @ti.func
    def _scan_cells(self, a, s: ti.template(), fill: ti.template()):
        """Scan the cells around ``a`` for partners within the cut-off. Counting (``fill`` False): the
        first ``nb_cache`` partners are also kept in ``cand`` so that the fill needs no second scan;
        filling: every partner is written with :meth:`_put` (rows longer than the cache)."""
        xa = self.x[a]
        ra = self.r[a]
        n = self.n_particles[None]
        # half list: the owned window's length (_owns_pair: d < n/2, or d = n/2 without wrapping),
        # and whether the scan may be clipped to it (no fixed or sleeping particle, which any particle owns)
        dmax = (n - 1) // 2
        if n % 2 == 0 and a + n // 2 < n:
            dmax += 1
        clip = self.n_rowless[None] == 0
        st = ti.Vector([0, 0])                  # count, history-search hint
        base, olo, no = 0, 0, 0
        if ti.static(fill):
            base, olo, no = self._fill_begin(a)
        c0 = a * ti.static(self.nb_cache)
        c, out = self.cell_coords(xa)
        # the cells in the cell order, ax0 outer, z inner (the order of the rows). Counting (a light
        # body): ax0 in a runtime loop, ax1 and z unrolled. Filling: all cells in one runtime loop, so that
        # the body with its history search is compiled once, not once per cell
        A0, A1 = ti.static(self.ax0, self.ax1)
        l0, l1, lz = ti.static(len(self.offs[A0]), len(self.offs[A1]), len(self.z_offs))
        if ti.static(fill):
            for k in range(l0 * l1 * lz):
                q = c
                q[A0] += self.offs[A0][0] + k // (l1 * lz)
                q[A1] += self.offs[A1][0] + (k // lz) % l1
                q[2] += self.z_offs[0] + k % lz
                st = self._scan_cell(a, s, fill, q, c, xa, ra, n, dmax, clip, base, olo, no, c0, st)
        else:
            for k0 in range(l0):
                for o1 in ti.static(self.offs[A1]):
                    for oz in ti.static(self.z_offs):
                        q = c
                        q[A0] += self.offs[A0][0] + k0
                        q[A1] += o1
                        q[2] += oz
                        st = self._scan_cell(a, s, fill, q, c, xa, ra, n, dmax, clip, base, olo, no, c0, st)
        return st[0]

    @ti.func
    def _scan_cell(self, a, s: ti.template(), fill: ti.template(), q, c, xa, ra, n, dmax, clip, base, olo, no,
                   c0, st):
        """One neighbour cell ``q`` (unwrapped) of :meth:`_scan_cells`; ``st`` = (count, history-search
        hint), returned updated."""
        cnt, hint = st[0], st[1]
        ok = 1
        for ax in ti.static(range(3)):
            if ti.static(self.periodic[ax]):
                q[ax] = (q[ax] + self.nc[ax]) % self.nc[ax]
            else:
                if q[ax] < 0 or q[ax] >= self.nc[ax]:
                    ok = 0
        b0, b1 = 0, 0
        if ti.static(self.z_column):
            # the cells z-1, z, z+1 of a column are consecutive in the cell order: one range
            # (the same partners in the same order as three cells; oz = 0, so ok is x and y)
            qc = q
            qc[2] = 0
            col = self.cell_id(qc)
            b0 = self.cell_start[col + ti.max(c[2] - 1, 0)]
            b1 = self.cell_start[col + ti.min(c[2] + 1, self.nc[2] - 1) + 1]
        else:
            cid = self.cell_id(q)
            b0 = self.cell_start[cid]
            b1 = self.cell_start[cid + 1]
        if ok:
            # two pieces of the range [b0, b1): with the half list and no rowless particle, only a's
            # owned window (a, a + dmax] (cyclic) can hold partners, so the range is clipped to it:
            # first the part that wrapped round to the start of the order, then the rest (ascending,
            # the order of the unclipped scan); otherwise the first piece is empty and the second is
            # the whole range
            for t in range(2):
                lo_b, hi_b = b0, b0
                if t == 1:
                    hi_b = b1
                if ti.static(self.half):
                    if clip:
                        if t == 0:
                            hi_b = ti.min(b1, a + dmax - n + 1)
                        else:
                            lo_b = ti.max(b0, a + 1)
                            hi_b = ti.min(b1, a + dmax + 1)
                for b in range(lo_b, hi_b):
                    if b != a:
                        d = self.min_image_near(self.x[b] - xa)
                        cut = ra + self.r[b] + self.cut_extra
                        keep = 1
                        if ti.static(self.half):
                            keep = self._owns_pair(a, b, n)
                        if d.dot(d) < cut * cut and keep != 0:
                            if ti.static(fill):
                                hint = self._put(s, a, b, base, cnt, olo, no, hint)
                            else:
                                if cnt < ti.static(self.nb_cache):
                                    self.cand[c0 + cnt] = b
                            cnt += 1
        return ti.Vector([cnt, hint])

    @ti.func
    def _fill_cached(self, a, s: ti.template()):
        """Fill row ``a`` from the partners cached by :meth:`k_count` (same order as a scan)."""
        base, olo, no = self._fill_begin(a)
        hint = 0
        c0 = a * ti.static(self.nb_cache)
        for cnt in range(self.nb_cnt[a]):
            hint = self._put(s, a, self.cand[c0 + cnt], base, cnt, olo, no, hint)

    @ti.func
    def _count_row(self, a, s: ti.template()):
        cnt = 0
        if self.fixed[a] == 0:
            cnt = self._scan_cells(a, s, False)
        self.nb_cnt[a] = cnt

    @ti.func
    def _rows_serial(self, n):
        """Serial prefix sum of the row lengths into ``nb_start`` (call it from a serial context)."""
        acc = 0
        for a in range(n):
            self.nb_start[a] = acc
            acc += self.nb_cnt[a]
        self.nb_start[n] = acc
        self.total[None] = acc
        return acc

    @ti.kernel
    def k_count(self, s: ti.template()) -> ti.i32:
        """Count every row's partners (and cache the first ones) and lay out the rows; returns the
        number of entries needed."""
        n = self.n_particles[None]
        self.n_rowless[None] = 0
        ti.loop_config(serialize=self.serialize_light)
        for a in range(n):
            if self.fixed[a] != 0:
                self.n_rowless[None] += 1
        ti.loop_config(serialize=self.serialize_all)
        for a in range(n):
            self._count_row(a, s)
        acc = 0
        if ti.static(self.parallel_rebuild):
            for a in range(n):
                self.nb_start[a] = self.nb_cnt[a]
            acc = self._xscan(self.nb_start, n)
            self.nb_start[n] = acc
            self.total[None] = acc
        else:
            ti.loop_config(serialize=True)
            for _ in range(1):
                acc = self._rows_serial(n)
        return acc

    @ti.func
    def _fill_row(self, a, s: ti.template()):
        if self.fixed[a] == 0:
            if self.nb_cnt[a] <= ti.static(self.nb_cache):
                self._fill_cached(a, s)
            else:
                self._scan_cells(a, s, True)

    @ti.kernel
    def k_fill(self, s: ti.template()):
        """Write every row's entries, with the contact histories carried over from the last build."""
        n = self.n_particles[None]
        ti.loop_config(serialize=self.serialize_all)
        for a in range(n):
            self._fill_row(a, s)
        self.n_built[None] = n
        self.maxdisp[None] = ti.cast(0.0, ti.f32)

    @ti.func
    def _span_row(self, a, s: ti.template(), n):
        """Half list: row ``a``'s largest cyclic forward distance to a partner with a row, folded into
        ``span`` (reset before)."""
        m = 0
        for k in range(self.nb_start[a], self.nb_start[a + 1]):
            b = s.j[k]
            if self.fixed[b] == 0:
                d = b - a
                if d < 0:
                    d += n
                m = ti.max(m, d)
        if m > self.span[None]:
            ti.atomic_max(self.span[None], m)

    @ti.func
    def _set_nchunk(self, n):
        """The chunk count of the coloured pair pass from ``span``: the largest even count up to ``cmax``
        whose chunks are all at least ``span`` long, so that a chunk writes only into itself and the next
        one."""
        c = ti.cast(ti.static(self.cmax), ti.i32)
        while c > 2 and n // c < self.span[None]:
            c -= 2
        self.nchunk[None] = c

    @ti.kernel
    def _k_span(self, s: ti.template()) -> ti.i32:
        n = self.n_built[None]
        self.span[None] = 0
        ti.loop_config(serialize=self.serialize_light)
        for a in range(n):
            self._span_row(a, s, n)
        self._set_nchunk(n)
        return self.nchunk[None]

    def k_span(self, s) -> int:
        """Half list: the largest cyclic forward distance in the particle order from an owner to a
        partner with a row (``span``), and from it the number of chunks of the coloured pair pass
        (:meth:`_set_nchunk`). Sets and returns the chunk count."""
        return int(self._k_span(s))

    @ti.kernel
    def k_mark_in_contact(self, s: ti.template()):
        """Mark every entry as possibly holding a history (after loading a checkpoint)."""
        ti.loop_config(serialize=self.serialize_light)
        for k in range(self.total[None]):
            s.in_contact[k] = ti.cast(1, ti.i8)

    @ti.kernel
    def k_copy_old(self, src: ti.template(), dst: ti.template(), count: ti.i32):
        """The previous build's ``count`` entries of ``src`` into ``dst`` (a list replacing ``src``)."""
        ti.loop_config(serialize=self.serialize_light)
        for k in range(count):
            dst.pid_old[k] = src.pid_old[k]
            dst.in_contact_old[k] = src.in_contact_old[k]
            dst.hist_old[k] = src.hist_old[k]
