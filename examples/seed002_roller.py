"""Gallery 002 (the Al2O3 roller-spreading paper): roller spreading of Al2O3 powder (EDEM, Hertz–Mindlin + JKR), at reduced scale.

Seed: ../shared/seeds/002_672f3cd77c779318.txt (Table 2 materials, Table 3 parameters, eqs 12–14).
A roller translating at V_s and counter-rotating at ω spreads one layer of thickness H over a build
platform; the layer's grid packing fraction (mean φ̄, standard deviation S with N−1), the number of
particles in the layer zone, the three zones (free flow / compression / layer) and the roller's
vertical force F_z(t) are measured.

Reductions (all stated in results.json["setup"] and docs/gallery/seed002_roller.md):
* particle sizes ×1.5: D10/D50/D90 = 36/72/108 µm (seed 24/48/72), psd.FromPercentiles with the tails
  bounded to [27, 150] µm (protects the time step); layer thicknesses scaled by the same factor so that
  H/D50 is the seed's (seed H = 50/100/150 µm → model 75/150/225 µm); roller diameters are the seed's
  absolute values (3 and 5 mm; 8 mm left out for time);
* Young's modulus of the powder 0.05 GPa (seed 3 GPa, real Al2O3 ~ 300 GPa); dt = 0.3 T_Rayleigh;
* build platform 1.0 mm × 0.4 mm (periodic in y) instead of 10 mm × 2 mm, feed box (``feed="piston"``)
  0.7 mm long; the grid has 4 × 2 cells of 0.2 mm × 0.2 mm (seed: 20 × 4 cells of 0.5 mm) over
  x ∈ [0.1, 0.9] mm;
* the ω and H sweeps run (the D sweep is not run) at V_s = 120 mm/s instead of the seed's 80 mm/s (half the cost);
* a few hundred particles instead of 10,000;
* one compiled Simulation per roller diameter: the feed is settled and the piston raised once, the
  state saved, and every (V_s, ω, H) point restarts from it (the roller is parked at the smallest gap
  and raised by a jump to larger gaps before its stroke).

Units: SI inside (m, s, kg, N); tables print µm, mm/s, rpm.

Usage::

    python examples/seed002_roller.py --smoke          # tiny, ≤ 90 s
    python examples/seed002_roller.py                  # gallery scale (≈ 20 min on 2 shared cores)
"""
from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _resume import Flow  # noqa: E402

NAME = "seed002_roller"
SEED_FILE = "../shared/seeds/002_672f3cd77c779318.txt"
SCALE = 1.5                       # particle-size (and layer-thickness) scale factor vs the seed
RPM = 2 * math.pi / 60            # rad/s per rpm

#: the seed's base case (Figs 6, 10, 12, 16): D = 5 mm, V_s = 80 mm/s, ω = 200 rpm, H = 150 µm
BASE = {"V_s": 0.08, "omega_rpm": 200.0, "D_roller": 5e-3, "H_seed": 150e-6}
#: the gallery's base: the seed's except V_s = 120 mm/s (one of the seed's values; halves the cost of
#: the ω, D and H sweeps against 80 mm/s)
GALLERY_BASE = {"V_s": 0.12, "omega_rpm": 200.0, "D_roller": 5e-3, "H_seed": 150e-6}
#: the smoke run's base (a small roller over a short plate)
SMOKE_BASE = {"V_s": 0.25, "omega_rpm": 200.0, "D_roller": 1e-3, "H_seed": 100e-6}

GALLERY = {
    "E": 0.05e9, "dt_fraction": 0.3, "plate_length": 1.0e-3, "width": 0.4e-3, "heap_length": 0.8e-3,
    "heap_height": 1.0e-3, "heap_fraction": 0.35, "settle_time": 7e-3, "cell": 0.2e-3, "grid_x": (0.1e-3, 0.9e-3),
    "feed": "heap", "dose_factor": 4.0, "piston_speed": 0.05, "base": GALLERY_BASE,
    "sweeps": {"V_s": [0.12, 0.16, 0.08], "omega_rpm": [80.0, 200.0], "H_seed": [50e-6, 100e-6, 150e-6],
               },
}
#: the seed's platform, 10 mm long x 2 mm wide, fed by a heap of 3 mm x 1.5 mm at 0.35: about 11,400 of the
#: x SCALE grains (measured), i.e. about 3.8 x the powder volume of the seed's 10,000 grains (which hold
#: less than one 150 um layer over the platform at 0.5). Reduced as in the gallery: E (0.05 GPa) and the
#: particle size (x SCALE)
SEED = dict(GALLERY, plate_length=10e-3, width=2e-3, heap_length=3e-3, heap_height=1.5e-3, settle_time=15e-3,
            grid_x=(1e-3, 9e-3), cell=0.5e-3, base=BASE,
            sweeps={"V_s": [0.04, 0.08, 0.16]})
