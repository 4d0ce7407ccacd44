"""The Simulation: builds the engine for a scene and a contact model, advances it in blocks of steps
(the path of each block, the neighbour rebuilds), fires operations on their triggers.

Its other parts are mixins, one module each: the time step choice (``time_step``), wall poses and
mesh motion (``wall_poses``), snapshots (``snapshots``), the particle upload and insertion
(``particle_upload``), checkpoint state (``checkpoint_state``), scene changes (``scene_changes``) and
the engine state for operations (``state_access``).
"""
from __future__ import annotations

import copy
import math
import time as _time

import numpy as np

from . import runtime
from .engine import BlockPath, Engine, EngineOptions, PathChooser
from . import guards as _guards
from .models.base import ContactModel
from .scene import Scene
from .scene_changes import SceneChanges
from .state_access import StateAccess
from .triggers import Trigger
from .time_step import TimeStepChoice, hertz_contact_time, rayleigh_time
from .wall_poses import WallPoses
from .snapshots import Snapshots
from .particle_upload import ParticleUpload
from .checkpoint_state import CheckpointState

__all__ = ["Simulation", "rayleigh_time", "hertz_contact_time"]


class Simulation(StateAccess, SceneChanges, TimeStepChoice, WallPoses, Snapshots, ParticleUpload, CheckpointState):
    """A running DEM simulation.

    Parameters
    ----------
    scene: the :class:`~taichidem.Scene`.
    model: the :class:`~taichidem.models.ContactModel` (copied: later changes to it do not apply).
    dt: time step [s] or ``"auto"``: ``dt_fraction`` (default 0.2) of the Rayleigh time of the smallest
        particle, capped so that a contact at ``impact_velocity`` [m/s] lasts at least 10 steps.
    impact_velocity: expected largest impact speed [m/s] for ``dt="auto"`` (default: the largest of the
        initial particle speeds, the wall speeds, sqrt(2 g H) over the domain height, and 0.1 m/s).
    skin: Verlet skin [m]. Default: the smallest radius r_min, or less where a periodic axis is shorter
        than twice the interaction range 2 (2 r_max + skin + reach) with it (down to 0.3 r_min). Against a
        skin of 0.3 r_min it takes 0.72-0.76x the run time of a 20,000-sphere blade heap, 0.63x the CPU of
        the impact test and 1.01-1.06x the time of a settled 50,000-sphere bed (``benchmarks/README.md``,
        ``bench_pareto.py``).
    strict: raise when an explicit dt exceeds the critical step even where ``guards={"dt": "warn"}``.
    capacity: particle capacity (default: the scene's count plus ``reserve``).
    max_radius: the largest radius [m] that will ever be present (for later insertions).
    body_forces: extra per-particle forces (e.g. ``models.GasDrag``): objects with ``_prepare(sim)``
        (allocate fields), ``_update(sim)`` (called after every neighbour rebuild) and a ``@ti.func
        force(engine, a)`` returning the force [N] on particle ``a``; ``force`` may read only particle ``a``'s
        engine state and fields set in ``_prepare``/``_update`` (a block of steps can run without Python;
        with the half list other particles may already have moved on within the step).
    serial_below: on the CPU, run whole blocks of steps in one serial kernel below this many particles
        (moving mesh walls and body forces included). Default ``None``: any size with
        ``taichidem.init(cpu_threads=1)``; with several threads, below 1500 particles, and from 1500 up the
        faster of the serial kernel and the parallel per-step kernels, measured block by block (the two are
        bit-identical; ``Simulation.step_paths`` counts the blocks each ran).
    half_list: ``True``: list each particle pair once, in its owner's row; the owner evaluates it and
        adds the reaction to the partner directly (on the CPU in two colours of chunks of the particle
        order, so no two threads write one particle; on GPUs with atomics). Half the list to build and
        each pair evaluated once. Needs a model evaluable once per pair (every shipped one;
        ``models.ContactModel.once_per_pair``). ``None`` (default): on for such models, else off (every
        pair evaluated from both sides). Runs with one and two CPU threads give the same bits; the sums
        differ in rounding from the full list.
    guards: run guards and start-state checks (``taichidem.guards``): ``None`` (defaults: a NaN, a
        blown-up speed, an overlap above 0.25 of the smaller radius, a particle lost through a wall or
        energy growth in a closed scene raise :class:`~taichidem.guards.RunGuardError`; an explicit dt
        above the critical step raises a ``ValueError`` (``{"dt": "warn"}`` accepts it); start
        overlaps above 0.05 of the smaller radius, coincident centres and particles in or behind walls
        raise :class:`~taichidem.guards.StartStateError`), one mode ``"error"``/``"warn"``/``"off"`` for
        all, or a dict overriding single guards and limits, e.g. ``{"start": "relax", "speed_factor": 20}``.
    engine_options: :class:`~taichidem.engine.EngineOptions`, the engine's code-path choices (default:
        ``EngineOptions()``); none changes the results.
    """

    def __init__(self, scene: Scene, model: ContactModel, *, dt="auto", dt_fraction: float = 0.2,
                 impact_velocity: float | None = None, skin: float | None = None, strict: bool = False,
                 capacity: int | None = None, reserve: int = 0, max_radius: float | None = None,
                 pose_block: int = 128, body_forces=(), serial_below: int | None = None,
                 half_list=None, guards=None, engine_options: EngineOptions | None = None):
        runtime.ensure_init()
        if not isinstance(scene, Scene):
            raise TypeError(f"Simulation: scene={scene!r} must be a taichidem.Scene")
        if not isinstance(model, ContactModel):
            raise TypeError(f"Simulation: model={model!r} must be a taichidem.models.ContactModel")
        self._generation = runtime.generation()
        self.scene = scene
        self.model = copy.deepcopy(model)
        self.real = runtime.real()
        pairs = scene.pair_properties()
        self._pairs = pairs
        P = scene.particle_arrays()
        self.guard_settings = _guards.parse_guards(guards)
        self._start_findings = _guards.start_state(P, scene, self.guard_settings)
        pm = set(P["material"].tolist()) | set(getattr(scene, "insert_materials", ()))
        nm = len(scene.materials)
        self._active_pairs = [[(a in pm) or (b in pm) for b in range(nm)] for a in range(nm)]
        self._tables = self.model._tables(pairs, self._active_pairs)
        n = len(P["radius"])
        self.n_materials = len(scene.materials)
        if n == 0 and max_radius is None:
            raise ValueError("Simulation: the scene has no particles; give max_radius [m] for later insertion")
        r_all = P["radius"]
        self.r_min = float(r_all.min()) if n else float(max_radius)
        self.r_max = float(max(r_all.max() if n else 0.0, max_radius or 0.0))
        self.reach = float(self.model.reach(self._tables, self.r_max))
        if skin is None:
            skin = self.r_min
            per = scene.periodic
            for ax in range(3):
                if per[ax]:
                    fit = (0.5 * (scene.hi[ax] - scene.lo[ax]) - 2 * self.r_max - self.reach) * (1 - 1e-9)
                    skin = min(skin, max(fit, 0.3 * self.r_min))
        if not (skin > 0 and math.isfinite(skin)):
            raise ValueError(f"Simulation: skin={skin} [m] must be finite and > 0")
        self.skin = float(skin)
        self.dt_fraction = float(dt_fraction)
        self.dt, self.dt_info = self._choose_dt(dt, P, impact_velocity, strict)
        cap = max(int(capacity or 0), n + int(reserve), 1)
        self.capacity = cap
        per = scene.periodic
        for ax in range(3):
            if per[ax] and (scene.hi[ax] - scene.lo[ax]) < 2 * (2 * self.r_max + self.skin + self.reach):
                raise ValueError(f"Scene: periodic axis {ax} has length {scene.hi[ax] - scene.lo[ax]} [m], "
                                 f"below twice the interaction range {2 * (2 * self.r_max + self.skin + self.reach)} [m]")
        wall_list = [(w.wall, scene.materials.index(w.material)) for w in scene.walls]
        # walls without a motion are compiled as walls at rest (Engine.wstatic); _set_poses holds them to it
        self._static_walls = [w.motion is None for w in scene.walls]
        self.engine = Engine(capacity=cap, real=self.real, model=self.model, walls=wall_list,
                             n_materials=self.n_materials, lo=scene.lo, hi=scene.hi, periodic=per,
                             gravity=scene.gravity, cell_size=2 * self.r_max + self.skin + self.reach,
                             cut_extra=self.skin + self.reach, reach=self.reach, pose_block=pose_block,
                             body_forces=body_forces, mesh_bin_size=2 * (self.r_max + self.skin + self.reach),
                             static_walls=self._static_walls, half_list=self._want_half(half_list),
                             options=engine_options)
        self._meshes = [(k, w.wall) for k, w in enumerate(scene.walls) if getattr(w.wall, "kind", "") == "mesh"]
        self._mesh_ref = {}
        self.body_forces = tuple(body_forces)
        for bf in self.body_forces:
            bf._prepare(self)
        for t, tab in zip(self.model.terms, self._tables):
            t._allocate(self.n_materials, self.real, tab)
        self.step = 0
        self.time = 0.0
        self._next_pid = 0
        self.removed = []           # list of dicts (step, time, ids, positions)
        self.n_removed = 0
        self.n_rebuilds = 0
        self.operations = []        # [operation, trigger, next_step]
        #: operations reporting contacts the engine's list does not hold (``frozen_contacts()``: pairs
        #: between two rowless particles, e.g. two sleepers, see ``taichidem.sleep``)
        self._contact_sources = []
        self._store = self.engine.new_store(1)
        self._upload(P)
        self.engine.upload_walls()
        self._set_poses(np.array([0.0]))
        self._rebuild_seconds = 0.0                    # wall time spent in neighbour rebuilds [s]
        self._rebuild(initial=True)
        # forces at t = 0; on the CPU with the block kernel, so that a run that never takes the per-step
        # path never compiles k_step
        if runtime.arch_name() == "cpu":
            self.engine.k_block_serial(self._store, 0, 0, math.inf, math.inf)
        else:
            self.engine.k_step(self._store, 0, 0, False)
        self.wall_time = 0.0
        #: run whole blocks of steps in one serial kernel launch on the CPU below ``serial_below``
        #: particles (default 1500, where per-step launches dominate small scenes, and every size on one
        #: CPU thread: one launch per rebuild interval; measured, the two kernels' pass over the pairs
        #: costs the same to within 0-4 %)
        auto = serial_below is None and runtime.cpu_threads() > 1
        if serial_below is None:
            serial_below = 1500 if runtime.cpu_threads() > 1 else 2 ** 31 - 1
        self.serial_steps = (runtime.arch_name() == "cpu" and n < serial_below)
        #: with several CPU threads and the default ``serial_below``, larger scenes pick, block by block,
        #: whichever of the parallel path (k_block_threaded, or per-step k_step without the half list) and the
        #: serial block kernel is faster (they are bit-identical, so only the run time depends on it):
        #: dense phases favour the parallel one, light ones (a thinning spreading heap) may favour the
        #: serial one. ``step_paths`` counts the blocks of each.
        self._auto_path = auto and runtime.arch_name() == "cpu" and not self.serial_steps
        # seconds per step of recent blocks, rebuilds excluded: one chooser for blocks of at least
        # SHORT_BLOCK steps, one for shorter ones (see _pick_path)
        self._paths = PathChooser()
        self._paths_short = PathChooser()
        self.step_paths = {"serial": 0, "parallel": 0}
        self._guards = _guards.RunGuards(self, self.guard_settings, P)

    def _want_half(self, half_list) -> bool:
        return Engine.list_layout(self.model, half_list)

    def _np_real(self):
        return np.float64 if runtime.precision() == "f64" else np.float32

    # ------------------------------------------------------------------ neighbour list
    def _rebuild(self, initial: bool = False):
        t0 = _time.perf_counter()
        try:
            self._rebuild_lists(initial)
        finally:
            self._rebuild_seconds += _time.perf_counter() - t0

    def _rebuild_lists(self, initial: bool = False):
        e = self.engine
        self._store, n_before, n_keep = e.rebuild(self._store, initial)
        if n_keep < n_before:
            ids = e.pid.to_numpy()[n_keep:n_before]
            xs = e.x.to_numpy()[n_keep:n_before]
            if getattr(self, "_guards", None) is not None and self._guards.active:
                self._guards.on_removed(ids, e.v.to_numpy()[n_keep:n_before])
            self.removed.append({"step": self.step, "time": self.time, "ids": ids, "positions": xs})
            self.n_removed += len(ids)
        self.n_rebuilds += 1
        for wi, msh in self._meshes:
            R, t = self._pose_at(wi)
            # grows the mesh's candidate storage if a particle has more triangles near it than slots
            # (and builds again from the previous lists, history included): never drops a contact
            msh.build_candidates(e, R, t, float(self.skin), initial=initial)
            self._mesh_ref[wi] = (R.copy(), t.copy())
        for bf in getattr(self, "body_forces", ()):
            bf._update(self)

    def set_pair(self, a, b, **properties) -> None:
        """Change pair properties (e.g. ``friction=0.2``, ``restitution=0.4``) of a running simulation.
        Coefficients are rewritten in place: nothing is recompiled. Same keys as ``Scene.set_pair``."""
        self.scene.set_pair(a, b, **properties)
        pairs = self.scene.pair_properties()
        tables = self.model._tables(pairs, self._active_pairs)
        reach = float(self.model.reach(tables, self.r_max))
        if reach > self.reach * (1 + 1e-12) + 1e-300:
            raise ValueError(f"Simulation.set_pair: the new properties extend the interaction range to "
                             f"{reach} m beyond the compiled {self.reach} m; build a new Simulation")
        for t, tab in zip(self.model.terms, tables):
            t._fill(tab)
        self._pairs, self._tables = pairs, tables

    # ------------------------------------------------------------------ running
    def add_operation(self, operation, trigger: Trigger | None = None):
        """Fire ``operation(sim)`` whenever ``trigger`` (default: ``operation.trigger``) is due.
        Returns the operation."""
        trig = trigger if trigger is not None else getattr(operation, "trigger", None)
        if trig is None:
            raise ValueError("Simulation.add_operation: no trigger given (e.g. Every(steps=1000))")
        if hasattr(operation, "attach"):
            operation.attach(self)
        self.operations.append([operation, trig, trig.next_step(self.step, self.dt)])
        return operation

    def run(self, steps: int | None = None, *, until: float | None = None, progress=None) -> "Simulation":
        """Advance by ``steps`` steps, or until simulated time ``until`` [s].

        ``progress``: ``True`` shows a bar (terminal, notebook) or timestamped lines (otherwise) on
        stderr; a callable is called with a :class:`taichidem.progress.ProgressInfo` at block boundaries;
        a :class:`taichidem.progress.Progress` is updated (and left open). Default ``None``: the
        reporter in :attr:`progress_hook` if one is set (a study's), else none."""
        self._check_alive()
        if (steps is None) == (until is None):
            raise ValueError("Simulation.run: give exactly one of steps= or until=")
        if steps is not None:
            if int(steps) != steps or steps < 0:
                raise ValueError(f"Simulation.run: steps={steps} must be a non-negative integer")
            target = self.step + int(steps)
        else:
            try:
                u = float(until)
            except (TypeError, ValueError):
                u = float("nan")
            if not math.isfinite(u):
                raise ValueError(f"Simulation.run: until={until!r} [s] must be a finite time")
            target = max(self.step, int(math.ceil(u / self.dt - 1e-9)))
        t0 = _time.perf_counter()
        prog, owned = self._progress_for(progress, target)
        chunk = self.engine.pose_block                 # steps between progress reports (grows to ~0.5 s of wall time)
        g = self._guards
        while self.step < target:
            nxt = min([target] + [op[2] for op in self.operations])
            if prog is not None:
                nxt, tb = min(nxt, self.step + chunk), _time.perf_counter()
            if g.active:
                # blocks of at most pose_block steps between guard checks (the same blocks as one long _advance);
                # a check before operations fire, so that every frame and checkpoint written passed them
                while self.step < nxt:
                    self._advance(min(nxt - self.step, self.engine.pose_block))
                    ops_due = self.step >= nxt and any(op[2] <= self.step for op in self.operations)
                    if g.due(end=self.step >= target, force=ops_due):
                        g.check()
            else:
                self._advance(nxt - self.step)
            for op in self.operations:
                if op[2] <= self.step:
                    op[0](self)
                    op[2] = op[1].next_step(self.step, self.dt)
            if prog is not None:
                chunk = self._progress_chunk(chunk, _time.perf_counter() - tb)
                prog.update(self)
        if owned:
            prog.close(self)
        self.wall_time += _time.perf_counter() - t0
        return self

    #: a :class:`taichidem.progress.Progress` that every :meth:`run` without ``progress=`` updates (set
    #: by a study for the length of its schedule); ``None``: no progress
    progress_hook = None

    def _progress_for(self, progress, target):
        if progress is None:
            return self.progress_hook, False
        from .progress import resolve
        return resolve(progress, total_time=target * self.dt, start_time=self.time, desc="Simulation.run")

    def _progress_chunk(self, chunk: int, seconds: float) -> int:
        """Steps of the next progress block: whole engine blocks, about 0.5 s of wall time each."""
        kb = self.engine.pose_block
        want = chunk * 2 if seconds <= 0 else int(chunk * 0.5 / seconds)
        return max(kb, min(chunk * 2, want) // kb * kb)

    #: blocks shorter than this many steps are timed by a chooser of their own: their fixed costs (the
    #: parallel launch wakes the thread pool, of order 1 ms, once per block) are not those of a full
    #: block. With one chooser, a run stepped one step at a time before long blocks (a warm-up, a viewer)
    #: ran a 20,000-sphere blade heap serially through its first ~900 long blocks' steps, 1.4x the
    #: parallel time there
    SHORT_BLOCK = 16

    def _chooser(self, kk: int) -> PathChooser:
        return self._paths if kk >= self.SHORT_BLOCK else self._paths_short

    def _pick_path(self, kk: int | None = None) -> BlockPath:
        """The path (serial block kernel or parallel) of the next block of ``kk`` steps (default: a full
        block), in auto mode (:class:`~taichidem.engine.PathChooser`)."""
        ch = self._chooser(self.engine.pose_block if kk is None else kk)
        return ch.choose(int(self.engine.n_particles[None]))

    def _advance(self, k: int):
        e = self.engine
        half_skin = 0.5 * self.skin
        while k > 0:
            kk = min(k, e.pose_block)
            times = (self.step + np.arange(kk + 1)) * self.dt
            self._set_poses(times)
            e.k_kick_drift()
            meshes = any(self.scene.walls[wi].motion is not None for wi, _ in self._meshes)
            mm = self._mesh_motion_steps() if meshes else None
            path = BlockPath.SERIAL if self.serial_steps else BlockPath.PARALLEL
            if self._auto_path:
                path = self._pick_path(kk)
                t_block, t_reb = _time.perf_counter(), self._rebuild_seconds
            serial = path is BlockPath.SERIAL
            self.step_paths[path.value] += 1
            if serial or e.threaded_blocks:
                # one launch per stretch between rebuilds: serial, or on all threads (k_block_threaded)
                kern = e.k_block_serial if serial else e.k_block_threaded
                if meshes:                          # (the field stays zero without moving meshes)
                    e.mesh_motion.from_numpy(mm)
                s = 1
                while s <= kk:
                    self._pose_index = s
                    s = int(kern(self._store, s, kk, half_skin, float(self.skin)))
                    if s <= kk:
                        self._pose_index = s
                        self._rebuild()
                        if meshes:                  # the bound restarts from the new reference poses
                            e.mesh_motion.from_numpy(self._mesh_motion_steps())
            else:
                for s in range(1, kk + 1):
                    self._pose_index = s
                    md = e.maxdisp[None]
                    if md > half_skin or (meshes and md + float(mm[s]) > self.skin):
                        self._rebuild()
                        if meshes:
                            mm = self._mesh_motion_steps()
                    if s < kk:
                        e.k_step(self._store, s, 1, True)
                    else:
                        e.k_step(self._store, s, 1, False)
            if self._auto_path:
                e.maxdisp[None]                     # wait for the block (a launch may return before it ends)
                t = (_time.perf_counter() - t_block - (self._rebuild_seconds - t_reb)) / kk
                # (the first block of each path compiled)
                self._chooser(kk).record(path, t, counted=self.step_paths[path.value] > 1)
            self.step += kk
            self.time = self.step * self.dt
            k -= kk

    def close(self) -> None:
        """Finalise every operation (writers flush and close their files). Sleeping particles
        (``taichidem.Sleep``) stay asleep: the state is valid as it is; ``Sleep.wake_all()`` wakes them."""
        for op, _, _ in self.operations:
            fin = getattr(op, "finalize", None)
            if fin is not None:
                fin(self)

    def _check_alive(self):
        if runtime.generation() != self._generation:
            raise RuntimeError("Simulation: taichidem.init() was called again; this simulation is gone")

    # ------------------------------------------------------------------ reading
    @property
    def n_particles(self) -> int:
        return int(self.engine.n_particles[None])

    def guard_report(self) -> dict:
        """What the run guards saw: number of checks, particles removed through open faces of the
        domain and through walls, the speed limit [m/s] and scale [m/s], whether the energy guard
        applies (closed scene), and the guards that warned."""
        return self._guards.report()

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy of the mobile particles [J] (sleeping particles
        are at rest: they add nothing)."""
        return float(self.engine.k_energy())

    def parameters(self) -> dict:
        """JSON-able description of the run (scene, model, dt, skin) for output files."""
        return {"scene": self.scene.describe(), "model": self.model.describe(), "dt": self.dt,
                "dt_info": self.dt_info, "skin": self.skin, "reach": self.reach,
                "precision": runtime.precision(), "arch": runtime.arch_name()}
