"""Sweep files: a base ``taichidem run`` config and the axes of a parameter study.

A sweep file is TOML::

    [sweep]
    name = "friction-study"
    base = "../configs/box_settle.toml"   # any `taichidem run` config (relative to this file), or a [base] table
    out = "runs/friction-study"           # directory of the case directories (relative to this file)
    realisations = 3                      # powder realisations: study.seed = seed0, seed0 + 1, ...
    checkpoint_every = 500                # [steps] checkpoint interval of every case (resume after a kill)
    summary = "bed"                       # which summary each case writes (see taichidem.sweep.summary)

    [grid]                                # the full product of these lists (dotted config keys)
    "materials.steel.friction" = [0.2, 0.5]
    "scene.fill_height" = ["0.4 mm", "0.5 mm"]

    [[cases]]                             # explicit cases, added to the grid points
    "materials.steel.friction" = 0.8

    [executor.local]                      # `taichidem sweep STUDY.toml` (default executor)
    parallel = 2                          # cases at a time (default: one per core, or one per GPU)

    [executor.slurm]                      # `taichidem sweep STUDY.toml --executor slurm`
    partition = "gpu"
    time = "30 min"
    gpus_per_task = 1
    cpus_per_task = 8

Every point (grid point or explicit case) runs ``realisations`` times with ``study.seed`` = the base
seed + k. A case is the pair (overrides, seed); its directory is named by a short hash of its overrides
(seed included), so the same case always lands in the same directory whatever the other axes are.
"""
from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import math
import os

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from ..app.config import ConfigError, _set, load_config, parse_quantity

__all__ = ["SweepError", "Case", "Sweep", "load_sweep", "case_hash", "dump_toml"]


class SweepError(ConfigError):
    """A sweep file that cannot be used (the message names the file, the key and the value)."""


_SWEEP_KEYS = {"name", "base", "out", "realisations", "checkpoint_every", "summary", "seed_key", "description"}
_LOCAL_KEYS = {"parallel", "threads_per_case", "gpus", "arch", "timeout"}
_SLURM_KEYS = {"partition", "account", "qos", "time", "gpus_per_task", "cpus_per_task", "mem", "array_parallelism",
               "constraint", "requeue", "extra", "folder", "arch"}