SMOKE = {
    "E": 0.05e9, "dt_fraction": 0.3, "plate_length": 0.4e-3, "width": 0.4e-3, "heap_length": 0.5e-3,
    "heap_height": 0.5e-3, "heap_fraction": 0.3, "settle_time": 1.5e-3, "cell": 0.2e-3, "grid_x": (0.0, 0.4e-3),
    "feed": "heap",
    "sweeps": {"V_s": [0.25, 0.3]}, "base": SMOKE_BASE,
}


# ---------------------------------------------------------------------------------------------- set-up
def materials(E: float):
    """Table 2 of the Al2O3 roller-spreading paper (E reduced): Al2O3 powder and the steel roller/plates [SI]."""
    import taichidem as td
    al = td.Material("Al2O3", density=3820.0, youngs_modulus=E, poisson_ratio=0.3, restitution=0.50,
                     friction=0.34, rolling_friction=0.05, surface_energy=0.15e-3)
    # roller shear modulus 80 GPa, ν = 0.3 → E = 208 GPa (effectively rigid next to the powder)
    steel = td.Material("roller_steel", density=7800.0, youngs_modulus=2 * 1.3 * 80e9, poisson_ratio=0.3,
                        restitution=0.52, friction=0.20, rolling_friction=0.05, surface_energy=0.17e-3)
    return al, steel


def powder_psd():
    """D10/D50/D90 = 24/48/72 µm × SCALE, number basis, tails bounded to [27, 150] µm."""
    from taichidem import psd
    return psd.FromPercentiles(24e-6 * SCALE, 48e-6 * SCALE, 72e-6 * SCALE, lo=27e-6, hi=150e-6)


def contact_model():
    """EDEM Hertz–Mindlin with JKR (V1: attraction up to the critical gap) + standard rolling friction."""
    import taichidem as td
    m = td.models
    return m.ContactModel(normal=m.NormalJKR(), damping=m.DampingRestitution(), tangential=m.TangentialMindlin(),
                          rolling=m.RollingConstantTorque())


def _supports(fn, name):
    return name in inspect.signature(fn).parameters


def build_study(p: dict, cfg: dict, seed: int):
    from taichidem.spreading import roller_study
    al, steel = materials(cfg["E"])
    H = p["H_seed"] * SCALE
    kw = dict(material=al, psd=powder_psd(), gap=H, roller_speed=p["V_s"], roller_diameter=p["D_roller"],
              angular_velocity=-p["omega_rpm"] * RPM,            # counter-rotation (see roller_study)
              plate_length=cfg["plate_length"], width=cfg["width"], heap_length=cfg["heap_length"],
              heap_height=cfg["heap_height"], heap_fraction=cfg["heap_fraction"], wall_material=steel, seed=seed)
    feed = cfg.get("feed", "heap")
    if _supports(roller_study, "feed"):
        kw["feed"] = feed
        if feed == "piston":
            kw.update(dose_factor=cfg.get("dose_factor", 2.0), piston_speed=cfg.get("piston_speed", 0.05))
    else:
        feed = "heap (no gate: roller_study without feed=)"
    st = roller_study(**kw)
    # particle–wall properties of Table 2 (not the mixing rules)
    st.scene.set_pair(al, steel, friction=0.20, restitution=0.52, rolling_friction=0.05, surface_energy=0.17e-3)
    return st, feed


