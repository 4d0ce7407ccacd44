"""CPU thread scheduling: which loops run inline, how work is split over threads, which path runs.

The CPU backend hands every parallel loop to its thread pool and waits, whatever the loop's size, and
splits a range-for into one fixed block of at least 512 iterations per thread. So:

* ``serialize_all``: with one thread every loop runs inline; ``serialize_light``: with more, the light
  loops (copies, the kick) do below ``EngineOptions.serial_light_below`` particles.
* ``cmax``: the largest chunk count of the coloured half-list pass (four chunks per thread, at least
  eight, so that one and two threads add in the same order).
* Persistent tasks: :meth:`~.drivers.BlockDrivers.k_block_threaded` and :meth:`Scheduling.k_rebuild_threaded`
  run one task per thread for a whole block or rebuild; a phase's work items are claimed with an atomic
  counter and the threads spin until all are done, so a thread that the pool starts late, or never,
  only leaves more items to the others. Their counters get cache lines of their own (:meth:`_spacer`).
* :class:`PathChooser`: with several threads, block by block the faster of the serial block kernel
  and the parallel path (both give the same bits).
"""

import enum
import math

import taichi as ti

__all__ = ["Scheduling", "PathChooser", "BlockPath"]


class BlockPath(str, enum.Enum):
    """The kernel path of a block of steps on a multi-threaded CPU."""
    SERIAL = "serial"       #: ``Engine.k_block_serial``
    PARALLEL = "parallel"   #: ``Engine.k_block_threaded``, or one parallel ``Engine.k_step`` per step


