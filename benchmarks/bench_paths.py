"""What each engine path buys: every code path and switch of the engine against the default, on three
scenes, in alternated rounds (CPU).

Run:  python benchmarks/bench_paths.py            # the table of benchmarks/README.md (one worker per
                                                  # variant and scene, each compiling: long on a loaded machine)
      python benchmarks/bench_paths.py --quick    # four variants, short chunks (smoke test, a few min)
      python benchmarks/bench_paths.py --scenes bed --variants default,f32 --rounds 5

Scenes (the cached states of the other benchmarks; built on first use):
  bed   the settled bed of ``bench_scaling.py`` with 10,000 spheres (R = 30 µm, Hertz–Mindlin, dt 5e-8 s,
        skin 9 µm, periodic in x and y, floor plane): dense, everything at rest.
  heap  the 1.2 mm blade stroke of ``bench_spreading_liggghts.py`` (20,000 spheres of 54–66 µm,
        Hertz–Mindlin + EPSD rolling, moving STL blade, dt 5.5e-7 s, skin 9 µm): a short, dilute heap in
        which every sphere moves. The timed window starts ``--heap-start`` steps into the stroke.
  seed  the seed-scale blade stroke of ``bench_spreading_liggghts.py --size seed`` (5,000 spheres, 4 mm
        plate, skin r_min), taichidem side only, the same window idea (``--seed-start``): a fixed number
        of steps, not the whole stroke.

Variants (``VARIANTS``): the default a user gets (f64, the CPUs of the machine, ``EngineOptions()``,
the path chooser) and, one at a time, each switch the other way, through the public options only
(``taichidem.init``, ``Simulation(half_list=, serial_below=, engine_options=)``).

How it is timed: every variant runs in its own worker process (``taichidem.init`` once per process),
all started from the same state (the spreading scenes: a ``state_dict`` taken at the window's start by
one run of the default, loaded by every worker), warmed up by the same number of steps (compilation, the
chooser's trial blocks, a rebuild). Then ``--rounds`` rounds: in each round every variant runs the same
``--steps`` steps in turn (the order rotates from round to round), so every variant covers the same
stretch of the trajectory and the round's ratio variant / default is measured side by side on a shared,
noisy machine. Reported: the median over rounds of those wall-time ratios (and their range), the CPU
time ratios, the default's particle-steps/s, the blocks each path ran (``Simulation.step_paths``), the
load average, and the largest position difference from the default at the end (0: the same bits).

Results: benchmarks/results/paths.json and paths.md (``--out``). Units: SI; particle-steps/s = N K / wall
time of K steps.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import platform
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
CACHE = os.path.join(HERE, "cache")
RESULTS = os.path.join(HERE, "results")

# name -> (switch, the default's side, this variant's side, init kwargs, Simulation kwargs, EngineOptions kwargs)
VARIANTS = {
    "default": ("-", "-", "defaults", {}, {}, {}),
    "one_thread": ("second CPU thread", "all CPUs", "cpu_threads=1", {"cpu_threads": 1}, {}, {}),
    "full_list": ("half list", "half list (each pair once)", "half_list=False (full list)", {},
                  {"half_list": False}, {}),
    "fixed_serial": ("path chooser", "chooser", "serial block kernel only (serial_below=2**31-1)", {},
                     {"serial_below": 2 ** 31 - 1}, {}),
    "fixed_parallel": ("path chooser", "chooser", "parallel path only (serial_below=0)", {},
                       {"serial_below": 0}, {}),
    "per_step": ("threaded block kernel", "k_block_threaded", "threaded_blocks=False (one k_step a step)", {},
                 {}, {"threaded_blocks": False}),
    "plain_rebuild": ("fused rebuild", "k_rebuild_threaded (>= 4000)", "threaded_rebuild=False", {}, {},
                      {"threaded_rebuild": False}),
    "parallel_sort": ("serial cell sort (CPU)", "serial counting sort", "parallel_rebuild=True (atomic sort)",
                      {}, {}, {"parallel_rebuild": True}),
    "atomics": ("coloured chunks (CPU)", "two colours of chunks", "half_list_atomics=True (GPU layout)", {},
                {}, {"half_list_atomics": True}),
    "cell_scan": ("z-column scan", "z_column=True", "z_column=False (cell by cell)", {}, {},
                  {"z_column": False}),
    "f32": ("precision", "f64", "f32", {"precision": "f32"}, {}, {}),
    "fast_compile": ("compiler passes", "full optimisation", "fast_compile=True", {"fast_compile": True}, {}, {}),
}
QUICK_VARIANTS = ("default", "fixed_serial", "fixed_parallel", "full_list")

SCENES = ("bed", "heap", "seed")
# steps per timed chunk, warm-up steps, default window start (multiples of the 128-step pose block)
SCENE_STEPS = {"bed": (256, 768, 0), "heap": (128, 768, 5120), "seed": (512, 768, 12288)}
QUICK_STEPS = {"bed": (128, 256, 0), "heap": (128, 256, 1024), "seed": (256, 256, 2048)}


def _quiet():
    import warnings
    warnings.filterwarnings("ignore")


# ---------------------------------------------------------------------------------- scenes
def build(td, scene, sim_kw):
    """The Simulation of ``scene`` (``td.init`` done before)."""
    import bench_spreading_liggghts as bs
    import bench_throughput as bt
    if scene == "bed":
        x, r, box = bt.bed(10_000)
        return td.Simulation(bt._scene(td, x, r, box=box), td.models.hertz_mindlin(), dt=bt.DT, skin=bt.SKIN,
                             **sim_kw)
    size = bs._size("full" if scene == "heap" else "seed")
    stl = os.path.join(bs.CACHE, f"spread_blade_{size['name']}.stl")
    if not os.path.exists(stl):
        bs.write_stl("blade", size, stl)
    skin = bs.SKIN if scene == "heap" else float(bs.load_heap(size)[1].min())
    sim, _ = bs.build_td(td, "blade", size, "plain", skin=skin, **sim_kw)
    return sim


def ensure_states(scenes, starts, threads):
    """The cached heaps and, for the spreading scenes, the state at the window's start (default run)."""
    import bench_spreading_liggghts as bs
    for scene in scenes:
        if scene == "bed":
            continue
        size = bs._size("full" if scene == "heap" else "seed")
        if not os.path.exists(bs.heap_path(size)):
            print(f"preparing the {size['name']} heap ...", flush=True)
            subprocess.run([sys.executable, bs.__file__, "prepare", "--size", size["name"]], check=True)
        p = state_path(scene, starts[scene])
        if starts[scene] > 0 and not os.path.exists(p):
            print(f"running the {scene} scene to step {starts[scene]} (default settings) ...", flush=True)
            subprocess.run([sys.executable, os.path.abspath(__file__), "state", "--scene", scene,
                            "--start", str(starts[scene]), "--threads", str(threads)], check=True)


