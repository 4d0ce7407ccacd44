"""Pair buffer: a full list whose pairs are each evaluated once, by the owner, and gathered by both.

Each row lists first the entries the particle owns (partner index greater, or a fixed partner without
a row); ``mate[k]`` is the partner's entry of the same pair. Pass 1 (:meth:`PairBuffer._pair_eval`)
evaluates each owned pair and writes the pair force ``pf``, ``pm = n x F_t`` and the term torque into
the partner's entry; pass 2 (:meth:`PairBuffer._pair_gather`) sums the partner's own row through a bit
mask of its active entries. Only the owner's history entry is current; :meth:`PairBuffer.k_sync_hist`
mirrors it before a rebuild, a contact report or a checkpoint.
"""
import taichi as ti

__all__ = ["PairBuffer"]


class PairBuffer:
    """Mixin of :class:`~taichidem.engine.Engine`: the pair buffer's fields and passes."""

    def _init_pair_buffer_fields(self):
        if self.pairbuf:
            N, real = self.N, self.real
            # per particle, the sums over its owned pairs of F and of n x F_t (pass 1)
            self.f_own = ti.Vector.field(3, real, N)
            self.m_own = ti.Vector.field(3, real, N)
            # bit t: the t-th non-owned entry of the row is active (its in_contact flag), for rows of up
            # to options.pair_mask_bits non-owned entries; pass 2 then visits only the active entries
            self.act_mask = ti.field(ti.u32, N)
            if self.pair_torque:
                self.t_own = ti.Vector.field(3, real, N)

    @ti.func
    def _owns(self, a, b):
        """1 if ``a`` owns its list entry for ``b``: partner index greater, or a fixed partner (which has
        no row); else 0."""
        return ti.select(b > a or self.fixed[b] != 0, 1, 0)

    @ti.kernel
    def k_mate(self, s: ti.template()):
        """Owned-entry counts (rows are partitioned: owned entries first), the mate of every entry, and
        ``in_contact = 1`` on every entry of a pair (conservative: the first evaluation sets the true
        state). Only owned entries search for their mate (in the partner's non-owned part); each then
        also sets its mate's ``mate`` and ``in_contact`` (a symmetric list has exactly one owner per
        non-owned entry, so the writes never collide)."""
        n = self.n_built[None]
        ti.loop_config(serialize=self.serialize_all)
        for a in range(n):
            c = 0
            if self.fixed[a] == 0:
                for k in range(self.nb_start[a], self.nb_start[a + 1]):
                    b = s.j[k]
                    c += self._owns(a, b)
                for k in range(self.nb_start[a] + c, self.nb_start[a + 1]):
                    s.mate[k] = -1
                    s.in_contact[k] = ti.cast(0, ti.i8)   # no owner entry (cannot happen for a symmetric list)
            self.nb_own[a] = c
        ti.loop_config(serialize=self.serialize_all)
        for a in range(n):
            if self.fixed[a] == 0:
                s0 = self.nb_start[a]
                for k in range(s0, s0 + self.nb_own[a]):
                    s.in_contact[k] = ti.cast(1, ti.i8)
                    b = s.j[k]
                    q = -1
                    if self.fixed[b] == 0:
                        for kb in range(self.nb_start[b] + self.nb_own[b], self.nb_start[b + 1]):
                            if s.j[kb] == a:
                                q = kb
                                break
                    s.mate[k] = q
                    if q >= 0:
                        s.mate[q] = k
                        s.in_contact[q] = ti.cast(1, ti.i8)
        ti.loop_config(serialize=self.serialize_light)
        for a in range(n):
            m = ti.cast(0, ti.u32)
            b0, b1, fits = self._nonowned(a)
            if fits:
                for k in range(b0, b1):
                    if s.in_contact[k] != 0:
                        m |= ti.cast(1, ti.u32) << ti.cast(k - b0, ti.u32)
            self.act_mask[a] = m

    @ti.kernel
    def k_sync_hist(self, s: ti.template()):
        """Mirror the history of every owned entry into its non-owned mate entry."""
        n = self.n_built[None]
        ti.loop_config(serialize=self.serialize_light)
        for a in range(n):
            if self.fixed[a] == 0:
                for k in range(self.nb_start[a] + self.nb_own[a], self.nb_start[a + 1]):
                    q = s.mate[k]
                    h = ti.Vector([0.0] * self.H, dt=self.real)
                    if q >= 0:
                        h = s.hist[q]
                    for i in ti.static(range(len(self.parity))):
                        if ti.static(self.parity[i] < 0):
                            h[i] = -h[i]
                    s.hist[k] = h

    @ti.func
    def _pair_eval(self, a, s: ti.template()):
        """Pass 1: evaluate each pair owned by ``a`` once, into ``pf``/``pm``/``in_contact``."""
        xa, va, ra, wa, Ia = self._own_state(a)
        Fo = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        Mo = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        To = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        for k in range(self.nb_start[a], self.nb_start[a] + self.nb_own[a]):
            inr, c = self._pair_contact(a, s, k, xa, va, ra, wa, Ia)
            if inr:
                Fc = c.fn * c.n + c.ft
                Mc = c.n.cross(c.ft)
                Fo += Fc
                Mo += Mc
                if ti.static(self.pair_torque):
                    To += c.torque
                q = s.mate[k]
                if q >= 0:                   # written into the partner's entry (no conflicts)
                    s.pf[q] = Fc
                    s.pm[q] = Mc
                    if ti.static(self.pair_torque):
                        s.pt[q] = c.torque
                    if s.in_contact[k] == 0:
                        s.in_contact[q] = ti.cast(1, ti.i8)
                        self._mask_flip(s.j[k], q, 1)
                s.in_contact[k] = ti.cast(1, ti.i8)
            elif s.in_contact[k] != 0:
                if ti.static(self.has_history):
                    s.hist[k] = ti.Vector([0.0] * self.H, dt=self.real)
                q = s.mate[k]
                if q >= 0:
                    s.in_contact[q] = ti.cast(0, ti.i8)
                    self._mask_flip(s.j[k], q, 0)
                s.in_contact[k] = ti.cast(0, ti.i8)
        self.f_own[a] = Fo
        self.m_own[a] = Mo
        if ti.static(self.pair_torque):
            self.t_own[a] = To

    @ti.func
    def _nonowned(self, a):
        """The range [b0, b1) of row ``a``'s non-owned entries, and whether ``act_mask`` holds their
        flags (at most ``options.pair_mask_bits`` of them)."""
        b0 = self.nb_start[a] + self.nb_own[a]
        b1 = self.nb_start[a + 1]
        return b0, b1, b1 - b0 <= ti.static(self.options.pair_mask_bits)

    @ti.func
    def _mask_flip(self, b, q, on):
        """Set (``on`` 1) or clear the bit of non-owned entry ``q`` in row ``b``'s ``act_mask``. Several
        owners write into one row, hence the atomics (only when a contact begins or ends)."""
        b0, _, fits = self._nonowned(b)
        if fits:
            bit = ti.cast(1, ti.u32) << ti.cast(q - b0, ti.u32)
            if on:
                ti.atomic_or(self.act_mask[b], bit)
            else:
                ti.atomic_and(self.act_mask[b], ~bit)

    @ti.func
    def _pair_gather(self, a, s: ti.template()):
        """Pass 2: the owned pairs' sums from pass 1, minus the pair forces that the owners wrote into
        ``a``'s active non-owned entries (in entry order, from ``act_mask``, or from ``in_contact`` in
        longer rows); torque ``-R_a`` times the sum of ``n x F_t``."""
        F = self.f_own[a]
        M = self.m_own[a]
        T = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        if ti.static(self.pair_torque):
            T = self.t_own[a]
        b0, b1, fits = self._nonowned(a)
        if fits:
            m = self.act_mask[a]
            while m != 0:
                k = b0 + 31 - ti.cast(ti.math.clz(m & (~m + ti.cast(1, ti.u32))), ti.i32)   # the lowest set bit
                m &= m - ti.cast(1, ti.u32)
                F, M, T = self._take(s, k, F, M, T)
        else:
            for k in range(b0, b1):
                if s.in_contact[k] != 0:
                    F, M, T = self._take(s, k, F, M, T)
        return F, T - self.r[a] * M

    @ti.func
    def _take(self, s: ti.template(), k, F, M, T):
        """Add what the owner wrote into non-owned entry ``k`` to the pass-2 sums."""
        F -= s.pf[k]
        M += s.pm[k]
        if ti.static(self.pair_torque):
            T -= s.pt[k]
        return F, M, T
