"""What a parallel loop costs to hand over on the CPU backend, against the same loop serialised.

Run:  python benchmarks/bench_loop_handover.py [--out benchmarks/results/loop_handover.json]

Taichi's CPU backend gives every top-level loop of a kernel to its thread pool and waits for it. This
script times one kernel of two light loops (``a[i] += 1``, ``a[i] *= 0.5`` over N float64 values, like
the engine's copies and kicks) with the loops parallel and with ``ti.loop_config(serialize=True)``, for
several N, on 1 and on 2 threads (one subprocess each: the thread count is fixed by ``ti.init``). Both
variants alternate in the same process; min and median of 40 calls are reported. The crossing point
sets ``EngineOptions.serial_light_below`` (light loops serialised below it when several threads run) and shows
why every loop is serialised with one thread (``Engine.serialize_all``). Units: ms per kernel call.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

SIZES = (2_000, 20_000, 50_000, 200_000, 1_000_000)


def child(threads: int):
    import numpy as np
    import taichi as ti
    ti.init(arch=ti.cpu, cpu_max_num_threads=threads, default_fp=ti.f64, log_level=ti.ERROR)
    out = {}
    for n in SIZES:
        a = ti.field(ti.f64, n)

        def make(serial):
            @ti.kernel
            def k():
                ti.loop_config(serialize=serial)
                for i in range(n):
                    a[i] += 1.0
                ti.loop_config(serialize=serial)
                for i in range(n):
                    a[i] *= 0.5
            return k
        ks = {"parallel": make(False), "serial": make(True)}
        for k in ks.values():
            k()
        ts = {name: [] for name in ks}
        for _ in range(40):
            for name, k in ks.items():
                ti.sync()
                t0 = time.perf_counter()
                k()
                ti.sync()
                ts[name].append((time.perf_counter() - t0) * 1e3)
        out[n] = {name: {"min_ms": float(np.min(v)), "median_ms": float(np.median(v))} for name, v in ts.items()}
    print("RESULT " + json.dumps(out), flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", type=int, default=0)
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    if args.child:
        child(args.child)
        return
    res = {"loadavg_before": os.getloadavg()}
    for threads in (1, 2):
        p = subprocess.run([sys.executable, __file__, "--child", str(threads)], capture_output=True, text=True,
                           check=True)
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][-1]
        res[f"threads_{threads}"] = json.loads(line[7:])
    res["loadavg_after"] = os.getloadavg()
    print("threads        N   parallel min/median [ms]   serial min/median [ms]   serial/parallel (median)")
    for threads in (1, 2):
        for n, r in res[f"threads_{threads}"].items():
            p, s = r["parallel"], r["serial"]
            print(f"{threads:7d} {int(n):9d}   {p['min_ms']:8.3f} / {p['median_ms']:8.3f}      "
                  f"{s['min_ms']:8.3f} / {s['median_ms']:8.3f}      {s['median_ms'] / p['median_ms']:.2f}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
