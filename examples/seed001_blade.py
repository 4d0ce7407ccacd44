"""Gallery 001: Amrapurkar's EDEM thesis -- blade spreading of stainless-steel powder, Hertz-Mindlin + JKR.

A blade pushes a heap off a raised feed plate (the stepped bed: the blade edge runs just above the feed
plate, the build plate lies ``gap`` below it) over a build plate with periodic sides. Reduced sweep of
the seed's table 4.2: packing density (box bin, eq 5.3) and mass flow rate under the blade (eq 5.2)
versus gap/D and blade speed, plus COR 0.32 vs 0.64, JKR surface energy 0 / 1.2 / 1.4 / 1.6 mJ/m^2
and the normal vs capped PSD (M 90, SD 18 um, capped 60-120 um); angle of repose of the heap ahead of
the blade. Seed table 4.1 gives mu_s = 0.5, its text 0.05: ``--friction-preset table|text``.

Run ``python examples/seed001_blade.py`` (gallery scale, ~15 min on 2 shared cores), ``--smoke`` (CI,
< 90 s). Writes ``results.json`` and PNG figures into ``--out`` (default examples/out/seed001_blade).
SI units inside; the tables print D-normalised gaps, m/s, kg/s, degrees.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _blade_gallery as G  # noqa: E402

NAME = "seed001_blade"
D = 90e-6                     # nominal particle diameter [m] (seed: M 90 um)
REF_GAP, REF_SPEED = 4.0, 0.05   # reference point of the COR / cohesion / PSD comparisons
#: windows of the packing-density profile along the bed: 8 × 0.1 L over the box's 0.1-0.9 L (15 D each on a
#: 150 D bed, ~600 grains of a 4 D layer: enough that a window's PD is not dominated by single grains)
PROFILE_WINDOWS = 8
FRICTION_PRESETS = {"table": 0.5, "text": 0.05}   # Amrapurkar's thesis table 4.1 vs the text of section 4.1


def powder(*, restitution=0.64, surface_energy=1.4e-3, friction=0.5, youngs_modulus=5e7):
    """Stainless steel of Amrapurkar's thesis table 4.1 (rho 7980 kg/m^3, nu 0.3, mu_r 0.01) with E reduced to
    ``youngs_modulus`` [Pa] (seed: 2.1 GPa, itself reduced from 211 GPa; here 0.05 GPa by default)."""
    import taichidem as td
    return td.Material("ss316", density=7980.0, youngs_modulus=youngs_modulus, poisson_ratio=0.3,
                       restitution=restitution, friction=friction, rolling_friction=0.01,
                       surface_energy=surface_energy)


def make_psd(kind: str):
    """``normal``: N(90, 18) um cut at 36-162 um (mu - 3 sigma, mu + 4 sigma; 0.14 % of the parent
    normal removed; a finite support keeps the domain, the periodic width and the time step bounded);
    ``capped``: truncated
    at 60-120 um (Amrapurkar's thesis fig 5.15)."""
    from taichidem import psd
    if kind == "normal":
        return psd.TruncatedNormal(90e-6, 18e-6, 36e-6, 162e-6)
    if kind == "capped":
        return psd.TruncatedNormal(90e-6, 18e-6, 60e-6, 120e-6)
    raise ValueError(f"psd kind {kind!r} must be 'normal' or 'capped'")


def model():
    """Hertz-Mindlin with JKR (EDEM V1, non-hysteretic) + EDEM standard rolling friction. gamma = 0 is
    plain Hertz-Mindlin (same compiled model)."""
    import taichidem as td
    m = td.models
    return m.ContactModel(normal=m.NormalJKR(), damping=m.DampingRestitution(), tangential=m.TangentialMindlin(),
                          rolling=m.RollingConstantTorque())


SCALES = {
    # plate 15 D x periodic width 4 D (seed: 600 D x 10 D); a long, low accumulation bed ahead of the blade
    "gallery": dict(plate_length=15 * D, width=4 * D, heap_length=1.4e-3, heap_height=0.65e-3,
                    heap_fraction=0.35, settle_time=0.004, sample_dt=1e-3),
    # the seed's bed, 600 D x 10 D periodic (54 mm x 0.9 mm); the heap (8 mm x 5 mm at 0.35, ~29,000
    # grains) holds ~1.3 x the powder of a 4 D layer at 0.55. Reduced: E (powder(): 0.05 GPa, seed 2.1 GPa)
    # the seed's blade is 90 D high (8.1 mm): the 5 mm heap must not spill over it (the 1.5 mm blade of the
    # smaller scales would let it)
    "seed": dict(plate_length=600 * D, width=10 * D, heap_length=8e-3, heap_height=5e-3,
                 heap_fraction=0.35, settle_time=0.04, sample_dt=5e-3, blade_height=90 * D),
    "smoke": dict(plate_length=6 * D, width=4 * D, heap_length=0.45e-3, heap_height=0.4e-3,
                  heap_fraction=0.33, settle_time=0.003, sample_dt=0.5e-3),
}


def run_point(p: dict, scale: dict, *, seed: int, friction: float, dt_fraction: float,
              checkpoint: str | None = None) -> dict:
    """One spreading pass for the parameters ``p`` (gap_D, speed [m/s], cor, gamma [J/m^2], psd)."""
    from taichidem.spreading import blade_study
    from taichidem.triggers import Every
    gap = p["gap_D"] * D
    mat = powder(restitution=p["cor"], surface_energy=p["gamma"], friction=friction)
    P = make_psd(p["psd"])
    dmin = P.support()[0]
    st = blade_study(material=mat, psd=P, gap=gap, blade_speed=p["speed"], plate_length=scale["plate_length"],
                     width=scale["width"], heap_length=scale["heap_length"], heap_height=scale["heap_height"],
                     heap_fraction=scale["heap_fraction"], blade_height=scale.get("blade_height", 1.5e-3),
                     step_height=gap - 0.25 * dmin, seed=seed)
    G.fast_wall_motions(st.scene)      # workaround: pure-Python wall poses dominate small runs
    t0 = time.perf_counter()
    # a gap below the largest grain (1.5 D against d_max = 1.8 D) jams grains between the blade edge and
    # the plate, squeezed to overlaps of 0.27-0.32 R at gallery scale, as the seed's rigid EDEM blade would
    # too: there the overlap guard (0.25 R) warns instead of stopping the run, and the sampler's
    # max_overlap_rel reports the overlaps with the point's results
    guards = {"overlap": "warn"} if gap < P.support()[1] else None
    sim = st.build(model(), dt_fraction=dt_fraction, guards=guards)
    L = st.plate_length
    sampler = G.StrokeSampler(st, x_lo=0.15 * L, x_hi=0.85 * L + 0.2e-3, floor=0.0, toe_height=0.0)
    sim.add_operation(sampler, Every(time=scale["sample_dt"]))
    # checkpoint: one directory per point and seed; a killed run started again continues from it
    ck = os.path.join(checkpoint, G.point_tag(p, seed)) if checkpoint else None
    lm, steps = G.run_study(st, settle_time=scale["settle_time"], checkpoint=ck,
                            checkpoint_every=G.CHECKPOINT_EVERY)
    wall = st.resume_info.get("wall_time_s", time.perf_counter() - t0)
    snap = sim.snapshot(contacts=True)
    box = G.layer_box_packing(snap, x_range=(0.1 * L, 0.9 * L), width=st.width, z_range=(0.0, gap))
    # the same box in PROFILE_WINDOWS equal windows along the bed: how the packing density depends on
    # where it is measured, i.e. on how far the blade had travelled (the bed length a shorter bed stops at)
    edges = np.linspace(0.1 * L, 0.9 * L, PROFILE_WINDOWS + 1)
    profile = {"x_m": [float(0.5 * (a + b)) for a, b in zip(edges[:-1], edges[1:])],
               "window_m": float(edges[1] - edges[0]),
               "pd": [float(G.layer_box_packing(snap, x_range=(a, b), width=st.width, z_range=(0.0, gap))["phi_box"])
                      for a, b in zip(edges[:-1], edges[1:])]}
    acc = G.accounting(st, sim)
    nan = float("nan")
    m = {"packing_density": box["phi_box"], "phi_mean": lm.get("phi_mean", 0.0 if lm.get("layer_empty") else nan),
         "phi_std": lm.get("phi_std", nan), "Rq": lm.get("Rq", nan), "coverage": lm.get("coverage", nan),
         "coordination": lm.get("coordination", nan),
         # the layer's interior (one mean diameter in from the plate and from the mean surface)
         "phi_core": lm.get("phi_core", nan), "layer_height": lm.get("layer_height", nan)}
    s = sampler.summary()
    m.update({"mfr_abs": s["mfr_abs"], "mfr_rel": s["mfr_rel"], "repose_deg": s["repose_deg"],
              "max_overlap_rel": s["max_overlap_rel"], "p99_overlap_rel": s["p99_overlap_rel"]})
    good, bad = G.finite_metrics(m)
    out = {"params": dict(p, gap=gap, seed=seed, friction=friction, youngs_modulus=mat.youngs_modulus),
           "metrics": good, "unmeasured": bad, "accounting": acc,
           "samples": {"n": s["n_samples"], "repose": s["repose_samples"]},
           "wall_time_s": wall, "resumed_from_step": st.resume_info["resumed_from_step"], "sleep": st.resume_info.get("sleep", False), "steps": steps, "layer_empty": bool(lm.get("layer_empty", False)), "dt_s": float(sim.dt),
           "n_particles": acc["inserted"], "sim_time_s": float(sim.time), "pd_profile": profile}
    print(f"  gap {p['gap_D']:.1f}D v {p['speed']:.3f} m/s e {p['cor']:.2f} gamma {p['gamma']*1e3:.1f} mJ/m2 "
          f"psd {p['psd']:6s}: PD {m['packing_density']:.3f} MFR {m['mfr_abs']*1e3:.3g} g/s "
          f"AOR {m['repose_deg']:.1f} deg  N {acc['inserted']} steps {steps} {wall:.0f} s", flush=True)
    sim.close()
    return out


def sweep_points(smoke: bool) -> list:
    base = dict(cor=0.64, gamma=1.4e-3, psd="normal")
    if smoke:
        return [dict(base, gap_D=4.0, speed=0.05, group="gap_speed")]
    pts = [dict(base, gap_D=g, speed=v, group="gap_speed") for g in (1.5, 2.5, 4.0) for v in (0.05, 0.16)]
    pts.append(dict(base, gap_D=4.0, speed=0.10, group="gap_speed"))
    # the other parameters at the point where a full layer forms at this scale (seed 5.2.3: gap 3 D, 0.05 m/s)
    ref = dict(base, gap_D=4.0, speed=0.05)
    pts += [dict(ref, cor=0.32, group="cor"), dict(ref, gamma=0.0, group="cohesion"),
            dict(ref, gamma=1.6e-3, group="cohesion"),
            dict(ref, psd="capped", group="psd")]
    return pts


def _mean(rows, key):
    v = [r["metrics"].get(key) for r in rows]
    v = [x for x in v if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else float("nan")


def _find(points, **kw):
    return [r for r in points if all(abs(r["params"][k] - v) < 1e-12 if isinstance(v, float) else r["params"][k] == v
                                     for k, v in kw.items())]


def check_trends(points: list) -> list:
    """Directions of the trends of Amrapurkar's thesis on the measured points."""
    T = []
    gs = sorted({r["params"]["gap_D"] for r in points if r["params"]["group"] == "gap_speed"})
    vs = sorted({r["params"]["speed"] for r in points if r["params"]["group"] == "gap_speed"})
    core = [r for r in points if r["params"]["group"] == "gap_speed"]
    # gap trends: average over the speeds run at every gap; speed trends: the slowest and fastest of those
    common_v = [v for v in vs if all(_find(core, gap_D=g, speed=v) for g in gs)]
    cv = lambda rows: [r for r in rows if r["params"]["speed"] in common_v]  # noqa: E731
    if len(gs) >= 2:
        lo, hi = _mean(cv(_find(core, gap_D=gs[0])), "packing_density"), _mean(cv(_find(core, gap_D=gs[-1])), "packing_density")
        T.append(G.trend("packing density rises with gap", hi > lo,
                         f"PD(gap {gs[0]}D) = {lo:.3f}, PD(gap {gs[-1]}D) = {hi:.3f} (mean over {common_v} m/s)"))
        lo, hi = _mean(cv(_find(core, gap_D=gs[0])), "mfr_abs"), _mean(cv(_find(core, gap_D=gs[-1])), "mfr_abs")
        T.append(G.trend("mass flow rate rises with gap", hi > lo,
                         f"MFR(gap {gs[0]}D) = {lo*1e3:.3g} g/s, MFR(gap {gs[-1]}D) = {hi*1e3:.3g} g/s"))
    else:
        T.append(G.trend("packing density rises with gap", None, "one gap only"))
    if len(common_v) >= 2:
        v0, v1 = common_v[0], common_v[-1]
        lo, hi = _mean(_find(core, speed=v0), "packing_density"), _mean(_find(core, speed=v1), "packing_density")
        T.append(G.trend("packing density falls with blade speed", hi < lo,
                         f"PD({v0} m/s) = {lo:.3f}, PD({v1} m/s) = {hi:.3f} (mean over gaps {gs} D)"))
        lo, hi = _mean(_find(core, speed=v0), "mfr_abs"), _mean(_find(core, speed=v1), "mfr_abs")
        T.append(G.trend("mass flow rate rises with blade speed", hi > lo,
                         f"MFR({v0} m/s) = {lo*1e3:.3g} g/s, MFR({v1} m/s) = {hi*1e3:.3g} g/s (mean over gaps {gs} D)"))
    else:
        T.append(G.trend("packing density falls with blade speed", None, "one speed only"))
    ref = _find(core, gap_D=REF_GAP, speed=REF_SPEED)
    cor = [r for r in points if r["params"]["group"] == "cor"]
    if ref and cor:
        a, b = _mean(ref, "packing_density"), _mean(cor, "packing_density")
        T.append(G.trend("COR barely matters (|dPD| < 0.05)", abs(a - b) < 0.05, f"PD(e=0.64) = {a:.3f}, PD(e=0.32) = {b:.3f}"))
    else:
        T.append(G.trend("COR barely matters (|dPD| < 0.05)", None, "no COR point"))
    coh = {r["params"]["gamma"]: r for r in points if r["params"]["group"] == "cohesion"}
    for r in ref:
        coh.setdefault(r["params"]["gamma"], r)
    if 0.0 in coh and 1.6e-3 in coh:
        a, b = coh[0.0]["metrics"]["packing_density"], coh[1.6e-3]["metrics"]["packing_density"]
        T.append(G.trend("cohesion lowers packing (gamma 0 -> 1.6 mJ/m2)", b < a, f"PD(0) = {a:.3f}, PD(1.6) = {b:.3f}"))
        g = sorted(coh)
        hi2 = [x for x in g if x > 0][-2:]
        T.append(G.trend(f"packing falls with surface energy {hi2[0]*1e3:g} -> {hi2[-1]*1e3:g} mJ/m2",
                         coh[hi2[-1]]["metrics"]["packing_density"] < coh[hi2[0]]["metrics"]["packing_density"]
                         if len(hi2) == 2 else None,
                         ", ".join(f"PD({x*1e3:.1f}) = {coh[x]['metrics']['packing_density']:.3f}" for x in g)))
        ra, rb = coh[0.0]["metrics"].get("repose_deg"), coh[1.6e-3]["metrics"].get("repose_deg")
        T.append(G.trend("cohesion raises the heap repose angle", (rb > ra) if (ra is not None and rb is not None) else None,
                         f"AOR(0) = {ra}, AOR(1.6) = {rb} deg"))
    else:
        T.append(G.trend("cohesion lowers packing (gamma 0 -> 1.6 mJ/m2)", None, "no cohesion points"))
    cap = [r for r in points if r["params"]["group"] == "psd"]
    if ref and cap:
        a, b = _mean(ref, "packing_density"), _mean(cap, "packing_density")
        T.append(G.trend("capping the PSD raises packing", b > a, f"PD(normal) = {a:.3f}, PD(capped 60-120) = {b:.3f}"))
    else:
        T.append(G.trend("capping the PSD raises packing", None, "no capped-PSD point"))
    aor = [r["metrics"]["repose_deg"] for r in core if "repose_deg" in r["metrics"]]
    if len(aor) >= 2:
        T.append(G.trend("repose angle independent of gap and speed (spread < 6 deg)", max(aor) - min(aor) < 6.0,
                         f"AOR {min(aor):.1f}-{max(aor):.1f} deg over {len(aor)} points (seed: 23-25 deg)"))
    else:
        T.append(G.trend("repose angle independent of gap and speed (spread < 6 deg)", None, "fewer than 2 AOR values"))
    return T


def figures(points: list, out: str) -> list:
    core = [r for r in points if r["params"]["group"] == "gap_speed"]
    vs = sorted({r["params"]["speed"] for r in core})
    files = []
    def series(key, scale=1.0):
        S = []
        for v in vs:
            rows = sorted(_find(core, speed=v), key=lambda r: r["params"]["gap_D"])
            S.append((f"{v:.2f} m/s", [r["params"]["gap_D"] for r in rows],
                      [r["metrics"].get(key, float("nan")) * scale for r in rows]))
        return S
    files.append(G.line_figure(os.path.join(out, "seed001_pd_mfr_gap_speed.png"), [
        {"xlabel": "gap / D", "ylabel": "packing density [-]", "series": series("packing_density")},
        {"xlabel": "gap / D", "ylabel": "MFR under blade [g/s]", "series": series("mfr_abs", 1e3)},
        {"xlabel": "gap / D", "ylabel": "heap repose angle [deg]", "series": series("repose_deg")}],
        title="Amrapurkar's thesis, reduced: blade, Hertz-Mindlin + JKR (1.4 mJ/m2), e = 0.64"))
    ref = _find(core, gap_D=REF_GAP, speed=REF_SPEED)
    other = [r for r in points if r["params"]["group"] != "gap_speed"]
    if ref and other:
        coh = sorted([r for r in other if r["params"]["group"] == "cohesion"] + ref, key=lambda r: r["params"]["gamma"])
        extra = [r for r in other if r["params"]["group"] in ("cor", "psd")]
        files.append(G.line_figure(os.path.join(out, "seed001_cohesion_cor_psd.png"), [
            {"xlabel": "surface energy [mJ/m2]", "ylabel": "packing density [-]",
             "series": [(f"gap {REF_GAP:g}D, {REF_SPEED} m/s", [r["params"]["gamma"] * 1e3 for r in coh],
                         [r["metrics"]["packing_density"] for r in coh])]},
            {"xlabel": "surface energy [mJ/m2]", "ylabel": "heap repose angle [deg]",
             "series": [(f"gap {REF_GAP:g}D, {REF_SPEED} m/s", [r["params"]["gamma"] * 1e3 for r in coh],
                         [r["metrics"].get("repose_deg", float("nan")) for r in coh])]},
            {"xlabel": "0: reference, 1: e = 0.32, 2: capped PSD", "ylabel": "packing density [-]",
             "series": [("PD", list(range(1 + len(extra))),
                         [ref[0]["metrics"]["packing_density"]] + [r["metrics"]["packing_density"] for r in extra])]}],
            title="Amrapurkar's thesis, reduced: cohesion, restitution and PSD capping"))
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
    ap.add_argument("--scale", choices=("smoke", "gallery", "seed"), default="gallery",
                    help="smoke: tiny CI run (<= 90 s); gallery: the gallery's reduced size; seed: the seed's 600 D x 10 D bed (~29,000 grains, E reduced to 0.05 GPa; hours per point on one core)")
    ap.add_argument("--smoke", action="store_const", const="smoke", dest="scale", help="alias of --scale smoke")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", NAME))
    ap.add_argument("--seeds", type=int, default=1, help="random seeds per sweep point")
    ap.add_argument("--first-seed", type=int, default=1, help="first random seed (seeds first..first+seeds-1)")
    ap.add_argument("--friction-preset", choices=sorted(FRICTION_PRESETS), default="table",
                    help="mu_s: 'table' = 0.5 (seed table 4.1, default), 'text' = 0.05 (seed section 4.1)")
    ap.add_argument("--dt-fraction", type=float, default=0.3, help="dt as a fraction of the Rayleigh time")
    ap.add_argument("--precision", choices=("f32", "f64"), default="f64")
    ap.add_argument("--sleep", action="store_true",
                    help="put the powder at rest behind the blade to sleep (SpreadingStudy.attach_sleep defaults: "
                    "at rest below 1 %% of the blade speed for 3 checks 100 steps apart, nothing within 4 d_max of "
                    "the blade or in the heap ahead of it)")
    ap.add_argument("--only", default="", help="comma-separated groups to run (gap_speed, cor, cohesion, psd; "
                    "'reference' = the gap 4 D, 0.05 m/s point alone); default: all")
    ap.add_argument("--from-results", action="store_true",
                    help="no simulation: re-evaluate the trends and figures of OUT/results.json")
    ap.add_argument("--checkpoint-every", type=int, default=20000, help="steps between checkpoints")
    ap.add_argument("--checkpoint", default=None, metavar="DIR",
                    help="write a checkpoint of each point every 20,000 steps into DIR/<point>_s<seed>/ and, "
                    "when one is there, continue from it (run the same command again after a kill)")
    ap.add_argument("--bed-length", type=float, default=None, metavar="D",
                    help="bed (plate) length in nominal diameters D = 90 um (default: the scale's; seed 600 D); "
                    "the blade and the heap stay the scale's")
    ap.add_argument("--point", action="append", default=[], metavar="KEY=VALUE",
                    help="run only the sweep points with this parameter value (e.g. gap_D=4; repeatable)")
    a = ap.parse_args(argv)
    if a.bed_length is not None and not (a.bed_length > 0 and math.isfinite(a.bed_length)):
        ap.error(f"--bed-length={a.bed_length} [D] must be a positive number of diameters")
    G.CHECKPOINT_EVERY = a.checkpoint_every
    G.SLEEP = True if a.sleep else None
    # a seed-scale point runs for hours: its log gets a progress line every 10 minutes or 5 %
    G.PROGRESS = {"interval": 600.0, "percent": 5.0} if a.scale == "seed" else None
    a.smoke = a.scale == "smoke"
    if a.from_results:
        import json
        path = os.path.join(a.out, "results.json")
        with open(path) as fh:
            result = json.load(fh)
        result["trends"] = check_trends(result["points"])
        result["figures"] = [os.path.basename(f) for f in figures(result["points"], a.out)]
        G.write_json(path, result)
        return result
    import taichidem as td
    from taichidem import runtime
    if not runtime.is_initialized():
        td.init(arch="cpu", precision=a.precision)
    os.makedirs(a.out, exist_ok=True)
    scale = dict(SCALES[a.scale])
    if a.bed_length is not None:
        scale["plate_length"] = a.bed_length * D
    mu = FRICTION_PRESETS[a.friction_preset]
    t0 = time.perf_counter()
    groups = {g for g in a.only.split(",") if g}

    def wanted(p):
        is_ref = p["group"] == "gap_speed" and p["gap_D"] == REF_GAP and p["speed"] == REF_SPEED
        for spec in a.point:
            key, _, val = spec.partition("=")
            if key not in p or not math.isclose(float(p[key]), float(val), rel_tol=1e-9):
                return False
        return not groups or p["group"] in groups or ("reference" in groups and is_ref)
    pts = []
    for p in sweep_points(a.smoke):
        if not wanted(p):
            continue
        for k in range(a.seeds):
            pts.append(run_point(p, scale, seed=a.first_seed + k, friction=mu, dt_fraction=a.dt_fraction,
                                 checkpoint=a.checkpoint))
    # average over seeds: one entry per sweep point with the per-seed rows kept
    merged = []
    for p in filter(wanted, sweep_points(a.smoke)):
        rows = [r for r in pts if all(r["params"][k] == v for k, v in p.items())]
        keys = sorted(set().union(*[r["metrics"] for r in rows]))
        m = {k: float(np.mean([r["metrics"][k] for r in rows if k in r["metrics"]])) for k in keys}
        sd = {k: float(np.std([r["metrics"][k] for r in rows if k in r["metrics"]], ddof=1)) if len(rows) > 1 else None
              for k in keys}
        merged.append({"params": dict(rows[0]["params"], seed=[r["params"]["seed"] for r in rows]), "metrics": m,
                       "metrics_std_over_seeds": sd, "runs": rows, "wall_time_s": sum(r["wall_time_s"] for r in rows),
                       "n_particles": rows[0]["n_particles"], "steps": [r["steps"] for r in rows]})
    trends = check_trends(merged)
    figs = figures(merged, a.out)
    wall = time.perf_counter() - t0
    result = {"example": NAME, "seed_file": "001_56a4aa710273bd22.txt", "mode": a.scale,
              "seeds_per_point": a.seeds, "groups": sorted(groups) or "all", "friction_preset": a.friction_preset, "mu_s": mu,
              "precision": a.precision, "arch": "cpu", "dt_fraction_rayleigh": a.dt_fraction,
              "scale": {k: v for k, v in scale.items()}, "D_nominal_m": D,
              "points": merged, "trends": trends, "figures": [os.path.basename(f) for f in figs],
              "wall_time_s": wall, "provenance": _provenance(), "units": {"packing_density": "-", "mfr_abs": "kg/s", "mfr_rel": "kg/s",
                                             "repose_deg": "deg", "speed": "m/s", "gap": "m", "gamma": "J/m^2"}}
    G.write_json(os.path.join(a.out, "results.json"), result)
    print(f"{NAME}: {len(merged)} points, wall {wall:.0f} s, results in {a.out}/results.json", flush=True)
    return result


if __name__ == "__main__":
    main()
