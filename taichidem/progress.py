"""Progress of long jobs: one reporter for ``Simulation.run``, the spreading studies and the command line.

A :class:`Progress` follows simulated time towards a total [s]. It is told of each block boundary
(:meth:`Progress.update` with the Simulation) and shows

* a bar (tqdm: a text bar on a terminal, trimmed to its width; in a notebook a widget when ipywidgets is
  installed, else the text bar) when the stream is a terminal or the code runs in a notebook;
* plain timestamped lines otherwise (a batch job, a pipe): one every ``interval`` seconds [s] of wall
  time or every ``percent`` per cent of the total, whichever comes first;
* nothing but the callback (``mode="off"`` with ``callback=f``): ``f(info)`` with a :class:`ProgressInfo`.

Each line gives the simulated time and its total [s], the step, the steps per second and one ETA. The
rate and the ETA are measured from the end of the first block on: the first block compiles the kernels
(seconds to minutes), and counting it would make the first ETA hours long.

In the library progress is off unless asked for (``Simulation.run(..., progress=True)``, a callable or a
:class:`Progress`); the command line turns it on. Lines and bar go to ``sys.stderr`` (results go to stdout).
"""
from __future__ import annotations

import io
import math
import os
import sys
import time
from dataclasses import dataclass

__all__ = ["Progress", "ProgressInfo", "resolve", "format_duration", "in_notebook"]

MODES = ("auto", "bar", "plain", "off")


def format_duration(s: float) -> str:
    """``H:MM:SS`` of ``s`` seconds; ``"?"`` when unknown (NaN, infinite or negative)."""
    if not (isinstance(s, (int, float)) and math.isfinite(s)) or s < 0:
        return "?"
    s = int(round(s))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"


def in_notebook() -> bool:
    """True inside a Jupyter kernel (IPython's ZMQ shell)."""
    ip = sys.modules.get("IPython")
    if ip is None or "ipykernel" not in sys.modules:
        return False
    try:
        shell = ip.get_ipython()
    except Exception:  # noqa: BLE001 -- any failure means: not a notebook
        return False
    # a Jupyter kernel's shell holds its kernel; a terminal IPython shell has none
    return shell is not None and getattr(shell, "kernel", None) is not None


@dataclass
class ProgressInfo:
    """One progress report: ``time`` and ``total_time`` [s] simulated, ``step``, ``fraction`` [-] of the
    total done, ``steps_per_s`` [1/s] and ``eta`` [s] (NaN until measured: after the first block),
    ``elapsed`` [s] of wall time since the start, ``phase`` (a label such as ``"layer 1/2: spread"``)."""
    time: float
    total_time: float
    step: int
    fraction: float
    steps_per_s: float
    eta: float
    elapsed: float
    phase: str


