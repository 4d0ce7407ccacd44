"""Collect seed-scale runs of examples/seed003_blade_adhesion.py (``--scale seed``, one speed and one
powder realisation per output directory) into one summary JSON, a markdown table and one figure
(packing fraction and coordination number by cell along the plate).

    python examples/seed003_seed_scale_summary.py OUT_DIR [OUT_DIR ...] --json summary.json --png fig.png

SI units inside; the table prints mm/s, um and seconds.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _blade_gallery as G  # noqa: E402

#: the reference point's parameters (runs summarised before the roughness and adhesion points carried no
#: gamma / rough / mu: they are the reference's)
REF = {"gamma": 0.0, "rough": 30e-6, "mu": 0.3}


def seed_phi(r) -> str:
    """The GranOO IN718 blade-spreading paper's packing fraction for a run's parameters (its speeds on
    the 30 um plate; its roughness values are at 100 mm/s; its adhesion: a threshold near 1 mJ/m2)."""
    if r["gamma"] == REF["gamma"] and r["rough"] == REF["rough"]:
        return {0.05: "> 0.60", 0.10: "0.54", 0.25: "0.40-0.50"}.get(r["speed"], "–")
    if r["gamma"] == REF["gamma"]:
        v = {0.0: "0.496", 7e-6: "0.468", 50e-6: "0.631"}.get(r["rough"])
        return f"{v} (at 100 mm/s)" if v else "–"
    if r["speed"] == 0.10 and r["rough"] == REF["rough"]:      # the seed's adhesion study is at 100 mm/s
        return {5e-4: "≈ γ 0's, Z much higher", 1e-3: "≈ γ 0's, Z much higher"}.get(r["gamma"], "lower (cavities)")
    return "falls above ~1 mJ/m² (threshold)"


def rows_of(dirs) -> list:
    rows = []
    for d in dirs:
        with open(os.path.join(d, "results.json")) as fh:
            res = json.load(fh)
        if res["mode"] != "seed":
            raise ValueError(f"{d}/results.json: mode {res['mode']!r}, expected 'seed'")
        for p in res["points"]:
            for r in p["runs"]:
                m, a = r["metrics"], r["accounting"]
                rows.append({"speed": r["params"]["speed"], "seed": r["params"]["seed"],
                             "gamma": r["params"].get("gamma", REF["gamma"]), "rough": r["params"].get("rough", REF["rough"]),
                             "mu": r["params"].get("mu", REF["mu"]),
                             "blade_height": res.get("scale", {}).get("blade_height", 1e-3),
                             "stiffness": r["params"]["stiffness"], "gap": r["params"]["gap"],
                             "phi_free_volume": m.get("packing_fraction"), "phi_mean_gap": m.get("phi_mean_gap"),
                             "layer_height": m.get("layer_height"), "phi_below_surface": m.get("phi_below_surface"),
                             # the paper's definition and the layer's interior (runs from before they were
                             # measured have None)
                             "phi_paper": m.get("phi_paper"), "phi_paper_substrate": m.get("phi_paper_substrate"),
                             "phi_core": m.get("phi_core"),
                             "coordination": m.get("coordination"), "max_overlap_rel": m.get("max_overlap_rel"),
                             "bed_max_overlap_rel": m.get("bed_max_overlap_rel"),
                             "n_particles": r["n_particles"], "n_substrate": r["n_substrate"],
                             "on_plate": a["on_plate"], "removed": a["removed"], "balanced": a["balanced"],
                             "steps": r["steps"], "dt_s": r["dt_s"], "wall_time_s": r["wall_time_s"],
                             "sim_time_s": r["sim_time_s"], "cells": r["cells"],
                             "git_revision": res["provenance"]["git_revision"]})
    # a point and realisation run twice (two output folders whose --point filters both matched it) is the
    # same realisation: counted once
    once = {}
    for r in rows:
        once.setdefault(_order(r), r)
    return sorted(once.values(), key=_order)


def _key(r):
    return (r["stiffness"], r["speed"], r["gamma"], r["rough"], r["mu"], r.get("blade_height", 1e-3))


def _order(r):
    return _key(r) + (r["seed"],)


def merged_rows(rows, old_json=None) -> list:
    """``rows`` plus the runs of an earlier summary JSON (``--merge``) that ``rows`` does not hold again."""
    if not old_json:
        return rows
    with open(old_json) as fh:
        old = json.load(fh)["runs"]
    for r in old:
        for k, v in REF.items():
            r.setdefault(k, v)
    have = {_order(r) for r in rows}
    return sorted(rows + [r for r in old if _order(r) not in have], key=_order)


def groups_of(rows) -> list:
    """Mean and sample SD over the realisations of each (stiffness, speed)."""
    out = []
    for key in sorted({_key(r) for r in rows}):
        sel = [r for r in rows if _key(r) == key]
        g = {"stiffness": key[0], "speed": key[1], "gamma": key[2], "rough": key[3], "mu": key[4],
             "blade_height": key[5], "n_realisations": len(sel)}
        for k in ("phi_free_volume", "phi_mean_gap", "layer_height", "phi_below_surface", "phi_paper",
                  "phi_paper_substrate", "phi_core", "coordination"):
            v = np.array([r[k] for r in sel if r.get(k) is not None], float)
            g[k] = float(v.mean()) if v.size else None
            g[k + "_sd"] = float(v.std(ddof=1)) if v.size > 1 else None
        out.append(g)
    return out


def _pm(g, k, digits=3, scale=1.0):
    v, sd = g.get(k), g.get(k + "_sd")
    if v is None:
        return "–"
    return f"{v * scale:.{digits}f}" + (f" ± {sd * scale:.{digits}f}" if sd is not None else "")


def group_tables(groups) -> str:
    """One table per sweep of the seed (speed on the 30 um plate, roughness at 100 mm/s, adhesion at
    50 and at 100 mm/s), k = 0.1 N/m: the seed's packing fraction and taichidem's measures, mean ± SD (n)."""
    k01 = [g for g in groups if g["stiffness"] == 0.1 and g["mu"] == REF["mu"]
           and g.get("blade_height", 1e-3) == max(x.get("blade_height", 1e-3) for x in groups)]
    sweeps = [("speed [mm/s] (30 µm plate, γ 0)", lambda g: g["gamma"] == 0 and g["rough"] == REF["rough"],
               lambda g: f"{g['speed'] * 1e3:.0f}", lambda g: g["speed"]),
              ("plate roughness [µm] (100 mm/s, γ 0)", lambda g: g["gamma"] == 0 and g["speed"] == 0.10,
               lambda g: f"{g['rough'] * 1e6:g}", lambda g: g["rough"]),
              ("γ [mJ/m²] (50 mm/s, 30 µm plate)", lambda g: g["speed"] == 0.05 and g["rough"] == REF["rough"],
               lambda g: f"{g['gamma'] * 1e3:g}", lambda g: g["gamma"]),
              ("γ [mJ/m²] (100 mm/s, 30 µm plate)", lambda g: g["speed"] == 0.10 and g["rough"] == REF["rough"],
               lambda g: f"{g['gamma'] * 1e3:g}", lambda g: g["gamma"])]
    out = []
    for head, sel, lab, order in sweeps:
        gs = sorted((g for g in k01 if sel(g)), key=order)
        if len(gs) < 2:
            continue
        lines = [f"| {head} | seed's φ | φ core | φ (free volume) | φ below the surface | φ̄ (gap) | Z | n |",
                 "|---|---|---|---|---|---|---|---|"]
        for g in gs:
            lines.append(f"| {lab(g)} | {seed_phi(g)} | {_pm(g, 'phi_core')} | {_pm(g, 'phi_free_volume')} | "
                         f"{_pm(g, 'phi_below_surface')} | {_pm(g, 'phi_mean_gap')} | {_pm(g, 'coordination', 2)} | "
                         f"{g['n_realisations']} |")
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"


def table(rows) -> str:
    cols = [("k [N/m]", lambda r: f"{r['stiffness']:g}"), ("blade [mm]", lambda r: f"{r.get('blade_height', 1e-3) * 1e3:g}"),
            ("v [mm/s]", lambda r: f"{r['speed'] * 1e3:.0f}"),
            ("γ [mJ/m²]", lambda r: f"{r['gamma'] * 1e3:g}"), ("plate roughness [µm]", lambda r: f"{r['rough'] * 1e6:g}"),
            ("seed's φ", seed_phi), ("powder seed", lambda r: str(r["seed"])),
            ("φ̄ (gap) [-]", lambda r: f"{r['phi_mean_gap']:.3f}"),
            ("φ (free volume) [-]", lambda r: f"{r['phi_free_volume']:.3f}"),
            ("layer height [µm]", lambda r: f"{r['layer_height'] * 1e6:.0f}"),
            ("φ below surface [-]", lambda r: f"{r['phi_below_surface']:.3f}"),
            ("Z [-]", lambda r: f"{r['coordination']:.2f}"),
            ("max δ/R (run / bed)", lambda r: f"{r['max_overlap_rel']:.3f} / {r['bed_max_overlap_rel']:.3f}"),
            ("N + fixed", lambda r: f"{r['n_particles']} + {r['n_substrate']}"),
            ("on plate / removed", lambda r: f"{r['on_plate']} / {r['removed']}"),
            ("steps", lambda r: str(r["steps"])), ("wall [s]", lambda r: f"{r['wall_time_s']:.0f}")]
    return G.markdown_table(rows, cols)


def figure(rows, path) -> str | None:
    """Packing fraction and coordination number by cell along the plate: mean ± sample SD over the
    powder realisations of each point (error bars)."""
    try:
        import matplotlib
        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, key in enumerate(sorted({_key(r) for r in rows})):
        sel = [r for r in rows if _key(r) == key]
        x = np.asarray(sel[0]["cells"]["x_center"]) * 1e3
        lab = (f"{key[1] * 1e3:.0f} mm/s, k {key[0]:g}, γ {key[2] * 1e3:g}, {key[3] * 1e6:g} µm, "
               f"blade {key[5] * 1e3:g} mm (n = {len(sel)})")
        for ax, k in zip(axes, ("phi", "Z")):
            v = np.array([[np.nan if c is None else c for c in r["cells"][k]] for r in sel], float)
            with warnings.catch_warnings():           # a cell without grains in every run stays NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                sd = np.nanstd(v, axis=0, ddof=1) if len(sel) > 1 else np.zeros(v.shape[1])
                mean = np.nanmean(v, axis=0)
            ax.errorbar(x + 0.015 * i, mean, yerr=sd, fmt="-o", ms=3, capsize=2, label=lab,
                        color=plt.cm.tab20(i % 20))      # more points than the default cycle's 10 colours
    axes[0].set_ylabel("packing fraction (free volume) [-]")
    axes[1].set_ylabel("coordination number [-]")
    for ax in axes:
        ax.set_xlabel("x along the plate [mm]")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle("The GranOO IN718 blade-spreading paper at seed scale (4 mm x 0.3 mm plate), by cell: "
                 "mean ± SD over powder realisations", fontsize=9)
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="*", help="output directories of --scale seed runs")
    ap.add_argument("--merge", default=None, help="an earlier summary JSON whose runs are kept (a run in DIRS "
                    "with the same parameters and powder seed replaces its row)")
    ap.add_argument("--json", required=True, help="summary JSON to write")
    ap.add_argument("--png", required=True, help="figure to write")
    ap.add_argument("--md", default=None, help="also write one table per sweep (speed, roughness, adhesion) here")
    a = ap.parse_args(argv)
    rows = merged_rows(rows_of(a.dirs), a.merge)
    summary = {"example": "seed003_blade_adhesion", "mode": "seed", "runs": rows, "groups": groups_of(rows),
               "seed_reported": {"0.05 m/s": "> 0.60", "0.10 m/s": "0.54", "0.25 m/s": "0.40-0.50",
                                 "roughness at 0.10 m/s": {"smooth": 0.496, "7 um": 0.468, "30 um": 0.540, "50 um": 0.631},
                                 "adhesion": "a threshold near 1 mJ/m2 above which the packing falls"},
               "units": {"speed": "m/s", "stiffness": "N/m", "gap": "m", "layer_height": "m", "dt_s": "s",
                         "wall_time_s": "s", "sim_time_s": "s", "phi_*": "-", "coordination": "-"}}
    G.write_json(a.json, summary)
    figure(rows, a.png)
    if a.md:
        with open(a.md, "w") as fh:
            fh.write(group_tables(summary["groups"]))
    print(table(rows))
    return summary


if __name__ == "__main__":
    main()
