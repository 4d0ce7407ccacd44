"""Gallery 003: the GranOO IN718 blade-spreading paper -- blade spreading with a linear spring, constant adhesion and
regularised Coulomb friction, on a smooth or rough plate.

Contact law of the GranOO IN718 blade-spreading paper section 2.2: ``NormalHooke`` (F = k delta, k the pair ``stiffness``),
``DampingRestitution(clip=False)`` (GranOO's F_d = 2 alpha sqrt(k M) V, alpha from the restitution
e = 0.1, never clipped), ``CohesionConstantAdhesion`` (F_a = gamma R*, factor 1) and
``TangentialRegularizedCoulomb`` (mu tanh(|v_t|/v_reg)). Rough plate: fixed spheres of 7 / 30 / 50 um
on a hexagonal lattice (``geometry.builders.rough_substrate``, seed table 3), 30 um by default as in the
seed. Normal PSD mean 30 um, SD 10 um, cut at 15-70 um (seed: 7-70 um; the lower cut is raised so that
the time step, set by the smallest grain, stays affordable). Reduced sweep around the seed's reference
(mu = 0.3, gamma = 0, 30 um plate; 50 mm/s here instead of the seed's 100 mm/s): speed 50 / 100 / 250 mm/s, gamma 0 / 1 / 10 mJ/m^2, mu 0 / 0.3 / 0.9,
plate smooth / 7 / 30 / 50 um. Metrics by cell along the plate (seed section 2.4): packing fraction,
coordination number, mean grain size; the packing fraction also as the paper counts it (whole grains by
centre, ``phi_paper``; with the substrate spheres, ``phi_paper_substrate``) and in the layer's interior
(``phi_core``; see ``paper_packing``).

Run ``python examples/seed003_blade_adhesion.py`` (``--scale gallery``, the default), ``--scale smoke``
(``--smoke``; CI, < 90 s) or ``--scale seed``: the seed's plate (4 mm x 300 um, periodic), its PSD (lower
cut 15 um as above) on the 30 um rough plate, a blade edge 265 um above the substrate's mean level (the
layer the seed's ~10,000 grains per layer imply at its > 60 % packing), a heap of ~14,000 grains, at the
seed's speeds 50, 100 and 250 mm/s, plate roughness and adhesion (``--only reference``, ``--point speed=0.1``
...; one point and realisation per output directory, hours for all on one core). Reduced at seed
scale: the PSD's lower cut (15 um instead of 7 um) and, by default, k = 1 N/m (``--stiffness``; the
seed's own 0.1 N/m runs 3.2 x faster with larger overlaps). Writes ``results.json`` and PNG figures into
``--out`` (default examples/out/seed003_blade_adhesion); ``seed003_seed_scale_summary.py`` collects seed-scale
runs. SI units inside.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _blade_gallery as G  # noqa: E402

NAME = "seed003_blade_adhesion"
D = 30e-6                 # PSD mean diameter [m]
LAYER = 75e-6             # blade edge height above the mean substrate level [m] (2.5 D; gallery and smoke)
# seed scale: the seed's ~10,000 grains per layer on its 4 mm x 300 um plate at its > 60 % packing
# hold 10,000 x 1.90e-14 m^3 / (1.2e-6 m^2 x 0.6) = 265 um of powder: the layer the seed implies
# (its layer thickness is not stated; 1.90e-14 m^3 is the mean grain volume of its 7-70 um PSD)
LAYER_SEED = 265e-6
K_SEED = 0.1              # the GranOO IN718 blade-spreading paper's contact stiffness [N/m]


def powder(*, stiffness, friction=0.3, surface_energy=0.0, restitution=0.1):
    """IN718 (the GranOO IN718 blade-spreading paper table 2: rho = 8000 kg/m^3, e = 0.1). ``stiffness`` [N/m], ``surface_energy`` is
    the GranOO IN718 blade-spreading paper's adhesion energy gamma [J/m^2] (F_a = gamma R*). E and nu are not used by NormalHooke."""
    import taichidem as td
    return td.Material("in718", density=8000.0, youngs_modulus=2e9, poisson_ratio=0.3, restitution=restitution,
                       friction=friction, surface_energy=surface_energy, stiffness=stiffness)


def make_psd(lo=15e-6):
    from taichidem import psd
    return psd.TruncatedNormal(30e-6, 10e-6, lo, 70e-6)


