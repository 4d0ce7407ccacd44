"""Spreading studies: a powder heap, a blade or roller recoater, a build plate, layers.

Frame: x is the spreading direction, y the width (periodic by default), z up. The build plate's top is
``z = 0`` from ``x = 0`` to ``x = plate_length``; the powder heap is generated on a feed plate ahead of
the recoater at ``x < 0`` (raised by ``step_height`` for the stepped bed of seeds 001/003). The
recoater's lower edge (blade) or lowest point (roller) sits ``gap`` above the build plate. Particles
pushed past the end of the plate fall off and leave the domain: they are removed and counted.

Typical use::

    study = taichidem.spreading.blade_scene(material=steel, psd=psd.Normal(30e-6, 5e-6), gap=60e-6,
                                            blade_speed=0.05)
    result = study.run(model=taichidem.models.hertz_mindlin())
    print(result.metrics)
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numpy as np

from . import metrics as _metrics
from .geometry.motion import Motion, rotation_matrix
from .geometry.walls import WallBox, WallCylinder
from .insertion import fill_box
from .materials import Material
from .scene import Scene
from .simulation import Simulation

__all__ = ["RecoaterMotion", "SpreadingStudy", "SpreadingResult", "blade_scene", "roller_scene", "run_demo",
           "bed_metrics"]


class RecoaterMotion(Motion):
    """A motion made of linear strokes appended while the run goes on (start after settling, return
    strokes between layers). Each stroke ``(t0, t1, velocity (3,) [m/s], spin [rad/s])`` translates the
    body and spins it about ``axis`` through its moving ``center`` (a roller); before the first stroke
    and between strokes the body rests."""

    def __init__(self, *, center=(0.0, 0.0, 0.0), axis=(0.0, 1.0, 0.0)):
        self.center = np.asarray(center, float)
        a = np.asarray(axis, float)
        self.axis = a / np.linalg.norm(a)
        self.strokes: list[tuple[float, float, np.ndarray, float]] = []
        self.jumps: list[tuple[float, np.ndarray]] = []

    def add_jump(self, *, time: float, displacement):
        """Move the body by ``displacement`` (3,) [m] at ``time`` [s] without a velocity (a gate that is
        taken out of the scene, or put back): contacts see the new position, never a huge speed."""
        d = np.asarray(displacement, float).reshape(3)
        if not np.all(np.isfinite(d)):
            raise ValueError(f"RecoaterMotion.add_jump: displacement={d.tolist()} [m] must be finite")
        self.jumps.append((float(time), d))

    def add_stroke(self, *, start: float, duration: float, velocity, spin: float = 0.0):
        if duration <= 0:
            raise ValueError(f"RecoaterMotion.add_stroke: duration={duration} [s] must be > 0")
        if self.strokes and start < self.strokes[-1][1] - 1e-15:
            raise ValueError("RecoaterMotion.add_stroke: strokes must not overlap in time")
        self.strokes.append((float(start), float(start + duration), np.asarray(velocity, float), float(spin)))

    def end_time(self) -> float:
        return self.strokes[-1][1] if self.strokes else 0.0

    def _poses(self, times: np.ndarray):
        """Vectorised poses at ``times`` (K,) [s] (the base class validates and wraps them)."""
        T = np.asarray(times, float).reshape(-1)
        K = len(T)
        disp = np.zeros((K, 3))
        theta = np.zeros(K)
        v = np.zeros((K, 3))
        spin = np.zeros(K)
        for tj, dj in self.jumps:
            disp += (T >= tj)[:, None] * dj
        for t0, t1, vel, om in self.strokes:
            dt = np.clip(T - t0, 0.0, t1 - t0)
            disp += dt[:, None] * vel
            theta += om * dt
            act = (T >= t0) & (T < t1)
            v[act] = vel
            spin[act] = om
        R = rotation_matrix(self.axis, theta)                     # (K, 3, 3)
        Rc = R @ self.center                                      # (K, 3)
        t = self.center + disp - Rc
        omega = spin[:, None] * self.axis
        return R, t, v - np.cross(omega, Rc), omega


@dataclass
class SpreadingResult:
    """What a spreading run produced: ``metrics`` (dict of floats, SI; ``metrics.units`` names the unit
    of each key, see ``taichidem.metrics.METRIC_UNITS``), ``layers`` (per-layer metrics), ``snapshot``
    (final state), wall time [s], steps."""
    metrics: dict
    layers: list
    snapshot: dict
    wall_time: float
    steps: int

    @property
    def units(self) -> dict:
        """``{key: unit}`` of the layer metrics."""
        return _metrics.units_of(list(self.layers) or [self.metrics])

    def table(self):
        """The layers' metrics as a table, one row per layer (index ``layer``, from 0): a pandas
        DataFrame when pandas is installed (``.attrs["units"]``), else a list of records."""
        return _metrics.as_table([{"layer": k, **m} for k, m in enumerate(self.layers)], index="layer")


def bed_metrics(snap: dict, *, x_range, width: float, layer_top: float, floor: float = 0.0, cells_x: int = 20,
                cells_y: int = 1, periodic_y: float | None = None) -> dict:
    """Bed quality of the layer between ``floor`` and ``layer_top`` [m] over ``x_range`` [m]: grid
    packing fraction (mean φ̄ ``phi_mean`` and std S ``phi_std``, N−1, as in the roller-spreading study
    of Al2O3 powder-bed density, eqs 12-14: solid
    volume over the nominal layer ``floor``-``layer_top``, the gap for a spreading pass), the layer's
    packing density, surface roughness R_q and R_ku of the top profile, coverage, coordination number
    (if contacts are in ``snap``), and the layer as deposited: ``layer_height`` [m], the mean surface
    height above ``floor``, and ``phi_below_surface`` [-], the solid fraction between ``floor`` and
    that mean surface (a layer that fills only part of the gap has φ̄ ≈ phi_below_surface ×
    layer_height / (layer_top − floor))."""
    x, r = snap["position"], snap["radius"]
    y0 = -0.5 * width
    if len(r) == 0:                      # everything left the domain: an empty bed, said as such
        out = {k: 0.0 for k in ("phi_mean", "phi_std", "packing_density", "surface_mean", "Rq", "Rku",
                                "coverage", "layer_height", "phi_below_surface")}
        out["Rku"] = float("nan")
        if "contact_pairs" in snap:
            out["coordination"] = float("nan")
        return out
    xe = np.linspace(x_range[0], x_range[1], cells_x + 1)
    ye = np.linspace(y0, y0 + width, cells_y + 1)
    ze = np.array([floor, layer_top])
    g = _metrics.packing_fraction_grid(x, r, x_edges=xe, y_edges=ye, z_edges=ze, periodic_y=periodic_y)
    out = {"phi_mean": float(g.mean), "phi_std": float(g.std)}
    out["packing_density"] = float(_metrics.packing_fraction_box(x, r, lo=[x_range[0], y0, floor],
                                                                 hi=[x_range[1], y0 + width, layer_top],
                                                                 periodic_y=periodic_y))
    hx = np.linspace(x_range[0], x_range[1], max(8, 4 * cells_x) + 1)
    sel = (x[:, 2] - r) < layer_top + 2 * r.max()
    H = _metrics.surface_profile(x[sel], r[sel], x_edges=hx, y_edges=ye[[0, -1]], floor=floor, periodic_y=periodic_y)
    rough = _metrics.roughness(H)
    out.update({"surface_mean": float(rough.mean), "Rq": float(rough.rq), "Rku": float(rough.rku)})
    out["layer_height"] = max(float(rough.mean) - floor, 0.0)
    out["phi_below_surface"] = (float(_metrics.packing_fraction_box(
        x, r, lo=[x_range[0], y0, floor], hi=[x_range[1], y0 + width, float(rough.mean)], periodic_y=periodic_y))
        if out["layer_height"] > 0 else 0.0)
    hm = _metrics.surface_height_map(x[sel], r[sel], x_edges=hx, y_edges=np.linspace(y0, y0 + width, 5),
                                     floor=floor, periodic_y=periodic_y)
    out["coverage"] = float(_metrics.coverage(hm, threshold=floor + 0.5 * float(np.median(r))))
    if "contact_pairs" in snap:
        inlayer = (x[:, 0] >= x_range[0]) & (x[:, 0] <= x_range[1]) & (x[:, 2] < layer_top)
        z = _metrics.coordination_numbers(snap["contact_pairs"][snap["contact_touching"]], len(r))
        out["coordination"] = float(z[inlayer].mean()) if inlayer.any() else float("nan")
    return out


def _free_only(snap: dict) -> dict:
    """The snapshot restricted to the mobile particles (contacts with fixed ones dropped)."""
    keep = ~np.asarray(snap["fixed"], bool)
    out = {k: (v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape else v)
           for k, v in snap.items() if not k.startswith("contact_")}
    if "contact_pairs" in snap:
        new = np.full(len(keep), -1)
        new[keep] = np.arange(int(keep.sum()))
        p = snap["contact_pairs"]
        ok = keep[p[:, 0]] & keep[p[:, 1]] if len(p) else np.zeros(0, bool)
        for k, v in snap.items():
            if k.startswith("contact_"):
                out[k] = v[ok]
        out["contact_pairs"] = new[p[ok]] if len(p) else p
    return out


def _fresh_position() -> dict:
    """Where a study's schedule stands: ``phase`` (settle, piston, spread, return, done) of layer
    ``layer``, whether its motion was already scheduled (``started``), the settling's start time ``t0``
    [s], kinetic-energy threshold ``ke`` [J], minimum time ``tmin`` [s] and next check step ``s_next``
    (-1: none yet), and the metrics of the layers spread so far."""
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
    ``load_checkpoint`` puts the study back there."""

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
    """A prepared spreading study (scene + recoater motion + schedule). Build with :func:`blade_scene`
    or :func:`roller_scene`; run with :meth:`run`."""

    def __init__(self, *, scene: Scene, recoater: str, motion: RecoaterMotion, platform_motion: RecoaterMotion,
                 material: Material, psd, gap: float, speed: float, spin: float, plate_length: float,
                 width: float, heap_lo, heap_hi, heap_fraction: float, recoater_start: float,
                 layers: int, layer_thickness: float, seed: int, lift: float, periodic: bool,
                 gate: dict | None = None, piston: dict | None = None):
        self.scene, self.recoater = scene, recoater
        # gate: {"motion", "x0", "x1", "bottom", "top", "open_dz"} holds the heap until the stroke starts
        self.gate = gate
        self._gate_open = False
        # piston: {"motion", "x0", "x1", "rises" (per layer, m), "speed" (m/s)} of a feed box (seed 002)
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
        2 d_max [m] (the heap the recoater pushes stays awake). Returns the operation."""
        from .sleep import Sleep
        from .triggers import Every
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
        """The study's schedule state — the strokes and jumps of every ``RecoaterMotion`` (recoater,
        platform, gate, piston), the gate and piston bookkeeping, the dose counts — plus the
        Simulation's ``state_dict()`` once built. :meth:`load_state_dict` goes back to it (e.g. to run
        several strokes from one settled heap)."""
        return dict(self._schedule_state(), sim=self.sim.state_dict() if self.sim is not None else None)

    def _schedule_state(self) -> dict:
        """:meth:`state_dict` without the Simulation: motions, gate and piston bookkeeping (without their
        live motion objects), dose counts and the schedule's position (phase, layer, settling state,
        metrics of the layers spread so far)."""
        motions = [(list(w.motion.strokes), list(w.motion.jumps)) if isinstance(w.motion, RecoaterMotion)
                   else None for w in self.scene.walls]
        bare = lambda d: None if d is None else {k: v for k, v in d.items() if k != "motion"}  # noqa: E731
        pos = dict(self._pos, layers=[_plain(m) for m in self._pos["layers"]])
        return {"motions": motions, "gate": bare(self.gate), "gate_open": self._gate_open,
                "piston": bare(self.piston), "n_inserted": int(self.n_inserted),
                "doses": [int(n) for n in getattr(self, "_doses", [])], "position": pos}

    def _load_schedule_state(self, state: dict) -> None:
        for w, m in zip(self.scene.walls, state["motions"]):
            if m is not None:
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
        """Take the heap's gate out of the scene (a jump upward, no velocity) so the recoater can push."""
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
        """Raise the feed piston by the dose of layer ``k`` (seed 002's feed box)."""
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
            return self.motion.strokes[-1][1] - self.motion.strokes[-1][0]
        self.open_gate()
        dist = self.plate_length - self.recoater_start + self._overtravel()
        dur = dist / self.speed
        self.motion.add_stroke(start=sim.time, duration=dur, velocity=[self.speed, 0, 0], spin=self.spin)
        if _state is not None:
            _state["started"] = True
        sim.run(until=self.motion.end_time())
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

    def dose(self):
        """Insert a fresh heap ahead of the recoater (between layers); with a feed piston nothing is
        inserted (the piston is raised before the pass)."""
        if self.piston is not None:
            return
        sim = self.sim
        self.close_gate()
        snap = sim.snapshot()
        from .insertion import InsertionJammedError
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
                import warnings
                warnings.warn(f"SpreadingStudy.dose: the heap region still holds powder; dosing at volume "
                              f"fraction {frac:.3g} instead of {self.heap_fraction:.3g}", stacklevel=2)
        self._doses = getattr(self, "_doses", []) + [len(pr)]
        sim.insert_particles(positions=x, radii=pr, material=self.material)
        self.n_inserted += len(pr)

    def layer_metrics(self, k: int) -> dict:
        self.sim._rebuild()   # count the particles pushed out of the domain at once
        snap = self.sim.snapshot(contacts=True)
        if snap["fixed"].any():
            snap = _free_only(snap)      # a rough substrate's fixed spheres are not powder
        floor = -k * self.layer_thickness
        top = self.gap
        x0 = 0.1 * self.plate_length
        x1 = 0.9 * self.plate_length
        m = bed_metrics(snap, x_range=(x0, x1), width=self.width, layer_top=top, floor=floor,
                        periodic_y=self.width if self.periodic else None)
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
        from .models import hertz_mindlin
        t0 = _time.perf_counter()
        if self.sim is None:
            self.build(model or hertz_mindlin(), sleep=sleep, **sim_kw)
        elif sleep and self.sleep is None:
            self.attach_sleep(sleep)
        if self._pos["phase"] == "done":      # a finished schedule runs again from its start
            self._pos = _fresh_position()
        from .progress import resolve
        plan = self.sim.time + self._planned_time(settle_time)
        prog, owned = resolve(progress, total_time=plan, start_time=self.sim.time, desc="spreading")
        if prog is not None:             # a reporter handed in follows this schedule
            prog.total_time, prog.start_time = plan, self.sim.time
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
                if prog is not None:             # it ended before its cap: the schedule is shorter
                    prog.total_time -= max(settle_time - took, 0.0)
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


