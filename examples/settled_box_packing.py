"""Packing fraction of a powder settled under gravity in a walled box (periodic in y).

The reference for spreading runs: the same powder, contact model and packing metric as a blade run,
without the blade. If the bulk of the settled box packs like a random loose packing of frictional
spheres (≈ 0.55-0.60), a sparse spread layer is due to the spreading (speed, gap/D, ...), not to the
contact model or the metric.

Run:  python examples/settled_box_packing.py [--friction 0.5] [--rolling 0.05] [--restitution 0.5]

Prints the solid fraction in the bulk (2 D from the walls and the free surface), in the bottom 2.5 D,
and the mean coordination number of the bulk particles. Box 0.6 mm × 0.3 mm × 1.2 mm, 316L-like
powder 60 ± 8 µm (45-80 µm), E = 21 MPa (the demo's powder); about 540 particles.
"""
import argparse
import math
import time

import numpy as np

import taichidem as td
from taichidem import metrics, psd
from taichidem.geometry.walls import WallBox
from taichidem.insertion import fill_box
from taichidem.models import RollingEPSD, hertz_mindlin
from taichidem.scene import Scene
from taichidem.simulation import Simulation


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--friction", type=float, default=0.5, help="sliding friction (dimensionless)")
    ap.add_argument("--rolling", type=float, default=0.05, help="rolling friction (dimensionless, 0: none)")
    ap.add_argument("--restitution", type=float, default=0.5, help="coefficient of restitution")
    a = ap.parse_args()
    mat = td.Material("316L", density=7980.0, youngs_modulus=2.1e7, poisson_ratio=0.3, restitution=a.restitution,
                      friction=a.friction, rolling_friction=a.rolling)
    P = psd.TruncatedNormal(60e-6, 8e-6, 45e-6, 80e-6)
    D = P.mean_diameter()
    L, W, H = 0.6e-3, 0.3e-3, 1.2e-3                      # box [m]
    sc = Scene(bounds=([-1e-4, -W / 2, -1e-4], [L + 1e-4, W / 2, H + 1e-4]), periodic=(False, True, False))
    inf = math.inf
    for name, lo, hi in (("floor", [-1e-3, -inf, -1e-3], [L + 1e-3, inf, 0.0]),
                         ("left", [-1e-3, -inf, -1e-3], [0.0, inf, H]),
                         ("right", [L, -inf, -1e-3], [L + 1e-3, inf, H])):
        sc.add_wall(WallBox(lo=lo, hi=hi, inside=False), material=mat, name=name)
    x, r = fill_box([0, -W / 2, 0], [L, W / 2, H], P, volume_fraction=0.3, rng=1, periodic=(False, True, False))
    sc.add_particles(positions=x, radii=r, material=mat)
    sim = Simulation(sc, hertz_mindlin(rolling=RollingEPSD()) if a.rolling > 0 else hertz_mindlin())
    t0 = time.perf_counter()
    sim.run(until=0.015)                                  # the loose fill falls ~0.6 mm: ≈ 11 ms
    ke_rest = len(r) * 0.5 * math.pi / 6 * D ** 3 * mat.density * 1e-3 ** 2   # every grain at 1 mm/s [J]
    while sim.kinetic_energy() > ke_rest and sim.time < 0.05:
        sim.run(steps=500)
    s = sim.snapshot(contacts=True)
    xs, rs = s["position"], s["radius"]
    top = float(np.percentile(xs[:, 2] + rs, 95))
    bulk = metrics.packing_fraction_box(xs, rs, lo=[2 * D, -W / 2, 2 * D], hi=[L - 2 * D, W / 2, top - 2 * D],
                                        periodic_y=W)
    bottom = metrics.packing_fraction_box(xs, rs, lo=[2 * D, -W / 2, 0.0], hi=[L - 2 * D, W / 2, 2.5 * D],
                                          periodic_y=W)
    z = metrics.coordination_numbers(s["contact_pairs"][s["contact_touching"]], len(rs))
    inner = (xs[:, 0] > 2 * D) & (xs[:, 0] < L - 2 * D) & (xs[:, 2] > 2 * D) & (xs[:, 2] < top - 2 * D)
    print(f"friction {a.friction}, rolling {a.rolling}, restitution {a.restitution}: {len(rs)} particles, "
          f"settled at t = {sim.time:.4f} s, surface at {top * 1e6:.0f} um; solid fraction bulk {bulk:.3f}, "
          f"bottom 2.5 D {bottom:.3f}; coordination (bulk) {z[inner].mean():.2f}; wall time "
          f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
