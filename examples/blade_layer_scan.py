"""One blade pass of the demo's powder with one setting changed: how speed, gap/D, the feed step,
rolling resistance, restitution and the plate's friction change the layer a blade leaves.

Run:  python examples/blade_layer_scan.py [key=value ...]

Keys (SI units) and defaults: speed 0.05 m/s, gap 150e-6 m, L 2e-3 m (plate length), W 0.3e-3 m
(periodic width), hl 1.2e-3 m and hh 0.9e-3 m (heap length and height), step 60e-6 m (feed plate above
the build plate), mu 0.5, mur 0.05 (rolling friction, 0: none), e 0.5 (restitution), E 2.1e7 Pa,
hf 0.3 (heap fill fraction), settle 0.014 s, plate_mu (the walls' friction, default: the powder's),
seed 0. Powder: 316L-like, truncated normal 60 ± 8 µm (45-80 µm).

Prints one JSON line: the settings, φ̄ and S over the nominal layer (plate to blade edge, 10-90 % of
the plate), the coordination number, particles on the plate / removed / left on the feed plate, the
layer's mean surface height ``H_um`` and the solid fraction below it ``phi_below_surface``, φ of ten
cells along the plate, steps and wall time.
"""
import json
import sys
import time

import taichidem as td
from taichidem import metrics, psd
from taichidem.models import RollingEPSD, hertz_mindlin
from taichidem.spreading import blade_study


def main(argv):
    a = dict(speed=0.05, gap=150e-6, L=2e-3, W=0.3e-3, hl=1.2e-3, hh=0.9e-3, step=60e-6, mu=0.5, mur=0.05,
             e=0.5, E=2.1e7, hf=0.3, settle=0.014, plate_mu=-1.0, seed=0)
    for kv in argv:
        k, _, v = kv.partition("=")
        if k not in a:
            raise SystemExit(f"blade_layer_scan: unknown key {k!r}; keys: {', '.join(a)}")
        a[k] = float(v)
    mat = td.Material("316L", density=7980.0, youngs_modulus=a["E"], poisson_ratio=0.3, restitution=a["e"],
                      friction=a["mu"], rolling_friction=a["mur"])
    wall = None if a["plate_mu"] < 0 else mat.replace(name="wall", friction=a["plate_mu"])
    P = psd.TruncatedNormal(60e-6, 8e-6, 45e-6, 80e-6)
    st = blade_study(material=mat, psd=P, gap=a["gap"], blade_speed=a["speed"], plate_length=a["L"], width=a["W"],
                     heap_length=a["hl"], heap_height=a["hh"], step_height=a["step"], heap_fraction=a["hf"],
                     wall_material=wall, seed=int(a["seed"]))
    t0 = time.perf_counter()
    sim = st.build(hertz_mindlin(rolling=RollingEPSD()) if a["mur"] > 0 else hertz_mindlin())
    res = st.run(settle_time=a["settle"])
    m = res.metrics
    snap = sim.snapshot()
    x, r = snap["position"], snap["radius"]
    L, W = a["L"], a["W"]
    g = metrics.packing_fraction_grid(x, r, x_edges=[L * k / 10 for k in range(11)], y_edges=[-W / 2, W / 2],
                                      z_edges=[0.0, a["gap"]], periodic_y=W)
    out = dict(a)
    out.update(phi=round(m["phi_mean"], 3), S=round(m["phi_std"], 3), Z=round(m.get("coordination", float("nan")), 2),
               on_plate=m["n_on_plate"], removed=m["n_removed"], feed=m["n_in_heap"],
               H_um=round(m["layer_height"] * 1e6, 1), phi_below_surface=round(m["phi_below_surface"], 3),
               cells=[round(float(v), 2) for v in g.phi[:, 0, 0]], steps=res.steps, wall_s=round(time.perf_counter() - t0, 1))
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
