"""Gallery 004 (Chakraborty's thesis): moisture (Mikami liquid bridges) and argon shield-gas flow in blade spreading.

Seed: ../shared/seeds/004_26d1f33251edf6e8.txt (thesis, EDEM + OpenFOAM). 316L spheres of radius
60 µm, Hertz–Mindlin (no slip) + Mikami liquid bridge + standard rolling friction; relative humidity
RH → moisture content w_c (seed eq 2.36, porosity 0.48, 25 °C) → bridge volume per contact (Shi &
McCarthy, seed eq 2.24); a blade spreads one layer; with and without an argon cross-flow of 1.5 m/s
(one-way Gidaspow drag, ``models.GasDrag``).

Measured per point: void fraction of the layer (seed eq 4.1, as a fraction), mass flow rate through a
sensor attached to the blade (seed §4.2; absolute velocities, positive along the blade motion), surface
profile roughness R_q and kurtosis R_ku (eqs 4.3–4.4), bin stresses in two bins by the blade (eqs
4.5–4.7, compression positive) and the agglomeration percentage (§4.5: particles with more than two
enduring contacts, a contact enduring while its bridge force exceeds its repulsive force, i.e. while
the net normal force is attractive).

Choices the seed does not state (all in results.json["setup"]): water γ_l = 0.072 N/m, contact angle
10°, restitution 0.5, blade speed 0.2 m/s, gap 2.5 D = 300 µm, blade 0.2 mm thick; the gas profile is
a linear boundary layer u_y(z) = 1.5 m/s · min(1, z/2 mm) over the no-slip plate (the seed's CFD has a
no-slip bottom wall; a uniform 1.5 m/s through the heap would blow the powder sideways through the
periodic width). Reductions: plate 1.5 mm × 0.6 mm periodic width (12.5 D × 5 D; seed 350 D × 20 D),
about 250 particles (seed 31,600). E = 2.1 GPa as in the seed (not reduced further: the bridge force,
~2.7e-5 N ≈ 380 particle weights, would otherwise cause overlaps above 5 % of R).

Units: SI inside (m, s, kg, N, Pa).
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

NAME = "seed004_moisture"
SEED_FILE = "../shared/seeds/004_26d1f33251edf6e8.txt"
R_P = 60e-6                       # particle radius [m]
D_P = 2 * R_P

GALLERY = {"plate_length": 1.5e-3, "width": 0.6e-3, "heap_length": 1.2e-3, "heap_height": 1.0e-3,
           "heap_fraction": 0.3, "gap": 2.5 * D_P, "speed": 0.2, "settle_time": 5e-3, "dt_fraction": 0.3,
           "rh": {False: [0.0, 0.1, 0.5, 0.9], True: [0.0, 0.9]}}
# the seed's domain: 350 D long x 20 D wide (42 mm x 2.4 mm) and its ~31,600 grains (a heap of 8 mm x 5 mm at
# 0.3: 8 x 5 x 2.4 mm^3 x 0.3 / (pi/6 (120 um)^3) = 31,800; fill_box inserts 32,213 with seed 0)
# and a blade 10 mm high: the 5 mm heap must not spill over it (the builder's default blade is 1 mm)
SEED = dict(GALLERY, plate_length=350 * D_P, width=20 * D_P, heap_length=8e-3, heap_height=5e-3, settle_time=0.02,
            blade_height=10e-3,
            rh={False: [0.0, 0.5, 1.0], True: [0.0, 1.0]})      # the seed's RH 0 / 50 / 100 %
SMOKE = {"plate_length": 0.6e-3, "width": 0.5e-3, "heap_length": 0.5e-3, "heap_height": 0.5e-3,
         "heap_fraction": 0.3, "gap": 2.5 * D_P, "speed": 0.2, "settle_time": 2e-3, "dt_fraction": 0.3,
         "rh": {False: [0.0, 0.9]}}
GAS_SPEED = 1.5                   # argon inlet velocity [m/s] (seed Table 3.3, along y)
GAS_BL = 2e-3                     # boundary-layer thickness of the assumed profile [m]
SURFACE_TENSION = 0.072           # water [N/m] (assumed)
CONTACT_ANGLE = math.radians(10)  # [rad] (assumed)


def bridge_volumes(rh: float):
    """(w_c [-], V_b particle–particle [m³], V_b particle–wall [m³]) for relative humidity ``rh`` in [0, 1]."""
    from taichidem.models import moisture_to_bridge_volume, relative_humidity_to_moisture
    w = relative_humidity_to_moisture(rh, porosity=0.48, temperature=298.15)
    return w, moisture_to_bridge_volume(w, R_P), moisture_to_bridge_volume(w, R_P, math.inf)


def materials(rh_build: float):
    import taichidem as td
    _, vpp, vpw = bridge_volumes(rh_build)
    ss = td.Material("316L", density=7980.0, youngs_modulus=2.1e9, poisson_ratio=0.3, restitution=0.5,
                     friction=0.5, rolling_friction=0.01, surface_tension=SURFACE_TENSION,
                     contact_angle=CONTACT_ANGLE, liquid_volume=vpp)
    wall = ss.replace(name="steel_wall")
    return ss, wall, vpw


def gas_drag():
    """One-way argon drag with the boundary-layer profile u = (0, U min(1, z/δ), 0)."""
    import taichi as ti
    from taichidem.models import GasDrag
    U, dl = GAS_SPEED, GAS_BL

    @ti.func
    def profile(x):
        s = ti.min(ti.max(x[2] / dl, 0.0), 1.0)
        return ti.Vector([0.0, U * s, 0.0])

    return GasDrag.argon(profile=profile, cell_size=3 * D_P)


class BladeRecorder:
    """Mass flow rate through a sensor box attached to the blade (2 D long, plate to gap, full width) and
    one snapshot with contacts when the blade front passes mid-plate (bin stresses)."""

    def __init__(self, st, every: int):
        from taichidem.triggers import Every
        self.st, self.trigger = st, Every(steps=every)
        self.x_front0 = float(st.recoater_start)
        self.reset()

    def reset(self):
        self.x, self.mdot, self.snap = [], [], None

    def state_dict(self) -> dict:
        """The samples so far and the mid-plate snapshot (saved in checkpoints)."""
        return {"x": list(self.x), "mdot": list(self.mdot), "snap": self.snap}

    def load_state_dict(self, state: dict) -> None:
        self.x, self.mdot = [float(v) for v in state["x"]], [float(v) for v in state["mdot"]]
        self.snap = state["snap"]

    def front(self, sim):
        return self.x_front0 + float(sim.wall_pose("blade")["t"][0])

    def __call__(self, sim):
        from taichidem import metrics
        st = self.st
        xf = self.front(sim)
        if xf <= 0.0:
            return
        s = sim.snapshot()
        y0 = -0.5 * st.width
        # the sensor sits under the blade, its box ends at the blade's leading face
        lo, hi = [xf - 2 * D_P, y0, 0.0], [xf, y0 + st.width, st.gap]
        self.x.append(xf)
        self.mdot.append(metrics.mass_flow_rate(s["position"], s["velocity"], s["mass"], lo=lo, hi=hi, axis="x",
                                                periodic_y=st.width))
        if self.snap is None and xf >= 0.5 * st.plate_length:
            self.snap = sim.snapshot(contacts=True)
            self.snap["x_front"] = xf


def bin_stresses(snap, st):
    """Axial stresses T_x, T_y, T_z [Pa] (compression positive) of bin V1 (ahead of the blade, above the
    gap: the heap being pushed) and V2 (under the blade, plate to gap), 3 D long each, full width."""
    from taichidem import metrics
    x, r = snap["position"], snap["radius"]
    pairs = snap["contact_pairs"]
    f = snap["contact_normal_force"][:, None] * snap["contact_normal"] + snap["contact_tangential_force"]
    sig = metrics.particle_stress(x, r, pairs, f, periodic_y=st.width)
    xf = snap["x_front"]
    y0 = -0.5 * st.width
    out = {}
    for name, lo, hi in (("V1", [xf, y0, st.gap], [xf + 3 * D_P, y0 + st.width, st.gap + 3 * D_P]),
                         ("V2", [xf - 3 * D_P, y0, 0.0], [xf, y0 + st.width, st.gap])):
        b = metrics.bin_stress(x, r, sig, lo=lo, hi=hi, periodic_y=st.width)
        out[name] = {"tensor": b.tolist(), "T": metrics.axial_stresses(b).tolist()}
    return out


def layer_metrics(snap, st):
    """Void fraction of the layer, R_q and R_ku of its top profile, agglomeration [SI, fractions, %]."""
    from taichidem import metrics
    x, r = snap["position"], snap["radius"]
    L, W, y0 = st.plate_length, st.width, -0.5 * st.width
    x0, x1 = 0.1 * L, 0.9 * L
    void = metrics.void_fraction_box(x, r, lo=[x0, y0, 0.0], hi=[x1, y0 + W, st.gap], periodic_y=W)
    sel = (x[:, 0] > x0 - D_P) & (x[:, 0] < x1 + D_P) & (x[:, 2] < 2 * st.gap)
    nb = max(4, int(round((x1 - x0) / (0.5 * R_P))))
    H = metrics.surface_profile(x[sel], r[sel], x_edges=np.linspace(x0, x1, nb + 1), y_edges=[y0, y0 + W], floor=0.0,
                                periodic_y=W)
    rough = metrics.roughness(H)
    bed = (x[:, 0] >= 0) & (x[:, 0] <= L) & (x[:, 2] < 2 * st.gap)
    enduring = snap["contact_bond"] & (snap["contact_normal_force"] < 0)
    ag = metrics.agglomeration(snap["contact_pairs"], len(r), enduring=enduring, mask=bed)
    return {"void_fraction": float(void), "Rq": float(rough.rq), "Rku": float(rough.rku),
            "surface_mean": float(rough.mean), "profile": [float(h) for h in H],
            "agglomerated_pct": float(ag.percent_agglomerated) if bed.any() else 0.0,
            "in_clusters_pct": float(ag.percent_in_clusters) if bed.any() else 0.0,
            "n_bed": int(bed.sum()), "n_bonds": int(np.count_nonzero(snap["contact_bond"]))}


class GasGroup:
    """One compiled Simulation per gas setting (drag is a compile-time body force); the RH points restart
    from the unsettled initial heap with new bridge volumes (``Simulation.set_pair``, no recompile). The
    simulation is built with the largest RH so that the neighbour reach covers every bridge."""

    def __init__(self, cfg, gas: bool, rh_max: float, seed: int, checkpoint: str | None = None,
                 checkpoint_every: int = 20000):
        from taichidem.spreading import blade_study
        import taichidem as td
        self.t0 = time.perf_counter()
        self.cfg, self.gas = cfg, gas
        self.ss, self.wall, vpw = materials(rh_max)
        from taichidem import psd
        self.st = blade_study(material=self.ss, psd=psd.Monodisperse(D_P), gap=cfg["gap"], blade_speed=cfg["speed"],
                              plate_length=cfg["plate_length"], width=cfg["width"], heap_length=cfg["heap_length"],
                              heap_height=cfg["heap_height"], heap_fraction=cfg["heap_fraction"],
                              blade_height=cfg.get("blade_height", 1e-3), wall_material=self.wall, seed=seed)
        self.st.scene.set_pair(self.ss, self.wall, liquid_volume=vpw)
        model = td.models.hertz_mindlin(cohesion=td.models.CohesionLiquidBridge(),
                                        rolling=td.models.RollingConstantTorque())
        bf = [gas_drag()] if gas else []
        self.sim = self.st.build(model, dt_fraction=cfg["dt_fraction"], body_forces=bf, impact_velocity=0.25)
        self.rec = BladeRecorder(self.st, every=max(1, int(0.25 * D_P / cfg["speed"] / self.sim.dt)))
        self.sim.add_operation(self.rec)
        self.state = self.st.state_dict()             # simulation + strokes, jumps, gate, piston
        # checkpoint: one RH point per group; a killed run started again continues from the newest one
        self.flow = Flow(checkpoint, every=checkpoint_every).start(self.sim, ["settle", "stroke", "rest"])
        self.setup_wall = time.perf_counter() - self.t0
        self.n_points = 0

    def run(self, rh: float) -> dict:
        t0 = time.perf_counter()
        st, sim, rec, fl = self.st, self.sim, self.rec, self.flow
        if self.n_points:
            if fl.directory is not None:
                raise RuntimeError("GasGroup: a checkpointed group runs one RH point")
            st.load_state_dict(self.state)
            rec.reset()
            fl.pos.update(phase="settle", settle={"started": False, "s_next": -1}, values={})
        self.n_points += 1
        w, vpp, vpw = bridge_volumes(rh)
        sim.set_pair(self.ss, self.ss, liquid_volume=vpp)     # pair properties are not in a checkpoint:
        sim.set_pair(self.ss, self.wall, liquid_volume=vpw)   # set again after a restore
        v = fl.values
        v.setdefault("step0", int(sim.step))
        if fl.at("settle"):
            v["t_settle"] = st.settle(max_time=self.cfg["settle_time"], _state=fl.pos["settle"])
            fl.advance("settle")
        if fl.at("stroke"):
            # the stroke: open the heap's gate, push until the blade front is 2 D past the plate end (the
            # builder's pass goes on for 4 gaps more, which this measurement does not need)
            if not fl.started("stroke"):
                if hasattr(st, "open_gate"):
                    st.open_gate()
                dist = st.plate_length + 2 * D_P - rec.front(sim)
                st.motion.add_stroke(start=sim.time, duration=dist / st.speed, velocity=[st.speed, 0, 0])
                fl.mark("stroke")
            sim.run(until=st.motion.end_time())
            v["rest_end"] = sim.time + 1e-3
            fl.advance("stroke")
        if fl.at("rest"):
            sim.run(until=v["rest_end"])
            fl.advance("rest")
        t_settle, step0 = v["t_settle"], v["step0"]
        snap = sim.snapshot(contacts=True)
        m = layer_metrics(snap, st)
        xs, md = np.asarray(rec.x), np.asarray(rec.mdot)
        over = (xs >= 0) & (xs <= st.plate_length)
        m["mass_flow_rate"] = float(md[over].mean()) if over.any() else float("nan")
        m["mass_flow_series"] = {"x_front": xs.tolist(), "mdot": md.tolist()}
        if rec.snap is not None:
            m["bin_stress"] = bin_stresses(rec.snap, st)
            m["T_x_V1"] = m["bin_stress"]["V1"]["T"][0]
        m.update({"moisture_content": w, "bridge_volume_pp": vpp, "bridge_volume_pw": vpw,
                  "V_hat": vpp / R_P ** 3, "settle_time": float(t_settle), "steps": int(sim.step - step0),
                  "dt": float(sim.dt), "n_particles": int(st.n_inserted), "n_removed": int(sim.n_removed),
                  "n_in_domain": int(sim.n_particles),
                  "conserved": bool(st.n_inserted == sim.n_particles + sim.n_removed)})
        m["wall_time_s"] = time.perf_counter() - t0 + (self.setup_wall if self.n_points == 1 else 0.0)
        if fl.directory is not None:                  # the whole point over every restart
            m["wall_time_s"] = fl.wall_time() + self.setup_wall
            m["resumed_from_step"] = fl.resumed_from_step
        return m

    def close(self):
        self.sim.close()


def _mean(results, gas, rh, key):
    v = [r["metrics"][key] for r in results if r["params"]["gas"] == gas and r["params"]["RH"] == rh]
    return float(np.mean(v)) if v else float("nan")


def trends(results):
    out = []

    def add(label, ok, detail):
        out.append({"trend": label, "result": "PASS" if ok else "FAIL", **detail})

    for gas in (False, True):
        rhs = sorted({r["params"]["RH"] for r in results if r["params"]["gas"] == gas})
        if len(rhs) < 2:
            continue
        lo, hi = rhs[0], rhs[-1]
        tag = "gas" if gas else "no gas"
        for key, lab in (("void_fraction", "void fraction"), ("Rq", "R_q")):
            a, b = _mean(results, gas, lo, key), _mean(results, gas, hi, key)
            add(f"{lab} rises with RH ({tag})", b > a, {"metric": key, "RH_from": lo, "RH_to": hi, "value_from": a,
                                                       "value_to": b})
        a, b = _mean(results, gas, lo, "T_x_V1"), _mean(results, gas, hi, "T_x_V1")
        add(f"bin stress T_x (bin V1, ahead of the blade) rises with RH ({tag})", b > a,
            {"metric": "T_x_V1", "RH_from": lo, "RH_to": hi, "value_from": a, "value_to": b})
        moist = [rh for rh in rhs if rh > 0]
        if moist and lo == 0:
            cl = [_mean(results, gas, rh, "in_clusters_pct") for rh in moist]
            c0 = _mean(results, gas, 0.0, "in_clusters_pct")
            add(f"particles in bridge clusters: 0 % when dry, 25-75 % once moist ({tag}; looser than the seed's "
                f">2-contacts rule)", c0 == 0.0 and all(25.0 <= v <= 75.0 for v in cl),
                {"metric": "in_clusters_pct", "dry": c0, "moist": dict(zip(moist, cl))})
            ag = [_mean(results, gas, rh, "agglomerated_pct") for rh in moist]
            a0 = _mean(results, gas, 0.0, "agglomerated_pct")
            add(f"agglomeration 0 % when dry and 25-75 % once moist ({tag})",
                a0 == 0.0 and all(25.0 <= v <= 75.0 for v in ag),
                {"metric": "agglomerated_pct", "dry": a0, "moist": dict(zip(moist, ag))})
    common = sorted({r["params"]["RH"] for r in results if r["params"]["gas"]} &
                    {r["params"]["RH"] for r in results if not r["params"]["gas"]})
    if common:
        d = [_mean(results, True, rh, "void_fraction") - _mean(results, False, rh, "void_fraction") for rh in common]
        add("shield gas lowers the void fraction (mean over RH)", float(np.mean(d)) < 0,
            {"metric": "void_fraction", "delta_gas_minus_nogas": dict(zip(common, d))})
    return out


def figures(results, out_dir, img_dir=None):
    try:
        import matplotlib
        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    keys = [("void_fraction", "void fraction [-]"), ("Rq", "R_q [µm]"), ("Rku", "R_ku [-]"),
            ("agglomerated_pct", "agglomerated (>2 enduring) [%]"), ("mass_flow_rate", "mass flow [mg/s]"), ("T_x_V1", "T_x bin V1 [Pa]")]
    scale = {"Rq": 1e6, "mass_flow_rate": 1e6}
    fig, axes = plt.subplots(2, 3, figsize=(9.5, 5.4))
    for ax, (k, lab) in zip(axes.ravel(), keys):
        for gas, c in ((False, "C0"), (True, "C3")):
            rows = [r for r in results if r["params"]["gas"] == gas and k in r["metrics"]]
            rhs = sorted({r["params"]["RH"] for r in rows})
            if not rhs:
                continue
            ys = [_mean(results, gas, rh, k) * scale.get(k, 1.0) for rh in rhs]
            ax.plot([100 * v for v in rhs], ys, "-o", color=c, label="argon 1.5 m/s" if gas else "no gas")
            if k == "agglomerated_pct":
                ys = [_mean(results, gas, rh, "in_clusters_pct") for rh in rhs]
                ax.plot([100 * v for v in rhs], ys, "--^", color=c, ms=4,
                        label="in clusters (argon)" if gas else "in clusters (no gas)")
                ax.legend(fontsize=6)
        ax.set_xlabel("RH [%]")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Chakraborty's thesis, moisture, reduced scale (316L, r = 60 µm)")
    fig.tight_layout()
    p1 = os.path.join(out_dir, "seed004_moisture.png")
    fig.savefig(p1, dpi=80)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3))
    for r in results:
        if not r["params"]["gas"] and r["seed"] == 0:
            H = np.asarray(r["metrics"]["profile"]) * 1e6
            ax.plot(np.arange(H.size) * 0.5 * R_P * 1e3, H, lw=1, label=f"RH {100 * r['params']['RH']:.0f} %")
    ax.set_xlabel("x from 0.1 L [mm]")
    ax.set_ylabel("surface height H [µm]")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p2 = os.path.join(out_dir, "seed004_profiles.png")
    fig.savefig(p2, dpi=80)
    plt.close(fig)
    paths = [p1, p2]
    if img_dir:
        import shutil
        os.makedirs(img_dir, exist_ok=True)
        for pth in paths:
            shutil.copy(pth, os.path.join(img_dir, os.path.basename(pth)))
    return paths


def reanalyse(path: str, out_dir: str, img_dir=None) -> dict:
    """Recompute trends and figures of a stored results.json (no simulation)."""
    with open(path) as fh:
        summary = json.load(fh)
    tr = trends(summary["points"])
    for t in tr:
        print(f"[{NAME}] {t['result']}: {t['trend']}")
    os.makedirs(out_dir, exist_ok=True)
    summary["trends"] = tr
    summary["figures"] = figures(summary["points"], out_dir, img_dir)
    summary["reanalysed"] = "trends and figures recomputed by --reanalyse (no new simulation)"
    with open(os.path.join(out_dir, "results.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


# the seed's own check (§2.6, fig 2.8): dry grains of the powder settled in a box, the porosity of a sample
# bin inside it, 0.48 in the seed; eq 2.36 turns RH into moisture with that porosity
POROSITY_BOX = {"seed": {"side_d": 12, "fill_d": 30, "fraction": 0.3, "settle_time": 0.03},
                "gallery": {"side_d": 8, "fill_d": 20, "fraction": 0.3, "settle_time": 0.02},
                "smoke": {"side_d": 6, "fill_d": 12, "fraction": 0.3, "settle_time": 0.012}}


def porosity_check(scale: str, seed: int) -> dict:
    """Porosity of dry grains (RH 0, the seed's 316L, r = 60 µm) poured into a box periodic in x and y onto
    a floor plane and settled under gravity: ``1 − φ`` of the slab from 2 D above the floor to 2 D below the
    mean top surface (the box is periodic sideways, so only the floor and the free top are excluded).
    Returns the porosity [-], the slab [µm], the particle count and the wall time [s]."""
    import taichidem as td
    from taichidem import metrics
    from taichidem.insertion import fill_box
    b = POROSITY_BOX[scale]
    t0 = time.perf_counter()
    L, H = b["side_d"] * D_P, b["fill_d"] * D_P
    ss, wall, _ = materials(0.0)
    x, r = fill_box([0, 0, 0], [L, L, H], D_P, volume_fraction=b["fraction"], rng=seed,
                    periodic=(True, True, False))
    sc = td.Scene(bounds=([0, 0, 0], [L, L, H + 2 * D_P]), periodic=(True, True, False))
    sc.add_particles(positions=x, radii=r, material=ss)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=wall, name="floor")
    sim = td.Simulation(sc, td.models.hertz_mindlin(rolling=td.models.RollingConstantTorque()),
                        dt_fraction=SEED["dt_fraction"], impact_velocity=0.5)
    n0 = sim.n_particles
    sim.run(until=b["settle_time"])
    ke_end = sim.kinetic_energy()
    s = sim.snapshot()
    x, r = s["position"], s["radius"]
    edges = np.linspace(0, L, 4)
    top = float(np.mean(metrics.surface_height_map(x, r, x_edges=edges, y_edges=edges, floor=0.0, periodic_y=L)))
    z0, z1 = 2 * D_P, top - 2 * D_P
    phi = metrics.packing_fraction_box(x, r, lo=[0, 0, z0], hi=[L, L, z1], periodic_y=L)
    # kinetic energy per grain at the end against one grain's weight times 1 % of its diameter: at rest
    m_p = 7980.0 * math.pi / 6 * D_P ** 3
    out = {"porosity": 1.0 - float(phi), "seed_porosity": 0.48, "slab_z_um": [z0 * 1e6, z1 * 1e6],
           "top_um": top * 1e6, "box_mm": [L * 1e3, L * 1e3], "n_particles": int(n0),
           "n_in_domain": int(sim.n_particles), "ke_end_per_grain_over_mgd": float(ke_end / n0 / (m_p * 9.81 * 0.01 * D_P)),
           "steps": int(sim.step), "dt": float(sim.dt), "seed": seed, "wall_time_s": time.perf_counter() - t0}
    sim.close()
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", choices=("smoke", "gallery", "seed"), default="gallery",
                    help="smoke: tiny CI run (<= 90 s); gallery: the gallery's reduced size; seed: the seed's 350 D x 20 D domain (~31,600 grains; hours per point on one core)")
    ap.add_argument("--smoke", action="store_const", const="smoke", dest="scale", help="alias of --scale smoke")
    ap.add_argument("--out", default=os.path.join("examples", "out", NAME))
    ap.add_argument("--seeds", type=int, default=1, help="random seeds (heap packings) per sweep point")
    ap.add_argument("--precision", default="f64", choices=["f32", "f64"])
    ap.add_argument("--img-dir", default=None, help="also copy the figures here (docs/gallery/img)")
    ap.add_argument("--reanalyse", default=None, metavar="RESULTS_JSON",
                    help="no simulation: recompute the trends and figures of a stored results.json")
    ap.add_argument("--first-seed", type=int, default=0, help="random seed of the first heap packing")
    ap.add_argument("--checkpoint-every", type=int, default=20000, help="steps between checkpoints")
    ap.add_argument("--checkpoint", default=None, metavar="DIR",
                    help="write a checkpoint every 20,000 steps into DIR/<point>/ and, when one is there, continue "
                    "from it (one RH point and gas setting per run)")
    ap.add_argument("--rh", type=float, action="append", default=None, metavar="RH",
                    help="run only this relative humidity [-] of the sweep (0-1; repeatable)")
    ap.add_argument("--gas", choices=("on", "off"), default=None, help="run only with (on) or without (off) "
                    "the shield gas")
    ap.add_argument("--length-fraction", type=float, default=1.0, metavar="F",
                    help="plate and heap lengths times F (0 < F <= 1; the heap's height and the width kept): "
                    "--scale seed --length-fraction 0.25 is a quarter of the seed's 350 D with ~8,000 grains")
    ap.add_argument("--blade-speed", type=float, default=None, metavar="V",
                    help="blade speed [m/s] (default 0.2; the seed states none, its capillary-number estimate "
                    "for the liquid bridges takes a characteristic velocity of 0.05 m/s)")
    ap.add_argument("--porosity-check", action="store_true",
                    help="only the seed's check (§2.6): the porosity of dry grains settled in a box (seed 0.48), "
                    "one per --seeds realisation, written to OUT/porosity.json")
    a = ap.parse_args(argv)
    if not (0.0 < a.length_fraction <= 1.0):
        ap.error(f"--length-fraction={a.length_fraction} [-] must be > 0 and <= 1")
    if a.blade_speed is not None and not (a.blade_speed > 0 and math.isfinite(a.blade_speed)):
        ap.error(f"--blade-speed={a.blade_speed} [m/s] must be > 0")
    a.smoke = a.scale == "smoke"
    if a.reanalyse:
        return reanalyse(a.reanalyse, a.out, a.img_dir)
    from taichidem import runtime
    if not (runtime.is_initialized() and runtime.precision() == a.precision):
        runtime.init(arch="cpu", precision=a.precision)     # reuse a live runtime (tests) if it matches
    if a.porosity_check:
        os.makedirs(a.out, exist_ok=True)
        rows = []
        for k in range(a.first_seed, a.first_seed + a.seeds):
            rows.append(porosity_check(a.scale, k))
            print(f"[{NAME}] settled dry porosity (seed {k}): {rows[-1]['porosity']:.3f} (the seed's check: 0.48), "
                  f"{rows[-1]['n_particles']} grains, {rows[-1]['wall_time_s']:.0f} s", flush=True)
        summary = {"name": NAME, "check": "porosity", "scale": a.scale, "box": POROSITY_BOX[a.scale], "runs": rows,
                   "porosity_mean": float(np.mean([r["porosity"] for r in rows]))}
        with open(os.path.join(a.out, "porosity.json"), "w") as fh:
            json.dump(summary, fh, indent=1)
        return summary
    cfg = dict({"smoke": SMOKE, "gallery": GALLERY, "seed": SEED}[a.scale])
    if a.blade_speed is not None:
        cfg["speed"] = a.blade_speed
    if a.length_fraction != 1.0:
        cfg.update(plate_length=cfg["plate_length"] * a.length_fraction,
                   heap_length=cfg["heap_length"] * a.length_fraction)
    os.makedirs(a.out, exist_ok=True)
    setup = {"seed_file": SEED_FILE, "mode": a.scale, "precision": a.precision, "arch": "cpu",
             "radius_um": R_P * 1e6, "E_Pa": 2.1e9, "density": 7980.0, "friction": 0.5, "rolling_friction": 0.01,
             "restitution_assumed": 0.5, "surface_tension_N_per_m": SURFACE_TENSION,
             "contact_angle_deg": math.degrees(CONTACT_ANGLE), "porosity_eq_2_36": 0.48, "temperature_K": 298.15,
             "gap_um": cfg["gap"] * 1e6, "blade_speed_m_s": cfg["speed"], "plate_mm": cfg["plate_length"] * 1e3,
             "width_mm": cfg["width"] * 1e3, "heap_mm": [cfg["heap_length"] * 1e3, cfg["heap_height"] * 1e3],
             "length_fraction": a.length_fraction, "blade_height_mm": cfg.get("blade_height", 1e-3) * 1e3,
             "gas": f"argon, u_y(z) = {GAS_SPEED} m/s * min(1, z / {GAS_BL * 1e3} mm), Gidaspow one-way, cells 3 D",
             "dt_fraction_of_rayleigh": cfg["dt_fraction"], "seeds_per_point": a.seeds,
             "model": "hertz_mindlin + CohesionLiquidBridge + RollingConstantTorque"}
    results = []
    t_all = time.perf_counter()
    for k in range(a.first_seed, a.first_seed + a.seeds):
        for gas, rhs in cfg["rh"].items():
            if a.gas is not None and gas != (a.gas == "on"):
                continue
            if a.rh is not None:
                rhs = [v for v in rhs if any(math.isclose(v, w, abs_tol=1e-12) for w in a.rh)]
                if not rhs:
                    continue
            rhs = sorted(rhs, reverse=True)          # build with the largest bridge first (reach)
            if a.checkpoint and len(rhs) > 1:
                ap.error("--checkpoint: one RH point per run (--rh RH --gas on|off)")
            ck = os.path.join(a.checkpoint, f"gas{int(gas)}_rh{rhs[0]:g}_s{k}") if a.checkpoint else None
            g = GasGroup(cfg, gas, rhs[0], seed=k, checkpoint=ck,
                                  checkpoint_every=a.checkpoint_every)
            for rh in rhs:
                m = g.run(rh)
                results.append({"params": {"RH": rh, "gas": gas}, "seed": k, "metrics": m})
                with open(os.path.join(a.out, "results_partial.json"), "w") as fh:   # survives an interruption
                    json.dump({"name": NAME, "setup": setup, "partial": True, "points": results}, fh)
                print(f"[{NAME}] RH={100 * rh:.0f} % gas={gas} seed={k}: void={m['void_fraction']:.3f} "
                      f"Rq={m['Rq'] * 1e6:.1f} µm Rku={m['Rku']:.2f} agg={m['agglomerated_pct']:.0f} % "
                      f"mdot={m['mass_flow_rate'] * 1e6:.2f} mg/s N={m['n_particles']} steps={m['steps']} "
                      f"wall={m['wall_time_s']:.0f} s", flush=True)
            g.close()
    tr = trends(results)
    for t in tr:
        print(f"[{NAME}] {t['result']}: {t['trend']}")
    figs = figures(results, a.out, a.img_dir)
    summary = {"name": NAME, "setup": setup, "points": results, "trends": tr, "figures": figs,
               "wall_time_s": time.perf_counter() - t_all}
    with open(os.path.join(a.out, "results.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
