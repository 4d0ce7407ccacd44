"""Summaries of a finished case: a flat dict of scalar metrics read from the last frame of its run file.

``bed`` (default) describes a settled bed in a box: the particle count, the mean surface height, the
bulk packing fraction and the kinetic energy left. ``heap`` adds the angle of repose of a heap on a
pedestal (a bed on a finite floor whose particles fall off its edges, x-axis not periodic).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["SUMMARIES", "METRICS", "summarise", "bed_summary", "heap_summary"]


def _columns(lo, hi, d):
    """Column edges of width about 2 mean diameters [m] over [lo, hi]."""
    n = max(1, int((hi - lo) / (2.0 * d)))
    return np.linspace(lo, hi, n + 1)


def bed_summary(frame: dict, bounds, periodic) -> dict:
    """Metrics of a settled bed.

    ``n_particles``; ``surface_height`` [m]: the mean of the column maxima of z + r over columns two mean
    diameters wide; ``packing_fraction`` [-]: the exact solid fraction of the slab from two mean diameters
    above the floor (z = 0) to two below the mean surface, across the whole box (periodic axes
    wrapped); ``kinetic_energy`` [J]: translational, of the last frame; ``max_speed`` [m/s].
    """
    from ..metrics import packing_fraction_box
    from ..metrics.surface import surface_height_map
    x, r = frame["position"], frame["radius"]
    out = {"n_particles": int(len(r)), "time_s": float(frame["time"]), "step": int(frame["step"])}
    if len(r) == 0:
        return out | {"surface_height": 0.0, "packing_fraction": float("nan"), "kinetic_energy": 0.0,
                      "max_speed": 0.0}
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    d = float(2.0 * np.mean(r))
    per_y = float(hi[1] - lo[1]) if periodic[1] else None
    hm = surface_height_map(x, r, x_edges=_columns(lo[0], hi[0], d), y_edges=_columns(lo[1], hi[1], d),
                            floor=0.0, method="max", periodic_y=per_y)
    h = float(np.mean(hm))
    z0, z1 = 2.0 * d, h - 2.0 * d
    phi = (packing_fraction_box(x, r, lo=[lo[0], lo[1], z0], hi=[hi[0], hi[1], z1], periodic_y=per_y)
           if z1 > z0 else float("nan"))
    v = frame["velocity"]
    m = frame["mass"]
    ke = float(0.5 * np.nansum(m * np.einsum("ij,ij->i", v, v)))
    return out | {"surface_height": h, "packing_fraction": phi, "kinetic_energy": ke,
                  "max_speed": float(np.sqrt(np.max(np.einsum("ij,ij->i", v, v))))}


def heap_summary(frame: dict, bounds, periodic) -> dict:
    """:func:`bed_summary` plus the angle of repose [deg] (``repose_angle``, the mean of the two flanks,
    ``repose_left`` / ``repose_right``) of the heap along x: the profile is the mean over y of column
    maxima (columns two mean diameters wide), fitted between 20 % and 80 % of the heap height
    (:func:`taichidem.metrics.heap_repose_angle`), and ``heap_height`` [m]."""
    from ..metrics import heap_repose_angle
    from ..metrics.surface import surface_profile
    out = bed_summary(frame, bounds, periodic)
    x, r = frame["position"], frame["radius"]
    if len(r) < 3:
        return out | {"repose_angle": float("nan"), "repose_left": float("nan"), "repose_right": float("nan"),
                      "heap_height": 0.0}
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    d = float(2.0 * np.mean(r))
    xe = _columns(lo[0], hi[0], d)
    per_y = float(hi[1] - lo[1]) if periodic[1] else None
    prof = surface_profile(x, r, x_edges=xe, y_edges=_columns(lo[1], hi[1], d), floor=0.0, method="max",
                           reduce="mean", periodic_y=per_y)
    xc = 0.5 * (xe[1:] + xe[:-1])
    ang = heap_repose_angle(xc, prof, base_height=0.0)
    return out | {"repose_angle": ang.mean, "repose_left": ang.left, "repose_right": ang.right,
                  "heap_height": float(np.max(prof))}


#: Summary name (``[sweep] summary = ...``) -> function(frame, bounds, periodic) -> dict of scalars.
SUMMARIES = {"bed": bed_summary, "heap": heap_summary}

_BED = ("n_particles", "time_s", "step", "surface_height", "packing_fraction", "kinetic_energy", "max_speed")
#: Summary name -> the metrics it writes (what a calibration may target).
METRICS = {"bed": _BED, "heap": _BED + ("repose_angle", "repose_left", "repose_right", "heap_height")}


def summarise(run_path: str, name: str = "bed") -> dict:
    """The summary ``name`` of the last frame of the run file ``run_path``."""
    from ..io import open_run
    with open_run(run_path) as run:
        if run.n_frames == 0:
            raise ValueError(f"{run_path}: no complete frame to summarise")
        fr = run.frame(-1)
        bounds, periodic = run.bounds, run.periodic
    out = SUMMARIES[name](fr, bounds, periodic)
    return {k: (float(v) if isinstance(v, (float, np.floating)) and not math.isnan(v) else v)
            for k, v in out.items()}
