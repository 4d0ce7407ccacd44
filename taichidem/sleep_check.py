"""The per-check work of :class:`taichidem.Sleep` as Taichi kernels over the engine's fields.

One check of ``Sleep`` classifies every particle (at rest, fast, disturbed by a fast neighbour, near a
moving wall or inside a recoater's window), spreads wake-ups along the frozen sleeper contacts and
updates the at-rest counters. Done in numpy, that costs tens of milliseconds per check for a few
thousand particles (copies of the fields and of the neighbour list, one numpy pass per wall pose); here
it is a handful of kernel launches over the fields that :meth:`Simulation.engine_fields` hands out, with
the counters and masks in numpy arrays the kernels write in place. The rules are those of the
``Sleep`` docstring; ``Sleep(reference=True)`` runs the numpy version of the same rules (used by the
tests to check that both agree exactly).

Units: SI (positions and distances [m], speeds [m/s]).
"""

import numpy as np
import taichi as ti

from .geometry.mesh import WallMesh
from .geometry.walls import WallBox, WallCylinder, WallPlane

__all__ = ["wall_shape", "SleepKernels"]

# wall shape codes of _wall_dist
_PLANE, _BOX_IN, _BOX_OUT, _CYL_IN, _CYL_OUT = 0, 1, 2, 3, 4


def wall_shape(wall):
    """``(code, params)`` of a wall for the distance kernel: params (12,) float64 in the body frame
    [m] (plane: origin, normal; box: lo, hi; cylinder: centre, axis, radius, half length). A mesh is
    its vertices' bounding box (as :func:`taichidem.sleep.wall_distance`). ``None`` for a wall type
    without a distance."""
    p = np.zeros(12)
    if isinstance(wall, WallPlane):
        p[0:3], p[3:6] = wall.origin, wall.normal
        return _PLANE, p
    if isinstance(wall, WallBox):
        p[0:3], p[3:6] = wall.lo, wall.hi
        return (_BOX_IN if wall.inside else _BOX_OUT), p
    if isinstance(wall, WallMesh):
        v = np.asarray(wall.vertices, float)
        p[0:3], p[3:6] = v.min(axis=0), v.max(axis=0)
        return _BOX_OUT, p
    if isinstance(wall, WallCylinder):
        p[0:3], p[3:6], p[6], p[7] = wall.center, wall.axis, wall.radius, 0.5 * wall.length
        return (_CYL_IN if wall.inside else _CYL_OUT), p
    return None


@ti.func
def _wall_dist(code, p, xb):
    """Unsigned distance [m] of the body-frame point ``xb`` to the wall surface (0 inside a solid
    wall), the formulas of ``sleep.wall_distance``."""
    d = ti.f64(0.0)
    if code == _PLANE:
        d = ti.abs((xb[0] - p[0]) * p[3] + (xb[1] - p[1]) * p[4] + (xb[2] - p[2]) * p[5])
    elif code == _BOX_IN:
        m = ti.min(ti.min(xb[0] - p[0], xb[1] - p[1]), xb[2] - p[2])
        m = ti.min(m, ti.min(ti.min(p[3] - xb[0], p[4] - xb[1]), p[5] - xb[2]))
        d = ti.max(m, 0.0)
    elif code == _BOX_OUT:
        s = ti.f64(0.0)
        for q in ti.static(range(3)):
            o = ti.max(ti.max(p[q] - xb[q], xb[q] - p[3 + q]), 0.0)
            if not (ti.abs(o) < 1e300):           # inf or nan (an infinite box side): no distance
                o = 0.0
            s += o * o
        d = ti.sqrt(s)
    else:
        u = xb - ti.Vector([p[0], p[1], p[2]], dt=ti.f64)
        ax = ti.Vector([p[3], p[4], p[5]], dt=ti.f64)
        s = u.dot(ax)
        rho = (u - s * ax).norm()
        if code == _CYL_IN:
            d = ti.max(p[6] - rho, 0.0)
        else:
            dr = ti.max(rho - p[6], 0.0)
            ds = ti.f64(0.0)
            if ti.abs(p[7]) < 1e300:
                ds = ti.max(ti.abs(s) - p[7], 0.0)
            d = ti.sqrt(dr * dr + ds * ds)
    return d