def _check_pos(name, v, unit="m", allow_zero=False):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 or (allow_zero and v == 0))):
        raise ValueError(f"spreading: {name}={v!r} [{unit}] must be a finite number {'>= 0' if allow_zero else '> 0'}")
    return float(v)


def _common(material, psd, gap, speed, plate_length, width, heap_length, heap_height, layer_thickness, layers,
            wall_material):
    if not isinstance(material, Material):
        raise TypeError(f"spreading: material={material!r} must be a taichidem.Material")
    gap = _check_pos("gap", gap)
    speed = _check_pos("speed", speed, "m/s")
    plate_length = _check_pos("plate_length", plate_length)
    width = _check_pos("width", width)
    heap_length = _check_pos("heap_length", heap_length)
    heap_height = _check_pos("heap_height", heap_height)
    layer_thickness = _check_pos("layer_thickness", layer_thickness)
    if int(layers) != layers or layers < 1:
        raise ValueError(f"spreading: layers={layers!r} must be a positive integer")
    dmin = float(psd.support()[0]) if hasattr(psd, "support") else float(psd.ppf(0.0))
    if gap <= dmin:
        raise ValueError(f"spreading: gap={gap} m is not larger than the smallest particle diameter {dmin} m")
    dmax = _d_max(psd)
    if math.isfinite(dmax) and gap < dmax:
        import warnings
        warnings.warn(f"spreading: gap={gap} m is below the largest particle diameter {dmax} m: such particles "
                      f"can jam between the recoater and the plate (a rigid recoater then squeezes them to "
                      f"overlaps of order R)", stacklevel=3)
    return wall_material or material.replace(name=material.name + "_wall")


