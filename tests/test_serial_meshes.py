"""The serial multi-step kernel (one launch for a block of steps, used for small CPU scenes) with a moving
STL mesh wall and with a body force: the rebuild test reads the mesh-motion bound of every step from the
device, so the run must equal the per-step path to the bit (same rebuild steps, same trajectory, same wall
reactions)."""
import os

import numpy as np
import pytest
import trimesh

import taichidem as td
from taichidem.engine import BlockPath
from taichidem.geometry import WallMesh, WallPlane
from taichidem.geometry.builders import roller_mesh
from taichidem.insertion import fill_box
from taichidem.models.drag import GasDrag
from taichidem.spreading import RecoaterMotion

W = 0.4e-3                                   # [m] periodic width along y


def _mat():
    return td.Material("m", density=7980.0, youngs_modulus=5e8, poisson_ratio=0.3, restitution=0.5,
                       friction=0.5, rolling_friction=0.05)


def _scene(tmp_path, x, r, v):
    mat = _mat()
    sc = td.Scene(bounds=([-2.2e-3, -W / 2, -0.1e-3], [1.2e-3, W / 2, 2.5e-3]), periodic=(False, True, False),
                  gravity=(0, 0, -9.81))
    sc.add_particles(positions=x, radii=r, material=mat, velocities=v)
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="plate")
    # a roller of diameter 1.6 mm, axis along y at (-1.08, 0, 0.86) mm (16 µm behind the heap top), from a real STL file in metres
    m = roller_mesh(diameter=1.6e-3, length=W, segments=48)
    m.apply_translation([-1.08e-3, 0.0, 0.86e-3])
    path = tmp_path / "roller.stl"
    m.export(path)
    assert len(trimesh.load(path).faces) == len(m.faces)
    mot = RecoaterMotion(center=(-1.08e-3, 0.0, 0.86e-3), axis=(0.0, 1.0, 0.0))
    mot.add_stroke(start=0.0, duration=1.0, velocity=[4.0, 0.0, 0.0], spin=-2000.0)
    sc.add_wall(WallMesh.from_stl(str(path), units="m", name="roller"), material=mat, motion=mot, name="roller")
    return sc


def _particles(seed=1):
    rng = np.random.default_rng(seed)
    d = rng.uniform(50e-6, 70e-6, 400)
    x, r = fill_box([-0.35e-3, -W / 2, 0.0], [0.35e-3, W / 2, 0.5e-3], d, rng=seed,
                    periodic=(False, True, False))
    v = rng.normal(0.0, 0.05, x.shape)
    return x, r, v


def _run(tmp_path, serial_below, body_forces=(), engine_options=None):
    x, r, v = _particles()
    model = td.models.hertz_mindlin(rolling=td.models.RollingEPSD())
    sim = td.Simulation(_scene(tmp_path, x, r, v), model, dt=2e-8, skin=0.3 * r.min(), serial_below=serial_below,
                        body_forces=body_forces, engine_options=engine_options)
    assert sim.serial_steps is (serial_below > 0)
    _steps(sim)
    return sim


def _steps(sim):
    sim.run(steps=700)                       # the roller (4 m/s) reaches the heap after ~200 steps
    sim.run(steps=301)                       # a second call: a block boundary in another place


class _Done:
    """What a finished run leaves to compare (numpy copies: valid after a ``taichidem.init`` and after
    the same simulation runs again); ``paths``: the blocks of each path this run took."""

    def __init__(self, sim, paths_before=None):
        s = sim.snapshot()
        self.snap = {k: s[k] for k in ("position", "velocity", "angular_velocity", "force", "torque")}
        self.n_rebuilds = sim.n_rebuilds
        self.roller = [np.array(u) for u in sim.wall_reactions()["roller"]]
        self.flags = (sim.engine.serialize_all, sim.engine.serialize_light)
        before = paths_before or {}
        self.paths = {k: n - before.get(k, 0) for k, n in sim.step_paths.items()}
        self.threads = td.runtime.cpu_threads()


def _assert_same(a, b, reactions=True):
    a, b = (x if isinstance(x, _Done) else _Done(x) for x in (a, b))
    assert a.n_rebuilds == b.n_rebuilds
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        np.testing.assert_array_equal(a.snap[k], b.snap[k], err_msg=k)
    for u, w in zip(a.roller, b.roller) if reactions else ():
        np.testing.assert_array_equal(u, w)


