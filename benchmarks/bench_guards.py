"""Cost of the run guards: the same scene run with the default guards and with ``guards="off"``, in one
process, their timed blocks alternating (on, off, on, off, ...), plus the time spent inside the guard
checks (one kernel launch per check: NaN/Inf, speeds, particle and wall overlaps, energies).

Scenes (``--scene bed``, ``spread`` or ``both``, the default):

* ``bed``: a settled lattice of touching steel spheres (R = 50 um) on a floor (an analytic ``WallBox``),
  periodic in x and y;
* ``spread``: a blade (a closed trimesh box, a mesh wall) moving at 0.2 m/s through a lattice heap on a
  floor plane, periodic in y: moving-mesh candidate lists, wall contacts and frequent rebuilds.

    python benchmarks/bench_guards.py [--scene both] [--n 20] [--layers 12] [--steps 1280] [--rounds 3]

Prints per scene: best ms/step and total seconds for each variant, the ratio of the best blocks and of
the totals, and the time inside the checks as a share of the guarded run. Units: SI.
"""
import argparse
import math
import time

import numpy as np

import taichidem as td
from taichidem.geometry import MotionLinear, WallBox, WallMesh, WallPlane

R = 50e-6


def bed(nx, layers, guards):
    mat = td.Material("steel", density=7800, youngs_modulus=2.1e9, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    L = nx * 2 * R
    sc = td.Scene(bounds=([0, 0, 0], [L, L, (layers + 4) * 2 * R]), periodic=(True, True, False))
    sc.add_wall(WallBox(lo=[-math.inf, -math.inf, 0], hi=[math.inf, math.inf, math.inf]), material=mat, name="floor")
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(nx), np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    sc.add_particles(positions=(g + 0.5) * 2 * R, radii=R, material=mat)     # touching neighbours
    return td.Simulation(sc, td.models.hertz_mindlin(), guards=guards)


def spread(nx, layers, guards):
    """A blade (a mesh box 4 R thick, its edge 4 R above the floor) pushing through a lattice heap of
    ``nx`` x 8 x ``layers`` touching spheres at 0.2 m/s."""
    import trimesh
    mat = td.Material("steel", density=7800, youngs_modulus=2.1e9, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    W = 8 * 2 * R
    L = (nx + 40) * 2 * R
    H = (layers + 10) * 2 * R
    sc = td.Scene(bounds=([-12 * R, 0, 0], [L, W, H]), periodic=(False, True, False))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    blade = trimesh.creation.box(extents=[4 * R, W + 4 * R, H])     # its sides beyond the periodic width
    blade.apply_translation([-4 * R, 0.5 * W, 4 * R + 0.5 * H])
    sc.add_wall(WallMesh.from_trimesh(blade, name="blade"), material=mat, motion=MotionLinear([0.2, 0, 0]),
                name="blade")
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(8), np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    sc.add_particles(positions=(g + 0.5) * 2 * R, radii=R, material=mat)
    return td.Simulation(sc, td.models.hertz_mindlin(), guards=guards, impact_velocity=0.2)


def measure(make, a):
    on, off = make("default"), make("off")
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
    n0 = g.n_checks
    for _ in range(a.rounds):
        for s, acc in ((on, t_on), (off, t_off)):
            t = time.perf_counter()
            s.run(steps=a.steps)
            acc.append(time.perf_counter() - t)
    print(f"{on.n_particles} spheres, {a.rounds} x {a.steps} steps each; checks {g.n_checks - n0}")
    print(f"  guards on : best {min(t_on) / a.steps * 1e3:.3f} ms/step, total {sum(t_on):.2f} s")
    print(f"  guards off: best {min(t_off) / a.steps * 1e3:.3f} ms/step, total {sum(t_off):.2f} s")
    print(f"  ratio of best blocks {min(t_on) / min(t_off):.4f}, of totals {sum(t_on) / sum(t_off):.4f}; time "
          f"inside checks {spent[0]:.3f} s = {100 * spent[0] / sum(t_on):.2f} % of the guarded run "
          f"({1e3 * spent[0] / max(1, g.n_checks - n0):.2f} ms per check); largest wall overlap seen "
          f"{float(g.wo[:on.n_particles].max()):.2e} R")


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=20)
    p.add_argument("--layers", type=int, default=12)
    p.add_argument("--steps", type=int, default=1280)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--scene", choices=["bed", "spread", "both"], default="both")
    a = p.parse_args(argv)
    td.init(arch="cpu", precision="f64")
    if a.scene in ("bed", "both"):
        print("settled bed:")
        measure(lambda guards: bed(a.n, a.layers, None if guards == "default" else guards), a)
    if a.scene in ("spread", "both"):
        print("spreading (moving mesh blade):")
        measure(lambda guards: spread(2 * a.n, max(4, a.layers // 2), None if guards == "default" else guards), a)

if __name__ == "__main__":
    main()
