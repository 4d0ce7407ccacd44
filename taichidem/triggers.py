"""Triggers decide at which steps an operation (writer, metric, viewer, callback) fires."""
from __future__ import annotations

import math

__all__ = ["Every", "At", "Trigger"]


class Trigger:
    """Base class: ``next_step(step, dt)`` is the first step ``> step`` at which the trigger fires."""

    def next_step(self, step: int, dt: float) -> int:  # pragma: no cover - interface
        raise NotImplementedError


class Every(Trigger):
    """Fire every ``steps`` steps, or every ``time`` seconds of simulated time (at the first step at
    or after each multiple of ``time``). ``start`` [steps or s, matching the mode] delays the first firing."""

    def __init__(self, *, steps: int | None = None, time: float | None = None, start: float = 0):
        if (steps is None) == (time is None):
            raise ValueError("Every: give exactly one of steps= or time=")
        if steps is not None and (int(steps) != steps or steps < 1):
            raise ValueError(f"Every: steps={steps} must be a positive integer")
        if time is not None and not (time > 0 and math.isfinite(time)):
            raise ValueError(f"Every: time={time} [s] must be finite and > 0")
        self.steps = None if steps is None else int(steps)
        self.time = None if time is None else float(time)
        self.start = start

    def next_step(self, step: int, dt: float) -> int:
        if self.steps is not None:
            s0 = int(self.start)
            if step < s0:
                return s0
            return s0 + ((step - s0) // self.steps + 1) * self.steps
        # time mode: the k-th firing is at ceil((start + k*time)/dt - 1e-9)
        k = math.floor((step * dt - self.start) / self.time + 1e-9) + 1
        k = max(k, 0)
        while True:
            s = int(math.ceil((self.start + k * self.time) / dt - 1e-9))
            if s > step:
                return s
            k += 1

    def __repr__(self):
        return f"Every(steps={self.steps})" if self.steps else f"Every(time={self.time})"


class At(Trigger):
    """Fire once at each of the given steps."""

    def __init__(self, steps):
        self.steps = sorted(int(s) for s in steps)

    def next_step(self, step: int, dt: float) -> int:
        for s in self.steps:
            if s > step:
                return s
        return 2 ** 62
