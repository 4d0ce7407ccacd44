"""Share of the time step spent on wall contacts, in a spreading-size scene.

Scene: 20,000 settled spheres (R = 30 µm, the first 40 % along x of the 50k bed cached by
``bench_throughput.py prepare``), on a build plate, with a blade (a trimesh-built ``WallMesh`` of 76
triangles, edge radius 20 µm) moving into the bed at 0.1 m/s. Hertz–Mindlin with history, f64, CPU.

Variants, each run as its own Simulation in one process, interleaved over ``--rounds`` rounds:

* ``full``: plate (analytic ``WallBox``) + moving blade mesh: the spreading scene;
* ``no_walls``: the same particles and no walls at all → the wall share is 1 − t(no_walls)/t(full);
* ``plate_box``: analytic plate only → cost of an analytic wall;
* ``plate_mesh_1x`` / ``plate_mesh_9x``: the plate as a flat triangle grid (triangles 60 µm), covering
  the bed's footprint (1×) or 3 × 3 times it (9× as many triangles, the same number near each sphere):
  the mesh search must cost the same;
* ``plate_mesh_fine``: the 1× plate with 15 µm triangles (16× as many triangles, and 16× as many near
  each sphere): this one is allowed to cost more.

Run: ``python benchmarks/bench_walls.py --geometry deep`` and ``--geometry thin`` (a spread layer: the
bottom 0.25 mm of the bed tiled along x to 20,000 spheres, most of them on the plate); about 10 min each
on 2 cores; each writes ``results/walls_<geometry>.json`` (``results/walls.md`` discusses them). Needs ``benchmarks/cache/bed.npz`` (``python benchmarks/bench_throughput.py
prepare`` makes it, about 20 min).
"""
import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
BED = os.path.join(HERE, "cache", "bed.npz")
OUT = os.path.join(HERE, "results")
LX_DEEP = 0.96e-3     # the part of the 2.4 mm bed kept along x [m] (deep geometry)
W = 2.4e-3            # periodic width [m]


def grid_plate(x0, x1, y0, y1, size):
    """A flat plate z = 0 over [x0, x1] × [y0, y1] [m] of right triangles with legs ≈ ``size`` [m]."""
    nx = max(1, int(round((x1 - x0) / size)))
    ny = max(1, int(round((y1 - y0) / size)))
    xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = np.arange(X.size).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


def build(td, variant, x, r, LX):
    import warnings
    from taichidem.geometry import WallBox, WallMesh, MotionLinear
    from taichidem.geometry.builders import blade_mesh
    mat = td.Material("steel", density=7800.0, youngs_modulus=2.1e9, poisson_ratio=0.3, restitution=0.5,
                      friction=0.5)
    sc = td.Scene(bounds=([-0.5e-3, 0.0, -0.3e-3], [LX + 0.5e-3, W, 2.0e-3]), periodic=(False, True, False))
    sc.add_particles(positions=x, radii=r, material=mat)
    inf = math.inf
    if variant in ("full", "plate_box"):
        sc.add_wall(WallBox(lo=[-0.5e-3, -inf, -0.3e-3], hi=[LX + 0.4e-3, inf, 0.0], inside=False), material=mat,
                    name="plate")
    if variant.startswith("plate_mesh"):
        size = 15e-6 if variant == "plate_mesh_fine" else 60e-6
        if variant == "plate_mesh_9x":
            ext = (LX + 0.9e-3, 3 * W)
            v, f = grid_plate(-0.5e-3 - ext[0], LX + 0.4e-3 + ext[0], -W, 2 * W, size)
        else:
            v, f = grid_plate(-0.5e-3, LX + 0.4e-3, -0.1e-3, W + 0.1e-3, size)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")       # an open grid is not watertight: fine for a plate
            sc.add_wall(WallMesh(v, f, name="plate", slots=64 if variant == "plate_mesh_fine" else 24), material=mat, name="plate")
    if variant == "full":
        # blade 0.2 mm thick, edge radius 20 µm, wider than the periodic width (its end caps lie outside)
        bm = blade_mesh(thickness=0.2e-3, height=1.8e-3, width=W + 0.6e-3, edge_radius=20e-6)  # 76 triangles
        v = np.asarray(bm.vertices) + np.array([-0.03e-3, 0.5 * W, 100e-6])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc.add_wall(WallMesh(v, np.asarray(bm.faces), name="blade"), material=mat,
                        motion=MotionLinear(velocity=[0.1, 0.0, 0.0]), name="blade")
    return sc


