"""Time every bed-quality metric on a synthetic 1e5-particle snapshot; writes benchmarks/results/metrics.md.

The snapshot: 1e5 spheres (r uniform in 10-35 um) at random in a 10 mm x 2 mm x 0.5 mm layer
(periodic in y), random velocities, angular velocities and masses, and 3e5 random contacts with
random forces. Run: ``python benchmarks/bench_metrics.py``.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from taichidem import metrics  # noqa: E402


def _snapshot(n=100_000, m=300_000, seed=0):
    rng = np.random.default_rng(seed)
    lx, ly, lz = 10e-3, 2e-3, 0.5e-3
    r = rng.uniform(10e-6, 35e-6, n)
    p = np.column_stack([rng.uniform(0, lx, n), rng.uniform(0, ly, n), rng.uniform(0, lz, n)])
    v = rng.normal(0, 0.05, (n, 3))
    w = rng.normal(0, 100.0, (n, 3))
    mass = 7900 * 4 / 3 * np.pi * r ** 3
    i = rng.integers(0, n, m)
    j = (i + rng.integers(1, n, m)) % n
    pairs = np.column_stack([i, j])
    f = rng.normal(0, 1e-6, (m, 3))
    return dict(p=p, r=r, v=v, w=w, mass=mass, pairs=pairs, f=f, lx=lx, ly=ly, lz=lz, rng=rng)


def _time(fn, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main():
    s = _snapshot()
    p, r, v, w, mass, pairs, f = s["p"], s["r"], s["v"], s["w"], s["mass"], s["pairs"], s["f"]
    lx, ly, lz = s["lx"], s["ly"], s["lz"]
    n = len(p)
    ex80 = 500e-6 * np.arange(21)
    ey80 = 500e-6 * np.arange(5)
    hx = np.linspace(0, lx, 1001)
    hy = np.linspace(0, ly, 21)
    hm = metrics.surface_height_map(p, r, x_edges=hx, y_edges=hy, periodic_y=ly)
    prof = hm.mean(axis=1)
    xc = 0.5 * (hx[1:] + hx[:-1])
    heap = np.maximum(0.4e-3 - np.tan(np.radians(25)) * np.abs(xc - 5e-3), 0.0)
    stresses = metrics.particle_stress(p, r, pairs, f, periodic_y=ly)
    overl = metrics.contact_overlaps(p, r, pairs, periodic_y=ly)
    enduring = s["rng"].random(len(pairs)) < 0.3
    cases = [
        ("packing_fraction_grid, 4 x 20 x 1 cells of 500 um (Al2O3 roller-spreading paper)",
         lambda: metrics.packing_fraction_grid(p, r, x_edges=ex80, y_edges=ey80, z_edges=[0, lz], periodic_y=ly)),
        ("packing_fraction_grid, 100 x 20 x 5 = 10,000 cells",
         lambda: metrics.packing_fraction_grid(p, r, x_edges=np.linspace(0, lx, 101), y_edges=np.linspace(0, ly, 21),
                                               z_edges=np.linspace(0, lz, 6), periodic_y=ly)),
        ("packing_fraction_box, one bin",
         lambda: metrics.packing_fraction_box(p, r, lo=[2e-3, 0, 0], hi=[8e-3, ly, 0.3e-3], periodic_y=ly)),
        ("packing_fraction_profile, 50 slabs",
         lambda: metrics.packing_fraction_profile(p, r, z_edges=np.linspace(0, lz, 51), x_range=(0, lx),
                                                  y_range=(0, ly), periodic_y=ly)),
        ("surface_height_map, 1000 x 20 columns (max cap)",
         lambda: metrics.surface_height_map(p, r, x_edges=hx, y_edges=hy, periodic_y=ly)),
        ("autocorrelation + correlation_length, 1000 points",
         lambda: metrics.correlation_length(*metrics.autocorrelation(prof, dx=hx[1] - hx[0]))),
        ("roughness, 20,000 heights", lambda: metrics.roughness(hm)),
        ("empty_patches, 1000 x 20 columns",
         lambda: metrics.empty_patches(hm, threshold=0.45e-3, x_edges=hx, y_edges=hy, periodic_y=True)),
        ("mass_flow_rate, moving sensor",
         lambda: metrics.mass_flow_rate(p, v, mass, lo=[5e-3, 0, 0], hi=[5.1e-3, ly, 0.2e-3],
                                        sensor_velocity=[0.05, 0, 0])),
        ("heap_mass", lambda: metrics.heap_mass(p, mass, x_front=5e-3, layer_height=0.2e-3)),
        ("heap_repose_angle, 1000-point profile", lambda: metrics.heap_repose_angle(xc, heap, base_height=0.0)),
        ("coordination_numbers, 3e5 contacts", lambda: metrics.coordination_numbers(pairs, n)),
        ("mean_coordination_number with rattlers (min 4)",
         lambda: metrics.mean_coordination_number(pairs, n, rattler_min_contacts=4)),
        ("coordination_by_cell + mean_diameter_by_cell, 20 cells",
         lambda: (metrics.coordination_by_cell(p, pairs, edges=ex80),
                  metrics.mean_diameter_by_cell(p, r, edges=ex80))),
        ("force_distribution, 3e5 contacts", lambda: metrics.force_distribution(f)),
        ("classify_zones", lambda: metrics.classify_zones(v, pairs, f, speed_threshold=0.05, force_threshold=1e-7)),
        ("agglomeration (components of 9e4 enduring contacts)",
         lambda: metrics.agglomeration(pairs, n, enduring=enduring)),
        ("particle_stress, 3e5 contacts", lambda: metrics.particle_stress(p, r, pairs, f, periodic_y=ly)),
        ("bin_stress with kinetic part",
         lambda: metrics.bin_stress(p, r, stresses, lo=[2e-3, 0, 0], hi=[8e-3, ly, lz], masses=mass, velocities=v,
                                    include_kinetic=True, periodic_y=ly)),
        ("translational + rotational kinetic energy",
         lambda: (metrics.translational_kinetic_energy(mass, v), metrics.rotational_kinetic_energy(mass, r, w))),
        ("contact_overlaps + max_relative_overlap",
         lambda: metrics.max_relative_overlap(metrics.contact_overlaps(p, r, pairs, periodic_y=ly), pairs, r)),
    ]
    del overl
    rows = []
    for name, fn in cases:
        t = _time(fn)
        rows.append((name, t))
        print(f"{t * 1e3:10.2f} ms  {name}")
    out = Path(__file__).resolve().parent / "results" / "metrics.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# Metric timings on a 1e5-particle snapshot", "",
             f"Generated by `benchmarks/bench_metrics.py` (best of 3). numpy {np.__version__}, "
             f"Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPU(s) visible.", "",
             "Snapshot: 1e5 spheres, r uniform in 10-35 um, random in 10 x 2 x 0.5 mm (periodic y); "
             "3e5 random contacts with random forces.", "",
             "| metric | time [ms] |", "|---|---:|"]
    lines += [f"| {name} | {t * 1e3:.2f} |" for name, t in rows]
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