def _add_gate(sc, wmat, *, x0, bottom, top, lift):
    """A thin box at x0 ≤ x ≤ x0 + 20 µm holding the heap until the first stroke (moved out by a jump)."""
    gm = RecoaterMotion()
    inf = math.inf
    x1 = x0 + 20e-6
    sc.add_wall(WallBox(lo=[x0, -inf, bottom], hi=[x1, inf, top], inside=False), material=wmat, motion=gm,
                name="gate")
    return {"motion": gm, "x0": x0, "x1": x1, "bottom": bottom, "top": top, "open_dz": lift}


def _d_max(psd) -> float:
    """Largest diameter [m] the PSD can draw; for an unbounded PSD (Normal, LogNormal) its
    1 − 1e-6 quantile (what a heap of 10^5 particles practically reaches)."""
    d = float(psd.support()[1]) if hasattr(psd, "support") else float(psd.ppf(1.0))
    if not math.isfinite(d):
        d = float(psd.ppf(1.0 - 1e-6))
    return d


def blade_scene(*, material: Material, psd, gap: float, blade_speed: float, plate_length: float = 2e-3,
                width: float = 0.3e-3, heap_length: float = 0.6e-3, heap_height: float = 0.4e-3,
                heap_fraction: float = 0.3, blade_thickness: float = 0.2e-3, blade_height: float = 1e-3,
                step_height: float = 0.0, layers: int = 1, layer_thickness: float | None = None,
                wall_material: Material | None = None, periodic: bool = True, substrate=None,
                seed: int = 0, gravity=(0.0, 0.0, -9.81), gate: bool = True,
                overtravel: float | None = None) -> SpreadingStudy:
    """A blade spreading a heap over a build plate (seeds 001, 003, 004).

    Lengths in m, speed in m/s. ``gap``: blade edge height above the plate; ``heap_*``: the powder box
    generated ahead of the blade (volume fraction ``heap_fraction`` by random sequential addition, then
    settled by gravity); ``step_height``: the feed plate under the heap is raised by this much (stepped
    bed); ``substrate``: optional (positions, radii) of fixed spheres (rough plate, see
    ``geometry.builders.rough_substrate``); ``layers`` > 1 lowers the platform by ``layer_thickness``
    (default: the gap) and re-doses between passes. ``gate``: a thin wall at x = 0 holds the heap
    while it settles and is taken out when the stroke starts (without it a loose heap slumps over a
    short plate before the blade arrives). The domain ends a little beyond the plate: powder pushed
    off the end leaves it and is removed and counted. ``overtravel`` [m]: how far the blade's front
    goes beyond the end of the plate (default 4 gaps + 0.1 mm; at least the blade thickness, so that
    the blade has left the plate when the layer is measured).
    """
    layer_thickness = gap if layer_thickness is None else layer_thickness
    wmat = _common(material, psd, gap, blade_speed, plate_length, width, heap_length, heap_height,
                   layer_thickness, layers, wall_material)
    blade_thickness = _check_pos("blade_thickness", blade_thickness)
    blade_height = _check_pos("blade_height", blade_height)
    if overtravel is not None:
        overtravel = _check_pos("overtravel", overtravel)
        if overtravel < blade_thickness:
            raise ValueError(f"blade_scene: overtravel={overtravel!r} m must be >= blade_thickness="
                             f"{blade_thickness!r} m (the blade must leave the plate)")
    step_height = _check_pos("step_height", step_height, allow_zero=True)
    if step_height >= gap:
        raise ValueError(f"blade_scene: step_height={step_height} m must be below gap={gap} m")
    x_start = -heap_length - 0.5 * blade_thickness
    lo = np.array([x_start - blade_thickness - 1e-4, -0.5 * width, -0.5e-3 - layers * layer_thickness])
    hi = np.array([plate_length + 2 * _d_max(psd), 0.5 * width,
                   gap + blade_height + heap_height + (layers) * 0.5e-3])
    sc = Scene(bounds=(lo, hi), periodic=(False, periodic, False), gravity=gravity)
    inf = math.inf
    # build platform (moves down between layers) and feed plate
    platform = RecoaterMotion()
    sc.add_wall(WallBox(lo=[0.0, -inf, -0.3e-3], hi=[plate_length, inf, 0.0], inside=False), material=wmat,
                motion=platform, name="platform")
    sc.add_wall(WallBox(lo=[x_start - blade_thickness - 2e-4, -inf, -0.3e-3], hi=[0.0, inf, step_height],
                        inside=False), material=wmat, name="feed")
    # the blade: body frame has its leading face at x = 0 and its edge at z = gap
    blade_motion = RecoaterMotion()
    sc.add_wall(WallBox(lo=[x_start - blade_thickness, -inf, gap], hi=[x_start, inf, gap + blade_height], inside=False),
                material=wmat, motion=blade_motion, name="blade")
    heap_lo = [x_start + 2e-6, -0.5 * width, step_height]
    heap_hi = [-2e-6, 0.5 * width, step_height + heap_height]
    if substrate is not None:
        sp, sr = substrate
        sc.add_particles(positions=sp, radii=sr, material=wmat, fixed=True)
    avoid = (substrate[0], substrate[1]) if substrate is not None else (None, None)
    x, r = fill_box(heap_lo, heap_hi, psd, volume_fraction=heap_fraction, rng=seed, periodic=(False, periodic, False),
                    avoid_positions=avoid[0], avoid_radii=avoid[1])
    sc.add_particles(positions=x, radii=r, material=material)
    g = None
    if gate:
        g = _add_gate(sc, wmat, x0=0.0, bottom=-1e-4, top=step_height + heap_height + 2 * _d_max(psd),
                      lift=hi[2] - lo[2] + 2 * heap_height + 1e-3)
    st = SpreadingStudy(scene=sc, recoater="blade", motion=blade_motion, platform_motion=platform, material=material,
                          psd=psd, gap=gap, speed=blade_speed, spin=0.0, plate_length=plate_length, width=width,
                          heap_lo=heap_lo, heap_hi=heap_hi, heap_fraction=heap_fraction, recoater_start=x_start,
                          layers=layers, layer_thickness=layer_thickness, seed=seed, lift=2 * gap + heap_height,
                          periodic=periodic, gate=g)
    st.overtravel = overtravel
    return st


