"""The Taichi engine: particle fields, neighbour search, contact evaluation and velocity Verlet.

One engine instance is compiled for one scene layout (materials, walls, contact-model terms, periodic
axes): everything a scene does not use is excluded at compile time with ``ti.static``. Coefficients
(contact tables, wall poses) live in fields and change without recompilation.

Data layout: structure of arrays with a capacity and a count. Neighbours are a full (both directions)
CSR list with a Verlet skin, rebuilt when the largest displacement since the last build exceeds half the
skin. Particles are re-sorted by cell at every rebuild (counting sort; serial scans on the CPU path).
Forces are gathered per particle (no float atomics), so runs are deterministic on the CPU. With the pair
buffer (models whose terms are all pair-symmetric, e.g. Hertz-Mindlin) each row lists first the entries
the particle owns (partner index greater): pass 1 evaluates each owned pair once and writes its result
into the partner's entry, pass 2 gathers the partner's own row (forces exactly antisymmetric, each pair
evaluated once), fused with the kick. Otherwise (rolling, twisting: torques differ by side) both halves
of a pair evaluate bit-identical arithmetic. Contact history is stored per list entry (with the pair
buffer only the owner's entry is current between syncs) and carried over by partner id at each rebuild.
"""

import math

import numpy as np
import taichi as ti

from .models.base import contact_type

__all__ = ["Engine", "NeighbourStore"]


@ti.data_oriented
class NeighbourStore:
    """CSR neighbour entries (current and previous build) with per-entry contact history.

    With the pair buffer (``pairbuf``), each row holds first the entries the particle owns (partner
    index greater, or a fixed partner without a row), then the others; ``mate[k]`` is the partner's
    entry of the same pair (-1 for a fixed partner). The owner evaluates the pair and writes, into the
    partner's (non-owned) entry, the pair force on the owner ``pf`` and ``pm = n x F_t`` (the torque on
    either side is ``-R pm``), so that the partner reads its own row sequentially. ``act``: on an owned
    entry, 1 if the pair was in range at the last evaluation (then the history may be non-zero; 0: it
    is zero); on a non-owned entry, the same flag copied by the owner (``pf``/``pm`` valid).
    The history of a non-owned entry is only brought up to date (mirrored from its mate) by
    :meth:`Engine.k_sync_hist`, before a rebuild, a contact report or a checkpoint. With rolling or
    twisting terms (``torque``), ``pt`` holds the terms' own torque on the owner (the partner gets
    minus it)."""

    def __init__(self, capacity: int, hsize: int, real, pairbuf: bool = False, torque: bool = False):
        self.capacity = int(capacity)
        self.j = ti.field(ti.i32, self.capacity)
        self.pid = ti.field(ti.i32, self.capacity)
        self.hist = ti.Vector.field(hsize, real, self.capacity)
        self.pid_old = ti.field(ti.i32, self.capacity)
        self.hist_old = ti.Vector.field(hsize, real, self.capacity)
        self.act_old = ti.field(ti.i8, self.capacity)     # act at the last rebuild: hist_old valid if != 0
        self.pairbuf = bool(pairbuf)
        self.act = ti.field(ti.i8, self.capacity)
        if self.pairbuf:
            self.pf = ti.Vector.field(3, real, self.capacity)
            self.pm = ti.Vector.field(3, real, self.capacity)
            self.mate = ti.field(ti.i32, self.capacity)
            if torque:
                self.pt = ti.Vector.field(3, real, self.capacity)   # the term torque on the owner


#: Neighbour-rebuild sort and prefix sums: ``None`` = parallel (atomic counting sort, block scan) on GPU
#: backends and serial on the CPU (a serial counting sort of 1e6 particles takes a few ms on one CPU
#: core but seconds on one GPU thread); ``True``/``False`` force a path (tests). Both paths give the
#: same permutation and lists bit for bit (within a cell, particles keep their index order).
PARALLEL_REBUILD = None
#: Pair buffer: rows of up to this many (at most 32) non-owned entries also keep their ``act`` flags as the
#: bits of one u32 (``Engine.act_mask``); longer rows are scanned flag by flag. -1: scan every row (tests).
MASK_BITS = 32
#: Half list on the CPU: the pass over the pairs runs in two colours of chunks of the particle order;
#: ``None`` = coloured chunks on the CPU and float atomics on GPU backends; ``True``/``False`` force the
#: atomics / the chunks (tests)
HALF_ATOMICS = None
#: Half list (coloured chunks) on several CPU threads: ``True`` (default) runs the parallel path's blocks
#: of steps in one launch each (``Engine.k_multi_par``), ``False`` launches ``k_step`` once per step
#: (tests compare the two)
PAR_BLOCKS = True
#: Neighbour rebuild on several CPU threads (with ``PAR_BLOCKS``): ``None`` (default) runs the whole
#: rebuild (save, sort, permutation, count, fill, span) in one launch of ``Engine.k_rebuild_par`` at
#: ``FUSED_REBUILD_MIN`` particles and more, the threads meeting at spin barriers between its phases;
#: ``True``/``False`` force it on/off (tests). Same lists, same permutation, bit for bit.
FUSED_REBUILD = None
FUSED_REBUILD_MIN = 4000
SCAN_BLOCK = 1024
#: CPU backend, several threads: the light loops (copies, the kick) run serialised below this capacity
#: [particles] (a parallel loop costs ~0.1-0.2 ms to hand over; a light loop takes ~2-15 ns a particle)
SERIAL_LIGHT_BELOW = 50_000
#: Partners per particle kept from the counting scan of a neighbour rebuild for the fill (4 bytes each;
#: a dense monodisperse bed has about 11 per particle with the default skin). Longer rows are scanned
#: twice, with the same result.
NB_CACHE = 24
#: Scan the three cells z-1, z, z+1 of a column as one range of the cell order when z is not periodic
#: (same partners, same order); ``False`` scans cell by cell (tests).
Z_COLUMN = True

