"""Units of the metric keys, and metric results as tables.

Metric dicts keep their short keys (``Rq``, ``phi_mean``); their units live in one schema,
:data:`METRIC_UNITS` (SI: ``"m"``, ``"s"``, ``"J"``; ``"-"`` for a ratio, ``"count"`` for a number of
things). A key not in the schema takes its unit from its suffix (``wall_time_s`` → s, ``layer_top_m``
→ m, ``force_x_N`` → N) or from an ``n_`` prefix (count). :class:`Metrics` is a dict that carries them
(``.units``); :func:`as_table` turns a list of metric dicts into a pandas DataFrame when pandas is
installed (its ``attrs["units"]`` holds the units), into a list of records otherwise.
"""
from __future__ import annotations

__all__ = ["METRIC_UNITS", "unit_of", "units_of", "Metrics", "as_table"]

#: unit of each metric key of the spreading studies, the demo and ``taichidem plot``'s summary
METRIC_UNITS = {
    # bed quality (taichidem.spreading.bed_metrics)
    "phi_mean": "-", "phi_std": "-", "packing_density": "-", "surface_mean": "m", "Rq": "m", "Rku": "-",
    "coverage": "-", "coordination": "-", "layer_height": "m", "phi_below_surface": "-",
    "phi_core": "-",
    # schedule bookkeeping (SpreadingStudy.layer_metrics)
    "piston_raised": "m", "n_particles": "count", "n_removed": "count", "n_inserted": "count",
    "n_on_plate": "count", "n_in_heap": "count", "time": "s", "layer": "count",
    # run costs
    "wall_time_s": "s", "wall_time": "s", "steps": "count", "step": "count", "particle_steps_per_s": "1/s",
    "steps_per_s": "1/s",
    # taichidem plot summary
    "frame": "count", "time_s": "s", "packing_fraction_mean": "-", "packing_fraction_std": "-",
    "layer_bottom_m": "m", "layer_top_m": "m", "roughness_m": "m",
}

_SUFFIXES = (("_per_s", "1/s"), ("_um", "um"), ("_m", "m"), ("_s", "s"), ("_J", "J"), ("_N", "N"), ("_Pa", "Pa"),
             ("_kg", "kg"), ("_deg", "deg"), ("_rad", "rad"))


def unit_of(key: str) -> str | None:
    """Unit of a metric key: :data:`METRIC_UNITS`, else its suffix or ``n_`` prefix; ``None`` if unknown."""
    if key in METRIC_UNITS:
        return METRIC_UNITS[key]
    for suf, unit in _SUFFIXES:
        if key.endswith(suf):
            return unit
    if key.startswith("n_"):
        return "count"
    return None


def units_of(keys) -> dict:
    """``{key: unit}`` for the keys (of a dict, a list of dicts or any iterable of keys); unknown: ``"?"``."""
    if isinstance(keys, dict):
        keys = list(keys)
    elif isinstance(keys, (list, tuple)) and keys and isinstance(keys[0], dict):
        seen = {}
        for d in keys:
            seen.update(dict.fromkeys(d))
        keys = list(seen)
    return {k: unit_of(k) or "?" for k in keys}


class Metrics(dict):
    """A dict of metric values (SI) that knows their units: ``m["Rq"]`` [m], ``m.units["Rq"] == "m"``."""

    @property
    def units(self) -> dict:
        """``{key: unit}`` of this dict's keys (from :data:`METRIC_UNITS`)."""
        return units_of(self)

    def lines(self, width: int = 22) -> list[str]:
        """``key = value unit`` lines (floats to 6 significant digits; counts and ratios without a unit)."""
        out = []
        for k, v in self.items():
            u = unit_of(k)
            tail = f" {u}" if u not in (None, "-", "count") else ""
            val = f"{v:.6g}" if isinstance(v, float) else f"{v}"
            out.append(f"  {k:>{width}s} = {val}{tail}")
        return out


def as_table(rows, *, index=None):
    """A table of metric dicts (one per row, e.g. the layers of a spreading study): a pandas DataFrame
    when pandas is installed (``df.attrs["units"]``: the units of the columns), else the list of
    records (plain dicts) itself. ``index``: a column to use as the DataFrame's index."""
    if isinstance(rows, dict):
        rows = [rows]
    records = [dict(r) for r in rows]
    try:
        import pandas as pd
    except ImportError:
        return records
    df = pd.DataFrame.from_records(records)
    if index is not None:
        df = df.set_index(index)
    df.attrs["units"] = units_of(records)
    return df