@ti.func
def _near_one(a, x: ti.template(), r: ti.template(), nw, wcode: ti.template(), wpar: ti.template(),
              wmode: ti.template(), wnum: ti.template(), woff: ti.template(), Rs: ti.template(), ts: ti.template(),
              far: ti.template()):
    """1 if particle ``a`` lies within its reach of one of the ``nw`` walls at one of its poses (rows
    woff[w] .. woff[w + 1] - 1 of Rs, ts). wmode 0, a parked recoater: distance - r < base (the window);
    1, a moving recoater: distance < (base + r) + half_step; 2, another moving wall: distance <
    ((r + base) + extra) + half_step (base the skin, extra the interaction reach): the expressions of
    the reference, term by term; wnum = (base, extra, half_step, translation only). For a wall that only
    translates, a pose is skipped where the distance at an earlier pose exceeds the reach by more than
    the translation between them (the distance is 1-Lipschitz in the point): it cannot hit; far[k] is
    the largest translation from pose k to a later pose of its wall."""
    xa = ti.cast(x[a], ti.f64)
    ra = ti.cast(r[a], ti.f64)
    hit = 0
    for w in range(nw):
        if hit == 0:
            code, mode = wcode[w], wmode[w]
            base, extra, hs, trans = wnum[w, 0], wnum[w, 1], wnum[w, 2], wnum[w, 3]
            pv = ti.Vector([wpar[w, q] for q in ti.static(range(12))], dt=ti.f64)
            reach = ti.f64(0.0)
            if mode == 1:
                reach = (base + ra) + hs
            elif mode == 2:
                reach = ((ra + base) + extra) + hs
            k = woff[w]
            while k < woff[w + 1]:
                u = ti.Vector([xa[0] - ts[k, 0], xa[1] - ts[k, 1], xa[2] - ts[k, 2]], dt=ti.f64)
                xb = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
                for c in ti.static(range(3)):             # R^T (x - t)
                    xb[c] = u[0] * Rs[k, 0, c] + u[1] * Rs[k, 1, c] + u[2] * Rs[k, 2, c]
                d = _wall_dist(code, pv, xb)
                if mode == 0:
                    if d - ra < base:
                        hit = 1
                elif d < reach:
                    hit = 1
                if hit != 0:
                    break
                k2 = k + 1
                if trans != 0.0 and mode != 0:
                    # a safety margin of 1e-9 of the slack and the reach against round-off
                    slack = (d - reach) - 1e-9 * (ti.abs(d) + ti.abs(reach))
                    if slack > far[k]:                  # no later pose is that far from this one
                        k2 = woff[w + 1]
                    while k2 < woff[w + 1]:
                        dt_ = ti.Vector([ts[k2, 0] - ts[k, 0], ts[k2, 1] - ts[k, 1], ts[k2, 2] - ts[k, 2]],
                                        dt=ti.f64)
                        if dt_.norm() >= slack:
                            break
                        k2 += 1
                k = k2
    return hit


