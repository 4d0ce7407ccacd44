"""Calibration of contact parameters against measured bulk targets, on the sweep machinery.

A calibration file is TOML::

    [calibration]
    name = "packing-friction"
    base = "pour_packing.toml"        # a `taichidem run` config of the virtual test (or a [base] table)
    out = "runs/packing-friction"
    realisations = 3                  # powder realisations at every evaluated point (same seeds everywhere)
    summary = "bed"                   # "bed": packing_fraction, ...; "heap": repose_angle, ...
    grid_points = 4                   # coarse grid: points per parameter (bounds included)
    refine = 4                        # evaluations of the bounded optimiser after the grid (0: grid only)

    [parameters]                      # dotted config keys and their bounds
    "materials.powder.friction" = [0.05, 0.8]

    [targets]                         # measured values of summary metrics (SI, angles in deg)
    packing_fraction = 0.58           # or {value = 0.58, sigma = 0.005}

    [executor.local]
    parallel = 2

The search: the coarse grid (every point with all realisations), then a bounded optimiser (scipy's
bounded Brent search in one parameter, Powell with bounds in several) started in the cell of the best
grid point, each evaluation being ``realisations`` cases. The objective is the sum over targets of
((mean - target) / s)^2, s the target's sigma or else the realisation scatter (pooled standard
deviation over the grid). All realisations share their seeds at every point (common random numbers),
so the differences between points are not masked by the powder realisation.

The uncertainty: the local sensitivity S = d mean / d parameter (least squares over the grid cell
around the optimum) turns the realisation scatter of the targets (their standard deviation over
realisations, pooled over every evaluated point) into the parameter's: the standard deviation of the
value one realisation alone would give (linearised). The values the realisations of the optimum give
one by one, p_k = p* + S⁺ (target - m_k(p*)), are reported too. A parameter whose effect over its bounds on
every target stays within two realisation standard deviations is reported as not determined by the
targets (a warning, not an error).
"""
from __future__ import annotations

import copy
import json
import math
import os
import warnings

import numpy as np

from .case import write_json
from .study import Sweep, SweepError, _read, _suggest

__all__ = ["Calibration", "CalibrationResult", "InsensitiveParameterWarning", "load_calibration",
           "calibrate", "calibrate_file", "synthetic_target", "analyse"]

_KEYS = {"name", "base", "out", "realisations", "summary", "grid_points", "refine", "description"}


class InsensitiveParameterWarning(UserWarning):
    """A calibrated parameter changes no target by more than the realisation scatter."""


