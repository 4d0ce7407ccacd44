"""Half neighbour list (each pair listed once, in its owner's row; the owner evaluates the pair and adds
the reaction to the partner, in two colours of chunks of the particle order on the CPU): against brute
force, against the two-sided full list, across thread counts, with contact history carried over when
a pair changes owner, through checkpoints written in the other layout, and on the atomics path of GPU
backends (forced on the CPU)."""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import taichidem as td
from taichidem.engine import EngineOptions
from helpers import serial_then_parallel
from test_full_list import L, _box, _brute_hertz, _sim


def _epsd():
    M = td.models
    return M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(),
                          tangential=M.TangentialMindlin(), rolling=M.RollingEPSD())


def _falling(half, seed=5, **kw):
    """Moving, spinning, frictional spheres with EPSD rolling under gravity between two walls."""
    x, r = _box(seed=seed, grow=1.02, n=1400)
    rng = np.random.default_rng(1)
    v = rng.normal(0, 0.5, x.shape)
    w = rng.normal(0, 2e4, x.shape)
    mat = td.Material("m", density=2500.0, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5, friction=0.5,
                      rolling_friction=0.2)
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, False), gravity=(0, 0, -9.81))
    sc.add_particles(positions=x, radii=r, material=mat, velocities=v, angular_velocities=w)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, L[2]], normal=[0, 0, -1]), material=mat)
    # radii grown by 2 %: overlaps up to ~6 % of the smaller radius, above the start check's 5 %, and
    # random speeds of 0.5 m/s and spins of 2e4 rad/s: a violent start on purpose, so the guards are off
    kw.setdefault("guards", "off")
    return td.Simulation(sc, _epsd(), dt=2e-8, half_list=half, **kw), r


@pytest.fixture(scope="module")
def falling_pair():
    """``_falling(half, serial_below=0)`` in both layouts, built (compiled: most of a run's time) once for
    the module, with their start states: the dynamic and the checkpoint tests start each from there
    (``load_state_dict`` of the start state; a restored run continues bit for bit, tests/test_checkpoint.py).
    conftest puts these tests on one xdist worker."""
    if td.runtime.precision() != "f64":          # as conftest's f64 fixture (that one is per test)
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")
    pair = {}
    for half in (True, False):
        sim, r = _falling(half, serial_below=0)
        pair[half] = (sim, r, sim.state_dict())
    return pair


def _from_start(pair, half):
    sim, r, start = pair[half]
    sim.load_state_dict(start)
    assert sim.step == 0 and sim.engine.half is half
    return sim, r


def _owners(sim):
    """{(pid_i, pid_j) sorted: owner pid} for the pairs of the half list that hold a non-zero history."""
    e, s = sim.engine, sim._store
    n, M = sim.n_particles, int(e.total[None])
    start = e.nb_start.to_numpy()[: n + 1]
    rows = np.repeat(np.arange(n), np.diff(start))
    pid = e.pid.to_numpy()[:n]
    j = s.j.to_numpy()[:M]
    h = s.hist.to_numpy()[:M].reshape(M, -1)
    live = np.any(h != 0, axis=1)
    a, b = pid[rows[live]], pid[j[live]]
    return {(min(p, q), max(p, q)): p for p, q in zip(a.tolist(), b.tolist())}


def test_default_is_the_half_list_for_pair_symmetric_models(f64):
    x, r = _box(seed=4, grow=1.0, n=300)
    mat = td.Material("m", density=2500.0, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5, friction=0.5,
                      rolling_friction=0.1)
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=(True, True, True), gravity=(0, 0, 0))
    sc.add_particles(positions=x, radii=r, material=mat)
    assert td.Simulation(sc, td.models.hertz_mindlin(), dt=2e-8).engine.half
    assert td.Simulation(sc, _epsd(), dt=2e-8).engine.half
    ct = td.models.ContactModel(normal=td.models.NormalHertz(), damping=td.models.DampingRestitution(),
                                tangential=td.models.TangentialMindlin(), rolling=td.models.RollingConstantTorque())
    assert td.Simulation(sc, ct, dt=2e-8).engine.half              # per-side torques: both in one visit

    class OneSided(td.models.RollingConstantTorque):                 # neither symmetric nor per side
        name = "OneSidedRollingForTheLayoutTest"
        per_side_torque = False

        def __init__(self):
            super().__init__()
            self.per_side_torque = False

    os_ = td.models.ContactModel(normal=td.models.NormalHertz(), rolling=OneSided())
    assert not td.Simulation(sc, os_, dt=2e-8).engine.half          # evaluated from both sides
    with pytest.raises(ValueError, match="half_list=True needs a model evaluable once per pair.*OneSided"):
        td.Simulation(sc, os_, dt=2e-8, half_list=True)


