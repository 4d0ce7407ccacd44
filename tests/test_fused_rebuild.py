"""The one-launch neighbour rebuild (``Engine.k_rebuild_par``, several CPU threads) against the kernel-by-
kernel rebuild: the same permutation, lists, histories, removals and chunk counts, so the same trajectory
to the bit. The scene exercises every phase: particles leaving the box (removal), fixed particles (rowless:
the scan is not clipped), a moving STL mesh (its candidates and histories travel with the permutation), a
store that the rows outgrow (the fill falls back to ``k_fill`` on a larger store)."""
import numpy as np
import pytest

import taichidem as td
from taichidem.engine import EngineOptions
from taichidem.geometry import MotionLinear, WallMesh, WallPlane
from taichidem.geometry.builders import blade_mesh
from taichidem.insertion import fill_box

W = 0.4e-3                                   # [m] periodic width along y

pytestmark = pytest.mark.skipif(td.runtime.arch_name() != "cpu" or td.runtime.cpu_threads() < 2,
                                reason="the one-launch rebuild runs on several CPU threads")


def _scene(tmp_path, fixed):
    mat = td.Material("m", density=7980.0, youngs_modulus=5e8, poisson_ratio=0.3, restitution=0.5,
                      friction=0.5, rolling_friction=0.05)
    rng = np.random.default_rng(3)
    d = rng.uniform(50e-6, 70e-6, 350)
    x, r = fill_box([-0.5e-3, -W / 2, 0.0], [0.3e-3, W / 2, 0.5e-3], d, rng=3, periodic=(False, True, False))
    v = rng.normal(0.0, 0.05, x.shape) + [3.0, 0.0, 0.0]      # drifting towards x_hi: some leave the box
    v[:, 2] -= 3.0 * x[:, 2] / 0.5e-3                          # and squeezed onto the plate: the rows grow
    # the box ends at the fill box: the front particles (centres 25-35 µm inside) leave it within the
    # run (60 µm of drift) and are removed
    sc = td.Scene(bounds=([-0.9e-3, -W / 2, -0.1e-3], [0.3e-3, W / 2, 1.5e-3]), periodic=(False, True, False),
                  gravity=(0, 0, -9.81))
    fx = np.zeros(len(r), bool)
    if fixed:
        fx[np.argsort(x[:, 2])[:25]] = True                    # a few of the lowest held fixed
        sc.add_particles(positions=x[fx], radii=r[fx], material=mat, fixed=True)
    sc.add_particles(positions=x[~fx], radii=r[~fx], material=mat, velocities=v[~fx])
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="plate")
    m = blade_mesh(thickness=0.1e-3, height=0.8e-3, width=W)
    m.apply_translation([-0.51e-3, 0.0, 0.04e-3])     # leading face 10 µm behind the heap
    path = tmp_path / "blade.stl"
    m.export(path)
    sc.add_wall(WallMesh.from_stl(str(path), units="m", name="blade"), material=mat,
                motion=MotionLinear([6.0, 0.0, 0.0]), name="blade")      # catches up at 3 m/s
    return sc, r


def _shrink_store(sim):
    """Replace the neighbour store by one with no room to spare (the same entries), so that the next
    rebuild with more rows than now outgrows it."""
    e, s = sim.engine, sim._store
    tot = int(e.total[None])
    new = e.new_store(tot)
    for name in ("j", "pid", "hist", "in_contact", "pid_old", "hist_old", "in_contact_old"):
        getattr(new, name).from_numpy(getattr(s, name).to_numpy()[:tot])
    sim._store = new
    return tot