@ti.data_oriented
class Engine:
    def __init__(self, *, capacity: int, real, model, walls, n_materials: int, lo, hi, periodic, gravity,
                 cell_size: float, cut_extra: float, reach: float, pose_block: int, body_forces=(),
                 mesh_bin_size: float = 1e-4, pair_buffer=None, static_walls=(), half_list=False):
        self.real = real
        self._spacers = []
        self.N = int(capacity)
        self.model = model
        self.walls = walls                      # list of (wall object, material index)
        self.wall_objs = [w for w, _ in walls]
        # walls without a motion: their pose is the identity at every step, so the forces skip the
        # transform (same arithmetic: R = I and t = v = omega = 0 exactly); Simulation checks that they
        # stay still
        sw = tuple(bool(b) for b in static_walls)
        self.wstatic = sw + (False,) * (len(walls) - len(sw))
        self.body_forces = tuple(body_forces)   # objects with @ti.func force(engine, a) -> vec3 [N]
        self.rotation = bool(model.needs_rotation)
        self.H = max(1, model.history_size)
        self.has_history = model.history_size > 0
        # pair buffer: each pair evaluated once (by its owner) and gathered with the opposite sign by
        # the partner; only for models whose terms are pair-symmetric (no per-side torque)
        # off by default: same-process A/B (benchmarks/results/throughput.md, session 4) on the blade
        # spreading scene (a rebuild every ~12 steps) it was 1.15-1.37x slower (f32 and f64, 1 and 2
        # threads); it pays only in static dense beds in float32 (0.77x the step time)
        if pair_buffer is None:
            pair_buffer = False
        if pair_buffer and not model.pair_symmetric:
            raise ValueError("Engine: pair_buffer=True needs a model whose terms are all pair-symmetric "
                             "(e.g. RollingConstantTorque is evaluated from both sides)")
        self.pairbuf = bool(pair_buffer)
        # half list: each pair is listed once, in the row of its owner, which evaluates it and adds the
        # reaction to the partner's accumulator directly (see k_step); pair-symmetric models only
        self.half = bool(half_list)
        if self.half and not model.pair_symmetric:
            raise ValueError("Engine: half_list=True needs a model whose terms are all pair-symmetric "
                             "(e.g. RollingConstantTorque is evaluated from both sides)")
        if self.half and self.pairbuf:
            raise ValueError("Engine: half_list=True and pair_buffer=True exclude each other")
        self.pair_torque = (self.pairbuf or self.half) and bool(model.applies_torque)
        self.parity = tuple(model.history_parity()) if (self.pairbuf or self.half) else ()
        self.lo = [float(v) for v in lo]
        self.hi = [float(v) for v in hi]
        self.L = [h - l for l, h in zip(self.lo, self.hi)]
        self.periodic = tuple(bool(p) for p in periodic)
        self.gravity = [float(g) for g in gravity]
        self.reach = float(reach)
        self.cut_extra = float(cut_extra)
        nc = [max(1, int(math.floor(Lk / cell_size))) for Lk in self.L]
        # keep the grid bounded in memory
        while nc[0] * nc[1] * nc[2] > 16_000_000:
            nc = [max(1, c // 2) for c in nc]
        self.nc = nc
        self.cs = [Lk / c for Lk, c in zip(self.L, nc)]
        self.NC = nc[0] * nc[1] * nc[2]
        offs = []
        for ax in range(3):
            if nc[ax] == 1:
                offs.append([0])
            elif nc[ax] == 2 and self.periodic[ax]:
                offs.append([0, 1])
            else:
                offs.append([-1, 0, 1])
        self.offs = offs
        # a non-periodic z axis of >= 3 cells: scan the three cells of a column as one range
        self.z_column = bool(Z_COLUMN) and (not self.periodic[2]) and nc[2] >= 3
        self.z_offs = [0] if self.z_column else offs[2]
        # the cell order: z innermost (the z-column ranges), then ax1, then ax0 outermost. The coloured
        # half-list pass cuts the particle order into chunks along ax0, so ax0 is where the work should
        # be even: a scene periodic in y only (a spreading strip: recoater and heap move along x) has
        # y outermost, so that every chunk holds its share of the heap; otherwise x
        self.ax0, self.ax1 = (1, 0) if (self.periodic[1] and not self.periodic[0]) else (0, 1)
        self.C = contact_type(real)
        self.KB = int(pose_block)
        N, v3 = self.N, ti.types.vector(3, real)
        self.v3 = v3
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
        self.cell = ti.field(ti.i32, N)
        self.perm = ti.field(ti.i32, N)
        self.nb_cnt = ti.field(ti.i32, N)
        self.nb_own = ti.field(ti.i32, N)      # owned entries at the start of each row (pair buffer)
        if self.pairbuf:
            # pair buffer: per particle, the sums over its owned pairs of F and of n x F_t (pass 1)
            self.f_own = ti.Vector.field(3, real, N)
            self.m_own = ti.Vector.field(3, real, N)
            # bit t: the t-th non-owned entry of the row is active (its act flag), for rows of up to
            # MASK_BITS non-owned entries; pass 2 then visits only the active entries: 0.48x its time on
            # the 50k dense bed, where 2 of every 3 entries are not touching (step 0.89x with 2 threads)
            self.act_mask = ti.field(ti.u32, N)
            if self.pair_torque:
                self.t_own = ti.Vector.field(3, real, N)
        if self.half:
            # half list: per particle, the sums of the pair forces [N] and torques [N m] of the current
            # pass (zero between steps: the kick reads and clears them)
            self.fs = ti.Vector.field(3, real, N)
            self.ts = ti.Vector.field(3, real, N)
        # half list: the largest forward distance (cyclic, in the particle order) from an owner to its
        # partner, and the number of chunks (even) of the coloured pair pass
        self.span = ti.field(ti.i32, ())
        self.nchunk = ti.field(ti.i32, ())
        self.n_rowless = ti.field(ti.i32, ())     # fixed or sleeping particles at the last count
        self.n_rowless[None] = 1                  # (k_fill of long rows reads it; set by k_count)
        self.nb_start = ti.field(ti.i32, N + 1)
        self.nb_start_old = ti.field(ti.i32, N + 1)
        # partners found by the counting scan, NB_CACHE per particle, so that the fill needs no second
        # scan of the cells (longer rows are scanned again)
        self.nb_cache = int(NB_CACHE)
        self.cand = ti.field(ti.i32, max(1, self.N * self.nb_cache))
        self.cell_start = ti.field(ti.i32, self.NC + 1)
        self.cell_cur = ti.field(ti.i32, self.NC + 1)
        from . import runtime
        par = PARALLEL_REBUILD
        self.parallel_rebuild = bool(runtime.arch_name() != "cpu" if par is None else par)
        # The CPU backend hands every parallel loop to its thread pool and waits, ~0.1-0.2 ms a loop on
        # this kind of machine, whatever the loop's size. With one thread that buys nothing, so every
        # loop runs inline (serialised); with more, so do the light loops (copies, the kick) of scenes
        # below SERIAL_LIGHT_BELOW particles, where the hand-over costs more than the loop.
        cpu = runtime.arch_name() == "cpu"
        one = runtime.cpu_threads() == 1
        ha = HALF_ATOMICS
        self.half_atomic = bool((not cpu) if ha is None else ha)
        # at most this many chunks (four per thread, at least eight, so that one and two threads add in
        # the same order): k_multi_par's threads claim them one by one, so more chunks even out the
        # work (a spreading heap: 0.6-0.85x the 2-thread step of four chunks, session 10)
        self.cmax = 2 * max(4, 2 * runtime.cpu_threads() if cpu else 1)
        self.serial_heavy = bool(cpu and one)
        # several CPU threads and the coloured half list: blocks of steps run in one launch of
        # k_multi_par, the threads meeting at spin barriers (one launch and no hand-over to the pool per
        # step). Per phase of the block: chunks claimed (claim), chunks done (done), and after the odd
        # phase the rebuild decision for the next step (flag: 1 go on, 2 stop)
        self.nthr = int(runtime.cpu_threads()) if cpu else 1
        self.par_blocks = bool(PAR_BLOCKS and cpu and not one and self.half and not self.half_atomic)
        self.serial_light = bool(cpu and (one or self.N < SERIAL_LIGHT_BELOW))
        self.scan_blk = ti.field(ti.i32, max(self.N, self.NC) // SCAN_BLOCK + 2)
        self.np_ = ti.field(ti.i32, ())
        self.n_built = ti.field(ti.i32, ())
        # float32 in both precisions: with a float64 atomic max in its parallel loop the f64 step kernel
        # took 14-17 ms per step at 50,000 particles on the CPU backend, with this one 9-12 ms
        # (benchmarks/results/scaling.md); the value is rounded up, so the rebuild test stays conservative
        self._spacer()
        self.maxdisp = ti.field(ti.f32, ())
        self._spacer()
        # per pose index of the block: bound [m] on the mesh-wall motion since the mesh candidate lists
        # were built (0 without moving meshes); the serial multi-step kernel's rebuild test reads it
        self.mesh_motion = ti.field(ti.f64, self.KB + 1)
        if self.par_blocks:
            self._spacer()
            self.ph_claim = ti.field(ti.i32, 2 * self.KB + 2)
            self._spacer()
            self.ph_done = ti.field(ti.i32, 2 * self.KB + 2)
            self._spacer()
            self.ph_flag = ti.field(ti.i32, 2 * self.KB + 2)
            self._spacer()
            self.stop_at = ti.field(ti.i32, ())
            self._spacer()
        self.total = ti.field(ti.i32, ())
        # one-launch rebuild (k_rebuild_par): per phase the blocks claimed and done; ok = 0 when the
        # rows outgrow the store (the fill is left to k_fill on a larger one); keep = particles kept
        fr = FUSED_REBUILD
        self.fused_rebuild = bool(self.par_blocks and not self.pairbuf
                                  and (self.N >= FUSED_REBUILD_MIN if fr is None else fr))
        if self.fused_rebuild:
            self._spacer()
            self.rb_claim = ti.field(ti.i32, self.RB_PHASES)
            self._spacer()
            self.rb_done = ti.field(ti.i32, self.RB_PHASES)
            self._spacer()
            self.rb_ok = ti.field(ti.i32, ())
            self.rb_keep = ti.field(ti.i32, ())
            self._spacer()
        # temporaries for the permutation
        self._vec_fields = [self.x, self.v, self.w, self.f, self.tq, self.vp, self.wp]
        self._real_fields = [self.r, self.m, self.inv_m, self.inv_I]
        self._int_fields = [self.mat, self.pid, self.fixed]
        self._vec_tmp = [ti.Vector.field(3, real, N) for _ in self._vec_fields]
        self._real_tmp = [ti.field(real, N) for _ in self._real_fields]
        self._int_tmp = [ti.field(ti.i32, N) for _ in self._int_fields]
        # walls: analytic features get fixed history slots
        self.nw = len(walls)
        slot = 0
        self.wslot = []
        for wobj, _ in walls:
            self.wslot.append(slot)
            slot += wobj.n_features
        self.n_afeat = slot                 # features of the analytic walls (their history slots)
        self.n_wslots = max(1, slot)
        self.whist = ti.Vector.field(self.H, real, (N, self.n_wslots))
        self.whist_tmp = ti.Vector.field(self.H, real, (N, self.n_wslots))
        nwf = max(1, self.nw)
        self.wR = ti.Matrix.field(3, 3, real, (self.KB + 1, nwf))
        self.wt = ti.Vector.field(3, real, (self.KB + 1, nwf))
        self.wv = ti.Vector.field(3, real, (self.KB + 1, nwf))
        self.ww = ti.Vector.field(3, real, (self.KB + 1, nwf))
        self._spacer()
        self.wforce = ti.Vector.field(3, real, nwf)
        self._spacer()
        self.wtorque = ti.Vector.field(3, real, nwf)
        self._spacer()
        # the material index of each wall, read by the wall contact law from the wall's (runtime) index:
        # the one place where a wall contact's pair row is decided, for analytic and mesh walls alike
        # (filled by upload_walls once every field is declared: a from_numpy here would finalise the field
        # tree in the middle of the engine's fields and split them over two trees; a process that builds
        # many simulations then runs out of Taichi's field trees and crashes)
        self.wall_mat = ti.field(ti.i32, nwf)
        self._wall_mat_np = np.array([int(mi) for _, mi in walls] or [0], dtype=np.int32)
        self.dt = ti.field(real, ())
        self.meshes = [w for w in self.wall_objs if getattr(w, "kind", "") == "mesh"]
        for msh in self.meshes:
            msh._allocate(N, real, self.H, mesh_bin_size)

    def _spacer(self):
        """A 128-byte field (Taichi lays out the fields in declaration order, so it separates its
        neighbours): the fields written by atomics from several threads at once (``maxdisp``, the wall
        reactions, the phase counters of :meth:`k_multi_par`) get cache lines of their own, away from the
        scalars that every contact reads (``dt``, ``np_``). Measured: 0.95-0.97x the 2-thread step of the
        50k bed, f64 (session 10)."""
        self._spacers.append(ti.field(ti.f64, 16))

    def upload_walls(self):
        """Write the walls' material indices (``wall_mat``); called once, after the fields exist."""
        self.wall_mat.from_numpy(self._wall_mat_np)

    def new_store(self, capacity: int) -> NeighbourStore:
        from . import runtime
        if runtime.is_gfx():
            # a multiple of 8 entries: the store's i8 and i32 fields then need no layout padding
            # (runtime.gfx_layout_pads would add up to 7 bytes per entry to the i8 ones)
            capacity = -(-int(capacity) // 8) * 8
        return NeighbourStore(capacity, self.H, self.real, self.pairbuf, self.pair_torque)

    # ------------------------------------------------------------------ helpers
    @ti.func
    def min_image(self, d):
        for ax in ti.static(range(3)):
            if ti.static(self.periodic[ax]):
                L = ti.static(self.L[ax])
                d[ax] -= L * ti.round(d[ax] / L)
        return d

    @ti.func
    def min_image_near(self, d):
        """:meth:`min_image` for the pair loop: the division runs only for components of at least half a
        box (pairs across a periodic boundary); the same result as :meth:`min_image` otherwise."""
        for ax in ti.static(range(3)):
            if ti.static(self.periodic[ax]):
                L = ti.static(self.L[ax])
                if ti.abs(d[ax]) >= ti.static(0.5 * self.L[ax]):
                    d[ax] -= L * ti.round(d[ax] / L)
        return d

    @ti.func
    def cell_coords(self, xa):
        c = ti.Vector([0, 0, 0])
        out = 0
        for ax in ti.static(range(3)):
            q = ti.cast(ti.floor((xa[ax] - self.lo[ax]) / self.cs[ax]), ti.i32)
            if ti.static(self.periodic[ax]):
                q = q % self.nc[ax]
            else:
                if xa[ax] < self.lo[ax] or xa[ax] > self.hi[ax]:
                    out = 1
                q = ti.max(0, ti.min(q, self.nc[ax] - 1))
            c[ax] = q
        return c, out

    @ti.func
    def cell_id(self, c):
        return (c[ti.static(self.ax0)] * self.nc[ti.static(self.ax1)] + c[ti.static(self.ax1)]) * self.nc[2] + c[2]

    # ------------------------------------------------------------------ rebuild kernels
    @ti.func
    def _save_old_start(self, a, nb):
        """Row start ``a`` (0..max(n, n_built)) of the last build, for the history search of the fill."""
        if a <= nb:
            self.nb_start_old[a] = self.nb_start[a]
        else:
            self.nb_start_old[a] = self.nb_start[nb]

    @ti.func
    def _save_old_entry(self, s: ti.template(), k):
        """Entry ``k`` of the last build kept for the fill: partner id, act and (if set) history. An entry
        with act = 0 holds a zero history (it is cleared on leaving contact, and every entry is written
        with act = 1): only the others' histories need copying (few, in a sparse scene)."""
        s.pid_old[k] = s.pid[k]
        ak = s.act[k]
        s.act_old[k] = ak
        if ti.static(self.has_history):
            if ak != 0:
                s.hist_old[k] = s.hist[k]

    @ti.kernel
    def k_save_old(self, s: ti.template()):
        n = self.np_[None]
        nb = self.n_built[None]
        ti.loop_config(serialize=self.serial_light)
        for a in range(ti.max(n, nb) + 1):
            self._save_old_start(a, nb)
        ti.loop_config(serialize=self.serial_light)
        for k in range(self.nb_start[nb]):
            self._save_old_entry(s, k)

    @ti.func
    def _xscan(self, arr: ti.template(), m):
        """Exclusive prefix sum of ``arr[0:m]`` in place (three parallel phases: serial scans of blocks
        of SCAN_BLOCK entries, a serial scan of the block sums, the offsets added); returns the total."""
        B = ti.static(SCAN_BLOCK)
        nb = (m + B - 1) // B
        for b in range(nb):
            acc = 0
            for i in range(b * B, ti.min((b + 1) * B, m)):
                v = arr[i]
                arr[i] = acc
                acc += v
            self.scan_blk[b] = acc
        tot = 0
        ti.loop_config(serialize=True)
        for b in range(nb):
            v = self.scan_blk[b]
            self.scan_blk[b] = tot
            tot += v
        for i in range(m):
            arr[i] += self.scan_blk[i // B]
        return tot

    @ti.func
    def _cell_assign(self, a):
        c, out = self.cell_coords(self.x[a])
        self.cell[a] = self.NC if out else self.cell_id(c)

    @ti.func
    def _count_sort(self, n):
        """Serial counting sort of particles 0..n-1 by ``cell`` into ``perm`` (``cell_start`` zeroed
        before): within a cell the particles keep their index order. Call it from a serial context."""
        for a in range(n):
            self.cell_start[self.cell[a]] += 1
        acc = 0
        for c in range(self.NC + 1):
            cnt = self.cell_start[c]
            self.cell_start[c] = acc
            self.cell_cur[c] = acc
            acc += cnt
        for a in range(n):
            c = self.cell[a]
            self.perm[self.cell_cur[c]] = a
            self.cell_cur[c] += 1

    @ti.kernel
    def k_sort(self) -> ti.i32:
        n = self.np_[None]
        ti.loop_config(serialize=self.serial_light)
        for c in range(self.NC + 1):
            self.cell_start[c] = 0
        ti.loop_config(serialize=self.serial_light)
        for a in range(n):
            self._cell_assign(a)
        if ti.static(self.parallel_rebuild):
            for a in range(n):
                ti.atomic_add(self.cell_start[self.cell[a]], 1)
            self._xscan(self.cell_start, self.NC + 1)
            for c in range(self.NC + 1):
                self.cell_cur[c] = self.cell_start[c]
            for a in range(n):
                slot = ti.atomic_add(self.cell_cur[self.cell[a]], 1)
                self.perm[slot] = a
            # the scatter order within a cell depends on thread timing: restore index order (cells
            # hold a handful of particles; insertion sort)
            for c in range(self.NC + 1):
                lo = self.cell_start[c]
                hi = self.cell_cur[c]
                for i in range(lo + 1, hi):
                    v = self.perm[i]
                    j = i - 1
                    while j >= lo:
                        if self.perm[j] > v:
                            self.perm[j + 1] = self.perm[j]
                            j -= 1
                        else:
                            break
                    self.perm[j + 1] = v
        else:
            ti.loop_config(serialize=True)
            for _ in range(1):
                self._count_sort(n)
        return self.cell_start[self.NC]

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
        n = self.np_[None]
        ti.loop_config(serialize=self.serial_heavy)
        for a in range(n):
            self._permute_out(a)
        ti.loop_config(serialize=self.serial_heavy)
        for a in range(n):
            self._permute_back(a)

    @ti.func
    def _owns(self, a, b):
        """1 if ``a`` owns its list entry for ``b`` (pair buffer): partner index greater, or a fixed
        partner (which has no row); else 0."""
        return ti.select(b > a or self.fixed[b] != 0, 1, 0)

    @ti.func
    def _owns_half(self, a, b, n):
        """Half list: 1 if ``a`` owns the pair with ``b``: a fixed partner (no row), or ``b`` less than
        half the particle order ahead of ``a``, cyclically (ties: the greater index). The cyclic rule
        keeps the owner next to its partner in the order across a periodic boundary too."""
        d = b - a
        if d < 0:
            d += n
        return ti.select(self.fixed[b] != 0 or 2 * d < n or (2 * d == n and b > a), 1, 0)

    @ti.func
    def _fill_begin(self, a):
        """Row start, owned count and the particle's old row (start, length) for filling row ``a``."""
        base = self.nb_start[a]
        nown = 0
        if ti.static(self.pairbuf):
            nown = self.nb_own[a]
        pa = self.perm[a]
        olo = self.nb_start_old[pa]
        return base, nown, olo, self.nb_start_old[pa + 1] - olo

    @ti.func
    def _put(self, s: ti.template(), a, b, base, nown, cnt, cown, olo, no, hint_own, hint_oth):
        """Write candidate ``b`` as the ``cnt``-th entry (``cown`` owned so far) of row ``a``, with the
        contact history carried over from the old row. Returns (owned, hint_own, hint_oth)."""
        own = 1
        if ti.static(self.pairbuf):
            own = self._owns(a, b)
        k = base + cnt
        if ti.static(self.pairbuf):
            k = ti.select(own != 0, base + cown, base + nown + cnt - cown)
        s.j[k] = b
        pb = self.pid[b]
        s.pid[k] = pb
        h = ti.Vector([0.0] * self.H, dt=self.real)
        if ti.static(self.has_history):
            # the old row holds the same partners mostly in the same order (owned and other entries
            # apart): search from just after the last match of the same kind, wrapping round
            hint = ti.select(own != 0, hint_own, hint_oth)
            found = 0
            for t in range(no):
                ko = hint + t
                if ko >= no:
                    ko -= no
                if s.pid_old[olo + ko] == pb:
                    found = 1
                    if s.act_old[olo + ko] != 0:
                        h = s.hist_old[olo + ko]
                    if own != 0:
                        hint_own = ko + 1
                    else:
                        hint_oth = ko + 1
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
                            if s.act_old[ko] != 0:
                                h = s.hist_old[ko]
                                for i in ti.static(range(len(self.parity))):
                                    if ti.static(self.parity[i] < 0):
                                        h[i] = -h[i]
                            break
        s.hist[k] = h
        s.act[k] = ti.cast(1, ti.i8)       # may have a history (the first evaluation sets the true state)
        return own, hint_own, hint_oth

    @ti.func
    def _scan_cells(self, a, s: ti.template(), fill: ti.template()):
        """Scan the cells around ``a`` for partners within the cut-off. Counting (``fill`` False): the
        first ``NB_CACHE`` partners are also kept in ``cand`` so that the fill needs no second scan;
        filling: every partner is written with :meth:`_put` (rows longer than the cache)."""
        xa = self.x[a]
        ra = self.r[a]
        n = self.np_[None]
        # half list: the owned window's length (Engine._owns_half: d < n/2, or d = n/2 without wrapping),
        # and whether the scan may be clipped to it (no fixed or sleeping particle, which any particle owns)
        dmax = (n - 1) // 2
        if n % 2 == 0 and a + n // 2 < n:
            dmax += 1
        clip = self.n_rowless[None] == 0
        st = ti.Vector([0, 0, 0, 0])            # cnt, cown, hint_own, hint_oth
        base, nown, olo, no = 0, 0, 0, 0
        if ti.static(fill):
            base, nown, olo, no = self._fill_begin(a)
        c0 = a * ti.static(self.nb_cache)
        c, out = self.cell_coords(xa)
        # the cells in the cell order, ax0 outer, z inner (the order of the rows). Counting (a light
        # body): ax0 in a runtime loop, ax1 and z unrolled. Filling: all cells in one runtime loop, so that
        # the body with its history search is compiled once, not once per cell (9-27 copies took most of
        # the suite's compile time, 47 s for one k_fill)
        A0, A1 = ti.static(self.ax0, self.ax1)
        l0, l1, lz = ti.static(len(self.offs[A0]), len(self.offs[A1]), len(self.z_offs))
        if ti.static(fill):
            for k in range(l0 * l1 * lz):
                q = c
                q[A0] += self.offs[A0][0] + k // (l1 * lz)
                q[A1] += self.offs[A1][0] + (k // lz) % l1
                q[2] += self.z_offs[0] + k % lz
                st = self._scan_cell(a, s, fill, q, c, xa, ra, n, dmax, clip, base, nown, olo, no, c0, st)
        else:
            for k0 in range(l0):
                for o1 in ti.static(self.offs[A1]):
                    for oz in ti.static(self.z_offs):
                        q = c
                        q[A0] += self.offs[A0][0] + k0
                        q[A1] += o1
                        q[2] += oz
                        st = self._scan_cell(a, s, fill, q, c, xa, ra, n, dmax, clip, base, nown, olo, no, c0, st)
        return st[0], st[1]

    @ti.func
    def _scan_cell(self, a, s: ti.template(), fill: ti.template(), q, c, xa, ra, n, dmax, clip, base, nown, olo,
                   no, c0, st):
        """One neighbour cell ``q`` (unwrapped) of :meth:`_scan_cells`; ``st`` = (count, owned count,
        history-search hints), returned updated."""
        cnt, cown, hint_own, hint_oth = st[0], st[1], st[2], st[3]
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
                            keep = self._owns_half(a, b, n)
                        if d.dot(d) < cut * cut and keep != 0:
                            own = 1
                            if ti.static(fill):
                                own, hint_own, hint_oth = self._put(s, a, b, base, nown, cnt, cown, olo, no,
                                                                    hint_own, hint_oth)
                            else:
                                if ti.static(self.pairbuf):
                                    own = self._owns(a, b)
                                if cnt < ti.static(self.nb_cache):
                                    self.cand[c0 + cnt] = b
                            cnt += 1
                            cown += own
        return ti.Vector([cnt, cown, hint_own, hint_oth])

    @ti.func
    def _fill_cached(self, a, s: ti.template()):
        """Fill row ``a`` from the partners cached by :meth:`k_count` (same order as a scan)."""
        base, nown, olo, no = self._fill_begin(a)
        hint_own, hint_oth = 0, 0
        cown = 0
        c0 = a * ti.static(self.nb_cache)
        for cnt in range(self.nb_cnt[a]):
            own, hint_own, hint_oth = self._put(s, a, self.cand[c0 + cnt], base, nown, cnt, cown, olo, no,
                                                hint_own, hint_oth)
            cown += own

    @ti.func
    def _count_row(self, a, s: ti.template()):
        cnt, cown = 0, 0
        if self.fixed[a] == 0:
            cnt, cown = self._scan_cells(a, s, False)
        self.nb_cnt[a] = cnt
        self.nb_own[a] = cown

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
        n = self.np_[None]
        self.n_rowless[None] = 0
        ti.loop_config(serialize=self.serial_light)
        for a in range(n):
            if self.fixed[a] != 0:
                self.n_rowless[None] += 1
        ti.loop_config(serialize=self.serial_heavy)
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
        n = self.np_[None]
        ti.loop_config(serialize=self.serial_heavy)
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
        ti.loop_config(serialize=self.serial_light)
        for a in range(n):
            self._span_row(a, s, n)
        self._set_nchunk(n)
        return self.nchunk[None]

    RB_PHASES = 10
    RB_BLOCK = 256

    @ti.kernel
    def k_rebuild_par(self, s: ti.template()) -> ti.i32:
        """The neighbour rebuild (:meth:`k_save_old`, :meth:`k_sort`, :meth:`k_permute`, the removal
        of the particles outside the box, :meth:`k_count`, :meth:`k_fill`, :meth:`k_span`) in one launch
        on several CPU threads, with the same results bit for bit. The CPU backend hands every parallel
        loop to its pool, and on a virtual machine a pool thread idle for a millisecond takes about as
        long again to wake (measured here: a 20,000-particle count, 2.9 ms back to back, 4 ms after
        5 ms idle; 1 thread 4.2 ms), so eight loops per rebuild gained nothing. Here one task per
        thread runs ten phases; a phase's blocks of ``RB_BLOCK`` items are claimed with an atomic
        counter and the threads spin until all are done (a late or absent thread only leaves more blocks
        to the others). The serial phases (counting sort, prefix sums) are one block. Returns 1, or 0
        when the rows outgrow the store: then the fill and the span are left undone (the caller
        continues with a larger store, as after :meth:`k_count`)."""
        ti.loop_config(serialize=True)
        for q in range(ti.static(self.RB_PHASES)):
            self.rb_claim[q] = 0
            self.rb_done[q] = 0
        self.rb_ok[None] = 1
        # read once here, not per phase: a thread that the pool starts late must size every phase as
        # the others did, and phase 6 rewrites nb_start
        n0 = self.np_[None]
        nb = self.n_built[None]
        la = ti.max(n0, nb) + 1                # phase 0: row starts, old entries, cells, particles
        le = self.nb_start[nb]
        B = ti.static(self.RB_BLOCK)
        for i in range(ti.static(self.nthr * 512)):
            if i % 512 == 0:
                for ph in ti.static(range(self.RB_PHASES)):
                    n = self.np_[None]                 # final after phase 4 (read by phases 5-9 only)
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
                                self.np_[None] = self.rb_keep[None]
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

    def k_span(self, s) -> int:
        """Half list: the largest cyclic forward distance in the particle order from an owner to a
        partner with a row (``span``), and from it the number of chunks of the coloured pair pass: the
        largest even count up to ``cmax`` whose chunks are all at least ``span`` long, so that a chunk
        writes only into itself and the next one (:meth:`_set_nchunk`). Sets and returns the chunk count."""
        return int(self._k_span(s))

    @ti.kernel
    def k_mate(self, s: ti.template()):
        """Pair buffer: owned-entry counts (rows are partitioned: owned entries first), the mate of every
        entry, and ``act = 1`` on every entry of a pair (conservative: the first evaluation sets the
        true state). Only owned entries search for their mate (in the partner's non-owned part); each
        then also sets its mate's ``mate`` and ``act`` (a symmetric list has exactly one owner per
        non-owned entry, so the writes never collide)."""
        n = self.n_built[None]
        ti.loop_config(serialize=self.serial_heavy)
        for a in range(n):
            c = 0
            if self.fixed[a] == 0:
                for k in range(self.nb_start[a], self.nb_start[a + 1]):
                    b = s.j[k]
                    c += self._owns(a, b)
                for k in range(self.nb_start[a] + c, self.nb_start[a + 1]):
                    s.mate[k] = -1
                    s.act[k] = ti.cast(0, ti.i8)        # no owner entry (cannot happen for a symmetric list)
            self.nb_own[a] = c
        ti.loop_config(serialize=self.serial_heavy)
        for a in range(n):
            if self.fixed[a] == 0:
                s0 = self.nb_start[a]
                for k in range(s0, s0 + self.nb_own[a]):
                    s.act[k] = ti.cast(1, ti.i8)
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
                        s.act[q] = ti.cast(1, ti.i8)
        ti.loop_config(serialize=self.serial_light)
        for a in range(n):
            m = ti.cast(0, ti.u32)
            b0, b1, fits = self._nonowned(a)
            if fits:
                for k in range(b0, b1):
                    if s.act[k] != 0:
                        m |= ti.cast(1, ti.u32) << ti.cast(k - b0, ti.u32)
            self.act_mask[a] = m

    @ti.kernel
    def k_sync_hist(self, s: ti.template()):
        """Pair buffer: mirror the history of every owned entry into its non-owned mate entry."""
        n = self.n_built[None]
        ti.loop_config(serialize=self.serial_light)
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

    @ti.kernel
    def k_act_all(self, s: ti.template()):
        """Mark every entry as possibly holding a history (after loading a checkpoint)."""
        ti.loop_config(serialize=self.serial_light)
        for k in range(self.total[None]):
            s.act[k] = ti.cast(1, ti.i8)

    @ti.kernel
    def k_copy_old(self, src: ti.template(), dst: ti.template(), count: ti.i32):
        ti.loop_config(serialize=self.serial_light)
        for k in range(count):
            dst.pid_old[k] = src.pid_old[k]
            dst.act_old[k] = src.act_old[k]
            dst.hist_old[k] = src.hist_old[k]

    # ------------------------------------------------------------------ time step
    @ti.func
    def _contact(self, delta, n, Rs, ms, Ri, vrel, wi, wrel, Ii, mi, mj, is_wall):
        vn = vrel.dot(n)
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        c = self.C(n=n, delta=delta, Rs=Rs, ms=ms, Ri=Ri, vn=vn, vt=vrel - vn * n, wi=wi, wrel=wrel,
                   Ii=Ii, dt=self.dt[None], mi=mi, mj=mj, is_wall=is_wall, fn=0.0, kn=0.0, fn_off=0.0,
                   a=0.0, touch=0, ft=zero, torque=zero, bond=0)
        return c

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
    def _pair_contact(self, a, s: ti.template(), k, xa, va, ra, wa, Ia):
        """Entry ``k`` of ``a``'s row: whether the partner is in range and, if so, the contact record
        evaluated by the model from ``a``'s side (the entry's history updated). The squared-distance test
        comes first (most entries are out of range); its margin keeps the exact test decisive, so the
        in-range decision is the same as without it."""
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        c = self._contact(0.0, zero, 0.0, 0.0, ra, zero, wa, zero, Ia, 0, 0, 0)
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
                c, h = self.model.evaluate(c, s.hist[k])
                s.hist[k] = h
        return inr, c

    @ti.func
    def _pair_forces(self, a, s: ti.template()):
        """Two-sided evaluation: the force and torque on ``a`` from every partner in its row."""
        xa, va, ra, wa, Ia = self._own_state(a)
        F = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        T = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        for k in range(self.nb_start[a], self.nb_start[a + 1]):
            inr, c = self._pair_contact(a, s, k, xa, va, ra, wa, Ia)
            if inr:
                F += c.fn * c.n + c.ft
                T += (-ra * c.n).cross(c.ft) + c.torque
            if ti.static(self.has_history):
                # the history is cleared once, on the in -> out transition (``act``)
                if inr:
                    s.act[k] = ti.cast(1, ti.i8)
                elif s.act[k] != 0:
                    s.hist[k] = ti.Vector([0.0] * self.H, dt=self.real)
                    s.act[k] = ti.cast(0, ti.i8)
        return F, T

    @ti.func
    def _pair_eval(self, a, s: ti.template()):
        """Pair buffer, pass 1: evaluate each pair owned by ``a`` once, into ``pf``/``pm``/``act``."""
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
                    if s.act[k] == 0:
                        s.act[q] = ti.cast(1, ti.i8)
                        self._mask_flip(s.j[k], q, 1)
                s.act[k] = ti.cast(1, ti.i8)
            elif s.act[k] != 0:
                if ti.static(self.has_history):
                    s.hist[k] = ti.Vector([0.0] * self.H, dt=self.real)
                q = s.mate[k]
                if q >= 0:
                    s.act[q] = ti.cast(0, ti.i8)
                    self._mask_flip(s.j[k], q, 0)
                s.act[k] = ti.cast(0, ti.i8)
        self.f_own[a] = Fo
        self.m_own[a] = Mo
        if ti.static(self.pair_torque):
            self.t_own[a] = To

    @ti.func
    def _half_eval(self, a, s: ti.template()):
        """Half list: evaluate every pair of ``a``'s row once; the force and torque on ``a`` are added to
        ``fs[a]``/``ts[a]``, the reactions to the partner's (none to a fixed partner). Plain loads and
        stores: the callers guarantee that no other thread writes the same particles meanwhile (coloured
        chunks), or use atomics (``half_atomic``)."""
        xa, va, ra, wa, Ia = self._own_state(a)
        Fo = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        To = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        for k in range(self.nb_start[a], self.nb_start[a + 1]):
            inr, c = self._pair_contact(a, s, k, xa, va, ra, wa, Ia)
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
                    if ti.static(self.pair_torque):
                        Tb -= c.torque
                    if ti.static(self.half_atomic):
                        ti.atomic_add(self.fs[b], -Fc)
                        ti.atomic_add(self.ts[b], Tb)
                    else:
                        self.fs[b] = self.fs[b] - Fc
                        self.ts[b] = self.ts[b] + Tb
                s.act[k] = ti.cast(1, ti.i8)
            elif s.act[k] != 0:
                if ti.static(self.has_history):
                    s.hist[k] = ti.Vector([0.0] * self.H, dt=self.real)
                s.act[k] = ti.cast(0, ti.i8)
        if ti.static(self.half_atomic):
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
    def _nonowned(self, a):
        """Pair buffer: the range [b0, b1) of row ``a``'s non-owned entries, and whether ``act_mask``
        holds their flags (at most MASK_BITS of them)."""
        b0 = self.nb_start[a] + self.nb_own[a]
        b1 = self.nb_start[a + 1]
        return b0, b1, b1 - b0 <= MASK_BITS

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
        """Pair buffer, pass 2: the owned pairs' sums from pass 1, minus the pair forces that the owners
        wrote into ``a``'s active non-owned entries (in entry order, from ``act_mask``, or from ``act``
        in rows of more than MASK_BITS non-owned entries); torque ``-R_a`` times the sum of ``n x F_t``."""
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
                if s.act[k] != 0:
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

    @ti.func
    def _wall_contact(self, a, sidx, wi: ti.template(), xa, va, ra, wa, Ia, n, dist, h):
        """One particle-wall contact, shared by the analytic walls and the mesh walls: ``n`` the unit
        normal [-] from the wall to the particle centre, ``dist`` [m] the centre's distance to the contact
        point, ``h`` the contact's history. Adds the reaction to wall ``wi`` and returns the force [N] and
        torque [N m] on the particle and the new history."""
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        tw, vwl, ww = zero, zero, zero
        moving = 0
        if ti.static(not self.wstatic[wi]):
            tw = self.wt[sidx, wi]
            ww = self.ww[sidx, wi]
            vwl = self.wv[sidx, wi]
            moving = 1
        return self._wall_law(a, wi, moving, xa, va, ra, wa, Ia, n, dist, h, tw, vwl, ww)

    @ti.func
    def _wall_law(self, a, wi, moving, xa, va, ra, wa, Ia, n, dist, h, tw, vwl, ww):
        """The contact law of :meth:`_wall_contact` for wall ``wi`` (a runtime index; its material, and so
        the contact's pair row, is read here from ``wall_mat``); ``moving``: 1 if the wall has a motion, with origin ``tw`` [m], velocity ``vwl`` [m/s] and angular
        velocity ``ww`` [rad/s] (zero vectors otherwise)."""
        p = xa - dist * n
        vw = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        if moving != 0:
            vw = vwl + ww.cross(p - tw)
        vrel = va - ra * wa.cross(n) - vw
        c = self._contact(ra - dist, n, ra, self.m[a], ra, vrel, wa, wa - ww, Ia,
                          self.mat[a], self.wall_mat[wi], 1)
        c, h = self.model.evaluate(c, h)
        Fc = c.fn * n + c.ft
        self.wforce[wi] -= Fc
        self.wtorque[wi] -= (p - tw).cross(Fc) + c.torque
        return Fc, (-ra * n).cross(c.ft) + c.torque, h

    @ti.func
    def _wall_forces(self, a, sidx):
        xa, va, ra, wa, Ia = self._own_state(a)
        F = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        T = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        # the analytic walls' features in one runtime loop (feature kg has history slot kg): each
        # feature's geometry is selected by a compiled branch, and the contact law after it is compiled
        # once, not once per feature (a box has six; each copy cost seconds of compile time)
        for kg in range(ti.static(self.n_afeat)):
            gap = ti.cast(0.0, self.real)
            nw, tw, vwl, ww = zero, zero, zero, zero
            wsel, moving = 0, 0
            for wi, wobj in ti.static(enumerate(self.wall_objs)):
                for kf in ti.static(range(wobj.n_features)):
                    if kg == ti.static(self.wslot[wi] + kf):
                        xb = xa
                        if ti.static(not self.wstatic[wi]):
                            xb = self.wR[sidx, wi].transpose() @ (xa - self.wt[sidx, wi])
                        gk, nb = wobj.feature(kf, xb)
                        gap = gk
                        nw = nb
                        if ti.static(not self.wstatic[wi]):
                            nw = self.wR[sidx, wi] @ nb
                            tw = self.wt[sidx, wi]
                            ww = self.ww[sidx, wi]
                            vwl = self.wv[sidx, wi]
                            moving = 1
                        wsel = wi
            delta = ra - gap
            if delta > -self.reach and gap > -ra:
                Fc, Tc, h = self._wall_law(a, wsel, moving, xa, va, ra, wa, Ia, nw, gap, self.whist[a, kg],
                                           tw, vwl, ww)
                self.whist[a, kg] = h
                F += Fc
                T += Tc
            else:
                if ti.static(self.has_history):
                    # clear only a history that is set: most particles are far from most walls, and
                    # a load costs less than a store to every particle's slot each step
                    h = self.whist[a, kg]
                    nz = 0
                    for i in ti.static(range(self.H)):
                        nz |= h[i] != 0
                    if nz:
                        self.whist[a, kg] = ti.Vector([0.0] * self.H, dt=self.real)
        for wi, wobj in ti.static(enumerate(self.wall_objs)):
            if ti.static(getattr(wobj, "kind", "") == "mesh"):
                Fm, Tm = wobj.forces(self, a, sidx, wi)
                F += Fm
                T += Tm
        return F, T

    @ti.func
    def _particle_forces(self, a, s: ti.template(), sidx, g):
        F, T = self._forces_of(a, s, sidx, g)
        self.f[a] = F
        self.tq[a] = T

    @ti.func
    def _forces_of(self, a, s: ti.template(), sidx, g):
        """Total force [N] (gravity included) and torque [N m] on particle ``a``, not stored."""
        F = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        T = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        if ti.static(self.pairbuf):
            F, T = self._pair_gather(a, s)
        elif ti.static(self.half):
            # the sums of this step's pair pass; cleared for the next one
            F, T = self.fs[a], self.ts[a]
            self.fs[a] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
            self.ts[a] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        else:
            F, T = self._pair_forces(a, s)
        if ti.static(self.nw > 0):
            Fw, Tw = self._wall_forces(a, sidx)
            F += Fw
            T += Tw
        for bf in ti.static(self.body_forces):
            F += bf.force(self, a)
        return F + self.m[a] * g, T

    @ti.func
    def _kick(self, a, dt, drift):
        self._kick_with(a, dt, drift, self.f[a], self.tq[a])

    @ti.func
    def _kick_with(self, a, dt, drift, F, T):
        # closing half kick; when the block goes on, the next opening half kick and the drift follow. Two
        # separate half kicks (never one full kick) keep the arithmetic identical whether or not a block
        # boundary falls here, so restarts and trigger splits are bit-for-bit. F [N], T [N m]: the
        # particle's force and torque (equal to f[a], tq[a] when stored)
        # (written as x = x + ..., not x += ...: inside k_multi_par's task, where ``a`` is not the loop
        # index, Taichi compiles a += on a field to a float compare-and-swap loop; that made the 2-thread
        # step of the 50k bed 1.4x slower, session 10)
        self.v[a] = self.v[a] + 0.5 * dt * F * self.inv_m[a]
        if ti.static(self.rotation):
            self.w[a] = self.w[a] + 0.5 * dt * T * self.inv_I[a]
        if drift:
            self.v[a] = self.v[a] + 0.5 * dt * F * self.inv_m[a]
            if ti.static(self.rotation):
                self.w[a] = self.w[a] + 0.5 * dt * T * self.inv_I[a]
            self._drift_with(a, dt, F, T)

    @ti.func
    def _zero_reactions(self):
        ti.loop_config(serialize=True)      # a handful of walls: a parallel loop would cost ~0.1 ms
        for wi in range(self.wforce.shape[0]):
            self.wforce[wi] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
            self.wtorque[wi] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)

    @ti.kernel
    def k_step(self, s: ti.template(), sidx: ti.i32, kick: ti.i32, drift: ti.i32):
        n = self.np_[None]
        dt = self.dt[None]
        g = ti.Vector(self.gravity, dt=self.real)
        self._zero_reactions()
        if ti.static(self.pairbuf or self.half):
            if ti.static(self.half):
                if ti.static(self.half_atomic):
                    for a in range(n):
                        if self.fixed[a] == 0:
                            self._half_eval(a, s)
                elif ti.static(self.serial_heavy):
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
                                        self._half_chunk_finish(s, c, n, sidx, g, dt, kick, drift)
                                        # the even chunk after it (cyclically) is complete now: its
                                        # owners lie in it or in this chunk. No other thread reads it
                                        # in this pass (rows read only partners ahead), so it moves
                                        # here and the step needs no third pass
                                        self._chunk_finish(s, (c + 1) % self.nchunk[None], n, sidx, g, dt,
                                                           kick, drift)
            else:
                ti.loop_config(serialize=self.serial_heavy)
                for a in range(n):
                    if self.fixed[a] == 0:
                        self._pair_eval(a, s)
            # the gather reads only a's own row and state: forces and kick fuse into one loop. Inside a
            # block (kick and drift) nothing reads f and tq before the next step overwrites them, so they
            # are stored only at the block's last step (and without a kick): 24-48 bytes less traffic
            # per particle and step. (The coloured half list finished every particle in its passes.)
            if ti.static(not (self.half and not self.half_atomic and not self.serial_heavy)):
                ti.loop_config(serialize=self.serial_heavy)
                for a in range(n):
                    if self.fixed[a] == 0:
                        self._finish(a, s, sidx, g, dt, kick, drift)
        else:
            ti.loop_config(serialize=self.serial_heavy)
            for a in range(n):
                if self.fixed[a] == 0:
                    self._particle_forces(a, s, sidx, g)
            ti.loop_config(serialize=self.serial_light)
            for a in range(n):
                if kick > 0 and self.fixed[a] == 0:
                    self._kick(a, dt, drift)

    @ti.kernel
    def k_multi(self, s: ti.template(), s0: ti.i32, kk: ti.i32, half_skin: ti.f64, skin: ti.f64) -> ti.i32:
        """Steps s0..kk of a block in one launch, serially (for small scenes, where launching one
        parallel kernel per step costs more than the step). Returns the step at which a neighbour
        rebuild is needed (largest displacement above half the skin [m], or that displacement plus the
        mesh-wall motion ``mesh_motion[step]`` above the skin: the test of the per-step path), or kk + 1
        when the block is done. Same arithmetic as :meth:`k_step`. ``s0 = kk = 0`` (with infinite
        skins) computes and stores the forces at t = 0 without a kick."""
        n = self.np_[None]
        dt = self.dt[None]
        g = ti.Vector(self.gravity, dt=self.real)
        stop = kk + 1
        ti.loop_config(serialize=True)
        for it in range(kk - s0 + 1):
            sidx = s0 + it
            if stop == kk + 1:
                md = ti.cast(self.maxdisp[None], ti.f64)
                if md > half_skin or md + self.mesh_motion[sidx] > skin:
                    stop = sidx
                else:
                    self._zero_reactions()
                    if ti.static(self.pairbuf):
                        for a in range(n):
                            if self.fixed[a] == 0:
                                self._pair_eval(a, s)
                    if ti.static(self.half):
                        self._half_serial(s, n, False)
                    for a in range(n):
                        if self.fixed[a] == 0:
                            self._particle_forces(a, s, sidx, g)
                    if sidx > 0:                # (step 0: the forces at t = 0 only)
                        for a in range(n):
                            if self.fixed[a] == 0:
                                self._kick(a, dt, sidx < kk)
        return stop

    @ti.kernel
    def k_multi_par(self, s: ti.template(), s0: ti.i32, kk: ti.i32, half_skin: ti.f64, skin: ti.f64) -> ti.i32:
        """:meth:`k_multi` on several CPU threads (coloured half list): steps s0..kk of a block in one
        launch, same arithmetic and same rebuild test, same return value. One task per thread runs the
        whole block; per step the even chunks (phase 0), then the odd chunks, each followed by the even
        chunk after it (phase 1, :meth:`k_step`). The threads claim a phase's chunks with an atomic
        counter and wait (spinning) until all of them are done, so a thread that the pool starts late,
        or never, only leaves more chunks to the others: no deadlock, whatever the pool does. All drifts
        (the writes of ``maxdisp``) fall in phase 1; the thread that completes a step's phase 1 decides
        whether the next step runs, and every thread reads that one decision."""
        n = self.np_[None]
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

    @ti.func
    def _finish(self, a, s: ti.template(), sidx, g, dt, kick, drift):
        """The rest of particle ``a``'s step once its pair sums are complete: walls, body forces and
        gravity, f/tq stored at a block's last step (or without a kick), the kick and the drift."""
        F, T = self._forces_of(a, s, sidx, g)
        if not (kick > 0 and drift != 0):
            self.f[a] = F
            self.tq[a] = T
        if kick > 0:
            self._kick_with(a, dt, drift, F, T)

    @ti.func
    def _half_chunk_finish(self, s: ti.template(), c, n, sidx, g, dt, kick, drift):
        """An odd chunk of the coloured pass: each particle's pairs, then at once the rest of its step.
        Its sums are complete then: its owners lie at most ``span`` before it, in this chunk (done) or in
        the even one before (the first colour). Moving it early is safe: only owners read a partner's
        state, and all of its owners are done; its own partners lie ahead (not yet moved)."""
        nc = self.nchunk[None]
        for a in range(c * n // nc, (c + 1) * n // nc):
            if self.fixed[a] == 0:
                self._half_eval(a, s)
                self._finish(a, s, sidx, g, dt, kick, drift)

    @ti.func
    def _chunk_finish(self, s: ti.template(), c, n, sidx, g, dt, kick, drift):
        """The rest of the step (:meth:`_finish`) for the particles of chunk ``c`` of the coloured pass."""
        nc = self.nchunk[None]
        for a in range(c * n // nc, (c + 1) * n // nc):
            if self.fixed[a] == 0:
                self._finish(a, s, sidx, g, dt, kick, drift)

    @ti.func
    def _half_serial(self, s: ti.template(), n, top: ti.template()):
        """Half list, one thread: the chunks in the order of the coloured pass (even, then odd), so that
        the sums are the same as with several threads (``top``: called outside any loop)."""
        if ti.static(top):
            ti.loop_config(serialize=True)
        for ph in range(2):
            for cc in range(self.nchunk[None] // 2):
                self._half_chunk(s, 2 * cc + ph, n)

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
        # compare-and-swap that writes the shared cache line even then (0.88x the 2-thread step of a 20k heap)
        if disp > self.maxdisp[None]:
            ti.atomic_max(self.maxdisp[None], disp)

    @ti.kernel
    def k_kick_drift(self):
        n = self.np_[None]
        dt = self.dt[None]
        ti.loop_config(serialize=self.serial_light)
        for a in range(n):
            if self.fixed[a] == 0:
                self.v[a] += 0.5 * dt * self.f[a] * self.inv_m[a]
                if ti.static(self.rotation):
                    self.w[a] += 0.5 * dt * self.tq[a] * self.inv_I[a]
                self._drift(a, dt)

    # ------------------------------------------------------------------ contacts for output
    @ti.kernel
    def k_contacts(self, s: ti.template(), out_i: ti.types.ndarray(), out_j: ti.types.ndarray(),
                   out_d: ti.types.ndarray(), out_n: ti.types.ndarray(), out_fn: ti.types.ndarray(),
                   out_ft: ti.types.ndarray(), out_flag: ti.types.ndarray()):
        n = self.np_[None]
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

    @ti.kernel
    def k_energy(self) -> ti.f64:
        e = 0.0
        ti.loop_config(serialize=self.serial_light)
        for a in range(self.np_[None]):
            if self.fixed[a] == 0:
                e += 0.5 * self.m[a] * self.v[a].norm_sqr()
                if ti.static(self.rotation):
                    e += 0.5 * self.w[a].norm_sqr() / self.inv_I[a]
        return e
