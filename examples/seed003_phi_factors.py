"""Which factor sets the packing of the blade-spread IN718 layer (GranOO IN718 blade-spreading paper)?

One blade pass of the paper's reference point (30 um rough plate, 300 um periodic width, its PSD cut at
15-70 um, linear spring, e = 0.1, mu = 0.3, gamma = 0, 50 mm/s) on a shorter plate section (default 1.5 mm)
with one factor changed at a time (``--factor``), and every packing-fraction definition evaluated on the
same final bed:

* ``phi_gap``: solid volume of the free grains (the exact part of each sphere in the box) over the nominal
  layer from the plate's base to the blade edge, x from 0.1 to 0.9 L (``bed_metrics`` ``phi_mean``).
* ``phi_paper``: the paper's section 2.4 definition, the volume of the grains whose centre lies in a cell
  (whole grains) over the cell volume, cells of 0.25 mm x full width x base-to-blade-edge, inner cells;
  ``phi_paper_sub``: the same counting the fixed substrate spheres as grains of the cell
  (``packing_fraction_grid(count="centre")``).
* ``phi_below_surface`` and ``layer_height``: solid fraction between the base and the mean surface.
* ``phi_core``: the exact solid fraction of the layer's interior, from the top of the substrate spheres
  + one mean diameter up to the mean surface - one mean diameter (no wall or surface effect).
* ``profile``: phi(z) in 10 um slabs.

Factors: ``ref``; ``mu0`` (grain-grain and wall friction 0); ``wallmu0`` (blade, plate and substrate
friction 0); ``roll`` (rolling resistance mu_r = 0.1, EDEM constant torque); ``e09`` (restitution 0.9);
``vreg`` (regularisation velocity 1e-2 m/s instead of 1e-4 m/s); ``relax`` (the reference, measured again
after ``--relax`` s more); ``heap2`` (heap twice as long); ``flat`` (the same powder as a low bed,
2.5 x longer and 0.4 x as high, as on the paper's first plate); ``v250`` and ``v250flat`` (250 mm/s, tall
heap / low bed). Writes one JSON per run into ``--out``.
Run: ``python examples/seed003_phi_factors.py --factor ref --out OUT`` (about 1-3 min on one thread).
SI units inside.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _blade_gallery as G  # noqa: E402
import seed003_blade_adhesion as S  # noqa: E402

FACTORS = ("ref", "mu0", "wallmu0", "roll", "e09", "vreg", "relax", "heap2", "flat", "v250", "v250flat")


def definitions(snap, *, L, W, gap, d_sub, cell=0.25e-3) -> dict:
    """Every packing-fraction definition on one final bed (see the module docstring)."""
    from taichidem import metrics
    from taichidem.spreading import bed_metrics
    x, r, fx = snap["position"], snap["radius"], snap["fixed"]
    free = ~fx
    out = {}
    bm = bed_metrics({"position": x[free], "radius": r[free]}, x_range=(0.1 * L, 0.9 * L), width=W,
                     layer_top=gap, floor=0.0, periodic_y=W)
    out.update(phi_gap=bm["phi_mean"], layer_height=bm["layer_height"], phi_below_surface=bm["phi_below_surface"])
    n = int(round(L / cell))
    xe = np.linspace(0.0, L, n + 1)
    ye = [-0.5 * W, 0.5 * W]
    ze = [0.0, gap]
    inner = slice(1, n - 1)
    for key, sel, count in (("phi_paper", free, "centre"), ("phi_exact", free, "exact"),
                            ("phi_paper_sub", slice(None), "centre"), ("phi_exact_sub", slice(None), "exact")):
        g = metrics.packing_fraction_grid(x[sel], r[sel], x_edges=xe, y_edges=ye, z_edges=ze, periodic_y=W,
                                          count=count)
        out[key] = float(g.phi[inner, 0, 0].mean())
        out[key + "_cells"] = g.phi[:, 0, 0].tolist()
    dm = float(np.mean(2 * r[free]))
    zlo, zhi = d_sub + dm, bm["layer_height"] - dm
    out["phi_core"] = (metrics.packing_fraction_box(x[free], r[free], lo=[0.1 * L, -0.5 * W, zlo],
                                                    hi=[0.9 * L, 0.5 * W, zhi], periodic_y=W)
                       if zhi > zlo else float("nan"))
    out["core_z"] = [zlo, zhi]
    zs = np.arange(0.0, gap + 1e-12, 10e-6)
    zc, prof = metrics.packing_fraction_profile(x[free], r[free], z_edges=zs, x_range=(0.1 * L, 0.9 * L),
                                                y_range=(-0.5 * W, 0.5 * W), periodic_y=W)
    out["profile_z"], out["profile_phi"] = zc.tolist(), prof.tolist()
    on = free & (x[:, 0] > 0.1 * L) & (x[:, 0] < 0.9 * L) & (x[:, 2] < gap)
    if "contact_pairs" in snap:
        z = metrics.coordination_numbers(snap["contact_pairs"][snap["contact_touching"]], len(r))
        out["coordination"] = float(z[on].mean()) if on.any() else float("nan")
    out["n_layer"] = int(on.sum())
    return out


COLUMNS = (("phi_gap", "φ̄ (gap)"), ("phi_paper", "φ paper (by centre)"),
           ("phi_paper_sub", "φ paper + substrate"), ("phi_below_surface", "φ below surface"),
           ("phi_core", "φ core"), ("layer_height", "layer height [µm]"), ("coordination", "Z"))


def summarize(folders, out_json: str | None = None) -> str:
    """A markdown table (one row per run, the 1.5 mm reference first; runs on another plate length are
    labelled with it) of every run JSON in ``folders``, with each value's difference from the reference
    on the same plate length; the rows are also written to ``out_json``."""
    rows = {}
    for folder in folders:
        for name in sorted(os.listdir(folder)):
            if not (name.endswith(".json") and "_s" in name):
                continue
            with open(os.path.join(folder, name)) as fh:
                r = json.load(fh)
            tag = "" if abs(r["plate"] - 1.5e-3) < 1e-9 else f" ({r['plate'] * 1e3:g} mm plate)"
            if "after_relax" in r:
                rows.setdefault("ref" + tag, r)
                rows[f"relax {r['relax_s'] * 1e3:.0f} ms" + tag] = dict(r, after_pass=r["after_relax"])
            else:
                rows[r["factor"] + tag] = r
    order = [k for k in ("ref", "relax 50 ms") if k in rows] + [k for k in rows if k not in ("ref", "relax 50 ms")]
    refs = {k[3:]: r["after_pass"] for k, r in rows.items() if k.startswith("ref")}   # per plate tag
    lines = ["| factor | " + " | ".join(c[1] for c in COLUMNS) + " | on plate / removed | wall [s] |",
             "|---" * (len(COLUMNS) + 3) + "|"]
    table = []
    for k in order:
        a = rows[k]["after_pass"]
        tag = k[k.index(" ("):] if " (" in k else ""
        ref = refs.get(tag, {})
        cells = []
        for key, _ in COLUMNS:
            v = a.get(key, float("nan"))
            if key == "layer_height":
                cells.append(f"{v * 1e6:.0f}")
            elif key == "coordination":
                cells.append(f"{v:.2f}")
            else:
                d = v - ref.get(key, float("nan")) if not k.startswith("ref") else float("nan")
                cells.append(f"{v:.3f}" + (f" ({d:+.3f})" if math.isfinite(d) else ""))
        acc = rows[k]["accounting"]
        lines.append(f"| {k} | " + " | ".join(cells) + f" | {acc['on_plate']} / {acc['removed']} | "
                     f"{rows[k]['wall_s']:.0f} |")
        table.append({"factor": k, **{key: a.get(key) for key, _ in COLUMNS}, "accounting": acc,
                      "speed": rows[k]["speed"], "plate": rows[k]["plate"], "width": rows[k]["width"],
                      "heap": rows[k]["heap"], "stiffness": rows[k]["stiffness"], "seed": rows[k]["seed"],
                      "profile_z": a["profile_z"], "profile_phi": a["profile_phi"], "wall_s": rows[k]["wall_s"],
                      "bed_max_overlap_rel": rows[k].get("bed_max_overlap_rel")})
    md = "\n".join(lines)
    if out_json:
        G.write_json(out_json, {"rows": table, "units": {"layer_height": "m", "phi_*": "-", "profile_z": "m",
                                                         "speed": "m/s", "plate": "m", "width": "m", "heap": "m",
                                                         "stiffness": "N/m", "wall_s": "s"}})
    return md


def profile_figure(folders, path: str) -> str:
    """phi(z) [-] against the height above the plate's base [um] of every run in ``folders`` (PNG)."""
    series = []
    for folder in folders:
        for name in sorted(os.listdir(folder)):
            if name.endswith(".json") and "_s" in name:
                with open(os.path.join(folder, name)) as fh:
                    r = json.load(fh)
                a = r["after_pass"]
                lab = ("ref" if r["factor"] == "relax" else r["factor"]) + ("" if abs(r["plate"] - 1.5e-3) < 1e-9 else f" ({r['plate'] * 1e3:g} mm)")
                series.append((lab, np.asarray(a["profile_z"]) * 1e6, np.asarray(a["profile_phi"])))
    if not G._have_mpl():
        return G.line_figure(path, [{"xlabel": "height above the plate's base [um]", "ylabel": "phi(z) [-]",
                                     "series": series}])
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4.0), dpi=100)
    for lab, z, phi in series:
        ax.plot(z, phi, "o-", ms=3, label=lab)
    ax.axhline(0.60, color="k", lw=0.8, ls="--")
    ax.text(2, 0.61, "paper: > 0.60 at 50 mm/s", fontsize=8)
    ax.axvline(30, color="grey", lw=0.8, ls=":")
    ax.axvline(280, color="grey", lw=0.8, ls=":")
    ax.text(32, 0.02, "substrate tops", fontsize=7, color="grey")
    ax.text(235, 0.72, "blade edge", fontsize=7, color="grey")
    ax.set_xlabel("height above the plate's base [um]")
    ax.set_ylabel("phi(z) [-] (10 um slabs, x = 0.1-0.9 L)")
    ax.set_ylim(0, 0.75)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--factor", choices=FACTORS, default="ref")
    ap.add_argument("--plate", type=float, default=1.5e-3, help="plate length [m]")
    ap.add_argument("--width", type=float, default=0.3e-3, help="periodic width [m]")
    ap.add_argument("--heap", type=float, default=1.0e-3, help="heap length and height [m]")
    ap.add_argument("--stiffness", type=float, default=S.K_SEED, help="contact stiffness k [N/m]")
    ap.add_argument("--relax", type=float, default=0.05, help="extra time after the pass for --factor relax [s]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="phi_factors")
    ap.add_argument("--summary", metavar="DIR", nargs="+", help="print the table of the runs in the DIRs (and "
                    "--json) and exit")
    ap.add_argument("--json", help="with --summary: write the rows to this JSON file")
    ap.add_argument("--png", help="with --summary: draw the phi(z) profiles of the runs into this PNG")
    a = ap.parse_args(argv)
    if a.summary:
        print(summarize(a.summary, a.json))
        if a.png:
            profile_figure(a.summary, a.png)
        return {}
    import taichidem as td
    from taichidem.geometry.builders import rough_substrate
    from taichidem.spreading import blade_study
    td.init(arch="cpu", precision="f64", cpu_threads=1)
    f = a.factor
    speed = 0.25 if f.startswith("v250") else 0.05
    mu = 0.0 if f == "mu0" else 0.3
    mat = S.powder(stiffness=a.stiffness, friction=mu, restitution=0.9 if f == "e09" else 0.1)
    if f == "roll":
        mat = mat.replace(rolling_friction=0.1)
    wmat = mat.replace(name="in718_wall", friction=0.0) if f == "wallmu0" else None
    P = S.make_psd(15e-6)
    L, W, ds = a.plate, a.width, 30e-6
    gap = S.LAYER_SEED + 0.5 * ds
    hl, hh = (2 * a.heap if f == "heap2" else a.heap), a.heap
    if f in ("flat", "v250flat"):
        hl, hh = 2.5 * a.heap, 0.4 * a.heap
    sub = rough_substrate(length=L, width=W, sphere_diameter=ds, pattern="regular")
    st = blade_study(material=mat, psd=P, gap=gap, blade_speed=speed, plate_length=L, width=W, heap_length=hl,
                     heap_height=hh, heap_fraction=0.35, blade_height=1.0e-3,
                     step_height=gap - 0.25 * P.support()[0], substrate=sub, seed=a.seed,
                     overtravel=0.2e-3 + 2 * 70e-6, wall_material=wmat)
    m = td.models
    model = m.ContactModel(normal=m.NormalHooke(), damping=m.DampingRestitution(clip=False),
                           cohesion=m.CohesionConstantAdhesion(factor=1.0),
                           tangential=m.TangentialRegularizedCoulomb(v_reg=1e-2 if f == "vreg" else 1e-4),
                           rolling=m.RollingConstantTorque() if f == "roll" else None)
    dt = S.hooke_dt(P, mat.density, a.stiffness)
    G.fast_wall_motions(st.scene)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*exceeds the critical value.*")
        # k = 0.1 N/m (the paper's) lets fast 15 um grains overlap by ~0.3 R in transients (the settled
        # bed stays below ~0.05 R, reported as bed_max_overlap_rel): the overlap guard is off; at 250 mm/s
        # a grain squeezed under the blade edge can pass through it (warned, and counted as removed)
        sim = st.build(model, dt=dt, impact_velocity=max(speed, 0.1), guards={"overlap": "off", "lost": "warn"})
    lm, steps = G.run_study(st, settle_time=0.012)
    res = {"factor": f, "speed": speed, "plate": L, "width": W, "heap": [hl, hh], "stiffness": a.stiffness,
           "seed": a.seed, "gap": gap, "dt": float(sim.dt)}
    snap = sim.snapshot(contacts=True)
    res["after_pass"] = definitions(snap, L=L, W=W, gap=gap, d_sub=ds)
    os.makedirs(a.out, exist_ok=True)
    np.savez_compressed(os.path.join(a.out, f"{f}_s{a.seed}_bed.npz"), position=snap["position"],
                        radius=snap["radius"], fixed=snap["fixed"])
    rel = G._relative_overlaps(snap)
    res["bed_max_overlap_rel"] = float(rel.max()) if rel.size else 0.0
    res["wall_pass_s"] = time.perf_counter() - t0
    res["steps_pass"] = int(steps)
    if f == "relax":
        sim.run(until=sim.time + a.relax)
        res["after_relax"] = definitions(sim.snapshot(contacts=True), L=L, W=W, gap=gap, d_sub=ds)
        res["relax_s"] = a.relax
    res["accounting"] = G.accounting(st, sim)
    res["wall_s"] = time.perf_counter() - t0
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, f"{f}_s{a.seed}.json"), "w") as fh:
        json.dump(res, fh, indent=1)
    ap_ = res["after_pass"]
    print(f"{f}: phi_gap {ap_['phi_gap']:.3f} paper {ap_['phi_paper']:.3f} paper+sub {ap_['phi_paper_sub']:.3f} "
          f"below surf {ap_['phi_below_surface']:.3f} core {ap_['phi_core']:.3f} h {ap_['layer_height']*1e6:.0f} um "
          f"Z {ap_.get('coordination', math.nan):.2f} n {ap_['n_layer']} wall {res['wall_s']:.0f} s", flush=True)
    if "after_relax" in res:
        b = res["after_relax"]
        print(f"  after {a.relax} s: phi_gap {b['phi_gap']:.3f} paper+sub {b['phi_paper_sub']:.3f} "
              f"core {b['phi_core']:.3f} h {b['layer_height']*1e6:.0f} um", flush=True)
    return res


if __name__ == "__main__":
    main()
