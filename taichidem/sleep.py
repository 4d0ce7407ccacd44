"""Sleeping particles: freeze what has come to rest, wake it when something disturbs it.

A particle whose speed ``|v|`` and rim speed ``|ω| R`` stayed below ``speed`` [m/s] for ``checks``
consecutive checks is put to sleep: the engine flag ``fixed`` becomes 2 and its velocities are zeroed.
The engine treats any non-zero flag as "rowless": no neighbour row, no force evaluation, no kick, no
wall contact; an awake particle in contact with a sleeper owns the pair and evaluates it alone (the
reduced mass stays the true one: ``inv_m``/``inv_I`` are kept). A step with everything asleep costs
almost nothing (the neighbour list is empty).

A sleeper wakes (flag 0, at rest) when

* **disturbance**: an awake particle whose neighbour row holds it moves faster than ``wake_speed``
  [m/s] (|v| or |ω| R); with ``wake_hops > 1`` the wake also spreads that many contact hops into the
  sleeping region along the sleeper–sleeper contacts frozen at sleep time (a push through a sleeping
  pile then propagates ``wake_hops`` particles per check instead of one);
* **moving wall**: a wall with a motion moves between the previous and the next check (sampled poses)
  and comes within one radius plus the skin and the interaction reach of it (a platform lowered
  between layers, a gate taken out by a jump);
* **active window**: it lies within ``window`` [m] (centre-to-surface distance minus its radius) of
  one of the ``recoater`` walls anywhere along the wall's path from the previous to the next check,
  extended by ``lookahead`` [m] along the wall's current direction of motion (applied while it moves,
  or will move before the next check; a parked recoater has only its window) (the powder the recoater
  is about to push: a touching pack ahead of a blade moves as a block, so all of it must be awake
  before the blade touches it). Nothing sleeps inside these regions either.

Waking cascades over successive checks: a woken particle that starts to move faster than
``wake_speed`` wakes its own sleeping neighbours at the next check.

Accuracy costs (documented limitations)

* A sleeper acts as an immobile sphere until the next check: pick the check interval (the trigger)
  well below the time a disturbance needs to cross a particle, and ``window`` larger than the distance
  the recoater travels per check plus a few diameters. A disturbance crosses one neighbour per check
  (``wake_hops`` along frozen contacts): an awake particle pushed into a *touching* sleeper squeezes
  it for up to one check interval (overlap growth ≈ push speed × interval); ``lookahead`` keeps what
  a recoater pushes awake in advance.
* Contact history: the history of a pair between two sleepers (or a sleeper and a user-fixed sphere)
  leaves the engine's neighbour list at the rebuild; this operation keeps it (``keep_history=True``,
  the default) and puts it back when one of them wakes. A pair awake–sleeper keeps its history in the
  awake particle's row; when the sleeper wakes it takes it over (with the history's pair parity).
  Mesh-wall contact history of a sleeper is lost (analytic walls keep theirs). A woken particle's
  first half kick uses the force it had when it fell asleep.
* Sleepers exert no wall reaction (``Simulation.wall_reactions``) and their ``force``/``torque`` in
  snapshots are those of the step they fell asleep. Contacts between two sleepers are reported by
  ``Simulation.snapshot(contacts=True)`` as they were at sleep time with zero velocities (they do not
  change while both sleep).

``Simulation.close()`` does not wake anything (the state is valid as it is, and a run may go on after
a close); call :meth:`Sleep.wake_all` to wake everything (e.g. before taking the operation out, or
before handing a ``state_dict`` to a simulation without a ``Sleep`` operation: flag 2 is saved and
restored as "sleeping", and nothing wakes a sleeper without this operation).

Usage::

    sim.add_operation(td.Sleep(speed=1e-3, checks=3, recoater="blade", window=0.3e-3),
                      td.Every(steps=200))
"""
from __future__ import annotations

import math

import numpy as np

from .geometry.mesh import WallMesh
from .geometry.walls import WallBox, WallCylinder, WallPlane
from .sleep_check import SleepKernels, wall_shape

__all__ = ["Sleep", "wall_distance"]

_SHIFT = np.int64(31)          # pair key = pid_row << 31 | pid_partner


