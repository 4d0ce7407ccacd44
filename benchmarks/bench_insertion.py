"""Benchmark of taichidem.insertion.fill_box (pure numpy, one core).

Run:  python benchmarks/bench_insertion.py [--quick]

For 1e4 and 1e5 particles it times fill_box at volume fraction 0.30 in a cube periodic in x and
y (walls in z) for a monodisperse 50 µm powder, seed 001's capped normal and seed 003's
truncated normal, checks for overlaps with a k-d tree (scipy, if available), and finally
measures the largest fraction RSA reaches (the jamming error's ``reached_fraction``) for 1e4
particles. Prints one line per case: particles, seconds, fraction reached.
"""
import argparse
import math
import time

import numpy as np

from taichidem.insertion import InsertionJammedError, fill_box, rsa_fraction_bound
from taichidem.psd import Monodisperse, TruncatedNormal

UM = 1e-6
CASES = {
    "mono 50 um": Monodisperse(50 * UM),
    "seed001 N(90,18) capped 60-120 um": TruncatedNormal(90 * UM, 18 * UM, 60 * UM, 120 * UM),
    "seed003 N(30,10) 7-70 um": TruncatedNormal(30 * UM, 10 * UM, 7 * UM, 70 * UM),
}
PERIODIC = (True, True, False)


def overlap_free(pos, r, L):
    try:
        from scipy.spatial import cKDTree
    except ImportError:
        return None
    p = pos.copy()
    p[:, :2] = np.mod(p[:, :2], L[:2])
    p[:, :2] = np.minimum(p[:, :2], np.nextafter(L[:2], 0))
    tree = cKDTree(p, boxsize=[L[0], L[1], 1e3])
    pairs = tree.query_pairs(2 * r.max(), output_type="ndarray")
    if len(pairs) == 0:
        return True
    dv = p[pairs[:, 0]] - p[pairs[:, 1]]
    dv[:, :2] -= L[:2] * np.round(dv[:, :2] / L[:2])
    return bool(np.all(np.linalg.norm(dv, axis=1) >= r[pairs[:, 0]] + r[pairs[:, 1]]))


def run(n, psd, phi, seed=1):
    side = (n * psd.mean_volume() / phi) ** (1 / 3)
    L = np.array([side] * 3)
    t0 = time.perf_counter()
    pos, r = fill_box((0, 0, 0), L, psd, volume_fraction=phi, rng=seed, periodic=PERIODIC)
    dt = time.perf_counter() - t0
    reached = float(np.sum(4 / 3 * math.pi * r ** 3) / np.prod(L))
    return r.size, dt, reached, overlap_free(pos, r, L)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="only 1e4 particles")
    args = ap.parse_args()
    sizes = [10_000] if args.quick else [10_000, 100_000]
    print(f"{'case':36s} {'N':>7s} {'time [s]':>9s} {'phi':>7s} overlap-free")
    for name, psd in CASES.items():
        for n in sizes:
            cnt, dt, phi, ok = run(n, psd, 0.30)
            print(f"{name:36s} {cnt:7d} {dt:9.2f} {phi:7.4f} {ok}")
    print("\nlargest fraction reached by RSA (request 0.6 or just below rsa_fraction_bound, default "
          "max_attempts), 1e4 particles:")
    for name, psd in CASES.items():
        req = min(0.6, 0.999 * rsa_fraction_bound(*psd.support()))   # above the bound fill_box refuses at once
        side = (10_000 * psd.mean_volume() / req) ** (1 / 3)
        t0 = time.perf_counter()
        try:
            fill_box((0, 0, 0), (side,) * 3, psd, volume_fraction=req, rng=1, periodic=PERIODIC)
            print(f"{name:36s} reached {req:.3f} (unexpected)")
        except InsertionJammedError as e:
            print(f"{name:36s} jammed at {e.reached_fraction:.4f} after "
                  f"{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