def roller_scene(*, material: Material, psd, gap: float, roller_speed: float, roller_diameter: float = 3e-3,
                 angular_velocity: float = -2 * math.pi * 100 / 60, plate_length: float = 2e-3, width: float = 0.3e-3,
                 heap_length: float = 0.6e-3, heap_height: float = 0.4e-3, heap_fraction: float = 0.3,
                 layers: int = 1, layer_thickness: float | None = None, wall_material: Material | None = None,
                 periodic: bool = True, seed: int = 0, gravity=(0.0, 0.0, -9.81), gate: bool = True,
                 feed: str = "heap", dose_factor: float = 2.0, piston_speed: float = 0.05) -> SpreadingStudy:
    """A roller translating at ``roller_speed`` [m/s] along +x and spinning at ``angular_velocity``
    [rad/s] about +y (seed 002). With the roller moving along +x, ω > 0 is forward rolling (bottom
    surface speed V − ωR); counter-rotation (seed 002) is ω < 0 (bottom surface speed V + |ω|R). The
    default −100 rpm is counter-rotating. The roller is an exact analytic cylinder, infinite along y.

    ``feed="heap"``: a heap on a feed plate ahead of the roller (held by a gate until the stroke, as in
    :func:`blade_scene`), re-dosed between layers. ``feed="piston"``: seed 002's feed box, a pocket
    ``heap_length`` long [m] between the roller's start and the build platform, filled with powder; its
    piston rises before every pass by ``dose_factor`` × layer volume / pocket length (the first rise
    also lifts the settled powder to the plate level) at ``piston_speed`` [m/s]; no powder is inserted
    between layers. The pocket is deep enough for all ``layers``. Limitation: the roller's gap is
    measured from the plate and the feed-box top alike, so only powder raised above ``gap`` is fed; in
    seed 002 the roller runs at the feed level and the build platform is lowered by the layer
    thickness instead (for thick layers and short feed boxes, ``feed="heap"`` feeds better).
    """
    layer_thickness = gap if layer_thickness is None else layer_thickness
    wmat = _common(material, psd, gap, roller_speed, plate_length, width, heap_length, heap_height,
                   layer_thickness, layers, wall_material)
    Rr = 0.5 * _check_pos("roller_diameter", roller_diameter)
    if feed not in ("heap", "piston"):
        raise ValueError(f"roller_scene: feed={feed!r} must be 'heap' or 'piston'")
    dose_factor = _check_pos("dose_factor", dose_factor, "(dimensionless)")
    piston_speed = _check_pos("piston_speed", piston_speed, "m/s")
    dmax = _d_max(psd)
    inf = math.inf
    piston = None
    if feed == "piston":
        # pocket [xf0, xf1] × [-depth, 0]; a 3 d_max ridge between the pocket and the platform
        xf1 = -3 * dmax
        xf0 = xf1 - heap_length
        rises = [dose_factor * (gap if k == 0 else layer_thickness) * plate_length / heap_length
                 for k in range(layers)]
        depth = 2.2 * sum(rises) + 4 * dmax
        x_start = xf0 - 2 * dmax - Rr * 0.0
        floor_lo = -depth - 0.3e-3
    else:
        # the roller parks behind the heap, clear of it (its front a d_max behind the heap's back): parked
        # at -heap_length - 0.6 R it stood inside the heap's back, and settling ejected the powder there
        x_start = -heap_length - Rr - dmax
        floor_lo = -0.3e-3
    lo = np.array([x_start - Rr - 2e-4, -0.5 * width, min(-0.5e-3, floor_lo - 1e-4) - layers * layer_thickness])
    hi = np.array([plate_length + 2 * dmax, 0.5 * width, gap + 2 * Rr + heap_height + layers * 0.5e-3])
    sc = Scene(bounds=(lo, hi), periodic=(False, periodic, False), gravity=gravity)
    platform = RecoaterMotion()
    sc.add_wall(WallBox(lo=[0.0, -inf, -0.3e-3], hi=[plate_length, inf, 0.0], inside=False), material=wmat,
                motion=platform, name="platform")
    if feed == "piston":
        sc.add_wall(WallBox(lo=[lo[0] - 1e-4, -inf, floor_lo], hi=[xf0, inf, 0.0], inside=False), material=wmat,
                    name="feed")
        sc.add_wall(WallBox(lo=[xf1, -inf, floor_lo], hi=[0.0, inf, 0.0], inside=False), material=wmat,
                    name="ridge")
        pm = RecoaterMotion()
        sc.add_wall(WallBox(lo=[xf0, -inf, floor_lo], hi=[xf1, inf, -depth], inside=False), material=wmat,
                    motion=pm, name="piston")
        piston = {"motion": pm, "x0": xf0, "x1": xf1, "rises": rises, "speed": piston_speed, "depth": depth}
        heap_lo = [xf0 + 2e-6, -0.5 * width, -depth]
        heap_hi = [xf1 - 2e-6, 0.5 * width, 0.0]
    else:
        sc.add_wall(WallBox(lo=[lo[0] - 1e-4, -inf, -0.3e-3], hi=[0.0, inf, 0.0], inside=False), material=wmat,
                    name="feed")
        heap_lo = [-heap_length + 2e-6, -0.5 * width, 0.0]
        heap_hi = [-2e-6, 0.5 * width, heap_height]
    center = [x_start, 0.0, gap + Rr]
    rm = RecoaterMotion(center=center, axis=(0, 1, 0))
    sc.add_wall(WallCylinder(center=center, axis=[0, 1, 0], radius=Rr, length=inf), material=wmat, motion=rm,
                name="roller")
    x, r = fill_box(heap_lo, heap_hi, psd, volume_fraction=heap_fraction, rng=seed, periodic=(False, periodic, False))
    sc.add_particles(positions=x, radii=r, material=material)
    g = None
    if gate and feed == "heap":
        g = _add_gate(sc, wmat, x0=0.0, bottom=-1e-4, top=heap_height + 2 * dmax,
                      lift=hi[2] - lo[2] + 2 * heap_height + 1e-3)
    st = SpreadingStudy(scene=sc, recoater="roller", motion=rm, platform_motion=platform, material=material, psd=psd,
                        gap=gap, speed=roller_speed, spin=float(angular_velocity), plate_length=plate_length,
                        width=width, heap_lo=heap_lo, heap_hi=heap_hi, heap_fraction=heap_fraction,
                        recoater_start=x_start, layers=layers, layer_thickness=layer_thickness, seed=seed,
                        lift=2 * gap + heap_height, periodic=periodic, gate=g, piston=piston)
    return st