def model():
    import taichidem as td
    m = td.models
    return m.ContactModel(normal=m.NormalHooke(), damping=m.DampingRestitution(clip=False),
                          cohesion=m.CohesionConstantAdhesion(factor=1.0), tangential=m.TangentialRegularizedCoulomb())


def hooke_dt(psd, density, k, fraction=0.1):
    """fraction x the linear-spring contact time pi sqrt(m*/k) of the two smallest grains [s]
    (m* = m_min / 2; a grain on a fixed substrate sphere has m* = m_min, a longer contact)."""
    rmin = 0.5 * psd.support()[0]
    m = 4.0 / 3.0 * math.pi * rmin ** 3 * density
    return fraction * math.pi * math.sqrt(0.5 * m / k)


SCALES = {
    # seed: plate 4 mm x 300 um periodic, ~10000 grains per layer
    "gallery": dict(plate_length=0.5e-3, width=0.15e-3, heap_length=0.5e-3, heap_height=0.24e-3,
                    heap_fraction=0.35, settle_time=0.002, sample_dt=0.4e-3, cells=5),
    # the seed's plate (4 mm x 300 um, periodic) and layer (LAYER_SEED); the heap holds ~1.4 x the layer's
    # powder (~13,000 grains)
    # a 3 mm blade: the pushed 1.6 mm heap climbed over the 1 mm blade of the smaller scales and spilled
    # onto the layer behind it (at 100 mm/s the layer's φ came out 0.05 higher)
    "seed": dict(plate_length=4e-3, width=0.3e-3, heap_length=1.6e-3, heap_height=1.6e-3, heap_fraction=0.35,
                 settle_time=0.012, sample_dt=2e-3, cells=8, layer=LAYER_SEED, overtravel=0.2e-3 + 2 * 70e-6,
                 blade_height=3e-3),
    "smoke": dict(plate_length=0.25e-3, width=0.15e-3, heap_length=0.25e-3, heap_height=0.18e-3,
                  heap_fraction=0.33, settle_time=0.001, sample_dt=0.4e-3, cells=3),
}


def paper_packing(snap, *, x_edges, inner, width, gap, d_sub) -> dict:
    """The layer's packing fraction as the paper defines it and in the layer's interior [-].

    ``phi_paper``: the paper's section 2.4, the volume of the free grains whose centre lies in a cell
    over the cell volume (``packing_fraction_grid(count="centre")``), cells ``x_edges`` [m] x full
    ``width`` [m] x from the plate's base to the blade edge ``gap`` [m], mean over the ``inner`` cells;
    ``phi_paper_substrate``: the same with the fixed substrate spheres counted as grains of the cell;
    ``phi_core``: exact solid fraction of the free grains in the layer's interior, from one mean
    diameter above the substrate spheres' tops (``d_sub`` [m] above the base) to one mean diameter
    below the layer's mean surface, over the inner cells (NaN when the layer is thinner than that);
    ``core_z``: that zone [m]; ``cells_phi_paper``: per-cell ``phi_paper``."""
    from taichidem import metrics
    x, r, fx = snap["position"], snap["radius"], snap["fixed"]
    free = ~fx
    xe = np.asarray(x_edges, float)
    ye, ze = [-0.5 * width, 0.5 * width], [0.0, gap]
    out = {}
    if not free.any():
        return {"phi_paper": 0.0, "phi_paper_substrate": float("nan"), "phi_core": float("nan"),
                "core_z": [float("nan")] * 2, "cells_phi_paper": np.zeros(len(xe) - 1)}
    g = metrics.packing_fraction_grid(x[free], r[free], x_edges=xe, y_edges=ye, z_edges=ze, periodic_y=width,
                                      count="centre")
    out["phi_paper"] = float(g.phi[inner, 0, 0].mean())
    out["cells_phi_paper"] = g.phi[:, 0, 0]
    g = metrics.packing_fraction_grid(x, r, x_edges=xe, y_edges=ye, z_edges=ze, periodic_y=width, count="centre")
    out["phi_paper_substrate"] = float(g.phi[inner, 0, 0].mean()) if fx.any() else out["phi_paper"]
    x_lo, x_hi = xe[inner][0], xe[1:][inner][-1]
    hx = np.linspace(x_lo, x_hi, 4 * (len(xe) - 1) + 1)
    low = free & (x[:, 2] - r < gap + 2 * r[free].max())     # as bed_metrics: nothing above the layer
    surf = float(np.mean(metrics.surface_profile(x[low], r[low], x_edges=hx, y_edges=ye, floor=0.0,
                                                 periodic_y=width)))
    dm = float(np.mean(2 * r[free]))
    zlo, zhi = d_sub + dm, surf - dm
    out["core_z"] = [zlo, zhi]
    out["phi_core"] = (float(metrics.packing_fraction_box(x[free], r[free], lo=[x_lo, ye[0], zlo], hi=[x_hi, ye[1], zhi],
                                                          periodic_y=width)) if zhi > zlo else float("nan"))
    return out