class RollerRecorder:
    """Operation: roller vertical force F_z [N] (force of the particles on the roller, +z up) and the
    roller axis position x [m] every ``every`` steps; one snapshot with contacts when the roller axis
    passes ``x_snap`` [m] (for the three zones)."""

    def __init__(self, every: int, x_snap: float, center):
        from taichidem.triggers import Every
        self.trigger = Every(steps=every)
        self.x_snap, self.center = x_snap, np.asarray(center, float)
        self.t, self.x, self.fz = [], [], []
        self.snap = None

    def __call__(self, sim):
        pose = sim.wall_pose("roller")
        xc = float((pose["R"] @ self.center + pose["t"])[0])
        F, _ = sim.wall_reactions()["roller"]
        self.t.append(sim.time)
        self.x.append(xc)
        self.fz.append(float(F[2]))
        if self.snap is None and xc >= self.x_snap:
            self.snap = sim.snapshot(contacts=True)

    def state_dict(self) -> dict:
        """The samples so far and the mid-plate snapshot (saved in checkpoints)."""
        return {"t": list(self.t), "x": list(self.x), "fz": list(self.fz), "snap": self.snap}

    def load_state_dict(self, state: dict) -> None:
        self.t, self.x, self.fz = ([float(v) for v in state[k]] for k in ("t", "x", "fz"))
        self.snap = state["snap"]


def feed_surface(st, sim) -> float:
    """Mean height [m] of the powder surface over the feed box (cells of about 2 D50)."""
    from taichidem import metrics
    pz = st.piston
    s = sim.snapshot()
    x, r = s["position"], s["radius"]
    inside = (x[:, 0] > pz["x0"]) & (x[:, 0] < pz["x1"])
    if not inside.any():
        return -math.inf
    nx = max(1, int(round((pz["x1"] - pz["x0"]) / (2 * 48e-6 * SCALE))))
    ny = max(1, int(round(st.width / (2 * 48e-6 * SCALE))))
    y0 = -0.5 * st.width
    hm = metrics.surface_height_map(x[inside], r[inside], x_edges=np.linspace(pz["x0"], pz["x1"], nx + 1),
                                    y_edges=np.linspace(y0, y0 + st.width, ny + 1), floor=-pz["depth"],
                                    periodic_y=st.width)
    return float(np.mean(hm))


def raise_feed(st, sim, target: float, speed: float, rest: float = 1e-3) -> list:
    """Raise the feed piston (at ``speed`` [m/s]) until the mean powder surface over the feed box is at
    ``target`` [m] above the plate level, waiting ``rest`` [s] after each rise (the powder compacts as
    it settles, so the builder's dose is topped up). Returns the surface heights measured."""
    pz = st.piston
    seen = []
    for _ in range(5):
        top = feed_surface(st, sim)
        seen.append(top)
        print(f"[{NAME}] feed surface {top * 1e6:.0f} µm (target {target * 1e6:.0f} µm), piston raised "
              f"{pz.get('raised', 0.0) * 1e6:.0f} µm of {pz['depth'] * 1e6:.0f} µm", flush=True)
        if top >= target or not math.isfinite(top):
            break
        rise = min(target - top + 20e-6, pz["depth"] - pz.get("raised", 0.0))
        if rise <= 0:
            break
        pz["motion"].add_stroke(start=sim.time, duration=rise / speed, velocity=[0.0, 0.0, speed])
        pz["raised"] = pz.get("raised", 0.0) + rise
        sim.run(until=pz["motion"].end_time() + rest)
    return seen


def roller_axis_x(st, sim) -> float:
    c = np.asarray(st.motion.center, float)
    pose = sim.wall_pose("roller")
    return float((pose["R"] @ c + pose["t"])[0])


