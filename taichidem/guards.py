"""Run guards: checks that stop a run that has gone wrong, and start-state checks before the first step.

A DEM run with too large a time step, with heavily overlapping spheres at the start or with a
stiffness too low for its cohesion does not fail by itself: the spheres gain energy, fly out of the
domain and are deleted, and the run ends normally. The guards below turn that into an error that says
what happened and why (LAMMPS and LIGGGHTS stop with "Lost atoms" for the same reason).

``dt`` (at construction): an explicit dt above the critical step min(T_R, t_c / 10) (Rayleigh time, Hertz
contact time at the impact speed). Default ``"warn"``; ``"error"`` is ``Simulation(strict=True)``.

Running guards (checked every ``Engine.pose_block`` steps, before every operation fires, and at the end of every
``Simulation.run``; one kernel launch over the particles and the neighbour list):

``nonfinite``  a NaN or Inf in a position or a velocity.
``speed``      a speed above ``speed_factor`` (10) times the scene's speed scale: the largest of the
               initial and inserted particle speeds, the wall surface speeds, sqrt(2 |g| H) over the
               domain height H, and 0.1 m/s (removed particles included: their last speed is kept).
``overlap``    a particle-particle overlap above ``overlap_limit`` (0.25) of the smaller radius.
``lost``       a removed particle whose path since the last check crossed a wall (a plane, a face of a
               confining box, a solid box) instead of an open face of the domain. Removals through open
               faces are allowed and counted (``Simulation.guard_report()``).
``energy``     in a closed scene (no moving wall, no insertion, no body force, no cohesion, no gravity
               along a periodic axis, nothing removed, and no contact or mesh wall at the start, whose
               elastic energy the budget does not hold) the kinetic plus gravitational energy grew by
               more than ``energy_tolerance`` (0.1) of the reference energy (the initial kinetic energy
               plus the potential energy above the lowest corner of the domain) since the start.

Start-state checks (before any kernel runs, in numpy): overlaps above ``start_overlap`` (0.05) of the
smaller radius, coincident centres, and particles overlapping analytic walls by more than that
fraction of their radius or lying behind or inside them (``start``: ``"error"``, ``"warn"``, ``"off"``
or ``"relax"``: push the offending particles apart, :func:`relax_start`).

Each guard is ``"error"`` (raise :class:`RunGuardError` / :class:`StartStateError`), ``"warn"``
(one :class:`RunGuardWarning` per guard) or ``"off"``.
"""

import logging
import math
import warnings

import numpy as np
import taichi as ti

from .geometry.walls import WallBox, WallCylinder, WallPlane

__all__ = ["RunGuardError", "RunGuardWarning", "StartStateError", "DEFAULT_GUARDS", "parse_guards",
           "check_start", "relax_start"]

log = logging.getLogger("taichidem")

MODES = ("error", "warn", "off")
RUNNING = ("nonfinite", "speed", "overlap", "lost", "energy")
DEFAULT_GUARDS = {"nonfinite": "error", "speed": "error", "overlap": "error", "lost": "error", "energy": "error",
                  "start": "error", "dt": "warn", "speed_factor": 10.0, "overlap_limit": 0.25, "start_overlap": 0.05,
                  "energy_tolerance": 0.1, "relax_iterations": 500}
_NUMBERS = {"speed_factor": ("-", 1.0), "overlap_limit": ("of the smaller radius", 0.0),
            "start_overlap": ("of the smaller radius", 0.0), "energy_tolerance": ("of the reference energy", 0.0),
            "relax_iterations": ("iterations", 1)}


class RunGuardError(RuntimeError):
    """A running guard fired: the run stopped at a block boundary.

    Attributes: ``guard`` (its name), ``step``, ``time`` [s], ``particle_id`` (or ``None``),
    ``quantity`` (what was measured), ``value`` and ``limit`` (in ``unit``), ``cause`` (the likely
    cause, one sentence) and ``checkpoint`` (the newest checkpoint written by a ``Checkpointer`` of the
    run, every one of which passed the guards when it was written; ``None`` if there is none)."""

    def __init__(self, guard, *, step, time, particle_id, quantity, value, limit, unit, cause, checkpoint=None):
        self.guard, self.step, self.time, self.particle_id = guard, int(step), float(time), particle_id
        self.quantity, self.value, self.limit, self.unit = quantity, value, limit, unit
        self.cause, self.checkpoint = cause, checkpoint
        who = f"particle {particle_id}" if particle_id is not None else "the run"
        #: the message without the checkpoint
        self.summary = (f"run guard '{guard}' at step {self.step} (t = {self.time:.6g} s): {who}: {quantity} = "
                        f"{_fmt(value)} {unit}, limit {_fmt(limit)} {unit}; likely cause: {cause}")
        super().__init__(self.summary + (f"; last good checkpoint: {checkpoint}" if checkpoint else ""))


