"""Block drivers: the kernels that advance the state, one step or a block of steps per launch.

* :meth:`BlockDrivers.k_step`: one step, parallel loops (every backend; on the CPU the path of the full
  list with several threads, or of the half list with ``EngineOptions.threaded_blocks`` off).
* :meth:`BlockDrivers.k_block_serial`: the steps of a block up to the next needed rebuild in one serial
  launch (small scenes, one CPU thread).
* :meth:`BlockDrivers.k_block_threaded`: the same on several CPU threads for the coloured half list,
  one persistent task per thread meeting at spin barriers (see :mod:`.scheduling`).

All three run the same arithmetic in the same order for each particle and make the same rebuild
decisions, so they give the same trajectories bit for bit. A block starts with
:meth:`Integrator.k_kick_drift`; every step then evaluates the forces at pose index ``pose_index`` of the
block and kicks (closing half kick, and inside the block the next opening half kick and drift).
"""
import taichi as ti

__all__ = ["BlockDrivers"]


class BlockDrivers:
    """Mixin of :class:`~taichidem.engine.Engine`: the per-step and per-block kernels."""

    @ti.kernel
    def k_step(self, s: ti.template(), pose_index: ti.i32, kick: ti.i32, drift: ti.i32):
        """One step at pose ``pose_index`` of the block: forces, then (``kick`` 1) the closing half kick
        and (``drift`` 1) the next opening half kick and drift."""
        n = self.n_particles[None]
        dt = self.dt[None]
        g = ti.Vector(self.gravity, dt=self.real)
        self._zero_reactions()
        if ti.static(self.half):
            if ti.static(self.atomic_reactions):
                for a in range(n):
                    if self.fixed[a] == 0:
                        self._half_eval(a, s)
            elif ti.static(self.serialize_all):
                self._half_serial(s, n, True)
            else:
                # two colours: the even chunks, then the odd ones. A chunk writes only into itself
                # and the next one (k_span), so chunks of one colour never touch the same particle.
                # The CPU backend gives each thread one block of at least 512 iterations: the first
                # iteration of each block takes one chunk (any schedule is safe, this one is parallel)
                for ph in ti.static(range(2)):
                    for i in range(ti.static(self.cmax // 2 * 512)):
                        if i % 512 == 0:
                            c = 2 * (i // 512) + ph
                            if c < self.nchunk[None]:
                                if ti.static(ph == 0):
                                    self._half_chunk(s, c, n)
                                else:
                                    self._half_chunk_finish(s, c, n, pose_index, g, dt, kick, drift)
                                    # the even chunk after it (cyclically) is complete now: its
                                    # owners lie in it or in this chunk. No other thread reads it
                                    # in this pass (rows read only partners ahead), so it moves
                                    # here and the step needs no third pass
                                    self._chunk_finish(s, (c + 1) % self.nchunk[None], n, pose_index, g,
                                                       dt, kick, drift)
            # with atomics or on one thread: the rest of each particle's step in a loop of its own. Inside
            # a block (kick and drift) nothing reads f and tq before the next step overwrites them, so
            # they are stored only at the block's last step (and without a kick). (The coloured pass
            # finished every particle in its passes.)
            if ti.static(self.atomic_reactions or self.serialize_all):
                ti.loop_config(serialize=self.serialize_all)
                for a in range(n):
                    if self.fixed[a] == 0:
                        self._finish(a, s, pose_index, g, dt, kick, drift)
        else:
            ti.loop_config(serialize=self.serialize_all)
            for a in range(n):
                if self.fixed[a] == 0:
                    self._particle_forces(a, s, pose_index, g)
            ti.loop_config(serialize=self.serialize_light)
            for a in range(n):
                if kick > 0 and self.fixed[a] == 0:
                    self._kick(a, dt, drift)

    @ti.kernel
    def k_block_serial(self, s: ti.template(), s0: ti.i32, kk: ti.i32, half_skin: ti.f64,
                       skin: ti.f64) -> ti.i32:
        """Steps s0..kk of a block in one launch, serially (for small scenes, where launching one
        parallel kernel per step costs more than the step). Returns the step at which a neighbour
        rebuild is needed (largest displacement above ``half_skin`` [m], or that displacement plus the
        mesh-wall motion ``mesh_motion[step]`` above ``skin`` [m]: the test of the per-step path), or
        kk + 1 when the block is done. Same arithmetic as :meth:`k_step`. ``s0 = kk = 0`` (with infinite
        skins) computes and stores the forces at t = 0 without a kick."""
        n = self.n_particles[None]
        dt = self.dt[None]
        g = ti.Vector(self.gravity, dt=self.real)
        stop = kk + 1
        ti.loop_config(serialize=True)
        for it in range(kk - s0 + 1):
            pose_index = s0 + it
            if stop == kk + 1:
                md = ti.cast(self.maxdisp[None], ti.f64)
                if md > half_skin or md + self.mesh_motion[pose_index] > skin:
                    stop = pose_index
                else:
                    self._zero_reactions()
                    if ti.static(self.half):
                        self._half_serial(s, n, False)
                    for a in range(n):
                        if self.fixed[a] == 0:
                            self._particle_forces(a, s, pose_index, g)
                    if pose_index > 0:                # (step 0: the forces at t = 0 only)
                        for a in range(n):
                            if self.fixed[a] == 0:
                                self._kick(a, dt, pose_index < kk)
        return stop

    @ti.kernel
    def k_block_threaded(self, s: ti.template(), s0: ti.i32, kk: ti.i32, half_skin: ti.f64,
                         skin: ti.f64) -> ti.i32:
        """:meth:`k_block_serial` on several CPU threads (coloured half list): steps s0..kk of a block in
        one launch, same arithmetic and same rebuild test, same return value. One task per thread runs
        the whole block; per step the even chunks (phase 0), then the odd chunks, each followed by the
        even chunk after it (phase 1, :meth:`k_step`). The threads claim a phase's chunks with an atomic
        counter and wait (spinning) until all of them are done, so a thread that the pool starts late,
        or never, only leaves more chunks to the others: no deadlock, whatever the pool does. All drifts
        (the writes of ``maxdisp``) fall in phase 1; the thread that completes a step's phase 1 decides
        whether the next step runs, and every thread reads that one decision."""
        n = self.n_particles[None]
        dt = self.dt[None]
        g = ti.Vector(self.gravity, dt=self.real)
        ti.loop_config(serialize=True)
        for q in range(2 * (kk - s0 + 1)):
            self.ph_claim[q] = 0
            self.ph_done[q] = 0
            self.ph_flag[q] = 0
        md0 = ti.cast(self.maxdisp[None], ti.f64)
        self.stop_at[None] = kk + 1
        if md0 > half_skin or md0 + self.mesh_motion[s0] > skin:
            self.stop_at[None] = s0
        for i in range(ti.static(self.nthr * 512)):
            # iteration 512 t starts task t; which pool thread runs which task (and when) does not
            # matter, since the chunks are claimed
            if i % 512 == 0:
                m = self.nchunk[None] // 2
                it = s0
                go = self.stop_at[None] > s0
                while go and it <= kk:
                    drift = ti.select(it < kk, 1, 0)
                    # phase 0: the even chunks' pairs; phase 1: each odd chunk's pairs and the rest of
                    # its particles' steps, then the rest of the steps of the even chunk after it. One
                    # runtime loop for both phases, so that the pair and wall laws are compiled once
                    for ph in range(2):
                        q = 2 * (it - s0) + ph
                        while True:
                            w = ti.atomic_add(self.ph_claim[q], 1)
                            if w >= m:
                                break
                            if ph == 0 and w == 0:
                                for wi in range(self.wforce.shape[0]):
                                    self.wforce[wi] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
                                    self.wtorque[wi] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
                            c = 2 * w + ph
                            lo1 = c * n // (2 * m)
                            len1 = (c + 1) * n // (2 * m) - lo1
                            lo2, len2 = 0, 0
                            if ph == 1:
                                c2 = (c + 1) % (2 * m)
                                lo2 = c2 * n // (2 * m)
                                len2 = (c2 + 1) * n // (2 * m) - lo2
                            for jj in range(len1 + len2):
                                a = lo1 + jj
                                if jj >= len1:
                                    a = lo2 + jj - len1
                                if self.fixed[a] == 0:
                                    if jj < len1:
                                        self._half_eval(a, s)
                                    if ph == 1:
                                        self._finish(a, s, it, g, dt, 1, drift)
                            d = ti.atomic_add(self.ph_done[q], 1)
                            if ph == 1 and d == m - 1:
                                # the last chunk of the step: every drift is done, maxdisp is final
                                f = 1
                                if it < kk:
                                    md = ti.cast(self.maxdisp[None], ti.f64)
                                    if md > half_skin or md + self.mesh_motion[it + 1] > skin:
                                        f = 2
                                ti.atomic_add(self.ph_flag[q], f)
                        if ph == 0:
                            while ti.atomic_add(self.ph_done[q], 0) < m:
                                pass
                        else:
                            f = ti.atomic_add(self.ph_flag[q], 0)
                            while f == 0:
                                f = ti.atomic_add(self.ph_flag[q], 0)
                            if f == 2:
                                go = False
                    it += 1
                if i == 0 and self.stop_at[None] > s0:
                    self.stop_at[None] = it
        return self.stop_at[None]