class Group:
    """One compiled Simulation per geometry (roller diameter, layer thickness): the heap is settled
    once, its state saved, and every (V_s, ω) point of the group restarts from that state (the
    recoater motions are reset), so the V_s and ω sweeps share one compile and one settle."""

    def __init__(self, p: dict, cfg: dict, seed: int, h_max: float | None = None, checkpoint: str | None = None,
                 checkpoint_every: int = 20000, sleep: bool = False):
        """``p``: the point that sets the geometry: roller diameter and the smallest layer thickness of
        the group (the roller is parked at that gap; larger layers raise it by a jump before the stroke).
        ``h_max`` [m]: the largest model layer of the group (sets the feed mound height, 3.2 h_max)."""
        self.t0 = time.perf_counter()
        self.cfg, self.seed = cfg, seed
        self.st, self.feed = build_study(p, cfg, seed)
        self.gap0 = self.st.gap
        # dt is fixed by the Rayleigh time (dt_fraction); impact_velocity only caps it (same for all V_s)
        self.sim = self.st.build(contact_model(), dt_fraction=cfg["dt_fraction"], impact_velocity=0.25)
        if sleep:     # powder at rest away from the roller and its heap sleeps (SpreadingStudy.attach_sleep)
            self.st.attach_sleep(True)
        self.rec = RollerRecorder(every=2000, x_snap=0.5 * self.st.plate_length, center=self.st.motion.center)
        self.sim.add_operation(self.rec)
        # checkpoint: one point per group; a killed run started again continues from the newest one
        self.build_wall = time.perf_counter() - self.t0    # build and compile (before the flow's clock)
        fl = self.flow = Flow(checkpoint, every=checkpoint_every).start(self.sim, ["settle", "feed", "stroke", "rest"])
        v = fl.values
        if fl.at("settle"):
            v["t_settle"] = self.st.settle(max_time=cfg["settle_time"], _state=fl.pos["settle"])
            fl.advance("settle")
        self.t_settle = v["t_settle"]
        if fl.at("feed"):
            v.setdefault("feed_top", None)
            if getattr(self.st, "piston", None) is not None:
                pz = self.st.piston
                # feed box: lift the powder above the plate level (resumable: the stroke is kept)
                self.st.raise_piston(0, v.setdefault("piston", {"started": False}))
                if pz["motion"].end_time() > self.sim.time:   # resumed during a top-up rise: finish it
                    self.sim.run(until=pz["motion"].end_time() + 1e-3)
                # top up: the powder above the roller's largest gap must hold about twice a layer
                hm = h_max if h_max is not None else self.st.gap
                v["feed_top"] = raise_feed(self.st, self.sim, 3.2 * hm, cfg.get("piston_speed", 0.05))
            fl.advance("feed")
        self.feed_top = v["feed_top"]
        self.state = self.st.state_dict()             # simulation + strokes, jumps, gate, piston
        self.setup_wall = time.perf_counter() - self.t0
        self.n_points = 0

    def run(self, p: dict) -> dict:
        """One stroke from the settled state; returns the metrics of the layer (SI units)."""
        from taichidem import metrics
        from taichidem.triggers import Every
        t0 = time.perf_counter()
        st, sim, rec, fl = self.st, self.sim, self.rec, self.flow
        if self.n_points:
            if fl.directory is not None:
                raise RuntimeError("Group: a checkpointed group runs one point")
            st.load_state_dict(self.state)
            fl.pos.update(phase="stroke", values={})
        self.n_points += 1
        v = fl.values
        v.setdefault("step0", int(sim.step))
        step0 = v["step0"]
        st.speed, st.spin = p["V_s"], -p["omega_rpm"] * RPM
        H = p["H_seed"] * SCALE
        L = st.plate_length
        rec.trigger = Every(steps=max(1, int(2e-5 / p["V_s"] / sim.dt)))
        if fl.at("stroke"):
            if not fl.started("stroke"):
                if H > self.gap0 * (1 + 1e-12):
                    # raise the roller to this layer's gap: a velocity-free jump of its motion
                    # (geometry.Motion.add_jump), away from the powder, so no overlap is created
                    st.motion.add_jump(time=sim.time, displacement=[0.0, 0.0, H - self.gap0])
                i = [op[0] for op in sim.operations].index(rec)
                sim.operations[i][2] = rec.trigger.next_step(sim.step, sim.dt)
                rec.t, rec.x, rec.fz, rec.snap = [], [], [], None
                # the stroke: open the heap's gate, then translate (and spin) until the roller axis, its
                # lowest point, is 0.3 mm past the plate end (the builder's pass goes on for 4 gaps more)
                if hasattr(st, "open_gate"):
                    st.open_gate()
                dist = (L + 0.3e-3) - roller_axis_x(st, sim)
                st.motion.add_stroke(start=sim.time, duration=dist / st.speed, velocity=[st.speed, 0, 0],
                                     spin=st.spin)
                fl.mark("stroke")
            sim.run(until=st.motion.end_time())
            v["rest_end"] = sim.time + 1e-3            # let the last grains come to rest
            fl.advance("stroke")
        if fl.at("rest"):
            sim.run(until=v["rest_end"])
            fl.advance("rest")
        snap = sim.snapshot(contacts=True)
        x, r = snap["position"], snap["radius"]
        y0 = -0.5 * st.width
        cfg = self.cfg
        ny = max(1, int(round(st.width / cfg["cell"])))
        gx = cfg["grid_x"]
        nx = max(1, int(round((gx[1] - gx[0]) / cfg["cell"])))
        g = metrics.packing_fraction_grid(x, r, x_edges=np.linspace(gx[0], gx[1], nx + 1),
                                          y_edges=np.linspace(y0, y0 + st.width, ny + 1), z_edges=[0.0, H],
                                          periodic_y=st.width)
        # powder layer zone: centres over the measured part of the plate, below the layer top
        n_layer = metrics.count_in_box(x, lo=[gx[0], y0, 0.0], hi=[gx[1], y0 + st.width, H], periodic_y=st.width)
        on_plate = int(np.count_nonzero((x[:, 0] >= 0) & (x[:, 0] <= L)))
        out = {"phi_mean": float(g.mean), "phi_std": float(g.std), "phi_cells": g.phi[:, :, 0].tolist(),
               "n_layer_zone": int(n_layer), "n_on_plate": on_plate, "n_inserted": int(st.n_inserted),
               "n_in_domain": int(sim.n_particles), "n_removed": int(sim.n_removed),
               "settle_time": float(self.t_settle), "feed": self.feed, "feed_surface_m": self.feed_top}
        # three zones at mid-stroke (Fig 5 of the Al2O3 roller-spreading paper): force threshold = the seed's 1e-7 N scaled with the
        # particle weight (×SCALE³), speed threshold = V_s / 4 (the seed gives none)
        if rec.snap is not None:
            s = rec.snap
            z = metrics.classify_zones(s["velocity"], s["contact_pairs"], s["contact_normal_force"],
                                       speed_threshold=0.25 * p["V_s"], force_threshold=1e-7 * SCALE ** 3)
            out["zones"] = {k.name.lower(): int(np.count_nonzero(z == k)) for k in metrics.Zone}
            out["zones_time"] = float(s["time"])
        fz, xs = np.asarray(rec.fz), np.asarray(rec.x)
        over = (xs >= 0) & (xs <= L)
        out["Fz_mean_over_plate"] = float(fz[over].mean()) if over.any() else float("nan")
        out["Fz_max"] = float(fz.max()) if fz.size else float("nan")
        out["roller_width_m"] = float(st.width)
        out["valid"] = point_valid(out)
        out["Fz_series"] = {"x_axis": [round(float(v), 7) for v in xs], "Fz": [float(v) for v in fz]}
        # accounting: every inserted particle is in the domain or was removed (fell off the plate end)
        out["conserved"] = bool(st.n_inserted == sim.n_particles + sim.n_removed)
        if st.sleep is not None and st.sleep.history:
            from _blade_gallery import sleep_summary
            out["sleep"] = sleep_summary(st.sleep)
        out["steps"] = int(sim.step - step0)
        out["dt"] = float(sim.dt)
        out["n_particles"] = int(st.n_inserted)
        out["wall_time_s"] = time.perf_counter() - t0 + (self.setup_wall if self.n_points == 1 else 0.0)
        if fl.directory is not None:                  # the whole point over every restart
            out["wall_time_s"] = fl.wall_time() + self.build_wall
            out["resumed_from_step"] = fl.resumed_from_step
        out["group_setup_wall_s"] = self.setup_wall
        return out

    def close(self):
        self.sim.close()