def run_point(p: dict, scale: dict, *, seed: int, stiffness: float, lo_cut: float,
              checkpoint: str | None = None) -> dict:
    """One pass for ``p`` (speed [m/s], mu, gamma [J/m^2], rough: substrate sphere diameter [m] or 0)."""
    from taichidem.geometry.builders import rough_substrate
    from taichidem.spreading import blade_study
    from taichidem.triggers import Every
    mat = powder(stiffness=stiffness, friction=p["mu"], surface_energy=p["gamma"])
    P = make_psd(lo_cut)
    L, W = scale["plate_length"], scale["width"]
    ds = p["rough"]
    sub = rough_substrate(length=L, width=W, sphere_diameter=ds, pattern="regular") if ds > 0 else None
    base = 0.5 * ds            # mean level of the rough plate (sphere equators) [m]
    gap = scale.get("layer", LAYER) + base
    st = blade_study(material=mat, psd=P, gap=gap, blade_speed=p["speed"], plate_length=L, width=W,
                     heap_length=scale["heap_length"], heap_height=scale["heap_height"],
                     heap_fraction=scale["heap_fraction"], blade_height=scale.get("blade_height", 1.0e-3), step_height=gap - 0.25 * P.support()[0],
                     substrate=sub, seed=seed, overtravel=scale.get("overtravel"))
    dt = hooke_dt(P, mat.density, stiffness)
    G.fast_wall_motions(st.scene)      # workaround: pure-Python wall poses dominate small runs
    t0 = time.perf_counter()
    # dt is a tenth of the linear contact time of the PSD's smallest possible grains: at most the critical
    # step t_c/10 of the grains drawn (0.96 of it at the smoke scale), so the dt guard accepts it.
    # Below 1 N/m (the paper's 0.1 N/m) fast small grains overlap by 0.3-1 R in transients, above the
    # run guard's 0.25 R: the guard is off there and the sampler reports the overlaps (max_overlap_rel)
    guards = {"overlap": "off", "lost": "warn"} if stiffness < 1.0 else None
    sim = st.build(model(), dt=dt, impact_velocity=max(p["speed"], 0.1), guards=guards)
    sampler = G.StrokeSampler(st, x_lo=0.15 * L, x_hi=0.85 * L + 0.2e-3, floor=0.0, toe_height=base, repose=True)
    sim.add_operation(sampler, Every(time=scale["sample_dt"]))
    # checkpoint: one directory per point and seed; a killed run started again continues from it
    ck = os.path.join(checkpoint, G.point_tag(p, seed)) if checkpoint else None
    lm, steps = G.run_study(st, settle_time=scale["settle_time"], checkpoint=ck,
                            checkpoint_every=G.CHECKPOINT_EVERY)
    wall = st.resume_info.get("wall_time_s", time.perf_counter() - t0)
    snap = sim.snapshot(contacts=True)
    edges = np.linspace(0.0, L, scale["cells"] + 1)
    cm = G.cell_metrics(snap, x_edges=edges, width=W, z_range=(0.0, gap))
    inner = slice(1, scale["cells"] - 1) if scale["cells"] > 2 else slice(None)
    box = G.layer_box_packing(snap, x_range=(edges[1], edges[-2]) if scale["cells"] > 2 else (0, L), width=W,
                              z_range=(0.0, gap))
    pp = paper_packing(snap, x_edges=edges, inner=inner, width=W, gap=gap, d_sub=ds)
    cm["phi_paper"] = pp["cells_phi_paper"]
    acc = G.accounting(st, sim)
    nan_mean = lambda a: float(np.nanmean(a)) if np.isfinite(a).any() else float("nan")  # noqa: E731
    nan_std = lambda a: float(np.nanstd(a, ddof=1)) if np.isfinite(a).sum() > 1 else float("nan")  # noqa: E731
    m = {"packing_fraction": box["phi_avail"], "packing_fraction_raw": box["phi_box"],
         "substrate_fraction": box["substrate_fraction"], "coordination": nan_mean(cm["Z"][inner]),
         "mean_diameter": nan_mean(cm["d_mean"][inner]), "phi_cell_std": nan_std(cm["phi"][inner]),
         "bed_Rq": lm.get("Rq", float("nan")),
         # the study's bed metrics (free grains, x 0.1-0.9 L, floor z = 0 under the substrate spheres):
         # gap-based phi, mean surface height above z = 0 and the solid fraction below that surface
         "phi_mean_gap": lm.get("phi_mean", float("nan")), "layer_height": lm.get("layer_height", float("nan")),
         "phi_below_surface": lm.get("phi_below_surface", float("nan")),
         # the paper's definition (whole grains by centre over the cell, base to blade edge) and the interior
         "phi_paper": pp["phi_paper"], "phi_paper_substrate": pp["phi_paper_substrate"], "phi_core": pp["phi_core"]}
    s = sampler.summary()
    m.update({"repose_deg": s["repose_deg"], "max_overlap_rel": s["max_overlap_rel"],
              "p99_overlap_rel": s["p99_overlap_rel"], "mfr_abs": s["mfr_abs"]})
    # overlaps in the final bed (settled)
    rel = G._relative_overlaps(snap)
    m["bed_max_overlap_rel"] = float(rel.max()) if rel.size else 0.0
    good, bad = G.finite_metrics(m)
    out = {"params": dict(p, gap=gap, seed=seed, stiffness=stiffness, psd_lo=lo_cut), "metrics": good, "unmeasured": bad,
           "cells": {k: v for k, v in cm.items()}, "accounting": acc,
           "wall_time_s": wall, "resumed_from_step": st.resume_info["resumed_from_step"], "sleep": st.resume_info.get("sleep", False), "steps": steps, "layer_empty": bool(lm.get("layer_empty", False)), "dt_s": float(sim.dt), "n_particles": acc["inserted"],
           "n_substrate": acc["fixed"], "sim_time_s": float(sim.time)}
    print(f"  v {p['speed']*1e3:.0f} mm/s mu {p['mu']:.2f} gamma {p['gamma']*1e3:.1f} mJ/m2 rough {ds*1e6:.0f} um: "
          f"phi {m['packing_fraction']:.3f} Z {m['coordination']:.2f} d {m['mean_diameter']*1e6:.1f} um "
          f"max ovl {m['max_overlap_rel']:.4f} N {acc['inserted']}+{acc['fixed']} steps {steps} {wall:.0f} s", flush=True)
    sim.close()
    return out