@ti.kernel
def _k_classify(n: ti.i32, x: ti.template(), v: ti.template(), w: ti.template(), r: ti.template(),
                fixed: ti.template(), pid: ti.template(), nb_start: ti.template(), n_built: ti.template(),
                j: ti.template(), half: ti.i32, speed: ti.f64, wake_speed: ti.f64, nw: ti.i32,
                wcode: ti.types.ndarray(), wpar: ti.types.ndarray(), wmode: ti.types.ndarray(),
                wnum: ti.types.ndarray(), woff: ti.types.ndarray(), Rs: ti.types.ndarray(),
                ts: ti.types.ndarray(), far: ti.types.ndarray(), rest: ti.types.ndarray(), fast: ti.types.ndarray(),
                dist: ti.types.ndarray(), near: ti.types.ndarray(), wake: ti.types.ndarray(),
                level: ti.types.ndarray(), inv: ti.types.ndarray(), out: ti.types.ndarray()):
    """rest/fast per engine row (awake particles only); disturbed: the partners in fast rows (and, with
    a half list, the rows of fast partners); near: the wall tests (_near_one); wake = asleep &
    (disturbed | near), level 0 for them (-1 else); inv[id] = engine row; out[0] += how many wake.
    The top-level loops run one after the other."""
    for a in range(n):
        sp = ti.cast(v[a], ti.f64).norm()
        rim = ti.cast(w[a], ti.f64).norm() * ti.cast(r[a], ti.f64)
        aw = fixed[a] == 0
        rest[a] = ti.cast(aw and sp < speed and rim < speed, ti.i8)
        fast[a] = ti.cast(aw and (sp > wake_speed or rim > wake_speed), ti.i8)
        dist[a] = ti.i8(0)
        near[a] = ti.cast(_near_one(a, x, r, nw, wcode, wpar, wmode, wnum, woff, Rs, ts, far), ti.i8)
    nb = ti.min(n_built[None], n)
    for a in range(nb):
        fa = fast[a]
        for k in range(nb_start[a], nb_start[a + 1]):
            b = j[k]
            if fa != 0:
                dist[b] = ti.i8(1)
            if half != 0 and fast[b] != 0:
                dist[a] = ti.i8(1)
    for a in range(n):
        wk = fixed[a] == 2 and (dist[a] != 0 or near[a] != 0)
        wake[a] = ti.cast(wk, ti.i8)
        level[a] = 0 if wk else -1
        inv[pid[a]] = a
        if wk:
            ti.atomic_add(out[0], 1)


@ti.kernel
def _k_near(n: ti.i32, x: ti.template(), r: ti.template(), nw: ti.i32, wcode: ti.types.ndarray(),
            wpar: ti.types.ndarray(), wmode: ti.types.ndarray(), wnum: ti.types.ndarray(),
            woff: ti.types.ndarray(), Rs: ti.types.ndarray(), ts: ti.types.ndarray(), far: ti.types.ndarray(),
            near: ti.types.ndarray()):
    """The wall tests alone (near[a] = _near_one), for tests."""
    for a in range(n):
        near[a] = ti.cast(_near_one(a, x, r, nw, wcode, wpar, wmode, wnum, woff, Rs, ts, far), ti.i8)


def wall_table(tasks):
    """The wall tests of one check as the kernels' arrays: ``tasks`` a list of (code, params, Rs, ts,
    mode, base, extra, half_step); returns (nw, wcode, wpar, wmode, wnum, woff, Rs, ts, far)."""
    nw = len(tasks)
    m = max(nw, 1)
    wcode, wmode = np.zeros(m, np.int32), np.zeros(m, np.int32)
    wpar, wnum = np.zeros((m, 12)), np.zeros((m, 4))
    woff = np.zeros(m + 1, np.int32)
    Rl, tl = [np.eye(3)[None]], [np.zeros((1, 3))]
    for k, (code, par, Rs, ts, mode, base, extra, hs) in enumerate(tasks):
        wcode[k], wmode[k], wpar[k] = code, mode, par
        trans = 1.0 if np.array_equal(Rs, np.broadcast_to(Rs[:1], Rs.shape)) else 0.0
        wnum[k] = (base, extra, hs, trans)
        woff[k + 1] = woff[k] + len(ts)
        Rl.append(Rs)
        tl.append(ts)
    Rs_all = np.ascontiguousarray(np.concatenate(Rl[1:] or Rl), float)
    ts_all = np.ascontiguousarray(np.concatenate(tl[1:] or tl), float)
    far = np.zeros(len(ts_all))
    for k in range(nw):
        t = ts_all[woff[k]:woff[k + 1]]
        dd = np.linalg.norm(t[None, :, :] - t[:, None, :], axis=2)         # (P, P) pose-to-pose
        far[woff[k]:woff[k + 1]] = np.triu(dd, 1).max(axis=1)
    return nw, wcode, wpar, wmode, wnum, woff, Rs_all, ts_all, far


