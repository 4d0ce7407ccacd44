"""Wall poses of a running :class:`~taichidem.Simulation` (:class:`WallPoses`, mixed into it): the
prescribed motions evaluated for a block of steps and uploaded to the engine, the pose of a wall
at a step of the block, the bound on the motion of the mesh walls since their candidate lists were
built (which decides a rebuild), and the public reading of a wall's pose and reactions.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["WallPoses"]


def _rotation_change_norm(R, R0) -> float:
    """Upper bound on the spectral norm |R - R0|_2 [-] of the change between two rotation matrices:
    sqrt(3 - tr(R R0^T)) (= 2 sin(θ/2), θ the angle of R R0^T) plus 1e-14 under the root against the
    round-off of the trace; the exact norm (an SVD) if either matrix is not orthonormal."""
    if abs(float(np.vdot(R, R)) - 3.0) < 1e-9 and abs(float(np.vdot(R0, R0)) - 3.0) < 1e-9:
        return math.sqrt(max(3.0 - float(np.vdot(R, R0)), 0.0) + 1e-14)
    return float(np.linalg.norm(np.asarray(R) - np.asarray(R0), 2))


class WallPoses:
    """Mixin of :class:`~taichidem.Simulation`: the poses of its walls for each block of steps, the mesh
    motion bound, and :meth:`wall_pose` / :meth:`wall_reactions`."""

    def _set_poses(self, times: np.ndarray):
        e = self.engine
        nwf = max(1, e.nw)
        K = e.pose_block + 1
        R = np.tile(np.eye(3), (K, nwf, 1, 1))
        t = np.zeros((K, nwf, 3))
        v = np.zeros((K, nwf, 3))
        w = np.zeros((K, nwf, 3))
        for wi, entry in enumerate(self.scene.walls):
            if entry.motion is None:
                continue
            if self._static_walls[wi]:
                raise ValueError(f"Simulation: wall {entry.name!r} was added without a motion, and its forces "
                                 f"are compiled for a wall at rest; give it its motion with "
                                 f"Simulation.set_wall_motion (or motion=... in Scene.add_wall)")
            if hasattr(entry.motion, "poses"):          # vectorised (every taichidem Motion)
                nt = len(times)
                R[:nt, wi], t[:nt, wi], v[:nt, wi], w[:nt, wi] = entry.motion.poses(np.asarray(times, float))
            else:                                        # a duck-typed motion with pose(t) only
                for k, tt in enumerate(times):
                    p = entry.motion.pose(float(tt))
                    R[k, wi], t[k, wi], v[k, wi], w[k, wi] = p.R, p.t, p.v, p.omega
        nr = self._np_real()
        e.wR.from_numpy(R.astype(nr))
        e.wt.from_numpy(t.astype(nr))
        e.wv.from_numpy(v.astype(nr))
        e.ww.from_numpy(w.astype(nr))
        self._pose_now = (R[len(times) - 1], t[len(times) - 1], v[len(times) - 1], w[len(times) - 1])
        self._pose_block = (R, t)
        self._pose_index = 0

    def _pose_at(self, wi):
        R, t = self._pose_block
        return R[self._pose_index, wi], t[self._pose_index, wi]

    def _mesh_motion(self) -> float:
        """Upper bound [m] on the displacement of any mesh-wall point since its candidate lists were
        built, at the current pose index (see :meth:`_mesh_motion_steps`)."""
        return float(self._mesh_motion_steps()[self._pose_index])

    def _mesh_motion_steps(self) -> np.ndarray:
        """The bound of :meth:`_mesh_motion` [m] at every pose index of the current block (shape
        ``(pose_block + 1,)``; zeros without meshes). The per-step path and the serial multi-step kernel both read
        it, so their rebuild decisions are the same to the bit.

        A body point p moves by (R - R0) p + (t - t0) = (R - R0)(p - c) + [(R - R0) c + t - t0]; with c the
        centre and ρ the radius of a sphere around the vertices (body frame) the bound is
        |(R - R0) c + t - t0| + |R - R0|_2 ρ. It is exact for a translation and, unlike a bound about
        the body origin, stays tight for a mesh given in world coordinates that rotates about its own
        centre (a roller far from the origin). For rotations, |R - R0|_2 = |R R0^T - I|_2 = 2 sin(θ/2) =
        sqrt(3 - tr(R R0^T)) with θ the angle of R R0^T (no SVD); the 1e-14 keeps it an upper bound under
        the round-off of the trace; a non-orthonormal matrix gets the exact norm (an SVD)."""
        Rb, tb = self._pose_block
        d = np.zeros(Rb.shape[0])
        for wi, msh in self._meshes:
            R, t = Rb[:, wi], tb[:, wi]
            R0, t0 = self._mesh_ref[wi]
            c, rho = self._mesh_sphere(wi, msh)
            dR = R - R0
            a = np.einsum("kij,j->ki", dR, c) + (t - t0)
            lin = np.sqrt(np.einsum("ki,ki->k", a, a))
            orth = (np.abs(np.einsum("kij,kij->k", R, R) - 3.0) < 1e-9) & (abs(float(np.vdot(R0, R0)) - 3.0) < 1e-9)
            rot = np.sqrt(np.maximum(3.0 - np.einsum("kij,ij->k", R, R0), 0.0) + 1e-14)
            for k in np.nonzero(~orth)[0]:
                rot[k] = float(np.linalg.norm(dR[k], 2))
            d = np.maximum(d, lin + rot * rho)
        return d

    def _mesh_sphere(self, wi, msh):
        """Centre [m] (body frame) and radius [m] of a sphere holding every vertex of mesh ``wi``."""
        cache = self.__dict__.setdefault("_mesh_spheres", {})
        if wi not in cache:
            v = np.asarray(msh.vertices, dtype=np.float64)
            c = 0.5 * (v.min(axis=0) + v.max(axis=0))
            cache[wi] = (c, float(np.linalg.norm(v - c, axis=1).max()))
        return cache[wi]

    def wall_pose(self, name_or_index):
        """Current pose of a wall: dict with R (3,3), t [m], v [m/s], omega [rad/s]."""
        wi = self._wall_index(name_or_index)
        R, t, v, w = self._pose_now
        return {"R": R[wi].copy(), "t": t[wi].copy(), "v": v[wi].copy(), "omega": w[wi].copy()}

    def _wall_index(self, key):
        if isinstance(key, int):
            return key
        for k, w in enumerate(self.scene.walls):
            if w.name == key:
                return k
        raise KeyError(f"no wall named {key!r}; walls: {[w.name for w in self.scene.walls]}")

    def wall_reactions(self) -> dict:
        """Force [N] and torque [N m] (about the wall's pose origin) exerted by the particles on each
        wall during the last step: ``{name: (force (3,), torque (3,))}``."""
        if not self.scene.walls:
            return {}
        F = self.engine.wforce.to_numpy()
        T = self.engine.wtorque.to_numpy()
        return {w.name: (F[k].astype(float), T[k].astype(float)) for k, w in enumerate(self.scene.walls)}
