"""The Simulation: builds the engine for a scene and a contact model, advances it, fires operations."""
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

__all__ = ["Simulation", "rayleigh_time", "hertz_contact_time"]


def rayleigh_time(radius: float, density: float, shear_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time T_R = π R sqrt(ρ/G) / (0.1631 ν + 0.8766) [s]."""
    return math.pi * radius * math.sqrt(density / shear_modulus) / (0.1631 * poisson_ratio + 0.8766)


def hertz_contact_time(m_eff: float, r_eff: float, e_eff: float, v: float) -> float:
    """Elastic Hertz contact duration t_c = 2.87 (m*² / (R* E*² v))^(1/5) [s]."""
    return 2.87 * (m_eff ** 2 / (r_eff * e_eff ** 2 * v)) ** 0.2


def _rotation_change_norm(R, R0) -> float:
    """Upper bound on the spectral norm |R - R0|_2 [-] of the change between two rotation matrices:
    sqrt(3 - tr(R R0^T)) (= 2 sin(θ/2), θ the angle of R R0^T) plus 1e-14 under the root against the
    round-off of the trace; the exact norm (an SVD) if either matrix is not orthonormal."""
    if abs(float(np.vdot(R, R)) - 3.0) < 1e-9 and abs(float(np.vdot(R0, R0)) - 3.0) < 1e-9:
        return math.sqrt(max(3.0 - float(np.vdot(R, R0)), 0.0) + 1e-14)
    return float(np.linalg.norm(np.asarray(R) - np.asarray(R0), 2))


class Simulation(StateAccess, SceneChanges):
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

    # ------------------------------------------------------------------ set-up helpers
    def _choose_dt(self, dt, P, impact_velocity, strict):
        sc = self.scene
        mats = sc.materials
        n = len(P["radius"])
        v_imp = impact_velocity
        if v_imp is None:
            v0 = float(np.linalg.norm(P["velocity"], axis=1).max()) if n else 0.0
            H = float(sc.hi[2] - sc.lo[2]) if sc.gravity[2] != 0 else 0.0
            vg = math.sqrt(2 * float(np.linalg.norm(sc.gravity)) * H)
            vw = 0.0
            for w in sc.walls:
                if w.motion is not None and hasattr(w.motion, "pose"):
                    try:
                        for t in np.linspace(0, 1.0, 11):
                            vw = max(vw, float(np.linalg.norm(w.motion.pose(t).v)))
                    except Exception:
                        pass
            v_imp = max(v0, vg, vw, 0.1)
        t_r, t_c = math.inf, math.inf
        # the normal term declares its contact-time law (models.NormalHertz.contact_time_law); terms
        # without one (JKR, DMT) are Hertzian
        is_hooke = getattr(self.model.normal, "contact_time_law", "hertz") == "linear"
        # fixed particles (a rough substrate) never move: their own Rayleigh time does not limit dt
        mob = np.asarray(P.get("fixed", np.zeros(n)), bool) == 0 if n else np.zeros(0, bool)
        if n and not mob.any():
            mob = np.ones(n, bool)
        used = set(P["material"][mob].tolist()) if n else set(range(len(mats)))
        for mi in used:
            m = mats[mi]
            rmin = float(P["radius"][mob & (P["material"] == mi)].min()) if n else self.r_min
            mass = 4.0 / 3.0 * math.pi * rmin ** 3 * m.density
            if is_hooke:
                k = self._pairs[mi][mi]["stiffness"]
                t_c = min(t_c, math.pi * math.sqrt(0.5 * mass / k))
            else:
                if math.isfinite(m.youngs_modulus):
                    t_r = min(t_r, rayleigh_time(rmin, m.density, m.shear_modulus, m.poisson_ratio))
                E = self._pairs[mi][mi]["effective_modulus"]
                t_c = min(t_c, hertz_contact_time(0.5 * mass, 0.5 * rmin, E, v_imp))
        crit = min(t_r, t_c / 10.0)
        info = {"rayleigh_time": t_r, "contact_time": t_c, "impact_velocity": v_imp, "critical_dt": crit}
        if isinstance(dt, str):
            if dt != "auto":
                raise ValueError(f"Simulation: dt={dt!r} must be a number [s] or 'auto'")
            if not (0 < self.dt_fraction <= 1.0):
                raise ValueError(f"Simulation: dt_fraction={self.dt_fraction} must lie in (0, 1]")
            value = min(self.dt_fraction * t_r, t_c / 10.0)
            info["mode"] = "auto"
        else:
            value = float(dt)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"Simulation: dt={dt} [s] must be finite and > 0")
            info["mode"] = "explicit"
            mode = "error" if strict else self.guard_settings["dt"]      # the dt guard (taichidem.guards)
            _guards.dt_guard(value, info, mode)
        return value, info

    def _upload(self, P):
        e = self.engine
        n = len(P["radius"])
        N = e.N
        mats = self.scene.materials
        rho = np.array([mats[k].density for k in P["material"]]) if n else np.zeros(0)
        r = P["radius"]
        m = 4.0 / 3.0 * math.pi * r ** 3 * rho
        fixed = P["fixed"].astype(np.int32)
        pad3 = lambda a: np.concatenate([a, np.zeros((N - n, 3))]).astype(np.float64)  # noqa: E731
        pad1 = lambda a, dt=np.float64: np.concatenate([a, np.zeros(N - n)]).astype(dt)  # noqa: E731
        e.x.from_numpy(pad3(P["position"]).astype(self._np_real()))
        e.v.from_numpy((pad3(P["velocity"]) * (1 - pad1(fixed))[:, None]).astype(self._np_real()))
        e.w.from_numpy(pad3(P["angular_velocity"]).astype(self._np_real()))
        e.vp.copy_from(e.v)
        e.wp.copy_from(e.w)
        e.r.from_numpy(pad1(r).astype(self._np_real()))
        e.m.from_numpy(pad1(m).astype(self._np_real()))
        inv_m = np.where(fixed == 1, 0.0, 1.0 / np.where(m > 0, m, 1.0))
        inv_I = np.where(fixed == 1, 0.0, 1.0 / np.where(m > 0, 0.4 * m * r ** 2, 1.0))
        e.inv_m.from_numpy(pad1(inv_m).astype(self._np_real()))
        e.inv_I.from_numpy(pad1(inv_I).astype(self._np_real()))
        e.mat.from_numpy(pad1(P["material"], np.int32))
        e.pid.from_numpy(pad1(np.arange(n), np.int32))
        e.fixed.from_numpy(pad1(fixed, np.int32))
        e.n_particles[None] = n
        e.n_built[None] = 0
        e.nb_start.fill(0)
        self._next_pid = n
        e.dt[None] = self.dt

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

    # ------------------------------------------------------------------ walls
    def _set_poses(self, times: np.ndarray):
        e = self.engine
        nwf = max(1, e.nw)
        K = e.pose_block + 1
        R = np.tile(np.eye(3), (K, nwf, 1, 1))
        t = np.zeros((K, nwf, 3))
        v = np.zeros((K, nwf, 3))
        w = np.zeros((K, nwf, 3))
        for wi, entry in enumerate(self.scene.walls):
            if entry.motion is None:
                continue
            if self._static_walls[wi]:
                raise ValueError(f"Simulation: wall {entry.name!r} was added without a motion, and its forces "
                                 f"are compiled for a wall at rest; give it its motion with "
                                 f"Simulation.set_wall_motion (or motion=... in Scene.add_wall)")
            if hasattr(entry.motion, "poses"):          # vectorised (every taichidem Motion)
                nt = len(times)
                R[:nt, wi], t[:nt, wi], v[:nt, wi], w[:nt, wi] = entry.motion.poses(np.asarray(times, float))
            else:                                        # a duck-typed motion with pose(t) only
                for k, tt in enumerate(times):
                    p = entry.motion.pose(float(tt))
                    R[k, wi], t[k, wi], v[k, wi], w[k, wi] = p.R, p.t, p.v, p.omega
        nr = self._np_real()
        e.wR.from_numpy(R.astype(nr))
        e.wt.from_numpy(t.astype(nr))
        e.wv.from_numpy(v.astype(nr))
        e.ww.from_numpy(w.astype(nr))
        self._pose_now = (R[len(times) - 1], t[len(times) - 1], v[len(times) - 1], w[len(times) - 1])
        self._pose_block = (R, t)
        self._pose_index = 0

    def _pose_at(self, wi):
        R, t = self._pose_block
        return R[self._pose_index, wi], t[self._pose_index, wi]

    def _mesh_motion(self) -> float:
        """Upper bound [m] on the displacement of any mesh-wall point since its candidate lists were
        built, at the current pose index (see :meth:`_mesh_motion_steps`)."""
        return float(self._mesh_motion_steps()[self._pose_index])

    def _mesh_motion_steps(self) -> np.ndarray:
        """The bound of :meth:`_mesh_motion` [m] at every pose index of the current block (shape
        ``(pose_block + 1,)``; zeros without meshes). The per-step path and the serial multi-step kernel both read
        it, so their rebuild decisions are the same to the bit.

        A body point p moves by (R - R0) p + (t - t0) = (R - R0)(p - c) + [(R - R0) c + t - t0]; with c the
        centre and ρ the radius of a sphere around the vertices (body frame) the bound is
        |(R - R0) c + t - t0| + |R - R0|_2 ρ. It is exact for a translation and, unlike a bound about
        the body origin, stays tight for a mesh given in world coordinates that rotates about its own
        centre (a roller far from the origin). For rotations, |R - R0|_2 = |R R0^T - I|_2 = 2 sin(θ/2) =
        sqrt(3 - tr(R R0^T)) with θ the angle of R R0^T (no SVD); the 1e-14 keeps it an upper bound under
        the round-off of the trace; a non-orthonormal matrix gets the exact norm (an SVD)."""
        Rb, tb = self._pose_block
        d = np.zeros(Rb.shape[0])
        for wi, msh in self._meshes:
            R, t = Rb[:, wi], tb[:, wi]
            R0, t0 = self._mesh_ref[wi]
            c, rho = self._mesh_sphere(wi, msh)
            dR = R - R0
            a = np.einsum("kij,j->ki", dR, c) + (t - t0)
            lin = np.sqrt(np.einsum("ki,ki->k", a, a))
            orth = (np.abs(np.einsum("kij,kij->k", R, R) - 3.0) < 1e-9) & (abs(float(np.vdot(R0, R0)) - 3.0) < 1e-9)
            rot = np.sqrt(np.maximum(3.0 - np.einsum("kij,ij->k", R, R0), 0.0) + 1e-14)
            for k in np.nonzero(~orth)[0]:
                rot[k] = float(np.linalg.norm(dR[k], 2))
            d = np.maximum(d, lin + rot * rho)
        return d

    def _mesh_sphere(self, wi, msh):
        """Centre [m] (body frame) and radius [m] of a sphere holding every vertex of mesh ``wi``."""
        cache = self.__dict__.setdefault("_mesh_spheres", {})
        if wi not in cache:
            v = np.asarray(msh.vertices, dtype=np.float64)
            c = 0.5 * (v.min(axis=0) + v.max(axis=0))
            cache[wi] = (c, float(np.linalg.norm(v - c, axis=1).max()))
        return cache[wi]

    def wall_pose(self, name_or_index):
        """Current pose of a wall: dict with R (3,3), t [m], v [m/s], omega [rad/s]."""
        wi = self._wall_index(name_or_index)
        R, t, v, w = self._pose_now
        return {"R": R[wi].copy(), "t": t[wi].copy(), "v": v[wi].copy(), "omega": w[wi].copy()}

    def _wall_index(self, key):
        if isinstance(key, int):
            return key
        for k, w in enumerate(self.scene.walls):
            if w.name == key:
                return k
        raise KeyError(f"no wall named {key!r}; walls: {[w.name for w in self.scene.walls]}")

    def wall_reactions(self) -> dict:
        """Force [N] and torque [N m] (about the wall's pose origin) exerted by the particles on each
        wall during the last step: ``{name: (force (3,), torque (3,))}``."""
        if not self.scene.walls:
            return {}
        F = self.engine.wforce.to_numpy()
        T = self.engine.wtorque.to_numpy()
        return {w.name: (F[k].astype(float), T[k].astype(float)) for k, w in enumerate(self.scene.walls)}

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

    def restore(self, path) -> "Simulation":
        """Load the checkpoint file at ``path`` (written by ``io.save_checkpoint`` / ``io.Checkpointer``,
        ``.h5`` or ``.npz``) into this simulation, built from the same scene layout and model, and return
        it: the run continues bit-for-bit. The one public way to restore a checkpoint
        (``io.read_checkpoint(path)`` gives the state dict and the file's meta without loading)."""
        from .io.checkpoint import read_checkpoint
        st, _ = read_checkpoint(path)
        self.load_state_dict(st)
        return self

    def _check_alive(self):
        if runtime.generation() != self._generation:
            raise RuntimeError("Simulation: taichidem.init() was called again; this simulation is gone")

    # ------------------------------------------------------------------ reading
    @property
    def n_particles(self) -> int:
        return int(self.engine.n_particles[None])

    def snapshot(self, *, contacts: bool = False) -> dict:
        """Numpy copy of the state, ordered by particle id.

        Keys: ``id`` (N,), ``position`` (N,3) [m], ``velocity`` (N,3) [m/s], ``angular_velocity`` (N,3)
        [rad/s], ``radius`` (N,) [m], ``mass`` (N,) [kg], ``material`` (N,), ``fixed`` (N,) bool (fixed by
        the user, e.g. substrate spheres), ``sleeping`` (N,) bool (put to sleep by ``taichidem.Sleep``:
        powder at rest, velocities zero; ``fixed`` is False for it), ``force`` (N,3) [N], ``torque``
        (N,3) [N m] (a sleeper's are those of the step it fell asleep), ``time`` [s], ``step``. With ``contacts=True`` also
        ``contact_pairs`` (M,2) snapshot indices i<j, ``contact_overlap`` (M,) [m] (negative: gap of a
        cohesive bond), ``contact_normal`` (M,3) unit vector from j to i, ``contact_normal_force`` (M,)
        [N] on i along the normal (positive repulsive), ``contact_tangential_force`` (M,3) [N] on i,
        ``contact_touching`` (M,) bool and ``contact_bond`` (M,) bool (a cohesive bond acts).
        """
        self._check_alive()
        e = self.engine
        n = self.n_particles
        pid = e.pid.to_numpy()[:n]
        order = np.argsort(pid, kind="stable")
        g = lambda fld: fld.to_numpy()[:n][order].astype(np.float64)  # noqa: E731
        flag = e.fixed.to_numpy()[:n][order]
        snap = {"id": pid[order].astype(np.int64), "position": g(e.x), "velocity": g(e.v),
                "angular_velocity": g(e.w), "radius": g(e.r), "mass": g(e.m),
                "material": e.mat.to_numpy()[:n][order], "fixed": flag == 1, "sleeping": flag == 2,
                "force": g(e.f), "torque": g(e.tq), "time": self.time, "step": self.step}
        if contacts:
            snap.update(self._contacts(order))
        return snap

    def _raw_contacts(self):
        """Every neighbour entry evaluated for output (no history change): row index, partner index,
        overlap [m], normal (j to i), normal force [N], tangential force [N], flag (bit 0 touching, bit 1
        bond)."""
        e = self.engine
        M = int(e.total[None])
        nr = self._np_real()
        oi, oj = np.zeros(M, np.int32), np.zeros(M, np.int32)
        od, ofn = np.zeros(M, nr), np.zeros(M, nr)
        on, oft = np.zeros((M, 3), nr), np.zeros((M, 3), nr)
        fl = np.zeros(M, np.int32)
        if M:
            e.k_contacts(self._store, oi, oj, od, on, ofn, oft, fl)
        return oi, oj, od, on, ofn, oft, fl

    def _contacts(self, order):
        e = self.engine
        oi, oj, od, on, ofn, oft, fl = self._raw_contacts()
        nr = self._np_real()
        rank = np.empty(len(order), np.int64)
        rank[order] = np.arange(len(order))
        i, j = rank[oi], rank[oj]
        # rowless partners: user-fixed (1) and sleeping (2) particles have no row
        fx = e.fixed.to_numpy()[: self.n_particles] != 0
        active = (fl & 3) > 0
        # each pair is listed from both sides unless one partner is rowless (or the list is a half list)
        keep = active & ((i < j) | fx[oj] | e.half)
        i, j, od, on, ofn, oft, fl = i[keep], j[keep], od[keep], on[keep], ofn[keep], oft[keep], fl[keep]
        # pairs between two rowless particles (two sleepers) from the operations that froze them
        for src in self._contact_sources:
            fz = src.frozen_contacts()
            if not len(fz["pi"]):
                continue
            spid = e.pid.to_numpy()[: self.n_particles][order].astype(np.int64)   # sorted ids
            pos_i = np.searchsorted(spid, fz["pi"])
            pos_j = np.searchsorted(spid, fz["pj"])
            ok = (pos_i < len(spid)) & (pos_j < len(spid))
            ok[ok] &= (spid[pos_i[ok]] == fz["pi"][ok]) & (spid[pos_j[ok]] == fz["pj"][ok])
            i = np.concatenate([i, pos_i[ok]])
            j = np.concatenate([j, pos_j[ok]])
            od = np.concatenate([od, fz["d"][ok].astype(nr)])
            on = np.concatenate([on, fz["n"][ok].astype(nr)])
            ofn = np.concatenate([ofn, fz["fn"][ok].astype(nr)])
            oft = np.concatenate([oft, fz["ft"][ok].astype(nr)])
            fl = np.concatenate([fl, fz["flag"][ok]])
        a, b = i, j
        sw = a > b
        nrm = on.astype(float)
        ft = oft.astype(float)
        nrm[sw] *= -1.0
        ft[sw] *= -1.0
        pairs = np.stack([np.where(sw, b, a), np.where(sw, a, b)], axis=1) if len(a) else np.zeros((0, 2), np.int64)
        return {"contact_pairs": pairs, "contact_overlap": od.astype(float), "contact_normal": nrm,
                "contact_normal_force": ofn.astype(float), "contact_tangential_force": ft,
                "contact_touching": (fl & 1) > 0, "contact_bond": (fl & 2) > 0}

    def insert_particles(self, *, positions, radii, material, velocities=None, angular_velocities=None) -> np.ndarray:
        """Insert spheres during a run (dosing): positions (K,3) [m], radii (K,) [m], velocities (K,3)
        [m/s]. ``material`` must be one the simulation was built with. The neighbour list is rebuilt
        at once. Returns the new particle ids. Raises if the capacity (``capacity=``/``reserve=`` at
        construction) or the compiled largest radius would be exceeded."""
        self._check_alive()
        x = np.asarray(positions, float).reshape(-1, 3)
        k = len(x)
        r = np.broadcast_to(np.asarray(radii, float), (k,)).copy()
        names = [m.name for m in self.scene.materials]
        if getattr(material, "name", None) not in names:
            raise ValueError(f"Simulation.insert_particles: material {getattr(material, 'name', material)!r} is "
                             f"not in this simulation (materials: {names}); add it to the scene before building")
        mi = names.index(material.name)
        if not any(self._active_pairs[mi]):
            raise ValueError(f"Simulation.insert_particles: material {material.name!r} was a wall-only material "
                             f"at build time; its particle pairs were not compiled (declare it with scene.add_material before "
                             f"building)")
        if k == 0:
            return np.zeros(0, np.int64)
        if np.any(~np.isfinite(r)) or np.any(r <= 0):
            raise ValueError("Simulation.insert_particles: radii must be finite and > 0 [m]")
        if r.max() > self.r_max * (1 + 1e-12):
            raise ValueError(f"Simulation.insert_particles: radius {r.max()} m exceeds the compiled largest radius "
                             f"{self.r_max} m (give max_radius= when building the Simulation)")
        n = self.n_particles
        if n + k > self.capacity:
            raise ValueError(f"Simulation.insert_particles: {n} + {k} particles exceed the capacity {self.capacity} "
                             f"(give reserve= or capacity= when building the Simulation)")
        v = np.zeros((k, 3)) if velocities is None else np.asarray(velocities, float).reshape(k, 3)
        w = np.zeros((k, 3)) if angular_velocities is None else np.asarray(angular_velocities, float).reshape(k, 3)
        m = 4.0 / 3.0 * math.pi * r ** 3 * self.scene.materials[mi].density
        e = self.engine
        nr = self._np_real()
        ids = np.arange(self._next_pid, self._next_pid + k)
        for name, val in (("x", x), ("v", v), ("vp", v), ("w", w), ("wp", w), ("x_ref", x)):
            full = getattr(e, name).to_numpy()
            full[n:n + k] = val
            getattr(e, name).from_numpy(full.astype(nr))
        for name, val, dt in (("r", r, nr), ("m", m, nr), ("inv_m", 1 / m, nr), ("inv_I", 1 / (0.4 * m * r ** 2), nr),
                              ("mat", np.full(k, mi), np.int32), ("pid", ids, np.int32), ("fixed", np.zeros(k), np.int32)):
            full = getattr(e, name).to_numpy()
            full[n:n + k] = val
            getattr(e, name).from_numpy(full.astype(dt))
        f = e.f.to_numpy(); f[n:n + k] = m[:, None] * self.scene.gravity; e.f.from_numpy(f.astype(nr))
        tq = e.tq.to_numpy(); tq[n:n + k] = 0.0; e.tq.from_numpy(tq)
        wh = e.whist.to_numpy(); wh[n:n + k] = 0.0; e.whist.from_numpy(wh)
        for _, msh in self._meshes:
            c = msh.cnt.to_numpy(); c[n:n + k] = 0; msh.cnt.from_numpy(c)
        e.n_particles[None] = n + k
        self._next_pid += k
        self.n_inserted = getattr(self, "n_inserted", 0) + k
        self._guards.note_speeds(v)
        self._rebuild()
        return ids

    # ------------------------------------------------------------------ checkpoints
    _ENGINE_FIELDS = ("x", "v", "w", "f", "tq", "vp", "wp", "x_ref", "r", "m", "inv_m", "inv_I", "mat", "pid",
                      "fixed", "nb_start", "nb_cnt", "whist")

    def state_dict(self) -> dict:
        """Everything needed to continue this run bit-for-bit on the same backend: particle state,
        neighbour list with contact history, wall contact history, counters and operation states
        (operations with ``state_dict()``). Arrays are numpy; see ``io.checkpoint`` for files."""
        e = self.engine
        st = {"fields": {k: getattr(e, k).to_numpy() for k in self._ENGINE_FIELDS}}
        M = int(e.total[None])
        st["store"] = {"j": self._store.j.to_numpy()[:M], "pid": self._store.pid.to_numpy()[:M],
                       "hist": self._store.hist.to_numpy()[:M]}
        st["meshes"] = {str(wi): {"cand": m.cand.to_numpy(), "cnt": m.cnt.to_numpy(), "hist": m.hist.to_numpy(),
                                  "R0": self._mesh_ref[wi][0], "t0": self._mesh_ref[wi][1]}
                        for wi, m in self._meshes}
        st["scalars"] = {"np": int(e.n_particles[None]), "n_built": int(e.n_built[None]), "maxdisp": float(e.maxdisp[None]),
                         "total": M, "step": self.step, "time": self.time, "next_pid": self._next_pid,
                         "n_removed": self.n_removed, "n_rebuilds": self.n_rebuilds, "dt": self.dt,
                         "half_list": bool(e.half)}
        st["removed"] = [dict(r) for r in self.removed]
        st["operations"] = [op[0].state_dict() if hasattr(op[0], "state_dict") else None for op in self.operations]
        st["operation_next"] = [int(op[2]) for op in self.operations]
        st["walls"] = self._wall_layout()                  # walls taken out or put in (scene_changes)
        st["wall_changes"] = [dict(c) for c in self.wall_changes]
        return st

    def load_state_dict(self, st: dict) -> None:
        """Restore a :meth:`state_dict` taken from a simulation of the same scene and model (walls the
        checkpoint's run had taken out are taken out here, see :meth:`remove_wall`)."""
        sc = st["scalars"]
        if float(sc["dt"]) != self.dt:
            raise ValueError(f"Simulation.load_state_dict: checkpoint dt={sc['dt']} s differs from {self.dt} s")
        st = self._match_wall_layout(st)                   # the checkpoint's walls (scene_changes)
        e = self.engine
        for k in self._ENGINE_FIELDS:
            arr = np.asarray(st["fields"][k])
            fld = getattr(e, k)
            if arr.shape != fld.shape and arr.shape[: len(fld.shape)] != fld.shape:
                raise ValueError(f"Simulation.load_state_dict: field {k} has shape {arr.shape}, expected {fld.shape} "
                                 f"(different capacity or layout)")
            fld.from_numpy(np.ascontiguousarray(arr))
        M = int(sc["total"])
        if M > self._store.capacity:
            self._store = e.new_store(int(max(1.5 * M, 1024)))
        rows_st = {k: np.asarray(st["store"][k]) for k in ("j", "pid", "hist")}
        if bool(sc.get("half_list", False)) != e.half and M:
            rows_st, M = self._convert_list(st, rows_st, to_half=e.half)
            if M > self._store.capacity:
                self._store = e.new_store(int(max(1.5 * M, 1024)))
        for k in ("j", "pid", "hist"):
            full = getattr(self._store, k).to_numpy()
            full[:M] = rows_st[k]
            getattr(self._store, k).from_numpy(full)
        for wi, m in self._meshes:
            d = st["meshes"][str(wi)]
            m.load_candidates(e, d["cand"], d["cnt"], d["hist"])       # grows to the saved slot count
            self._mesh_ref[wi] = (np.asarray(d["R0"]), np.asarray(d["t0"]))
        e.n_particles[None] = int(sc["np"]); e.n_built[None] = int(sc["n_built"])
        e.maxdisp[None] = sc["maxdisp"]; e.total[None] = M
        e.k_mark_in_contact(self._store)
        if e.half:
            e.k_span(self._store)
        self.step, self.time = int(sc["step"]), float(sc["time"])
        self._next_pid, self.n_removed, self.n_rebuilds = int(sc["next_pid"]), int(sc["n_removed"]), int(sc["n_rebuilds"])
        self.removed = [dict(r) for r in st.get("removed", [])]
        self.wall_changes[:] = [dict(c) for c in st.get("wall_changes", [])]
        self._set_poses(np.array([self.time]))
        for op, s_op, nxt in zip(self.operations, st.get("operations", []), st.get("operation_next", [])):
            if s_op is not None and hasattr(op[0], "load_state_dict"):
                op[0].load_state_dict(s_op)
            op[2] = nxt
        self._guards.restart()
        # wall reactions of the last step are recomputed by the next step

    def _convert_list(self, st, rows_st, to_half):
        """A checkpoint's neighbour list in the other layout: full (both directions) to half (the
        owner's entry of each pair, ``Engine._owns_pair``) or back (each entry mirrored into the
        partner's row, the history with the model's parity). Rewrites the engine's row starts and
        counts; returns the new entries and their number."""
        e = self.engine
        f = st["fields"]
        nb = int(st["scalars"]["n_built"])
        nbs = np.asarray(f["nb_start"])[: nb + 1]
        rows = np.repeat(np.arange(nb), np.diff(nbs))
        jj = rows_st["j"].astype(np.int64)
        fixed = np.asarray(f["fixed"])
        if to_half:
            d = (jj - rows) % max(nb, 1)
            keep = (fixed[jj] != 0) | (2 * d < nb) | ((2 * d == nb) & (jj > rows))
            rows, out = rows[keep], {k: v[keep] for k, v in rows_st.items()}
        else:
            mir = fixed[jj] == 0
            H = rows_st["hist"].reshape(len(jj), -1).shape[1]
            par = np.asarray(self.model.history_parity() or (1,) * H, float)[:H]
            hm = rows_st["hist"][mir] * par.reshape((1,) + rows_st["hist"].shape[1:])
            pid = np.asarray(f["pid"])
            rows2 = np.concatenate([rows, jj[mir]])
            out = {"j": np.concatenate([rows_st["j"], rows[mir].astype(rows_st["j"].dtype)]),
                   "pid": np.concatenate([rows_st["pid"], pid[rows[mir]].astype(rows_st["pid"].dtype)]),
                   "hist": np.concatenate([rows_st["hist"], hm.astype(rows_st["hist"].dtype)])}
            order = np.argsort(rows2, kind="stable")
            rows, out = rows2[order], {k: v[order] for k, v in out.items()}
        cnt = np.bincount(rows, minlength=nb).astype(np.int32)
        start = e.nb_start.to_numpy()
        start[: nb + 1] = np.concatenate([[0], np.cumsum(cnt)])
        start[nb + 1:] = len(rows)
        e.nb_start.from_numpy(start)
        c = e.nb_cnt.to_numpy()
        c[:nb] = cnt
        e.nb_cnt.from_numpy(c)
        return out, len(rows)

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