class Scheduling:
    """Mixin of :class:`~taichidem.engine.Engine`: thread-scheduling flags, phase counters, the
    one-launch rebuild."""

    RB_PHASES = 10
    RB_BLOCK = 256

    def _init_scheduling(self):
        from .. import runtime
        o = self.options
        cpu = runtime.arch_name() == "cpu"
        one = runtime.cpu_threads() == 1
        par = o.parallel_rebuild
        self.parallel_rebuild = bool((not cpu) if par is None else par)
        ha = o.half_list_atomics
        self.atomic_reactions = bool((not cpu) if ha is None else ha)
        self.cmax = 2 * max(4, 2 * runtime.cpu_threads() if cpu else 1)
        self.serialize_all = bool(cpu and one)
        self.nthr = int(runtime.cpu_threads()) if cpu else 1
        self.threaded_blocks = bool(o.threaded_blocks and cpu and not one and self.half
                                    and not self.atomic_reactions)
        self.serialize_light = bool(cpu and (one or self.N < o.serial_light_below))
        fr = o.threaded_rebuild
        self.threaded_rebuild = bool(self.threaded_blocks
                                     and (self.N >= o.threaded_rebuild_min if fr is None else fr))

    def _spacer(self):
        """A 128-byte field (Taichi lays out the fields in declaration order, so it separates its
        neighbours): the fields written by atomics from several threads at once (``maxdisp``, the wall
        reactions, the phase counters of :meth:`k_block_threaded`) get cache lines of their own, away
        from the scalars that every contact reads (``dt``, ``n_particles``)."""
        self._spacers.append(ti.field(ti.f64, 16))

    def _init_block_phase_fields(self):
        # per phase of a block of k_block_threaded: chunks claimed (claim), chunks done (done), and after
        # the odd phase the rebuild decision for the next step (flag: 1 go on, 2 stop)
        if self.threaded_blocks:
            nph = 2 * self.pose_block + 2
            self._spacer()
            self.ph_claim = ti.field(ti.i32, nph)
            self._spacer()
            self.ph_done = ti.field(ti.i32, nph)
            self._spacer()
            self.ph_flag = ti.field(ti.i32, nph)
            self._spacer()
            self.stop_at = ti.field(ti.i32, ())
            self._spacer()

    def _init_rebuild_phase_fields(self):
        # k_rebuild_threaded: per phase the blocks claimed and done; ok = 0 when the rows outgrow the
        # store (the fill is left to k_fill on a larger one); keep = particles kept
        if self.threaded_rebuild:
            self._spacer()
            self.rb_claim = ti.field(ti.i32, self.RB_PHASES)
            self._spacer()
            self.rb_done = ti.field(ti.i32, self.RB_PHASES)
            self._spacer()
            self.rb_ok = ti.field(ti.i32, ())
            self.rb_keep = ti.field(ti.i32, ())
            self._spacer()

    @ti.kernel
    def k_rebuild_threaded(self, s: ti.template()) -> ti.i32:
        """The neighbour rebuild (:meth:`k_save_old`, :meth:`k_sort`, :meth:`k_permute`, the removal
        of the particles outside the box, :meth:`k_count`, :meth:`k_fill`, :meth:`k_span`) in one launch
        on several CPU threads, with the same results bit for bit: one task per thread runs ten phases;
        a phase's blocks of ``RB_BLOCK`` items are claimed with an atomic counter and the threads spin
        until all are done. The serial phases (counting sort, prefix sums) are one block. Returns 1, or
        0 when the rows outgrow the store: then the fill and the span are left undone (the caller
        continues with a larger store, as after :meth:`k_count`)."""
        ti.loop_config(serialize=True)
        for q in range(ti.static(self.RB_PHASES)):
            self.rb_claim[q] = 0
            self.rb_done[q] = 0
        self.rb_ok[None] = 1
        # read once here, not per phase: a thread that the pool starts late must size every phase as
        # the others did, and phase 6 rewrites nb_start
        n0 = self.n_particles[None]
        nb = self.n_built[None]
        la = ti.max(n0, nb) + 1                # phase 0: row starts, old entries, cells, particles
        le = self.nb_start[nb]
        B = ti.static(self.RB_BLOCK)
        for i in range(ti.static(self.nthr * 512)):
            if i % 512 == 0:
                for ph in ti.static(range(self.RB_PHASES)):
                    n = self.n_particles[None]         # final after phase 4 (read by phases 5-9 only)
                    items = 1                          # serial phases: one block
                    if ti.static(ph == 0):
                        items = la + le + self.NC + 1 + n0
                    if ti.static(ph in (2, 3)):
                        items = n0
                    if ti.static(ph in (5, 7, 8)):
                        items = n
                    if ti.static(ph >= 7):
                        if self.rb_ok[None] == 0:
                            items = 0
                    nblk = items
                    if ti.static(ph in (0, 2, 3, 5, 7, 8)):
                        nblk = (items + B - 1) // B
                    while True:
                        w = ti.atomic_add(self.rb_claim[ph], 1)
                        if w >= nblk:
                            break
                        if ti.static(ph in (1, 4, 6, 9)):
                            if ti.static(ph == 1):
                                self._count_sort(n0)
                                self.rb_keep[None] = self.cell_start[self.NC]
                            if ti.static(ph == 4):
                                self.n_particles[None] = self.rb_keep[None]
                                nr = 0
                                for a in range(self.rb_keep[None]):
                                    if self.fixed[a] != 0:
                                        nr += 1
                                self.n_rowless[None] = nr
                            if ti.static(ph == 6):
                                acc = self._rows_serial(n)
                                self.span[None] = 0
                                if acc > ti.static(s.capacity):
                                    self.rb_ok[None] = 0
                            if ti.static(ph == 9):
                                if self.rb_ok[None] != 0:
                                    self.n_built[None] = n
                                    self.maxdisp[None] = ti.cast(0.0, ti.f32)
                                    self._set_nchunk(n)
                        else:
                            for t in range(w * B, ti.min((w + 1) * B, items)):
                                if ti.static(ph == 0):
                                    if t < la:
                                        self._save_old_start(t, nb)
                                    elif t < la + le:
                                        self._save_old_entry(s, t - la)
                                    elif t < la + le + self.NC + 1:
                                        self.cell_start[t - la - le] = 0
                                    else:
                                        self._cell_assign(t - la - le - self.NC - 1)
                                if ti.static(ph == 2):
                                    self._permute_out(t)
                                if ti.static(ph == 3):
                                    self._permute_back(t)
                                if ti.static(ph == 5):
                                    self._count_row(t, s)
                                if ti.static(ph == 7):
                                    self._fill_row(t, s)
                                if ti.static(ph == 8):
                                    self._span_row(t, s, n)
                        ti.atomic_add(self.rb_done[ph], 1)
                    while ti.atomic_add(self.rb_done[ph], 0) < nblk:
                        pass
        return self.rb_ok[None]


