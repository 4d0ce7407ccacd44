"""Checkpoint state of a :class:`~taichidem.Simulation` (:class:`CheckpointState`, mixed into it): the
state dict that continues a run bit for bit (particles, neighbour list with contact history, wall
and mesh histories, counters, operation states, the wall layout), its loading (a checkpoint of the
other neighbour-list layout is converted), and :meth:`~CheckpointState.restore` from a file.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .simulation import Simulation

__all__ = ["CheckpointState"]


class CheckpointState:
    """Mixin of :class:`~taichidem.Simulation`: :meth:`state_dict`, :meth:`load_state_dict`, :meth:`restore`."""

    def restore(self, path) -> "Simulation":
        """Load the checkpoint file at ``path`` (written by ``io.save_checkpoint`` / ``io.Checkpointer``,
        ``.h5`` or ``.npz``) into this simulation, built from the same scene layout and model, and return
        it: the run continues bit-for-bit. The one public way to restore a checkpoint
        (``io.read_checkpoint(path)`` gives the state dict and the file's meta without loading)."""
        from .io.checkpoint import read_checkpoint
        st, _ = read_checkpoint(path)
        self.load_state_dict(st)
        return self

    _ENGINE_FIELDS = ("x", "v", "w", "f", "tq", "vp", "wp", "x_ref", "r", "m", "inv_m", "inv_I", "mat", "pid",
                      "fixed", "nb_start", "nb_cnt", "whist")

    def state_dict(self) -> dict:
        """Everything needed to continue this run bit-for-bit on the same backend: particle state,
        neighbour list with contact history, wall contact history, counters and operation states
        (operations with ``state_dict()``). Arrays are numpy; see ``io.checkpoint`` for files."""
        e = self.engine
        st = {"fields": {k: getattr(e, k).to_numpy() for k in self._ENGINE_FIELDS}}
        M = int(e.total[None])
        st["store"] = {"j": self._store.j.to_numpy()[:M], "pid": self._store.pid.to_numpy()[:M],
                       "hist": self._store.hist.to_numpy()[:M]}
        st["meshes"] = {str(wi): {"cand": m.cand.to_numpy(), "cnt": m.cnt.to_numpy(), "hist": m.hist.to_numpy(),
                                  "R0": self._mesh_ref[wi][0], "t0": self._mesh_ref[wi][1]}
                        for wi, m in self._meshes}
        st["scalars"] = {"np": int(e.n_particles[None]), "n_built": int(e.n_built[None]), "maxdisp": float(e.maxdisp[None]),
                         "total": M, "step": self.step, "time": self.time, "next_pid": self._next_pid,
                         "n_removed": self.n_removed, "n_rebuilds": self.n_rebuilds, "dt": self.dt,
                         "half_list": bool(e.half)}
        st["removed"] = [dict(r) for r in self.removed]
        st["operations"] = [op[0].state_dict() if hasattr(op[0], "state_dict") else None for op in self.operations]
        st["operation_next"] = [int(op[2]) for op in self.operations]
        # body forces with state between rebuilds (GasDrag's voidage grid, computed at the last rebuild)
        st["body_forces"] = [bf.state_dict() if hasattr(bf, "state_dict") else None
                             for bf in getattr(self, "body_forces", ())]
        st["walls"] = self._wall_layout()                  # walls taken out or put in (scene_changes)
        st["wall_changes"] = [dict(c) for c in self.wall_changes]
        return st

    def load_state_dict(self, st: dict) -> None:
        """Restore a :meth:`state_dict` taken from a simulation of the same scene and model (walls the
        checkpoint's run had taken out are taken out here, see :meth:`remove_wall`)."""
        sc = st["scalars"]
        if float(sc["dt"]) != self.dt:
            raise ValueError(f"Simulation.load_state_dict: checkpoint dt={sc['dt']} s differs from {self.dt} s")
        st = self._match_wall_layout(st)                   # the checkpoint's walls (scene_changes)
        e = self.engine
        for k in self._ENGINE_FIELDS:
            arr = np.asarray(st["fields"][k])
            fld = getattr(e, k)
            if arr.shape != fld.shape and arr.shape[: len(fld.shape)] != fld.shape:
                raise ValueError(f"Simulation.load_state_dict: field {k} has shape {arr.shape}, expected {fld.shape} "
                                 f"(different capacity or layout)")
            fld.from_numpy(np.ascontiguousarray(arr))
        M = int(sc["total"])
        if M > self._store.capacity:
            self._store = e.new_store(int(max(1.5 * M, 1024)))
        rows_st = {k: np.asarray(st["store"][k]) for k in ("j", "pid", "hist")}
        if bool(sc.get("half_list", False)) != e.half and M:
            rows_st, M = self._convert_list(st, rows_st, to_half=e.half)
            if M > self._store.capacity:
                self._store = e.new_store(int(max(1.5 * M, 1024)))
        for k in ("j", "pid", "hist"):
            full = getattr(self._store, k).to_numpy()
            full[:M] = rows_st[k]
            getattr(self._store, k).from_numpy(full)
        for wi, m in self._meshes:
            d = st["meshes"][str(wi)]
            m.load_candidates(e, d["cand"], d["cnt"], d["hist"])       # grows to the saved slot count
            self._mesh_ref[wi] = (np.asarray(d["R0"]), np.asarray(d["t0"]))
        e.n_particles[None] = int(sc["np"]); e.n_built[None] = int(sc["n_built"])
        e.maxdisp[None] = sc["maxdisp"]; e.total[None] = M
        e.k_mark_in_contact(self._store)
        if e.half:
            e.k_span(self._store)
        self.step, self.time = int(sc["step"]), float(sc["time"])
        self._next_pid, self.n_removed, self.n_rebuilds = int(sc["next_pid"]), int(sc["n_removed"]), int(sc["n_rebuilds"])
        self.removed = [dict(r) for r in st.get("removed", [])]
        self.wall_changes[:] = [dict(c) for c in st.get("wall_changes", [])]
        self._set_poses(np.array([self.time]))
        for op, s_op, nxt in zip(self.operations, st.get("operations", []), st.get("operation_next", [])):
            if s_op is not None and hasattr(op[0], "load_state_dict"):
                op[0].load_state_dict(s_op)
            op[2] = nxt
        for bf, s_bf in zip(getattr(self, "body_forces", ()), st.get("body_forces") or ()):
            if s_bf is not None and hasattr(bf, "load_state_dict"):
                bf.load_state_dict(s_bf)
        self._guards.restart()
        # wall reactions of the last step are recomputed by the next step

    def _convert_list(self, st, rows_st, to_half):
        """A checkpoint's neighbour list in the other layout: full (both directions) to half (the
        owner's entry of each pair, ``Engine._owns_pair``) or back (each entry mirrored into the
        partner's row, the history with the model's parity). Rewrites the engine's row starts and
        counts; returns the new entries and their number."""
        e = self.engine
        f = st["fields"]
        nb = int(st["scalars"]["n_built"])
        nbs = np.asarray(f["nb_start"])[: nb + 1]
        rows = np.repeat(np.arange(nb), np.diff(nbs))
        jj = rows_st["j"].astype(np.int64)
        fixed = np.asarray(f["fixed"])
        if to_half:
            d = (jj - rows) % max(nb, 1)
            keep = (fixed[jj] != 0) | (2 * d < nb) | ((2 * d == nb) & (jj > rows))
            rows, out = rows[keep], {k: v[keep] for k, v in rows_st.items()}
        else:
            mir = fixed[jj] == 0
            H = rows_st["hist"].reshape(len(jj), -1).shape[1]
            par = np.asarray(self.model.history_parity() or (1,) * H, float)[:H]
            hm = rows_st["hist"][mir] * par.reshape((1,) + rows_st["hist"].shape[1:])
            pid = np.asarray(f["pid"])
            rows2 = np.concatenate([rows, jj[mir]])
            out = {"j": np.concatenate([rows_st["j"], rows[mir].astype(rows_st["j"].dtype)]),
                   "pid": np.concatenate([rows_st["pid"], pid[rows[mir]].astype(rows_st["pid"].dtype)]),
                   "hist": np.concatenate([rows_st["hist"], hm.astype(rows_st["hist"].dtype)])}
            order = np.argsort(rows2, kind="stable")
            rows, out = rows2[order], {k: v[order] for k, v in out.items()}
        cnt = np.bincount(rows, minlength=nb).astype(np.int32)
        start = e.nb_start.to_numpy()
        start[: nb + 1] = np.concatenate([[0], np.cumsum(cnt)])
        start[nb + 1:] = len(rows)
        e.nb_start.from_numpy(start)
        c = e.nb_cnt.to_numpy()
        c[:nb] = cnt
        e.nb_cnt.from_numpy(c)
        return out, len(rows)
