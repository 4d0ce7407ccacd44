"""Thin triggered operations around the pure metric functions.

A :class:`MetricRecorder` evaluates ``func(snapshot) -> float | dict`` on the simulation's snapshot
whenever its trigger fires and keeps the time series. The same ``func`` applied to the frames of a
saved run (``taichidem.io.open_run(path).frame(k)``) gives the same numbers: live and post-processing
share one code path.
"""
from __future__ import annotations

import numpy as np

__all__ = ["MetricRecorder", "evaluate_run"]


class MetricRecorder:
    """Record ``func(snapshot)`` [the metric's own units] at each firing of ``trigger``.

    ``contacts=True`` asks the snapshot for contacts. After the run: ``times`` [s], ``steps`` and
    ``values`` (list of floats or dicts); :meth:`series` returns one named column as an array.
    """

    def __init__(self, func, *, trigger, name: str | None = None, contacts: bool = False):
        if not callable(func):
            raise TypeError(f"MetricRecorder: func={func!r} is not callable")
        self.func, self.trigger, self.contacts = func, trigger, bool(contacts)
        self.name = name or getattr(func, "__name__", "metric")
        self.times, self.steps, self.values = [], [], []

    def __call__(self, sim):
        snap = sim.snapshot(contacts=self.contacts)
        self.times.append(float(snap["time"]))
        self.steps.append(int(snap["step"]))
        self.values.append(self.func(snap))

    def series(self, key: str | None = None) -> np.ndarray:
        if key is None:
            return np.asarray(self.values, dtype=float)
        return np.asarray([v[key] for v in self.values], dtype=float)

    def state_dict(self) -> dict:
        return {"times": list(self.times), "steps": list(self.steps), "values": list(self.values)}

    def load_state_dict(self, st: dict) -> None:
        self.times, self.steps, self.values = list(st["times"]), list(st["steps"]), list(st["values"])


def evaluate_run(run, func, *, contacts: bool = False) -> list:
    """``func`` applied to every frame of a saved run (``taichidem.io.open_run``)."""
    return [func(run.frame(k, contacts=contacts)) for k in range(run.n_frames)]