def demo_study(*, smoke: bool = False) -> SpreadingStudy:
    """The built-in default scene, a blade spreading run that leaves a steady layer.

    316L-like steel powder (ρ = 7980 kg/m³, μ = 0.5, rolling friction 0.05, e = 0.5) with Young's
    modulus reduced to 21 MPa (reduced moduli are common practice: 2.1 GPa in Amrapurkar's EDEM thesis; at
    2.1 GPa this scene gave the same layer, and dt grows as E^(-1/2)); truncated-normal PSD 60 ± 8 µm
    (45–80 µm), 855 particles (smoke: 296). The blade moves at 40 mm/s with its edge 300 µm (5 D)
    above a 2 mm plate (smoke: 0.6 mm) in a periodic strip 0.3 mm wide, and stops with its back face
    2 d_max past the plate's end. The heap sits on a feed plate just below the blade edge (the build
    platform lowered by one layer), so the blade pushes all of it towards the plate.

    Why these values: the layer a blade leaves is fed by powder falling into the gap behind the edge,
    so its nominal packing fraction (over the gap) falls with the blade speed and rises with gap/D.
    With this powder φ̄ was 0.06 at 0.2 m/s and 2.5 D, 0.20 at 50 mm/s and 2.5 D, 0.11 at 0.2 m/s and
    4 D, 0.29 at 50 mm/s and 4 D, 0.31 at 50 mm/s and 5 D (``examples/blade_layer_scan.py``)."""
    from .psd import TruncatedNormal
    steel = Material("316L", density=7980.0, youngs_modulus=2.1e7, poisson_ratio=0.3, restitution=0.5,
                     friction=0.5, rolling_friction=0.05)
    psd = TruncatedNormal(60e-6, 8e-6, 45e-6, 80e-6)
    gap = 300e-6
    kw = dict(material=steel, psd=psd, gap=gap, blade_speed=0.04, width=0.3e-3, step_height=gap - 0.25 * 45e-6,
              overtravel=0.2e-3 + 2 * 80e-6)     # the blade's back face 2 d_max past the plate's end
    if smoke:
        return blade_scene(plate_length=0.6e-3, heap_length=0.5e-3, heap_height=0.7e-3, **kw)
    return blade_scene(plate_length=2e-3, heap_length=1.2e-3, heap_height=0.9e-3, **kw)