class RunGuardWarning(UserWarning):
    """A running or start-state guard in ``"warn"`` mode fired."""


class StartStateError(ValueError):
    """The start state is unphysical (heavy overlaps, coincident centres, particles in or behind walls).

    Attributes: ``check`` (``"overlap"``, ``"coincident"`` or ``"wall"``), ``ids`` (the first particle
    ids, at most 8), ``count``, ``worst`` and ``unit``."""

    def __init__(self, message, *, check, ids, count, worst, unit):
        self.check, self.ids, self.count, self.worst, self.unit = check, list(ids), int(count), worst, unit
        super().__init__(message)


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def parse_guards(arg, where: str = "Simulation") -> dict:
    """The guard settings from ``guards=``: ``None`` (the defaults, :data:`DEFAULT_GUARDS`), one mode for
    every guard (``"error"``, ``"warn"``, ``"off"``) or a dict overriding some keys. Raises a
    ``ValueError`` naming the key and the value."""
    out = dict(DEFAULT_GUARDS)
    if arg is None:
        return out
    if isinstance(arg, str):
        if arg not in MODES:
            raise ValueError(f"{where}: guards={arg!r} must be one of {MODES} or a dict of them")
        for k in RUNNING + ("start", "dt"):
            out[k] = arg
        return out
    if not isinstance(arg, dict):
        raise ValueError(f"{where}: guards={arg!r} must be None, a mode {MODES} or a dict")
    for k, v in arg.items():
        if k not in DEFAULT_GUARDS:
            raise ValueError(f"{where}: guards[{k!r}]: unknown guard; known: {sorted(DEFAULT_GUARDS)}")
        if k in _NUMBERS:
            unit, lo = _NUMBERS[k]
            try:
                f = float(v)
            except (TypeError, ValueError):
                f = float("nan")
            if isinstance(v, bool) or not (math.isfinite(f) and f >= lo):
                raise ValueError(f"{where}: guards[{k!r}]={v!r} [{unit}] must be a finite number >= {lo}")
            out[k] = int(f) if k == "relax_iterations" else f
        else:
            modes = MODES + ("relax",) if k == "start" else MODES
            if v not in modes:
                raise ValueError(f"{where}: guards[{k!r}]={v!r} must be one of {modes}")
            out[k] = v
    return out


# ---------------------------------------------------------------------------------------- start state
#: the largest overlap [fraction of the smaller radius] that :func:`relax_start` leaves
RELAX_TARGET = 1e-3


def _pairs_within(x, r, lo, hi, periodic, extra=0.0):
    """Index pairs (i < j) of spheres closer than r_i + r_j + ``extra`` [m]: a numpy cell list with cells
    of 2 r_max + extra. Returns (i, j, centre distance [m])."""
    n = len(x)
    if n < 2:
        z = np.zeros(0, np.int64)
        return z, z, np.zeros(0)
    L = np.asarray(hi, float) - np.asarray(lo, float)
    cs = 2.0 * float(r.max()) + extra
    ncell = np.maximum(1, np.floor(L / cs).astype(np.int64))
    ncell = np.minimum(ncell, 1 << 20)
    c = np.floor((x - lo) / L * ncell).astype(np.int64)
    for ax in range(3):
        c[:, ax] = np.mod(c[:, ax], ncell[ax]) if periodic[ax] else np.clip(c[:, ax], 0, ncell[ax] - 1)
    key = (c[:, 0] * ncell[1] + c[:, 1]) * ncell[2] + c[:, 2]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    out_i, out_j = [], []
    offs = [(a, b, d) for a in (-1, 0, 1) for b in (-1, 0, 1) for d in (-1, 0, 1)]
    seen = set()
    for o in offs:
        cn = c + np.asarray(o)
        ok = np.ones(n, bool)
        for ax in range(3):
            if periodic[ax]:
                cn[:, ax] = np.mod(cn[:, ax], ncell[ax])
            else:
                ok &= (cn[:, ax] >= 0) & (cn[:, ax] < ncell[ax])
        # a periodic axis with fewer than 3 cells visits the same neighbour cell twice
        okey = tuple(int(v) for v in np.mod(np.asarray(o), np.maximum(ncell, 1))) if np.all(periodic) else None
        if okey is not None and okey in seen:
            continue
        if okey is not None:
            seen.add(okey)
        nk = (cn[:, 0] * ncell[1] + cn[:, 1]) * ncell[2] + cn[:, 2]
        a = np.nonzero(ok)[0]
        s = np.searchsorted(ks, nk[a], "left")
        e = np.searchsorted(ks, nk[a], "right")
        cnt = e - s
        if not cnt.sum():
            continue
        ii = np.repeat(a, cnt)
        start = np.repeat(s - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt) + np.arange(cnt.sum())
        jj = order[start]
        keep = ii < jj
        out_i.append(ii[keep])
        out_j.append(jj[keep])
    if not out_i:
        z = np.zeros(0, np.int64)
        return z, z, np.zeros(0)
    i = np.concatenate(out_i)
    j = np.concatenate(out_j)
    if len(i):
        u = np.unique(i * n + j)
        i, j = u // n, u % n
    d = x[i] - x[j]
    for ax in range(3):
        if periodic[ax]:
            d[:, ax] -= L[ax] * np.round(d[:, ax] / L[ax])
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    near = dist < r[i] + r[j] + extra
    return i[near], j[near], dist[near]


