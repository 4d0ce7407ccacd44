"""Diagnostics of the spreading benchmark's taichidem runs: where the time of a blade or roller
run goes, how much the second CPU thread gains at a given state, and what a second thread gains on a plain
memory stream of the same size on the same machine. Not a timed test; the figures are in
``benchmarks/results/spreading_liggghts.md``.

Needs the heap and STL caches of ``bench_spreading_liggghts.py`` (``prepare --size full``; see README of
``benchmarks/``).

Run:
  python benchmarks/diag_spreading.py profile --scene blade --threads 2 --chunk 1000
      per chunk of steps: particles left, wall time [s], time in rebuilds [s], blocks per path, and the
      number of particles faster than 3 mm/s (what sleeping could skip)
  python benchmarks/diag_spreading.py paths --scene blade --pre 2000 --blocks 20
      2 threads, one process: after ``--pre`` steps, full blocks alternate between the serial block kernel
      and the parallel one (bit-identical paths); prints the median seconds per step of each (rebuilds
      excluded) and their ratio
  python benchmarks/diag_spreading.py stream --mb 12
      a Taichi kernel streaming ``--mb`` MB (four f64 arrays) on 1 and 2 threads, each in its own process

Units: SI; times in seconds (printed per step in ms where said).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def _sim(args):
    import bench_spreading_liggghts as B
    import taichidem as td
    B._quiet()
    size = B._size("full")
    td.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    kw = {} if args.serial_below is None else {"serial_below": args.serial_below}
    sim, _ = B.build_td(td, args.scene, size, skin=args.skin, **kw)
    return sim, B.geometry(args.scene, size)["steps"]


def profile(args):
    import bench_spreading_liggghts as B
    sim, steps = _sim(args)
    reb = B.time_rebuilds(sim)
    # the warm-up of bench_spreading_liggghts.py: step by step through the first rebuild
    n0 = sim.n_rebuilds
    while sim.step < 2 or (sim.n_rebuilds == n0 and sim.step < 200):
        sim.run(steps=1)
    stop = min(steps, args.steps or steps)
    total = 0.0
    while sim.step < stop:
        k = min(args.chunk, stop - sim.step)
        r0, s0 = reb["n"], reb["s"]
        t = time.perf_counter()
        sim.run(steps=k)
        w = time.perf_counter() - t
        total += w
        v = np.linalg.norm(sim.snapshot()["velocity"], axis=1)
        print(f"step {sim.step:6d}  N {sim.n_particles:6d}  faster than 3 mm/s {int((v > 3e-3).sum()):6d}  "
              f"wall {w:6.2f} s ({1e3 * w / k:6.3f} ms/step)  rebuilds {reb['n'] - r0:3d} in {reb['s'] - s0:5.2f} s  "
              f"blocks {sim.step_paths}", flush=True)
    print(f"total {total:.2f} s")


def paths(args):
    from taichidem.engine import BlockPath, PathChooser
    args.threads = 2
    args.serial_below = 0                       # no chooser during --pre: the parallel path throughout
    sim, _ = _sim(args)
    sim.run(steps=args.pre)
    log = []
    orig = PathChooser.record

    def rec(self, path, sps, counted=True):
        log.append((path, sps))
        return orig(self, path, sps, counted)
    PathChooser.record = rec
    sim._auto_path = True                       # the block timing of auto mode, with a forced alternation
    k = [0]

    def pick(kk=None):
        k[0] += 1
        return BlockPath.SERIAL if k[0] % 2 == 0 else BlockPath.PARALLEL
    sim._pick_path = pick
    sim.run(steps=sim.engine.pose_block * args.blocks)
    ser = [t for p, t in log[2:] if p is BlockPath.SERIAL]
    par = [t for p, t in log[2:] if p is BlockPath.PARALLEL]
    print(f"{args.scene} after {args.pre} steps, N {sim.n_particles}, {len(log)} blocks of {sim.engine.pose_block}: "
          f"serial {1e3 * np.median(ser):.3f} ms/step, parallel {1e3 * np.median(par):.3f} ms/step (medians), "
          f"serial/parallel {np.median(ser) / np.median(par):.2f}")


STREAM = r'''
import sys, time
import taichi as ti
th, mb = int(sys.argv[1]), float(sys.argv[2])
ti.init(arch=ti.cpu, cpu_max_num_threads=th, default_fp=ti.f64, log_level=ti.ERROR)
n = int(mb * 1e6 / 8 / 4)
a, b, c, d = (ti.field(ti.f64, n) for _ in range(4))
@ti.kernel
def init():
    for i in range(n):
        a[i] = i * 1e-6; b[i] = 1.0; c[i] = 2.0; d[i] = 0.0
@ti.kernel
def stream():
    for i in range(n):
        d[i] = a[i] * b[i] + c[i] + d[i] * 0.5
init(); stream(); ti.sync()
ts = []
for _ in range(20):
    t = time.perf_counter()
    for _ in range(20):
        stream()
    ti.sync(); ts.append((time.perf_counter() - t) / 20)
print(f"{th} thread(s), {mb:g} MB: {1e3 * min(ts):.3f} ms a pass, {32 * n / min(ts) / 1e9:.1f} GB/s (best of 20)")
'''


def stream(args):
    import tempfile
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:   # Taichi reads kernel sources
        f.write(STREAM)
    try:
        for th in (1, 2):
            out = subprocess.run([sys.executable, f.name, str(th), str(args.mb)], capture_output=True, text=True)
            print([ln for ln in out.stdout.splitlines() if "GB/s" in ln][-1] if "GB/s" in out.stdout
                  else out.stderr[-2000:])
    finally:
        os.unlink(f.name)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cmd", choices=("profile", "paths", "stream"))
    ap.add_argument("--scene", default="blade", choices=("blade", "roller"))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--precision", default="f64", choices=("f64", "f32"))
    ap.add_argument("--skin", type=float, default=27e-6, help="[m] (default r_min = 27 µm)")
    ap.add_argument("--serial-below", type=int, default=None, help="Simulation(serial_below=...); default: auto")
    ap.add_argument("--chunk", type=int, default=1000, help="profile: steps per printed line")
    ap.add_argument("--steps", type=int, default=0, help="profile: stop after this many steps (0: the whole run)")
    ap.add_argument("--pre", type=int, default=2000, help="paths: steps before the alternation")
    ap.add_argument("--blocks", type=int, default=20, help="paths: full blocks alternated")
    ap.add_argument("--mb", type=float, default=12.0, help="stream: working set [MB]")
    args = ap.parse_args()
    {"profile": profile, "paths": paths, "stream": stream}[args.cmd](args)


if __name__ == "__main__":
    main()