def sweep_points(scale: str) -> list:
    """Sweep points of a scale (``smoke``, ``gallery`` or ``seed``)."""
    # seed reference: mu 0.3, gamma 0, 100 mm/s, 30 um roughness; here 50 mm/s (see the doc: at this
    # plate length 100 mm/s bulldozes the heap and leaves almost no layer)
    ref = dict(speed=0.05, mu=0.3, gamma=0.0, rough=30e-6)
    if scale == "smoke":
        return [dict(ref, group="reference")]
    if scale == "seed":
        # the seed's speeds (> 60 % at 50 mm/s, 54 % at 100 mm/s on this plate, 40-50 % at 250 mm/s), its
        # plate roughness at 100 mm/s, where it reports it (smooth / 7 / 50 um besides the 30 um of the
        # 100 mm/s point) and adhesion (1, 10 mJ/m2) at the reference and (0.5, 1, 10 mJ/m2) at 100 mm/s,
        # the speed of the seed's parametric studies; one point at a time with --point (hours for all of
        # them on one core)
        v2 = dict(ref, speed=0.10)
        return [dict(ref, group="reference"), dict(v2, group="speed"), dict(ref, speed=0.25, group="speed"),
                dict(ref, gamma=1e-3, group="adhesion"), dict(ref, gamma=10e-3, group="adhesion"),
                dict(v2, gamma=0.5e-3, group="adhesion"), dict(v2, gamma=1e-3, group="adhesion"),
                dict(v2, gamma=10e-3, group="adhesion"),
                dict(v2, rough=0.0, group="roughness"), dict(v2, rough=7e-6, group="roughness"),
                dict(v2, rough=50e-6, group="roughness")]
    return [dict(ref, group="reference"),
            dict(ref, speed=0.10, group="speed"), dict(ref, speed=0.25, group="speed"),
            dict(ref, gamma=1e-3, group="adhesion"), dict(ref, gamma=10e-3, group="adhesion"),
            dict(ref, mu=0.0, group="friction"), dict(ref, mu=0.9, group="friction"),
            dict(ref, rough=0.0, group="roughness"), dict(ref, rough=7e-6, group="roughness"),
            dict(ref, rough=50e-6, group="roughness")]