#: a roller line load (force over the roller's width, the periodic width of the plate) above this [N/m]
#: means particles were jammed between the rigid roller and the plate at a gap near D50 and squeezed to
#: overlaps of order R: the point blew up numerically (the Al2O3 roller-spreading paper reports jamming at
#: H = 50 µm; a soft-sphere DEM with a rigid roller cannot represent it) and is excluded from the trends.
#: 2.5 N/m is 1 mN over the gallery's 0.4 mm roller, where the one jammed point reached 0.36 N (900 N/m)
#: and the others stayed below 0.55 mN (1.4 N/m). A per-width bound, since the roller's load grows with its
#: width: the seed's 2 mm roller bears 5 times the powder of the gallery's.
FZ_BLOWUP_PER_WIDTH = 2.5


def point_valid(m: dict, width: float | None = None) -> bool:
    """The point did not blow up: its largest roller force F_z [N] is below ``FZ_BLOWUP_PER_WIDTH`` times
    the roller width [m] (the metrics' ``roller_width_m``, else ``width``, else the gallery's 0.4 mm), and
    its φ̄ is finite."""
    w = m.get("roller_width_m", width if width is not None else GALLERY["width"])
    return bool(abs(m.get("Fz_max", 0.0)) < FZ_BLOWUP_PER_WIDTH * w and math.isfinite(m.get("phi_mean", float("nan"))))


