"""Guard settings, the errors and warnings the guards raise (``taichidem.guards``)."""
import logging
import math
import warnings

log = logging.getLogger("taichidem")

MODES = ("error", "warn", "off")
RUNNING = ("nonfinite", "speed", "overlap", "lost", "energy")
DEFAULT_GUARDS = {"nonfinite": "error", "speed": "error", "overlap": "error", "lost": "error", "energy": "error",
                  "start": "error", "dt": "error", "speed_factor": 10.0, "overlap_limit": 0.25, "start_overlap": 0.05,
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


def dt_guard(value, info, mode, where="Simulation"):
    """The ``dt`` guard: an explicit time step ``value`` [s] above the critical step ``info["critical_dt"]``
    = min(T_R, t_c / 10) [s] (``Simulation.dt_info``: Rayleigh time T_R, contact time t_c at the impact
    speed) raises a ``ValueError`` (``mode`` ``"error"``, the default), warns (``"warn"``) or passes
    (``"off"``). The message names the value, the critical step and the limit it comes from, and how to
    override it. Returns ``True`` when dt exceeds the critical step."""
    crit = float(info["critical_dt"])
    if not value > crit:
        return False
    if mode == "off":
        return True
    t_r, t_c = float(info["rayleigh_time"]), float(info["contact_time"])
    if t_r <= t_c / 10.0:
        src = f"the Rayleigh time T_R of the smallest mobile particle (t_c/10 = {t_c / 10:.3e} s)"
    else:
        src = (f"t_c/10, a tenth of the contact time t_c = {t_c:.3e} s at the impact speed "
               f"{float(info.get('impact_velocity', float('nan'))):.3g} m/s (T_R = {t_r:.3e} s)")
    msg = (f"{where}: dt={value:.3e} s exceeds the critical step {crit:.3e} s ({value / crit:.3g} x), "
           f"which is {src}; above it the contacts are resolved in too few steps and the results go wrong "
           f"(docs/reliability.md: 6 % error in the restitution at 1.4 x, 25 % at 2.8 x). Use dt='auto' or a "
           f"smaller dt, or accept it with guards={{'dt': 'warn'}} (study file: [simulation] guards = "
           f"{{ dt = \"warn\" }})")
    if mode == "error":
        raise ValueError(msg)
    warnings.warn(msg, RunGuardWarning, stacklevel=4)
    return True
