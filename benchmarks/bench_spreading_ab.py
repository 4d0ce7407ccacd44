"""Same-process A/B on the blade spreading scene of ``bench_spreading_liggghts`` (20,000 spheres, a
moving STL blade, a neighbour rebuild every ~12 steps) or on the settled 50k bed of ``bench_throughput``.

The machine is shared and noisy (the CPU time of one step varies up to 2x between minutes), so both
variants live in ONE process and their timed chunks alternate (A, B, A, B, ...). Two kinds of A/B:

* two versions: ``--base DIR`` (a tree with a ``taichidem/`` package, e.g. ``git archive <rev> taichidem
  | tar -x -C DIR``) is A, the ``taichidem`` on ``sys.path`` is B;
* one version, two settings: ``--half`` makes A = the full two-sided list, B = ``half_list=True`` (and
  runs both models, Hertz–Mindlin with and without EPSD rolling, on the spreading scene);
  ``--skins a,b`` makes A = ``skin=a r_min``, B = ``skin=b r_min`` (the trajectories then differ by
  round-off, which grows: compare the first few thousand steps).

    python benchmarks/bench_spreading_ab.py --base /tmp/base --threads 1 --precision f64
    python benchmarks/bench_spreading_ab.py --half --threads 2 --precision f32
    python benchmarks/bench_spreading_ab.py --half --scene bed

Prints ms per step of every chunk (CPU time with 1 thread, wall time with more), the median of the
per-round ratios B/A and the ratio of the sums, and the largest position difference between A and B at
the end (0 when the arithmetic is identical). Uses the cached heap/bed (``prepare`` of the two scripts).
Units: SI.
"""
from __future__ import annotations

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
import bench_spreading_liggghts as bs  # noqa: E402
import bench_throughput as bt  # noqa: E402


def _hm(td):
    M = td.models
    return M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(clip=False),
                          tangential=M.TangentialMindlin())


def _spreading_sim(td, model, **kw):
    size = bs._size("full")
    x, r = bs.load_heap(size)
    geo = bs.geometry("blade", size)
    mat = bs._material(td, surface_energy=0.0)
    sc = td.Scene(bounds=(geo["lo"], geo["hi"]), periodic=(False, True, False), gravity=(0, 0, -bs.G))
    sc.add_particles(positions=x, radii=r, material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="plate")
    mesh = td.geometry.WallMesh.from_stl(os.path.join(bs.CACHE, f"spread_blade_{size['name']}.stl"), units="m",
                                         slots=32, name="blade")
    sc.add_wall(mesh, material=mat, motion=td.geometry.MotionLinear([bs.SPEED, 0.0, 0.0]), name="blade")
    kw.setdefault("skin", bs.SKIN)
    return td.Simulation(sc, model, dt=bs.DT, **kw)


def _bed_sim(td, model, **kw):
    x, r = bt.load_bed()
    kw.setdefault("skin", bt.SKIN)
    return td.Simulation(bt._scene(td, x, r), model, dt=bt.DT, **kw)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", default="", help="tree of version A (two-version A/B)")
    ap.add_argument("--half", action="store_true",
                    help="A = two-sided full list, B = half_list=True (one version)")
    ap.add_argument("--skins", default="", help="a,b: A = skin a r_min, B = skin b r_min (one version)")
    ap.add_argument("--scene", choices=["blade", "bed"], default="blade")
    ap.add_argument("--serial-below", type=int, default=0,
                    help="Simulation(serial_below=...) of both variants (default 0: the per-step path; -1: the default)")
    ap.add_argument("--precision", default="f64")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=60, help="steps per timed chunk")
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--warmup", type=int, default=300)
    args = ap.parse_args()
    if bool(args.base) + bool(args.half) + bool(args.skins) != 1:
        ap.error("give exactly one of --base DIR, --half and --skins")
    import warnings
    warnings.filterwarnings("ignore")
    import taichidem as tdB
    tdB.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    make = _spreading_sim if args.scene == "blade" else _bed_sim
    variants = []                                 # (label, package, model factory, Simulation kwargs)
    if args.base:
        tmp = tempfile.mkdtemp(prefix="td_base_")
        shutil.copytree(os.path.join(args.base, "taichidem"), os.path.join(tmp, "taichidem_base"))
        sys.path.insert(0, tmp)
        tdA = importlib.import_module("taichidem_base")
        # the copy has its own runtime module: give it the same state (threads included)
        tdA.runtime._state.update(initialized=True, arch="cpu", precision=args.precision, cpu_threads=args.threads)
        model = (lambda td: bs._model(td, "plain")) if args.scene == "blade" else (lambda td: td.models.hertz_mindlin())
        variants = [("A", tdA, model, {}), ("B", tdB, model, {})]
        groups = [("A", "B")]
    elif args.skins:
        r_min = float((bs.load_heap(bs._size("full")) if args.scene == "blade" else bt.load_bed())[1].min())
        sa, sb = (float(v) for v in args.skins.split(","))
        model = (lambda td: bs._model(td, "plain")) if args.scene == "blade" else (lambda td: td.models.hertz_mindlin())
        la, lb = f"A skin {sa:g} r_min", f"B skin {sb:g} r_min"
        variants = [(la, tdB, model, {"skin": sa * r_min}), (lb, tdB, model, {"skin": sb * r_min})]
        groups = [(la, lb)]
    else:
        models = [("epsd", lambda td: bs._model(td, "plain")), ("hm", _hm)] if args.scene == "blade" \
            else [("hm", lambda td: td.models.hertz_mindlin())]
        groups = []
        for name, f in models:
            la, lb = f"{name} A two-sided", f"{name} B half list"
            variants += [(la, tdB, f, {"half_list": False}), (lb, tdB, f, {"half_list": True})]
            groups.append((la, lb))
    sims = {}
    for label, td, f, kw in variants:
        sb = {} if args.serial_below < 0 else {"serial_below": args.serial_below}
        sims[label] = make(td, f(td), **sb, **kw)
        sims[label].run(steps=args.warmup)
    res = {k: [] for k in sims}
    for _ in range(args.rounds):
        for k, sim in sims.items():
            c0, t0 = time.process_time(), time.perf_counter()
            sim.run(steps=args.steps)
            dt = (time.process_time() - c0) if args.threads == 1 else (time.perf_counter() - t0)
            res[k].append(1e3 * dt / args.steps)
    print(f"scene {args.scene}, {args.precision}, {args.threads} thread(s), ms per step "
          f"({'CPU' if args.threads == 1 else 'wall'}); load average {os.getloadavg()}")
    for k, v in res.items():
        print(f"  {k:22s} median {np.median(v):6.2f} | " + " ".join(f"{x:.2f}" for x in v)
              + f" | rebuilds {sims[k].n_rebuilds}")
    for a, b in groups:
        ra = np.array(res[b]) / np.array(res[a])
        dx = np.abs(sims[a].snapshot()["position"] - sims[b].snapshot()["position"]).max()
        print(f"  B/A ({b} / {a}): median of round ratios {np.median(ra):.3f}, ratio of sums "
              f"{sum(res[b]) / sum(res[a]):.3f}; max |x_A - x_B| = {dx:.3e} m")


if __name__ == "__main__":
    main()
