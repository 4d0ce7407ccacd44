"""Side-by-side (A/B) throughput of two versions of taichidem in ONE process, on the cached dense bed.

The machine is shared and noisy, so both versions run in the same process on the same Taichi runtime
and their timed chunks alternate (A, B, A, B, ...). Version B is the ``taichidem`` on ``sys.path``;
version A is a copy of another tree's package renamed ``taichidem_base`` (made by this script from
``--base``, e.g. ``git archive HEAD | tar -x -C /tmp/base``).

    PYTHONPATH=. python benchmarks/bench_ab.py --base /tmp/base --precision f64 --steps 100 --rounds 5

Prints the per-chunk wall and CPU times (the CPU time of the process is far less noisy than the wall
time when other jobs share the cores; with 1 thread it is the work done), the ratio B/A of the summed and of the best chunks, and the largest force
difference between A and B after the warm-up (same initial state: the same physics must agree to
round-off). ``--n`` keeps only the n lowest particles of the bed (a smaller settled bed).
"""
import argparse
import importlib
import os
import shutil
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import bench_throughput as bt  # noqa: E402


def load_base(base_dir, name="base"):
    tmp = tempfile.mkdtemp(prefix="td_base_")
    shutil.copytree(os.path.join(base_dir, "taichidem"), os.path.join(tmp, "taichidem_" + name))
    sys.path.insert(0, tmp)
    return importlib.import_module("taichidem_" + name)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", required=True)
    ap.add_argument("--precision", default="f64")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=100, help="steps per timed chunk")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--n", type=int, default=0)
    ap.add_argument("--only-new", action="store_true")
    ap.add_argument("--also", nargs="*", default=[], metavar="NAME=DIR",
                    help="more versions (package trees) timed in the same interleaved rounds, after B")
    args = ap.parse_args()
    import warnings
    warnings.filterwarnings("ignore")
    import taichidem as tdB
    tdA = None if args.only_new else load_base(args.base)
    extra = [(nm, load_base(d, nm)) for nm, d in (a.split("=", 1) for a in args.also)]
    tdB.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    for td in [tdA] + [t for _, t in extra]:
        if td is not None:
            td.runtime._state.update(initialized=True, arch="cpu", precision=args.precision)
    x, r = bt.load_bed()
    if args.n:
        keep = np.argsort(x[:, 2])[: args.n]
        x, r = x[keep], r[keep]
    sims = {}
    t0 = time.perf_counter()
    for name, td in [("A", tdA), ("B", tdB)] + extra:
        if td is None:
            continue
        sims[name] = td.Simulation(bt._scene(td, x, r), td.models.hertz_mindlin(), dt=bt.DT, skin=bt.SKIN)
        sims[name].run(steps=args.warmup)
    print(f"setup {time.perf_counter() - t0:.1f} s; n = {len(r)}; {bt.machine()}", flush=True)
    if "A" in sims:
        sa, sb = sims["A"].snapshot(), sims["B"].snapshot()
        fs = np.abs(sa["force"]).max()
        print(f"after warm-up: max |F_A - F_B| / max|F| = {np.abs(sa['force'] - sb['force']).max() / fs:.3e}; "
              f"max |x_A - x_B| = {np.abs(sa['position'] - sb['position']).max():.3e} m", flush=True)
    times = {k: [] for k in sims}
    cpus = {k: [] for k in sims}
    for _ in range(args.rounds):
        for k, s in sims.items():
            c0 = time.process_time()
            t0 = time.perf_counter()
            s.run(steps=args.steps)
            times[k].append(time.perf_counter() - t0)
            cpus[k].append(time.process_time() - c0)
    n = len(r)
    for k, ts in times.items():
        print(f"{k}: chunks [ms/step] " + " ".join(f"{1e3 * t / args.steps:.2f}" for t in ts)
              + f"  total {n * args.steps * len(ts) / sum(ts) / 1e6:.3f}e6 p-steps/s"
              + f"  best {n * args.steps / min(ts) / 1e6:.3f}e6"
              + f"  | CPU ms/step: " + " ".join(f"{1e3 * t / args.steps:.2f}" for t in cpus[k]), flush=True)
    if "A" in times:
        for k in times:
            if k == "A":
                continue
            rt = sum(times[k]) / sum(times["A"])
            rb = min(times[k]) / min(times["A"])
            rm = float(np.median(np.array(times[k]) / np.array(times["A"])))
            ct = sum(cpus[k]) / sum(cpus["A"])
            cb = min(cpus[k]) / min(cpus["A"])
            cm = float(np.median(np.array(cpus[k]) / np.array(cpus["A"])))
            print(f"RATIO {k}/A wall time: total {rt:.3f}  best {rb:.3f}  median-of-pairs {rm:.3f}  "
                  f"(speed-up {1 / rt:.2f}x) | CPU time: total {ct:.3f}  best {cb:.3f}  median-of-pairs {cm:.3f}",
                  flush=True)
        sa = sims["A"].snapshot()
        fs = np.abs(sa["force"]).max()
        for k in sims:
            if k != "A":
                d = np.abs(sa["force"] - sims[k].snapshot()["force"]).max() / fs
                print(f"after timed steps: max |F_A - F_{k}| / max|F| = {d:.3e}", flush=True)


if __name__ == "__main__":
    main()