# ---------------------------------------------------------------------------------------------- sweep
def sweep_points(cfg: dict) -> list:
    """One-factor-at-a-time sweeps around BASE; the base point is shared."""
    pts, seen = [], set()
    for key, values in cfg["sweeps"].items():
        for v in values:
            p = dict(cfg.get("base", BASE))
            p[key] = v
            tag = tuple(sorted(p.items()))
            if tag not in seen:
                seen.add(tag)
                pts.append(p)
    return pts


def _trend(results, base, key, metric, sign, label):
    """PASS if the seed-averaged metric moves in direction ``sign`` (+1 up, −1 down, 0 flat within
    ±0.05 absolute) from the smallest to the largest value of ``key`` in its sweep."""
    rows = [r for r in results if all(r["params"][k] == base[k] for k in base if k != key)
            and point_valid(r["metrics"])]
    vals = sorted({r["params"][key] for r in rows})
    if len(vals) < 2:
        return None
    mean = lambda v: float(np.mean([r["metrics"][metric] for r in rows if r["params"][key] == v]))  # noqa: E731
    lo, hi = mean(vals[0]), mean(vals[-1])
    if sign == 0:
        ok = abs(hi - lo) <= 0.05
    else:
        ok = (hi - lo) * sign > 0
    return {"trend": label, "key": key, "metric": metric, "from": vals[0], "to": vals[-1], "value_from": lo,
            "value_to": hi, "result": "PASS" if ok else "FAIL"}


TRENDS = [("V_s", "phi_mean", -1, "phi_mean falls with V_s"),
          ("V_s", "phi_std", +1, "S rises with V_s"),
          ("V_s", "n_layer_zone", -1, "particles in the layer zone fall with V_s"),
          ("omega_rpm", "phi_mean", 0, "omega barely changes phi_mean (|dphi| <= 0.05)"),
          ("H_seed", "phi_mean", +1, "phi_mean rises with layer thickness"),
          ("D_roller", "phi_mean", +1, "phi_mean rises with roller diameter"),
          ("D_roller", "Fz_mean_over_plate", +1, "roller vertical force rises with diameter")]


