"""Particles into the engine of a :class:`~taichidem.Simulation` (:class:`ParticleUpload`, mixed into
it): the scene's particles at construction, and spheres inserted during a run (dosing).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ParticleUpload"]


class ParticleUpload:
    """Mixin of :class:`~taichidem.Simulation`: the upload of the scene's particles and :meth:`insert_particles`."""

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