def n_triangles(sc):
    return {w.name: len(getattr(w.wall, "faces", [])) for w in sc.walls}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1,
                    help="CPU threads (1: the CPU time per step is then the cleanest measure on a shared machine)")
    ap.add_argument("--geometry", choices=("deep", "thin"), default="deep",
                    help="deep: the first 0.96 mm of the 1.46 mm deep bed (a heap); thin: the bottom 0.25 mm "
                         "of the bed tiled along x (a spread layer, where most spheres touch the plate)")
    ap.add_argument("--variants", default="full,no_walls,plate_box,plate_mesh_1x,plate_mesh_9x,plate_mesh_fine")
    args = ap.parse_args()
    import taichidem as td
    td.init(arch="cpu", precision="f64", cpu_threads=args.threads)
    d = np.load(BED)
    x, r = d["position"], d["radius"]
    if args.geometry == "deep":
        LX = LX_DEEP
        keep = x[:, 0] < LX
        x, r = x[keep], r[keep]
    else:
        slab = x[:, 2] < 0.25e-3
        xs, rs = x[slab], r[slab]
        # the cached bed is periodic along x with period W: tiles join without overlaps
        tiles = int(math.ceil(20000 / len(rs))) + 1
        x = np.concatenate([xs + [k * W, 0.0, 0.0] for k in range(tiles)])
        r = np.concatenate([rs] * tiles)
        order = np.argsort(x[:, 0], kind="stable")[:20000]
        x, r = x[order], r[order]
        LX = float(x[:, 0].max() + r.max())
    print(f"{len(r)} particles, bed length {LX * 1e3:.2f} mm, geometry {args.geometry}", flush=True)
    variants = args.variants.split(",")
    res = {v: [] for v in variants}
    cpu_res = {v: [] for v in variants}     # CPU ms per step: robust to time-slicing on a shared machine
    info = {}
    for rnd in range(args.rounds):
        for var in variants:
            sc = build(td, var, x, r, LX)
            sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=5e-8)
            t0 = time.perf_counter()
            sim.run(steps=args.warmup)
            tw = time.perf_counter() - t0
            c0 = time.process_time()
            t0 = time.perf_counter()
            sim.run(steps=args.steps)
            dtw = time.perf_counter() - t0
            cpu = time.process_time() - c0
            ms = 1e3 * dtw / args.steps
            res[var].append(ms)
            cpu_res[var].append(1e3 * cpu / args.steps)
            wr = sim.wall_reactions()
            info[var] = {"triangles": n_triangles(sc), "n": sim.n_particles, "rebuilds": sim.n_rebuilds,
                         "warmup_s": tw, "cpu_over_wall": cpu / dtw,
                         "wall_force_z_N": {k: float(v[0][2]) for k, v in wr.items()}}
            print(f"round {rnd} {var:16s} {ms:8.2f} ms/step  cpu/wall {cpu / dtw:.2f}  rebuilds {sim.n_rebuilds}"
                  f"  tris {info[var]['triangles']}", flush=True)
            del sim
    best = {v: min(t) for v, t in res.items()}
    best_cpu = {v: min(t) for v, t in cpu_res.items()}
    out = {"geometry": args.geometry, "n": int(len(r)), "bed_length_m": LX, "ms_per_step": res, "best_ms_per_step": best,
           "cpu_ms_per_step": cpu_res, "best_cpu_ms_per_step": best_cpu, "info": info, "steps": args.steps,
           "warmup": args.warmup, "threads": args.threads, "load_avg": os.getloadavg(),
           "python": platform.python_version(), "nproc": os.cpu_count()}
    if "full" in best and "no_walls" in best:
        out["wall_share_full"] = 1 - best["no_walls"] / best["full"]
        out["wall_share_full_cpu"] = 1 - best_cpu["no_walls"] / best_cpu["full"]
    os.makedirs(OUT, exist_ok=True)
    with open(os.path.join(OUT, f"walls_{args.geometry}.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    print(json.dumps({k: out[k] for k in ("best_ms_per_step", "best_cpu_ms_per_step", "wall_share_full",
                                          "wall_share_full_cpu") if k in out}, indent=1))


if __name__ == "__main__":
    main()