def state_path(scene, start):
    return os.path.join(CACHE, f"paths_state_{scene}_{start}.pkl")


def make_state(args):
    import taichidem as td
    _quiet()
    td.init(arch="cpu", precision="f64", cpu_threads=args.threads, fast_compile=False)
    sim = build(td, args.scene, {})
    sim.run(steps=args.start)
    with open(state_path(args.scene, args.start) + ".tmp", "wb") as fh:
        pickle.dump(sim.state_dict(), fh)
    os.replace(state_path(args.scene, args.start) + ".tmp", state_path(args.scene, args.start))


def _cast_like(st, sim):
    """The state dict's float arrays in the engine's precision (a state taken in f64, loaded in f32)."""
    e = sim.engine
    for k, arr in st["fields"].items():
        want = getattr(e, k).to_numpy().dtype
        st["fields"][k] = np.asarray(arr).astype(want, copy=False)
    hist_dt = sim._store.hist.to_numpy().dtype
    st["store"]["hist"] = np.asarray(st["store"]["hist"]).astype(hist_dt, copy=False)
    for wi, m in sim._meshes:
        d = st["meshes"][str(wi)]
        d["hist"] = np.asarray(d["hist"]).astype(m.hist.to_numpy().dtype, copy=False)
    return st


# ---------------------------------------------------------------------------------- worker
def worker(args):
    """One variant: build, restore, warm up, then answer ``run K`` / ``snap PATH`` / ``quit`` on stdin."""
    import taichidem as td
    from taichidem.engine import EngineOptions
    _quiet()
    _, _, _, init_kw, sim_kw, opt_kw = VARIANTS[args.variant]
    kw = {"precision": "f64", "cpu_threads": args.threads, "fast_compile": False}
    kw.update(init_kw)
    t0 = time.perf_counter()
    td.init(arch="cpu", **kw)
    sim = build(td, args.scene, dict(sim_kw, engine_options=EngineOptions(**opt_kw)))
    if args.start > 0:
        with open(state_path(args.scene, args.start), "rb") as fh:
            st = pickle.load(fh)
        sim.load_state_dict(_cast_like(st, sim))
    t1 = time.perf_counter()
    sim.run(steps=args.warmup)
    out = {"setup_s": t1 - t0, "warmup_s": time.perf_counter() - t1, "n": sim.n_particles, "step": sim.step,
           "half_list": bool(sim.engine.half), "threaded_blocks": bool(sim.engine.threaded_blocks),
           "threaded_rebuild": bool(sim.engine.threaded_rebuild)}
    print("READY " + json.dumps(out), flush=True)
    for line in sys.stdin:
        cmd = line.split()
        if not cmd:
            continue
        if cmd[0] == "run":
            k = int(cmd[1])
            p0, nr0, n0 = dict(sim.step_paths), sim.n_rebuilds, sim.n_particles
            c0, w0 = time.process_time(), time.perf_counter()
            sim.run(steps=k)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            res = {"wall_s": wall, "cpu_s": cpu, "steps": k, "n_start": n0, "n_end": sim.n_particles,
                   "rebuilds": sim.n_rebuilds - nr0, "load1": os.getloadavg()[0],
                   "paths": {p: sim.step_paths[p] - p0.get(p, 0) for p in sim.step_paths}}
            print("RES " + json.dumps(res), flush=True)
        elif cmd[0] == "snap":
            s = sim.snapshot()
            np.savez(cmd[1], position=s["position"], velocity=s["velocity"], id=s["id"])
            print("RES {}", flush=True)
        else:
            break


