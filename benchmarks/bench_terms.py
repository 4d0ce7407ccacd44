"""Cost of cohesion / rolling / liquid-bridge terms relative to plain Hertz–Mindlin on a settled bed.

A bed of ~27,500 spheres (r = 25 µm, steel density, E reduced to 1e6 Pa as the seeds do, periodic in x
and y, floor wall) in static contact (a simple-cubic stack, coordination ~6, see ``settled_bed``). Each model is then built on the settled positions, warmed up (compilation excluded)
and timed over a fixed number of steps. Reported: particle-steps per second, the cost relative to
Hertz–Mindlin, and the neighbour-list size (cohesive terms with a reach widen the cut-off).
Run: ``python benchmarks/bench_terms.py [--steps N]``; writes benchmarks/results/terms.md.
"""

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import taichidem as td  # noqa: E402

R = 25e-6
NX = NY = 40          # 1600 per layer
NZ = 13               # 20,800 spheres
SP = 2.3 * R
LX, LY = NX * SP, NY * SP


def material():
    return td.Material("steel", density=7900.0, youngs_modulus=1e6, poisson_ratio=0.3, restitution=0.5,
                       friction=0.5, rolling_friction=0.1, surface_energy=1e-4, surface_tension=0.072,
                       contact_angle=0.1, liquid_volume=1e-3 * R ** 3)


def scene(pos, g=9.81):
    m = material()
    sc = td.Scene(bounds=((0, 0, -2 * R), (LX, LY, NZ * SP * 1.3 + 4 * R)), periodic=(True, True, False),
                  gravity=(0, 0, -g))
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=m, name="floor")
    sc.add_particles(positions=pos, radii=R, material=m)
    return sc


def settled_bed():
    """A bed in static contact: a simple-cubic stack (spacing 2R(1 - 1e-3), the bottom layer pressed
    1e-3 R into the floor) with 6 contacts per interior sphere. A dynamically settled random bed
    (coordination ~5-6) costs minutes to prepare on 2 cores; the stack has the same contact density,
    which is what the term cost depends on."""
    sp = 2 * R * (1 - 1e-3)
    gx = np.arange(NX) * SP + SP / 2                      # lateral spacing SP = 2.3 R would leave gaps:
    gx = np.arange(int(LX / sp)) * (LX / int(LX / sp)) + R  # fill the periodic box with touching columns
    z = R * (1 - 1e-3) + np.arange(NZ) * sp
    P = np.array(np.meshgrid(gx, gx, z, indexing="ij")).reshape(3, -1).T
    return P
def models():
    M = td.models
    # fresh term instances per model: ContactModel writes each term's history offset (hoff) into the
    # term, so a term shared between two models would get the offset of the last one
    def base():
        return dict(normal=M.NormalHertz(), damping=M.DampingRestitution(), tangential=M.TangentialMindlin())
    return {
        "Hertz–Mindlin": M.ContactModel(**base()),
        "Hertz–Mindlin + rolling (cdt)": M.ContactModel(**base(), rolling=M.RollingConstantTorque()),
        "JKR + Mindlin + rolling (cdt)": M.ContactModel(normal=M.NormalJKR(), damping=M.DampingRestitution(),
                                                         tangential=M.TangentialMindlin(),
                                                         rolling=M.RollingConstantTorque()),
        "JKR (hysteretic) + Mindlin + rolling (EPSD)": M.ContactModel(
            normal=M.NormalJKR(hysteretic=True), damping=M.DampingRestitution(), tangential=M.TangentialMindlin(),
            rolling=M.RollingEPSD()),
        "Hertz–Mindlin + liquid bridge": M.ContactModel(**base(), cohesion=M.CohesionLiquidBridge()),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--arch", default=os.environ.get("TAICHIDEM_ARCH", "cpu"))
    args = ap.parse_args()
    td.init(arch=args.arch, precision="f64")
    dt = 1e-6
    t0 = time.perf_counter()
    P = settled_bed()
    t_settle = time.perf_counter() - t0
    n = len(P)
    rows = []
    for name, model in models().items():
        sim = td.Simulation(scene(P), model, dt=dt)
        sim.run(steps=20)                               # compile + warm up
        t = time.perf_counter()
        sim.run(steps=args.steps)
        el = time.perf_counter() - t
        s = sim.snapshot(contacts=True)
        if not rows:
            coord = 2 * len(s["contact_pairs"]) / n
        rows.append((name, n * args.steps / el, int(sim.engine.total[None]), len(s["contact_pairs"]),
                     int(s["contact_bond"].sum()), sim.reach))
        print(rows[-1], flush=True)
    base = rows[0][1]
    out = Path(__file__).resolve().parent / "results" / "terms.md"
    lines = ["# Contact-term cost on a settled bed", "",
             "**What is measured.** The cost of cohesion, rolling and liquid-bridge terms relative to plain",
             "Hertz–Mindlin: each model is built on the same settled positions, warmed up (compilation excluded) and",
             "timed over a fixed number of steps; particle-steps per second and neighbour-list size per model.", "",
             f"- Command: `TAICHIDEM_THREADS={td.runtime.cpu_threads()} python benchmarks/bench_terms.py "
             f"--steps {args.steps}` (writes this file; one thread runs the serial block path, the same for "
             "every model, where two let the engine pick a path by timing, which the machine's noise sways).",
             f"- Date: {time.strftime('%Y-%m-%d')}.",
             f"- Machine: {platform.machine()}, {os.cpu_count()} CPUs visible, Python {platform.python_version()}, "
             f"Taichi {args.arch} backend, float64.", "",
             f"{n} spheres, r = {R * 1e6:.0f} µm, E = 1e6 Pa, periodic x/y, floor; {args.steps} timed steps of "
             f"dt = {dt:g} s after a 20-step warm-up (compilation excluded). float64, arch={args.arch}, "
             f"{os.cpu_count()} CPU cores visible, {platform.processor() or platform.machine()}, "
             f"python {platform.python_version()}. Bed: simple-cubic stack in static contact "
             f"(see settled_bed), mean sphere–sphere coordination number {coord:.2f}.", "",
             "| model | particle-steps/s | cost vs Hertz–Mindlin | neighbour entries | contacts + bonds | bonds | reach [m] |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for name, ps, nb, nc, nbond, reach in rows:
        lines.append(f"| {name} | {ps:,.0f} | {base / ps:.2f}× | {nb:,} | {nc:,} | {nbond:,} | {reach:.3g} |")
    lines += ["", "Cost = time per step relative to plain Hertz–Mindlin (1.00×). The JKR and liquid-bridge "
              "rows include the wider neighbour cut-off their reach requires. Timings on a shared 2-core "
              "machine are noisy (±10 %)."]
    out.write_text("\n".join(lines) + "\n")
    print(out.read_text())


if __name__ == "__main__":
    main()
