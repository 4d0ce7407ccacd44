"""Figures of a run (matplotlib): PNG plus CSV of the plotted numbers, or Figure objects for a notebook.

:func:`plot_run` writes, for one frame (default the last):

* ``packing_fraction.png/.csv`` — packing-fraction map φ(x, y) of the layer between the lowest particle
  bottom and the mean surface height (``metrics.packing_fraction_grid``);
* ``surface_height.png/.csv`` — surface height map (``metrics.surface_height_map``);
* ``surface_profile.png/.csv`` — profile H(x) averaged over y (``metrics.surface_profile``), with its
  roughness (``metrics.roughness``) in the title;
* ``timeseries.png/.csv`` — kinetic energy, particle count, removed count and wall forces over time;
* ``summary.png`` and ``summary.json`` — the four panels and the headline numbers (with their units).

:func:`run_figures` returns the same figures as ``matplotlib.figure.Figure`` objects (shown inline by
Jupyter) and the summary. Figures are made without pyplot: the matplotlib backend and pyplot's state
(the current figure, inline plotting in a notebook) are left as they are.
"""
from __future__ import annotations

import json
import os

import numpy as np

__all__ = ["plot_run", "run_figures", "frame_maps"]


def _figure(**kw):
    from matplotlib.figure import Figure   # no pyplot: no backend switch, no global figure list
    return Figure(**kw)


def frame_maps(frame: dict, *, bounds=None, periodic=(False, False, False), cell: float | None = None) -> dict:
    """Packing-fraction map, surface height map and profile of one frame (SI units).

    Returns x_edges, y_edges [m], phi (nx, ny), height (nx, ny) [m], profile (nx,) [m], roughness
    (metrics.Roughness of the height map), phi_mean, phi_std, z_bottom, z_top [m].
    """
    from .. import metrics
    x, r = frame["position"], frame["radius"]
    if len(r) == 0:
        raise ValueError("frame_maps: the frame has no particles")
    cell = float(cell) if cell else 4.0 * 2.0 * float(np.mean(r))
    if bounds is not None:
        lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    else:
        lo, hi = (x - r[:, None]).min(0), (x + r[:, None]).max(0)
    nx = max(1, int(round((hi[0] - lo[0]) / cell)))
    ny = max(1, int(round((hi[1] - lo[1]) / cell)))
    ex, ey = np.linspace(lo[0], hi[0], nx + 1), np.linspace(lo[1], hi[1], ny + 1)
    per_y = float(hi[1] - lo[1]) if (bounds is not None and periodic[1]) else None
    zb = float((x[:, 2] - r).min())
    hmap = metrics.surface_height_map(x, r, x_edges=ex, y_edges=ey, floor=zb, periodic_y=per_y)
    prof = metrics.surface_profile(x, r, x_edges=ex, y_edges=ey, floor=zb, periodic_y=per_y)
    zt = float(np.mean(hmap))
    if zt <= zb:
        zt = zb + 2 * float(np.max(r))
    gp = metrics.packing_fraction_grid(x, r, x_edges=ex, y_edges=ey, z_edges=[zb, zt], periodic_y=per_y)
    rough = metrics.roughness(hmap) if hmap.size >= 2 else None
    return {"x_edges": ex, "y_edges": ey, "phi": gp.phi[:, :, 0], "height": hmap, "profile": prof,
            "roughness": rough, "phi_mean": float(gp.mean), "phi_std": float(gp.std), "z_bottom": zb, "z_top": zt}


def _save_grid_csv(path, ex, ey, values, name):
    xc, yc = 0.5 * (ex[1:] + ex[:-1]), 0.5 * (ey[1:] + ey[:-1])
    X, Y = np.meshgrid(xc, yc, indexing="ij")
    np.savetxt(path, np.column_stack([X.ravel(), Y.ravel(), values.ravel()]), delimiter=",",
               header=f"x_m,y_m,{name}", comments="")