def _pose0(entry):
    """Rotation and translation of a wall at t = 0 (identity for a static wall)."""
    if entry.motion is None:
        return np.eye(3), np.zeros(3)
    p = entry.motion.pose(0.0)
    return np.asarray(p.R, float), np.asarray(p.t, float)


def wall_gaps(wall, xb):
    """Signed gap [m] of points ``xb`` (body frame, (N,3)) from an analytic wall, per point: the
    distance from the powder side of the nearest active feature (negative: behind the plane, inside a
    solid, outside a confining box or tube). ``None`` for walls without an analytic form (meshes)."""
    if isinstance(wall, WallPlane):
        return (xb - wall.origin) @ wall.normal
    if isinstance(wall, WallBox):
        lo, hi = wall.lo, wall.hi
        if wall.inside:
            g = np.full(len(xb), np.inf)
            for ax in range(3):
                if np.isfinite(lo[ax]):
                    g = np.minimum(g, xb[:, ax] - lo[ax])
                if np.isfinite(hi[ax]):
                    g = np.minimum(g, hi[ax] - xb[:, ax])
            return g
        q = np.clip(xb, lo, hi)
        out = np.linalg.norm(xb - q, axis=1)
        inside = np.all((xb > lo) & (xb < hi), axis=1)
        depth = np.min(np.minimum(xb - lo, hi - xb), axis=1)
        return np.where(inside, -depth, out)
    if isinstance(wall, WallCylinder):
        u = xb - wall.center
        s = u @ wall.axis
        rho = np.linalg.norm(u - s[:, None] * wall.axis, axis=1)
        if wall.inside:
            return wall.radius - rho
        h = 0.5 * wall.length if math.isfinite(wall.length) else np.inf
        radial = rho - wall.radius
        axial = np.abs(s) - h
        inside = (radial < 0) & (axial < 0)
        outside = np.sqrt(np.maximum(radial, 0) ** 2 + np.maximum(axial, 0) ** 2)
        return np.where(inside, np.maximum(radial, axial), outside)
    return None


def _start_contacts(P, scene) -> bool:
    """True if the start state holds elastic energy the energy budget cannot see: any overlap of two
    particles or of a particle and an analytic wall, or any mesh wall."""
    if any(wall_gaps(e.wall, np.zeros((1, 3))) is None for e in scene.walls):
        return True
    if len(P["radius"]) == 0:
        return False
    found = check_start(P, scene, {"start_overlap": 0.0}, where="energy budget")
    return any(f[0] in ("overlap", "wall") for f in found)


def _ids_text(ids, count):
    head = ", ".join(str(int(k)) for k in ids[:5])
    return f"{head}{', ...' if count > 5 else ''}"


