"""The energy budget of a closed scene after a restore (``taichidem.guards``, the ``energy`` guard).

At the start of a run the budget is the kinetic plus gravitational energy of the scene's arrays (a start
state with contacts is not budgeted at all: ``RunGuards.closed``). A restored state usually holds
contacts (a settled bed, a sphere in the middle of a bounce), whose elastic energy turns into kinetic
energy later. The reference after a restore is therefore the restored kinetic plus gravitational energy
plus an upper estimate of the elastic energy stored in its overlaps:

* normal: Hertz, U = 8/15 E* sqrt(R*) delta^(5/2) per contact (the work of F = 4/3 E* sqrt(R*)
  delta^(3/2) from 0 to delta; Johnson, Contact Mechanics, 1985, eq. 4.23); a linear spring (normal terms
  whose ``contact_time_law`` is ``"linear"``), U = k delta^2 / 2;
* tangential: a Mindlin spring k_t = 8 G* a loaded to the Coulomb limit mu F_n holds at most
  (mu F_n)^2 / (2 k_t) = 0.21 mu^2 (E*/G*) U_n, about 1.0 mu^2 U_n at nu = 0.3; counted as 2 mu^2 U_n.

Particle-particle overlaps come from the restored positions (the numpy cell list of the start checks),
particle-wall overlaps from the analytic walls' gaps. Where the elastic energy cannot be estimated (a
rigid pair without an effective modulus, a normal term of another law) the energy guard is switched
off for the resumed run and the reason is logged.
"""
import math

import numpy as np

from .start import _pairs_within, wall_gaps


def mechanical_energy(x, v, w, r, m, g):
    """Kinetic (translation and rotation, solid spheres I = 2/5 m r^2) plus gravitational energy -m g.x
    [J] of the particles; ``m`` [kg] zero for fixed ones; ``w`` (N,3) [rad/s] or ``None``."""
    ke = 0.5 * float(np.sum(m * np.sum(v * v, 1)))
    if w is not None:
        ke += 0.5 * float(np.sum(0.4 * m * r ** 2 * np.sum(w * w, 1)))
    return ke, float(-np.sum(m * (x @ g)))


def elastic_energy(sim, x, r, mat, fixed):
    """Upper estimate [J] of the elastic energy in the overlaps of particles ``x``, ``r``, material
    indices ``mat`` (module docstring); raises ``ValueError`` naming what is missing."""
    sc = sim.scene
    law = getattr(sim.model.normal, "contact_time_law", "hertz")
    if law not in ("hertz", "linear"):
        raise ValueError(f"normal term {type(sim.model.normal).__name__} has contact-time law {law!r}")
    pairs = sim._pairs

    def u(ma, mb, delta, rstar):
        out = np.zeros(len(delta))
        for a, b in set(zip(ma.tolist(), mb.tolist())):
            sel = (ma == a) & (mb == b)
            p = pairs[a][b]
            if law == "linear":
                un = 0.5 * float(p["stiffness"]) * delta[sel] ** 2
            else:
                un = 8.0 / 15.0 * float(p["effective_modulus"]) * np.sqrt(rstar[sel]) * delta[sel] ** 2.5
            mu = float(p["friction"]) if math.isfinite(float(p["friction"])) else 0.0
            out[sel] = un * (1.0 + 2.0 * mu * mu)
        return float(out.sum())

    total = 0.0
    i, j, dist = _pairs_within(x, r, sc.lo, sc.hi, sc.periodic)
    d = r[i] + r[j] - dist
    keep = (d > 0) & ~(fixed[i] & fixed[j])
    if keep.any():
        i, j, d = i[keep], j[keep], d[keep]
        total += u(mat[i], mat[j], d, r[i] * r[j] / (r[i] + r[j]))
    for entry in sc.walls:
        if entry.motion is None:
            R, t = np.eye(3), np.zeros(3)
        else:
            p = entry.motion.pose(float(sim.time))
            R, t = np.asarray(p.R, float), np.asarray(p.t, float)
        gp = wall_gaps(entry.wall, (x - t) @ R)
        if gp is None:
            raise ValueError(f"wall {entry.name!r} is a mesh (its overlaps are not measured here)")
        d = r - gp
        k = (d > 0) & ~fixed
        if k.any():
            wm = np.full(int(k.sum()), sc.materials.index(entry.material))
            total += u(mat[k], wm, d[k], r[k])
    return total


def restored_reference(sim, g):
    """The energy budget after a restore: ``(e0, e_ref, elastic)`` [J], or ``(None, None, reason)``
    when it cannot be trusted. ``e0``: restored kinetic + gravitational energy plus the elastic
    estimate; ``e_ref``: the tolerance's scale, the restored kinetic energy plus the potential energy
    above the domain's lowest corner along gravity plus the elastic estimate."""
    e = sim.engine
    n = sim.n_particles
    x = e.x.to_numpy()[:n].astype(float)
    v = e.v.to_numpy()[:n].astype(float)
    w = e.w.to_numpy()[:n].astype(float) if getattr(e, "rotation", False) else None
    r = e.r.to_numpy()[:n].astype(float)
    fixed = e.fixed.to_numpy()[:n] == 1
    m = e.m.to_numpy()[:n].astype(float) * ~fixed
    mat = e.mat.to_numpy()[:n].astype(np.int64)
    try:
        el = elastic_energy(sim, x, r, mat, fixed)
    except (ValueError, KeyError, TypeError) as exc:
        return None, None, f"the elastic energy of the restored contacts cannot be estimated ({exc})"
    ke, pe = mechanical_energy(x, v, w, r, m, g)
    sc = sim.scene
    corners = np.array([[(sc.hi if q & 1 else sc.lo)[0], (sc.hi if q & 2 else sc.lo)[1],
                         (sc.hi if q & 4 else sc.lo)[2]] for q in range(8)])
    base = float(np.min(-(corners @ g)))
    e0 = ke + pe + el
    return e0, max(e0 - float(np.sum(m)) * base, 1e-300), el
