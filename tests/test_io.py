"""HDF5 writer/reader round trips (synthetic frames with insertion and removal), XDMF read by VTK,
crash safety (SIGKILL), repair, VTP/PVD and LIGGGHTS dump exports."""
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from taichidem.io import WriterHDF5, export_dump, export_vtp, open_run, repair
from taichidem.triggers import Every



class _W:  # wall entry
    def __init__(self, name, wall, motion=None):
        self.name, self.wall, self.motion, self.material = name, wall, motion, type("M", (), {"name": "steel"})()
class FakeMesh:
    def __init__(self):
        import trimesh
        self.m = trimesh.Trimesh([[0,0,0],[1e-3,0,0],[0,1e-3,0]], [[0,1,2]], process=False)
    def trimesh(self, extent=None): return self.m
class FakeScene:
    def __init__(self):
        self.lo, self.hi = np.zeros(3), np.array([1e-3, 1e-3, 2e-3]); self.periodic = (True, False, False)
        self.walls = [_W("floor", FakeMesh()), _W("blade", FakeMesh(), motion=object())]
class FakeSim:
    """Synthetic frames: particles are inserted and removed over time."""
    def __init__(self, n0=50, capacity=80, seed=0):
        self.rng = np.random.default_rng(seed); self.scene = FakeScene(); self.capacity = capacity
        self.step, self.time, self.dt = 0, 0.0, 1e-6
        self.ids = np.arange(n0); self.next = n0; self.removed = []; self.n_removed = 0
        self.state = {}
        for i in self.ids: self._new(i)
    def _new(self, i):
        r = self.rng
        self.state[i] = dict(position=r.random(3)*1e-3, velocity=r.normal(size=3), angular_velocity=r.normal(size=3),
                             force=r.normal(size=3), torque=r.normal(size=3), radius=20e-6+10e-6*r.random(), material=int(i%2), mass=1e-9*(1+r.random()), fixed=False)
    def advance(self, k=10):
        self.step += k; self.time = self.step*self.dt
        for i in self.ids:
            s = self.state[i]; s["position"] = s["position"] + 1e-6*s["velocity"]; s["velocity"] = s["velocity"]*0.99
        if self.step % 30 == 0:  # remove the two lowest ids, add three
            gone = self.ids[:2]; self.ids = self.ids[2:]
            self.removed.append({"step": self.step, "time": self.time, "ids": gone, "positions": np.array([self.state[i]["position"] for i in gone])})
            self.n_removed += len(gone)
            new = np.arange(self.next, self.next+3); self.next += 3
            for i in new: self._new(i)
            self.ids = np.concatenate([self.ids, new])
    def snapshot(self, contacts=False):
        ids = np.sort(self.ids)
        out = {"id": ids.astype(np.int64), "time": self.time, "step": self.step}
        for k in ("position","velocity","angular_velocity","force","torque"):
            out[k] = np.array([self.state[i][k] for i in ids]).reshape(-1, 3)
        for k in ("radius","mass"): out[k] = np.array([self.state[i][k] for i in ids], float)
        out["material"] = np.array([self.state[i]["material"] for i in ids], np.int32)
        out["fixed"] = np.zeros(len(ids), bool)
        if contacts:
            m = min(5, len(ids)-1)
            out["contact_pairs"] = np.stack([np.arange(m), np.arange(1, m+1)], 1)
            out["contact_overlap"] = np.full(m, 1e-7*self.step); out["contact_normal"] = np.tile([0,0,1.0],(m,1))
            out["contact_normal_force"] = np.ones(m); out["contact_tangential_force"] = np.zeros((m,3))
            out["contact_touching"] = np.ones(m, bool); out["contact_bond"] = np.zeros(m, bool)
        return out
    def parameters(self): return {"dt": self.dt, "fake": True, "inf": float("inf")}
    def kinetic_energy(self): return 1.0
    def wall_pose(self, name):
        if name == "blade": return {"R": np.eye(3), "t": np.array([1e-6*self.step, 0, 0])}
        return {"R": np.eye(3), "t": np.zeros(3)}
    def wall_reactions(self): return {w.name: (np.ones(3), np.zeros(3)) for w in self.scene.walls}