def check_start(P, scene, settings, *, where="Simulation"):
    """Start-state check of the particle arrays ``P`` (``Scene.particle_arrays()``) in ``scene``.
    Returns a list of findings ``(check, message, ids, count, worst, unit)``; empty when the start
    state is clean. Pure numpy; no kernel runs."""
    x, r = np.asarray(P["position"], float), np.asarray(P["radius"], float)
    n = len(r)
    found = []
    if n == 0:
        return found
    lim = float(settings["start_overlap"])
    i, j, dist = _pairs_within(x, r, scene.lo, scene.hi, scene.periodic)
    rs = np.minimum(r[i], r[j])
    co = dist <= 1e-9 * rs
    if co.any():
        ids = np.unique(np.stack([i[co], j[co]], 1).ravel())
        found.append(("coincident", f"{where}: {int(co.sum())} pair(s) of particles with coincident centres "
                      f"(particles {_ids_text(ids, len(ids))}); they sit fused with zero contact force",
                      ids[:8], len(ids), 0.0, "m"))
    ratio = (r[i] + r[j] - dist) / rs
    bad = (ratio > lim) & ~co
    if bad.any():
        k = np.argsort(-ratio[bad])
        bi, bj, br = i[bad][k], j[bad][k], ratio[bad][k]
        ids = np.stack([bi, bj], 1).ravel()
        _, first = np.unique(ids, return_index=True)
        ids = ids[np.sort(first)]
        found.append(("overlap", f"{where}: {int(bad.sum())} overlapping pair(s) above {lim:g} of the smaller "
                      f"radius at the start; worst {br[0]:.3g} of the smaller radius ({float(br[0] * rs[bad][k][0]):.3g} m) "
                      f"between particles {int(bi[0])} and {int(bj[0])}; particles {_ids_text(ids, len(ids))} "
                      f"(they would be ejected at high speed)", ids[:8], len(ids), float(br[0]), "of the smaller radius"))
    for entry in scene.walls:
        R, t = _pose0(entry)
        g = wall_gaps(entry.wall, (x - t) @ R)
        if g is None:
            continue
        fixed = np.asarray(P["fixed"], bool)
        over = (r - g) / r
        badw = (over > lim) & ~fixed
        if badw.any():
            k = np.argsort(-over[badw])
            ids = np.nonzero(badw)[0][k]
            behind = g[ids[0]] < 0
            what = "behind or inside" if behind else "overlapping"
            found.append(("wall", f"{where}: {int(badw.sum())} particle(s) {what} wall {entry.name!r} at the start "
                          f"(overlap above {lim:g} of the radius); worst particle {int(ids[0])}, centre "
                          f"{float(g[ids[0]]):.3g} m from the wall surface (radius {float(r[ids[0]]):.3g} m); "
                          f"particles {_ids_text(ids, len(ids))}", ids[:8], len(ids), float(over[ids[0]]),
                          "of the radius"))
    return found


def relax_start(P, scene, settings):
    """Push the particles of ``P`` apart (in place) until no overlap exceeds ``RELAX_TARGET`` (1e-3) of
    the smaller radius, nor an analytic wall overlap that fraction of the particle's radius.

    Geometric relaxation (Jacobi iterations, at most ``relax_iterations``): each pair above the target
    moves apart along its centre line by half its overlap, shared in proportion to the other
    particle's mass (fixed particles do not move); coincident centres get a fixed pseudo-random
    direction (seed 0); a particle in or behind a wall moves along the wall normal to touch it. Moved
    particles start at rest. The target is far below ``start_overlap``: the elastic energy of an
    overlap of 2.5 % of the radius launches a 50 um steel sphere at about 1.6 m/s (Hertz, E = 2.1 GPa),
    of 1e-3 at 0.03 m/s. Returns the number of iterations taken; raises :class:`StartStateError` if
    ``start_overlap`` is still exceeded after them."""
    x = np.asarray(P["position"], float)
    r = np.asarray(P["radius"], float)
    fixed = np.asarray(P["fixed"], bool)
    n = len(r)
    lim = min(RELAX_TARGET, float(settings["start_overlap"]))
    target = 0.0
    rng = np.random.default_rng(0)
    mobile = (~fixed).astype(float)
    w_mass = r ** 3
    moved = np.zeros(n, bool)
    L = scene.hi - scene.lo
    for it in range(int(settings["relax_iterations"])):
        i, j, dist = _pairs_within(x, r, scene.lo, scene.hi, scene.periodic)
        rs = np.minimum(r[i], r[j])
        ov = r[i] + r[j] - dist
        sel = ov > lim * rs
        dx = np.zeros_like(x)
        any_move = bool(sel.any())
        if any_move:
            i, j, dist, rs, ov = i[sel], j[sel], dist[sel], rs[sel], ov[sel]
            d = x[i] - x[j]
            for ax in range(3):
                if scene.periodic[ax]:
                    d[:, ax] -= L[ax] * np.round(d[:, ax] / L[ax])
            z = dist <= 1e-12 * rs
            if z.any():
                u = rng.normal(size=(int(z.sum()), 3))
                d[z] = u / np.linalg.norm(u, axis=1)[:, None]
                dist = np.where(z, 1.0, dist)
            nrm = d / dist[:, None]
            push = ov - target * rs
            wi = mobile[i] * w_mass[j]
            wj = mobile[j] * w_mass[i]
            tot = np.where(wi + wj > 0, wi + wj, 1.0)
            # Jacobi: each pair's correction counted once per particle; halved against over-correction
            np.add.at(dx, i, 0.5 * (push * wi / tot)[:, None] * nrm)
            np.add.at(dx, j, -0.5 * (push * wj / tot)[:, None] * nrm)
        for entry in scene.walls:
            R, t = _pose0(entry)
            xb = (x - t) @ R
            g = wall_gaps(entry.wall, xb)
            if g is None:
                continue
            badw = ((r - g) > lim * r) & ~fixed
            if not badw.any():
                continue
            any_move = True
            eps = 1e-6 * r[badw]
            # the wall normal by a central difference of the gap (works for every analytic wall)
            nb = np.zeros((int(badw.sum()), 3))
            for ax in range(3):
                e = np.zeros(3)
                e[ax] = 1.0
                gp = wall_gaps(entry.wall, xb[badw] + eps[:, None] * e)
                gm = wall_gaps(entry.wall, xb[badw] - eps[:, None] * e)
                nb[:, ax] = (gp - gm) / (2 * eps)
            nb /= np.maximum(np.linalg.norm(nb, axis=1), 1e-300)[:, None]
            need = (r[badw] * (1 - target)) - g[badw]
            dx[badw] += (need[:, None] * nb) @ R.T
        if not any_move:
            P["velocity"][moved] = 0.0
            P["angular_velocity"][moved] = 0.0
            return it
        moved |= np.linalg.norm(dx, axis=1) > 0
        x += dx
        for ax in range(3):
            if scene.periodic[ax]:
                x[:, ax] = scene.lo[ax] + np.mod(x[:, ax] - scene.lo[ax], L[ax])
            else:
                x[:, ax] = np.clip(x[:, ax], scene.lo[ax], scene.hi[ax])
        P["position"] = x
    left = check_start(P, scene, settings, where="Simulation (relax)")
    if left:
        c = left[0]
        raise StartStateError(f"{c[1]}; still so after {settings['relax_iterations']} relaxation iterations "
                              f"(guards['relax_iterations'])", check=c[0], ids=c[2], count=c[3], worst=c[4],
                              unit=c[5])
    P["velocity"][moved] = 0.0
    P["angular_velocity"][moved] = 0.0
    return int(settings["relax_iterations"])


