"""Throughput vs particle count N (1e3 ... 1e6) on a dense settled bed: taichidem (f32/f64, 1 and 2 CPU
threads) and LIGGGHTS (1 and 2 MPI ranks), side by side in one run.

Run:  python benchmarks/bench_scaling.py                 # all sizes, ~25 min on 2 idle cores
      python benchmarks/bench_scaling.py --quick         # N = 1e3 and 5e4 only, few steps (~3 min)
      python benchmarks/bench_scaling.py --sizes 1000 50000 --no-liggghts

The beds come from the cached 50,000-sphere bed of ``bench_throughput.py`` (R = 30 µm, same material,
dt = 5e-8 s, skin 9 µm; built there by ``prepare`` if missing):
  * N > 50,000: the periodic bed tiled nx x ny times in x and y (exactly periodic, so the tiled bed is
    as settled as the original; N = 50,000 nx ny);
  * N = 50,000: the bed itself (periodic in x and y);
  * N < 50,000: a bed of its own, prepared exactly like the 50,000 bed (``bench_throughput.prepare``:
    lattice, compression at 300 g, quenches at 1 g) in a periodic box of the same aspect ratio, k x k
    lattice spacings wide with k = ceil(40 (N/50,000)^(1/3)), one more if the lattice
    holds too few sites (cached in benchmarks/cache/scaling_N/; a few
    minutes once). Cutting the big bed does not work: a cut-out column or slab is no longer in
    equilibrium and its contacts open within a few hundred steps (measured: 2.7 -> 0.1 contacts per
    sphere).
Every configuration runs in its own subprocess (Taichi is initialised once per process), all
configurations of one size run interleaved, and each reports wall time, CPU time and CPU/wall. Timed
steps per configuration: ``budget / N`` (clamped to [100, 20000]) after a warm-up (compilation, first
neighbour build, first contacts). Particle-steps/s = N K / wall time of the K timed steps.

Units: SI. Results: benchmarks/results/scaling.json and the table printed at the end (the write-up is
benchmarks/results/scaling.md).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import bench_throughput as bt  # noqa: E402  (shared constants, bed preparation, LIGGGHTS input)

CACHE = bt.CACHE
RESULTS = os.path.join(HERE, "results", "scaling.json")
SIZES = [1_000, 3_000, 10_000, 50_000, 100_000, 300_000, 1_000_000]
TILES = {100_000: (2, 1), 200_000: (2, 2), 300_000: (3, 2), 500_000: (5, 2), 1_000_000: (5, 4)}


# ---------------------------------------------------------------------------------- beds
def make_bed(n_target):
    """(positions [m], radii [m], lo [m], hi [m], periodic_xy) of a bed with about n_target spheres."""
    x, r = bt.load_bed()
    L = np.array(bt.BOX[:2])
    if n_target == len(r):
        return x, r, np.zeros(3), np.array(bt.BOX), True
    if n_target > len(r):
        if n_target not in TILES:
            raise ValueError(f"bench_scaling: N={n_target} must be one of {sorted(TILES)} above 50,000")
        nx, ny = TILES[n_target]
        xs = np.mod(x, np.array([*L, np.inf]))
        parts = [xs + np.array([i * L[0], j * L[1], 0.0]) for i in range(nx) for j in range(ny)]
        hi = np.array([nx * L[0], ny * L[1], bt.BOX[2]])
        return np.concatenate(parts), np.tile(r, nx * ny), np.zeros(3), hi, True
    # smaller beds: prepared like the 50,000 bed (bench_throughput.prepare, same stages) in a periodic
    # box of k x k lattice spacings, k = 40 (N/50,000)^(1/3) (same aspect ratio), cached per N
    c = os.path.join(CACHE, f"scaling_{n_target}", "bed.npz")
    if not os.path.exists(c):
        subprocess.run([sys.executable, os.path.abspath(__file__), "prepare", "--n", str(n_target)], check=True)
    b = np.load(c)
    side = float(b["side"])
    return b["position"], b["radius"], np.zeros(3), np.array([side, side, side]), True


def _small_box(n_target):
    k = max(6, int(math.ceil(40 * (n_target / 50_000) ** (1 / 3))))
    return k * 2 * bt.RADIUS


def prepare_small(args):
    """bench_throughput's preparation (lattice, 300 g, quenches at 1 g, quenches at kinetic-energy peaks)
    for a smaller periodic box; its module constants are redirected to this N."""
    side = _small_box(args.n)
    bt.N_TARGET = args.n
    bt.CACHE = os.path.join(CACHE, f"scaling_{args.n}")
    bt.BED = os.path.join(bt.CACHE, "bed.npz")
    args.threads = 2
    while True:
        bt.BOX = (side, side, side)
        try:
            bt.prepare(args)
            break
        except ValueError as err:           # the lattice holds too few sites: one spacing wider
            if "FCC sites" not in str(err):
                raise
            side += 2 * bt.RADIUS
    b = dict(np.load(bt.BED))
    np.savez(bt.BED, side=side, **b)


def _steps(n, budget, max_steps=20000):
    return int(min(max_steps, max(100, round(budget / n / 100) * 100)))


# ---------------------------------------------------------------------------------- taichidem child
def td_child(args):
    import taichidem as td
    bt._quiet()
    if args.arch == "cpu":
        td.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    else:
        td.init(arch=args.arch, precision=args.precision)
    x, r, lo, hi, per = make_bed(args.n)
    mat = bt._material(td)
    sc = td.Scene(bounds=(lo, hi), periodic=(per, per, False), gravity=(0, 0, -bt.G))
    sc.add_particles(positions=x, radii=r, material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    t0 = time.perf_counter()
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=bt.DT, skin=bt.SKIN,      # LIGGGHTS's skin
                        half_list=not args.full_list)
    # with several threads the default path choice tries both block kernels in its first six blocks
    # (engine.PathChooser): warm up through them, so that the timed steps show the settled choice
    warm = args.warmup
    if getattr(sim, "_auto_path", False):
        warm = max(warm, 7 * sim.engine.pose_block)
    sim.run(steps=warm)
    import taichi as ti
    ti.sync()
    t_setup = time.perf_counter() - t0
    nb0 = sim.n_rebuilds
    c0, w0 = time.process_time(), time.perf_counter()
    sim.run(steps=args.steps)
    ti.sync()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    n = sim.n_particles
    s = sim.snapshot(contacts=True)
    out = {"code": "taichidem", "arch": args.arch, "half_list": bool(sim.engine.half),
           "precision": args.precision, "threads": args.threads, "n": n,
           "periodic_xy": per, "steps": args.steps, "wall_s": wall, "cpu_s": cpu, "cpu_over_wall": cpu / wall,
           "particle_steps_per_s": n * args.steps / wall, "particle_steps_per_cpu_s": n * args.steps / cpu,
           "us_per_step": 1e6 * wall / args.steps, "setup_and_warmup_s": t_setup, "warmup_steps": warm,
           "rebuilds_timed": sim.n_rebuilds - nb0, "serial_steps": bool(sim.serial_steps),
           "step_paths": dict(getattr(sim, "step_paths", {})),
           "contacts_per_particle": 2.0 * float(np.count_nonzero(s["contact_touching"])) / n,
           "list_entries_per_particle": int(sim.engine.total[None]) / n}
    print("RESULT " + json.dumps(out), flush=True)


def _child(argv, timeout=1800):
    return bt._child(argv, timeout=timeout, script=__file__)


# ---------------------------------------------------------------------------------- LIGGGHTS
def write_data(path, x, r, lo, hi):
    with open(path, "w") as f:
        f.write("LIGGGHTS data file: bed from benchmarks/bench_scaling.py\n\n")
        f.write(f"{len(r)} atoms\n1 atom types\n\n")
        for ax, nm in enumerate("xyz"):
            f.write(f"{float(lo[ax])!r} {float(hi[ax])!r} {nm}lo {nm}hi\n")
        f.write("\nAtoms\n\n")
        for i in range(len(r)):
            f.write("%d 1 %.17g %.17g %.17g %.17g %.17g\n" % (i + 1, 2 * r[i], bt.DENSITY, x[i, 0], x[i, 1], x[i, 2]))


def run_liggghts(n_target, ranks, steps, warmup):
    res = _run_liggghts(n_target, ranks, steps, warmup)
    if ranks == 1:
        # CPU time of the timed loop alone: the same run with two timed steps subtracted (set-up, data
        # file and warm-up cancel); with 2 ranks the MPI ranks busy-wait, so their CPU time says nothing
        base = _run_liggghts(n_target, ranks, 2, warmup)
        cpu = res["cpu_s_whole_process_incl_setup"] - base["cpu_s_whole_process_incl_setup"]
        res.update(cpu_s=cpu, cpu_over_wall=cpu / res["wall_s"],
                   particle_steps_per_cpu_s=res["n"] * (steps - 2) / cpu if cpu > 0 else float("nan"))
    return res


def _run_liggghts(n_target, ranks, steps, warmup):
    x, r, lo, hi, per = make_bed(n_target)
    data = os.path.join(CACHE, f"scaling_{n_target}.data")
    write_data(data, x, r, lo, hi)          # always: the bed behind a size may have been re-made
    dump = os.path.join(CACHE, f"scaling_final_{n_target}_np{ranks}.txt")
    var = {"data": data, "E": bt.YOUNG, "nu": bt.POISSON, "e": bt.RESTITUTION, "mu": bt.FRICTION, "dt": bt.DT,
           "skin": bt.SKIN, "g": bt.G, "warm": warmup, "chunk": steps // 2, "nrest": 1, "dump": dump,
           "bnd": "p" if per else "f"}
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(ranks), "liggghts", "-in", bt.LIGG_IN,
           "-log", os.path.join(CACHE, f"log.scaling_{n_target}_np{ranks}"), "-echo", "none"]
    for k, v in var.items():
        cmd += ["-var", k, repr(v) if isinstance(v, float) else str(v)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    import resource
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run(cmd, capture_output=True, text=True, errors="replace", env=env, cwd=CACHE, timeout=3600)
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    txt = p.stdout + p.stderr
    if p.returncode != 0:
        raise RuntimeError("LIGGGHTS failed:\n" + txt[-3000:])
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", txt)
    # two timed runs of steps/2 (in.throughput's loop needs at least one repetition)
    lt, n = float(loops[1][0]) + float(loops[2][0]), int(loops[1][3])
    assert int(loops[1][2]) + int(loops[2][2]) == steps, loops
    num = r"[-0-9.eE+]+"
    rows = [list(map(float, ln.split())) for ln in txt.splitlines()
            if re.match(r"^\s*\d+\s+\d+" + (r"\s+" + num) * 5 + r"\s*$", ln)]
    end = [rw for rw in rows if int(rw[0]) == warmup + steps][-1]
    cpu_all = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"code": "liggghts", "ranks": ranks, "n": n, "periodic_xy": per, "steps": steps, "wall_s": lt,
            "particle_steps_per_s": n * steps / lt, "us_per_step": 1e6 * lt / steps,
            "cpu_s_whole_process_incl_setup": cpu_all, "contacts_per_particle": end[4] / n}


# ---------------------------------------------------------------------------------- driver
def main_all(args):
    if not os.path.exists(bt.BED):
        print("preparing the bed (bench_throughput.py prepare, ~20 min) ...", flush=True)
        subprocess.run([sys.executable, os.path.join(HERE, "bench_throughput.py"), "prepare"], check=True)
    t_start = time.perf_counter()
    info = {"machine": bt.machine(), "parameters": {"radius_m": bt.RADIUS, "dt_s": bt.DT, "skin_m": bt.SKIN,
                                                    "youngs_modulus_Pa": bt.YOUNG, "budget_particle_steps": args.budget},
            "rows": []}
    for n in args.sizes:
        steps = _steps(n, args.budget, args.max_steps)
        warm = 100 if n >= 100_000 else 200
        if args.arch == "cpu":
            configs = [("td", p, t) for p in args.precisions for t in args.threads]
        else:
            configs = [("td", p, 0) for p in args.precisions]
        if not args.no_liggghts:
            configs += [("lig", 1), ("lig", 2)]
        for c in configs:
            if c[0] == "td":
                res = _child(["td", "--n", str(n), "--precision", c[1], "--threads", str(c[2]),
                              "--steps", str(steps), "--warmup", str(warm), "--arch", args.arch]
                             + (["--full-list"] if args.full_list else []))
                label = (f"taichidem {c[1]} {c[2]} thr" if args.arch == "cpu" else f"taichidem {c[1]} {args.arch}")
            else:
                res = run_liggghts(n, c[1], steps, warm)
                label = f"LIGGGHTS {c[1]} rank{'s' if c[1] > 1 else ''}"
            res.update(label=label, n_target=n, loadavg_1min_after=os.getloadavg()[0])
            extra = f" cpu/wall {res['cpu_over_wall']:.2f}" if "cpu_over_wall" in res else ""
            print(f"N={n:>8d} {label:22s} {res['particle_steps_per_s']:.3e} particle-steps/s "
                  f"({steps} steps, contacts/p {res['contacts_per_particle']:.2f}{extra}, "
                  f"load {res['loadavg_1min_after']:.1f})", flush=True)
            info["rows"].append(res)
        with open(args.out, "w") as f:       # after every size: a long run never loses what it measured
            json.dump(info, f, indent=1, default=float)
    info["total_wall_s"] = time.perf_counter() - t_start
    with open(args.out, "w") as f:
        json.dump(info, f, indent=1, default=float)
    report(info)


def report(info):
    rows = info["rows"]
    sizes = sorted({rw["n_target"] for rw in rows})
    labels = []
    for rw in rows:
        if rw["label"] not in labels:
            labels.append(rw["label"])
    for key, title in (("particle_steps_per_s", "particle-steps/s [1e6] (wall time)"),
                       ("particle_steps_per_cpu_s", "particle-steps per CPU-second [1e6] (1 thread / 1 rank: the work done)")):
        print("\n" + title)
        print("N".rjust(9) + "".join(lb.rjust(24) for lb in labels))
        for n in sizes:
            line = str(n).rjust(9)
            for lb in labels:
                v = [rw for rw in rows if rw["n_target"] == n and rw["label"] == lb and key in rw]
                line += (f"{v[0][key] / 1e6:.2f}" if v else "-").rjust(24)
            print(line)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    ap.add_argument("--sizes", type=int, nargs="+", default=SIZES)
    ap.add_argument("--precisions", nargs="+", default=["f32", "f64"])
    ap.add_argument("--budget", type=float, default=3e7, help="particle-steps per timed run (steps = budget/N)")
    ap.add_argument("--no-liggghts", action="store_true")
    ap.add_argument("--arch", default="cpu", help="cpu (default), cuda, vulkan, metal, gpu")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="CPU thread counts")
    ap.add_argument("--max-steps", type=int, default=20000)
    ap.add_argument("--full-list", action="store_true", help="the two-sided full list instead of the half list")
    ap.add_argument("--quick", action="store_true", help="N = 1e3 and 5e4, budget 3e6")
    ap.add_argument("--out", default=RESULTS)
    p = sub.add_parser("prepare")
    p.add_argument("--n", type=int, required=True)
    p = sub.add_parser("td")
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--precision", default="f32")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--arch", default="cpu")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--full-list", action="store_true")
    args = ap.parse_args()
    if args.cmd == "td":
        td_child(args)
        return
    if args.cmd == "prepare":
        prepare_small(args)
        return
    if args.quick:
        args.sizes, args.budget = [1_000, 50_000], 3e6
        args.out = os.path.join(CACHE, "scaling_quick.json")
    main_all(args)


if __name__ == "__main__":
    main()