def _map(ax, ex, ey, v, label, scale=1.0):
    im = ax.pcolormesh(ex * 1e3, ey * 1e3, (v * scale).T, shading="flat")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_aspect("equal")
    ax.figure.colorbar(im, ax=ax, label=label)


def _time_series(run) -> dict:
    """The time series plotted for a run: ``{name_with_unit: (n_frames,) array}``."""
    t = run.times
    series = {"kinetic_energy_J": run.observables.get("kinetic_energy"), "n_particles": run.observables.get("n_particles"),
              "n_removed": run.observables.get("n_removed")}
    for w in run.walls:
        if len(w.force):
            series[f"wall_{w.name}_force_z_N"] = w.force[:, 2]
            series[f"wall_{w.name}_force_x_N"] = w.force[:, 0]
    for k, v in run.observables.items():
        if not k.startswith("walls/") and k not in ("kinetic_energy", "n_particles", "n_removed") and v.ndim == 1:
            series[k] = v
    return {k: np.asarray(v, float) for k, v in series.items() if v is not None and len(v) == len(t)}


def run_figures(run_or_path, *, frame: int = -1, cell=None) -> dict:
    """The figures of one frame of a run, without writing anything: ``{"packing_fraction",
    "surface_height", "surface_profile", "timeseries", "summary"}`` → ``matplotlib.figure.Figure``, plus
    ``"maps"`` (:func:`frame_maps` of the frame, SI), ``"series"`` (the time series) and ``"summary_data"``
    (headline numbers; ``"units"`` names the unit of each). ``cell``: map cell size [m] (a number, or a
    string like ``"100 um"``; default 4 mean particle diameters)."""
    from ..io import Run, open_run
    if isinstance(cell, str):
        from .config import parse_quantity
        cell = parse_quantity(cell, "length", "--cell")
    run = run_or_path if isinstance(run_or_path, Run) else open_run(run_or_path)
    try:
        return _figures(run, frame, cell)
    finally:
        if not isinstance(run_or_path, Run):
            run.close()


