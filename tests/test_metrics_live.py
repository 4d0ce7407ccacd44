"""A metric computed live during a run and afterwards from the HDF5 file gives identical numbers."""
import numpy as np

import taichidem as td
from taichidem import metrics
from taichidem.insertion import fill_box
from taichidem.io import WriterHDF5, open_run


def _bed_metric(snap):
    x, r = snap["position"], snap["radius"]
    g = metrics.packing_fraction_grid(x, r, x_edges=np.linspace(0, 1e-3, 5), y_edges=np.linspace(0, 1e-3, 3),
                                      z_edges=np.array([0.0, 0.4e-3]))
    H = metrics.surface_profile(x, r, x_edges=np.linspace(0, 1e-3, 21), y_edges=np.array([0, 1e-3]))
    return {"phi_mean": float(g.mean), "phi_std": float(g.std), "Rq": float(metrics.roughness(H).rq)}


def test_live_equals_file(tmp_path):
    L = 1e-3
    x, r = fill_box([0, 0, 0], [L, L, 1e-3], np.random.default_rng(0).uniform(80e-6, 120e-6, 250), rng=1,
                    periodic=(True, True, False))
    mat = td.Material("g", density=2500, youngs_modulus=1e8, poisson_ratio=0.25, restitution=0.5, friction=0.5)
    sc = td.Scene(bounds=([0, 0, 0], [L, L, 1.2e-3]), periodic=(True, True, False))
    sc.add_particles(positions=x, radii=r, material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    path = str(tmp_path / "run.h5")
    trig = td.Every(steps=400)
    w = WriterHDF5(path, trigger=trig, precision="f64")
    sim.add_operation(w)
    rec = sim.add_operation(metrics.MetricRecorder(_bed_metric, trigger=td.Every(steps=400)))
    sim.run(steps=2000)
    w.close()
    run = open_run(path)
    post = metrics.evaluate_run(run, _bed_metric)
    live = rec.values
    # the file holds the frame written at step 0 too if the writer writes one at attach; align by step
    steps_file = list(np.asarray(run.steps)) if hasattr(run, "steps") else None
    if steps_file is not None and len(post) != len(live):
        post = [p for p, s in zip(post, steps_file) if int(s) in rec.steps]
    assert len(post) == len(live) == 5
    for a, b in zip(live, post):
        assert a == b      # float64 positions in the file: bit-identical inputs, identical numbers
