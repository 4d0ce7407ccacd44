"""``taichidem collect DIR``: the summaries of a sweep's cases in one table, and one figure per metric
and axis (mean over realisations with error bars of one standard deviation).

Writes ``DIR/cases.csv`` (one row per case: id, status, seed, realisation, the axis values as given and
in SI where they carry a unit, the metrics), ``DIR/points.csv`` (one row per point: the mean, standard
deviation and count of each metric over its realisations), ``cases.parquet`` when pyarrow is installed,
and ``DIR/figures/<metric>__<axis>.png``.
"""
from __future__ import annotations

import csv
import glob
import json
import math
import os
import re

import numpy as np

__all__ = ["collect", "axis_value", "load_rows", "point_table"]

_QRE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def axis_value(v):
    """An axis value as a number in SI when it is one (``"0.4 mm"`` -> 4e-4, ``0.3`` -> 0.3), else None."""
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        m = _QRE.match(v)
        if not m:
            return None
        from ..app.config import _UNIT_TO_DIM, ConfigError, parse_quantity
        unit = m.group(2)
        if not unit:
            return float(m.group(1))
        dim = _UNIT_TO_DIM.get(unit)
        if dim is None:
            return None
        try:
            return float(parse_quantity(v, dim, "axis"))
        except ConfigError:
            return None
    return None


#: Units of the summary metrics, for the figure labels.
METRIC_UNITS = {"surface_height": "m", "packing_fraction": "-", "kinetic_energy": "J", "max_speed": "m/s",
                "time_s": "s", "repose_angle": "deg", "repose_left": "deg", "repose_right": "deg",
                "heap_height": "m", "wall_time_s": "s"}


def axis_unit(v) -> str | None:
    """The SI unit of an axis value given with a unit (``"0.4 mm"`` -> ``"m"``), else None."""
    if not isinstance(v, str):
        return None
    m = _QRE.match(v)
    if not m or not m.group(2):
        return None
    from ..app.config import _SI, _UNIT_TO_DIM
    dim = _UNIT_TO_DIM.get(m.group(2))
    return _SI.get(dim) if dim else None


def _label(v):
    return v if isinstance(v, str) else json.dumps(v)


def load_rows(out_dir: str) -> tuple[list[dict], list[str], list[str]]:
    """(rows, axes, metric names) of the case directories under ``out_dir``."""
    rows, axes, metrics = [], [], []
    for cj in sorted(glob.glob(os.path.join(out_dir, "case-*", "case.json"))):
        d = os.path.dirname(cj)
        with open(cj) as fh:
            meta = json.load(fh)
        for a in meta.get("axes", list(meta["point"])):
            if a not in axes:
                axes.append(a)
        row = {"id": meta["id"], "status": "new", "seed": meta["seed"], "realisation": meta["k"],
               "point": meta["point"]}
        sp, fp = os.path.join(d, "summary.json"), os.path.join(d, "failed.json")
        if os.path.exists(sp):
            with open(sp) as fh:
                s = json.load(fh)
            row["status"] = "done"
            row["metrics"] = s["metrics"]
            row["wall_time_s"] = s.get("wall_time_s")
            row["resumed"] = bool(s.get("resumed_from"))
            for k, v in s["metrics"].items():
                if k not in metrics and isinstance(v, (int, float)) and not isinstance(v, bool):
                    metrics.append(k)
        elif os.path.exists(fp):
            row["status"] = "failed"
        else:
            from .case import latest_checkpoint
            row["status"] = "partial" if latest_checkpoint(d) else "new"
        rows.append(row)
    return rows, axes, metrics


def _flat(row, axes, metrics):
    out = {"id": row["id"], "status": row["status"], "seed": row["seed"], "realisation": row["realisation"]}
    for a in axes:
        v = row["point"].get(a)
        out[a] = "" if v is None else _label(v)
        if isinstance(v, str) and axis_value(v) is not None:
            out[a + " [SI]"] = axis_value(v)
    for m in metrics:
        out[m] = (row.get("metrics") or {}).get(m, "")
    out["wall_time_s"] = row.get("wall_time_s", "")
    out["resumed"] = row.get("resumed", "")
    return out


