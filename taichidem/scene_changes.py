"""Walls taken out, put in, set moving and their contact history cleared during a run.

The methods of :class:`SceneChanges` (mixed into :class:`~taichidem.Simulation`) change the scene
between :meth:`Simulation.run` calls (or from an operation): :meth:`~SceneChanges.remove_wall`,
:meth:`~SceneChanges.add_wall`, :meth:`~SceneChanges.set_wall_motion` and
:meth:`~SceneChanges.clear_wall_history`. The ``Scene``'s wall list changes with them.

An engine is compiled for one wall layout (which walls exist, which of them are at rest), so taking a
wall out, putting one in or giving a wall at rest a motion builds a new engine for the new layout and
moves the whole state into it: particles, the neighbour list and every contact history (the history
of each remaining wall follows it to its new slot; a new wall starts without history), the mesh
candidate lists, and the path chooser starts afresh. That compiles the kernels again (seconds; Taichi
never frees the old engine's fields, see the compile-time limitation in ``ARCHITECTURE.md``). Changing
the motion of a wall that already moves, and clearing a history, recompile nothing.

The change takes effect at the current time ``t``: the forces of time ``t``, which open the next step,
are evaluated again for the particles the change touches (a sphere resting on a plate that is taken
out falls freely from ``t`` on: ``z = z(t) - g (t' - t)^2 / 2``); the forces of every other particle
are kept to the bit, so a change far from all particles leaves the trajectory unchanged.

Checkpoints (``state_dict``) record the wall layout: loading one into a simulation that still has a
wall the checkpoint's run had taken out takes it out; a wall the run put in, or gave a motion, must be
put in (:meth:`~SceneChanges.add_wall`, same name) or given its motion before loading, since a
checkpoint holds arrays, not wall objects. Each change is logged in :attr:`~SceneChanges.wall_changes`.
"""
from __future__ import annotations

import math

import numpy as np

from . import runtime
from .engine import Engine, PathChooser

__all__ = ["SceneChanges"]