def start_state(P, scene, settings, where="Simulation"):
    """Apply the ``start`` guard to ``P``: raise, warn, relax (in place) or nothing. Returns the list of
    findings before any relaxation."""
    mode = settings["start"]
    if mode == "off":
        return []
    found = check_start(P, scene, settings, where=where)
    if not found:
        return found
    if mode == "relax":
        it = relax_start(P, scene, settings)
        log.info("taichidem: start state relaxed in %d iterations (%s)", it, "; ".join(f[1] for f in found))
        return found
    if mode == "warn":
        for f in found:
            warnings.warn(f[1], RunGuardWarning, stacklevel=3)
        return found
    c = found[0]
    hint = ("; move them apart, or build with guards={'start': 'relax'} to push them apart before the run, "
            "or guards={'start': 'off'} to run anyway")
    raise StartStateError(c[1] + hint, check=c[0], ids=c[2], count=c[3], worst=c[4], unit=c[5])


# ---------------------------------------------------------------------------------------- running
@ti.kernel
def _k_scan(e: ti.template(), s: ti.template(), gx: ti.f64, gy: ti.f64, gz: ti.f64, big: ti.f64,
            energy: ti.i32, fo: ti.types.ndarray(), io: ti.types.ndarray(), so: ti.types.ndarray(),
            xo: ti.types.ndarray(), po: ti.types.ndarray()):
    """One pass: fo[0] largest speed [m/s], fo[1] largest overlap / smaller radius; io[0] non-finite
    count, io[1] a particle id with a non-finite value, io[2] the id at the largest speed, io[3], io[4]
    the ids of the worst pair; so[0] kinetic energy [J], so[1] gravitational potential -m g.x [J];
    xo, po: positions and ids (for the lost-particle check). The energies only with ``energy`` != 0.
    Maxima are read before the atomic (most values are below the running maximum, and an atomic max
    on the CPU is a compare-and-swap that writes the shared cache line even then)."""
    n = e.n_particles[None]
    g = ti.Vector([gx, gy, gz])
    for a in range(n):
        xa = ti.cast(e.x[a], ti.f64)
        va = ti.cast(e.v[a], ti.f64)
        for q in ti.static(range(3)):
            xo[a, q] = xa[q]
        po[a] = e.pid[a]
        ok = 1
        for q in ti.static(range(3)):
            if not (ti.abs(xa[q]) < big and ti.abs(va[q]) < big):
                ok = 0
        if ok == 0:
            ti.atomic_add(io[0], 1)
            io[1] = e.pid[a]
        elif e.fixed[a] != 1:
            sp = ti.cast(va.norm(), ti.f32)
            if sp > fo[0]:
                ti.atomic_max(fo[0], sp)
            if energy != 0:
                m = ti.cast(e.m[a], ti.f64)
                ek = 0.5 * m * va.norm_sqr()
                if ti.static(e.rotation):
                    wa = ti.cast(e.w[a], ti.f64)
                    ek += 0.5 * wa.norm_sqr() * 0.4 * m * ti.cast(e.r[a], ti.f64) ** 2
                so[0] += ek
                so[1] -= m * g.dot(xa)
    nb = e.n_built[None]
    for a in range(nb):
        for k in range(e.nb_start[a], e.nb_start[a + 1]):
            b = s.j[k]
            d = e.min_image(e.x[a] - e.x[b])
            ra = e.r[a]
            rb = e.r[b]
            ratio = ti.cast((ra + rb - d.norm()) / ti.min(ra, rb), ti.f32)
            if ratio > fo[1]:
                ti.atomic_max(fo[1], ratio)
    for a in range(n):
        if e.fixed[a] != 1 and ti.cast(e.v[a].norm(), ti.f32) >= fo[0]:
            io[2] = e.pid[a]
    for a in range(nb):
        for k in range(e.nb_start[a], e.nb_start[a + 1]):
            b = s.j[k]
            d = e.min_image(e.x[a] - e.x[b])
            ra = e.r[a]
            rb = e.r[b]
            ratio = (ra + rb - d.norm()) / ti.min(ra, rb)
            if fo[1] > 0 and ti.cast(ratio, ti.f32) >= fo[1]:
                io[3] = e.pid[a]
                io[4] = e.pid[b]


