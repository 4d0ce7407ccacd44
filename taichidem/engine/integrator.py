"""Integrator: velocity Verlet in half kicks, the drift and the displacement test of the Verlet list.

Owns the time step ``dt`` [s], gravity, the largest displacement since the last build ``maxdisp`` [m]
(float32 in both precisions, rounded up, so that the rebuild test stays conservative), and per particle
the sum of its forces (:meth:`Integrator._forces_of`: pair sums, walls, body forces, gravity), the
closing half kick and, inside a block, the next opening half kick and drift
(:meth:`Integrator._kick_with`, :meth:`Integrator._drift_with`; Verlet, 1967). Two half kicks, never one
full kick, so that a block boundary does not change the arithmetic: restarts and trigger splits are
bit for bit.
"""
import taichi as ti

__all__ = ["Integrator"]


class Integrator:
    """Mixin of :class:`~taichidem.engine.Engine`: forces per particle, kicks and drifts."""

    def _init_displacement(self):
        self.maxdisp = ti.field(ti.f32, ())

    @ti.func
    def _forces_of(self, a, s: ti.template(), pose_index, g):
        """Total force [N] (gravity ``g`` [m/s^2] included) and torque [N m] on particle ``a``, not
        stored."""
        F = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        T = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        if ti.static(self.half):
            # the sums of this step's pair pass; cleared for the next one
            F, T = self.fs[a], self.ts[a]
            self.fs[a] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
            self.ts[a] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        else:
            F, T = self._pair_forces(a, s)
        if ti.static(self.nw > 0):
            Fw, Tw = self._wall_forces(a, pose_index)
            F += Fw
            T += Tw
        for bf in ti.static(self.body_forces):
            F += bf.force(self, a)
        return F + self.m[a] * g, T

    @ti.func
    def _particle_forces(self, a, s: ti.template(), pose_index, g):
        F, T = self._forces_of(a, s, pose_index, g)
        self.f[a] = F
        self.tq[a] = T

    @ti.func
    def _finish(self, a, s: ti.template(), pose_index, g, dt, kick, drift):
        """The rest of particle ``a``'s step once its pair sums are complete: walls, body forces and
        gravity, f/tq stored at a block's last step (or without a kick), the kick and the drift."""
        F, T = self._forces_of(a, s, pose_index, g)
        if not (kick > 0 and drift != 0):
            self.f[a] = F
            self.tq[a] = T
        if kick > 0:
            self._kick_with(a, dt, drift, F, T)

    @ti.func
    def _half_chunk_finish(self, s: ti.template(), c, n, pose_index, g, dt, kick, drift):
        """An odd chunk of the coloured pass: each particle's pairs, then at once the rest of its step.
        Its sums are complete then: its owners lie at most ``span`` before it, in this chunk (done) or in
        the even one before (the first colour). Moving it early is safe: only owners read a partner's
        state, and all of its owners are done; its own partners lie ahead (not yet moved)."""
        nc = self.nchunk[None]
        for a in range(c * n // nc, (c + 1) * n // nc):
            if self.fixed[a] == 0:
                self._half_eval(a, s)
                self._finish(a, s, pose_index, g, dt, kick, drift)

    @ti.func
    def _chunk_finish(self, s: ti.template(), c, n, pose_index, g, dt, kick, drift):
        """The rest of the step (:meth:`_finish`) for the particles of chunk ``c`` of the coloured pass."""
        nc = self.nchunk[None]
        for a in range(c * n // nc, (c + 1) * n // nc):
            if self.fixed[a] == 0:
                self._finish(a, s, pose_index, g, dt, kick, drift)

    @ti.func
    def _kick(self, a, dt, drift):
        self._kick_with(a, dt, drift, self.f[a], self.tq[a])

    @ti.func
    def _kick_with(self, a, dt, drift, F, T):
        # closing half kick; when the block goes on, the next opening half kick and the drift follow. Two
        # separate half kicks (never one full kick) keep the arithmetic identical whether or not a block
        # boundary falls here, so restarts and trigger splits are bit-for-bit. F [N], T [N m]: the
        # particle's force and torque (equal to f[a], tq[a] when stored)
        # (written as x = x + ..., not x += ...: inside k_block_threaded's task, where ``a`` is not the
        # loop index, Taichi compiles a += on a field to a float compare-and-swap loop)
        self.v[a] = self.v[a] + 0.5 * dt * F * self.inv_m[a]
        if ti.static(self.rotation):
            self.w[a] = self.w[a] + 0.5 * dt * T * self.inv_I[a]
        if drift:
            self.v[a] = self.v[a] + 0.5 * dt * F * self.inv_m[a]
            if ti.static(self.rotation):
                self.w[a] = self.w[a] + 0.5 * dt * T * self.inv_I[a]
            self._drift_with(a, dt, F, T)

    @ti.func
    def _drift(self, a, dt):
        self._drift_with(a, dt, self.f[a], self.tq[a])

    @ti.func
    def _drift_with(self, a, dt, F, T):
        # second-order prediction of the synchronous velocity at the new positions
        self.vp[a] = self.v[a] + 0.5 * dt * F * self.inv_m[a]
        if ti.static(self.rotation):
            self.wp[a] = self.w[a] + 0.5 * dt * T * self.inv_I[a]
        xn = self.x[a] + dt * self.v[a]
        for ax in ti.static(range(3)):
            if ti.static(self.periodic[ax]):
                L = ti.static(self.L[ax])
                lo = ti.static(self.lo[ax])
                xn[ax] = xn[ax] - L * ti.floor((xn[ax] - lo) / L)
        self.x[a] = xn
        disp = ti.cast(self.min_image(xn - self.x_ref[a]).norm() * (1.0 + 1e-6), ti.f32)
        # read first: most particles are below the running maximum, and an atomic max on the CPU is a
        # compare-and-swap that writes the shared cache line even then
        if disp > self.maxdisp[None]:
            ti.atomic_max(self.maxdisp[None], disp)

    @ti.kernel
    def k_kick_drift(self):
        """The opening half kick and the drift of a block's first step."""
        n = self.n_particles[None]
        dt = self.dt[None]
        ti.loop_config(serialize=self.serialize_light)
        for a in range(n):
            if self.fixed[a] == 0:
                self.v[a] += 0.5 * dt * self.f[a] * self.inv_m[a]
                if ti.static(self.rotation):
                    self.w[a] += 0.5 * dt * self.tq[a] * self.inv_I[a]
                self._drift(a, dt)