def _pos(cls, name, value, unit, *, allow_zero=False, allow_none=False):
    if value is None and allow_none:
        return None
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool) \
        and math.isfinite(float(value)) and (float(value) > 0 or (allow_zero and float(value) == 0))
    if not ok:
        raise ValueError(f"{cls}: {name}={value!r} [{unit}] must be a finite number "
                         f"{'>= 0' if allow_zero else '> 0'}")
    return float(value)


def wall_distance(wall, R, t, x) -> np.ndarray:
    """Unsigned distance [m] from points ``x`` (N,3) [m] to the surface of ``wall`` at pose (R, t)
    (0 inside a solid wall). Exact for ``WallPlane``, ``WallBox`` and ``WallCylinder``; the body-frame
    bounding box of the vertices for a ``WallMesh``."""
    xb = (np.asarray(x, float) - np.asarray(t, float)) @ np.asarray(R, float)      # R^T (x - t) per row
    if isinstance(wall, WallPlane):
        return np.abs((xb - wall.origin) @ wall.normal)
    if isinstance(wall, (WallBox, WallMesh)):
        if isinstance(wall, WallBox):
            lo, hi, inside = np.asarray(wall.lo, float), np.asarray(wall.hi, float), wall.inside
        else:
            v = np.asarray(wall.vertices, float)
            lo, hi, inside = v.min(axis=0), v.max(axis=0), False
        with np.errstate(invalid="ignore"):
            if inside:
                d = np.minimum((xb - lo).min(axis=1), (hi - xb).min(axis=1))
                return np.maximum(d, 0.0)
            out = np.maximum(np.maximum(lo - xb, xb - hi), 0.0)
            out = np.where(np.isfinite(out), out, 0.0)
        return np.sqrt((out ** 2).sum(axis=1))
    if isinstance(wall, WallCylinder):
        u = xb - wall.center
        s = u @ wall.axis
        rho = np.linalg.norm(u - s[:, None] * wall.axis, axis=1)
        if wall.inside:
            return np.maximum(wall.radius - rho, 0.0)
        h = 0.5 * wall.length
        dr = np.maximum(rho - wall.radius, 0.0)
        ds = np.maximum(np.abs(s) - h, 0.0) if math.isfinite(h) else 0.0 * s
        return np.sqrt(dr ** 2 + ds ** 2)
    raise TypeError(f"Sleep: no distance for a wall of type {type(wall).__name__}")


