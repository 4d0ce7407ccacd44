"""Contact pass: particle-particle contacts evaluated over the neighbour rows.

Owns the contact record built for the model (:meth:`ContactPass._contact`), the evaluation of one list
entry (:meth:`ContactPass._pair_contact`: range test, relative velocity, the model's terms, the entry's
history), and the two layouts' passes: the full list (:meth:`ContactPass._pair_forces`, each particle
gathers over its own row, every pair evaluated from both sides with the same arithmetic) and the half
list (:meth:`ContactPass._half_eval`, each pair evaluated once by its owner, the reaction added to the
partner's sums ``fs``/``ts``: in two colours of chunks of the particle order on the CPU, with atomics on
GPU backends). On the half list a model with a per-side torque term (``Term.per_side_torque``,
constant-torque rolling) is evaluated for both sides in the owner's visit
(``ContactModel.evaluate_pair``), and the partner gets its own torque instead of minus the owner's.
Also the contact report for output (:meth:`ContactPass.k_contacts`).
"""
import taichi as ti

__all__ = ["ContactPass"]


class ContactPass:
    """Mixin of :class:`~taichidem.engine.Engine`: the particle-particle contact loops."""

    def _init_half_sums(self):
        if self.half:
            # half list: per particle, the sums of the pair forces [N] and torques [N m] of the current
            # pass (zero between steps: the kick reads and clears them)
            self.fs = ti.Vector.field(3, self.real, self.N)
            self.ts = ti.Vector.field(3, self.real, self.N)

    @ti.func
    def _contact(self, delta, n, Rs, ms, Ri, vrel, wi, wrel, Ii, mi, mj, is_wall):
        """The model's contact record: overlap ``delta`` [m], unit normal ``n`` towards particle i,
        effective radius ``Rs`` [m] and mass ``ms`` [kg], radius ``Ri`` [m], relative velocity ``vrel``
        [m/s] at the contact point, angular velocity ``wi`` and relative angular velocity ``wrel``
        [rad/s], moment of inertia ``Ii`` [kg m^2], material indices, 1 for a wall contact."""
        vn = vrel.dot(n)
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        c = self.C(n=n, delta=delta, Rs=Rs, ms=ms, Ri=Ri, vn=vn, vt=vrel - vn * n, wi=wi, wrel=wrel,
                   Ii=Ii, dt=self.dt[None], mi=mi, mj=mj, is_wall=is_wall, fn=0.0, kn=0.0, fn_off=0.0,
                   a=0.0, touch=0, ft=zero, torque=zero, bond=0)
        return c

    @ti.func
    def _pair_contact(self, a, s: ti.template(), k, xa, va, ra, wa, Ia, sides: ti.template()):
        """Entry ``k`` of ``a``'s row: whether the partner is in range and, if so, the contact record
        evaluated by the model from ``a``'s side (the entry's history updated), and (``sides`` True,
        a model with a per-side torque on the half list) the terms' torque [N m] on the partner
        (:meth:`ContactModel.evaluate_pair`; else zero). The squared-distance test comes first (most
        entries are out of range); its margin keeps the exact test decisive, so the in-range decision is
        the same as without it."""
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        c = self._contact(0.0, zero, 0.0, 0.0, ra, zero, wa, zero, Ia, 0, 0, 0)
        tb = zero
        b = s.j[k]
        d = self.min_image_near(xa - self.x[b])
        rb = self.r[b]
        d2 = d.dot(d)
        cut = ra + rb + ti.static(self.reach)
        inr = 0
        if d2 < cut * cut * ti.static(1.0 + 1e-4):
            dist = ti.sqrt(d2)
            delta = ra + rb - dist
            if delta > -self.reach and dist > 0:
                inr = 1
                n = d * (1.0 / dist)
                wb = zero
                if ti.static(self.rotation):
                    wb = self.wp[b]
                vrel = va - self.vp[b] - (ra * wa + rb * wb).cross(n)
                c = self._contact(delta, n, ra * rb / (ra + rb), 1.0 / (self.inv_m[a] + self.inv_m[b]), ra, vrel,
                                  wa, wa - wb, Ia, self.mat[a], self.mat[b], 0)
                h = s.hist[k]
                if ti.static(sides):
                    c, h, tb = self.model.evaluate_pair(c, h, rb, 0.4 * self.m[b] * rb * rb, wb)
                else:
                    c, h = self.model.evaluate(c, h)
                s.hist[k] = h
        return inr, c, tb

    @ti.func
    def _pair_forces(self, a, s: ti.template()):
        """Full list: the force [N] and torque [N m] on ``a`` from every partner in its row."""
        xa, va, ra, wa, Ia = self._own_state(a)
        F = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        T = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        for k in range(self.nb_start[a], self.nb_start[a + 1]):
            inr, c, _ = self._pair_contact(a, s, k, xa, va, ra, wa, Ia, False)
            if inr:
                F += c.fn * c.n + c.ft
                T += (-ra * c.n).cross(c.ft) + c.torque
            if ti.static(self.has_history):
                # the history is cleared once, on the in -> out transition (``in_contact``)
                if inr:
                    s.in_contact[k] = ti.cast(1, ti.i8)
                elif s.in_contact[k] != 0:
                    s.hist[k] = ti.Vector([0.0] * self.H, dt=self.real)
                    s.in_contact[k] = ti.cast(0, ti.i8)
        return F, T

    @ti.func
    def _half_eval(self, a, s: ti.template()):
        """Half list: evaluate every pair of ``a``'s row once; the force and torque on ``a`` are added to
        ``fs[a]``/``ts[a]``, the reactions to the partner's (none to a fixed partner). Plain loads and
        stores: the callers guarantee that no other thread writes the same particles meanwhile (coloured
        chunks), or use atomics (``atomic_reactions``)."""
        xa, va, ra, wa, Ia = self._own_state(a)
        Fo = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        To = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        for k in range(self.nb_start[a], self.nb_start[a + 1]):
            inr, c, tb = self._pair_contact(a, s, k, xa, va, ra, wa, Ia, ti.static(self.per_side))
            if inr:
                Fc = c.fn * c.n + c.ft
                Mc = c.n.cross(c.ft)
                Fo += Fc
                Tb = -Mc
                To -= ra * Mc
                if ti.static(self.pair_torque):
                    To += c.torque
                b = s.j[k]
                if self.fixed[b] == 0:
                    Tb = -self.r[b] * Mc
                    if ti.static(self.per_side):
                        Tb += tb                    # the partner's own side of the terms' torque
                    elif ti.static(self.pair_torque):
                        Tb -= c.torque
                    if ti.static(self.atomic_reactions):
                        ti.atomic_add(self.fs[b], -Fc)
                        ti.atomic_add(self.ts[b], Tb)
                    else:
                        self.fs[b] = self.fs[b] - Fc
                        self.ts[b] = self.ts[b] + Tb
                s.in_contact[k] = ti.cast(1, ti.i8)
            elif s.in_contact[k] != 0:
                if ti.static(self.has_history):
                    s.hist[k] = ti.Vector([0.0] * self.H, dt=self.real)
                s.in_contact[k] = ti.cast(0, ti.i8)
        if ti.static(self.atomic_reactions):
            ti.atomic_add(self.fs[a], Fo)
            ti.atomic_add(self.ts[a], To)
        else:
            self.fs[a] = self.fs[a] + Fo
            self.ts[a] = self.ts[a] + To

    @ti.func
    def _half_chunk(self, s: ti.template(), c, n):
        """Half list: the rows of chunk ``c`` (of ``nchunk``) of the particle order, in order."""
        nc = self.nchunk[None]
        for a in range(c * n // nc, (c + 1) * n // nc):
            if self.fixed[a] == 0:
                self._half_eval(a, s)

    @ti.func
    def _half_serial(self, s: ti.template(), n, top: ti.template()):
        """Half list, one thread: the chunks in the order of the coloured pass (even, then odd), so that
        the sums are the same as with several threads (``top``: called outside any loop)."""
        if ti.static(top):
            ti.loop_config(serialize=True)
        for ph in range(2):
            for cc in range(self.nchunk[None] // 2):
                self._half_chunk(s, 2 * cc + ph, n)

    @ti.kernel
    def k_contacts(self, s: ti.template(), out_i: ti.types.ndarray(), out_j: ti.types.ndarray(),
                   out_d: ti.types.ndarray(), out_n: ti.types.ndarray(), out_fn: ti.types.ndarray(),
                   out_ft: ti.types.ndarray(), out_flag: ti.types.ndarray()):
        """Every list entry evaluated for output, without changing a history: row, partner, overlap
        [m], unit normal (partner to row particle), normal force [N], tangential force [N] and the flag
        (bit 0 touching, bit 1 bond)."""
        n = self.n_particles[None]
        for a in range(n):
            wa = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
            if ti.static(self.rotation):
                wa = self.w[a]
            Ia = 0.4 * self.m[a] * self.r[a] ** 2
            for k in range(self.nb_start[a], self.nb_start[a + 1]):
                b = s.j[k]
                d = self.min_image(self.x[a] - self.x[b])
                dist = d.norm()
                delta = self.r[a] + self.r[b] - dist
                out_i[k] = a
                out_j[k] = b
                out_d[k] = delta
                out_flag[k] = 0
                if delta > -self.reach and dist > 0:
                    nrm = d / dist
                    wb = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
                    if ti.static(self.rotation):
                        wb = self.w[b]
                    vrel = self.v[a] - self.v[b] - (self.r[a] * wa + self.r[b] * wb).cross(nrm)
                    c = self._contact(delta, nrm, self.r[a] * self.r[b] / (self.r[a] + self.r[b]),
                                      1.0 / (self.inv_m[a] + self.inv_m[b]), self.r[a], vrel, wa, wa - wb,
                                      Ia, self.mat[a], self.mat[b], 0)
                    c.dt = 0.0
                    c, h = self.model.evaluate(c, s.hist[k])
                    for q in ti.static(range(3)):
                        out_n[k, q] = nrm[q]
                        out_ft[k, q] = c.ft[q]
                    out_fn[k] = c.fn
                    out_flag[k] = c.touch + 2 * c.bond