def _paths_from_one_start(tmp_path, modes, body_forces=()):
    """The moving-roller run (blocks of 64 steps) on each path of ``modes`` from the same start state, in
    one simulation (compiling is most of a run's time; the engine does not depend on the path, which
    ``Simulation.serial_steps`` picks at every block): "serial" (the serial block kernel), "parallel"
    (per-step kernels), "alternate" (blocks S, P, P, S, ... through the automatic path choice's hook).
    Each run after the first starts from the start state again (``load_state_dict``: a restored run
    continues bit for bit, tests/test_checkpoint.py)."""
    x, r, v = _particles()
    model = td.models.hertz_mindlin(rolling=td.models.RollingEPSD())
    sim = td.Simulation(_scene(tmp_path, x, r, v), model, dt=2e-8, skin=0.3 * r.min(), serial_below=10_000,
                        pose_block=64, body_forces=body_forces)
    assert sim.serial_steps and not sim._auto_path
    start = sim.state_dict()
    out = {}
    for mode in modes:
        if out:
            sim.load_state_dict(start)
            # the drag's voidage grid is not part of the state (it is recomputed at each rebuild, and at
            # the start from the start positions): recompute it for the restored ones
            for bf in body_forces:
                bf.update_voidage(sim)
        sim.serial_steps = mode != "parallel"
        if mode == "alternate":
            sim._auto_path = True
            S, P = BlockPath.SERIAL, BlockPath.PARALLEL
            order = iter([S, P, P, S] * 10)
            sim._pick_path = lambda kk=None: next(order)
        before = dict(sim.step_paths)
        _steps(sim)
        out[mode] = _Done(sim, before)
    return out


# The moving-roller runs are compiled once per module and compared by several tests: the serial one with
# the parallel one and with the switching run; the parallel one (default engine options, the default
# thread count) is also the inline-loop test's two-thread run. conftest puts these tests on one xdist worker.
@pytest.fixture(scope="module")
def roller_runs(tmp_path_factory):
    if td.runtime.precision() != "f64":          # as conftest's f64 fixture (that one is per test)
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")
    return _paths_from_one_start(tmp_path_factory.mktemp("roller"), ("serial", "parallel", "alternate"))


def test_serial_path_with_a_moving_stl_roller_is_bit_identical(f64, roller_runs):
    ser, par = roller_runs["serial"], roller_runs["parallel"]
    # the roller took part: it pushed spheres (a non-zero reaction) and its motion forced rebuilds
    assert np.abs(par.roller[0]).max() > 0
    assert par.n_rebuilds > 5
    # each run took its own path only (16 blocks: 700 steps are 10 of 64 and one of 60, 301 are 4 and 45)
    assert ser.paths == {"serial": 16, "parallel": 0} and par.paths == {"serial": 0, "parallel": 16}
    _assert_same(ser, par)


def test_serial_path_with_a_body_force_is_bit_identical(tmp_path, f64):
    runs = _paths_from_one_start(tmp_path, ("serial", "parallel"),
                                 body_forces=[GasDrag.argon(velocity=(0.5, 0.0, 0.0), cell_size=2e-4)])
    assert runs["serial"].paths["parallel"] == 0 and runs["parallel"].paths["serial"] == 0
    assert np.abs(runs["parallel"].snap["force"][:, 0]).max() > 0
    _assert_same(runs["serial"], runs["parallel"])


def test_switching_between_serial_and_parallel_blocks_is_bit_identical(f64, roller_runs):
    """The automatic path choice (several threads, default ``serial_below``) may change kernels at any
    block boundary: a run that alternates serial and parallel blocks (blocks of 64 steps) equals the
    serial run to the bit."""
    alt = roller_runs["alternate"]
    assert alt.paths == {"serial": 8, "parallel": 8}
    assert alt.n_rebuilds > 5
    _assert_same(alt, roller_runs["serial"])


def test_inline_loops_give_the_same_trajectory(tmp_path, roller_runs):
    """On the CPU backend with one thread every loop runs inline (``Engine.serialize_all``); with more,
    the light loops do below ``EngineOptions.serial_light_below`` particles (``serialize_light``). Each particle's force
    is gathered in its own row (no atomics on the particle state), so the trajectory of the moving-roller
    scene, per-step kernels and rebuilds included, must be the same to the bit whichever loops run inline:
    one thread, two threads, and two threads with every loop parallel."""
    import os
    from taichidem import runtime
    from taichidem.engine import EngineOptions
    import pytest
    arch = os.environ.get("TAICHIDEM_ARCH", "cpu")
    if arch != "cpu":
        pytest.skip("inline loops are a CPU-backend setting")
    snaps, flags = [], []
    try:
        default = EngineOptions().serial_light_below
        for threads, light_below in ((1, default), (2, default), (2, 0)):
            if (threads, light_below) == (2, default) and roller_runs["parallel"].threads == 2:
                done = roller_runs["parallel"]  # the same run: default options on two threads
            else:
                td.init(arch="cpu", precision="f64", cpu_threads=threads)
                done = _Done(_run(tmp_path, 0, engine_options=EngineOptions(serial_light_below=light_below)))
            flags.append(done.flags)
            assert done.n_rebuilds > 5
            snaps.append(done)
    finally:
        td.init(arch=arch, precision="f64")
        assert runtime.cpu_threads() == runtime.default_cpu_threads()
    assert flags == [(True, True), (False, True), (False, False)]
    for s in snaps[1:]:
        _assert_same(s, snaps[0], reactions=False)