class Progress:
    """Progress towards ``total_time`` [s] of simulated time, from ``start_time`` [s].

    Parameters (keyword-only besides ``total_time``)
    ----------
    desc: short label at the start of each line (e.g. ``"run"``, ``"demo"``).
    mode: ``"auto"`` (bar on a terminal or in a notebook, plain lines otherwise), ``"bar"``, ``"plain"``
        or ``"off"`` (only the callback).
    interval: seconds [s] of wall time between plain lines (> 0).
    percent: a plain line also every ``percent`` per cent of the total (> 0; 0 < percent ≤ 100).
    stream: where lines and bar go (default ``sys.stderr``).
    callback: called as ``callback(info)`` with a :class:`ProgressInfo` at every update.
    """

    def __init__(self, total_time: float, *, start_time: float = 0.0, desc: str = "taichidem", mode: str = "auto",
                 interval: float = 10.0, percent: float = 5.0, stream=None, callback=None):
        for name, v in (("total_time", total_time), ("start_time", start_time)):
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"Progress: {name}={v!r} [s] must be a finite number")
        if mode not in MODES:
            raise ValueError(f"Progress: mode={mode!r} must be one of {MODES}")
        if not (isinstance(interval, (int, float)) and interval > 0):
            raise ValueError(f"Progress: interval={interval!r} [s] must be > 0")
        if not (isinstance(percent, (int, float)) and 0 < percent <= 100):
            raise ValueError(f"Progress: percent={percent!r} [%] must be in (0, 100]")
        if callback is not None and not callable(callback):
            raise ValueError(f"Progress: callback={callback!r} is not callable")
        self.total_time, self.start_time = float(total_time), float(start_time)
        self.desc, self.interval, self.percent = desc, float(interval), float(percent)
        self.stream = stream if stream is not None else sys.stderr
        self.callback = callback
        self.phase = ""
        if mode == "auto":
            tty = getattr(self.stream, "isatty", lambda: False)()
            mode = "bar" if (tty or in_notebook()) else "plain"
        self.mode = mode
        self.t_start = time.perf_counter()
        self._ref = None                  # (wall, step, sim time) at the end of the first block
        self._last_line = -math.inf       # wall time of the last plain line
        self._last_pct = -math.inf        # percentage of the last plain line
        self._last_step = None            # step of the last plain line (never two lines for one step)
        self._bar = None
        self._last_draw = -math.inf
        self._drawn_step = None           # step of the state the bar shows
        self._closed = False
        self.last: ProgressInfo | None = None

    # ------------------------------------------------------------------ reporting
    def set_phase(self, phase: str) -> None:
        """Label of what runs now (shown on the next line)."""
        self.phase = str(phase)

    def info(self, step: int, sim_time: float) -> ProgressInfo:
        """The :class:`ProgressInfo` at ``step`` and simulated time ``sim_time`` [s] (now)."""
        now = time.perf_counter()
        span = self.total_time - self.start_time
        frac = 1.0 if span <= 0 else min(max((sim_time - self.start_time) / span, 0.0), 1.0)
        rate = eta = float("nan")
        if self._ref is not None:
            w0, s0, t0 = self._ref
            el = now - w0
            if el > 0 and step > s0:
                rate = (step - s0) / el
                sim_rate = (sim_time - t0) / el             # simulated seconds per wall second
                eta = max(self.total_time - sim_time, 0.0) / sim_rate if sim_rate > 0 else float("nan")
        return ProgressInfo(time=float(sim_time), total_time=self.total_time, step=int(step), fraction=frac,
                            steps_per_s=rate, eta=eta, elapsed=now - self.t_start, phase=self.phase)

    def update(self, sim, *, force: bool = False) -> ProgressInfo:
        """Report the state of ``sim`` (anything with ``step`` and ``time`` [s]) at a block boundary."""
        return self.update_to(int(sim.step), float(sim.time), force=force)

    def update_to(self, step: int, sim_time: float, *, force: bool = False) -> ProgressInfo:
        """As :meth:`update`, from a step and a simulated time [s]."""
        inf = self.info(step, sim_time)
        if self._ref is None:
            # the first report closes the first block (compilation): rates are measured from here on
            self._ref = (time.perf_counter(), int(step), float(sim_time))
        self.last = inf
        if self.callback is not None:
            self.callback(inf)
        if self.mode == "plain":
            now = time.perf_counter()
            pct = 100.0 * inf.fraction
            due = now - self._last_line >= self.interval or pct - self._last_pct >= self.percent
            if (due or force) and inf.step != self._last_step:
                self._write(self.line(inf, stamp=True))
                self._last_line, self._last_pct, self._last_step = now, pct, inf.step
        elif self.mode == "bar":
            now = time.perf_counter()
            if force or self._bar is None or now - self._last_draw >= 0.1 or inf.fraction >= 1.0:
                self._draw(inf)            # at most ten redraws a second (short blocks report often)
                self._last_draw = now
        return inf

    def line(self, inf: ProgressInfo, *, stamp: bool = False) -> str:
        """One plain progress line."""
        head = time.strftime("%H:%M:%S ") if stamp else ""
        ph = f" {inf.phase}:" if inf.phase else ""
        rate = "?" if math.isnan(inf.steps_per_s) else f"{inf.steps_per_s:.0f}"
        return (f"{head}{self.desc}:{ph} {100 * inf.fraction:5.1f} %  t = {inf.time:.4e} / {inf.total_time:.4e} s  "
                f"step {inf.step}  {rate} steps/s  elapsed {format_duration(inf.elapsed)}  "
                f"ETA {format_duration(inf.eta)}")

    def _write(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def _columns(self) -> int:
        """Width of the bar's line: the stream's terminal, else ``COLUMNS``, else 80."""
        try:
            return os.get_terminal_size(self.stream.fileno()).columns
        except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
            pass
        try:
            return max(20, int(os.environ.get("COLUMNS", "80")))
        except ValueError:
            return 80

    @staticmethod
    def _widget() -> bool:
        """A notebook widget bar (in a Jupyter kernel with ipywidgets installed); else a text bar."""
        if not in_notebook():
            return False
        import importlib.util
        return importlib.util.find_spec("ipywidgets") is not None

    def _draw(self, inf: ProgressInfo) -> None:
        # the bar's own rate and remaining time are not shown (they would count the compilation): the
        # line carries ours, so there is one ETA; tqdm trims the line to ``ncols`` (the terminal's width)
        widget = self._widget()
        rate = "?" if math.isnan(inf.steps_per_s) else f"{inf.steps_per_s:.0f}"
        stats = f"t={inf.time:.2e}/{inf.total_time:.2e} s {rate} st/s ETA {format_duration(inf.eta)}"
        fmt = "{desc} {percentage:3.0f}%|{bar}| " + stats
        desc = inf.phase or self.desc
        ncols = None if widget else self._columns()
        if self._bar is None:
            try:
                if widget:
                    from tqdm.notebook import tqdm
                else:
                    from tqdm.std import tqdm
            except ImportError:           # pragma: no cover - tqdm is a dependency
                self.mode = "plain"
                self._write(self.line(inf, stamp=True))
                return
            self._bar = tqdm(total=1000, initial=int(round(1000 * inf.fraction)), file=self.stream, leave=True,
                             mininterval=0.2, ncols=ncols, bar_format=fmt, desc=desc,
                             nrows=None if widget else 24)   # one bar: a terminal that reports 0 rows hid it
            self._drawn_step = inf.step
            return
        self._bar.bar_format = fmt
        self._bar.set_description_str(desc, refresh=False)
        if ncols is not None:
            self._bar.ncols = ncols
        self._bar.n = int(round(1000 * inf.fraction))
        self._bar.refresh()
        self._drawn_step = inf.step

    def finish(self, sim=None) -> None:
        """Show the final state now (``sim``: its last state), also when the last update was not shown
        (throttled); a state already shown is not shown again. The reporter stays open."""
        if sim is not None and (self.last is None or self.last.step != int(sim.step)):
            self.update(sim, force=True)
        if self.last is None:
            return
        if self.mode == "plain" and self._last_step != self.last.step:
            self._write(self.line(self.last, stamp=True))
            self._last_step = self.last.step
        elif self.mode == "bar" and self._bar is not None and self._drawn_step != self.last.step:
            self._draw(self.last)

    def close(self, sim=None) -> None:
        """:meth:`finish`, then close the bar. Idempotent."""
        if self._closed:
            return
        self.finish(sim)
        if self._bar is not None:
            self._bar.close()
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def resolve(progress, *, total_time: float, start_time: float, desc: str):
    """What a ``progress=`` argument asks for: ``(reporter, owned)``.

    ``None``/``False``: ``(None, False)``; ``True``: a new :class:`Progress` (``owned``: the caller closes
    it); a :class:`Progress`: itself (not owned); a callable: a new silent :class:`Progress` calling it with
    each :class:`ProgressInfo` (owned). Anything else raises ``ValueError``."""
    if progress is None or progress is False:
        return None, False
    if isinstance(progress, Progress):
        return progress, False
    if progress is True:
        return Progress(total_time, start_time=start_time, desc=desc), True
    if callable(progress):
        return Progress(total_time, start_time=start_time, desc=desc, mode="off", callback=progress), True
    raise ValueError(f"{desc}: progress={progress!r} must be True, False, None, a callable or a taichidem.progress.Progress")
