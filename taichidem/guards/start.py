"""Start-state checks before the first step (numpy, no kernel): overlaps, coincident centres,
particles in or behind walls, and the opt-in relaxation (``taichidem.guards``)."""
import math
import warnings

import numpy as np

from ..geometry.walls import WallBox, WallCylinder, WallPlane
from .mesh import is_closed, mesh_gaps
from .settings import RunGuardWarning, StartStateError, log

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


def _mesh_signed_gaps(wall, xb, r, *, outward=False):
    """The signed gap [m] of points ``xb`` (body frame) from a mesh wall (negative: inside a closed
    mesh, behind an open one; ``guards.mesh``), ``None`` for other walls. Open meshes are searched for
    particles behind them within a quarter of the mesh's size, closed ones within the largest radius.
    With ``outward``, also the closest points on the mesh [m] and the unit directions from them to
    the free side (away from the mesh for a point in front, through it for a point behind or inside):
    ``(gap, q, u)``."""
    if getattr(wall, "kind", "") != "mesh" or not len(xb):
        return None
    pad = float(r.max())
    if not is_closed(wall):
        pad = max(pad, 0.25 * float(np.linalg.norm(np.ptp(wall.vertices, axis=0))))
    if not outward:
        dist, back = mesh_gaps(wall, xb, pad)
        return np.where(back, -dist, dist)
    dist, back, q, nf = mesh_gaps(wall, xb, pad, closest=True)
    d = xb - q
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / dist[:, None]
    u = np.where(back[:, None], -u, u)
    # a centre on the surface itself: the face normal (an iteration later corrects a wrong side)
    on = np.isfinite(dist) & (dist <= 1e-12 * r)
    u[on] = nf[on]
    return np.where(back, -dist, dist), q, u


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
            g = _mesh_signed_gaps(entry.wall, (x - t) @ R, r)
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
    the smaller radius, nor a wall overlap (analytic or mesh) that fraction of the particle's radius.

    Geometric relaxation (Jacobi iterations, at most ``relax_iterations``): each pair above the target
    moves apart along its centre line by half its overlap, shared in proportion to the other
    particle's mass (fixed particles do not move); coincident centres get a fixed pseudo-random
    direction (seed 0); a particle in or behind an analytic wall moves along the wall normal to touch
    it, one in, behind or overlapping a mesh wall along the line from the closest point on the mesh to
    the free side (for a closed mesh: out of the solid; for an open one: to the side most particles
    are on; ``guards.mesh``) until it touches. Moved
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
                # a mesh: out along the line from the closest point on the mesh to the free side
                mg = _mesh_signed_gaps(entry.wall, xb, r, outward=True)
                if mg is None:
                    continue
                g, q, u = mg
                badw = ((r - g) > lim * r) & ~fixed
                if badw.any():
                    any_move = True
                    tgt = q[badw] + (r[badw] * (1 - target))[:, None] * u[badw]
                    dx[badw] += (tgt - xb[badw]) @ R.T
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