def _series(points, key, ref):
    """Points whose parameter ``key`` varies (group rows plus the reference), sorted by it."""
    rows = [r for r in points if r["params"]["group"] in ("reference", {"speed": "speed", "gamma": "adhesion",
                                                                        "mu": "friction", "rough": "roughness"}[key])]
    return sorted(rows, key=lambda r: r["params"][key])


def check_trends(points: list) -> list:
    T = []
    ref = [r for r in points if r["params"]["group"] == "reference"]
    phi = lambda r: r["metrics"]["packing_fraction"]  # noqa: E731
    mu = _series(points, "mu", ref)
    if len(mu) >= 2:
        vals = [phi(r) for r in mu]
        T.append(G.trend("friction makes little difference (spread of phi < 0.05 over mu 0-0.9)",
                         max(vals) - min(vals) < 0.05,
                         ", ".join(f"phi(mu={r['params']['mu']}) = {phi(r):.3f}" for r in mu)))
    else:
        T.append(G.trend("friction makes little difference (spread of phi < 0.05 over mu 0-0.9)", None, "one mu only"))
    ad = {r["params"]["gamma"]: r for r in _series(points, "gamma", ref)}
    if 0.0 in ad and 10e-3 in ad:
        a, b = phi(ad[0.0]), phi(ad[10e-3])
        T.append(G.trend("adhesion lowers density (gamma 0 -> 10 mJ/m2)", b < a - 0.02, f"phi(0) = {a:.3f}, phi(10) = {b:.3f}"))
        if 1e-3 in ad:
            c = phi(ad[1e-3])
            T.append(G.trend("threshold near 1 mJ/m2: |phi(1) - phi(0)| < |phi(10) - phi(0)|", abs(c - a) < abs(b - a),
                             f"phi(0) = {a:.3f}, phi(1) = {c:.3f}, phi(10) = {b:.3f}"))
        za, zb = ad[0.0]["metrics"].get("coordination"), ad[10e-3]["metrics"].get("coordination")
        T.append(G.trend("adhesion raises the coordination number", zb > za if None not in (za, zb) else None,
                         f"Z(0) = {za}, Z(10) = {zb}"))
    else:
        T.append(G.trend("adhesion lowers density (gamma 0 -> 10 mJ/m2)", None, "no adhesion points"))
    sp = _series(points, "speed", ref)
    if len(sp) >= 2:
        a, b = phi(sp[0]), phi(sp[-1])
        T.append(G.trend("density falls with speed", b < a, f"phi({sp[0]['params']['speed']*1e3:.0f} mm/s) = {a:.3f}, "
                                                            f"phi({sp[-1]['params']['speed']*1e3:.0f} mm/s) = {b:.3f}"))
    else:
        T.append(G.trend("density falls with speed", None, "one speed only"))
    ro = _series(points, "rough", ref)
    if len(ro) >= 2:
        vals = [phi(r) for r in ro]
        T.append(G.trend("plate roughness changes density (spread > 0.03)", max(vals) - min(vals) > 0.03,
                         ", ".join(f"phi({r['params']['rough']*1e6:.0f} um) = {phi(r):.3f}" for r in ro)
                         + " (seed: smooth 0.496, 7 um 0.468, 30 um 0.540, 50 um 0.631)"))
    else:
        T.append(G.trend("plate roughness changes density (spread > 0.03)", None, "one plate only"))
    ovl = [r["metrics"].get("max_overlap_rel", float("nan")) for r in points]
    T.append(G.trend("overlaps stay below 1 % of R (chosen stiffness)", max(ovl) < 0.01,
                     f"largest sampled delta/min(R_i, R_j) = {max(ovl):.4f}"))
    return T