def _write(path, n_frames=10, **kw):
    sim = FakeSim(capacity=50)
    w = WriterHDF5(path, **kw)
    w.attach(sim)
    snaps = [sim.snapshot(contacts=True)]
    for _ in range(n_frames):
        sim.advance()
        w(sim)
        snaps.append(sim.snapshot(contacts=True))
    w.close()
    return sim, snaps


def test_round_trip_insertion_removal(tmp_path):
    p = str(tmp_path / "run.h5")
    sim, snaps = _write(p, precision="f64", contacts=True, fields=("velocity", "angular_velocity", "force", "torque"),
                        observables={"zmean": lambda s: float(np.mean(s.snapshot()["position"][:, 2])),
                                     "vec": lambda s: np.arange(3.0) * s.step}, seed=5, config={"a": 1})
    with open_run(p) as r:
        assert r.n_frames == len(snaps)
        assert r.counts.tolist() == [len(s["id"]) for s in snaps]
        assert r.capacity >= max(r.counts) and r.capacity > 50   # grown beyond the initial capacity
        assert np.array_equal(r.steps, [s["step"] for s in snaps])
        for k, s in enumerate(snaps):
            fr = r.frame(k, contacts=True)
            for key in ("position", "velocity", "angular_velocity", "force", "torque", "radius", "mass"):
                assert np.array_equal(fr[key], s[key]), key
            for key in ("id", "material", "fixed", "contact_pairs", "contact_touching", "contact_bond"):
                assert np.array_equal(fr[key], s[key]), key
            for key in ("contact_overlap", "contact_normal", "contact_normal_force", "contact_tangential_force"):
                assert np.array_equal(fr[key], s[key]), key
            assert fr["time"] == s["time"] and fr["step"] == s["step"]
        assert np.array_equal(r.removed["id"], np.concatenate([e["ids"] for e in sim.removed]))
        assert np.array_equal(r.removed["position"], np.concatenate([e["positions"] for e in sim.removed]))
        assert r.observables["vec"].shape == (len(snaps), 3)
        assert np.allclose(r.observables["vec"][:, 1], r.steps)
        assert r.observables["n_particles"].tolist() == r.counts.tolist()
        assert r.observables["n_removed"][-1] == sim.n_removed
        assert r.parameters["fake"] is True and r.parameters["inf"] == float("inf")
        assert r.config == {"a": 1} and r.seed == 5
        assert set(r.versions) >= {"taichidem", "taichi", "numpy", "h5py"}
        # ids follow particles: id 5 stays the same particle
        traj = r.trajectory(5)
        assert np.array_equal(traj[3], snaps[3]["position"][np.searchsorted(snaps[3]["id"], 5)])
        gone = int(r.removed["id"][0])
        assert np.isnan(r.trajectory(gone)[-1]).all()
        blade = [w for w in r.walls if w.name == "blade"][0]
        assert np.allclose(blade.world_vertices(4)[:, 0] - blade.vertices[:, 0], 1e-6 * r.steps[4])
        assert np.allclose(blade.force, 1.0)
    with h5py.File(p, "r") as f:   # closed cleanly: any HDF5 reader opens it
        pa = f["particles/all"]
        assert pa["position/value"].dtype == np.float64
        assert pa["position/value"].chunks[0] == 1 and pa["position/value"].compression == "gzip"
        assert pa["position/value"].shuffle
        assert f["particles/all/velocity/step"] == f["particles/all/position/step"]   # hard link
        n0 = r.counts[0]
        assert np.isnan(pa["position/value"][0, n0:]).all() and (pa["id/value"][0, n0:] == -1).all()


