"""Particle store: the per-particle state as a structure of arrays with a capacity and a count.

Owns the particle fields (position ``x`` [m], velocity ``v`` [m/s], predicted velocities ``vp``/``wp``,
angular velocity ``w`` [rad/s], force ``f`` [N], torque ``tq`` [N m], reference position ``x_ref`` [m]
of the displacement test, radius ``r`` [m], mass ``m`` [kg], inverse mass and moment of inertia,
material index ``mat``, particle id ``pid``, and ``fixed``: 0 mobile, 1 fixed by the user, 2 asleep;
any non-zero flag makes the particle *rowless*: no neighbour row, no force evaluation, no kick), the
particle count ``n_particles`` (the first ``n_particles[None]`` of ``N`` slots are live), and the
permutation of the whole state into the cell order at a rebuild (walls' and meshes' histories with it).
"""
import taichi as ti

__all__ = ["ParticleStore"]


class ParticleStore:
    """Mixin of :class:`~taichidem.engine.Engine`: particle fields, count and permutation."""

    def _init_particle_fields(self):
        N, real = self.N, self.real
        self.x = ti.Vector.field(3, real, N)
        self.v = ti.Vector.field(3, real, N)
        self.vp = ti.Vector.field(3, real, N)   # predicted v(t+dt) used by velocity-dependent forces
        self.wp = ti.Vector.field(3, real, N)
        self.w = ti.Vector.field(3, real, N)
        self.f = ti.Vector.field(3, real, N)
        self.tq = ti.Vector.field(3, real, N)
        self.x_ref = ti.Vector.field(3, real, N)
        self.r = ti.field(real, N)
        self.m = ti.field(real, N)
        self.inv_m = ti.field(real, N)
        self.inv_I = ti.field(real, N)
        self.mat = ti.field(ti.i32, N)
        self.pid = ti.field(ti.i32, N)
        self.fixed = ti.field(ti.i32, N)

    def _init_count(self):
        #: the number of live particles (slots 0..n-1)
        self.n_particles = ti.field(ti.i32, ())

    def _init_permutation_temporaries(self):
        N, real = self.N, self.real
        self._vec_fields = [self.x, self.v, self.w, self.f, self.tq, self.vp, self.wp]
        self._real_fields = [self.r, self.m, self.inv_m, self.inv_I]
        self._int_fields = [self.mat, self.pid, self.fixed]
        self._vec_tmp = [ti.Vector.field(3, real, N) for _ in self._vec_fields]
        self._real_tmp = [ti.field(real, N) for _ in self._real_fields]
        self._int_tmp = [ti.field(ti.i32, N) for _ in self._int_fields]

    @ti.func
    def _own_state(self, a):
        """Particle ``a``'s position [m], predicted velocity [m/s], radius [m], predicted angular velocity
        [rad/s] (zero without rotation) and moment of inertia [kg m^2], for its pair and wall loops."""
        xa, va, ra = self.x[a], self.vp[a], self.r[a]
        wa = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        if ti.static(self.rotation):
            wa = self.wp[a]
        return xa, va, ra, wa, 0.4 * self.m[a] * ra * ra

    @ti.func
    def _permute_out(self, a):
        """First half of the permutation: particle ``perm[a]``'s state (walls' and meshes' histories
        included) into the temporaries at ``a``."""
        p = self.perm[a]
        for q in ti.static(range(len(self._vec_fields))):
            self._vec_tmp[q][a] = self._vec_fields[q][p]
        for q in ti.static(range(len(self._real_fields))):
            self._real_tmp[q][a] = self._real_fields[q][p]
        for q in ti.static(range(len(self._int_fields))):
            self._int_tmp[q][a] = self._int_fields[q][p]
        for k in range(self.n_wslots):
            self.whist_tmp[a, k] = self.whist[p, k]
        for msh in ti.static(self.meshes):
            msh.cnt_old[a] = msh.cnt[p]
            for k in range(msh.cnt[p]):
                msh.cand_old[a, k] = msh.cand[p, k]
                msh.hist_old[a, k] = msh.hist[p, k]

    @ti.func
    def _permute_back(self, a):
        """Second half of the permutation: the temporaries at ``a`` back into the state, and the
        reference position of the displacement test."""
        for msh in ti.static(self.meshes):
            msh.cnt[a] = msh.cnt_old[a]
            for k in range(msh.cnt_old[a]):
                msh.cand[a, k] = msh.cand_old[a, k]
                msh.hist[a, k] = msh.hist_old[a, k]
        for q in ti.static(range(len(self._vec_fields))):
            self._vec_fields[q][a] = self._vec_tmp[q][a]
        for q in ti.static(range(len(self._real_fields))):
            self._real_fields[q][a] = self._real_tmp[q][a]
        for q in ti.static(range(len(self._int_fields))):
            self._int_fields[q][a] = self._int_tmp[q][a]
        for k in range(self.n_wslots):
            self.whist[a, k] = self.whist_tmp[a, k]
        self.x_ref[a] = self.x[a]

    @ti.kernel
    def k_permute(self):
        """Reorder every particle array by ``perm`` (the cell order of :meth:`CellGrid.k_sort`)."""
        n = self.n_particles[None]
        ti.loop_config(serialize=self.serialize_all)
        for a in range(n):
            self._permute_out(a)
        ti.loop_config(serialize=self.serialize_all)
        for a in range(n):
            self._permute_back(a)

    @ti.kernel
    def k_energy(self) -> ti.f64:
        """Translational plus rotational kinetic energy [J] of the mobile particles."""
        e = 0.0
        ti.loop_config(serialize=self.serialize_light)
        for a in range(self.n_particles[None]):
            if self.fixed[a] == 0:
                e += 0.5 * self.m[a] * self.v[a].norm_sqr()
                if ti.static(self.rotation):
                    e += 0.5 * self.w[a].norm_sqr() / self.inv_I[a]
        return e