class Worker:
    def __init__(self, scene, variant, args, start, warmup):
        argv = [sys.executable, os.path.abspath(__file__), "worker", "--scene", scene, "--variant", variant,
                "--threads", str(args.threads), "--start", str(start), "--warmup", str(warmup)]
        self.name = variant
        self.p = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self.info = None

    def _read(self, tag):
        while True:
            ln = self.p.stdout.readline()
            if not ln:
                raise RuntimeError(f"bench_paths: worker {self.name} ended (exit {self.p.wait()})")
            if ln.startswith(tag + " "):
                return json.loads(ln[len(tag) + 1:])

    def ready(self):
        self.info = self._read("READY")
        return self.info

    def ask(self, cmd):
        self.p.stdin.write(cmd + "\n")
        self.p.stdin.flush()
        return self._read("RES")

    def close(self):
        try:
            self.p.stdin.write("quit\n")
            self.p.stdin.flush()
        except BrokenPipeError:
            pass
        self.p.wait()


# ---------------------------------------------------------------------------------- coordinator
def machine():
    model, flags = "", ""
    with open("/proc/cpuinfo") as f:
        for ln in f:
            if ln.startswith("model name") and not model:
                model = ln.split(":", 1)[1].strip()
            if ln.startswith("flags") and not flags:
                flags = " ".join(fl for fl in ("avx2", "avx512f", "fma") if fl in ln.split())
    import taichi
    return {"nproc": os.cpu_count(), "cpu_model": model, "cpu_flags": flags, "python": platform.python_version(),
            "taichi": ".".join(map(str, taichi.__version__)), "platform": platform.platform()}