def figures(results, out_dir, img_dir=None, base=BASE):
    try:
        import matplotlib
        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    paths = []
    panels = [("V_s", 1e3, "V_s [mm/s]"), ("omega_rpm", 1.0, "ω [rpm]"), ("D_roller", 1e3, "roller D [mm]"),
              ("H_seed", 1e6, "seed layer H [µm] (model: ×1.5)")]
    panels = [pp for pp in panels if len({r["params"][pp[0]] for r in results}) > 1] or panels[:1]
    fig, axes = plt.subplots(2, len(panels), figsize=(3.2 * len(panels), 5.2), squeeze=False)
    for j, (key, fac, lab) in enumerate(panels):
        rows = [r for r in results if all(r["params"][k] == base[k] for k in base if k != key)]
        xs = sorted({r["params"][key] for r in rows})
        for i, (met, ylab) in enumerate([("phi_mean", "φ̄"), ("phi_std", "S")]):
            ax = axes[i][j]
            good = [r for r in rows if point_valid(r["metrics"])]
            for r in rows:
                if not point_valid(r["metrics"]):
                    ax.plot(r["params"][key] * fac, r["metrics"][met], "x", color="C3", ms=7,
                            label="blew up (jammed)")
                    ax.legend(fontsize=6)
            gx = sorted({r["params"][key] for r in good})
            ax.plot([v * fac for v in gx],
                    [np.mean([r["metrics"][met] for r in good if r["params"][key] == v]) for v in gx], "-s", color="C0")
            ax.set_xlabel(lab)
            ax.set_ylabel(ylab)
            ax.set_ylim(bottom=0)
            ax.grid(alpha=0.3)
    fig.suptitle("The Al2O3 roller-spreading paper, roller, reduced scale: grid packing fraction of the layer")
    fig.tight_layout()
    p1 = os.path.join(out_dir, "seed002_phi.png")
    fig.savefig(p1, dpi=80)
    plt.close(fig)
    paths.append(p1)
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    for r in results:
        if all(r["params"][k] == base[k] for k in base if k != "D_roller") and r["seed"] == results[0]["seed"]:
            s = r["metrics"]["Fz_series"]
            ax.plot(np.asarray(s["x_axis"]) * 1e3, np.asarray(s["Fz"]) * 1e6, lw=0.8,
                    label=f"D = {r['params']['D_roller'] * 1e3:.0f} mm")
    ax.axvspan(0, results[0]["setup"]["plate_length_mm"], color="0.9")
    ax.set_xlabel("roller axis x [mm] (plate: shaded)")
    ax.set_ylabel("F_z on roller [µN]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p2 = os.path.join(out_dir, "seed002_fz.png")
    fig.savefig(p2, dpi=80)
    plt.close(fig)
    paths.append(p2)
    if img_dir:
        import shutil
        os.makedirs(img_dir, exist_ok=True)
        for pth in paths:
            shutil.copy(pth, os.path.join(img_dir, os.path.basename(pth)))
    return paths


def reanalyse(path: str, out_dir: str, img_dir=None) -> dict:
    """Recompute the validity flags, trends and figures of a stored sweep (no simulation)."""
    with open(path) as fh:
        summary = json.load(fh)
    base = summary["setup"]["base"]
    results = []
    width = summary["setup"].get("width_mm")
    for r in summary["points"]:
        r["metrics"]["valid"] = point_valid(r["metrics"], None if width is None else width * 1e-3)
        results.append(dict(r, setup=summary["setup"]))
    trends = [t for t in (_trend(results, base, *tr) for tr in TRENDS) if t is not None]
    for t in trends:
        print(f"[{NAME}] {t['result']}: {t['trend']} ({t['metric']} {t['value_from']:.4g} -> {t['value_to']:.4g})")
    os.makedirs(out_dir, exist_ok=True)
    summary["trends"] = trends
    summary["figures"] = figures(results, out_dir, img_dir, base=base)
    summary["reanalysed"] = "validity flags and trends recomputed by --reanalyse (no new simulation)"
    with open(os.path.join(out_dir, "results.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", choices=("smoke", "gallery", "seed"), default="gallery",
                    help="smoke: tiny CI run (<= 90 s); gallery: the gallery's reduced size; seed: the seed's 10 mm x 2 mm platform, V_s 40 / 80 / 160 mm/s (E and grain size reduced as in the gallery)")
    ap.add_argument("--smoke", action="store_const", const="smoke", dest="scale", help="alias of --scale smoke")
    ap.add_argument("--out", default=os.path.join("examples", "out", NAME))
    ap.add_argument("--seeds", type=int, default=1, help="random seeds per sweep point")
    ap.add_argument("--precision", default="f64", choices=["f32", "f64"])
    ap.add_argument("--img-dir", default=None, help="also copy the figures here (docs/gallery/img)")
    ap.add_argument("--feed", default=None, choices=["heap", "piston"],
                    help="roller_study feed: a heap behind a gate (default) or the Al2O3 roller-spreading paper's feed box with a rising "
                         "piston (at this plate size the mound above the roller gap is limited by the angle of "
                         "repose: see docs/gallery/seed002_roller.md)")
    ap.add_argument("--only", default=None, help="comma-separated sweep keys to run (e.g. V_s,omega_rpm)")
    ap.add_argument("--reanalyse", default=None, metavar="RESULTS_JSON",
                    help="no simulation: recompute validity flags, trends and figures of a stored results.json")
    ap.add_argument("--first-seed", type=int, default=0, help="random seed of the first powder realisation")
    ap.add_argument("--checkpoint-every", type=int, default=20000, help="steps between checkpoints")
    ap.add_argument("--checkpoint", default=None, metavar="DIR",
                    help="write a checkpoint every 20,000 steps into DIR/<point>/ and, when one is there, continue "
                    "from it (one point per run: --point V_s=... --seeds 1)")
    ap.add_argument("--point", action="append", default=[], metavar="KEY=VALUE",
                    help="run only the sweep points with this parameter value (e.g. V_s=0.04; repeatable)")
    ap.add_argument("--sleep", action="store_true",
                    help="put the powder at rest away from the roller to sleep (SpreadingStudy.attach_sleep defaults: "
                    "at rest below 1 %% of the roller speed for 3 checks 100 steps apart, nothing within 4 d_max of "
                    "the roller or in the heap ahead of it)")
    a = ap.parse_args(argv)
    a.smoke = a.scale == "smoke"
    if a.reanalyse:
        return reanalyse(a.reanalyse, a.out, a.img_dir)
    from taichidem import runtime
    if not (runtime.is_initialized() and runtime.precision() == a.precision):
        runtime.init(arch="cpu", precision=a.precision)     # reuse a live runtime (tests) if it matches
    cfg = dict({"smoke": SMOKE, "gallery": GALLERY, "seed": SEED}[a.scale])
    if a.feed:
        cfg["feed"] = a.feed
    if a.only:
        cfg["sweeps"] = {k: v for k, v in cfg["sweeps"].items() if k in a.only.split(",")}
    os.makedirs(a.out, exist_ok=True)
    setup = {"seed_file": SEED_FILE, "mode": a.scale, "precision": a.precision,
             "arch": "cpu", "size_scale": SCALE, "psd_um": [24 * SCALE, 48 * SCALE, 72 * SCALE],
             "psd_bounds_um": [27, 150], "E_powder_Pa": cfg["E"], "dt_fraction_of_rayleigh": cfg["dt_fraction"],
             "plate_length_mm": cfg["plate_length"] * 1e3, "width_mm": cfg["width"] * 1e3,
             "cell_mm": cfg["cell"] * 1e3, "grid_x_mm": [v * 1e3 for v in cfg["grid_x"]],
             "heap_mm": [cfg["heap_length"] * 1e3, cfg["heap_height"] * 1e3], "heap_fraction": cfg["heap_fraction"],
             "model": "NormalJKR + DampingRestitution + TangentialMindlin + RollingConstantTorque",
             "base": cfg.get("base", BASE), "seeds_per_point": a.seeds, "feed": cfg.get("feed", "heap"),
             "sleep": bool(a.sleep)}
    results = []
    t_all = time.perf_counter()
    pts = sweep_points(cfg)
    for spec in a.point:
        key, _, val = spec.partition("=")
        pts = [p for p in pts if key in p and math.isclose(p[key], float(val), rel_tol=1e-9)]
    if not pts:
        ap.error(f"--point {a.point}: no sweep point matches")
    groups = {}
    for p in pts:
        groups.setdefault(p["D_roller"], []).append(p)
    todo = [(p, k) for key in groups for k in range(a.first_seed, a.first_seed + a.seeds) for p in groups[key]]
    group = None
    for p, k in todo:
        gkey = (p["D_roller"], k)
        if group is None or group.key != gkey:
            if group is not None:
                group.close()
            hmin = min(q["H_seed"] for q in groups[p["D_roller"]])
            hmax = max(q["H_seed"] for q in groups[p["D_roller"]]) * SCALE
            if a.checkpoint and len(todo) > 1:
                ap.error("--checkpoint: one point per run (e.g. --point V_s=0.04 --seeds 1)")
            ck = os.path.join(a.checkpoint, f"Vs{p['V_s']:g}_s{k}") if a.checkpoint else None
            group = Group(dict(p, H_seed=hmin), cfg, seed=k, h_max=hmax, checkpoint=ck, checkpoint_every=a.checkpoint_every,
                          sleep=a.sleep)
            group.key = gkey
        m = group.run(p)
        row = {"params": p, "seed": k, "metrics": m, "setup": setup}
        results.append(row)
        with open(os.path.join(a.out, "results_partial.json"), "w") as fh:   # survives an interrupted sweep
            json.dump({"name": NAME, "setup": setup, "partial": True,
                       "points": [{k2: v for k2, v in r.items() if k2 != "setup"} for r in results]}, fh)
        print(f"[{NAME}] V_s={p['V_s'] * 1e3:.0f} mm/s ω={p['omega_rpm']:.0f} rpm D={p['D_roller'] * 1e3:.0f} mm "
              f"H={p['H_seed'] * SCALE * 1e6:.0f} µm seed={k}: φ̄={m['phi_mean']:.3f} S={m['phi_std']:.3f} "
              f"layer={m['n_layer_zone']} N={m['n_particles']} steps={m['steps']} wall={m['wall_time_s']:.0f} s",
              flush=True)
    if group is not None:
        group.close()
    trends = [t for t in (_trend(results, cfg.get("base", BASE), *tr) for tr in TRENDS) if t is not None]
    for t in trends:
        print(f"[{NAME}] {t['result']}: {t['trend']} ({t['metric']} {t['value_from']:.4g} -> {t['value_to']:.4g})")
    figs = figures(results, a.out, a.img_dir, base=cfg.get("base", BASE))
    summary = {"name": NAME, "setup": setup, "points": [{k: v for k, v in r.items() if k != "setup"} for r in results],
               "trends": trends, "figures": figs, "wall_time_s": time.perf_counter() - t_all}
    with open(os.path.join(a.out, "results.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
