"""Snapshots of a running :class:`~taichidem.Simulation` (:class:`Snapshots`, mixed into it): the state
in particle-id order and, on request, its contacts (the neighbour list's entries evaluated for
output, and the pairs that operations report, e.g. two sleeping particles).
"""
from __future__ import annotations

import numpy as np

__all__ = ["Snapshots"]


class Snapshots:
    """Mixin of :class:`~taichidem.Simulation`: :meth:`snapshot` and the contact report behind it."""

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