class PathChooser:
    """Chooses, block by block, between the serial block kernel (:attr:`BlockPath.SERIAL`) and the
    parallel path (:attr:`BlockPath.PARALLEL`: ``Engine.k_block_threaded`` with the half list, else one
    parallel ``k_step`` per step) on a multi-threaded CPU; pure bookkeeping of measured seconds per step.

    The first six blocks alternate (the first run of each path may compile and is not counted). Then the
    faster path runs, judged by the best of its last three blocks (the noise of a shared machine only
    slows a block down) against the other path's latest time. The other path is tried again after
    (r - 1) / ``overhead`` blocks of the faster one, r being how much slower its last trial was, so that
    the trials cost about ``overhead`` (5 %) of the run; at least ``first_interval`` (4: also the wait
    after a switch, or at the start) and at most ``long_interval`` (64) blocks. It is tried at once when
    the particle count has changed by a factor of two since the last trial (a heap leaving the plate, a
    pour). The first block after a switch or a trial replaces the older times of its path: they are
    from another phase of the run (the costs of the two paths change fast while a heap forms or
    spreads)."""

    def __init__(self, *, first_interval: int = 4, long_interval: int = 64, overhead: float = 0.05):
        self.times = {BlockPath.SERIAL: [], BlockPath.PARALLEL: []}
        self.blocks = 0
        self.first_interval, self.long_interval, self.overhead = first_interval, long_interval, overhead
        self.wait = first_interval
        self.since = 0
        self.trial_n = None
        self._trial = None
        self._last = None

    @staticmethod
    def _other(path: BlockPath) -> BlockPath:
        return BlockPath.PARALLEL if path is BlockPath.SERIAL else BlockPath.SERIAL

    def choose(self, n: int) -> BlockPath:
        """The path of the next block; ``n``: the particle count now."""
        b = self.blocks
        self.blocks += 1
        if b < 6:
            self.trial_n = n
            return BlockPath.SERIAL if b % 2 == 0 else BlockPath.PARALLEL
        best = self.best()
        self.since += 1
        moved = self.trial_n is not None and not (0.5 * self.trial_n <= n <= 2.0 * self.trial_n)
        if self.since > self.wait or moved:
            self.since, self.trial_n, self._trial = 0, n, self._other(best)
            return self._other(best)
        self._trial = None
        return best

    def best(self) -> BlockPath:
        """The path with the lower best time (the serial one on a tie)."""
        t = {p: min(v) if v else 0.0 for p, v in self.times.items()}
        return BlockPath.SERIAL if t[BlockPath.SERIAL] <= t[BlockPath.PARALLEL] else BlockPath.PARALLEL

    def record(self, path: BlockPath, seconds_per_step: float, counted: bool = True) -> None:
        """The measured time [s per step] of the block just run on ``path`` (``counted`` False: it
        compiled)."""
        path = BlockPath(path)
        trial, self._trial = self._trial, None
        last, self._last = self._last, path
        if not counted:
            return
        if self.blocks > 6 and path != last:
            # the first block after a switch or a trial: the path's older times are from another phase
            self.times[path] = [seconds_per_step]
        else:
            self.times[path] = (self.times[path] + [seconds_per_step])[-3:]
        if trial is not None and trial == path:
            other = self.times[self._other(path)]
            r = seconds_per_step / min(other) if other else 1.0
            # a trial r times slower costs r - 1 blocks: one every (r - 1) / overhead blocks
            self.wait = int(min(self.long_interval, max(self.first_interval, math.ceil((r - 1.0) / self.overhead))))
