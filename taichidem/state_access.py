"""Public access to a running Simulation's engine state, for operations that change it between blocks.

An operation such as :class:`taichidem.Sleep` reads and writes per-particle arrays, the neighbour list
and its contact history, and asks for a neighbour rebuild. These methods (mixed into
:class:`~taichidem.Simulation`) are the whole interface it needs; nothing else of the engine is
part of the public API.

**Engine order.** The arrays are in the engine's storage order, rows ``0 .. n_particles - 1``, which is
not the id order of :meth:`Simulation.snapshot`: every neighbour rebuild re-sorts the particles by
cell. Keep per-particle bookkeeping by id (``engine_state("id")``), and read the arrays again after
:meth:`rebuild_neighbours`. Call these between :meth:`Simulation.run` calls or from an operation (the
engine is at a block boundary there).
"""
from __future__ import annotations

import numpy as np

__all__ = ["StateAccess", "ENGINE_ARRAYS"]

#: The per-particle arrays of :meth:`StateAccess.engine_state` (name: (engine field, unit, meaning)).
ENGINE_ARRAYS = {
    "position": ("x", "m", "centre position, (n, 3)"),
    "velocity": ("v", "m/s", "velocity, (n, 3)"),
    "angular_velocity": ("w", "rad/s", "angular velocity, (n, 3)"),
    "predicted_velocity": ("vp", "m/s", "v + dt F / (2 m) used by velocity-dependent forces, (n, 3)"),
    "predicted_angular_velocity": ("wp", "rad/s", "the same for the angular velocity, (n, 3)"),
    "force": ("f", "N", "force of the last step, (n, 3)"),
    "torque": ("tq", "N m", "torque of the last step, (n, 3)"),
    "radius": ("r", "m", "radius, (n,)"),
    "mass": ("m", "kg", "mass, (n,)"),
    "material": ("mat", "-", "material index into Scene.materials, (n,)"),
    "id": ("pid", "-", "particle id (stable over the run), (n,)"),
    "flag": ("fixed", "-", "0 mobile, 1 fixed by the user, 2 asleep (taichidem.Sleep); non-zero: no "
                           "neighbour row, no kick, no wall contact, (n,)"),
}
#: Arrays :meth:`StateAccess.set_engine_state` may write (radius, mass, material and id are part of the
#: compiled bookkeeping: change them through insert_particles, never in place).
_WRITABLE = ("position", "velocity", "angular_velocity", "predicted_velocity", "predicted_angular_velocity",
             "force", "torque", "flag")