def figures(points: list, out: str) -> list:
    files = []
    groups = [("speed", "speed", lambda r: f"{r['params']['speed']*1e3:.0f} mm/s"),
              ("adhesion", "gamma", lambda r: f"{r['params']['gamma']*1e3:g} mJ/m2"),
              ("friction", "mu", lambda r: f"mu = {r['params']['mu']:g}"),
              ("roughness", "rough", lambda r: "smooth" if r["params"]["rough"] == 0 else f"{r['params']['rough']*1e6:.0f} um")]
    ref = [r for r in points if r["params"]["group"] == "reference"]
    for gname, key, lab in groups:
        rows = _series(points, key, ref)
        if len(rows) < 2 and not (gname == "speed" and rows):   # a smoke run still draws its one profile
            continue
        panels = []
        for mk, yl, sc in (("phi", "packing fraction [-]", 1.0), ("Z", "coordination number [-]", 1.0),
                           ("d_mean", "mean grain size [um]", 1e6)):
            panels.append({"xlabel": "x along the plate [mm]", "ylabel": yl,
                           "series": [(lab(r), np.asarray(r["cells"]["x_center"]) * 1e3,
                                       np.asarray(r["cells"][mk], float) * sc) for r in rows]})
        files.append(G.line_figure(os.path.join(out, f"seed003_cells_{gname}.png"), panels,
                                   title=f"The GranOO IN718 blade-spreading paper, reduced: {gname} (by cell along the plate)"))
    return files


