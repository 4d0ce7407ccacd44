"""The spreading schedule: :class:`SpreadingStudy` (settle, stroke, return, lower, dose, measure), a
resumable state machine saved with every checkpoint of its Simulation."""
from __future__ import annotations

import math
import time as _time
import warnings

import numpy as np

from .. import metrics as _metrics
from ..geometry.motion import Motion
from ..insertion import fill_box
from ..materials import Material
from ..scene import Scene
from ..simulation import Simulation
from .bed import SpreadingResult, _free_only, bed_metrics
from .recoater import RecoaterMotion

__all__ = ["SpreadingStudy"]


def _d_max(psd) -> float:
    """Largest diameter [m] the PSD can draw; for an unbounded PSD (Normal, LogNormal) its
    1 − 1e-6 quantile (what a heap of 10^5 particles practically reaches)."""
    d = float(psd.support()[1]) if hasattr(psd, "support") else float(psd.ppf(1.0))
    if not math.isfinite(d):
        d = float(psd.ppf(1.0 - 1e-6))
    return d


def _fresh_position() -> dict:
    """Where a study's schedule stands: ``phase`` (settle, piston, spread, return, done) of layer
    ``layer``, whether its motion was already scheduled (``started``), the settling's start time ``t0``
    [s], kinetic-energy threshold ``ke`` [J], minimum time ``tmin`` [s] and next check step ``s_next``
    (-1: none yet), the metrics of the layers spread so far, and the schedule's start and planned end
    times ``t_start``, ``t_plan`` [s] (set when it starts: a resumed run reports progress against the
    whole schedule)."""
    return {"phase": "settle", "layer": 0, "started": False, "t0": 0.0, "ke": 0.0, "tmin": 0.0, "s_next": -1,
            "layers": []}


