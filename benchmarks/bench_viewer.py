"""Slowdown of a run with the live viewer attached, against the same run without it.

Two identical simulations of the smoke demo scene (``spreading.demo_study(smoke=True)``) advance in
interleaved chunks (A, B, A, B, ...) so that load from other processes on the shared CPU hits both
alike; B carries a :class:`~taichidem.app.viewer.ViewerOperation`. Writes
``benchmarks/results/viewer.md``.

    python benchmarks/bench_viewer.py [--steps 3000] [--chunk 250] [--every 100] [--max-fps 10]
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

import taichidem as td


def build():
    from taichidem.models import hertz_mindlin
    from taichidem.spreading import demo_study
    st = demo_study(smoke=True)
    return st.build(hertz_mindlin())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=12000)
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--max-fps", type=float, default=10.0, help="0: no limit (copy on every trigger)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "viewer.md"))
    a = ap.parse_args()
    td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"))
    from taichidem.app.viewer import ViewerOperation
    base, live = build(), build()
    fps = None if a.max_fps <= 0 else a.max_fps
    views = {}
    configs = [("viewer, max_fps=%s" % (fps if fps else "none"), fps)]
    if fps is not None:
        configs.append(("viewer, max_fps=none", None))
    sims = {"baseline": base}
    for name, f in configs:
        s = live if not views else build()
        views[name] = s.add_operation(ViewerOperation(port=0, every=td.Every(steps=a.every), max_fps=f, verbose=False))
        sims[name] = s
    for s in sims.values():         # warm-up: first kernel launches, first frame copies
        s.run(steps=a.every)
    wall = {k: [] for k in sims}
    for _ in range(a.steps // a.chunk):
        for k, s in sims.items():
            t0 = time.perf_counter()
            s.run(steps=a.chunk)
            wall[k].append(time.perf_counter() - t0)
    n = base.n_particles
    rows = []
    tb = float(np.sum(wall["baseline"]))
    for k, w in wall.items():
        t = float(np.sum(w))
        v = views.get(k)
        extra = ("", "", "", "") if v is None else (
            v.frames_pushed, v.frames_dropped, v.frames_drawn, f"{1e3 * v.copy_time / max(v.frames_pushed, 1):.2f}")
        rows.append((k, t, 1e6 * t / (len(w) * a.chunk), t / tb) + extra)
    for v in views.values():
        v.close()
    lines = [
        "# Live viewer overhead",
        "",
        f"`python benchmarks/bench_viewer.py --steps {a.steps} --chunk {a.chunk} --every {a.every} "
        f"--max-fps {a.max_fps:g}`  ",
        f"Scene: `spreading.demo_study(smoke=True)` ({n} particles, dt = {base.dt:.3e} s), "
        f"{a.steps} steps per run after a {a.every}-step warm-up, runs interleaved in chunks of {a.chunk} steps; "
        f"viewer trigger `Every(steps={a.every})`, no browser connected. "
        f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores shared with other jobs "
        f"(load average {os.getloadavg()[0]:.1f}); taichi CPU backend, {td.runtime.precision()}.",
        "",
        "| run | wall [s] | µs/step | vs baseline | frames pushed | dropped | drawn | copy ms/frame |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r[0]} | {r[1]:.2f} | {r[2]:.0f} | {r[3]:.3f}× | {r[4]} | {r[5]} | {r[6]} | {r[7]} |")
    lines += [
        "",
        "pushed + dropped = number of triggers (the run never waits for the server: a frame is dropped when "
        "the 1-slot queue is still full or when it comes sooner than 1/max_fps). The copy (four particle "
        "fields and the wall poses) happens in the run's thread; drawing (colour map, message encoding) in "
        "the server thread, which competes for the GIL and the shared cores.",
        "",
    ]
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