class Calibration:
    """A parsed calibration file: ``base`` config, ``parameters`` (key -> (lo, hi)), ``targets``
    (metric -> (value, sigma or None)), ``realisations``, ``grid_points``, ``refine``, ``out``."""

    def __init__(self, raw: dict, *, path: str | None = None):
        self.path = os.path.abspath(path) if path else None
        where = os.path.basename(path) if path else "calibration"
        here = os.path.dirname(self.path) if self.path else os.getcwd()
        for k in raw:
            if k not in ("calibration", "base", "parameters", "targets", "executor"):
                raise SweepError(f"{where}: unknown section [{k}]"
                                 f"{_suggest(k, ('calibration', 'base', 'parameters', 'targets', 'executor'))}")
        c = raw.get("calibration", {})
        for k in c:
            if k not in _KEYS:
                raise SweepError(f"{where}: calibration.{k}: unknown key{_suggest(k, _KEYS)}; known keys: {sorted(_KEYS)}")
        self.name = str(c.get("name", "calibration"))
        sw = {"name": self.name, "out": c.get("out", os.path.join("calibrations", self.name)),
              "realisations": c.get("realisations", 3), "summary": c.get("summary", "bed")}
        if "base" in c:
            sw["base"] = c["base"]
        self._sweep_raw = {"sweep": sw}
        if "base" in raw:
            self._sweep_raw["base"] = raw["base"]
        if "executor" in raw:
            self._sweep_raw["executor"] = raw["executor"]
        probe = Sweep(copy.deepcopy(self._sweep_raw), path=path)     # validates base, out, realisations
        self.base, self.out, self.realisations, self.summary = probe.base, probe.out, probe.realisations, probe.summary
        self.local = probe.local
        for key, n, lo in (("grid_points", 3, 2), ("refine", 4, 0)):
            v = c.get(key, n)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise SweepError(f"{where}: calibration.{key}: {v!r} must be an integer >= {lo}")
            setattr(self, key, v)
        params = raw.get("parameters", {})
        if not isinstance(params, dict) or not params:
            raise SweepError(f"{where}: [parameters]: give at least one \"dotted.key\" = [lo, hi]")
        self.parameters = {}
        for k, b in params.items():
            if (not isinstance(b, list) or len(b) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                                 for x in b) or not (math.isfinite(b[0]) and math.isfinite(b[1]))
                    or not b[0] < b[1]):
                raise SweepError(f"{where}: parameters.{k}: {b!r} must be bounds [lo, hi] (SI numbers, lo < hi)")
            self.parameters[k] = (float(b[0]), float(b[1]))
        tg = raw.get("targets", {})
        if not isinstance(tg, dict) or not tg:
            raise SweepError(f"{where}: [targets]: give at least one metric = measured value")
        from .summary import METRICS
        self.targets = {}
        for k, v in tg.items():
            if k not in METRICS[self.summary]:
                raise SweepError(f"{where}: targets.{k}: not a metric of summary {self.summary!r}"
                                 f"{_suggest(k, METRICS[self.summary])}; metrics: {sorted(METRICS[self.summary])}")
            sigma = None
            if isinstance(v, dict):
                sigma = v.get("sigma")
                v = v.get("value")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise SweepError(f"{where}: targets.{k}: {v!r} must be a finite number (the measured value, SI; deg for angles)")
            if sigma is not None and (isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not sigma > 0):
                raise SweepError(f"{where}: targets.{k}.sigma: {sigma!r} must be a positive number")
            self.targets[k] = (float(v), None if sigma is None else float(sigma))
        self.where = where

    def sweep(self, points: list[dict], tag: str) -> Sweep:
        """A sweep of explicit ``points`` (parameter key -> value) with this calibration's realisations."""
        raw = copy.deepcopy(self._sweep_raw)
        raw["sweep"]["name"] = f"{self.name}-{tag}"
        raw["cases"] = [dict(p) for p in points]
        if "base" in raw["sweep"]:
            bp = raw["sweep"].pop("base")
            raw["base"] = _read(bp if os.path.isabs(bp) else os.path.join(os.path.dirname(self.path or "."), bp))
        return Sweep(raw, path=self.path)