def point_table(rows, axes, metrics) -> list[dict]:
    """One dict per point (axis values): ``n`` finished realisations, ``<metric>_mean`` and
    ``<metric>_std`` (sample standard deviation, ddof = 1; NaN with one realisation)."""
    groups = {}
    for r in rows:
        key = json.dumps([r["point"].get(a) for a in axes])
        groups.setdefault(key, []).append(r)
    out = []
    for key, rs in groups.items():
        d = dict(zip(axes, json.loads(key)))
        ok = [r for r in rs if r["status"] == "done"]
        d["n"] = len(ok)
        for m in metrics:
            vals = np.array([float(r["metrics"].get(m, np.nan)) for r in ok], float)
            vals = vals[np.isfinite(vals)]
            d[m + "_mean"] = float(vals.mean()) if vals.size else float("nan")
            d[m + "_std"] = float(vals.std(ddof=1)) if vals.size > 1 else float("nan")
        out.append(d)
    return out


def _write_csv(path, dicts):
    keys = list(dict.fromkeys(k for d in dicts for k in d))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for d in dicts:
            w.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()})


def _safe(name):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _figures(out_dir, rows, axes, metrics) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    fig_dir = os.path.join(out_dir, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    done = [r for r in rows if r["status"] == "done"]
    for a in axes:
        others = [b for b in axes if b != a]
        for m in metrics:
            series = {}
            for r in done:
                xv = r["point"].get(a)
                if xv is None:
                    continue
                key = ", ".join(f"{b.split('.')[-1]}={_label(r['point'][b])}" for b in others if b in r["point"])
                series.setdefault(key, {}).setdefault(_label(xv), (xv, []))[1].append(float(r["metrics"].get(m, np.nan)))
            if not series:
                continue
            fig, ax = plt.subplots(figsize=(5.0, 3.6))
            numeric = all(axis_value(xv) is not None for s in series.values() for xv, _ in s.values())
            cats = list(dict.fromkeys(lab for s in series.values() for lab in s))
            for key, s in series.items():
                pts = []
                for lab, (xv, vals) in s.items():
                    v = np.asarray(vals, float)
                    v = v[np.isfinite(v)]
                    if not v.size:
                        continue
                    x = axis_value(xv) if numeric else cats.index(lab)
                    pts.append((x, v.mean(), v.std(ddof=1) if v.size > 1 else 0.0))
                pts.sort()
                if not pts:
                    continue
                xs, ys, es = zip(*pts)
                ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=key or None)
            if not numeric:
                ax.set_xticks(range(len(cats)))
                ax.set_xticklabels(cats)
            units = {axis_unit(xv) for s in series.values() for xv, _ in s.values()} - {None}
            ax.set_xlabel(a + (f" [{units.pop()}]" if numeric and len(units) == 1 else ""))
            ax.set_ylabel(m + (f" [{METRIC_UNITS[m]}]" if m in METRIC_UNITS else ""))
            ax.set_title(f"{m} vs {a.split('.')[-1]} (mean ± 1 s.d. over realisations)", fontsize=8)
            if any(k for k in series):
                ax.legend(fontsize=6)
            fig.tight_layout()
            p = os.path.join(fig_dir, f"{_safe(m)}__{_safe(a)}.png")
            fig.savefig(p, dpi=90)
            plt.close(fig)
            files.append(p)
    return files


def collect(out_dir: str, *, figures: bool = True) -> dict:
    """Gather the case summaries under ``out_dir`` (a sweep's ``out``) into tables and figures.

    Returns ``{"rows": [...], "points": [...], "files": [...], "axes": [...], "metrics": [...]}``."""
    if not os.path.isdir(out_dir):
        raise FileNotFoundError(f"taichidem collect: {out_dir} is not a directory")
    rows, axes, metrics = load_rows(out_dir)
    if not rows:
        raise FileNotFoundError(f"taichidem collect: no case directories (case-*/case.json) under {out_dir}")
    flat = [_flat(r, axes, metrics) for r in rows]
    files = []
    p = os.path.join(out_dir, "cases.csv")
    _write_csv(p, flat)
    files.append(p)
    pts = point_table(rows, axes, metrics)
    p = os.path.join(out_dir, "points.csv")
    _write_csv(p, [{k: (_label(v) if k in axes else v) for k, v in d.items()} for d in pts])
    files.append(p)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pass
    else:
        cols = list(dict.fromkeys(k for d in flat for k in d))
        table = pa.table({k: [None if d.get(k, "") == "" else d.get(k) for d in flat] for k in cols})
        p = os.path.join(out_dir, "cases.parquet")
        pq.write_table(table, p)
        files.append(p)
    if figures and metrics:
        files += _figures(out_dir, rows, axes, metrics)
    return {"rows": rows, "points": pts, "files": files, "axes": axes, "metrics": metrics}