class StateAccess:
    """Mixin of :class:`~taichidem.Simulation`: engine-order particle arrays, the neighbour list with
    its contact history, the contact report and the neighbour rebuild (see the module docstring)."""

    # ------------------------------------------------------------------ particles
    def engine_state(self, *names: str) -> dict:
        """Copies of per-particle arrays in engine order, rows ``0 .. n_particles - 1``, as a dict
        ``{name: array}``: reals as float64, ``id``/``material``/``flag`` as int64. ``names``: keys of
        :data:`ENGINE_ARRAYS` (``position`` [m], ``velocity`` [m/s], ``angular_velocity`` [rad/s],
        ``predicted_velocity`` [m/s], ``predicted_angular_velocity`` [rad/s], ``force`` [N], ``torque``
        [N m], ``radius`` [m], ``mass`` [kg], ``material``, ``id``, ``flag``); none: all of them."""
        self._check_alive()
        names = names or tuple(ENGINE_ARRAYS)
        n = self.n_particles
        out = {}
        for name in names:
            fld = getattr(self.engine, self._engine_field(name, "engine_state"))
            a = fld.to_numpy()[:n]
            out[name] = a.astype(np.int64) if np.issubdtype(a.dtype, np.integer) else a.astype(np.float64)
        return out

    def set_engine_state(self, **arrays) -> None:
        """Write per-particle arrays in engine order (rows ``0 .. n_particles - 1``; same names, shapes
        and units as :meth:`engine_state`). Writable: ``position``, ``velocity``, ``angular_velocity``,
        ``predicted_velocity``, ``predicted_angular_velocity``, ``force``, ``torque``, ``flag`` (0, 1 or
        2). A change of ``flag`` or ``position`` takes effect in the neighbour list only after
        :meth:`rebuild_neighbours`. Every array is checked before any is written."""
        self._check_alive()
        n = self.n_particles
        e = self.engine
        todo = []
        for name, value in arrays.items():
            fname = self._engine_field(name, "set_engine_state")
            if name not in _WRITABLE:
                raise ValueError(f"Simulation.set_engine_state: {name!r} is not writable (writable: "
                                 f"{list(_WRITABLE)}); radius, mass, material and id belong to insert_particles")
            fld = getattr(e, fname)
            full = fld.to_numpy()
            a = np.asarray(value)
            if a.shape != full.shape[1:] and a.shape != (n,) + full.shape[1:]:
                raise ValueError(f"Simulation.set_engine_state: {name} has shape {a.shape}, expected "
                                 f"{(n,) + full.shape[1:]} (n_particles rows, engine order)")
            if name == "flag":
                bad = ~np.isin(a, (0, 1, 2))
                if np.any(bad):
                    raise ValueError(f"Simulation.set_engine_state: flag={np.asarray(a)[bad].ravel()[:5].tolist()} "
                                     f"must be 0 (mobile), 1 (fixed) or 2 (asleep)")
            elif not np.all(np.isfinite(a)):
                raise ValueError(f"Simulation.set_engine_state: {name} [{ENGINE_ARRAYS[name][1]}] holds "
                                 f"non-finite values")
            todo.append((fld, full, a))
        for fld, full, a in todo:
            full[:n] = a
            fld.from_numpy(full)

    def engine_fields(self) -> dict:
        """The engine's Taichi fields themselves, for an operation's own kernels (no copies): the
        per-particle fields of :data:`ENGINE_ARRAYS` by the same names (``position`` [m], ``velocity``
        [m/s], ``angular_velocity`` [rad/s], ``radius`` [m], ``id``, ``flag``, ...; rows
        ``0 .. n_particles - 1`` in engine order, real fields in the run's precision), plus the
        neighbour list of the last rebuild: ``nb_start`` (row ``a``'s entries are
        ``nb_start[a] .. nb_start[a + 1] - 1``), ``n_built`` (0-d: rows built), ``partner`` (the partner
        row of each entry). A kernel should read them and write only what :meth:`set_engine_state` may
        write. Fetch them again at every call: a change of the wall layout builds a new engine."""
        self._check_alive()
        e = self.engine
        out = {name: getattr(e, spec[0]) for name, spec in ENGINE_ARRAYS.items()}
        out.update(nb_start=e.nb_start, n_built=e.n_built, partner=self._store.j)
        return out

    def _engine_field(self, name: str, who: str) -> str:
        if name not in ENGINE_ARRAYS:
            from .checks import fail
            fail(f"Simulation.{who}", "name", name, None, f"must be one of {list(ENGINE_ARRAYS)}")
        return ENGINE_ARRAYS[name][0]

    @property
    def next_particle_id(self) -> int:
        """The id the next inserted particle gets (ids ``0 .. next_particle_id - 1`` have been used)."""
        return int(self._next_pid)

    # ------------------------------------------------------------------ neighbour list
    @property
    def half_list(self) -> bool:
        """``True`` if the neighbour list holds each pair once, in its owner's row (else both rows)."""
        return bool(self.engine.half)

    @property
    def history_size(self) -> int:
        """Contact-history reals per neighbour entry (0: the model keeps no history)."""
        return int(self.model.history_size)

    def neighbour_entries(self, *, history: bool = False) -> dict:
        """The neighbour list as built at the last rebuild, engine order: ``row`` (M,) int64 (the particle
        whose row holds the entry; only particles with flag 0 have rows), ``partner`` (M,) int64, and
        with ``history=True`` ``history`` (M, history_size) float64 (the pair's contact history seen from
        ``row``; the model's ``history_parity()`` gives its signs seen from ``partner``). With the half
        list each pair appears once (:attr:`half_list`)."""
        self._check_alive()
        e = self.engine
        M = int(e.total[None])
        nbs = e.nb_start.to_numpy()[: int(e.n_built[None]) + 1]
        rows = np.repeat(np.arange(len(nbs) - 1), np.diff(nbs)).astype(np.int64)
        out = {"row": rows[:M], "partner": self._store.j.to_numpy()[:M].astype(np.int64)}
        if history:
            H = self.history_size
            out["history"] = (self._store.hist.to_numpy()[:M].reshape(M, e.H)[:, :H].astype(np.float64)
                              if H else np.zeros((M, 0)))
        return out

    def set_neighbour_history(self, history) -> None:
        """Overwrite the contact history of every neighbour entry: ``history`` (M, history_size), in the
        order of :meth:`neighbour_entries` (taken since the last rebuild). Units are the model's (a
        tangential spring [m], flags [-])."""
        self._check_alive()
        e = self.engine
        M = int(e.total[None])
        H = self.history_size
        h = np.asarray(history, float)
        if h.shape != (M, H):
            raise ValueError(f"Simulation.set_neighbour_history: history has shape {h.shape}, expected {(M, H)} "
                             f"(neighbour entries x history_size)")
        if not H or not M:
            return
        full = self._store.hist.to_numpy()
        full[:M] = h.reshape(full[:M].shape)
        self._store.hist.from_numpy(full)

    def contact_report(self) -> dict:
        """Every neighbour entry evaluated without changing its history, engine order: ``row``,
        ``partner`` (M,) int64, ``overlap`` (M,) [m], ``normal`` (M, 3) from partner to row,
        ``normal_force`` (M,) [N] and ``tangential_force`` (M, 3) [N] on ``row``, ``flag`` (M,) int32 (bit 0
        touching, bit 1 a cohesive bond acts). Entries beyond reach have flag 0."""
        self._check_alive()
        oi, oj, od, on, ofn, oft, fl = self._raw_contacts()
        return {"row": oi.astype(np.int64), "partner": oj.astype(np.int64), "overlap": od.astype(float),
                "normal": on.astype(float), "normal_force": ofn.astype(float), "tangential_force": oft.astype(float),
                "flag": fl}

    def contact_counts(self) -> np.ndarray:
        """Touching contacts per particle (n_particles,) int64, engine order, over the neighbour list
        (walls not counted; pairs between two rowless particles, e.g. two sleepers, are not in it)."""
        rep = self.contact_report()
        t = (rep["flag"] & 1) > 0
        n = self.n_particles
        c = np.bincount(rep["row"][t], minlength=n)
        if self.half_list:
            c += np.bincount(rep["partner"][t], minlength=n)
        else:                       # a rowless partner has no row of its own that lists the pair
            rowless = self.engine.fixed.to_numpy()[:n] != 0
            p = rep["partner"][t]
            c += np.bincount(p[rowless[p]], minlength=n)
        return c.astype(np.int64)

    def rebuild_neighbours(self) -> None:
        """Rebuild the neighbour list now (re-sorts the particles: engine order changes; particles that
        left the domain are removed and logged in ``removed``). Needed after a change of ``flag`` or a
        position written with :meth:`set_engine_state`."""
        self._check_alive()
        self._rebuild()

    def add_contact_source(self, source) -> None:
        """Register an object whose ``frozen_contacts()`` reports contacts the neighbour list does not
        hold (pairs between two rowless particles); :meth:`Simulation.snapshot` with ``contacts=True``
        merges them. ``frozen_contacts()`` returns a dict of ``pi``, ``pj`` (ids; normal from j to i),
        ``d`` [m], ``n`` (M, 3), ``fn`` [N], ``ft`` (M, 3) [N], ``flag``."""
        if not callable(getattr(source, "frozen_contacts", None)):
            raise TypeError(f"Simulation.add_contact_source: {source!r} has no frozen_contacts() method")
        if source not in self._contact_sources:
            self._contact_sources.append(source)