@pytest.mark.gpu_path          # the half list's reactions against brute force: atomics on a GPU backend
def test_static_forces_equal_brute_force(f64):
    """Zero velocities and history: only the Hertz springs act, so the net force on every sphere is the
    brute-force sum. 1e-11 of the largest pair force: f64 round-off of sums of ~10 terms (the full
    list's test uses the same bound)."""
    x, r = _box()
    Fref, fscale, npairs = _brute_hertz(x, r)
    assert npairs > 500
    sim = _sim(x, r, half_list=True)
    e = sim.engine
    assert e.half
    # every pair once: half the entries of the full list built from the same state
    assert 2 * int(e.total[None]) == int(_sim(x, r, half_list=False).engine.total[None])
    # the coloured pass ran in at least four chunks (two or more per colour: the parallel path, not the
    # fallback), each at least span long
    nc = int(e.nchunk[None])
    assert nc >= 4 and nc % 2 == 0 and int(e.span[None]) <= sim.n_particles // nc
    s = sim.snapshot()
    np.testing.assert_allclose(s["force"], Fref, rtol=0, atol=1e-11 * fscale)
    assert np.abs(s["torque"]).max() == 0.0


def test_dynamic_run_matches_the_full_list_and_carries_history_across_owners(f64, falling_pair):
    """600 steps with rebuilds: the half and the full list differ only in the order of the sums, so the
    runs agree to round-off (1e-9 r_min in position after 600 steps of this mildly chaotic flow; a lost history or a wrong reaction gives differences of order the
    overlap, ~1e-2 r). On the way, pairs with a live history change owner (the particle order changes
    at re-sorting), and the history must be found in the partner's old row."""
    sims = {}
    flips = 0
    for half in (True, False):
        sim, r = _from_start(falling_pair, half)
        prev = _owners(sim) if half else None
        for _ in range(30):
            sim.run(steps=20)
            if half:
                cur = _owners(sim)
                flips += sum(1 for k, o in cur.items() if k in prev and prev[k] != o)
                prev = cur
        assert sim.n_rebuilds > 2
        sims[half] = sim
    assert flips > 20
    a, b = sims[True].snapshot(contacts=True), sims[False].snapshot(contacts=True)
    assert np.abs(a["position"] - b["position"]).max() < 1e-9 * r.min()
    ws = np.abs(b["angular_velocity"]).max()
    assert np.abs(a["angular_velocity"] - b["angular_velocity"]).max() < 1e-7 * ws
    fs = np.abs(b["contact_normal_force"]).max()
    oa = np.lexsort(a["contact_pairs"].T[::-1])
    ob = np.lexsort(b["contact_pairs"].T[::-1])
    np.testing.assert_array_equal(a["contact_pairs"][oa], b["contact_pairs"][ob])
    assert np.abs(b["contact_tangential_force"]).max() > 0.05 * fs
    np.testing.assert_allclose(a["contact_tangential_force"][oa], b["contact_tangential_force"][ob], rtol=0,
                               atol=1e-6 * fs)
    ts = np.abs(b["torque"]).max()
    assert np.abs(a["torque"] - b["torque"]).max() < 1e-6 * ts