def _record(sim, cap0):
    """What a finished run leaves to compare (numpy copies: the same engine runs again after it)."""
    e, n = sim.engine, sim.n_particles
    tot = int(e.total[None])
    snap = sim.snapshot(contacts=True)
    return {"cap0": cap0, "capacity": sim._store.capacity, "n_rebuilds": sim.n_rebuilds,
            "n_removed": sim.n_removed, "n_particles": n, "total": tot,
            "removed_ids": np.concatenate([d["ids"] for d in sim.removed]) if sim.removed else np.zeros(0),
            "snap": {k: snap[k] for k in ("id", "position", "velocity", "angular_velocity", "force", "torque",
                                          "contact_pairs", "contact_tangential_force")},
            "nchunk": int(e.nchunk[None]), "span": int(e.span[None]), "n_rowless": int(e.n_rowless[None]),
            "nb_start": e.nb_start.to_numpy()[: n + 1], "j": sim._store.j.to_numpy()[:tot],
            "hist": sim._store.hist.to_numpy()[:tot],
            "reactions": {k: np.stack(v) for k, v in sim.wall_reactions().items()}}


def _runs(tmp_path, fixed):
    """The same start state run with the one-launch rebuild and with the kernel-by-kernel one, in one
    engine (compiling is most of a run's time): the engine is built with the one-launch rebuild (its
    phase counters exist), runs, is put back to its start state with ``load_state_dict`` and runs again
    with ``threaded_rebuild`` off, the switch ``Engine.rebuild`` reads at each rebuild. A wrapper counts
    the one-launch kernel's launches, so each run is known to have taken its own path."""
    sc, r = _scene(tmp_path, fixed)
    model = td.models.hertz_mindlin(rolling=td.models.RollingEPSD())
    # the packing overlaps on purpose (guards off: the spheres are shot apart): the lists are full from
    # the first step
    sim = td.Simulation(sc, model, dt=2e-8, skin=0.3 * r.min(), serial_below=0, guards="off",
                        engine_options=EngineOptions(threaded_rebuild=True))
    e = sim.engine
    assert e.threaded_blocks and e.threaded_rebuild
    launches = []
    one_launch = e.k_rebuild_threaded

    def counted(store):
        launches.append(1)
        return one_launch(store)
    e.k_rebuild_threaded = counted
    start = sim.state_dict()
    out = []
    for fused in (True, False):
        if not fused:
            sim.load_state_dict(start)
            e.threaded_rebuild = False
        del launches[:]
        cap0 = _shrink_store(sim)
        sim.run(steps=600)
        sim.run(steps=401)                    # a second call: a block boundary in another place
        out.append(_record(sim, cap0))
        assert (len(launches) > 5) if fused else not launches, (fused, len(launches))
    return out


@pytest.mark.parametrize("fixed", [False, True])
def test_one_launch_rebuild_is_bit_identical(f64, tmp_path, fixed):
    a, b = _runs(tmp_path, fixed)
    assert a["cap0"] == b["cap0"]
    for rec in (a, b):
        assert rec["n_rebuilds"] > 5
        assert rec["n_removed"] > 0                          # the removal phase ran
        assert rec["capacity"] > rec["cap0"]                 # the store was outgrown: the fallback ran
    for k in ("n_rebuilds", "n_removed", "n_particles", "total", "nchunk", "span"):
        assert a[k] == b[k], k
    for k in ("removed_ids", "nb_start", "j", "hist"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for k in a["snap"]:
        np.testing.assert_array_equal(a["snap"][k], b["snap"][k], err_msg=k)
    assert a["n_rowless"] == b["n_rowless"] == (25 if fixed else 0)
    ra, rb = a["reactions"], b["reactions"]
    assert ra.keys() == rb.keys()
    # the wall reactions are float atomics of several threads: the same terms summed in a thread-timing
    # order, so equal to round-off (a few hundred terms, relative 1e-16 each), not to the bit
    for k in ra:
        scale = np.abs(rb[k]).max(axis=1, keepdims=True) + 1e-300
        np.testing.assert_allclose(ra[k] / scale, rb[k] / scale, rtol=0, atol=1e-12, err_msg=k)
    assert np.abs(ra["blade"][0]).max() > 0                  # the blade is pushing particles