class SceneChanges:
    """Mixin of :class:`~taichidem.Simulation`: walls removed, added, set moving and their history
    cleared during a run (see the module docstring)."""

    # ------------------------------------------------------------------ public
    @property
    def wall_changes(self) -> list:
        """The wall changes made during the run, oldest first: dicts with ``step``, ``time`` [s],
        ``change`` (``"removed"``, ``"added"``, ``"motion"``, ``"history_cleared"``) and ``wall`` (its name)."""
        return self.__dict__.setdefault("_wall_changes", [])

    def wall_names(self) -> list:
        """Names of the walls present now, in the engine's order."""
        return [w.name for w in self.scene.walls]

    def remove_wall(self, name: str):
        """Take wall ``name`` out of the scene from the current time on (its particles' contacts with
        it end at once, with their history). Returns its ``WallEntry`` (geometry, material, motion,
        name), which :meth:`add_wall` can put back. Recompiles the engine."""
        k = self._wall_key(name, "remove_wall")
        entries = list(self.scene.walls)
        entry = entries.pop(k)
        self._relayout(entries)
        self._log_wall_change("removed", entry.name)
        return entry

    def add_wall(self, wall, *, material, motion=None, name: str | None = None):
        """Put a wall into the running scene (same arguments as ``Scene.add_wall``: a
        ``geometry`` wall, its ``material``, which must be one of the simulation's materials, an
        optional ``motion`` evaluated at the simulation time [s], a unique ``name``). Its contacts
        start without history. Returns the ``WallEntry``. Recompiles the engine. An open run file
        (``io.WriterHDF5``) records the wall from its next frame on (NaN poses before); a name the
        file holds already (a wall taken out earlier) must come back with the same geometry."""
        self._check_alive()
        sc = self.scene
        names = [m.name for m in sc.materials]
        if getattr(material, "name", None) not in names:
            raise ValueError(f"Simulation.add_wall: material={getattr(material, 'name', material)!r} is not a "
                             f"material of this simulation (materials: {names}); add it to the scene "
                             f"(Scene.add_material) before building the Simulation")
        # Scene.add_wall checks the wall, the motion, the name and a mesh's extent; the entry goes into the
        # engine below (the scene's list is restored if the engine cannot be built)
        before = list(sc.walls)
        entry = sc.add_wall(wall, material=sc.materials[names.index(material.name)], motion=motion, name=name)
        entries = list(sc.walls)
        sc.walls[:] = before
        if getattr(wall, "kind", "") == "mesh" and not self._meshes_fit(wall):
            raise ValueError(f"Simulation.add_wall: mesh {entry.name!r} lies outside the domain "
                             f"{self.scene.lo.tolist()}..{self.scene.hi.tolist()} [m]")
        for op, _, _ in self.operations:            # a run-file writer refuses a wall it cannot record
            check = getattr(op, "check_new_wall", None)
            if check is not None:
                check(self, entry)
        self._relayout(entries)
        self._log_wall_change("added", entry.name)
        return entry

    def set_wall_motion(self, name: str, motion) -> None:
        """Give wall ``name`` the prescribed ``motion`` (a ``geometry.Motion``, or any object with
        ``pose(time)``) from now on: its pose at simulation time t [s] is ``motion.pose(t)``, so a motion
        whose pose at the current time is not the wall's current pose moves the wall there at once
        (without a velocity; ``sim.wall_pose(name)`` gives the current pose, e.g. for a
        ``MotionStatic`` that holds it). Recompiles the engine if the wall was at rest, else nothing."""
        k = self._wall_key(name, "set_wall_motion")
        if motion is None or not hasattr(motion, "pose"):
            from .checks import fail
            fail("Simulation.set_wall_motion", "motion", motion, None,
                 "must have a pose(time) method (geometry.Motion*; to hold a wall still give "
                 "MotionStatic(rotation=R, translation=t) with its current pose)", exc=TypeError)
        entries = list(self.scene.walls)
        old = entries[k]
        from .scene import WallEntry
        entries[k] = WallEntry(old.wall, old.material, motion, old.name)
        if self._static_walls[k]:
            self._relayout(entries)
        else:
            self._swap_entries(entries)
        self._log_wall_change("motion", old.name)

    def clear_wall_history(self, name: str) -> None:
        """Forget the contact history (tangential springs, rolling and twisting springs, bond state)
        of every particle's contact with wall ``name``: from the next step the contacts continue as
        new ones. Recompiles nothing."""
        k = self._wall_key(name, "clear_wall_history")
        e = self.engine
        wall = self.scene.walls[k].wall
        if getattr(wall, "kind", "") == "mesh":
            msh = dict(self._meshes)[k]
            h = msh.hist.to_numpy()
            h[...] = 0
            msh.hist.from_numpy(h)
        elif wall.n_features:
            h = e.whist.to_numpy()
            s0 = e.wslot[k]
            h[:, s0:s0 + wall.n_features] = 0
            e.whist.from_numpy(h)
        self._log_wall_change("history_cleared", self.scene.walls[k].name)

    # ------------------------------------------------------------------ helpers
    def _wall_key(self, name, who):
        self._check_alive()
        names = [w.name for w in self.scene.walls]
        if not isinstance(name, str) or name not in names:
            raise KeyError(f"Simulation.{who}: no wall named {name!r}; walls: {names}")
        return names.index(name)

    def _log_wall_change(self, change, name):
        self.wall_changes.append({"step": int(self.step), "time": float(self.time), "change": change, "wall": name})

    def _meshes_fit(self, wall) -> bool:
        v = np.asarray(wall.vertices, float)
        lo, hi = np.asarray(self.scene.lo), np.asarray(self.scene.hi)
        return bool(np.all(v.max(axis=0) >= lo) and np.all(v.min(axis=0) <= hi))

    def _swap_entries(self, entries):
        """A motion changed on a wall compiled as moving: no new engine; the forces of now are evaluated
        again for the particles the new pose touches."""
        before = self._forces_now()
        self.scene.walls[:] = entries
        self._set_poses(np.array([self.time]))
        self._keep_forces(before)

    def _forces_now(self):
        """Forces [N] and torques [N m] of every particle at the current pose, evaluated with dt = 0
        (a report: no history accumulates), every history and contact flag left as it was."""
        e = self.engine
        self._set_poses(np.array([self.time]))
        s = self._store
        keep = [(s.hist, s.hist.to_numpy()), (s.in_contact, s.in_contact.to_numpy()),
                (e.whist, e.whist.to_numpy()), (e.f, e.f.to_numpy()), (e.tq, e.tq.to_numpy())]
        keep += [(m.hist, m.hist.to_numpy()) for _, m in self._meshes]
        dt = e.dt[None]
        e.dt[None] = 0.0
        try:
            if runtime.arch_name() == "cpu":
                e.k_block_serial(s, 0, 0, math.inf, math.inf)
            else:
                e.k_step(s, 0, 0, False)
            out = (e.f.to_numpy(), e.tq.to_numpy())
        finally:
            e.dt[None] = dt
            for fld, arr in keep:
                fld.from_numpy(arr)
        return out

    def _keep_forces(self, before):
        """After a change: the forces of now evaluated again (``_forces_now``); a particle whose
        evaluated force or torque differs from ``before`` (the evaluation before the change, same
        engine order) takes the new one, every other keeps the force it had, to the bit."""
        e = self.engine
        n = self.n_particles
        after = self._forces_now()
        f, tq = e.f.to_numpy(), e.tq.to_numpy()
        hit = np.any(after[0][:n] != before[0][:n], axis=1) | np.any(after[1][:n] != before[1][:n], axis=1)
        if hit.any():
            f[:n][hit] = after[0][:n][hit]
            tq[:n][hit] = after[1][:n][hit]
            e.f.from_numpy(f)
            e.tq.from_numpy(tq)
        self._guards.restart()
        self._guards.closed = False        # energy enters and leaves with the walls now

    def _relayout(self, entries, *, refresh: bool = True):
        """A new engine for the walls ``entries`` (``WallEntry`` list), the state moved into it (``refresh``:
        the forces of now evaluated again where the change touches a particle, see ``_keep_forces``)."""
        self._check_alive()
        old = self.engine
        sc = self.scene
        old_entries = list(sc.walls)
        n = self.n_particles
        before = self._forces_now() if refresh else None
        # the state in numpy, before the new engine re-allocates the mesh walls' fields
        fields = {k: getattr(old, k).to_numpy() for k in self._ENGINE_FIELDS if k != "whist"}
        M = int(old.total[None])
        s = self._store
        rows = {k: getattr(s, k).to_numpy()[:M] for k in ("j", "pid", "hist", "in_contact")}
        scal = (int(old.n_particles[None]), int(old.n_built[None]), float(old.maxdisp[None]))
        wh_old = old.whist.to_numpy()
        old_slot = {w.name: (old.wslot[k], w.wall.n_features) for k, w in enumerate(old_entries)}
        mesh_old = {old_entries[wi].name: (m.cand.to_numpy(), m.cnt.to_numpy(), m.hist.to_numpy(), self._mesh_ref[wi])
                    for wi, m in self._meshes}
        wall_list = [(w.wall, sc.materials.index(w.material)) for w in entries]
        static = [w.motion is None for w in entries]
        reach = self.reach
        new = Engine(capacity=old.N, real=self.real, model=self.model, walls=wall_list, n_materials=self.n_materials,
                     lo=sc.lo, hi=sc.hi, periodic=sc.periodic, gravity=sc.gravity,
                     cell_size=2 * self.r_max + self.skin + reach, cut_extra=self.skin + reach, reach=reach,
                     pose_block=old.pose_block, body_forces=self.body_forces,
                     mesh_bin_size=2 * (self.r_max + self.skin + reach), static_walls=static, half_list=old.half,
                     options=old.options)
        for k, arr in fields.items():
            getattr(new, k).from_numpy(arr)
        wh = np.zeros_like(new.whist.to_numpy())
        for k, w in enumerate(entries):
            if w.name in old_slot and w.wall.n_features:
                s0, nf = old_slot[w.name]
                wh[:, new.wslot[k]:new.wslot[k] + nf] = wh_old[:, s0:s0 + nf]
        new.whist.from_numpy(wh)
        store = new.new_store(max(s.capacity, 1))
        for k, arr in rows.items():
            full = getattr(store, k).to_numpy()
            full[:M] = arr
            getattr(store, k).from_numpy(full)
        new.n_particles[None], new.n_built[None], new.maxdisp[None] = scal
        new.total[None] = M
        new.dt[None] = self.dt
        new.upload_walls()
        if new.half:
            new.k_span(store)
        # the simulation now runs on the new engine
        self.engine, self._store = new, store
        sc.walls[:] = entries
        self._static_walls = static
        self._meshes = [(k, w.wall) for k, w in enumerate(entries) if getattr(w.wall, "kind", "") == "mesh"]
        self._mesh_ref = {}
        self.__dict__.pop("_mesh_spheres", None)
        self._paths, self._paths_short = PathChooser(), PathChooser()
        self._set_poses(np.array([self.time]))
        for wi, msh in self._meshes:
            name = entries[wi].name
            saved = mesh_old.get(name)
            if saved is not None:
                msh.load_candidates(new, *saved[:3])
                self._mesh_ref[wi] = (np.asarray(saved[3][0]), np.asarray(saved[3][1]))
            else:
                R, t = self._pose_at(wi)
                msh.build_candidates(new, R, t, float(self.skin), initial=True)
                self._mesh_ref[wi] = (R.copy(), t.copy())
        for bf in self.body_forces:
            bf._update(self)
        if refresh and n:
            self._keep_forces(before)
        else:
            self._guards.restart()

    # ------------------------------------------------------------------ checkpoints
    def _wall_layout(self) -> dict:
        """The wall layout a checkpoint records: names, whether each moves, its history slots."""
        e = self.engine
        return {"names": [w.name for w in self.scene.walls],
                "moving": [bool(w.motion is not None) for w in self.scene.walls],
                "slots": [int(e.wslot[k]) for k in range(len(self.scene.walls))],
                "features": [int(w.wall.n_features) for w in self.scene.walls]}

    def _match_wall_layout(self, st: dict) -> dict:
        """Before a checkpoint is loaded: take out the walls its run had taken out, check that the walls
        it had put in or set moving are here, and return the checkpoint with its wall histories and mesh
        states in this simulation's layout."""
        lay = st.get("walls")
        if lay is None:                  # a checkpoint from before wall changes were recorded
            return st
        want = [str(x) for x in lay["names"]]
        have = [w.name for w in self.scene.walls]
        missing = [nm for nm in want if nm not in have]
        if missing:
            raise ValueError(f"Simulation.load_state_dict: the checkpoint has wall(s) {missing} that this simulation "
                             f"lacks (walls: {have}); put them in with add_wall(..., name=...) before loading")
        moving = dict(zip(want, (bool(m) for m in lay["moving"])))
        still = [w.name for w in self.scene.walls if w.name in moving and moving[w.name] and w.motion is None]
        if still:
            raise ValueError(f"Simulation.load_state_dict: wall(s) {still} move in the checkpoint but have no "
                             f"motion here; give them their motion with set_wall_motion before loading")
        entries = [w for w in self.scene.walls if w.name in want]
        entries.sort(key=lambda w: want.index(w.name))
        if [w.name for w in entries] != have:
            self._relayout(entries, refresh=False)
        if [int(x) for x in lay["slots"]] == [int(self.engine.wslot[k]) for k in range(len(want))]:
            return st                    # the same history slots: nothing to move
        wh_ck = np.asarray(st["fields"]["whist"])
        if wh_ck.shape != self.engine.whist.shape + ((self.engine.H,) if wh_ck.ndim == 3 else ()):
            return st                    # another capacity: load_state_dict says so
        # the checkpoint's histories into this layout (the same names, now in the same order)
        st = dict(st)
        f = dict(st["fields"])
        wh = np.zeros_like(self.engine.whist.to_numpy())
        for k, nm in enumerate(want):
            nf = int(lay["features"][k])
            if nf:
                s0 = int(lay["slots"][k])
                wh[:, self.engine.wslot[k]:self.engine.wslot[k] + nf] = wh_ck[:, s0:s0 + nf]
        f["whist"] = wh
        st["fields"] = f
        return st