@pytest.mark.parametrize("threaded_blocks", [True, False])
def test_serial_multi_step_path_bit_identical(f64, threaded_blocks):
    """The serial block kernel visits the chunks in the order of the coloured pass: the same bits as the
    parallel path, in both of its forms (one launch per block, k_block_threaded, and one k_step per step).
    300 steps (blocks of 128) with several rebuilds: the rebuild test of every step and the early stops
    of a block must fall on the same steps too."""
    opts = EngineOptions(threaded_blocks=threaded_blocks)
    sim, _ = _falling(True, seed=9, serial_below=10_000, engine_options=opts)
    if td.runtime.cpu_threads() > 1:
        assert sim.engine.threaded_blocks is threaded_blocks

    def run(sim):
        sim.run(steps=300)
        assert sim.n_rebuilds > 1                    # (the start state's count is restored)
    snaps = serial_then_parallel(sim, run)
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        np.testing.assert_array_equal(snaps[0][k], snaps[1][k], err_msg=k)


_THREADS = textwrap.dedent("""
    import json, sys
    import numpy as np
    sys.path.insert(0, {tests!r})
    import taichidem as td
    td.init(arch="cpu", precision="f64", cpu_threads={threads})
    import test_half_list as T
    sim, _ = T._falling(True, serial_below=0)
    sim.run(steps=200)
    s = sim.snapshot()
    out = {{k: s[k].tolist() for k in ("position", "angular_velocity", "force")}}
    out["nchunk"] = int(sim.engine.nchunk[None]); out["rebuilds"] = sim.n_rebuilds
    print("RESULT" + json.dumps(out))
""")


def test_one_and_two_threads_give_the_same_bits():
    """The same chunk count with one thread as with two (at least eight allowed), visited in the same
    order: the sums are the same."""
    res = []
    for threads in (1, 2):
        code = _THREADS.format(tests=os.path.dirname(__file__), threads=threads)
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr[-3000:]
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT")][-1]
        res.append(json.loads(line[6:]))
    assert res[0]["nchunk"] == res[1]["nchunk"] >= 4
    assert res[0]["rebuilds"] > 1
    for k in ("position", "angular_velocity", "force"):
        assert res[0][k] == res[1][k], k


def test_atomics_path_matches_the_chunks(f64):
    """GPU backends add the reactions with atomics (no chunks); forced on the CPU it must agree with the
    coloured chunks to round-off (the order of the atomic sums varies: 1e-9 r_min, as above)."""
    out = []
    for atomic in (True, False):
        sim, r = _falling(True, seed=6, serial_below=0, engine_options=EngineOptions(half_list_atomics=atomic))
        assert sim.engine.atomic_reactions is atomic
        sim.run(steps=300)
        out.append(sim.snapshot())
    assert np.abs(out[0]["position"] - out[1]["position"]).max() < 1e-9 * r.min()
    fs = np.abs(out[1]["force"]).max()
    assert np.abs(out[0]["force"] - out[1]["force"]).max() < 1e-6 * fs


@pytest.mark.parametrize("src_half", [True, False])
def test_checkpoint_loads_into_the_other_layout(f64, src_half, falling_pair):
    """A state written with one layout continues in the other: the contact history moves with the
    pairs (the reported tangential forces right after loading equal those at saving, to the bit or to
    the sign convention of the reporting side), and the continued runs agree to round-off."""
    a, r = _from_start(falling_pair, src_half)
    a.run(steps=200)
    st = a.state_dict()
    before = a.snapshot(contacts=True)
    b = falling_pair[not src_half][0]                # whatever it ran before: the state is replaced
    b.load_state_dict(st)
    assert b.engine.half is (not src_half)
    after = b.snapshot(contacts=True)
    oa = np.lexsort(before["contact_pairs"].T[::-1])
    ob = np.lexsort(after["contact_pairs"].T[::-1])
    np.testing.assert_array_equal(before["contact_pairs"][oa], after["contact_pairs"][ob])
    fs = np.abs(before["contact_normal_force"]).max()
    assert np.abs(before["contact_tangential_force"]).max() > 0.05 * fs
    np.testing.assert_allclose(after["contact_tangential_force"][ob], before["contact_tangential_force"][oa],
                               rtol=0, atol=1e-12 * fs)
    a.run(steps=200)
    b.run(steps=200)
    assert np.abs(a.snapshot()["position"] - b.snapshot()["position"]).max() < 1e-9 * r.min()
