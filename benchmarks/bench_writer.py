"""Benchmark: writing 10^5-particle frames with WriterHDF5, with and without gzip-1 + shuffle.

    python benchmarks/bench_writer.py [--n 100000] [--frames 10] [--out benchmarks/results/writer.md]

The frames are synthetic (no engine): a jittered lattice bed of 50 um particles with small random
velocities, forces and spins, as after spreading. Reported: seconds per frame (snapshot to flushed
file), MB/s of raw particle data (uncompressed bytes handed to HDF5) and file MB per frame.
"""
import argparse
import os
import platform
import tempfile
import time

import numpy as np

from taichidem.io import WriterHDF5


class BedSim:
    def __init__(self, n, seed=0):
        rng = np.random.default_rng(seed)
        side = int(np.ceil(n ** (1 / 3)))
        g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
        self.x = (g * 50e-6 + rng.normal(scale=2e-6, size=(n, 3)))
        self.v = rng.normal(scale=1e-3, size=(n, 3))
        self.w = rng.normal(scale=1.0, size=(n, 3))
        self.f = rng.normal(scale=1e-6, size=(n, 3))
        self.r = rng.uniform(20e-6, 30e-6, n)
        self.n, self.capacity, self.step, self.time, self.rng = n, n, 0, 0.0, rng

    def advance(self):
        self.step += 1000
        self.time = self.step * 1e-7
        self.x = self.x + 1e-7 * self.v

    def snapshot(self, contacts=False):
        return {"id": np.arange(self.n), "position": self.x, "velocity": self.v, "angular_velocity": self.w,
                "force": self.f, "radius": self.r, "mass": 4 / 3 * np.pi * self.r ** 3 * 7800,
                "material": np.zeros(self.n, np.int32), "fixed": np.zeros(self.n, bool), "time": self.time,
                "step": self.step}

    def parameters(self):
        return {"benchmark": True}


def bench(n, frames, compression, precision, d):
    sim = BedSim(n)
    path = os.path.join(d, f"b_{compression}_{precision}.h5")
    w = WriterHDF5(path, compression=compression, precision=precision, initial=False, xdmf=False)
    w.attach(sim)
    sim.advance()
    w(sim)                                         # warm-up frame
    t0 = time.perf_counter()
    b0 = w.bytes_written
    for _ in range(frames):
        sim.advance()
        w(sim)
    el = time.perf_counter() - t0
    nbytes = w.bytes_written - b0
    w.close()
    size = os.path.getsize(path) / (frames + 1)
    return el / frames, nbytes / el / 1e6, size / 1e6, nbytes / frames / 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "writer.md"))
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for comp in (True, False):
            for prec in ("f32", "f64"):
                s, mbs, fmb, raw = bench(a.n, a.frames, comp, prec, d)
                rows.append((comp, prec, s, mbs, fmb, raw))
                print(f"compression={comp!s:5} {prec}: {s:.3f} s/frame, {mbs:.0f} MB/s raw, "
                      f"{fmb:.2f} MB/frame on disk (raw {raw:.2f} MB)", flush=True)
    lines = ["# WriterHDF5 benchmark", "",
             f"`python benchmarks/bench_writer.py --n {a.n} --frames {a.frames}` on {platform.processor() or platform.machine()}, "
             f"{os.cpu_count()} cores (shared with other jobs; numbers are indicative), {time.strftime('%Y-%m-%d')}.", "",
             "Synthetic settled bed (jittered lattice, small velocities); fields position, velocity, angular_velocity,",
             "force, radius, id, material per frame; chunks of one frame; flush after every frame (SWMR).", "",
             "| compression | precision | s/frame | MB/s (raw data) | MB/frame on disk | MB/frame raw |",
             "|---|---|---|---|---|---|"]
    for comp, prec, s, mbs, fmb, raw in rows:
        lines.append(f"| {'gzip-1+shuffle' if comp else 'none'} | {prec} | {s:.3f} | {mbs:.0f} | {fmb:.2f} | {raw:.2f} |")
    lines.append("")
    with open(a.out, "w") as fh:
        fh.write("\n".join(lines))
    print("wrote", a.out)


if __name__ == "__main__":
    main()