def _provenance() -> dict:
    """git revision of the taichidem checkout and whether taichidem/ has uncommitted changes."""
    import subprocess
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    try:
        rev = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "-C", root, "status", "--porcelain", "taichidem"], capture_output=True,
                                    text=True).stdout.strip())
    except OSError:
        rev, dirty = "", None
    import taichi
    return {"git_revision": rev, "taichidem_dirty": dirty, "taichi": ".".join(map(str, taichi.__version__)),
            "python": sys.version.split()[0], "cpus": os.cpu_count()}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", choices=tuple(SCALES), default="gallery",
                    help="smoke: tiny CI run (< 90 s), one point; gallery: the gallery's reduced sweep; seed: the "
                    "seed's plate (4 mm x 300 um) and layer at 50 and 250 mm/s (~15,000 grains; k and the PSD's "
                    "lower cut reduced as below; about 5 + 15 min per realisation on one core)")
    ap.add_argument("--smoke", action="store_const", const="smoke", dest="scale", help="alias of --scale smoke")
    ap.add_argument("--first-seed", type=int, default=1, help="random seed of the first powder realisation")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", NAME))
    ap.add_argument("--seeds", type=int, default=1, help="random seeds per sweep point")
    ap.add_argument("--stiffness", type=float, default=None,
                    help="contact stiffness k [N/m] (default 10, seed scale 1; seed: 0.1 N/m, which overlaps far "
                    "beyond 1 %% of R here)")
    ap.add_argument("--psd-lo", type=float, default=15e-6, help="lower PSD cut [m] (seed: 7e-6)")
    ap.add_argument("--precision", choices=("f32", "f64"), default="f64")
    ap.add_argument("--sleep", action="store_true",
                    help="put the powder at rest behind the blade to sleep (SpreadingStudy.attach_sleep defaults: "
                    "at rest below 1 %% of the blade speed for 3 checks 100 steps apart, nothing within 4 d_max of "
                    "the blade or in the heap ahead of it)")
    ap.add_argument("--blade-height", type=float, default=None, metavar="M",
                    help="blade height [m] (default: the scale's, 3 mm at seed scale, 1 mm below; a heap that climbs above it spills over onto the layer)")
    ap.add_argument("--point", action="append", default=[], metavar="KEY=VALUE",
                    help="run only the sweep points with this parameter value (speed, mu, gamma, rough in SI "
                    "units, e.g. speed=0.1; repeatable)")
    ap.add_argument("--only", default="", help="comma-separated groups to run (reference, speed, adhesion, "
                    "friction, roughness); default: all")
    ap.add_argument("--checkpoint-every", type=int, default=20000, help="steps between checkpoints")
    ap.add_argument("--checkpoint", default=None, metavar="DIR",
                    help="write a checkpoint of each point every 20,000 steps into DIR/<point>_s<seed>/ and, "
                    "when one is there, continue from it (run the same command again after a kill)")
    a = ap.parse_args(argv)
    point_filter = []
    for spec in a.point:
        key, eq, val = spec.partition("=")
        if not eq or key not in ("speed", "mu", "gamma", "rough"):
            ap.error(f"--point {spec!r}: expected KEY=VALUE with KEY speed [m/s], mu [-], gamma [J/m^2] or rough [m]")
        try:
            point_filter.append((key, float(val)))
        except ValueError:
            ap.error(f"--point {spec!r}: {val!r} is not a number")
    G.CHECKPOINT_EVERY = a.checkpoint_every
    G.SLEEP = True if a.sleep else None
    # a seed-scale point runs for hours: its log gets a progress line every 10 minutes or 5 %
    G.PROGRESS = {"interval": 600.0, "percent": 5.0} if a.scale == "seed" else None
    import taichidem as td
    from taichidem import runtime
    if not runtime.is_initialized():
        td.init(arch="cpu", precision=a.precision)
    os.makedirs(a.out, exist_ok=True)
    scale = dict(SCALES[a.scale])
    if a.blade_height is not None:
        if not (a.blade_height > 0 and math.isfinite(a.blade_height)):
            ap.error(f"--blade-height={a.blade_height} [m] must be > 0")
        scale["blade_height"] = a.blade_height
    if a.stiffness is None:
        # seed scale: k = 1 N/m (10 x the seed's 0.1 N/m, 10 x softer than the gallery's 10 N/m: the
        # 15,000-grain runs at 10 N/m would take about 3 x longer, ~45 min per 50 mm/s pass on one core)
        a.stiffness = 1.0 if a.scale == "seed" else 10.0
    t0 = time.perf_counter()
    merged = []
    groups = {g for g in a.only.split(",") if g}
    for p in sweep_points(a.scale):
        if groups and p["group"] not in groups:
            continue
        if any(not math.isclose(p[k], v, rel_tol=1e-9, abs_tol=1e-15) for k, v in point_filter):
            continue
        rows = [run_point(p, scale, seed=a.first_seed + k, stiffness=a.stiffness, lo_cut=a.psd_lo,
                          checkpoint=a.checkpoint) for k in range(a.seeds)]
        keys = sorted(set().union(*[r["metrics"] for r in rows]))
        m = {k: float(np.mean([r["metrics"][k] for r in rows if k in r["metrics"]])) for k in keys}
        sd = {k: (float(np.std([r["metrics"][k] for r in rows if k in r["metrics"]], ddof=1)) if len(rows) > 1 else None)
              for k in keys}
        with warnings.catch_warnings():       # all-NaN cells (no grain) stay NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            cells = {k: np.nanmean(np.array([r["cells"][k] for r in rows], float), axis=0) for k in rows[0]["cells"]}
        merged.append({"params": dict(rows[0]["params"], seed=[r["params"]["seed"] for r in rows]), "metrics": m,
                       "metrics_std_over_seeds": sd, "cells": cells, "runs": rows,
                       "wall_time_s": sum(r["wall_time_s"] for r in rows), "n_particles": rows[0]["n_particles"],
                       "n_substrate": rows[0]["n_substrate"], "steps": [r["steps"] for r in rows]})
    trends = check_trends(merged)
    figs = figures(merged, a.out)
    wall = time.perf_counter() - t0
    result = {"example": NAME, "seed_file": "003_edbaee6be5415005.txt", "mode": a.scale,
              "groups": sorted(groups) or "all",
              "seeds_per_point": a.seeds, "stiffness_N_per_m": a.stiffness, "seed_stiffness_N_per_m": K_SEED,
              "psd": {"mean": 30e-6, "std": 10e-6, "lo": a.psd_lo, "hi": 70e-6}, "layer_above_substrate_m": scale.get("layer", LAYER),
              "precision": a.precision, "arch": "cpu", "scale": scale, "points": merged, "trends": trends,
              "figures": [os.path.basename(f) for f in figs], "wall_time_s": wall, "provenance": _provenance(),
              "units": {"packing_fraction": "-", "coordination": "-", "mean_diameter": "m", "speed": "m/s",
                        "gamma": "J/m^2", "rough": "m (substrate sphere diameter, 0 = smooth)"}}
    G.write_json(os.path.join(a.out, "results.json"), result)
    print(f"{NAME}: {len(merged)} points, wall {wall:.0f} s, results in {a.out}/results.json", flush=True)
    return result


if __name__ == "__main__":
    main()