@ti.kernel
def _k_hop(m: ti.i32, pi: ti.types.ndarray(), pj: ti.types.ndarray(), inv: ti.types.ndarray(),
           fixed: ti.template(), h: ti.i32, level: ti.types.ndarray(), out: ti.types.ndarray()):
    """One hop along the frozen contacts (ids pi, pj): a sleeper next to one reached at hop h - 1 and
    not reached before gets level h; out[0] += how many were reached."""
    for f in range(m):
        ia, ib = inv[pi[f]], inv[pj[f]]
        if ia >= 0 and ib >= 0:
            if level[ia] == h - 1 and level[ib] == -1 and fixed[ib] == 2:
                if ti.atomic_max(level[ib], h) == -1:
                    ti.atomic_add(out[0], 1)
            if level[ib] == h - 1 and level[ia] == -1 and fixed[ia] == 2:
                if ti.atomic_max(level[ia], h) == -1:
                    ti.atomic_add(out[0], 1)


@ti.kernel
def _k_count(n: ti.i32, fixed: ti.template(), pid: ti.template(), rest: ti.types.ndarray(),
             dist: ti.types.ndarray(), near: ti.types.ndarray(), level: ti.types.ndarray(),
             wake: ti.types.ndarray(), go: ti.types.ndarray(), count: ti.types.ndarray(), checks: ti.i32,
             out: ti.types.ndarray()):
    """The at-rest counters by id and the sleep (go) and wake masks; out = (awake, asleep, go, wake)."""
    for a in range(n):
        p = pid[a]
        fx = fixed[a]
        g = 0
        wk = 0
        if fx == 0:
            c = count[p] + 1 if rest[a] != 0 else 0
            if dist[a] != 0 or near[a] != 0:
                c = 0
            count[p] = c
            if rest[a] != 0 and dist[a] == 0 and near[a] == 0 and c >= checks:
                g = 1
            ti.atomic_add(out[0], 1)
        elif fx == 2:
            if level[a] >= 0:
                wk = 1
                count[p] = 0
            ti.atomic_add(out[1], 1)
        go[a] = ti.i8(g)
        wake[a] = ti.i8(wk)
        if g != 0:
            ti.atomic_add(out[2], 1)
        if wk != 0:
            ti.atomic_add(out[3], 1)


class SleepKernels:
    """Scratch buffers and the kernel sequence of one check (held by a ``Sleep`` operation)."""

    def __init__(self):
        self._cap = 0
        self._cap_id = 0
        self.inv = np.zeros(0, np.int32)

    def _buffers(self, n, n_ids):
        if n > self._cap:
            cap = max(n, int(1.25 * self._cap) + 16)
            self.rest, self.fast, self.dist, self.near, self.wake, self.go = (np.zeros(cap, np.int8)
                                                                               for _ in range(6))
            self.level = np.zeros(cap, np.int32)
            self._cap = cap
        if n_ids > self._cap_id:
            self._cap_id = max(n_ids, int(1.25 * self._cap_id) + 16)
            self.inv = np.full(self._cap_id, -1, np.int32)
        self.inv[:n_ids] = -1

    def check(self, op, sim, n, count, wall_tasks, frozen_pi, frozen_pj):
        """Classify the ``n`` engine rows and update ``count`` (by id, in place). ``wall_tasks``: list of
        (code, params, Rs, ts, mode, base, extra, half_step). Returns (go, wake) bool masks in engine
        order and (awake, asleep, go, wake) counts."""
        f = sim.engine_fields()
        self._buffers(n, len(count))
        out = np.zeros(4, np.int64)
        _k_classify(n, f["position"], f["velocity"], f["angular_velocity"], f["radius"], f["flag"], f["id"],
                    f["nb_start"], f["n_built"], f["partner"], int(sim.half_list), op.speed, op.wake_speed,
                    *wall_table(wall_tasks), self.rest, self.fast, self.dist, self.near, self.wake, self.level,
                    self.inv, out)
        if op.wake_hops > 1 and out[0] and len(frozen_pi):
            pi = np.ascontiguousarray(frozen_pi, np.int64)
            pj = np.ascontiguousarray(frozen_pj, np.int64)
            # ids of removed particles map to -1 (inv covers every id used so far)
            for h in range(1, op.wake_hops):
                out[0] = 0
                _k_hop(len(pi), pi, pj, self.inv, f["flag"], h, self.level, out)
                if not out[0]:
                    break
        out[:] = 0
        _k_count(n, f["flag"], f["id"], self.rest, self.dist, self.near, self.level, self.wake, self.go, count, op.checks, out)
        return self.go[:n] != 0, self.wake[:n] != 0, tuple(int(c) for c in out)

