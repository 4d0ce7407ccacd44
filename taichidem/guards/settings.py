"""Guard settings, the errors and warnings the guards raise (``taichidem.guards``)."""
import logging
import math

log = logging.getLogger("taichidem")

MODES = ("error", "warn", "off")
RUNNING = ("nonfinite", "speed", "overlap", "lost", "energy")
DEFAULT_GUARDS = {"nonfinite": "error", "speed": "error", "overlap": "error", "lost": "error", "energy": "error",
                  "start": "error", "dt": "warn", "speed_factor": 10.0, "overlap_limit": 0.25, "start_overlap": 0.05,
                  "energy_tolerance": 0.1, "relax_iterations": 500}
_NUMBERS = {"speed_factor": ("-", 1.0), "overlap_limit": ("of the smaller radius", 0.0),
            "start_overlap": ("of the smaller radius", 0.0), "energy_tolerance": ("of the reference energy", 0.0),
            "relax_iterations": ("iterations", 1)}


class RunGuardError(RuntimeError):
    """A running guard fired: the run stopped at a block boundary.

    Attributes: ``guard`` (its name), ``step``, ``time`` [s], ``particle_id`` (or ``None``),
    ``quantity`` (what was measured), ``value`` and ``limit`` (in ``unit``), ``cause`` (the likely
    cause, one sentence) and ``checkpoint`` (the newest checkpoint written by a ``Checkpointer`` of the
    run, every one of which passed the guards when it was written; ``None`` if there is none)."""

    def __init__(self, guard, *, step, time, particle_id, quantity, value, limit, unit, cause, checkpoint=None):
        self.guard, self.step, self.time, self.particle_id = guard, int(step), float(time), particle_id
        self.quantity, self.value, self.limit, self.unit = quantity, value, limit, unit
        self.cause, self.checkpoint = cause, checkpoint
        who = f"particle {particle_id}" if particle_id is not None else "the run"
        #: the message without the checkpoint
        self.summary = (f"run guard '{guard}' at step {self.step} (t = {self.time:.6g} s): {who}: {quantity} = "
                        f"{_fmt(value)} {unit}, limit {_fmt(limit)} {unit}; likely cause: {cause}")
        super().__init__(self.summary + (f"; last good checkpoint: {checkpoint}" if checkpoint else ""))


class RunGuardWarning(UserWarning):
    """A running or start-state guard in ``"warn"`` mode fired."""


class StartStateError(ValueError):
    """The start state is unphysical (heavy overlaps, coincident centres, particles in or behind walls).

    Attributes: ``check`` (``"overlap"``, ``"coincident"`` or ``"wall"``), ``ids`` (the first particle
    ids, at most 8), ``count``, ``worst`` and ``unit``."""

    def __init__(self, message, *, check, ids, count, worst, unit):
        self.check, self.ids, self.count, self.worst, self.unit = check, list(ids), int(count), worst, unit
        super().__init__(message)


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def parse_guards(arg, where: str = "Simulation") -> dict:
    """The guard settings from ``guards=``: ``None`` (the defaults, :data:`DEFAULT_GUARDS`), one mode for
    every guard (``"error"``, ``"warn"``, ``"off"``) or a dict overriding some keys. Raises a
    ``ValueError`` naming the key and the value."""
    out = dict(DEFAULT_GUARDS)
    if arg is None:
        return out
    if isinstance(arg, str):
        if arg not in MODES:
            raise ValueError(f"{where}: guards={arg!r} must be one of {MODES} or a dict of them")
        for k in RUNNING + ("start", "dt"):
            out[k] = arg
        return out
    if not isinstance(arg, dict):
        raise ValueError(f"{where}: guards={arg!r} must be None, a mode {MODES} or a dict")
    for k, v in arg.items():
        if k not in DEFAULT_GUARDS:
            raise ValueError(f"{where}: guards[{k!r}]: unknown guard; known: {sorted(DEFAULT_GUARDS)}")
        if k in _NUMBERS:
            unit, lo = _NUMBERS[k]
            try:
                f = float(v)
            except (TypeError, ValueError):
                f = float("nan")
            if isinstance(v, bool) or not (math.isfinite(f) and f >= lo):
                raise ValueError(f"{where}: guards[{k!r}]={v!r} [{unit}] must be a finite number >= {lo}")
            out[k] = int(f) if k == "relax_iterations" else f
        else:
            modes = MODES + ("relax",) if k == "start" else MODES
            if v not in modes:
                raise ValueError(f"{where}: guards[{k!r}]={v!r} must be one of {modes}")
            out[k] = v
    return out