def run_scene(scene, variants, args, steps, warmup, start):
    print(f"\n== {scene}: {len(variants)} variants, window from step {start}, warm-up {warmup}, "
          f"{args.rounds} rounds of {steps} steps", flush=True)
    t0 = time.perf_counter()
    ws = {}
    # at most two workers build and compile at a time (two cores)
    pending = list(variants)
    starting = []
    while pending or starting:
        while pending and len(starting) < args.parallel_setup:
            v = pending.pop(0)
            starting.append(Worker(scene, v, args, start, warmup))
        w = starting.pop(0)
        w.ready()
        ws[w.name] = w
        print(f"  {w.name}: ready ({w.info['setup_s']:.1f} s build, {w.info['warmup_s']:.1f} s warm-up)", flush=True)
    setup_s = time.perf_counter() - t0
    order = list(variants)
    rounds = []
    for k in range(args.rounds):
        rot = order[k % len(order):] + order[:k % len(order)]
        rr = {"load1_start": os.getloadavg()[0]}
        for v in rot:
            rr[v] = ws[v].ask(f"run {steps}")
        rr["load1_end"] = os.getloadavg()[0]
        rounds.append(rr)
        d = rr["default"]["wall_s"]
        print(f"  round {k + 1}: load {rr['load1_start']:.1f}-{rr['load1_end']:.1f}; "
              + " ".join(f"{v} {rr[v]['wall_s'] / d:.2f}" for v in order), flush=True)
    snaps = {}
    for v in order:
        p = os.path.join(CACHE, f"paths_snap_{scene}_{v}.npz")
        ws[v].ask(f"snap {p}")
        snaps[v] = np.load(p)
    for w in ws.values():
        w.close()
    ref = snaps["default"]
    rows = {}
    for v in order:
        wr = np.array([r[v]["wall_s"] / r["default"]["wall_s"] for r in rounds])
        cr = np.array([r[v]["cpu_s"] / r["default"]["cpu_s"] for r in rounds])
        pos = snaps[v]
        same_ids = len(pos["id"]) == len(ref["id"]) and np.array_equal(pos["id"], ref["id"])
        dx = float(np.abs(pos["position"] - ref["position"]).max()) if same_ids else float("nan")
        dv = float(np.abs(pos["velocity"] - ref["velocity"]).max()) if same_ids else float("nan")
        paths = {p: sum(r[v]["paths"].get(p, 0) for r in rounds) for p in ("serial", "parallel")}
        rows[v] = {"wall_ratio_median": float(np.median(wr)), "wall_ratio_min": float(wr.min()),
                   "wall_ratio_max": float(wr.max()), "cpu_ratio_median": float(np.median(cr)),
                   "wall_s": [r[v]["wall_s"] for r in rounds], "cpu_s": [r[v]["cpu_s"] for r in rounds],
                   "pstep_s_median": float(np.median([r[v]["n_start"] * steps / r[v]["wall_s"] for r in rounds])),
                   "rebuilds": [r[v]["rebuilds"] for r in rounds], "blocks": paths,
                   "max_dx_from_default_m": dx, "max_dv_from_default_m_s": dv,
                   "v_max_default_m_s": float(np.abs(ref["velocity"]).max()), "same_particles": bool(same_ids), "worker": ws[v].info}
    loads = [r["load1_start"] for r in rounds] + [r["load1_end"] for r in rounds]
    return {"scene": scene, "steps_per_round": steps, "warmup": warmup, "window_start": start,
            "rounds": args.rounds, "n": ws["default"].info["n"], "setup_wall_s": setup_s,
            "timing_wall_s": time.perf_counter() - t0 - setup_s, "load1_range": [min(loads), max(loads)],
            "rows": rows, "raw_rounds": rounds}


def _verdict(v, res):
    """From the round ratios alternative / default (wall time): the default's side gains >= 10 % where
    every round of a scene says so; it is a removal candidate where every round of every scene says
    < 10 %; otherwise the rounds straddle 1.10 and the machine's noise does not resolve it."""
    rows = {s: r["rows"][v] for s, r in res.items() if v in r["rows"]}
    if v == "fast_compile" and all("worker" in r for r in rows.values()):
        # a compile-time switch: what it buys is the build (compile) time, not the run time
        return "build + warm-up [s], default / fast_compile: " + ", ".join(
            f"{s} {res[s]['rows']['default']['worker']['setup_s'] + res[s]['rows']['default']['worker']['warmup_s']:.0f}"
            f" / {r['worker']['setup_s'] + r['worker']['warmup_s']:.0f}" for s, r in rows.items())
    lo, hi, side = "wall_ratio_min", "wall_ratio_max", "the default's side"
    if v == "f32":          # the path in question is the alternative: its gain is default / f32
        lo_f = {s: 1.0 / r["wall_ratio_max"] for s, r in rows.items()}
        hi_f = {s: 1.0 / r["wall_ratio_min"] for s, r in rows.items()}
        side = "f32"
    else:
        lo_f = {s: r[lo] for s, r in rows.items()}
        hi_f = {s: r[hi] for s, r in rows.items()}
    gains = [s for s in rows if lo_f[s] >= 1.10]
    if gains:
        return f"{side} gains >= 10 % in every round: " + ", ".join(gains)
    if all(hi_f[s] < 1.10 for s in rows):
        return f"{side} gains < 10 % in every round everywhere: removal candidate"
    return "not resolved (rounds straddle 1.10)"