class RunGuards:
    """The running guards of one Simulation (bookkeeping between checks; see the module docstring)."""

    def __init__(self, sim, settings, P):
        self.sim = sim
        self.s = settings
        self.active = any(settings[k] != "off" for k in RUNNING)
        self.last_step = sim.step
        self.warned = set()
        self.n_open = 0                 # removals through open faces of the domain
        self.n_wall = 0
        self.n_checks = 0
        self.removed_seen = 0
        self.removed_speed = {}         # id -> speed [m/s] at removal
        sc = sim.scene
        n = len(P["radius"])
        v0 = float(np.linalg.norm(P["velocity"], axis=1).max()) if n else 0.0
        H = float(np.max(sc.hi - sc.lo))
        vg = math.sqrt(2 * float(np.linalg.norm(sc.gravity)) * H)
        vw = 0.0
        for w in sc.walls:
            if w.motion is None or not hasattr(w.motion, "pose"):
                continue
            ext = float(np.linalg.norm(sc.hi - sc.lo))
            if isinstance(w.wall, WallCylinder):
                ext = w.wall.radius
            try:
                for tt in np.linspace(0.0, 1.0, 11):
                    p = w.motion.pose(float(tt))
                    vw = max(vw, float(np.linalg.norm(p.v)) + float(np.linalg.norm(p.omega)) * ext)
            except Exception:   # noqa: BLE001 -- a motion that cannot be sampled: no wall speed
                pass
        self.v_scale = max(v0, vg, vw, 0.1, float(sim.dt_info.get("impact_velocity", 0.0)) if
                           sim.dt_info.get("mode") == "auto" else 0.0)
        self.v_scale_parts = {"initial": v0, "gravity": vg, "walls": vw}
        self.g = np.asarray(sc.gravity, float)
        self.closed = (not any(w.motion is not None for w in sc.walls) and not sim.body_forces
                       and float(sim.reach) == 0.0
                       and not any(sc.periodic[ax] and self.g[ax] != 0 for ax in range(3)))
        # the budget holds kinetic and gravitational energy only: a start state with contacts (elastic
        # energy stored in overlaps, released in the first steps) or with mesh walls (whose overlaps are
        # not measured here) is not checked
        self.closed = self.closed and not _start_contacts(P, sc)
        self._energy_start(P)
        self.floor = None
        nr = sim._np_real()
        cap = sim.capacity
        self.fo = np.zeros(2, np.float32)
        self.io = np.zeros(5, np.int32)
        self.so = np.zeros(2, nr)
        self.xo = [np.zeros((cap, 3)), np.zeros((cap, 3))]
        self.po = [np.zeros(cap, np.int32), np.zeros(cap, np.int32)]
        self.buf = 0
        self.prev = (np.asarray(P["position"], float).copy(), np.arange(n))
        self.big = 3e38 if nr == np.float32 else 1e300

    # ---------------------------------------------------------------- hooks
    def note_speeds(self, v):
        """Particles inserted with velocities ``v`` (K,3) [m/s] raise the speed scale."""
        if len(v):
            self.v_scale = max(self.v_scale, float(np.linalg.norm(np.asarray(v, float), axis=1).max()))

    def on_removed(self, ids, vs):
        """The last speeds [m/s] of particles the engine removed (called from the neighbour rebuild)."""
        if self.active and len(ids):
            sp = np.linalg.norm(np.asarray(vs, float), axis=1)
            for k, v in zip(np.asarray(ids).tolist(), sp.tolist()):
                self.removed_speed[int(k)] = v

    def restart(self):
        """After a checkpoint was loaded: the state, the step and the removal list are new."""
        sim = self.sim
        n = sim.n_particles
        self.last_step = sim.step
        self.removed_seen = len(sim.removed)
        self.removed_speed.clear()
        self.prev = (sim.engine.x.to_numpy()[:n].astype(float), sim.engine.pid.to_numpy()[:n])
        self.e0 = None              # the start energy of a resumed run is not known

    def due(self, *, end=False, force=False) -> bool:
        if not self.active:
            return False
        k = self.sim.step - self.last_step
        if force:
            return k > 0
        return k >= self.sim.engine.pose_block or (end and k > 0)

    # ---------------------------------------------------------------- the check
    def check(self):
        sim = self.sim
        e = sim.engine
        self.n_checks += 1
        self.last_step = sim.step
        cap = e.N
        if self.xo[0].shape[0] < cap:
            self.xo = [np.zeros((cap, 3)), np.zeros((cap, 3))]
            self.po = [np.zeros(cap, np.int32), np.zeros(cap, np.int32)]
        b = self.buf = 1 - self.buf
        self.fo[:] = 0
        self.io[:] = 0
        self.so[:] = 0
        want_e = (self.s["energy"] != "off" and self.closed and sim.n_removed == 0
                  and not getattr(sim, "n_inserted", 0) and self.e0 is not None)
        _k_scan(e, sim._store, float(self.g[0]), float(self.g[1]), float(self.g[2]), self.big, int(want_e),
                self.fo, self.io, self.so, self.xo[b], self.po[b])
        n = sim.n_particles
        vmax, omax = float(self.fo[0]), float(self.fo[1])
        s = self.s
        if self.io[0] > 0 and s["nonfinite"] != "off":
            self._fire("nonfinite", int(self.io[1]), "non-finite position or velocity components (particles)",
                       int(self.io[0]), 0, "particle(s)")
        lim_v = s["speed_factor"] * self.v_scale
        if s["speed"] != "off":
            # removed particles first: an explosion ejects them before anything else is seen
            if self.removed_speed:
                pid, sp = max(self.removed_speed.items(), key=lambda kv: kv[1])
                if sp > lim_v:
                    self.removed_speed.clear()
                    self._fire("speed", pid, "speed at removal from the domain", sp, lim_v, "m/s")
            if vmax > lim_v:
                self._fire("speed", int(self.io[2]), "speed", vmax, lim_v, "m/s")
        self.removed_speed.clear()
        if s["overlap"] != "off" and omax > s["overlap_limit"]:
            self._fire("overlap", int(self.io[3]), f"overlap with particle {int(self.io[4])} / smaller radius",
                       omax, s["overlap_limit"], "(-)")
        self._check_removed(b)
        if want_e:
            etot = float(self.so[0] + self.so[1])
            if etot > self.e0 + s["energy_tolerance"] * self.e_ref:
                self._fire("energy", None, "kinetic + gravitational energy growth", etot - self.e0,
                           s["energy_tolerance"] * self.e_ref, "J")
        self.prev = (self.xo[b][:n], self.po[b][:n])

    def _energy_start(self, P):
        """The energy at the start [J] (kinetic, rotational and gravitational -m g.x of the mobile
        particles, from the scene's arrays) and the scale of the tolerance: the kinetic energy plus the
        potential energy above the domain's lowest corner along gravity."""
        sc = self.sim.scene
        n = len(P["radius"])
        if n == 0:
            self.e0, self.e_ref = 0.0, 1e-300
            return
        rho = np.array([sc.materials[k].density for k in P["material"]])
        r = np.asarray(P["radius"], float)
        m = 4.0 / 3.0 * math.pi * r ** 3 * rho * (~np.asarray(P["fixed"], bool))
        x = np.asarray(P["position"], float)
        ke = float(0.5 * np.sum(m * np.sum(np.asarray(P["velocity"], float) ** 2, 1))
                   + 0.5 * np.sum(0.4 * m * r ** 2 * np.sum(np.asarray(P["angular_velocity"], float) ** 2, 1)))
        g = self.g
        pe = float(-np.sum(m * (x @ g)))
        corners = np.array([[(sc.hi if i & 1 else sc.lo)[0], (sc.hi if i & 2 else sc.lo)[1],
                             (sc.hi if i & 4 else sc.lo)[2]] for i in range(8)])
        base = float(np.min(-(corners @ g)))          # the lowest potential per unit mass in the box
        self.e0 = ke + pe
        self.e_ref = max(ke + pe - float(np.sum(m)) * base, 1e-300)

    def _check_removed(self, b):
        sim = self.sim
        new = sim.removed[self.removed_seen:]
        self.removed_seen = len(sim.removed)
        if not new:
            return
        ids = np.concatenate([np.asarray(r["ids"]) for r in new]).astype(np.int64)
        xs = np.concatenate([np.asarray(r["positions"], float).reshape(-1, 3) for r in new])
        px, pp = self.prev
        if len(pp):
            srt = np.argsort(pp, kind="stable")
            ps = pp[srt]
            k = np.minimum(np.searchsorted(ps, ids), len(ps) - 1)
            known = ps[k] == ids
            x0 = np.where(known[:, None], px[srt][k], xs)
        else:
            x0 = xs.copy()
        crossed = np.zeros(len(ids), bool)
        which = [""] * len(ids)
        t_now = sim.time
        for entry in sim.scene.walls:
            if entry.motion is None:
                R, t = np.eye(3), np.zeros(3)
            else:
                p = entry.motion.pose(float(t_now))
                R, t = np.asarray(p.R, float), np.asarray(p.t, float)
            g1 = wall_gaps(entry.wall, (xs - t) @ R)
            if g1 is None:
                continue
            g0 = wall_gaps(entry.wall, (x0 - t) @ R)
            if isinstance(entry.wall, WallBox) and not entry.wall.inside:
                # a solid block: the path entered it (a sample of the segment lies inside)
                hit = g1 < 0
                for f in np.linspace(0.0, 1.0, 17)[1:-1]:
                    hit |= wall_gaps(entry.wall, ((x0 + f * (xs - x0)) - t) @ R) < 0
                c = hit & (g0 > 0)
            elif isinstance(entry.wall, WallCylinder) and not entry.wall.inside:
                c = g1 < 0
            else:
                # a plane, a confining box or tube: the centre went from the powder side to beyond the
                # surface (an overlap of more than the radius)
                c = (g0 > 0) & (g1 < 0)
            for q in np.nonzero(c & ~crossed)[0]:
                which[q] = entry.name
            crossed |= c
        n_open = int((~crossed).sum())
        self.n_open += n_open
        if n_open:
            log.info("taichidem: %d particle(s) left through open faces of the domain (%d in all)", n_open,
                     self.n_open)
        if crossed.any():
            self.n_wall += int(crossed.sum())
            q = int(np.nonzero(crossed)[0][0])
            if self.s["lost"] != "off":
                self._fire("lost", int(ids[q]), f"particles removed after passing through wall {which[q]!r} "
                           f"(of {len(ids)} removed since the last check)", int(crossed.sum()), 0, "particle(s)")

    # ---------------------------------------------------------------- firing
    def cause(self, guard) -> str:
        sim = self.sim
        info = sim.dt_info
        crit = float(info.get("critical_dt", math.inf))
        start = getattr(sim, "_start_findings", [])
        if math.isfinite(crit) and sim.dt > crit:
            return (f"dt = {sim.dt:.3g} s is {sim.dt / crit:.3g} x the critical step {crit:.3g} s "
                    f"(Rayleigh time {info.get('rayleigh_time', math.inf):.3g} s, contact time/10 "
                    f"{info.get('contact_time', math.inf) / 10:.3g} s): use dt='auto' or a smaller dt")
        if start:
            return f"the start state ({start[0][0]} found before the first step; the start guard was not 'error')"
        if guard == "overlap" and sim.reach > 0:
            return ("the stiffness is too low for the cohesion (cohesive pull-in overlaps spheres): "
                    "raise the Young's modulus / stiffness or lower the surface energy")
        if guard == "lost":
            return "particles tunnelled through a wall: a wall too thin for the speed, or dt too large for the wall stiffness"
        if guard == "energy":
            return "the integration gains energy: dt too large for the contact stiffness or damping"
        return ("dt near the stability limit for this contact model, or a very stiff contact: try a smaller "
                "dt_fraction")

    def _fire(self, guard, pid, quantity, value, limit, unit):
        mode = self.s[guard]
        err = RunGuardError(guard, step=self.sim.step, time=self.sim.time, particle_id=pid, quantity=quantity,
                            value=value, limit=limit, unit=unit, cause=self.cause(guard),
                            checkpoint=self._checkpoint())
        if mode == "error":
            raise err
        if guard not in self.warned:
            self.warned.add(guard)
            warnings.warn(str(err), RunGuardWarning, stacklevel=4)

    def _checkpoint(self):
        for op, _, _ in self.sim.operations:
            latest = getattr(op, "latest", None)
            if latest and hasattr(op, "existing"):
                return latest
        return None

    def report(self) -> dict:
        return {"checks": self.n_checks, "removed_open": self.n_open, "removed_through_walls": self.n_wall,
                "speed_limit": self.s["speed_factor"] * self.v_scale, "speed_scale": self.v_scale,
                "closed": self.closed, "warned": sorted(self.warned)}
