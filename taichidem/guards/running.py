"""Running guards: checks at block boundaries from one kernel launch (``taichidem.guards``)."""
import math
import warnings

import numpy as np
import taichi as ti

from ..geometry.walls import WallBox, WallCylinder
from .settings import RUNNING, RunGuardError, RunGuardWarning, log
from .energy import restored_reference
from .mesh import segments_cross
from .start import _start_contacts, wall_gaps

@ti.func
def _wall_overlap(e: ti.template(), a, wp: ti.types.ndarray()):
    """The largest overlap / radius of particle ``a`` with a wall, and that wall's index (-1 for none):
    the analytic walls' features where the engine applies them (gap above -radius), and the mesh
    triangles in the particle's candidate list (the engine's own list, built at the neighbour rebuild).
    ``wp[wi]``: the rotation (row-major) and translation of wall ``wi`` now."""
    worst = ti.cast(-1.0, ti.f64)
    wbest = -1
    ra = ti.cast(e.r[a], ti.f64)
    xa = ti.cast(e.x[a], ti.f64)
    for wi, wobj in ti.static(enumerate(e.wall_objs)):
        Rm = ti.Matrix([[wp[wi, 0], wp[wi, 1], wp[wi, 2]], [wp[wi, 3], wp[wi, 4], wp[wi, 5]],
                        [wp[wi, 6], wp[wi, 7], wp[wi, 8]]], ti.f64)
        tw = ti.Vector([wp[wi, 9], wp[wi, 10], wp[wi, 11]], ti.f64)
        xb = ti.cast(Rm.transpose() @ (xa - tw), e.real)
        if ti.static(getattr(wobj, "kind", "") == "mesh"):
            for k in range(wobj.cnt[a]):
                q, kind = wobj.closest(wobj.cand[a, k], xb)
                ov = (ra - ti.cast((xb - q).norm(), ti.f64)) / ra
                if ov > worst:
                    worst, wbest = ov, wi
        else:
            for kf in ti.static(range(wobj.n_features)):
                gk, nb = wobj.feature(kf, xb)
                gap = ti.cast(gk, ti.f64)
                if gap > -ra and (ra - gap) / ra > worst:
                    worst, wbest = (ra - gap) / ra, wi
    return worst, wbest


@ti.func
def _pair_overlap(e: ti.template(), a, b):
    """Overlap of particles ``a`` and ``b`` over the smaller radius (negative: apart)."""
    d = e.min_image(e.x[a] - e.x[b])
    return (e.r[a] + e.r[b] - d.norm()) / ti.min(e.r[a], e.r[b])