def test_float32_default_and_uncompressed(tmp_path):
    p = str(tmp_path / "r32.h5")
    _, snaps = _write(p, n_frames=2, compression=False)
    with h5py.File(p, "r") as f:
        ds = f["particles/all/position/value"]
        assert ds.dtype == np.float32 and ds.compression is None
    with open_run(p) as r:
        assert np.allclose(r.frame(-1)["position"], snaps[-1]["position"], rtol=1e-6)


def test_writer_as_operation_trigger(tmp_path):
    w = WriterHDF5(tmp_path / "t.h5", trigger=Every(steps=20))
    assert w.trigger.next_step(0, 1.0) == 20
    with pytest.raises(ValueError, match="precision"):
        WriterHDF5(tmp_path / "x.h5", precision="f16")
    with pytest.raises(ValueError, match="fields"):
        WriterHDF5(tmp_path / "x.h5", fields=("pressure",))


def test_xdmf_read_by_vtk(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy
    vtk.vtkObject.GlobalWarningDisplayOff()
    p = str(tmp_path / "run.h5")
    _write(p, n_frames=6)
    assert os.path.exists(p + ".xdmf")
    rd = vtk.vtkXdmfReader()
    rd.SetFileName(p + ".xdmf")
    rd.UpdateInformation()
    ts = rd.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    with open_run(p) as r:
        assert len(ts) == r.n_frames
        assert np.allclose(ts, r.times)
        for k, t in enumerate(ts):
            rd.UpdateTimeStep(t)
            out = rd.GetOutputDataObject(0)
            # block names are the grid names (VTK may append "[i]")
            names = [out.GetMetaData(i).Get(vtk.vtkCompositeDataSet.NAME()).split("[")[0]
                     for i in range(out.GetNumberOfBlocks())]
            parts = out.GetBlock(names.index("particles"))
            fr = r.frame(k)
            assert parts.GetNumberOfPoints() == r.counts[k]
            assert np.allclose(vtk_to_numpy(parts.GetPoints().GetData()), fr["position"], rtol=1e-6)
            assert np.allclose(vtk_to_numpy(parts.GetPointData().GetArray("radius")), fr["radius"], rtol=1e-6)
            assert np.array_equal(vtk_to_numpy(parts.GetPointData().GetArray("id")), fr["id"])
            blade = out.GetBlock(names.index("wall_blade"))
            assert blade.GetNumberOfCells() == 1
            assert np.allclose(vtk_to_numpy(blade.GetPoints().GetData()), r.walls[0].world_vertices(k), atol=1e-9)


_KILL_SCRIPT = r"""
import sys, time
sys.path.insert(0, {tests!r})
from test_io import FakeSim
from taichidem.io import WriterHDF5
sim = FakeSim(n0=2000, capacity=2200)
w = WriterHDF5({path!r}, contacts=True)
w.attach(sim)
k = 0
while True:
    sim.advance()
    w(sim)
    k += 1
    if k == 3:
        print("ready", flush=True)
"""


def test_sigkill_leaves_readable_file(tmp_path):
    p = str(tmp_path / "killed.h5")
    script = tmp_path / "writer.py"
    script.write_text(_KILL_SCRIPT.format(tests=os.path.dirname(__file__), path=p))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    for line in proc.stdout:       # skip taichi's banner
        if line.strip() == "ready":
            break
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    with open_run(p) as r:          # SWMR read of the file the killed writer left
        n = r.n_frames
        assert n >= 4
        for k in range(n):          # every completed frame is whole
            fr = r.frame(k, contacts=True)
            assert len(fr["id"]) == r.counts[k] and np.isfinite(fr["position"]).all()
            assert len(fr["contact_pairs"]) == 5
        last_step = r.steps[-1]
    out = repair(p)
    assert out == p and os.path.exists(p + ".bak") and os.path.exists(p + ".xdmf")
    with h5py.File(p, "r") as f:    # now a plain HDF5 file
        assert f["particles/all/position/value"].shape[0] == n
        assert int(f["particles/all/n_frames"][()]) == n
        assert f["contacts/offset"].shape[0] == n + 1
    with open_run(p) as r:
        assert r.n_frames == n and r.steps[-1] == last_step


def test_append_mode_drops_later_frames(tmp_path):
    p = str(tmp_path / "a.h5")
    sim = FakeSim(capacity=60)
    w = WriterHDF5(p)
    w.attach(sim)
    for _ in range(5):
        sim.advance()
        w(sim)
    w.close()
    sim.step, sim.time = 30, 30 * sim.dt       # "restart" from step 30
    w = WriterHDF5(p, mode="a")
    w.attach(sim)
    sim.advance()
    w(sim)
    w.close()
    with open_run(p) as r:
        assert r.steps.tolist() == [0, 10, 20, 30, 40]


def test_exports_vtp_and_dump(tmp_path):
    p = str(tmp_path / "run.h5")
    _, snaps = _write(p, n_frames=3, precision="f64")
    files = export_vtp(p, tmp_path / "vtp")
    assert os.path.exists(tmp_path / "vtp" / "particles.pvd") and os.path.exists(tmp_path / "vtp" / "walls.pvd")
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy
    rd = vtk.vtkXMLPolyDataReader()
    rd.SetFileName(str(tmp_path / "vtp" / "particles_000002.vtp"))
    rd.Update()
    o = rd.GetOutput()
    assert o.GetNumberOfPoints() == len(snaps[2]["id"]) and o.GetNumberOfVerts() == len(snaps[2]["id"])
    assert np.array_equal(vtk_to_numpy(o.GetPoints().GetData()), snaps[2]["position"])
    # LIGGGHTS's array names (v, omega, f), which OVITO maps to its Velocity, Angular Velocity, Force
    assert np.array_equal(vtk_to_numpy(o.GetPointData().GetArray("v")), snaps[2]["velocity"])
    assert np.array_equal(vtk_to_numpy(o.GetPointData().GetArray("omega")), snaps[2]["angular_velocity"])
    assert np.array_equal(vtk_to_numpy(o.GetPointData().GetArray("f")), snaps[2]["force"])
    assert np.array_equal(vtk_to_numpy(o.GetPointData().GetArray("radius")), snaps[2]["radius"])
    assert np.array_equal(vtk_to_numpy(o.GetPointData().GetArray("id")), snaps[2]["id"])
    # inline base64 (OVITO does not read raw appended data): the file is plain text
    txt = open(files[0], "rb").read()
    assert b'format="binary"' in txt and b"AppendedData" not in txt and txt.isascii()
    # dump
    d = export_dump(p, tmp_path / "dump")
    assert len(d) == 4
    lines = open(d[2]).read().splitlines()
    assert lines[0] == "ITEM: TIMESTEP" and int(lines[1]) == snaps[2]["step"]
    assert lines[2] == "ITEM: NUMBER OF ATOMS" and int(lines[3]) == len(snaps[2]["id"])
    assert lines[4] == "ITEM: BOX BOUNDS pp ff ff"
    assert lines[8] == "ITEM: ATOMS id type x y z vx vy vz fx fy fz omegax omegay omegaz radius"
    tab = np.loadtxt(d[2], skiprows=9)
    assert np.array_equal(tab[:, 0], snaps[2]["id"]) and np.array_equal(tab[:, 1], snaps[2]["material"] + 1)
    assert np.allclose(tab[:, 2:5], snaps[2]["position"], rtol=1e-8)
    # %.9e keeps 10 significant digits: relative error <= 5e-10
    assert np.allclose(tab[:, 5:8], snaps[2]["velocity"], rtol=1e-8)
    assert np.allclose(tab[:, 8:11], snaps[2]["force"], rtol=1e-8)
    assert np.allclose(tab[:, 11:14], snaps[2]["angular_velocity"], rtol=1e-8)
    assert np.allclose(tab[:, 14], snaps[2]["radius"], rtol=1e-8)
    one = export_dump(p, tmp_path / "dump1", single_file=True)
    assert open(one[0]).read().count("ITEM: TIMESTEP") == 4