class Sleep:
    """Operation putting particles at rest to sleep and waking them when disturbed (see the module
    docstring for the rules and their accuracy costs). Attach it with a trigger, e.g.
    ``sim.add_operation(Sleep(speed=1e-3), Every(steps=200))`` (or give ``every=`` steps).

    Parameters
    ----------
    speed: [m/s] a particle with ``|v| < speed`` and ``|ω| R < speed`` is at rest.
    checks: consecutive checks at rest before it sleeps (integer ≥ 1; default 3).
    wake_speed: [m/s] an awake particle faster than this (|v| or |ω| R) wakes the sleepers in its
        neighbour row (default ``2 × speed``).
    wake_hops: how many sleeper–sleeper contact hops a disturbance wakes per check (integer ≥ 1;
        default 1: only the disturbing particle's neighbours).
    recoater: name (or list of names) of walls with an active window (e.g. ``"blade"``).
    window: [m] distance from a recoater wall (along its path until the next check) inside which
        nothing sleeps and sleepers wake; required with ``recoater``.
    lookahead: [m] the window also covers the recoater moved this much further along its current
        velocity (default 0; e.g. the length of the heap a blade pushes).
    keep_history: keep the contact history of pairs whose rows vanish while both sleep (default True).
    every: [steps] optional default trigger (``Every(steps=every)``).
    batch: share of the awake particles (0 ≤ batch < 1) that must be ready to sleep before any of
        them is put to sleep (default 0: each check puts every ready particle to sleep). A transition
        rebuilds the neighbour list; with a layer forming grain by grain behind a recoater, a few
        particles come to rest at almost every check, and batching them saves those rebuilds. A ready
        particle waits awake (simulated in full) while it stays at rest, its counter above ``checks``;
        wakes are never delayed, and a check that wakes anything also puts the ready ones to sleep.
    reference: run each check's classification in numpy instead of the Taichi kernels of
        :mod:`taichidem.sleep_check` (the same rules and results, about 100 times slower; for tests).
    """

    def __init__(self, *, speed: float, checks: int = 3, wake_speed: float | None = None, wake_hops: int = 1,
                 recoater=None, window: float | None = None, lookahead: float = 0.0, keep_history: bool = True,
                 every: int | None = None, reference: bool = False, batch: float = 0.0):
        self.speed = _pos("Sleep", "speed", speed, "m/s")
        if isinstance(checks, bool) or int(checks) != checks or checks < 1:
            raise ValueError(f"Sleep: checks={checks!r} must be an integer >= 1")
        self.checks = int(checks)
        self.wake_speed = _pos("Sleep", "wake_speed", 2 * self.speed if wake_speed is None else wake_speed, "m/s")
        if isinstance(wake_hops, bool) or int(wake_hops) != wake_hops or wake_hops < 1:
            raise ValueError(f"Sleep: wake_hops={wake_hops!r} must be an integer >= 1")
        self.wake_hops = int(wake_hops)
        if recoater is None:
            self.recoater = ()
        elif isinstance(recoater, str):
            self.recoater = (recoater,)
        else:
            self.recoater = tuple(recoater)
            if not all(isinstance(n, str) for n in self.recoater):
                raise ValueError(f"Sleep: recoater={recoater!r} must be a wall name or a list of wall names")
        self.window = _pos("Sleep", "window", window, "m", allow_zero=True, allow_none=True)
        if self.recoater and self.window is None:
            raise ValueError(f"Sleep: recoater={list(self.recoater)} needs window= [m] (the distance from the "
                             f"wall inside which nothing sleeps)")
        self.lookahead = _pos("Sleep", "lookahead", lookahead, "m", allow_zero=True)
        if self.window is not None and not self.recoater:
            raise ValueError(f"Sleep: window={self.window} [m] needs recoater= (the wall(s) it follows)")
        self.keep_history = bool(keep_history)
        self.reference = bool(reference)
        if isinstance(batch, bool) or not isinstance(batch, (int, float)) or not (0.0 <= float(batch) < 1.0):
            raise ValueError(f"Sleep: batch={batch!r} (share of the awake particles, -) must be >= 0 and < 1")
        self.batch = float(batch)
        self._kernels = SleepKernels()
        if every is not None:
            from .triggers import Every
            self.trigger = Every(steps=every)
        self._sim = None
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self):
        self.count = np.zeros(0, np.int32)        # consecutive at-rest checks, indexed by particle id
        self.last_step = None                     # step of the previous check
        self.n_checks = 0
        self.n_deferred = 0                       # checks whose ready particles waited (batch)
        self.history = []                         # per check: (step, awake, asleep, slept, woken)
        self._bank_key = np.zeros(0, np.int64)    # banked contact history (sorted keys)
        self._bank_hist = np.zeros((0, 1))
        self._frozen = self._empty_frozen()

    @staticmethod
    def _empty_frozen():
        return {"pi": np.zeros(0, np.int64), "pj": np.zeros(0, np.int64), "d": np.zeros(0), "n": np.zeros((0, 3)),
                "fn": np.zeros(0), "ft": np.zeros((0, 3)), "flag": np.zeros(0, np.int32)}

    def state_dict(self) -> dict:
        return {"count": self.count.copy(), "last_step": self.last_step, "n_checks": self.n_checks,
                "history": [tuple(h) for h in self.history], "bank_key": self._bank_key.copy(),
                "bank_hist": self._bank_hist.copy(), "frozen": {k: v.copy() for k, v in self._frozen.items()}}

    def load_state_dict(self, st: dict) -> None:
        self.count = np.asarray(st["count"], np.int32).copy()
        self.last_step = None if st["last_step"] is None else int(st["last_step"])
        self.n_checks = int(st["n_checks"])
        self.history = [tuple(h) for h in st["history"]]
        self._bank_key = np.asarray(st["bank_key"], np.int64).copy()
        self._bank_hist = np.asarray(st["bank_hist"]).copy()
        self._frozen = {k: np.asarray(v).copy() for k, v in st["frozen"].items()}

    # ------------------------------------------------------------------ attach
    def attach(self, sim) -> None:
        names = [w.name for w in sim.scene.walls]
        self._rec = []
        for nm in self.recoater:
            if nm not in names:
                raise ValueError(f"Sleep: recoater={nm!r} is not a wall of the scene (walls: {names})")
            self._rec.append(names.index(nm))
        for k, w in enumerate(sim.scene.walls):
            if (w.motion is not None or w.name in self.recoater) and wall_shape(w.wall) is None:
                raise TypeError(f"Sleep: {'moving' if w.motion is not None else 'recoater'} wall {w.name!r} of type "
                                f"{type(w.wall).__name__} has no distance function; sleeping next to it is not "
                                f"supported")
        self._sim = sim
        sim.add_contact_source(self)

    # ------------------------------------------------------------------ helpers
    def _grow(self, n_ids):
        if len(self.count) < n_ids:
            self.count = np.concatenate([self.count, np.zeros(n_ids - len(self.count), np.int32)])

    def _next_step(self, sim):
        for op, trig, _ in sim.operations:
            if op is self:
                return int(trig.next_step(sim.step, sim.dt))
        return sim.step

    def _wall_plan(self, sim):
        """The walls to test at this check: a list of ``(wall, mode, Rs, tt, half_step)``, poses (R, t)
        sampled along each wall's path from the previous check to the next one. mode 0: a parked
        recoater (distance - r < window); 1: a moving recoater (distance < window + r + half_step); 2:
        another moving wall (distance < r + skin + reach + half_step); half_step [m] half the largest
        distance a wall point moves between two samples."""
        plan = []
        t0 = (self.last_step if self.last_step is not None else sim.step) * sim.dt
        t1 = self._next_step(sim) * sim.dt
        t_now = sim.time
        for w in sim.scene.walls:
            rec = w.name in self.recoater       # by name: walls may be taken out or put in
            if w.motion is None:
                if rec:
                    plan.append((w.wall, 0, np.eye(3)[None], np.zeros((1, 3)), 0.0))
                continue
            ts = np.unique(np.concatenate([np.linspace(min(t0, t_now), max(t1, t_now), 33), [t_now]]))
            if hasattr(w.motion, "poses"):
                Rs, tt, _, om = w.motion.poses(ts)
            else:
                ps = [w.motion.pose(float(s)) for s in ts]
                Rs, tt, om = (np.array([p.R for p in ps]), np.array([p.t for p in ps]),
                              np.array([p.omega for p in ps]))
            moved = (np.abs(tt - tt[0]).max() > 0) or (np.abs(Rs - Rs[0]).max() > 0)
            if not moved and not rec:
                continue
            # a wall point may move up to the sample spacing between samples (plus rotation x extent)
            step = float(np.linalg.norm(np.diff(tt, axis=0), axis=1).max()) if len(tt) > 1 else 0.0
            if len(tt) > 1 and np.abs(Rs - Rs[0]).max() > 0:
                ext = float(np.linalg.norm(sim.scene.hi - sim.scene.lo))
                step += float(np.linalg.norm(np.diff(Rs, axis=0), axis=(1, 2)).max()) * ext
            if rec and self.lookahead > 0:
                # the powder ahead: the wall translated along its velocity (now, or at the next check if
                # it is at rest now) by up to `lookahead`, samples a quarter window apart
                Rv, tv, vv, _ = w.motion.poses(np.array([t_now, max(t1, t_now)]))
                kv = 0 if np.linalg.norm(vv[0]) > 0 else 1
                sp = float(np.linalg.norm(vv[kv]))
                if sp > 0:
                    m = int(min(256, math.ceil(self.lookahead / max(0.25 * self.window, 1e-300))))
                    ext = np.linspace(0.0, self.lookahead, m + 1)[1:, None] * (vv[kv] / sp)
                    step = max(step, self.lookahead / m)
                    tt = np.concatenate([tt, tv[kv] + ext])
                    Rs = np.concatenate([Rs, np.repeat(Rv[kv:kv + 1], len(ext), axis=0)])
                    moved = True
            if not moved:
                Rs, tt = Rs[:1], tt[:1]
            plan.append((w.wall, 1 if rec else 2, np.ascontiguousarray(Rs, float),
                         np.ascontiguousarray(tt, float), 0.5 * step))
        return plan

    def _wall_near(self, sim, x, r, plan):
        """Reference (numpy) of the wall tests of ``plan``: particles near a moving wall (contact
        margin) or inside a recoater's window."""
        near = np.zeros(len(x), bool)
        if not len(x):
            return near
        margin = r + sim.skin + sim.reach
        for wall, mode, Rs, tt, hs in plan:
            if mode == 0:
                near |= wall_distance(wall, Rs[0], tt[0], x) - r < self.window
                continue
            reach = (self.window + r if mode == 1 else margin) + hs
            sel = ~near
            for k in range(len(tt)):
                idx = np.flatnonzero(sel)
                if not len(idx):
                    break
                d = wall_distance(wall, Rs[k], tt[k], x[idx])
                hit = d < reach[idx]
                near[idx[hit]] = True
                sel[idx[hit]] = False
        return near

    def _graph_spread(self, seed_pid, asleep_pid, hops):
        """Sleepers reachable from ``seed_pid`` within ``hops`` hops along frozen sleeper contacts."""
        if hops <= 0 or not len(self._frozen["pi"]) or not len(seed_pid):
            return np.zeros(0, np.int64)
        pi, pj = self._frozen["pi"], self._frozen["pj"]
        front = np.unique(seed_pid)
        seen = set(front.tolist())
        got = []
        allowed = np.asarray(asleep_pid)
        for _ in range(hops):
            a = np.concatenate([pj[np.isin(pi, front)], pi[np.isin(pj, front)]])
            a = np.unique(a[np.isin(a, allowed)])
            a = a[~np.isin(a, np.fromiter(seen, np.int64, len(seen)))]
            if not len(a):
                break
            seen.update(a.tolist())
            got.extend(a.tolist())
            front = a
        return np.array(sorted(got), np.int64)

    # ------------------------------------------------------------------ the check
    def __call__(self, sim) -> None:
        n = sim.n_particles
        self.n_checks += 1
        if n == 0:
            self.last_step = sim.step
            return
        self._grow(sim.next_particle_id)
        go, wake, counts, fixed, pid = self._classify(sim, self._wall_plan(sim), reference=self.reference)
        n_awake, n_asleep, n_go, n_wake = counts
        self.last_step = sim.step
        if n_go and not n_wake and n_go < self.batch * n_awake:
            n_go = 0                      # too few ready: they wait awake (their counters stay >= checks)
            self.n_deferred += 1
        if n_go or n_wake:
            if fixed is None:
                st = sim.engine_state("flag", "id")
                fixed, pid = st["flag"], st["id"]
            self._transition(sim, fixed, pid, go, wake)
        self.history.append((int(sim.step), n_awake - n_go + n_wake, n_asleep + n_go - n_wake, n_go, n_wake))

    def _classify(self, sim, plan, *, reference=False):
        """One check's classification, updating ``self.count``: (go, wake) bool masks in engine order,
        the (awake, asleep, go, wake) counts, and the flag and id arrays (``None`` from the kernels,
        which do not copy them)."""
        if reference:
            return self._check_numpy(sim, plan)
        tasks = []
        for wall, mode, Rs, tt, hs in plan:
            code, par = wall_shape(wall)
            base = self.window if mode < 2 else float(sim.skin)
            tasks.append((code, par, Rs, tt, mode, base, float(sim.reach), hs))
        go, wake, counts = self._kernels.check(self, sim, sim.n_particles, self.count, tasks,
                                               self._frozen["pi"], self._frozen["pj"])
        return go, wake, counts, None, None

    def _check_numpy(self, sim, plan):
        """The reference of one check in numpy (``reference=True``): the same rules as the kernels of
        :mod:`taichidem.sleep_check`. Returns (go, wake, (awake, asleep, go, wake) counts, flag, id)."""
        n = sim.n_particles
        st = sim.engine_state("flag", "id", "velocity", "angular_velocity", "radius", "position")
        fixed, pid = st["flag"], st["id"]
        v, w, r, x = st["velocity"], st["angular_velocity"], st["radius"], st["position"]
        awake = fixed == 0
        asleep = fixed == 2
        sp = np.linalg.norm(v, axis=1)
        rim = np.linalg.norm(w, axis=1) * r
        rest = awake & (sp < self.speed) & (rim < self.speed)
        fast = awake & ((sp > self.wake_speed) | (rim > self.wake_speed))
        # disturbance: entries of fast awake rows (every non-empty row belongs to an awake particle)
        disturbed = np.zeros(n, bool)
        if fast.any():
            nb = sim.neighbour_entries()
            rows, j = nb["row"], nb["partner"]
            disturbed[j[fast[rows]]] = True
            if sim.half_list:                # a half list holds each pair once: both directions
                disturbed[rows[fast[j]]] = True
        near = self._wall_near(sim, x, r, plan)
        wake = asleep & (disturbed | near)
        if self.wake_hops > 1 and wake.any():
            extra = self._graph_spread(pid[wake], pid[asleep], self.wake_hops - 1)
            if len(extra):
                wake |= asleep & np.isin(pid, extra)
        # at-rest counters (by id); disturbed or windowed particles start again
        c = self.count
        c[pid[awake & ~rest]] = 0
        c[pid[rest]] += 1
        c[pid[awake & (disturbed | near)]] = 0
        c[pid[wake]] = 0
        go = awake & rest & ~disturbed & ~near & (c[pid] >= self.checks)
        counts = (int(awake.sum()), int(asleep.sum()), int(go.sum()), int(wake.sum()))
        return go, wake, counts, fixed, pid

    def _transition(self, sim, fixed, pid, go, wake):
        n = len(fixed)
        H = sim.history_size
        has_h = H > 0 and self.keep_history
        half = sim.half_list
        new_fixed = fixed.copy()
        new_fixed[go] = 2
        new_fixed[wake] = 0
        rowless_after = new_fixed != 0
        # zero the velocities of the new sleepers first: the frozen contact records see them at rest
        if go.any():
            names = ("velocity", "predicted_velocity", "angular_velocity", "predicted_angular_velocity")
            st = sim.engine_state(*names)
            for a in st.values():
                a[go] = 0.0
            sim.set_engine_state(**st)
        woken_pid = pid[wake]
        # frozen contact records: drop those of woken particles (the engine reports them again)
        fz = self._frozen
        if len(fz["pi"]) and len(woken_pid):
            keep = ~(np.isin(fz["pi"], woken_pid) | np.isin(fz["pj"], woken_pid))
            self._frozen = fz = {k: v[keep] for k, v in fz.items()}
        nb = sim.neighbour_entries(history=has_h) if go.any() else {"row": ()}
        if len(nb["row"]):
            rep = sim.contact_report()
            oi, oj, fl = rep["row"], rep["partner"], rep["flag"]
            # entries of new sleepers' rows whose partner is rowless afterwards vanish from the list
            gone = go[oi] & rowless_after[oj]
            # keep one entry per pair (both rows of a full list hold it when both fall asleep now)
            dup = gone & go[oj] & (pid[oi] > pid[oj]) & (not half)
            rec = gone & ~dup & ((fl & 3) > 0)
            if rec.any():
                for k, val in (("pi", pid[oi[rec]]), ("pj", pid[oj[rec]]), ("d", rep["overlap"][rec]),
                               ("n", rep["normal"][rec]), ("fn", rep["normal_force"][rec]),
                               ("ft", rep["tangential_force"][rec]), ("flag", fl[rec].astype(np.int32))):
                    fz[k] = np.concatenate([fz[k], val])
            if has_h:
                hist = nb["history"]
                bank = gone & np.any(hist != 0, axis=1)
                if bank.any():
                    pi, pj, hb = pid[oi[bank]], pid[oj[bank]], hist[bank]
                    if half:
                        # a half list holds a pair once, in the row of an owner that may change: bank
                        # it under the smaller id, seen from that side
                        par = np.asarray(sim.model.history_parity() or (1,) * H, float)[:H]
                        sw = pi > pj
                        pi, pj = np.where(sw, pj, pi), np.where(sw, pi, pj)
                        hb = np.where(sw[:, None], hb * par, hb)
                    self._bank_add((pi << _SHIFT) | pj, hb)
        sim.set_engine_state(flag=new_fixed)
        sim.rebuild_neighbours()
        if has_h and len(woken_pid):
            self._restore_history(sim, woken_pid)

    def _bank_add(self, keys, hist):
        if self._bank_hist.shape[1] != hist.shape[1]:
            self._bank_hist = np.zeros((0, hist.shape[1]))
        k = np.concatenate([self._bank_key, keys])
        h = np.concatenate([self._bank_hist, hist.astype(float)])
        k, first = np.unique(k[::-1], return_index=True)     # newest wins
        self._bank_key, self._bank_hist = k, h[::-1][first]

    def _restore_history(self, sim, woken_pid):
        """After the rebuild: the rows of woken particles take the history of their pairs over, from
        the awake partner's entry (with the pair parity) or from the bank."""
        half = sim.half_list
        nb = sim.neighbour_entries(history=True)
        M = len(nb["row"])
        if M == 0:
            self._bank_drop(woken_pid, both=half)
            return
        H = sim.history_size
        st = sim.engine_state("id", "flag")
        pid, fixed = st["id"], st["flag"]
        rows, j = nb["row"], nb["partner"]
        woke = np.isin(pid, woken_pid)
        ent = np.flatnonzero(woke[rows])
        if not len(ent):
            self._bank_drop(woken_pid, both=half)
            return
        hist = nb["history"]
        keys = (pid[rows] << _SHIFT) | pid[j]
        order = np.argsort(keys, kind="stable")
        sk = keys[order]
        partner_awake = (fixed[j[ent]] == 0) & ~woke[j[ent]]
        par = np.asarray(sim.model.history_parity() or (1,) * H, float)[:H]
        changed = False
        # 1) partner stayed awake: its entry is current
        e1 = ent[partner_awake]
        if len(e1):
            rk = (pid[j[e1]] << _SHIFT) | pid[rows[e1]]
            pos = np.searchsorted(sk, rk)
            ok = (pos < len(sk)) & (sk[np.minimum(pos, len(sk) - 1)] == rk)
            hist[e1[ok]] = hist[order[pos[ok]]] * par
            changed |= bool(ok.any())
        # 2) partner asleep, fixed, or woken now: from the bank (banked from either side: a half list
        #    holds a pair in one row, and its owner may differ from the one at sleep time)
        e2 = ent[~partner_awake]
        if len(e2) and len(self._bank_key):
            bk = self._bank_key
            k2, flip = keys[e2], np.zeros(len(e2), bool)
            if half:                                    # banked under the smaller id (see _transition)
                flip = pid[rows[e2]] > pid[j[e2]]
                k2 = np.where(flip, (pid[j[e2]] << _SHIFT) | pid[rows[e2]], k2)
            pos = np.searchsorted(bk, k2)
            ok = (pos < len(bk)) & (bk[np.minimum(pos, len(bk) - 1)] == k2)
            hb = self._bank_hist[pos[ok]][:, :H]
            hist[e2[ok]] = np.where(flip[ok][:, None], hb * par, hb)
            changed |= bool(ok.any())
        if changed:
            sim.set_neighbour_history(hist)
        self._bank_drop(woken_pid, both=half)

    def _bank_drop(self, woken_pid, both=False):
        """Forget the banked pairs of woken particles (``both``: by either id, for the half list's
        one key per pair; else the pairs banked from the woken side)."""
        if len(self._bank_key):
            keep = ~np.isin(self._bank_key >> _SHIFT, woken_pid)
            if both:
                keep &= ~np.isin(self._bank_key & ((np.int64(1) << _SHIFT) - 1), woken_pid)
            self._bank_key, self._bank_hist = self._bank_key[keep], self._bank_hist[keep]

    # ------------------------------------------------------------------ public helpers
    def wake_all(self, sim=None) -> int:
        """Wake every sleeping particle now (rebuilds the neighbour list). Returns how many woke."""
        sim = sim or self._sim
        if sim is None:
            raise RuntimeError("Sleep.wake_all: the operation is not attached to a Simulation")
        n = sim.n_particles
        st = sim.engine_state("flag", "id")
        fixed = st["flag"]
        wake = fixed == 2
        if wake.any():
            pid = st["id"]
            self.count[pid[wake]] = 0
            self._transition(sim, fixed, pid, np.zeros(n, bool), wake)
        return int(wake.sum())

    def frozen_contacts(self):
        """Contacts between rowless partners (both asleep, or asleep and user-fixed) as recorded at sleep
        time: dict of ``pi``, ``pj`` (particle ids; normal from j to i), ``d`` overlap [m], ``n`` (M,3),
        ``fn`` [N], ``ft`` (M,3) [N], ``flag`` (bit 0 touching, bit 1 bond)."""
        return self._frozen

    def n_sleeping(self, sim=None) -> int:
        """Particles asleep now."""
        sim = sim or self._sim
        return int((sim.engine_state("flag")["flag"] == 2).sum())

    def __repr__(self):
        return (f"Sleep(speed={self.speed}, checks={self.checks}, wake_speed={self.wake_speed}, "
                f"wake_hops={self.wake_hops}, recoater={list(self.recoater)}, window={self.window}, "
                f"lookahead={self.lookahead})")