def write_md(path, out):
    scenes = list(out["scenes"])
    L = ["# What each engine path buys", "",
         f"Generated by `benchmarks/bench_paths.py{' --quick' if out['quick'] else ''}` on {out['date']}; "
         f"{out['machine']['cpu_model']} ({out['machine']['cpu_flags']}), {out['machine']['nproc']} CPUs "
         f"(shared), Python {out['machine']['python']}, Taichi {out['machine']['taichi']} CPU backend; "
         f"default = f64, {out['threads']} threads, `EngineOptions()`, path chooser.", ""]
    for s in scenes:
        sc = out["scenes"][s]
        d = sc["rows"]["default"]
        rate = (f"; default {d['pstep_s_median']:.3g} particle-steps/s (median round), blocks serial/parallel "
                f"{d['blocks']['serial']}/{d['blocks']['parallel']}" if "blocks" in d else "")
        L.append(f"- **{s}**: {sc['n']} particles; window from step {sc['window_start']} (+{sc['warmup']} warm-up), "
                 f"{sc['rounds']} rounds of {sc['steps_per_round']} steps{rate}; 1-min load "
                 f"{sc['load1_range'][0]:.1f}–{sc['load1_range'][1]:.1f}" + (f" ({sc['note']})" if sc.get("note") else "")
                 + ".")
    L += ["", "Each cell: wall time of the alternative / wall time of the default in the same round, median "
          "of the rounds in bold [min–max], then the median ratio of the process CPU times; above 1 the "
          "default's side gains that much. `=` the final positions and velocities "
          "equal the default's bit for bit, else the largest differences [m, m/s]. `s/p`: blocks on the serial / "
          "parallel path.", "",
          "| switch | default side | alternative | " + " | ".join(scenes) + " | verdict |",
          "|---|---|---|" + "---|" * len(scenes) + "---|"]
    for v, (sw, dside, alt, *_x) in VARIANTS.items():
        if v == "default" or not any(v in out["scenes"][s]["rows"] for s in scenes):
            continue
        cells = []
        for s in scenes:
            r = out["scenes"][s]["rows"].get(v)
            if r is None:
                cells.append("–")
                continue
            dx, dv = r["max_dx_from_default_m"], r.get("max_dv_from_default_m_s", float("nan"))
            bits = "=" if dx == 0.0 and dv == 0.0 else (f"Δx {dx:.0e}, Δv {dv:.0e}" if dx == dx else "other particles")
            cpu = f"CPU {r['cpu_ratio_median']:.2f}" if "cpu_ratio_median" in r else "CPU –"
            blk = f"; s/p {r['blocks']['serial']}/{r['blocks']['parallel']}" if "blocks" in r else ""
            cells.append(f"**{r['wall_ratio_median']:.2f}** [{r['wall_ratio_min']:.2f}–{r['wall_ratio_max']:.2f}], "
                         f"{cpu}; {bits}{blk}")
        L.append(f"| {sw} | {dside} | `{alt}` | " + " | ".join(cells) + f" | {_verdict(v, out['scenes'])} |")
    L.append("")
    with open(path, "w") as fh:
        fh.write("\n".join(L))