def _figures(run, frame, cell) -> dict:
    from ..metrics import units_of
    fr = run.frame(frame)
    m = frame_maps(fr, bounds=run.bounds, periodic=run.periodic, cell=cell)
    ex, ey = m["x_edges"], m["y_edges"]
    title = f"t = {fr['time']:.4e} s (step {fr['step']})"
    figs = {}
    # packing fraction
    fig = _figure(figsize=(6, 4.5))
    ax = fig.subplots()
    _map(ax, ex, ey, m["phi"], "packing fraction [-]")
    ax.set_title(f"packing fraction, mean {m['phi_mean']:.3f} ± {m['phi_std']:.3f}\n{title}")
    fig.tight_layout()
    figs["packing_fraction"] = fig
    # surface height
    fig = _figure(figsize=(6, 4.5))
    ax = fig.subplots()
    _map(ax, ex, ey, m["height"], "surface height [um]", 1e6)
    ax.set_title(f"surface height\n{title}")
    fig.tight_layout()
    figs["surface_height"] = fig
    # profile
    xc = 0.5 * (ex[1:] + ex[:-1])
    rg = m["roughness"]
    fig = _figure(figsize=(6, 3.5))
    ax = fig.subplots()
    ax.plot(xc * 1e3, m["profile"] * 1e6, "-o", ms=3)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("H(x) [um]")
    ax.set_title("surface profile" + (f", Ra = {rg.ra * 1e6:.2f} um, Rq = {rg.rq * 1e6:.2f} um" if rg else ""))
    fig.tight_layout()
    figs["surface_profile"] = fig
    # time series
    t = run.times
    series = _time_series(run)
    fig = _figure(figsize=(6, 1.8 * max(1, len(series))))
    axs = fig.subplots(max(1, len(series)), 1, sharex=True, squeeze=False)
    for ax, (k, v) in zip(axs[:, 0], series.items()):
        ax.plot(t, v)
        ax.set_ylabel(k, fontsize=7)
    axs[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    figs["timeseries"] = fig
    # summary
    fig = _figure(figsize=(11, 8))
    axs = fig.subplots(2, 2)
    _map(axs[0, 0], ex, ey, m["phi"], "packing fraction [-]")
    axs[0, 0].set_title(f"packing fraction (mean {m['phi_mean']:.3f})")
    _map(axs[0, 1], ex, ey, m["height"], "surface height [um]", 1e6)
    axs[0, 1].set_title("surface height")
    axs[1, 0].plot(xc * 1e3, m["profile"] * 1e6)
    axs[1, 0].set_xlabel("x [mm]")
    axs[1, 0].set_ylabel("H(x) [um]")
    if "kinetic_energy_J" in series:
        axs[1, 1].plot(t, series["kinetic_energy_J"])
        axs[1, 1].set_ylabel("kinetic energy [J]")
    axs[1, 1].set_xlabel("time [s]")
    fig.suptitle(f"{os.path.basename(run.path)}: {title}")
    fig.tight_layout()
    figs["summary"] = fig
    summary = {"frame": int(run._index(frame)), "time_s": fr["time"], "step": fr["step"], "n_particles": len(fr["id"]),
               "packing_fraction_mean": m["phi_mean"], "packing_fraction_std": m["phi_std"],
               "layer_bottom_m": m["z_bottom"], "layer_top_m": m["z_top"],
               "roughness_m": None if rg is None else {k: getattr(rg, k) for k in ("mean", "ra", "rq", "rsk", "rku")}}
    summary["units"] = units_of(summary)
    # the roughness entry holds mean, Ra, Rq [m] and the dimensionless skewness and kurtosis
    summary["units"]["roughness_m"] = {"mean": "m", "ra": "m", "rq": "m", "rsk": "-", "rku": "-"}
    figs.update(maps=m, series=series, summary_data=summary)
    return figs


def plot_run(run_or_path, out_dir, *, frame: int = -1, cell=None) -> list[str]:
    """Write the figures and CSV files of a run to ``out_dir``; returns the paths. ``cell``: map cell
    size [m] (a number, or a string like ``"100 um"``; default 4 mean particle diameters)."""
    from ..io import Run, open_run
    if isinstance(cell, str):
        from .config import parse_quantity
        cell = parse_quantity(cell, "length", "--cell")
    run = run_or_path if isinstance(run_or_path, Run) else open_run(run_or_path)
    try:
        f = _figures(run, frame, cell)
        os.makedirs(out_dir, exist_ok=True)
        j = lambda name: os.path.join(out_dir, name)  # noqa: E731
        m, series, t = f["maps"], f["series"], run.times
        ex, ey = m["x_edges"], m["y_edges"]
        xc = 0.5 * (ex[1:] + ex[:-1])
        out = []
        for name in ("packing_fraction", "surface_height", "surface_profile", "timeseries", "summary"):
            f[name].savefig(j(f"{name}.png"), dpi=100 if name == "summary" else 120)
            out.append(j(f"{name}.png"))
            if name == "packing_fraction":
                _save_grid_csv(j("packing_fraction.csv"), ex, ey, m["phi"], "phi")
            elif name == "surface_height":
                _save_grid_csv(j("surface_height.csv"), ex, ey, m["height"], "height_m")
            elif name == "surface_profile":
                np.savetxt(j("surface_profile.csv"), np.column_stack([xc, m["profile"]]), delimiter=",",
                           header="x_m,H_m", comments="")
            elif name == "timeseries":
                np.savetxt(j("timeseries.csv"), np.column_stack([t] + list(series.values())), delimiter=",",
                           header=",".join(["time_s"] + list(series)), comments="")
            else:
                with open(j("summary.json"), "w") as fh:
                    json.dump(f["summary_data"], fh, indent=1)
            out.append(j(f"{name}.json" if name == "summary" else f"{name}.csv"))
        return out
    finally:
        if not isinstance(run_or_path, Run):
            run.close()