def _suggest(key, known):
    near = difflib.get_close_matches(key, sorted(known), n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


def _canon(value):
    """A JSON-stable form of an override value (floats repr'd exactly, tables sorted)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def case_hash(overrides: dict) -> str:
    """Ten hex digits of the SHA-1 of the overrides (dotted key -> value), order-independent."""
    text = _canon({k: overrides[k] for k in sorted(overrides)})
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def _quantity(v, key) -> float:
    try:
        return parse_quantity(v, "time", key)
    except ConfigError as e:
        raise SweepError(f"{e} (a time limit: \"30 min\", \"2 h\", \"1:30:00\" or a time with a unit)") from None


def _time_limit(v, key) -> float:
    """A job time limit [s] from "30 min", "2 h", "1:30:00" (h:mm:ss) or a time with a unit ("90 s")."""
    if isinstance(v, str):
        t = v.strip()
        parts = t.split(":")
        if len(parts) in (2, 3) and all(p.strip().isdigit() for p in parts):
            secs = 0
            for p in parts if len(parts) == 3 else ["0"] + parts:
                secs = secs * 60 + int(p)
            out = float(secs)
        else:
            for unit, fac in (("min", 60.0), ("h", 3600.0)):
                if t.endswith(unit):
                    try:
                        out = float(t[: -len(unit)]) * fac
                    except ValueError:
                        raise SweepError(f"{key}: cannot read {v!r} as a time limit (e.g. \"30 min\", \"2 h\", "
                                         f"\"1:30:00\")") from None
                    break
            else:
                out = _quantity(v, key)
    else:
        out = _quantity(v, key)
    if not (math.isfinite(out) and out > 0):
        raise SweepError(f"{key}: {v!r} must be a positive time limit [s]")
    return out


class Case:
    """One run of a sweep: ``overrides`` (dotted key -> value, the seed included), its ``point``
    (the axis values without the seed), the realisation index ``k`` and its directory ``dir``."""

    def __init__(self, point: dict, seed_key: str, seed: int, k: int, root: str):
        self.point = dict(point)
        self.k, self.seed = int(k), int(seed)
        self.overrides = dict(point)
        self.overrides[seed_key] = self.seed
        self.id = case_hash(self.overrides)
        self.dir = os.path.join(root, f"case-{self.id}")

    def __repr__(self):
        return f"Case({self.id}, {self.point}, seed={self.seed})"


def _key(k) -> str:
    k = str(k)
    return k if k and all(ch.isalnum() and ch.isascii() or ch in "_-" for ch in k) else json.dumps(k)


def _toml_value(v, key):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x, key) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_toml_value(x, key)}" for k, x in v.items()) + "}"
    raise SweepError(f"{key}: cannot write {v!r} ({type(v).__name__}) to TOML")


def dump_toml(d: dict) -> str:
    """TOML text of a config dict (tables, arrays of tables, scalars, lists, inline tables); it reads
    back (``tomllib.loads``) to the same dict."""
    lines = []

    def table(t, prefix):
        scal = [(k, v) for k, v in t.items()
                if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
        for k, v in scal:
            lines.append(f"{_key(k)} = {_toml_value(v, prefix + str(k))}")
        for k, v in t.items():
            name = f"{prefix}{_key(k)}"
            if isinstance(v, dict):
                lines.append("")
                lines.append(f"[{name}]")
                table(v, name + ".")
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for x in v:
                    lines.append("")
                    lines.append(f"[[{name}]]")
                    table(x, name + ".")

    table(d, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def _read(path):
    with open(path, "rb") as fh:
        try:
            return tomllib.load(fh)
        except tomllib.TOMLDecodeError as e:
            raise SweepError(f"{path}: TOML syntax error: {e}") from None


def _flat_table(t, where):
    """A [grid] or [[cases]] table: dotted keys (quoted, or written as nested tables) -> values."""
    out = {}

    def walk(x, prefix):
        for k, v in x.items():
            key = f"{prefix}{k}"
            if isinstance(v, dict):
                walk(v, key + ".")
            else:
                out[key] = v
    if not isinstance(t, dict):
        raise SweepError(f"{where}: expected a table of dotted config keys, got {t!r}")
    walk(t, "")
    return out


class Sweep:
    """A parsed sweep file: ``base`` (the base config dict), ``cases`` (list of :class:`Case`),
    ``out`` (the directory of the case directories), executor options and the summary name."""

    def __init__(self, raw: dict, *, path: str | None = None):
        self.path = os.path.abspath(path) if path else None
        here = os.path.dirname(self.path) if self.path else os.getcwd()
        where = os.path.basename(path) if path else "sweep"
        for k in raw:
            if k not in ("sweep", "base", "grid", "cases", "executor"):
                raise SweepError(f"{where}: unknown section [{k}]{_suggest(k, ('sweep', 'base', 'grid', 'cases', 'executor'))}")
        sw = raw.get("sweep", {})
        for k in sw:
            if k not in _SWEEP_KEYS:
                raise SweepError(f"{where}: sweep.{k}: unknown key{_suggest(k, _SWEEP_KEYS)}; known keys: {sorted(_SWEEP_KEYS)}")
        self.name = str(sw.get("name", os.path.splitext(os.path.basename(path))[0] if path else "sweep"))
        # the base config: a path, or an inline [base] table
        if ("base" in sw) == ("base" in raw):
            raise SweepError(f"{where}: give the base config once: sweep.base = \"CONFIG.toml\" or a [base] table")
        if "base" in sw:
            bp = sw["base"]
            if not isinstance(bp, str):
                raise SweepError(f"{where}: sweep.base: expected a path to a `taichidem run` config, got {bp!r}")
            bp = bp if os.path.isabs(bp) else os.path.join(here, bp)
            if not os.path.exists(bp):
                raise SweepError(f"{where}: sweep.base: {bp} does not exist")
            self.base_path = os.path.abspath(bp)
            self.base = _read(bp)
        else:
            self.base_path = self.path
            self.base = copy.deepcopy(raw["base"])
        self.base_dir = os.path.dirname(self.base_path) if self.base_path else here
        out = sw.get("out", os.path.join("sweeps", self.name))
        if not isinstance(out, str):
            raise SweepError(f"{where}: sweep.out: expected a directory path, got {out!r}")
        self.out = os.path.abspath(out if os.path.isabs(out) else os.path.join(here, out))
        n = sw.get("realisations", 1)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SweepError(f"{where}: sweep.realisations: {n!r} must be an integer >= 1 (powder realisations per point)")
        self.realisations = n
        ce = sw.get("checkpoint_every", None)
        if ce is not None and (isinstance(ce, bool) or not isinstance(ce, int) or ce < 1):
            raise SweepError(f"{where}: sweep.checkpoint_every: {ce!r} must be an integer >= 1 [steps]")
        self.checkpoint_every = ce
        from .summary import SUMMARIES
        self.summary = sw.get("summary", "bed")
        if self.summary not in SUMMARIES:
            raise SweepError(f"{where}: sweep.summary: {self.summary!r} is not one of {sorted(SUMMARIES)}"
                             f"{_suggest(str(self.summary), SUMMARIES)}")
        self.seed_key = sw.get("seed_key", "study.seed")
        if "seed" in self.base.get("scene", {}) and self.seed_key == "study.seed":
            raise SweepError(f"{where}: the base config sets scene.seed = {self.base['scene']['seed']!r}, which fixes "
                             f"the powder realisation; remove it (realisations vary study.seed)")
        seed0 = self.base.get("study", {}).get("seed", 0)
        # axes
        grid = _flat_table(raw.get("grid", {}), f"{where}: [grid]")
        for k, v in grid.items():
            if not isinstance(v, list) or not v:
                raise SweepError(f"{where}: grid.{k}: expected a non-empty list of values, got {v!r}")
        cases = raw.get("cases", [])
        if not isinstance(cases, list):
            raise SweepError(f"{where}: cases: expected [[cases]] tables, got {cases!r}")
        explicit = [_flat_table(c, f"{where}: cases[{i}]") for i, c in enumerate(cases)]
        points = []
        if grid:
            keys = list(grid)
            points += [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]
        points += explicit
        if not points:
            points = [{}]
        for p in points:
            if self.seed_key in p:
                raise SweepError(f"{where}: {self.seed_key} is set by the realisations; use sweep.realisations instead")
        self.axes = list(dict.fromkeys(k for p in points for k in p))
        self.points = points
        self.cases = [Case(p, self.seed_key, seed0 + k, k, self.out) for p in points for k in range(n)]
        ids = [c.id for c in self.cases]
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise SweepError(f"{where}: two cases have the same overrides (case-{dup}); remove the duplicate point")
        ex = raw.get("executor", {})
        for k in ex:
            if k not in ("local", "slurm"):
                raise SweepError(f"{where}: executor.{k}: unknown executor{_suggest(k, ('local', 'slurm'))}")
        self.local = dict(ex.get("local", {}))
        self.slurm = dict(ex.get("slurm", {}))
        for name, tab, known in (("local", self.local, _LOCAL_KEYS), ("slurm", self.slurm, _SLURM_KEYS)):
            for k in tab:
                if k not in known:
                    raise SweepError(f"{where}: executor.{name}.{k}: unknown key{_suggest(k, known)}; "
                                     f"known keys: {sorted(known)}")
        if "time" in self.slurm:
            self.slurm["time"] = _time_limit(self.slurm["time"], f"{where}: executor.slurm.time")

    def resolved(self, case: Case) -> dict:
        """The config of ``case``: the base with its overrides, outputs in the case directory (run.h5,
        checkpoints/) and paths of the base made absolute."""
        raw = copy.deepcopy(self.base)
        for k, v in case.overrides.items():
            _set(raw, k, v)
        out = raw.setdefault("output", {})
        h = out.setdefault("hdf5", {})
        h["path"] = "run.h5"
        if "every_steps" not in h and "every_time" not in h:
            h["every_steps"] = 10 ** 9           # the initial and the last frame only
        c = out.setdefault("checkpoint", {})
        c["directory"] = "checkpoints"
        if self.checkpoint_every is not None:
            c["every_steps"] = self.checkpoint_every
        elif "every_steps" not in c:
            c["every_steps"] = 1000
        c.setdefault("keep", 2)
        return raw

    def check(self) -> None:
        """Validate every case's config (before anything runs): a bad value names the case."""
        for c in self.cases:
            try:
                load_config(self.resolved(c))
            except ConfigError as e:
                raise SweepError(f"{os.path.basename(self.path or 'sweep')}: case-{c.id} {c.point}: {e}") from None


def load_sweep(path) -> Sweep:
    """Read a sweep file (TOML) and validate its axes and executors (not yet the case configs:
    :meth:`Sweep.check`)."""
    path = os.fspath(path)
    return Sweep(_read(path), path=path)
