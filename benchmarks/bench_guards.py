"""Cost of the run guards on a dense bed: the same settled lattice of spheres run with the default
guards and with ``guards="off"``, blocks interleaved, plus the time spent inside the guard checks.

    python benchmarks/bench_guards.py [--n 20] [--layers 12] [--steps 1280] [--rounds 4]
"""
import argparse
import math
import time

import numpy as np

import taichidem as td
from taichidem.geometry import WallBox

R = 50e-6


def bed(nx, layers, guards):
    mat = td.Material("steel", density=7800, youngs_modulus=2.1e9, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    L = nx * 2 * R
    sc = td.Scene(bounds=([0, 0, 0], [L, L, (layers + 4) * 2 * R]), periodic=(True, True, False))
    sc.add_wall(WallBox(lo=[-math.inf, -math.inf, 0], hi=[math.inf, math.inf, math.inf]), material=mat, name="floor")
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(nx), np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    sc.add_particles(positions=(g + 0.5) * 2 * R, radii=R, material=mat)     # touching neighbours
    return td.Simulation(sc, td.models.hertz_mindlin(), guards=guards)


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--layers", type=int, default=12)
    p.add_argument("--steps", type=int, default=1280)
    p.add_argument("--rounds", type=int, default=4)
    a = p.parse_args(argv)
    td.init(arch="cpu", precision="f64")
    on, off = bed(a.n, a.layers, None), bed(a.n, a.layers, "off")
    for s in (on, off):
        s.run(steps=256)                                  # compile and settle a little
    g = on._guards
    spent = [0.0]
    check = g.check

    def timed():
        t = time.perf_counter()
        check()
        spent[0] += time.perf_counter() - t
    g.check = timed
    t_on, t_off = [], []
    for _ in range(a.rounds):
        for s, acc in ((on, t_on), (off, t_off)):
            t = time.perf_counter()
            s.run(steps=a.steps)
            acc.append(time.perf_counter() - t)
    print(f"{on.n_particles} spheres, {a.rounds} x {a.steps} steps each; checks {g.n_checks}")
    print(f"  guards on : best {min(t_on) / a.steps * 1e3:.3f} ms/step, total {sum(t_on):.2f} s")
    print(f"  guards off: best {min(t_off) / a.steps * 1e3:.3f} ms/step, total {sum(t_off):.2f} s")
    print(f"  ratio of best blocks {min(t_on) / min(t_off):.4f}; time inside checks {spent[0]:.3f} s = "
          f"{100 * spent[0] / sum(t_on):.2f} % of the guarded run")


if __name__ == "__main__":
    main()
