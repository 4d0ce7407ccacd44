"""Wall contact: particle-wall contacts of the analytic walls and the mesh walls, and wall reactions.

Owns the walls' compiled layout (which walls are at rest, ``wstatic``; the history slot of each analytic
feature), the per-particle wall histories ``whist``, the poses of a block of steps (``wR``, ``wt``,
``wv``, ``ww``, one row per pose index of the block), the walls' material indices ``wall_mat`` and the
reactions ``wforce`` [N] / ``wtorque`` [N m] summed over the particles of the last step. One contact law
(:meth:`WallContact._wall_law`) serves the analytic features and the mesh triangles alike
(``WallMesh.forces`` calls :meth:`WallContact._wall_contact`).
"""
import numpy as np
import taichi as ti

__all__ = ["WallContact"]


class WallContact:
    """Mixin of :class:`~taichidem.engine.Engine`: wall fields, wall contacts, wall reactions."""

    def _init_wall_layout(self, walls, static_walls):
        self.walls = walls                      # list of (wall object, material index)
        self.wall_objs = [w for w, _ in walls]
        # walls without a motion: their pose is the identity at every step, so the forces skip the
        # transform (same arithmetic: R = I and t = v = omega = 0 exactly); Simulation checks that they
        # stay still
        sw = tuple(bool(b) for b in static_walls)
        self.wstatic = sw + (False,) * (len(walls) - len(sw))

    def _init_wall_fields(self):
        N, real = self.N, self.real
        walls = self.walls
        # walls: analytic features get fixed history slots
        self.nw = len(walls)
        slot = 0
        self.wslot = []
        for wobj, _ in walls:
            self.wslot.append(slot)
            slot += wobj.n_features
        self.n_afeat = slot                 # features of the analytic walls (their history slots)
        self.n_wslots = max(1, slot)
        self.whist = ti.Vector.field(self.H, real, (N, self.n_wslots))
        self.whist_tmp = ti.Vector.field(self.H, real, (N, self.n_wslots))
        nwf = max(1, self.nw)
        self.wR = ti.Matrix.field(3, 3, real, (self.pose_block + 1, nwf))
        self.wt = ti.Vector.field(3, real, (self.pose_block + 1, nwf))
        self.wv = ti.Vector.field(3, real, (self.pose_block + 1, nwf))
        self.ww = ti.Vector.field(3, real, (self.pose_block + 1, nwf))
        self._spacer()
        self.wforce = ti.Vector.field(3, real, nwf)
        self._spacer()
        self.wtorque = ti.Vector.field(3, real, nwf)
        self._spacer()
        # the material index of each wall, read by the wall contact law from the wall's (runtime) index:
        # the one place where a wall contact's pair row is decided, for analytic and mesh walls alike
        # (filled by upload_walls once every field is declared: a from_numpy here would finalise the field
        # tree in the middle of the engine's fields and split them over two trees; a process that builds
        # many simulations then runs out of Taichi's field trees and crashes)
        self.wall_mat = ti.field(ti.i32, nwf)
        self._wall_mat_np = np.array([int(mi) for _, mi in walls] or [0], dtype=np.int32)

    def upload_walls(self):
        """Write the walls' material indices (``wall_mat``); called once, after the fields exist."""
        self.wall_mat.from_numpy(self._wall_mat_np)

    @ti.func
    def _wall_contact(self, a, pose_index, wi: ti.template(), xa, va, ra, wa, Ia, n, dist, h):
        """One particle-wall contact, shared by the analytic walls and the mesh walls: ``n`` the unit
        normal [-] from the wall to the particle centre, ``dist`` [m] the centre's distance to the contact
        point, ``h`` the contact's history. Adds the reaction to wall ``wi`` and returns the force [N] and
        torque [N m] on the particle and the new history."""
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        tw, vwl, ww = zero, zero, zero
        moving = 0
        if ti.static(not self.wstatic[wi]):
            tw = self.wt[pose_index, wi]
            ww = self.ww[pose_index, wi]
            vwl = self.wv[pose_index, wi]
            moving = 1
        return self._wall_law(a, wi, moving, xa, va, ra, wa, Ia, n, dist, h, tw, vwl, ww)

    @ti.func
    def _wall_law(self, a, wi, moving, xa, va, ra, wa, Ia, n, dist, h, tw, vwl, ww):
        """The contact law of :meth:`_wall_contact` for wall ``wi`` (a runtime index; its material, and so
        the contact's pair row, is read here from ``wall_mat``); ``moving``: 1 if the wall has a motion,
        with origin ``tw`` [m], velocity ``vwl`` [m/s] and angular velocity ``ww`` [rad/s] (zero vectors
        otherwise)."""
        p = xa - dist * n
        vw = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        if moving != 0:
            vw = vwl + ww.cross(p - tw)
        vrel = va - ra * wa.cross(n) - vw
        c = self._contact(ra - dist, n, ra, self.m[a], ra, vrel, wa, wa - ww, Ia,
                          self.mat[a], self.wall_mat[wi], 1)
        c, h = self.model.evaluate(c, h)
        Fc = c.fn * n + c.ft
        self.wforce[wi] -= Fc
        self.wtorque[wi] -= (p - tw).cross(Fc) + c.torque
        return Fc, (-ra * n).cross(c.ft) + c.torque, h

    @ti.func
    def _wall_forces(self, a, pose_index):
        """Force [N] and torque [N m] on particle ``a`` from every wall at pose ``pose_index`` of the
        block (analytic features, then meshes); wall histories updated, reactions added."""
        xa, va, ra, wa, Ia = self._own_state(a)
        F = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        T = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        zero = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
        # the analytic walls' features in one runtime loop (feature kg has history slot kg): each
        # feature's geometry is selected by a compiled branch, and the contact law after it is compiled
        # once, not once per feature
        for kg in range(ti.static(self.n_afeat)):
            gap = ti.cast(0.0, self.real)
            nw, tw, vwl, ww = zero, zero, zero, zero
            wsel, moving = 0, 0
            for wi, wobj in ti.static(enumerate(self.wall_objs)):
                for kf in ti.static(range(wobj.n_features)):
                    if kg == ti.static(self.wslot[wi] + kf):
                        xb = xa
                        if ti.static(not self.wstatic[wi]):
                            xb = self.wR[pose_index, wi].transpose() @ (xa - self.wt[pose_index, wi])
                        gk, nb = wobj.feature(kf, xb)
                        gap = gk
                        nw = nb
                        if ti.static(not self.wstatic[wi]):
                            nw = self.wR[pose_index, wi] @ nb
                            tw = self.wt[pose_index, wi]
                            ww = self.ww[pose_index, wi]
                            vwl = self.wv[pose_index, wi]
                            moving = 1
                        wsel = wi
            delta = ra - gap
            if delta > -self.reach and gap > -ra:
                Fc, Tc, h = self._wall_law(a, wsel, moving, xa, va, ra, wa, Ia, nw, gap, self.whist[a, kg],
                                           tw, vwl, ww)
                self.whist[a, kg] = h
                F += Fc
                T += Tc
            else:
                if ti.static(self.has_history):
                    # clear only a history that is set: most particles are far from most walls, and
                    # a load costs less than a store to every particle's slot each step
                    h = self.whist[a, kg]
                    nz = 0
                    for i in ti.static(range(self.H)):
                        nz |= h[i] != 0
                    if nz:
                        self.whist[a, kg] = ti.Vector([0.0] * self.H, dt=self.real)
        for wi, wobj in ti.static(enumerate(self.wall_objs)):
            if ti.static(getattr(wobj, "kind", "") == "mesh"):
                Fm, Tm = wobj.forces(self, a, pose_index, wi)
                F += Fm
                T += Tm
        return F, T

    @ti.func
    def _zero_reactions(self):
        ti.loop_config(serialize=True)      # a handful of walls: a parallel loop costs more
        for wi in range(self.wforce.shape[0]):
            self.wforce[wi] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
            self.wtorque[wi] = ti.Vector([0.0, 0.0, 0.0], dt=self.real)