@ti.kernel
def _k_scan(e: ti.template(), s: ti.template(), gx: ti.f64, gy: ti.f64, gz: ti.f64, big: ti.f64,
            energy: ti.i32, fo: ti.types.ndarray(), io: ti.types.ndarray(), so: ti.types.ndarray(),
            xo: ti.types.ndarray(), po: ti.types.ndarray(), wp: ti.types.ndarray(), wo: ti.types.ndarray(),
            wk: ti.types.ndarray()):
    """One pass: fo[0] largest speed [m/s], fo[1] largest overlap / smaller radius; io[0] non-finite
    count, io[1] a particle id with a non-finite value, io[2] the id at the largest speed, io[3], io[4]
    the ids of the worst pair; so[0] kinetic energy [J], so[1] gravitational potential -m g.x [J];
    xo, po: positions and ids (for the lost-particle check); wo, wk: each mobile particle's largest
    overlap / radius with a wall and the wall's index (-1: none; ``_wall_overlap``, poses ``wp``). The
    energies only with ``energy`` != 0.
    Maxima are read before the atomic (most values are below the running maximum, and an atomic max
    on the CPU is a compare-and-swap that writes the shared cache line even then)."""
    n = e.n_particles[None]
    for a in range(n):
        # (g is built inside the loop: a float64 vector computed before a parallel loop becomes a global
        # temporary of the kernel, which breaks the whole kernel on the gfx backends; see runtime.py)
        g = ti.Vector([gx, gy, gz])
        xa = ti.cast(e.x[a], ti.f64)
        va = ti.cast(e.v[a], ti.f64)
        for q in ti.static(range(3)):
            xo[a, q] = xa[q]
        po[a] = e.pid[a]
        ok = 1
        for q in ti.static(range(3)):
            if not (ti.abs(xa[q]) < big and ti.abs(va[q]) < big):
                ok = 0
        wo[a] = ti.cast(-1.0, ti.f32)
        wk[a] = -1
        if ok == 0:
            ti.atomic_add(io[0], 1)
            io[1] = e.pid[a]
        elif e.fixed[a] != 1:
            if ti.static(len(e.wall_objs) > 0):
                ow, kw = _wall_overlap(e, a, wp)
                wo[a] = ti.cast(ow, ti.f32)
                wk[a] = kw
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
            ratio = ti.cast(_pair_overlap(e, a, s.j[k]), ti.f32)
            if ratio > fo[1]:
                ti.atomic_max(fo[1], ratio)
    for a in range(n):
        if e.fixed[a] != 1 and ti.cast(e.v[a].norm(), ti.f32) >= fo[0]:
            io[2] = e.pid[a]
    for a in range(nb):
        for k in range(e.nb_start[a], e.nb_start[a + 1]):
            b = s.j[k]
            if fo[1] > 0 and ti.cast(_pair_overlap(e, a, b), ti.f32) >= fo[1]:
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
        vw = self._wall_speed(np.linspace(0.0, 1.0, 11))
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
        self.wo = np.zeros(cap, np.float32)
        self.wk = np.zeros(cap, np.int32)
        self.wp = np.zeros((max(1, len(sc.walls)), 12))
        self.buf = 0
        self.prev = (np.asarray(P["position"], float).copy(), np.arange(n))
        self.prev_time = float(sim.time)      # [s] the time of self.prev (the last check)
        self.big = 3e38 if nr == np.float32 else 1e300

    def _wall_speed(self, times) -> float:
        """Fastest point [m/s] of any moving wall at ``times`` [s]: ``|v| + |omega| * extent``, the extent a
        cylinder's radius or the domain's diagonal (a motion that cannot be sampled counts 0)."""
        sc = self.sim.scene
        vw = 0.0
        for w in sc.walls:
            if w.motion is None or not hasattr(w.motion, "max_point_speed"):
                continue
            ext = w.wall.radius if isinstance(w.wall, WallCylinder) else float(np.linalg.norm(sc.hi - sc.lo))
            try:
                vw = max(vw, w.motion.max_point_speed(times, radius=ext))
            except Exception:   # noqa: BLE001 -- a motion that cannot be sampled: no wall speed
                pass
        return vw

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
        self.prev_time = float(sim.time)
        # the restored state passed the guards when it was written: its speeds (a grain a fast wall threw
        # before the checkpoint) and the walls' speeds now are within the scale
        v = sim.engine.v.to_numpy()[:n].astype(float)
        vp = float(np.linalg.norm(v, axis=1).max()) if n else 0.0
        self.v_scale = max(self.v_scale, vp, self._wall_speed(np.array([float(sim.time)])))
        # the energy budget of the resumed run: the restored state's energy plus the elastic energy in
        # its overlaps (guards.energy), or no budget (logged) where that cannot be estimated
        self.e0 = None
        self.restored_elastic = None
        if self.closed and self.s["energy"] != "off":
            e0, e_ref, el = restored_reference(sim, self.g)
            if e0 is None:
                log.info("taichidem: energy guard off after the restore at step %d: %s", sim.step, el)
            else:
                self.e0, self.e_ref, self.restored_elastic = e0, e_ref, el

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
            self.wo = np.zeros(cap, np.float32)
            self.wk = np.zeros(cap, np.int32)
        if self.wp.shape[0] < len(sim.scene.walls):          # a wall added during the run
            self.wp = np.zeros((len(sim.scene.walls), 12))
        for wi, entry in enumerate(sim.scene.walls):
            if entry.motion is None:
                self.wp[wi, :9], self.wp[wi, 9:] = np.eye(3).ravel(), 0.0
            else:
                p = entry.motion.pose(float(sim.time))
                self.wp[wi, :9], self.wp[wi, 9:] = np.asarray(p.R, float).ravel(), np.asarray(p.t, float)
        b = self.buf = 1 - self.buf
        self.fo[:] = 0
        self.io[:] = 0
        self.so[:] = 0
        want_e = (self.s["energy"] != "off" and self.closed and sim.n_removed == 0
                  and not getattr(sim, "n_inserted", 0) and self.e0 is not None)
        _k_scan(e, sim._store, float(self.g[0]), float(self.g[1]), float(self.g[2]), self.big, int(want_e),
                self.fo, self.io, self.so, self.xo[b], self.po[b], self.wp, self.wo, self.wk)
        n = sim.n_particles
        vmax, omax = float(self.fo[0]), float(self.fo[1])
        s = self.s
        if self.io[0] > 0 and s["nonfinite"] != "off":
            self._fire("nonfinite", int(self.io[1]), "non-finite position or velocity components (particles)",
                       int(self.io[0]), 0, "particle(s)")
        # strokes scheduled after the start (a study's fast return, a motion changed mid-run) raise the
        # scale: the walls' speeds since the last check; the scale never falls, since a particle a wall
        # has hit keeps its speed after the wall stops
        vw = (self._wall_speed(np.linspace(float(self.prev_time), float(sim.time), 9)) if s["speed"] != "off"
              else 0.0)
        if vw > self.v_scale:
            self.v_scale = vw
            self.v_scale_parts["walls"] = max(self.v_scale_parts["walls"], vw)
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
                       omax, s["overlap_limit"], "(-)",
                       pair_walls=self._walls_touching(b, n, (int(self.io[3]), int(self.io[4]))))
        if s["overlap"] != "off" and sim.scene.walls and n:
            k = int(np.argmax(self.wo[:n]))
            if self.wo[k] > s["overlap_limit"]:
                w = sim.scene.walls[int(self.wk[k])]
                self._fire("overlap", int(self.po[b][k]), f"overlap with wall {w.name!r} / radius",
                           float(self.wo[k]), s["overlap_limit"], "(-)", wall=w.name)
        self._check_removed(b)
        if want_e:
            etot = float(self.so[0] + self.so[1])
            if etot > self.e0 + s["energy_tolerance"] * self.e_ref:
                self._fire("energy", None, "kinetic + gravitational energy growth", etot - self.e0,
                           s["energy_tolerance"] * self.e_ref, "J")
        self.prev = (self.xo[b][:n], self.po[b][:n])
        self.prev_time = float(sim.time)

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
            if g1 is None and getattr(entry.wall, "kind", "") == "mesh":
                # a mesh: the path since the last check, in the mesh's frame (its start at the mesh's pose
                # of the last check, its end at the pose now), crossed one of its faces (guards.mesh)
                R0, t0 = R, t
                if entry.motion is not None:
                    p0 = entry.motion.pose(float(self.prev_time))
                    R0, t0 = np.asarray(p0.R, float), np.asarray(p0.t, float)
                c = segments_cross(entry.wall, (x0 - t0) @ R0, (xs - t) @ R) >= 0
            elif g1 is None:
                continue
            elif isinstance(entry.wall, WallBox) and not entry.wall.inside:
                # a solid block: the path entered it (a sample of the segment lies inside)
                g0 = wall_gaps(entry.wall, (x0 - t) @ R)
                hit = g1 < 0
                for f in np.linspace(0.0, 1.0, 17)[1:-1]:
                    hit |= wall_gaps(entry.wall, ((x0 + f * (xs - x0)) - t) @ R) < 0
                c = hit & (g0 > 0)
            elif isinstance(entry.wall, WallCylinder) and not entry.wall.inside:
                c = g1 < 0
            else:
                # a plane, a confining box or tube: the centre went from the powder side to beyond the
                # surface (an overlap of more than the radius)
                c = (wall_gaps(entry.wall, (x0 - t) @ R) > 0) & (g1 < 0)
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
    def _walls_touching(self, b, n, pids):
        """The walls the particles ``pids`` touch in this check: (particle id, wall name, moving) for each
        particle whose largest wall overlap (``wo``, measured in the scan) is positive."""
        walls = self.sim.scene.walls
        if not walls or not n:
            return []
        ids = self.po[b][:n]
        out = []
        for pid in pids:
            slot = np.flatnonzero(ids == pid)
            if slot.size and self.wo[slot[0]] > 0 and self.wk[slot[0]] >= 0:
                w = walls[int(self.wk[slot[0]])]
                out.append((pid, w.name, w.motion is not None))
        return out

    def cause(self, guard, wall=None, pair_walls=()) -> str:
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
        if guard == "overlap" and wall is not None:
            return (f"the contact with wall {wall!r} is too soft for its load: the Young's modulus of the "
                    f"particle or wall material too low for the impact speed or the weight, or a wall "
                    f"pressing the particles harder than intended")
        if guard == "overlap" and pair_walls:
            # a pair overlapping where one of them touches a wall: the wall presses the pair together
            moving = [(p, w) for p, w, mv in pair_walls if mv]
            coh = (" (with cohesion, also: a stiffness too low for the cohesive pull-in)" if sim.reach > 0
                   else "")
            if moving:
                p, w = moving[0]
                return (f"particle {p} is squeezed between its neighbour and the moving wall {w!r}: a grain "
                        f"jammed between a moving wall and the packing, as where a recoater's gap is below "
                        f"the largest grain diameter (a rigid recoater squeezes such grains to overlaps of "
                        f"order R): widen the gap, cap the size distribution below it, or raise the Young's "
                        f"modulus{coh}")
            p, w, _ = pair_walls[0]
            return (f"the particles resting on wall {w!r} (particle {p} touches it) are too soft for their "
                    f"load: the Young's modulus too low for the weight or the impact speed{coh}")
        if guard == "overlap" and sim.reach > 0:
            return ("the stiffness is too low for the cohesion (cohesive pull-in overlaps spheres): "
                    "raise the Young's modulus / stiffness or lower the surface energy")
        if guard == "lost":
            return "particles tunnelled through a wall: a wall too thin for the speed, or dt too large for the wall stiffness"
        if guard == "energy":
            return "the integration gains energy: dt too large for the contact stiffness or damping"
        return ("dt near the stability limit for this contact model, or a very stiff contact: try a smaller "
                "dt_fraction")

    def _fire(self, guard, pid, quantity, value, limit, unit, wall=None, pair_walls=()):
        mode = self.s[guard]
        err = RunGuardError(guard, step=self.sim.step, time=self.sim.time, particle_id=pid, quantity=quantity,
                            value=value, limit=limit, unit=unit, cause=self.cause(guard, wall, pair_walls),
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