def _plain(d: dict) -> dict:
    """A flat metrics dict with Python numbers only (storable in a checkpoint, JSON-serialisable)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, (bool, np.bool_)):
            out[str(k)] = bool(v)
        elif isinstance(v, (int, np.integer)):
            out[str(k)] = int(v)
        elif isinstance(v, (float, np.floating)):
            out[str(k)] = float(v)
        else:
            out[str(k)] = v
    return out


class _Never:
    """Trigger that never fires (an operation that only carries state in checkpoints)."""

    def next_step(self, step: int, dt: float) -> int:
        return 2 ** 62


class _ScheduleState:
    """Operation attached by :meth:`SpreadingStudy.build`: it never fires, and its ``state_dict`` is the
    study's schedule state, so every checkpoint of the Simulation (``io.save_checkpoint``, a
    ``Checkpointer``, ``taichidem run``) also holds where the schedule stands and
    ``Simulation.restore`` puts the study back there."""

    def __init__(self, study):
        self.study = study
        self.trigger = _Never()

    def __call__(self, sim):
        pass

    def state_dict(self) -> dict:
        return self.study._schedule_state()

    def load_state_dict(self, state: dict) -> None:
        self.study._load_schedule_state(state)


class SpreadingStudy:
    """A prepared spreading study (scene + recoater motion + schedule). Build with :func:`blade_study`
    or :func:`roller_study`; run with :meth:`run`."""

    def __init__(self, *, scene: Scene, recoater: str, motion: RecoaterMotion, platform_motion: RecoaterMotion,
                 material: Material, psd, gap: float, speed: float, spin: float, plate_length: float,
                 width: float, heap_lo, heap_hi, heap_fraction: float, recoater_start: float,
                 layers: int, layer_thickness: float, seed: int, lift: float, periodic: bool,
                 gate: dict | None = None, piston: dict | None = None):
        self.scene, self.recoater = scene, recoater
        # gate: {"motion", "x0", "x1", "bottom", "top", "open_dz"} holds the heap until the stroke starts
        self.gate = gate
        self._gate_open = False
        # piston: {"motion", "x0", "x1", "rises" (per layer, m), "speed" (m/s)} of a feed box (the Al2O3 roller-spreading paper)
        self.piston = piston
        self.motion, self.platform_motion = motion, platform_motion
        self.material, self.psd = material, psd
        self.gap, self.speed, self.spin = gap, speed, spin
        self.plate_length, self.width = plate_length, width
        self.heap_lo, self.heap_hi, self.heap_fraction = np.asarray(heap_lo), np.asarray(heap_hi), heap_fraction
        self.recoater_start = recoater_start
        self.layers, self.layer_thickness = layers, layer_thickness
        self.seed, self.lift, self.periodic = seed, lift, periodic
        self.overtravel: float | None = None   # [m] beyond the plate's end per pass (None: 4 gaps + 0.1 mm)
        self.sim: Simulation | None = None
        self.sleep = None                  # the Sleep operation, if attached (attach_sleep)
        self.n_inserted = scene.n_particles
        self._pos = _fresh_position()

    def build(self, model, *, sleep=None, **sim_kw) -> Simulation:
        """Build the Simulation (``sim_kw`` go to :class:`Simulation`: dt, skin, ...). ``sleep``:
        attach a :class:`~taichidem.Sleep` operation (see :meth:`attach_sleep`)."""
        n = self.scene.n_particles
        sim_kw.setdefault("reserve", int(n * (self.layers - 1) * 1.2) + 16)
        if self.layers > 1 or self.piston is not None:
            # later doses may draw larger spheres than the first heap holds
            sim_kw.setdefault("max_radius", 0.5 * _d_max(self.psd))
        sim_kw.setdefault("impact_velocity", max(self.speed + abs(self.spin) * 1e-3, 0.1))
        self.sim = Simulation(self.scene, model, **sim_kw)
        self.sim.add_operation(_ScheduleState(self))
        if sleep:
            self.attach_sleep(sleep)
        return self.sim

    def attach_sleep(self, sleep=True):
        """Put powder at rest to sleep with the recoater as the active window (issue #9). ``sleep``:
        ``True`` (defaults below), a dict of :class:`~taichidem.Sleep` arguments overriding them (plus
        ``every`` [steps] between checks, default 100), or a ready ``Sleep`` (its own ``trigger`` or
        every 100 steps). Defaults: ``speed`` 1 % of the recoater speed [m/s], ``checks`` 3,
        ``recoater`` this study's recoater, ``window`` 4 d_max [m], ``lookahead`` the heap length plus
        2 d_max [m] (the heap the recoater pushes stays awake), ``batch`` 0.1 (ready particles sleep
        when they are a tenth of the awake ones: a layer forms grain by grain, and each transition
        rebuilds the neighbour list). Returns the operation."""
        from ..sleep import Sleep
        from ..triggers import Every
        if self.sim is None:
            raise RuntimeError("SpreadingStudy.attach_sleep: build() the Simulation first")
        if isinstance(sleep, Sleep):
            op, trig = sleep, getattr(sleep, "trigger", None) or Every(steps=100)
        else:
            kw = {} if sleep is True else dict(sleep)
            every = kw.pop("every", 100)
            dmax = _d_max(self.psd)
            kw.setdefault("speed", 0.01 * self.speed)
            kw.setdefault("checks", 3)
            kw.setdefault("recoater", self.recoater)
            kw.setdefault("window", 4 * dmax)
            kw.setdefault("lookahead", float(self.heap_hi[0] - self.heap_lo[0]) + 2 * dmax)
            kw.setdefault("batch", 0.1)
            op, trig = Sleep(**kw), Every(steps=every)
        self.sleep = self.sim.add_operation(op, trig)
        return self.sleep

    def settle(self, *, max_time: float = 0.02, ke_per_particle: float | None = None, check_every: int = 500,
               min_time: float | None = None, _state: dict | None = None) -> float:
        """Run with the recoater parked until the kinetic energy per particle falls below
        ``ke_per_particle`` [J] (default: that of the median particle moving at 1 mm/s) or ``max_time``
        [s] of simulated time has passed. The criterion is only checked after ``min_time`` [s]
        (default: the time a loose heap of ``heap_fraction`` needs to fall to a packing of 0.6,
        √(2 Δh / g) with Δh = (1 − heap_fraction/0.6) × heap height): powder released at rest has a
        small kinetic energy at first without being settled. Returns the settling time [s]."""
        sim = self.sim
        # _state: the schedule's position (resumable settling: start time, threshold and next check
        # step are kept there, so a run continued from a checkpoint checks at the same steps)
        st = _state if _state is not None else {"started": False, "s_next": -1}
        if not st["started"]:
            if ke_per_particle is None:
                rm = float(np.median(sim.snapshot()["radius"]))
                ke_per_particle = 0.5 * 4 / 3 * math.pi * rm ** 3 * self.material.density * 1e-3 ** 2
            if min_time is None:
                g = float(np.linalg.norm(self.scene.gravity)) or 9.81
                dh = max(0.0, 1.0 - self.heap_fraction / 0.6) * float(self.heap_hi[2] - self.heap_lo[2])
                min_time = math.sqrt(2.0 * dh / g)
            st.update(started=True, t0=float(sim.time), ke=float(ke_per_particle),
                      tmin=min(float(min_time), float(max_time)), s_next=-1)
        t0 = st["t0"]
        if st["tmin"] > 0:
            sim.run(until=t0 + st["tmin"])
        if st["s_next"] < 0:
            st["s_next"] = int(sim.step)
        while True:
            if sim.step < st["s_next"]:
                sim.run(steps=st["s_next"] - sim.step)
            if not sim.time - t0 < max_time:
                break
            if sim.kinetic_energy() < st["ke"] * max(sim.n_particles, 1):
                break
            st["s_next"] = int(sim.step) + int(check_every)
        return sim.time - t0

    def state_dict(self) -> dict:
        """The study's schedule state — the strokes of every ``RecoaterMotion`` (recoater, platform,
        piston) and the jumps of every wall's motion (the gate's), the gate and piston bookkeeping, the dose counts — plus the
        Simulation's ``state_dict()`` once built. :meth:`load_state_dict` goes back to it (e.g. to run
        several strokes from one settled heap)."""
        return dict(self._schedule_state(), sim=self.sim.state_dict() if self.sim is not None else None)

    def _schedule_state(self) -> dict:
        """:meth:`state_dict` without the Simulation: motions, gate and piston bookkeeping (without their
        live motion objects), dose counts and the schedule's position (phase, layer, settling state,
        metrics of the layers spread so far)."""
        motions = [(list(w.motion.strokes) if isinstance(w.motion, RecoaterMotion) else [], list(w.motion.jumps))
                   if isinstance(w.motion, Motion) else None for w in self.scene.walls]
        bare = lambda d: None if d is None else {k: v for k, v in d.items() if k != "motion"}  # noqa: E731
        pos = dict(self._pos, layers=[_plain(m) for m in self._pos["layers"]])
        return {"motions": motions, "gate": bare(self.gate), "gate_open": self._gate_open,
                "piston": bare(self.piston), "n_inserted": int(self.n_inserted),
                "doses": [int(n) for n in getattr(self, "_doses", [])], "position": pos}

    def _load_schedule_state(self, state: dict) -> None:
        for w, m in zip(self.scene.walls, state["motions"]):
            if m is not None:
                if isinstance(w.motion, RecoaterMotion):
                    w.motion.strokes[:] = [(float(a), float(b), np.asarray(v, float), float(om)) for a, b, v, om in m[0]]
                w.motion.jumps[:] = [(float(t), np.asarray(d, float)) for t, d in m[1]]
        # the gate and piston dicts hold their wall's live motion object: keep it (a state that went
        # through pickle or a checkpoint holds a copy, and strokes added to a copy would never move the wall)
        for live, saved in ((self.gate, state["gate"]), (self.piston, state["piston"])):
            if saved is not None:
                motion = live["motion"]
                live.clear()
                live.update(saved)
                live["motion"] = motion
        self._gate_open = bool(state["gate_open"])
        self.n_inserted = int(state["n_inserted"])
        self._doses = [int(n) for n in state["doses"]]
        if "position" in state:
            pos = dict(state["position"])
            pos["layers"] = [dict(m) for m in pos["layers"]]
            self._pos = pos

    def load_state_dict(self, state: dict) -> None:
        """Restore what :meth:`state_dict` returned (the Simulation's state too, if it was saved)."""
        self._load_schedule_state(state)
        if state["sim"] is not None:
            if self.sim is None:
                raise RuntimeError("SpreadingStudy.load_state_dict: build() the Simulation first")
            self.sim.load_state_dict(state["sim"])

    def open_gate(self):
        """Take the heap's gate out of the way (a velocity-free jump of its motion upward,
        ``geometry.Motion.add_jump``) so the recoater can push."""
        g = self.gate
        if g is None or self._gate_open:
            return
        g["motion"].add_jump(time=self.sim.time, displacement=[0.0, 0.0, g["open_dz"]])
        g["offset"] = g.get("offset", 0.0) + g["open_dz"]
        self._gate_open = True

    def close_gate(self):
        """Put the gate back at the front of the heap region, its lower edge just above any powder
        under it (the spread layer), so that a new dose can settle against it."""
        g = self.gate
        if g is None or not self._gate_open:
            return
        snap = self.sim.snapshot()
        x, r = snap["position"], snap["radius"]
        under = (x[:, 0] + r > g["x0"]) & (x[:, 0] - r < g["x1"])
        bottom = g["bottom"]
        if under.any():
            bottom = max(bottom, float((x[under, 2] + r[under]).max()) + 1e-6)
        want = bottom - g["bottom"]          # offset that puts the lower edge at `bottom`
        g["motion"].add_jump(time=self.sim.time, displacement=[0.0, 0.0, want - g["offset"]])
        g["offset"] = want
        self._gate_open = False

    def raise_piston(self, k: int, _state: dict | None = None):
        """Raise the feed piston by the dose of layer ``k`` (the Al2O3 roller-spreading paper's feed box)."""
        if self.piston is None:
            return
        pz = self.piston
        if _state is not None and _state["started"]:       # resumed while rising: the stroke is scheduled
            self.sim.run(until=pz["motion"].end_time())
            return
        rise = pz["rises"][k]
        if k == 0:
            # first bring the settled powder's surface up to the plate level
            snap = self.sim.snapshot()
            x, r = snap["position"], snap["radius"]
            inside = (x[:, 0] > pz["x0"]) & (x[:, 0] < pz["x1"]) & (x[:, 2] < 0.0)
            if inside.any():
                rise += max(0.0, -float(np.percentile(x[inside, 2] + r[inside], 90)))
        dur = rise / pz["speed"]
        pz["motion"].add_stroke(start=self.sim.time, duration=dur, velocity=[0.0, 0.0, pz["speed"]])
        pz["raised"] = pz.get("raised", 0.0) + rise
        if _state is not None:
            _state["started"] = True
        self.sim.run(until=pz["motion"].end_time())

    def _overtravel(self) -> float:
        """How far [m] the recoater's leading point travels beyond the end of the plate in a pass:
        ``overtravel`` if set, else 4 gaps + 0.1 mm."""
        return 4 * self.gap + 1e-4 if self.overtravel is None else float(self.overtravel)

    def spread_layer(self, _state: dict | None = None):
        """One pass: the recoater travels from its start to beyond the end of the plate."""
        sim = self.sim
        if _state is not None and _state["started"]:       # resumed mid-stroke: the stroke is scheduled
            sim.run(until=self.motion.end_time())
            self._warn_powder_over_blade()
            return self.motion.strokes[-1][1] - self.motion.strokes[-1][0]
        self._warn_heap_above_blade()
        self.open_gate()
        dist = self.plate_length - self.recoater_start + self._overtravel()
        dur = dist / self.speed
        self.motion.add_stroke(start=sim.time, duration=dur, velocity=[self.speed, 0, 0], spin=self.spin)
        if _state is not None:
            _state["started"] = True
        sim.run(until=self.motion.end_time())
        self._warn_powder_over_blade()
        return dur

    def _return_and_lower(self, _state: dict | None = None):
        sim = self.sim
        if _state is not None and _state["started"]:       # resumed on the way back: strokes scheduled
            sim.run(until=self.motion.end_time())
            return
        # lift, return and lower the recoater quickly (no powder contact), lower the platform
        back = self.plate_length - self.recoater_start + self._overtravel()
        vret = 10 * self.speed
        t = sim.time
        self.motion.add_stroke(start=t, duration=self.lift / vret, velocity=[0, 0, vret])
        t = self.motion.end_time()
        self.motion.add_stroke(start=t, duration=back / vret, velocity=[-vret, 0, 0])
        t = self.motion.end_time()
        self.motion.add_stroke(start=t, duration=self.lift / vret, velocity=[0, 0, -vret])
        vp = self.layer_thickness / (back / vret)
        self.platform_motion.add_stroke(start=sim.time, duration=back / vret, velocity=[0, 0, -vp])
        if _state is not None:
            _state["started"] = True
        sim.run(until=self.motion.end_time())

    def _blade_box(self):
        """The blade's box (lo, hi) [m] at its pose now, the free grains' positions and radii [m]; None
        for a recoater that is not a box (a roller) or an empty scene."""
        from ..geometry import WallBox
        ent = next((w for w in self.scene.walls if w.name == self.recoater), None)
        if ent is None or not isinstance(ent.wall, WallBox) or self.sim is None:
            return None
        s = self.sim.snapshot()
        free = ~s["fixed"]
        x, r = s["position"][free], s["radius"][free]
        if not len(r):
            return None
        t = np.asarray(self.motion.pose(float(self.sim.time)).t, float)
        return np.asarray(ent.wall.lo, float) + t, np.asarray(ent.wall.hi, float) + t, x, r

    def _warn_heap_above_blade(self):
        """Before the stroke: warn if the settled heap stands above the blade's top within a blade height
        ahead of it: pushed, it will spill over the blade onto the layer behind (``blade_height`` [m])."""
        got = self._blade_box()
        if got is None:
            return
        lo, hi, x, r = got
        near = (x[:, 0] > hi[0]) & (x[:, 0] < hi[0] + (hi[2] - lo[2]))
        if not near.any():
            return
        top = float((x[near, 2] + r[near]).max())
        if top > hi[2]:
            warnings.warn(f"SpreadingStudy: before layer {self._pos['layer'] + 1}'s stroke the heap ahead of the "
                          f"{self.recoater} stands {(top - hi[2]) * 1e3:.3g} mm above its top (heap top "
                          f"{top * 1e3:.4g} mm, {self.recoater} top {hi[2] * 1e3:.4g} mm): pushed, it will spill "
                          f"over onto the layer; a taller {self.recoater} (blade_height [m]) or a lower heap",
                          stacklevel=3)

    def _warn_powder_over_blade(self):
        """After the stroke: warn if grains lie on the blade's top or behind it above its lower edge (the
        pushed heap climbed over a blade too low for it); a fast return would throw them over the layer."""
        got = self._blade_box()
        if got is None:
            return
        lo, hi, x, r = got
        d = 2 * float(r.max())
        on_top = (x[:, 0] > lo[0] - d) & (x[:, 0] < hi[0] + d) & (x[:, 2] - r > hi[2] - 0.5 * d)
        behind = (x[:, 0] < lo[0]) & (x[:, 0] > lo[0] - 2 * d) & (x[:, 2] - r > lo[2] + d) & (x[:, 2] < hi[2])
        n_top, n_behind = int(on_top.sum()), int(behind.sum())
        if n_top or n_behind:
            warnings.warn(f"SpreadingStudy: at the end of layer {self._pos['layer'] + 1}'s stroke {n_top} grain(s) "
                          f"lie on the {self.recoater}'s top and {n_behind} behind it above its lower edge: the "
                          f"pushed heap climbed over a {(hi[2] - lo[2]) * 1e3:.3g} mm high {self.recoater} "
                          f"(blade_height [m]); a fast return throws them over the layer", stacklevel=3)

    def dose(self):
        """Insert a fresh heap ahead of the recoater (between layers); with a feed piston nothing is
        inserted (the piston is raised before the pass)."""
        if self.piston is not None:
            return
        sim = self.sim
        self.close_gate()
        snap = sim.snapshot()
        from ..insertion import InsertionJammedError
        frac = self.heap_fraction
        for attempt in range(4):
            try:
                x, pr = fill_box(self.heap_lo, self.heap_hi, self.psd, volume_fraction=frac,
                                 rng=self.seed + 1000 + len(getattr(self, "_doses", [])),
                                 periodic=(False, self.periodic, False), avoid_positions=snap["position"],
                                 avoid_radii=snap["radius"])
                break
            except InsertionJammedError:
                # powder left in the heap region: dose less (said, never silently)
                if attempt == 3:
                    raise
                frac *= 0.7
                warnings.warn(f"SpreadingStudy.dose: the heap region still holds powder; dosing at volume "
                              f"fraction {frac:.3g} instead of {self.heap_fraction:.3g}", stacklevel=2)
        self._doses = getattr(self, "_doses", []) + [len(pr)]
        sim.insert_particles(positions=x, radii=pr, material=self.material)
        self.n_inserted += len(pr)

    def layer_metrics(self, k: int) -> dict:
        self.sim.rebuild_neighbours()   # count the particles pushed out of the domain at once
        snap = self.sim.snapshot(contacts=True)
        floor = -k * self.layer_thickness
        top = self.gap
        x0 = 0.1 * self.plate_length
        x1 = 0.9 * self.plate_length
        sub_top = None
        if snap["fixed"].any():
            # the layer's interior (phi_core) starts above the tops of a rough substrate's spheres
            fx = snap["fixed"]
            p, rr = snap["position"][fx], snap["radius"][fx]
            under = (p[:, 0] >= x0) & (p[:, 0] <= x1)
            if under.any():
                sub_top = float((p[under, 2] + rr[under]).max())
            snap = _free_only(snap)      # a rough substrate's fixed spheres are not powder
        m = bed_metrics(snap, x_range=(x0, x1), width=self.width, layer_top=top, floor=floor,
                        periodic_y=self.width if self.periodic else None, substrate_top=sub_top)
        heap = snap["position"][:, 0] < 0
        if self.piston is not None:
            m["piston_raised"] = float(self.piston.get("raised", 0.0))
        on_plate = (snap["position"][:, 0] >= 0) & (snap["position"][:, 0] <= self.plate_length)
        m.update({"n_particles": int(len(snap["radius"])), "n_removed": int(self.sim.n_removed),
                  "n_inserted": int(self.n_inserted), "n_on_plate": int(on_plate.sum()),
                  "n_in_heap": int(heap.sum()), "time": float(self.sim.time)})
        return m

    def run(self, model=None, *, settle_time: float = 0.02, callback=None, sleep=None, progress=None,
            **sim_kw) -> SpreadingResult:
        """Settle, spread ``layers`` layers (return, lower the platform, dose between layers) and
        measure. ``model`` defaults to Hertz–Mindlin; ``sleep`` as in :meth:`attach_sleep`.
        ``progress`` as in :meth:`Simulation.run` (default none; a ``Progress`` handed in is set to this
        schedule), over the planned simulated time [s]: each settling counted at its cap
        ``settle_time`` until it ends, then at what it took."""
        from ..models import hertz_mindlin
        t0 = _time.perf_counter()
        if self.sim is None:
            self.build(model or hertz_mindlin(), sleep=sleep, **sim_kw)
        elif sleep and self.sleep is None:
            self.attach_sleep(sleep)
        if self._pos["phase"] == "done":      # a finished schedule runs again from its start
            self._pos = _fresh_position()
        from ..progress import resolve
        pos = self._pos
        if "t_plan" not in pos:           # the schedule starts here (or a checkpoint from before it was kept)
            pos["t_start"] = self.sim.time
            pos["t_plan"] = self.sim.time + self._planned_time(settle_time)
        plan, start = float(pos["t_plan"]), float(pos["t_start"])
        prog, owned = resolve(progress, total_time=plan, start_time=start, desc="spreading")
        if prog is not None:             # a reporter handed in follows this schedule
            prog.total_time, prog.start_time = plan, start
        self.sim.progress_hook = prog
        try:
            layers = self._schedule(settle_time, callback, prog)
        finally:
            self.sim.progress_hook = None
            if owned:
                prog.close(self.sim)
            elif prog is not None:       # the caller's reporter: show where the schedule ended
                prog.finish(self.sim)
        snap = self.sim.snapshot()
        return SpreadingResult(metrics=layers[-1], layers=layers, snapshot=snap,
                               wall_time=_time.perf_counter() - t0, steps=self.sim.step)


    def _planned_time(self, settle_time: float) -> float:
        """Simulated time [s] of the schedule with every settling at its cap (a feed piston's planned
        rises counted; the first layer's extra rise to the plate level is not known in advance)."""
        stroke = (self.plate_length - self.recoater_start + 4 * self.gap + 1e-4) / self.speed
        vret = 10 * self.speed
        back = (2 * self.lift + self.plate_length - self.recoater_start + 4 * self.gap + 1e-4) / vret
        rises = 0.0
        if self.piston is not None:
            rises = sum(self.piston["rises"][:self.layers]) / self.piston["speed"]
        return self.layers * (settle_time + stroke) + (self.layers - 1) * back + rises

    def _schedule(self, settle_time, callback, prog):
        """Run the schedule from where ``self._pos`` stands (the start, or a checkpoint's phase): settle,
        piston, spread and measure each layer, return and dose between layers. Each phase that moves a
        wall schedules its strokes once (``started``), so a resumed phase only runs to their end."""
        pos = self._pos

        def phase(text):
            if prog is not None:
                prog.set_phase(text)

        def advance(name, layer=None):
            pos.update(phase=name, started=False, s_next=-1)
            if layer is not None:
                pos["layer"] = layer

        while pos["phase"] != "done":
            k = pos["layer"]
            if pos["phase"] == "return":
                phase(f"layer {k + 1}/{self.layers} return")
                self._return_and_lower(pos)
                self.dose()
                advance("settle")
            elif pos["phase"] == "settle":
                phase(f"layer {k + 1}/{self.layers} settle")
                took = self.settle(max_time=settle_time, _state=pos)
                # it ended before its cap: the schedule is shorter
                pos["t_plan"] -= max(settle_time - took, 0.0)
                if prog is not None:
                    prog.total_time = pos["t_plan"]
                advance("piston")
            elif pos["phase"] == "piston":
                if self.piston is not None:
                    phase(f"layer {k + 1}/{self.layers} piston")
                self.raise_piston(k, pos)
                advance("spread")
            elif pos["phase"] == "spread":
                phase(f"layer {k + 1}/{self.layers} spread")
                self.spread_layer(pos)
                m = _plain(self.layer_metrics(k))
                pos["layers"].append(m)
                if k + 1 < self.layers:
                    advance("return", k + 1)
                else:
                    advance("done")
                if callback is not None:
                    callback(self, k, _metrics.Metrics(m))
            else:
                raise ValueError(f"SpreadingStudy: unknown schedule phase {pos['phase']!r}")
        return [_metrics.Metrics(m) for m in pos["layers"]]
