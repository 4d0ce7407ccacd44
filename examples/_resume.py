"""Checkpoint and resume for the gallery examples whose flow is written step by step in the script (the
roller and feed of seed002_roller, the RH points of seed004_moisture), outside a study's own resumable
schedule.

A flow is a sequence of named phases. :class:`Flow` is an operation that never fires and carries, in
every checkpoint of the Simulation, where the flow stands (``phase``), the settling bookkeeping of
``SpreadingStudy.settle`` (so a settling continues at the same steps) and whatever the script stores in
``values``; a ``Checkpointer`` writes a checkpoint every ``every`` steps. :meth:`Flow.start` restores
the newest checkpoint of the directory if there is one. The script then runs each phase only if the
flow is not past it (:meth:`Flow.at`), and marks it done (:meth:`Flow.advance`), so a run killed and
started again with the same arguments continues where its last checkpoint stood (the operations must be
added in the same order in both runs, and the ones with a state must have ``state_dict``). SI units.
"""
from __future__ import annotations

import os
import time


class _Never:
    def next_step(self, step: int, dt: float) -> int:
        return 2 ** 62


class Flow:
    """Where a scripted flow stands (see the module docstring); ``directory`` None: no checkpoints, every
    phase runs."""

    def __init__(self, directory: str | None, *, every: int = 20000):
        self.directory, self.every = directory, int(every)
        # SEED_SCALE_STOP_AT_STEP=N (to try the resume path): the run stops at step N as if killed
        stop = int(os.environ.get("SEED_SCALE_STOP_AT_STEP", "0") or 0)
        if stop > 0 and directory is not None:
            from taichidem.triggers import Every
            self.trigger, self._stop = Every(steps=stop), stop
        else:
            self.trigger, self._stop = _Never(), None
        self.pos = {"phase": "", "settle": {"started": False, "s_next": -1}, "values": {}, "wall_before_s": 0.0}
        self.order: list[str] = []
        self.resumed_from_step = None
        self._t0 = time.perf_counter()

    def __call__(self, sim):
        if self._stop is not None and sim.step >= self._stop:
            raise SystemExit(f"stopped at step {sim.step} (SEED_SCALE_STOP_AT_STEP)")

    def state_dict(self) -> dict:
        return dict(self.pos, wall_before_s=self.wall_time())

    def load_state_dict(self, state: dict) -> None:
        self.pos = {"phase": str(state["phase"]), "settle": dict(state["settle"]), "values": dict(state["values"]),
                    "wall_before_s": float(state["wall_before_s"])}
        self._t0 = time.perf_counter()

    def wall_time(self) -> float:
        """Wall time [s] of the flow over every restart."""
        return self.pos["wall_before_s"] + time.perf_counter() - self._t0

    @property
    def values(self) -> dict:
        return self.pos["values"]

    def start(self, sim, phases) -> "Flow":
        """Add this operation and a checkpointer to ``sim`` (call after every other operation) and
        restore the newest checkpoint of the directory, if any. ``phases``: the phase names in order."""
        self.order = list(phases) + ["done"]
        if not self.pos["phase"]:
            self.pos["phase"] = self.order[0]
        sim.add_operation(self)
        if self.directory is None:
            return self
        from taichidem.io.checkpoint import Checkpointer
        os.makedirs(self.directory, exist_ok=True)
        latest = Checkpointer.find_latest(self.directory)
        sim.add_operation(Checkpointer(self.directory, every=self.every, keep=1))
        if latest is not None:
            sim.restore(latest)
            self.resumed_from_step = int(sim.step)
            print(f"  resumed from {latest} at step {sim.step} (t = {sim.time:.6g} s, phase {self.pos['phase']})",
                  flush=True)
        return self

    def at(self, phase: str) -> bool:
        """True while ``phase`` is still to run (the flow stands at it or before it)."""
        return self.order.index(self.pos["phase"]) <= self.order.index(phase)

    def started(self, phase: str) -> bool:
        """True if the flow was checkpointed inside ``phase`` after its set-up (see :meth:`mark`)."""
        return self.pos["phase"] == phase and bool(self.pos["values"].get(f"_{phase}_started", False))

    def mark(self, phase: str) -> None:
        """The set-up of ``phase`` (strokes added, gate opened) is done: a resume skips it."""
        self.pos["values"][f"_{phase}_started"] = True

    def advance(self, phase: str) -> None:
        """``phase`` is done: the flow stands at the next one."""
        self.pos["phase"] = self.order[self.order.index(phase) + 1]