def report(args):
    """Several runs (e.g. one per scene, each with its own variants) in one table."""
    out = None
    for f in args.files:
        with open(f) as fh:
            d = json.load(fh)
        if out is None:
            out = d
            out["command"] = [d["command"]]
            out["total_wall_s"] = [d.get("total_wall_s")]
        else:
            out["scenes"].update(d["scenes"])
            out["command"].append(d["command"])
            out["total_wall_s"].append(d.get("total_wall_s"))
    out["scenes"] = {s: out["scenes"][s] for s in SCENES if s in out["scenes"]}
    with open(args.out + ".json", "w") as fh:
        json.dump(out, fh, indent=1)
    write_md(args.out + ".md", out)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--variants", default="", help="comma-separated subset of VARIANTS (default: all)")
    ap.add_argument("--rounds", type=int, default=0, help="alternated rounds (default 4; --quick 3)")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 2, help="the default's CPU threads")
    ap.add_argument("--heap-start", type=int, default=-1, help="steps into the heap's stroke of the window")
    ap.add_argument("--seed-start", type=int, default=-1, help="steps into the seed stroke of the window")
    ap.add_argument("--parallel-setup", type=int, default=2, help="workers building at a time")
    ap.add_argument("--out", default="")
    ap.add_argument("--merge", action="store_true", help="keep the other scenes of an existing results file")
    p = sub.add_parser("worker")
    p.add_argument("--scene")
    p.add_argument("--variant")
    p.add_argument("--threads", type=int)
    p.add_argument("--start", type=int)
    p.add_argument("--warmup", type=int)
    p = sub.add_parser("report", help="merge the scenes of several results files into --out (json + md)")
    p.add_argument("files", nargs="+")
    p.add_argument("--out", default=os.path.join(RESULTS, "paths"))
    p = sub.add_parser("state")
    p.add_argument("--scene")
    p.add_argument("--start", type=int)
    p.add_argument("--threads", type=int)
    args = ap.parse_args()
    if args.cmd == "worker":
        return worker(args)
    if args.cmd == "state":
        return make_state(args)
    if args.cmd == "report":
        return report(args)
    _quiet()
    steps_of = QUICK_STEPS if args.quick else SCENE_STEPS
    args.rounds = args.rounds or (3 if args.quick else 4)
    variants = [v for v in (args.variants.split(",") if args.variants else
                            (QUICK_VARIANTS if args.quick else VARIANTS)) if v]
    for v in variants:
        if v not in VARIANTS:
            raise SystemExit(f"bench_paths: --variants: {v!r} is not one of {sorted(VARIANTS)}")
    if "default" not in variants:
        variants.insert(0, "default")
    scenes = [s for s in args.scenes.split(",") if s]
    for s in scenes:
        if s not in SCENES:
            raise SystemExit(f"bench_paths: --scenes: {s!r} is not one of {SCENES}")
    starts = {s: steps_of[s][2] for s in scenes}
    if "heap" in starts and args.heap_start >= 0:
        starts["heap"] = args.heap_start
    if "seed" in starts and args.seed_start >= 0:
        starts["seed"] = args.seed_start
    os.makedirs(CACHE, exist_ok=True)
    t0 = time.perf_counter()
    ensure_states(scenes, starts, args.threads)
    out = {"date": time.strftime("%Y-%m-%d", time.gmtime()), "machine": machine(), "threads": args.threads,
           "quick": bool(args.quick), "command": " ".join(sys.argv), "scenes": {}}
    for s in scenes:
        steps, warm, _ = steps_of[s]
        out["scenes"][s] = run_scene(s, variants, args, steps, warm, starts[s])
    out["total_wall_s"] = time.perf_counter() - t0
    base = args.out or os.path.join(CACHE if args.quick else RESULTS, "paths_quick" if args.quick else "paths")
    if args.merge and os.path.exists(base + ".json"):
        with open(base + ".json") as fh:
            old = json.load(fh)
        for s, v in old["scenes"].items():
            out["scenes"].setdefault(s, v)
        out["scenes"] = {s: out["scenes"][s] for s in SCENES if s in out["scenes"]}
        out["command"] = old.get("command", "") + " ; " + out["command"]
    with open(base + ".json", "w") as fh:
        json.dump(out, fh, indent=1)
    write_md(base + ".md", out)
    with open(base + ".md") as fh:
        print("\n" + fh.read())
    print(f"total {out['total_wall_s']:.0f} s; results in {base}.json/.md", flush=True)


if __name__ == "__main__":
    main()
