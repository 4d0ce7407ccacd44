"""Sleeping particles: CPU cost and error of taichidem.Sleep.

Run:  python benchmarks/bench_sleep.py                 # both cases (~10 min CPU on 1 thread)
      python benchmarks/bench_sleep.py --case spread   # blade spreading only
      python benchmarks/bench_sleep.py --case bed      # 50,000-sphere settled bed only
      python benchmarks/bench_sleep.py --case check    # one check's cost: kernels vs numpy reference
      python benchmarks/bench_sleep.py --quick         # small smoke version

Every timing is CPU time (``time.process_time()``) of one Taichi thread (``td.init(arch="cpu",
precision="f64", cpu_threads=1)``): the machine is shared and wall time is noise.

1. ``spread``: a blade (``spreading.blade_study``) spreads a heap over a 3 mm plate (demo powder:
   316L-like, E = 0.21 GPa, PSD 60 ± 8 µm truncated to 45–80 µm, friction 0.5, Hertz–Mindlin with EPSD
   rolling friction 0.1 so that the deposited powder comes to rest), blade speed 0.25 m/s, gap 200 µm
   (3.3 D), a 2.5 mm plate, a periodic strip 0.3 mm wide, heap 0.8 x 0.8 mm (514 particles; settled
   for 5 ms). At 0.6 mm width the whole heap was pushed off the plate (no layer: see sleep.md). The heap is settled once
   (cached in benchmarks/cache/, not committed); from that same settled state the stroke runs twice:
   without and with ``Sleep`` (``SpreadingStudy.attach_sleep`` defaults: speed 1 % of the blade speed,
   3 checks 100 steps apart, window 4 d_max around the blade, lookahead heap length + 2 d_max). Then
   both layers relax for ``--relax`` s with the blade gone (the layer comes to rest; most sleeps).
   Reported: CPU time of the stroke and of the relaxation, the fraction of particle-steps asleep, and
   the bed metrics of both layers (``SpreadingStudy.layer_metrics``: φ̄, S, packing density, R_q, ...).
2. ``bed``: the settled 50,000-sphere bed of bench_throughput (benchmarks/cache/bed.npz): all put to
   sleep, then one sphere dropped on its top at 0.2 m/s; CPU cost per step with and without sleeping
   (the same drop in both), and how many particles the drop woke.
Results: benchmarks/results/sleep.json and sleep.md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import sys
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.path.join(HERE, "cache")
RESULTS = os.path.join(HERE, "results", "sleep.json")


def _init():
    import taichidem as td
    warnings.filterwarnings("ignore")
    td.init(arch="cpu", precision="f64", cpu_threads=1)
    return td


# ---------------------------------------------------------------------------------- 1. spreading
def _study(td, quick):
    from taichidem import spreading
    from taichidem.psd import TruncatedNormal
    steel = td.Material("316L", density=7980.0, youngs_modulus=2.1e8, poisson_ratio=0.3, restitution=0.5,
                        friction=0.5, rolling_friction=0.1)
    psd = TruncatedNormal(60e-6, 8e-6, 45e-6, 80e-6)
    plate, width = (1.5e-3, 0.3e-3) if quick else (2.5e-3, 0.3e-3)
    return spreading.blade_study(material=steel, psd=psd, gap=200e-6, blade_speed=0.25, plate_length=plate,
                                 width=width, heap_length=0.8e-3, heap_height=0.8e-3, step_height=60e-6)


def _model(td):
    return td.models.hertz_mindlin(rolling=td.models.RollingEPSD())


def _settled(td, quick):
    path = os.path.join(CACHE, f"sleep_spread_v4{'_quick' if quick else ''}.pkl")
    if os.path.exists(path):
        with open(path, "rb") as fh:
            return pickle.load(fh)
    st = _study(td, quick)
    st.build(_model(td))
    c0 = time.process_time()
    t = st.settle(max_time=0.005)
    print(f"settled {st.sim.n_particles} particles in {t:.4f} s simulated, {time.process_time() - c0:.0f} s CPU",
          flush=True)
    state = st.state_dict()
    os.makedirs(CACHE, exist_ok=True)
    with open(path, "wb") as fh:
        pickle.dump(state, fh)
    return state


def _asleep_fraction(op, n_steps_ref=None):
    """Fraction of particle-steps asleep over the checks of ``op`` (checks are evenly spaced)."""
    h = op.history
    if not h:
        return 0.0
    aw = np.array([x[1] for x in h], float)
    sl = np.array([x[2] for x in h], float)
    return float(sl.sum() / max((aw + sl).sum(), 1.0))


def run_spread(args):
    td = _init()
    state = _settled(td, args.quick)
    out = {}
    for mode in ("awake", "sleep"):
        st = _study(td, args.quick)
        sim = st.build(_model(td))
        st.load_state_dict(state)
        op = st.attach_sleep(True) if mode == "sleep" else None
        n0 = sim.n_particles
        s0, r0 = sim.step, sim.n_rebuilds
        c0 = time.process_time()
        st.spread_layer()
        c_stroke = time.process_time() - c0
        s1 = sim.step
        h_stroke = len(op.history) if op else 0
        m_stroke = st.layer_metrics(0)
        # relaxation: the blade parked beyond the plate, the layer comes to rest
        c0 = time.process_time()
        sim.run(until=sim.time + args.relax)
        c_relax = time.process_time() - c0
        m_relax = st.layer_metrics(0)
        rec = {"n_particles_start": n0, "dt": sim.dt, "stroke_steps": s1 - s0, "stroke_cpu_s": c_stroke,
               "relax_steps": sim.step - s1, "relax_cpu_s": c_relax, "rebuilds": sim.n_rebuilds - r0,
               "metrics_after_stroke": m_stroke, "metrics_after_relax": m_relax}
        if op is not None:
            hs = op.history
            rec["asleep_fraction_stroke"] = _asleep_fraction(type("H", (), {"history": hs[:h_stroke]})())
            rec["asleep_fraction_relax"] = _asleep_fraction(type("H", (), {"history": hs[h_stroke:]})())
            rec["asleep_at_end"] = int(hs[-1][2]) if hs else 0
            rec["n_slept"] = int(sum(x[3] for x in hs))
            rec["n_woken"] = int(sum(x[4] for x in hs))
            rec["sleep"] = repr(op)
        out[mode] = rec
        print(mode, json.dumps({k: v for k, v in rec.items() if not k.startswith("metrics")}), flush=True)
        for k in ("metrics_after_stroke", "metrics_after_relax"):
            print("   ", k, {q: round(v, 5) if isinstance(v, float) else v for q, v in rec[k].items()}, flush=True)
    a, s = out["awake"], out["sleep"]
    out["speedup_stroke"] = a["stroke_cpu_s"] / s["stroke_cpu_s"]
    out["speedup_relax"] = a["relax_cpu_s"] / s["relax_cpu_s"]
    out["speedup_total"] = (a["stroke_cpu_s"] + a["relax_cpu_s"]) / (s["stroke_cpu_s"] + s["relax_cpu_s"])
    print("speed-ups", out["speedup_stroke"], out["speedup_relax"], out["speedup_total"], flush=True)
    return out


# ---------------------------------------------------------------------------------- 2. settled bed
def run_bed(args):
    td = _init()
    sys.path.insert(0, HERE)
    import bench_throughput as bt
    x, r = bt.load_bed()
    if args.quick:
        keep = x[:, 2] < np.percentile(x[:, 2], 20)
        x, r = x[keep], r[keep]
    top = float(x[:, 2].max())
    c = np.array([0.5 * bt.BOX[0], 0.5 * bt.BOX[1]])
    k_top = int(np.argmin(np.linalg.norm(x[:, :2] - c, axis=1) + 1e3 * (top - x[:, 2])))
    drop = x[k_top] + np.array([0.0, 0.0, 2.05 * bt.RADIUS])     # lands after ~150 steps
    out = {"n": int(len(r))}
    for mode in ("awake", "sleep"):
        sc = bt._scene(td, x, r)
        sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=bt.DT, reserve=1)
        op = None
        c0 = time.process_time()
        if mode == "sleep":
            op = sim.add_operation(td.Sleep(speed=args.bed_speed, checks=2), td.Every(steps=50))
            while op.n_sleeping() < 0.999 * sim.n_particles and sim.step < 3000:
                sim.run(steps=50)
            out["steps_to_sleep"] = sim.step
            out["asleep_before_drop"] = op.n_sleeping()
        else:
            sim.run(steps=300)
        out[f"prep_cpu_{mode}_s"] = time.process_time() - c0
        # the same drop in both runs
        sim.insert_particles(positions=[drop], radii=[bt.RADIUS], material=sc.materials[0],
                             velocities=[[0.0, 0.0, -0.2]])
        sim.run(steps=20)
        c0 = time.process_time()
        awake = []
        for _ in range(args.bed_steps // 50):
            sim.run(steps=50)
            if op is not None:
                awake.append(int(op.history[-1][1]))
        cpu = time.process_time() - c0
        out[f"cpu_per_step_{mode}_ms"] = 1e3 * cpu / (args.bed_steps // 50 * 50)
        if op is not None:
            out["awake_after_drop"] = awake
            out["max_awake_after_drop"] = max(awake)
            out["total_entries_sleep"] = int(sim.engine.total[None])
        else:
            out["total_entries_awake"] = int(sim.engine.total[None])
        print(mode, {k: v for k, v in out.items() if k != "awake_after_drop"}, flush=True)
        del sim
    out["speedup_per_step"] = out["cpu_per_step_awake_ms"] / out["cpu_per_step_sleep_ms"]
    print("bed speed-up per step", out["speedup_per_step"], flush=True)
    return out


# ---------------------------------------------------------------------------------- 3. one check
def run_check(args):
    """CPU cost of one Sleep check's classification (speeds, neighbour disturbance, the moving blade's
    window and lookahead, wake hops, counters): the Taichi kernels against the numpy reference on the
    same state, a simple-cubic bed of touching spheres (R = 30 um) on a floor with a blade (a solid box)
    moving in at 0.1 m/s; half the bed put to sleep first so the hops have frozen contacts to follow."""
    td = _init()
    R = 30e-6
    nx, nz = (20, 6) if args.quick else (args.check_nx, 6)
    g = (np.arange(nx) + 0.5) * 2 * R
    X, Y, Z = np.meshgrid(g, g, R + 2 * R * np.arange(nz), indexing="ij")
    x = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    L = nx * 2 * R
    mat = td.Material("steel", density=7980.0, youngs_modulus=2.1e8, poisson_ratio=0.3, restitution=0.5,
                      friction=0.5)
    sc = td.Scene(bounds=([-2e-3, 0, -R], [L + 1e-3, L, 40 * R]), periodic=(False, True, False),
                  gravity=(0, 0, -9.81))
    sc.add_particles(positions=x, radii=np.full(len(x), R), material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    blade = td.geometry.WallBox(lo=[-1.5e-3, -math.inf, 4 * R], hi=[-0.5e-3, math.inf, 40 * R], inside=False)
    sc.add_wall(blade, material=mat, motion=td.geometry.MotionLinear([0.1, 0, 0]), name="blade")
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=2e-7)
    op = sim.add_operation(td.Sleep(speed=1e-3, checks=1, recoater="blade", window=4 * 2 * R,
                                    lookahead=1e-3, wake_hops=3), td.Every(steps=100))
    sim.run(steps=1)
    # half the bed (x beyond the middle) asleep: flag 2, then the operation's own bookkeeping at a check
    st = sim.engine_state("position", "flag")
    st["flag"][st["position"][:, 0] > 0.5 * L] = 2
    sim.set_engine_state(flag=st["flag"])
    sim.rebuild_neighbours()
    op._grow(sim.next_particle_id)
    plan = op._wall_plan(sim)
    out = {"n": int(sim.n_particles), "wall_poses": int(sum(len(p[3]) for p in plan))}
    for ref in (False, True):
        op._classify(sim, plan, reference=ref)          # compile / warm
        k = 3 if ref else 50
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(k):
            saved, op.count = op.count, op.count.copy()
            op._classify(sim, plan, reference=ref)
            op.count = saved
        name = "numpy" if ref else "kernel"
        out[f"{name}_cpu_ms"] = 1e3 * (time.process_time() - c0) / k
        out[f"{name}_wall_ms"] = 1e3 * (time.perf_counter() - t0) / k
    out["kernel_cpu_ms_per_10k"] = out["kernel_cpu_ms"] * 1e4 / out["n"]
    out["numpy_cpu_ms_per_10k"] = out["numpy_cpu_ms"] * 1e4 / out["n"]
    print("check", out, flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=("spread", "bed", "check", "all"), default="all")
    ap.add_argument("--check-nx", type=int, default=40, help="bed of nx x nx x 6 spheres for --case check")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--relax", type=float, default=3e-3, help="[s] relaxation after the stroke")
    ap.add_argument("--bed-steps", type=int, default=400)
    ap.add_argument("--bed-speed", type=float, default=2e-3, help="[m/s] Sleep speed for the bed")
    args = ap.parse_args()
    res = {}
    if args.case in ("spread", "all"):
        res["spread" + ("_quick" if args.quick else "")] = run_spread(args)
    if args.case in ("bed", "all"):
        res["bed" + ("_quick" if args.quick else "")] = run_bed(args)
    if args.case == "check":
        res["check" + ("_quick" if args.quick else "")] = run_check(args)
    if not args.quick:
        os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
        if os.path.exists(RESULTS):              # merge: another case may have been written meanwhile
            with open(RESULTS) as fh:
                old = json.load(fh)
            old.update({k: v for k, v in res.items() if k in ("spread", "bed") and
                        (k == "spread") == (args.case == "spread") or args.case == "all"})
            if "check" in res:
                old["check"] = res["check"]
            res = old
        with open(RESULTS, "w") as fh:
            json.dump(res, fh, indent=1, default=float)
    print(json.dumps(res, default=float)[:2000])


if __name__ == "__main__":
    main()