def run_demo(out_dir: str = "taichidem-demo", *, smoke: bool = False, progress=None, echo=print) -> dict:
    """Run the default scene (:func:`demo_study`), write ``run.h5`` (frames, if h5py is installed)
    and ``metrics.json`` into ``out_dir`` (with the metrics' ``"units"``) and return the bed metrics
    (SI units). ``progress`` as in :meth:`SpreadingStudy.run`; ``echo`` (a callable taking one string,
    ``None``: silent) prints the header, the metrics with their units, the files written and the
    commands that view them."""
    progress_ = progress
    progress = echo
    import json
    import os
    os.makedirs(out_dir, exist_ok=True)
    st = demo_study(smoke=smoke)
    from .models import RollingEPSD, hertz_mindlin
    sim = st.build(hertz_mindlin(rolling=RollingEPSD()))
    writer = None
    h5 = os.path.join(out_dir, "run.h5")
    try:
        from .io import WriterHDF5
        from .triggers import Every
        writer = WriterHDF5(h5, trigger=Every(time=2e-3 if not smoke else 1e-3))
        sim.add_operation(writer)
    except ImportError:
        pass
    if progress:
        progress(f"taichidem demo: {sim.n_particles} particles, dt = {sim.dt:.3e} s, writing to {out_dir}/")
    settle = 0.014 if not smoke else 0.008
    res = st.run(settle_time=settle, progress=progress_)
    if writer is not None and hasattr(writer, "close"):
        writer.close()
    m = _metrics.Metrics(res.metrics)
    m.update({"wall_time_s": res.wall_time, "steps": res.steps, "dt_s": float(sim.dt),
              "particle_steps_per_s": res.steps * sim.n_particles / max(res.wall_time, 1e-9)})
    with open(os.path.join(out_dir, "metrics.json"), "w") as fh:
        json.dump({**m, "units": m.units}, fh, indent=2)
    if progress:
        lo, hi = 0.1 * st.plate_length, 0.9 * st.plate_length
        progress(f"bed metrics (layer over x = {lo * 1e3:.2g}-{hi * 1e3:.2g} mm, nominal thickness "
                 f"{st.gap * 1e6:.0f} um = the blade gap):")
        for line in m.lines():
            progress(line)
        _files_written(progress, out_dir, writer)
    return m


def _files_written(echo, out_dir, writer) -> None:
    """The closing lines of the demo: what was written and the commands that show it."""
    import os
    echo(f"wrote {os.path.join(out_dir, 'metrics.json')}"
         + (f" and {writer.path} ({writer.n_frames} frames)" if writer is not None else ""))
    if writer is not None:
        echo(f"  view in the browser:   taichidem view {writer.path}")
        echo(f"  figures and CSV:       taichidem plot {writer.path} --out {os.path.join(out_dir, 'plots')}")
        echo(f"  ParaView / OVITO:      taichidem export {writer.path} --format vtp --out "
             f"{os.path.join(out_dir, 'vtp')}")
