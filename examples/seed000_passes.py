"""Gallery 000 (the LAMMPS-granular slides): packed beds vs cohesion and friction, and 4 passes of a slider vs a roller.

Seed: ../shared/seeds/000_28f4152c2a7bdf49.txt (slides, LAMMPS granular: gran/hertz, dmt/rolling,
jkr/rolling). Two studies, at reduced scale:

(i) Packed beds. Spheres poured (random sequential addition at φ = 0.35, then settled under gravity) in
    a box periodic in x and y with a floor plane; bulk packing fraction ``metrics.packing_fraction_box``
    in a slab that excludes 1.5 D at the floor and 2 D below the mean surface. Sweeps: particle–particle
    (and particle–floor) JKR surface energy γ (taichidem/LAMMPS convention: pull-off 3πγR*) at
    μ_s = 0.3, and sliding friction μ_s at γ = 0. Seed trend: packing falls with cohesion and with
    friction.
(ii) Four passes of a slider (blade) and of a roller, each over the layers left by the previous passes
    (the platform drops by one layer thickness and a fresh heap is dosed between passes). After every
    pass: surface height profile H(x) (``metrics.surface_profile``), its autocorrelation
    ACF(x) = <h(x'+x) h(x')> with h = (H - <H>)/σ_H (``metrics.autocorrelation``), the correlation length
    (first 1/e crossing) and R_q.

Material: a steel powder (ρ = 7980 kg/m³, ν = 0.3, e = 0.5, μ_r = 0.05) with E reduced to 0.2 GPa
(LAMMPS runs on metal powders use a few GPa; the slides say stiffness only needs δ ≪ R), PSD truncated
normal 80 ± 8 µm on [60, 100] µm (the slides give none). Contact model: JKR normal (EDEM/LAMMPS law) +
restitution damping + Mindlin tangential + constant-torque rolling friction (≈ LAMMPS jkr/rolling).

Units: SI inside (m, s, kg, N, J/m²).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _resume import Flow  # noqa: E402

NAME = "seed000_passes"
SEED_FILE = "../shared/seeds/000_28f4152c2a7bdf49.txt"
D_MEAN = 80e-6

GALLERY = {
    "E": 0.2e9, "dt_fraction": 0.3,
    "box": {"nx_d": 8, "fill_d": 12, "settle_time": 0.015, "fraction": 0.35},
    "gamma": [0.0, 1e-3, 5e-3], "mu": [0.0, 0.3, 0.8], "mu_base": 0.3,
    "passes": {"layers": 4, "plate_length": 1.2e-3, "width": 0.4e-3, "gap": 2 * D_MEAN, "speed": 0.3,
               "heap_length": 0.8e-3, "heap_height": 0.8e-3, "heap_fraction": 0.33, "settle_time": 4e-3,
               "roller_diameter": 1e-3, "omega_rpm": 200.0},
}
#: seed scale (a choice: the slides state no domain size or particle count): packed beds 20 D x 20 D
#: periodic, filled 30 D high at 0.35 (~7,800 grains, about 4 x the gallery's box side); four passes on a
#: plate 100 D long x 10 D wide (8 mm x 0.8 mm), each dose a heap of 3 mm x 1.2 mm at 0.33 (~3,500
#: grains, about twice the powder of a 2 D layer at 0.5), so the heap does not run out along the plate;
#: a blade 3 mm high: the pushed heap climbs the blade face above the 1.2 mm heap (with the builder's
#: 1 mm blade grains spilled onto the blade's top, and its fast return threw them over the layer)
SEED = dict(GALLERY,
            box={"nx_d": 20, "fill_d": 30, "settle_time": 0.03, "fraction": 0.35},
            passes=dict(GALLERY["passes"], plate_length=8e-3, width=0.8e-3, heap_length=3e-3, heap_height=1.2e-3,
                        settle_time=0.01, roller_diameter=3e-3, blade_height=3e-3))
SMOKE = {
    "E": 0.2e9, "dt_fraction": 0.3,
    "box": {"nx_d": 5, "fill_d": 8, "settle_time": 0.004, "fraction": 0.3},
    "gamma": [0.0, 5e-3], "mu": [0.3], "mu_base": 0.3,
    "passes": {"layers": 2, "plate_length": 0.4e-3, "width": 0.4e-3, "gap": 2 * D_MEAN, "speed": 0.4,
               "heap_length": 0.4e-3, "heap_height": 0.5e-3, "heap_fraction": 0.22, "settle_time": 1.5e-3,
               "roller_diameter": 1e-3, "omega_rpm": 200.0, "recoaters": ["blade"]},
}


def powder_psd():
    from taichidem import psd
    return psd.TruncatedNormal(D_MEAN, 8e-6, 60e-6, 100e-6)


def powder(E, mu=0.3, gamma=0.0):
    import taichidem as td
    return td.Material("steel_powder", density=7980.0, youngs_modulus=E, poisson_ratio=0.3, restitution=0.5,
                       friction=mu, rolling_friction=0.05, surface_energy=gamma)


def wall_material(E, mu=0.3, gamma=0.0):
    import taichidem as td
    return td.Material("steel_wall", density=7980.0, youngs_modulus=2e11, poisson_ratio=0.3, restitution=0.5,
                       friction=mu, rolling_friction=0.05, surface_energy=gamma)


def contact_model():
    import taichidem as td
    m = td.models
    return m.ContactModel(normal=m.NormalJKR(), damping=m.DampingRestitution(), tangential=m.TangentialMindlin(),
                          rolling=m.RollingConstantTorque())


# ------------------------------------------------------------------------------------------ (i) beds
class BedStudy:
    """One compiled box (built with the largest γ so that the JKR reach covers every point); every
    (γ, μ) point restarts from the same unsettled initial state with new pair properties."""

    def __init__(self, cfg, seed):
        import taichidem as td
        from taichidem.insertion import fill_box
        b = cfg["box"]
        self.cfg = cfg
        t0 = time.perf_counter()
        Lxy = b["nx_d"] * D_MEAN
        H = b["fill_d"] * D_MEAN
        self.L = Lxy
        self.p = powder(cfg["E"], gamma=max(cfg["gamma"]))
        self.w = wall_material(cfg["E"], gamma=max(cfg["gamma"]))
        x, r = fill_box([0, 0, 0], [Lxy, Lxy, H], powder_psd(), volume_fraction=b["fraction"], rng=seed,
                        periodic=(True, True, False))
        sc = td.Scene(bounds=([0, 0, 0], [Lxy, Lxy, H + 2 * D_MEAN]), periodic=(True, True, False))
        sc.add_particles(positions=x, radii=r, material=self.p)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=self.w, name="floor")
        self.sim = td.Simulation(sc, contact_model(), dt_fraction=cfg["dt_fraction"], impact_velocity=0.2)
        self.state = self.sim.state_dict()
        self.n0 = len(r)
        self.setup_wall = time.perf_counter() - t0
        self.n_points = 0

    def run(self, mu, gamma):
        from taichidem import metrics
        t0 = time.perf_counter()
        sim = self.sim
        if self.n_points:
            sim.load_state_dict(self.state)
        self.n_points += 1
        sim.set_pair(self.p, self.p, friction=mu, surface_energy=gamma)
        sim.set_pair(self.p, self.w, friction=mu, surface_energy=gamma)
        step0 = sim.step
        dur = self.cfg["box"]["settle_time"]
        t_end = sim.time + dur
        ke = []
        while sim.time < t_end - 1e-12:
            sim.run(until=min(t_end, sim.time + 1e-3))
            ke.append(sim.kinetic_energy())
        s = sim.snapshot()
        x, r = s["position"], s["radius"]
        L = self.L
        edges = np.linspace(0, L, 5)
        hm = metrics.surface_height_map(x, r, x_edges=edges, y_edges=edges, floor=0.0, periodic_y=L)
        top = float(np.mean(hm))
        z0, z1 = 1.5 * D_MEAN, top - 2 * D_MEAN
        phi = metrics.packing_fraction_box(x, r, lo=[0, 0, z0], hi=[L, L, z1], periodic_y=L)
        return {"packing_fraction": float(phi), "slab_z_um": [z0 * 1e6, z1 * 1e6], "bed_top_um": top * 1e6,
                "ke_end_J": float(ke[-1]), "ke_history_J": [float(v) for v in ke], "n_particles": int(self.n0),
                "n_in_domain": int(sim.n_particles), "n_removed": int(sim.n_removed),
                "conserved": bool(self.n0 == sim.n_particles + sim.n_removed), "steps": int(sim.step - step0),
                "dt": float(sim.dt),
                "wall_time_s": time.perf_counter() - t0 + (self.setup_wall if self.n_points == 1 else 0.0)}


# ---------------------------------------------------------------------------------------- (ii) passes
def run_passes(cfg, recoater, seed, checkpoint=None, checkpoint_every=20000):
    """Four passes of ``recoater`` ('blade' or 'roller'); H(x), ACF and R_q after each pass.
    ``checkpoint``: a directory for checkpoints (see ``_resume.Flow``): a killed run continues from it."""
    from taichidem import metrics
    from taichidem.spreading import blade_study, roller_study
    t0 = time.perf_counter()
    pc = cfg["passes"]
    p, w = powder(cfg["E"]), wall_material(cfg["E"])
    common = dict(material=p, psd=powder_psd(), gap=pc["gap"], plate_length=pc["plate_length"], width=pc["width"],
                  heap_length=pc["heap_length"], heap_height=pc["heap_height"], heap_fraction=pc["heap_fraction"],
                  layers=pc["layers"], wall_material=w, seed=seed)
    if recoater == "blade":
        st = blade_study(blade_speed=pc["speed"], blade_height=pc.get("blade_height", 1e-3), **common)
    else:
        st = roller_study(roller_speed=pc["speed"], roller_diameter=pc["roller_diameter"],
                          angular_velocity=-2 * math.pi * pc["omega_rpm"] / 60, **common)
    L, W = st.plate_length, st.width
    y0 = -0.5 * W
    x0, x1 = 0.1 * L, 0.9 * L
    nb = int(round((x1 - x0) / (0.5 * D_MEAN)))
    xe = np.linspace(x0, x1, nb + 1)
    dx = float(xe[1] - xe[0])
    # max_radius: later doses draw from the PSD and may hold a sphere larger than any in the first heap
    # (SpreadingStudy.build does not pass the PSD's upper bound to the Simulation)
    st.build(contact_model(), dt_fraction=cfg["dt_fraction"], max_radius=0.5 * float(powder_psd().support()[1]))
    # the passes measured so far travel in the checkpoints with the study's own schedule
    t_build = time.perf_counter() - t0               # scene, build and compile (before the flow's clock)
    flow = Flow(checkpoint, every=checkpoint_every).start(st.sim, ["passes"])
    passes = flow.values.setdefault("passes", [])

    def after_pass(study, k, lm):
        s = study.sim.snapshot()
        x, r = s["position"], s["radius"]
        floor = -k * study.layer_thickness
        sel = (x[:, 2] - r) < study.gap + 2 * r.max()          # the bed, not the recoater's heap top
        H = metrics.surface_profile(x[sel], r[sel], x_edges=xe, y_edges=[y0, y0 + W], floor=floor, periodic_y=W)
        rough = metrics.roughness(H)
        try:
            lags, acf = metrics.autocorrelation(H, dx=dx)
            xi = metrics.correlation_length(lags, acf)
        except ValueError:                                     # flat profile: ACF undefined
            lags, acf, xi = np.zeros(1), np.ones(1), float("nan")
        passes.append({"pass": k + 1, "Rq": float(rough.rq), "Rku": float(rough.rku), "mean_height": float(rough.mean),
                       "floor": floor, "H": [float(h) for h in H], "acf": [float(a) for a in acf],
                       "lags": [float(v) for v in lags], "correlation_length": float(xi),
                       "phi_mean": float(lm["phi_mean"]), "packing_density": float(lm["packing_density"]),
                       "coverage": float(lm["coverage"]), "n_on_plate": int(lm["n_on_plate"]),
                       "n_inserted": int(lm["n_inserted"]), "n_removed": int(lm["n_removed"]),
                       "n_particles": int(lm["n_particles"]), "time": float(lm["time"])})

    res = st.run(settle_time=pc["settle_time"], callback=after_pass)
    sim = st.sim
    out = {"recoater": recoater, "passes": passes, "steps": int(res.steps), "dt": float(sim.dt),
           "n_particles": int(st.n_inserted), "n_removed": int(sim.n_removed), "dx": dx,
           "conserved": bool(st.n_inserted == sim.n_particles + sim.n_removed),
           "wall_time_s": time.perf_counter() - t0}
    if checkpoint is not None:                        # the whole run over every restart
        out["wall_time_s"], out["resumed_from_step"] = flow.wall_time() + t_build, flow.resumed_from_step
    sim.close()
    return out


# ---------------------------------------------------------------------------------------------- output
def trends(beds, passes, cfg):
    out = []

    def mean_phi(mu, gamma):
        v = [b["metrics"]["packing_fraction"] for b in beds if b["params"]["mu"] == mu and b["params"]["gamma"] == gamma]
        return float(np.mean(v)) if v else float("nan")

    gs = sorted({b["params"]["gamma"] for b in beds if b["params"]["mu"] == cfg["mu_base"]})
    if len(gs) > 1:
        ys = [mean_phi(cfg["mu_base"], g) for g in gs]
        out.append({"trend": "packing falls with cohesion gamma", "gamma": gs, "phi": ys,
                    "result": "PASS" if all(b < a for a, b in zip(ys, ys[1:])) else "FAIL"})
    ms = sorted({b["params"]["mu"] for b in beds if b["params"]["gamma"] == 0.0})
    if len(ms) > 1:
        ys = [mean_phi(m, 0.0) for m in ms]
        out.append({"trend": "packing falls with sliding friction mu_s", "mu": ms, "phi": ys,
                    "result": "PASS" if all(b < a for a, b in zip(ys, ys[1:])) else "FAIL"})
    for run in passes:
        rq = [p["Rq"] for p in run["passes"]]
        out.append({"trend": f"{run['recoater']}: every pass leaves a bed (R_q finite, powder on plate)",
                    "Rq": rq, "result": "PASS" if all(np.isfinite(rq)) and all(p["n_on_plate"] > 0 for p in run["passes"])
                    else "FAIL"})
    return out


def figures(beds, passes, cfg, out_dir, img_dir=None):
    try:
        import matplotlib
        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(7, 3))
    g = sorted([b for b in beds if b["params"]["mu"] == cfg["mu_base"]], key=lambda b: b["params"]["gamma"])
    axes[0].plot([b["params"]["gamma"] * 1e3 for b in g], [b["metrics"]["packing_fraction"] for b in g], "-o")
    axes[0].set_xlabel("JKR surface energy γ [mJ/m²]")
    axes[0].set_ylabel("bulk packing fraction")
    axes[0].set_title(f"μ_s = {cfg['mu_base']}", fontsize=9)
    m = sorted([b for b in beds if b["params"]["gamma"] == 0.0], key=lambda b: b["params"]["mu"])
    axes[1].plot([b["params"]["mu"] for b in m], [b["metrics"]["packing_fraction"] for b in m], "-o", color="C1")
    axes[1].set_xlabel("sliding friction μ_s")
    axes[1].set_title("γ = 0", fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    p1 = os.path.join(out_dir, "seed000_beds.png")
    fig.savefig(p1, dpi=80)
    plt.close(fig)
    paths.append(p1)
    if passes:
        fig, axes = plt.subplots(len(passes), 2, figsize=(9, 2.8 * len(passes)), squeeze=False)
        for i, run in enumerate(passes):
            for p in run["passes"]:
                H = np.asarray(p["H"])
                xx = np.arange(H.size) * run["dx"] * 1e3
                axes[i][0].plot(xx, (H - p["floor"]) * 1e6, lw=1, label=f"pass {p['pass']}: R_q {p['Rq'] * 1e6:.1f} µm")
                axes[i][1].plot(np.asarray(p["lags"]) * 1e6, p["acf"], lw=1, label=f"pass {p['pass']}")
            axes[i][0].set_ylabel(f"{run['recoater']}: H − floor [µm]")
            axes[i][0].set_xlabel("x from 0.1 L [mm]")
            axes[i][1].axhline(math.exp(-1), color="0.5", lw=0.6, ls="--")
            axes[i][1].set_xlabel("lag [µm]")
            axes[i][1].set_ylabel("ACF")
            axes[i][0].legend(fontsize=6)
            axes[i][1].legend(fontsize=6)
            axes[i][0].grid(alpha=0.3)
            axes[i][1].grid(alpha=0.3)
        fig.tight_layout()
        p2 = os.path.join(out_dir, "seed000_passes.png")
        fig.savefig(p2, dpi=80)
        plt.close(fig)
        paths.append(p2)
    if img_dir:
        import shutil
        os.makedirs(img_dir, exist_ok=True)
        for pth in paths:
            shutil.copy(pth, os.path.join(img_dir, os.path.basename(pth)))
    return paths


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", choices=("smoke", "gallery", "seed"), default="gallery",
                    help="smoke: tiny CI run (<= 90 s); gallery: the gallery's reduced size; seed: a size of our "
                    "choosing (the slides state none): beds of ~7,800 grains, passes on a 100 D x 10 D plate")
    ap.add_argument("--smoke", action="store_const", const="smoke", dest="scale", help="alias of --scale smoke")
    ap.add_argument("--out", default=os.path.join("examples", "out", NAME))
    ap.add_argument("--seeds", type=int, default=1, help="random seeds per sweep point")
    ap.add_argument("--precision", default="f64", choices=["f32", "f64"])
    ap.add_argument("--skip-passes", action="store_true", help="only the packed beds (i)")
    ap.add_argument("--skip-beds", action="store_true", help="only the passes (ii)")
    ap.add_argument("--recoater", choices=("blade", "roller"), default=None, help="passes of this recoater only")
    ap.add_argument("--first-seed", type=int, default=0, help="random seed of the first powder realisation")
    ap.add_argument("--checkpoint-every", type=int, default=20000, help="steps between checkpoints")
    ap.add_argument("--checkpoint", default=None, metavar="DIR",
                    help="passes: write a checkpoint every --checkpoint-every steps into DIR/<recoater>_s<seed>/ "
                    "and, when one is there, continue from it")
    ap.add_argument("--beds-from", default=None, metavar="JSON",
                    help="take the packed beds (i) from a stored results(_partial).json instead of running them")
    ap.add_argument("--img-dir", default=None, help="also copy the figures here (docs/gallery/img)")
    a = ap.parse_args(argv)
    a.smoke = a.scale == "smoke"
    from taichidem import runtime
    if not (runtime.is_initialized() and runtime.precision() == a.precision):
        runtime.init(arch="cpu", precision=a.precision)     # reuse a live runtime (tests) if it matches
    cfg = {"smoke": SMOKE, "gallery": GALLERY, "seed": SEED}[a.scale]
    os.makedirs(a.out, exist_ok=True)
    setup = {"seed_file": SEED_FILE, "mode": a.scale, "precision": a.precision, "arch": "cpu",
             "psd": "TruncatedNormal(80 um, 8 um, 60-100 um)", "E_Pa": cfg["E"], "density": 7980.0,
             "restitution": 0.5, "rolling_friction": 0.05, "dt_fraction_of_rayleigh": cfg["dt_fraction"],
             "model": "NormalJKR + DampingRestitution + TangentialMindlin + RollingConstantTorque",
             "box": {k: v for k, v in cfg["box"].items()}, "passes": dict(cfg["passes"]), "seeds_per_point": a.seeds}
    t_all = time.perf_counter()
    pts = [(cfg["mu_base"], g) for g in cfg["gamma"]] + [(m, 0.0) for m in cfg["mu"] if (m, 0.0) != (cfg["mu_base"], 0.0)]
    beds = []
    if a.beds_from:
        with open(a.beds_from) as fh:
            beds = json.load(fh)["beds"]
        print(f"[{NAME}] packed beds read from {a.beds_from} ({len(beds)} points, not re-run)")
    partial = os.path.join(a.out, "results_partial.json")
    done = {}
    if a.checkpoint and not a.beds_from and os.path.exists(partial):
        # resumed (--checkpoint): the bed points of the same set-up already finished are kept; each point
        # starts from the same unsettled state, so the rest do not depend on them
        with open(partial) as fh:
            old = json.load(fh)
        def beds_setup(su):            # what the beds depend on (not the passes' geometry)
            return {k: v for k, v in json.loads(json.dumps(su)).items() if k != "passes"}
        if beds_setup(old.get("setup", {})) == beds_setup(setup):
            done = {(b["seed"], b["params"]["mu"], b["params"]["gamma"]): b for b in old.get("beds", [])}
            print(f"[{NAME}] {len(done)} packed bed point(s) read from {partial} (finished before the restart)")
    for k in ([] if (a.beds_from or a.skip_beds) else range(a.first_seed, a.first_seed + a.seeds)):
        todo = [(mu, g) for mu, g in pts if (k, mu, g) not in done]
        beds.extend(done[(k, mu, g)] for mu, g in pts if (k, mu, g) in done)
        if not todo:
            continue
        bs = BedStudy(cfg, seed=k)
        for mu, g in todo:
            m = bs.run(mu, g)
            beds.append({"params": {"mu": mu, "gamma": g}, "seed": k, "metrics": m})
            with open(partial, "w") as fh:
                json.dump({"name": NAME, "setup": setup, "partial": True, "beds": beds}, fh)
            print(f"[{NAME}] bed mu={mu} gamma={g * 1e3:.1f} mJ/m2 seed={k}: phi={m['packing_fraction']:.4f} "
                  f"N={m['n_particles']} steps={m['steps']} wall={m['wall_time_s']:.0f} s", flush=True)
        bs.sim.close()
    passes = []
    if not a.skip_passes:
        for rc in cfg["passes"].get("recoaters", ["blade", "roller"]):
            if a.recoater is not None and rc != a.recoater:
                continue
            for k in range(a.first_seed, a.first_seed + a.seeds):
                ck = os.path.join(a.checkpoint, f"{rc}_s{k}") if a.checkpoint else None
                run = run_passes(cfg, rc, seed=k, checkpoint=ck, checkpoint_every=a.checkpoint_every)
                run["seed"] = k
                passes.append(run)
                print(f"[{NAME}] {rc} seed={k}: R_q per pass [um] = "
                      f"{[round(p['Rq'] * 1e6, 2) for p in run['passes']]}, corr. length [um] = "
                      f"{[round(p['correlation_length'] * 1e6, 1) for p in run['passes']]} N={run['n_particles']} "
                      f"steps={run['steps']} wall={run['wall_time_s']:.0f} s", flush=True)
    tr = trends(beds, passes, cfg)
    for t in tr:
        print(f"[{NAME}] {t['result']}: {t['trend']}")
    figs = figures(beds, passes, cfg, a.out, a.img_dir)
    summary = {"name": NAME, "setup": setup, "beds": beds, "passes": passes, "trends": tr, "figures": figs,
               "wall_time_s": time.perf_counter() - t_all}
    with open(os.path.join(a.out, "results.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