class CalibrationResult:
    """``values`` (parameter -> fitted value), ``uncertainty`` (parameter -> standard deviation over
    realisations, from the pooled scatter), ``per_realisation`` (parameter -> the values each
    realisation of the optimum alone gives),
    ``sensitivity`` (target -> parameter -> d mean / d parameter), ``scatter`` (target -> realisation
    standard deviation), ``evaluations`` (every point evaluated: its values, target means and stds,
    objective), ``warnings`` (sentences), ``prediction`` (target -> mean at the fitted values)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def as_dict(self):
        return dict(self.__dict__)

    def lines(self) -> list[str]:
        out = [f"calibration {self.name}: {len(self.evaluations)} points evaluated "
               f"({self.realisations} realisations each)"]
        for k, v in self.values.items():
            out.append(f"  {k} = {v:.6g} ± {self.uncertainty[k]:.2g} (1 s.d. over realisations)")
        for t, (val, _) in self.targets.items():
            out.append(f"  {t}: target {val:.6g}, model {self.prediction[t]:.6g} ± {self.scatter[t]:.2g}")
        out += [f"  warning: {w}" for w in self.warnings]
        return out


def _round(v, lo, hi):
    """A proposal rounded to 1/1000 of its range (near repeats reuse the same cases)."""
    step = (hi - lo) / 1000.0
    return float(round(round((v - lo) / step) * step + lo, 12))


def _evaluate(cal: Calibration, points, tag, *, parallel=None, echo=print):
    """Run the cases of ``points`` and return, per point, {metric: array over realisations}."""
    from .collect import load_rows
    from .executors import run_local
    sw = cal.sweep(points, tag)
    rep = run_local(sw, parallel=parallel, echo=echo)
    if rep.failed:
        raise SweepError(f"calibration {cal.name}: {len(rep.failed)} case(s) failed: "
                         + "; ".join(f"case-{c}: {rep.logs.get(c)}" for c in rep.failed))
    rows, _, _ = load_rows(sw.out)
    by = {}
    wanted = {c.id for c in sw.cases}
    for r in rows:
        if r["id"] in wanted and r["status"] == "done":
            by.setdefault(json.dumps(r["point"], sort_keys=True), []).append(r)
    out = []
    for p in points:
        rs = sorted(by.get(json.dumps(p, sort_keys=True), []), key=lambda r: r["realisation"])
        out.append({t: np.array([float(r["metrics"][t]) for r in rs]) for t in cal.targets})
    return out


def calibrate(cal: Calibration, *, parallel: int | None = None, echo=print, evaluate=None) -> CalibrationResult:
    """Run the calibration ``cal`` (coarse grid, then the bounded optimiser) on this machine and write
    OUT/calibration.json. ``evaluate(points, tag)`` -> per point {metric: values over realisations}
    replaces the simulations (default: the virtual test, one case per realisation, in ``cal.out``)."""
    import itertools

    from scipy import optimize
    if evaluate is None:
        def evaluate(points, tag):
            return _evaluate(cal, points, tag, parallel=parallel, echo=echo)
    keys = list(cal.parameters)
    lohi = np.array([cal.parameters[k] for k in keys])
    axes = [np.linspace(lo, hi, cal.grid_points) for lo, hi in lohi]
    grid = [dict(zip(keys, (float(x) for x in combo))) for combo in itertools.product(*axes)]
    evals = []
    echo(f"calibration {cal.name}: coarse grid of {len(grid)} points x {cal.realisations} realisations")
    for p, v in zip(grid, evaluate(grid, "grid")):
        evals.append({"point": p, "values": {t: np.asarray(v[t], float) for t in cal.targets}})
    scatter = _scatter(evals, cal.targets)
    scale = {}
    for t, (val, sig) in cal.targets.items():
        s = sig if sig is not None else scatter[t]
        scale[t] = s if s and math.isfinite(s) and s > 0 else max(abs(val) * 1e-3, 1e-12)

    def objective(vals):
        if not all(vals[t].size and np.all(np.isfinite(vals[t])) for t in cal.targets):
            return float("inf")              # the virtual test gave no value there (e.g. no heap to fit)
        return float(sum(((vals[t].mean() - cal.targets[t][0]) / scale[t]) ** 2 for t in cal.targets))

    for e in evals:
        e["objective"] = objective(e["values"])
    best = min(evals, key=lambda e: e["objective"])
    if not math.isfinite(best["objective"]):
        raise SweepError(f"calibration {cal.name}: the virtual test gave no finite value of "
                         f"{', '.join(cal.targets)} at any grid point (see the cases in {cal.out})")
    # bounded optimiser in the grid cell around the best grid point
    x_best = np.array([best["point"][k] for k in keys])
    h = (lohi[:, 1] - lohi[:, 0]) / (cal.grid_points - 1)
    cell = np.stack([np.maximum(lohi[:, 0], x_best - h), np.minimum(lohi[:, 1], x_best + h)], axis=1)
    n_opt = {"n": 0}

    def f(x):
        x = np.atleast_1d(x)
        p = {k: _round(float(v), lo, hi) for k, v, (lo, hi) in zip(keys, x, lohi)}
        for e in evals:
            if e["point"] == p:
                return e["objective"]
        if n_opt["n"] >= cal.refine:
            return best["objective"] + 1.0         # budget spent: the optimiser stops on the evaluated points
        n_opt["n"] += 1
        v = evaluate([p], "refine")[0]
        v = {t: np.asarray(v[t], float) for t in cal.targets}
        evals.append({"point": p, "values": v, "objective": objective(v)})
        return evals[-1]["objective"]

    if cal.refine > 0:
        echo(f"calibration {cal.name}: bounded optimiser in {dict(zip(keys, cell.tolist()))}, "
             f"at most {cal.refine} evaluations")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            if len(keys) == 1:
                optimize.minimize_scalar(f, bounds=tuple(cell[0]), method="bounded",
                                         options={"maxiter": cal.refine, "xatol": float(h[0]) / 100.0})
            else:
                optimize.minimize(f, x0=x_best, method="Powell", bounds=[tuple(c) for c in cell],
                                  options={"maxfev": cal.refine, "xtol": 0.01})
    res = analyse(cal, evals, cell=cell, scale=scale)
    res.optimiser_evaluations = n_opt["n"]
    os.makedirs(cal.out, exist_ok=True)
    write_json(os.path.join(cal.out, "calibration.json"), res.as_dict())
    return res


def _scatter(evals, targets) -> dict:
    """Pooled realisation standard deviation of each target over the evaluated points."""
    out = {}
    for t in targets:
        devs = [v - v.mean() for v in (e["values"][t][np.isfinite(e["values"][t])] for e in evals) if v.size > 1]
        dof = sum(d.size - 1 for d in devs)
        out[t] = float(math.sqrt(sum(float(np.sum(d * d)) for d in devs) / dof)) if dof > 0 else float("nan")
    return out


def analyse(cal: Calibration, evals: list, *, cell=None, scale=None) -> CalibrationResult:
    """The fitted values, their uncertainty over realisations and the insensitivity warnings from the
    evaluated points ``evals`` (each {"point": {key: value}, "values": {metric: array over realisations},
    "objective": float}); ``cell`` ((n, 2) bounds) selects the points of the local sensitivity fit."""
    keys = list(cal.parameters)
    lohi = np.array([cal.parameters[k] for k in keys])
    scatter = _scatter(evals, cal.targets)
    if scale is None:
        scale = {t: (sig or scatter[t] or 1.0) for t, (_, sig) in cal.targets.items()}
    best = min(evals, key=lambda e: e["objective"])
    x_star = np.array([best["point"][k] for k in keys])
    if cell is None:
        cell = lohi
    usable = [e for e in evals if math.isfinite(e["objective"])]
    near = [e for e in usable if all(cell[j][0] - 1e-12 <= e["point"][k] <= cell[j][1] + 1e-12
                                     for j, k in enumerate(keys))]
    if len(near) < len(keys) + 1:
        near = usable
    X = np.array([[1.0] + [e["point"][k] for k in keys] for e in near])
    sens = {}
    S = np.zeros((len(cal.targets), len(keys)))
    for i, t in enumerate(cal.targets):
        y = np.array([e["values"][t].mean() for e in near])
        coef = np.linalg.lstsq(X, y, rcond=None)[0]
        S[i] = coef[1:]
        sens[t] = {k: float(c) for k, c in zip(keys, coef[1:])}
    # per-realisation values (linearised), residuals weighted by their scales
    W = np.diag([1.0 / scale[t] for t in cal.targets])
    R = np.array([best["values"][t] for t in cal.targets])             # targets x realisations
    tv = np.array([cal.targets[t][0] for t in cal.targets])[:, None]
    dp = np.linalg.lstsq(W @ S, W @ (tv - R), rcond=None)[0] if np.any(S) else np.zeros((len(keys), R.shape[1]))
    pk = np.clip(x_star[:, None] + dp, lohi[:, :1], lohi[:, 1:])
    per = {k: pk[j].tolist() for j, k in enumerate(keys)}
    # uncertainty: the realisation scatter (pooled over every evaluated point: a better estimate than the
    # few realisations of the optimum alone) propagated through the weighted local sensitivity J = W S:
    # Cov = J+ (W Sigma W) J+^T with Sigma = diag(scatter^2)
    J = W @ S
    sig = np.array([scatter[t] if math.isfinite(scatter[t]) else scale[t] for t in cal.targets])
    Jp = np.linalg.pinv(J)
    cov = Jp @ np.diag((sig / np.array([scale[t] for t in cal.targets])) ** 2) @ Jp.T
    unc = {k: (float(np.sqrt(cov[j, j])) if np.any(S[:, j]) else float("inf")) for j, k in enumerate(keys)}
    # insensitivity: the effect over the bounds against two realisation standard deviations
    warns = []
    for j, k in enumerate(keys):
        effects = {t: abs(S[i, j]) * (lohi[j, 1] - lohi[j, 0]) for i, t in enumerate(cal.targets)}
        if all(not (eff > 2.0 * scatter[t]) for t, eff in effects.items()):
            msg = (f"the targets are insensitive to {k}: over [{lohi[j, 0]:g}, {lohi[j, 1]:g}] "
                   + ", ".join(f"{t} changes by {eff:.3g} (realisation scatter {scatter[t]:.3g})"
                               for t, eff in effects.items())
                   + f"; the fitted {k} is not determined by these targets")
            warns.append(msg)
            warnings.warn(msg, InsensitiveParameterWarning, stacklevel=3)
    return CalibrationResult(
        name=cal.name, realisations=cal.realisations, targets=cal.targets,
        values={k: float(v) for k, v in zip(keys, x_star)}, uncertainty=unc, per_realisation=per,
        sensitivity=sens, scatter=scatter,
        prediction={t: float(best["values"][t].mean()) for t in cal.targets},
        evaluations=[{"point": e["point"], "objective": e["objective"],
                      **{f"{t}_mean": float(e["values"][t].mean()) for t in cal.targets},
                      **{f"{t}_values": e["values"][t].tolist() for t in cal.targets}} for e in evals],
        optimiser_evaluations=0, warnings=warns)


def load_calibration(path) -> Calibration:
    """Read and validate a calibration file (TOML)."""
    path = os.fspath(path)
    return Calibration(_read(path), path=path)


def calibrate_file(path, *, parallel: int | None = None, echo=print) -> CalibrationResult:
    """``taichidem calibrate PATH``: load, run, write OUT/calibration.json."""
    return calibrate(load_calibration(path), parallel=parallel, echo=echo)


def synthetic_target(cal: Calibration, values: dict, *, seed0: int = 1000, realisations: int | None = None,
                     parallel: int | None = None, echo=print) -> dict:
    """Targets made by the simulator itself: the mean of each target metric at the known parameter
    ``values``, over ``realisations`` powder realisations with seeds seed0, seed0 + 1, ... (not those of
    the calibration). Returns {metric: (mean, standard deviation)}."""
    from .collect import load_rows
    from .executors import run_local
    raw = copy.deepcopy(cal._sweep_raw)
    if "base" in raw["sweep"]:
        bp = raw["sweep"].pop("base")
        raw["base"] = _read(bp if os.path.isabs(bp) else os.path.join(os.path.dirname(cal.path or "."), bp))
    raw["base"].setdefault("study", {})["seed"] = int(seed0)
    raw["sweep"]["name"] = f"{cal.name}-target"
    raw["sweep"]["out"] = os.path.join(cal.out, "target")
    if realisations is not None:
        raw["sweep"]["realisations"] = int(realisations)
    raw["cases"] = [dict(values)]
    sw = Sweep(raw, path=cal.path)
    rep = run_local(sw, parallel=parallel, echo=echo)
    if rep.failed:
        raise SweepError(f"synthetic target: case(s) failed: {[rep.logs.get(c) for c in rep.failed]}")
    rows, _, _ = load_rows(sw.out)
    out = {}
    for t in cal.targets:
        v = np.array([float(r["metrics"][t]) for r in rows if r["status"] == "done"])
        out[t] = (float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else float("nan"))
    return out
