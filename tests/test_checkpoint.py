"""Checkpoints: bitwise restart (run 2N == run N, checkpoint, restore into a fresh Simulation, run N),
HDF5 and npz files, the Checkpointer operation, and the writer on a real simulation."""
import os

import numpy as np
import pytest

import taichidem as td
from taichidem.app.config import box_scene
from taichidem.geometry import WallPlane  # noqa: F401  (box_scene uses it)
from taichidem import io as tdio
from taichidem.io import Checkpointer, WriterHDF5, open_run, read_checkpoint, save_checkpoint
from taichidem.psd import Normal
from taichidem.triggers import Every

STEEL = td.Material("steel", density=7800, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5, friction=0.5)


def _scene():
    return box_scene(size=[0.4e-3, 0.4e-3, 0.8e-3], fill_height=0.3e-3, material=STEEL,
                     psd=Normal(40e-6, 5e-6), volume_fraction=0.3, seed=3,
                     gravity=(0.0, 0.0, -5e4))   # strong gravity: contacts form within a few hundred steps


def _same_tree(a, b, path="state"):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _same_tree(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same_tree(x, y, f"{path}[{i}]")
    elif a is None:
        assert b is None, path
    else:
        a_, b_ = np.asarray(a), np.asarray(b)
        assert a_.dtype == b_.dtype and np.array_equal(a_, b_), path


@pytest.mark.slow
def test_bitwise_restart_and_real_writer(tmp_path, f64):
    N = 150
    model = td.models.hertz_mindlin()
    a = td.Simulation(_scene(), model)
    w = a.add_operation(WriterHDF5(tmp_path / "a.h5", trigger=Every(steps=50), precision="f64", contacts=True))
    snaps = [a.snapshot(contacts=True)]
    for _ in range(N // 50):
        a.run(50)
        snaps.append(a.snapshot(contacts=True))
    assert len(snaps[-1]["contact_pairs"]) > 0          # contacts with tangential history exist
    ck_h5 = save_checkpoint(a, tmp_path / "ck.h5")
    ck_npz = save_checkpoint(a, tmp_path / "ck.npz")
    st_h5, meta = read_checkpoint(ck_h5)
    st_npz, _ = read_checkpoint(ck_npz)
    _same_tree(a.state_dict(), st_h5)
    _same_tree(st_h5, st_npz)
    assert meta["step"] == N
    a.run(N)
    ref = a.snapshot(contacts=True)
    hist_ref = a.state_dict()["store"]["hist"]
    w.finalize(a)

    b = td.Simulation(_scene(), model)
    assert b.restore(ck_h5) is b
    assert b.step == N
    b.run(N)
    out = b.snapshot(contacts=True)
    for k in ("position", "velocity", "angular_velocity", "force", "torque", "contact_pairs", "contact_overlap",
              "contact_tangential_force", "contact_normal_force"):
        assert np.array_equal(out[k], ref[k]), k
    assert np.array_equal(b.state_dict()["store"]["hist"], hist_ref)
    # the run file of the real simulation holds the snapshots exactly (f64)
    with open_run(tmp_path / "a.h5") as r:
        assert r.n_frames == 2 * N // 50 + 1
        for k, s in enumerate(snaps):
            fr = r.frame(k, contacts=True)
            for key in ("position", "velocity", "angular_velocity", "force", "radius", "mass", "id", "contact_pairs",
                        "contact_overlap"):
                assert np.array_equal(fr[key], s[key]), key
        assert r.walls[0].name == "floor" and len(r.walls[0].faces) == 2
        assert r.observables["walls/floor/force"][-1][2] != 0.0
        assert np.isclose(r.observables["kinetic_energy"][0], 0.0)
        assert r.parameters["dt"] == a.dt


def test_restore_aliases_warn_and_still_work(tmp_path):
    # Simulation.restore is the one way; io.restore and io.load_checkpoint are deprecated aliases that warn,
    # name the replacement and load the same state
    sim = td.Simulation(_scene(), td.models.hertz_mindlin())
    sim.run(20)
    path = save_checkpoint(sim, tmp_path / "ck.npz")
    saved = sim.state_dict()
    sim.run(20)
    assert sim.restore(path) is sim and sim.step == 20
    _same_tree(sim.state_dict(), saved)
    sim.run(20)
    with pytest.warns(DeprecationWarning, match=r"taichidem\.io\.restore\(sim, path\) is deprecated; use sim\.restore"):
        assert tdio.restore(sim, path) is sim
    _same_tree(sim.state_dict(), saved)
    sim.run(20)
    with pytest.warns(DeprecationWarning, match=r"load_checkpoint\(sim, path\) is deprecated; use sim\.restore"):
        meta = tdio.load_checkpoint(sim, path)
    assert meta["step"] == 20 and sim.step == 20
    _same_tree(sim.state_dict(), saved)


class _Counter:
    """Stand-in with a state_dict for the Checkpointer (no engine needed)."""

    def __init__(self):
        self.step, self.time, self.dt, self.capacity = 0, 0.0, 1e-6, 4

    def state_dict(self):
        return {"fields": {"x": np.arange(4.0) * self.step}, "scalars": {"step": self.step, "ok": True, "s": "x"},
                "removed": [{"ids": np.array([1, 2]), "step": 3, "time": 1.5}], "operations": [None, {"n": 2}]}

    def load_state_dict(self, st):
        self.step = st["scalars"]["step"]


@pytest.mark.parametrize("ext", ["h5", "npz"])
def test_checkpointer_keeps_last_k(tmp_path, ext):
    sim = _Counter()
    ck = Checkpointer(str(tmp_path / ("c_{step:06d}." + ext)), every=10, keep=2)
    assert ck.trigger.next_step(0, 1.0) == 10
    for s in (10, 20, 30):
        sim.step = s
        ck(sim)
    files = sorted(os.listdir(tmp_path))
    assert files == [f"c_000020.{ext}", f"c_000030.{ext}"]
    st, meta = read_checkpoint(ck.latest)
    _same_tree(sim.state_dict(), st)
    fresh = _Counter()
    fresh.load_state_dict(read_checkpoint(ck.latest)[0])
    assert fresh.step == 30 and meta["step"] == 30
    d = Checkpointer(tmp_path / "dir", every=5)
    d(sim)
    assert Checkpointer.find_latest(tmp_path / "dir").endswith("checkpoint_000000000030.h5")
