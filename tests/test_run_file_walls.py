"""Walls put in and taken out during a run, as an open HDF5 run file records them (WriterHDF5, read back
with taichidem.io.open_run and the XDMF sidecar)."""
import numpy as np
import pytest

import taichidem as td
from taichidem.geometry import WallPlane
from taichidem.io import WriterHDF5, open_run

R = 1e-3                     # sphere radius [m]
MAT = td.Material("m", density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.1, friction=0.5)
DT = 2e-5                    # [s]


def test_a_wall_put_in_during_the_run_is_recorded_from_then_on(tmp_path):
    sc = td.Scene(bounds=([-10 * R, -10 * R, -30 * R], [10 * R, 10 * R, 10 * R]), gravity=(0.0, 0.0, -9.81))
    sc.add_particles(positions=[[0.0, 0.0, 0.5 * R]], radii=[R], material=MAT)    # resting on the plate to come
    sc.add_wall(WallPlane(origin=[0, 0, 5 * R], normal=[0, 0, -1]), material=MAT, name="lid")
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=DT)
    path = tmp_path / "run.h5"
    writer = sim.add_operation(WriterHDF5(path, trigger=td.Every(steps=50), precision="f64"))
    sim.run(steps=100)                                   # frames at steps 0, 50, 100 with the lid only
    t_add = sim.time
    sim.remove_wall("lid")
    plate = WallPlane(origin=[0, 0, -0.52 * R], normal=[0, 0, 1])
    sim.add_wall(plate, material=MAT, name="plate")      # the sphere (z = 0.4804 R now) overlaps it by 4e-4 R, near its Hertz rest overlap (5.8e-4 R)
    sim.run(steps=50)                                    # frame at step 150: the file gets the plate's datasets
    live = open_run(path)                                # the file is back in SWMR mode: readable mid-run
    assert {w.name for w in live.walls} == {"lid", "plate"} and live.n_frames == 4
    live.close()
    sim.run(steps=50)                                    # frame at 200
    # a name the file holds must come back with its geometry: refused before the engine changes
    other = WallPlane(origin=[0, 0, 4 * R], normal=[0, 0, -1])
    with pytest.raises(ValueError, match=r"WriterHDF5 .*wall name='lid'.*another geometry"):
        sim.add_wall(other, material=MAT, name="lid")
    assert sim.wall_names() == ["plate"]
    F_end = sim.wall_reactions()["plate"][0]
    sim.close()
    assert writer.file is None

    run = open_run(path)
    np.testing.assert_array_equal(run.steps, [0, 50, 100, 150, 200])
    walls = {w.name: w for w in run.walls}
    lid, pl = walls["lid"], walls["plate"]
    assert lid.added_time is None and pl.added_time == t_add and pl.moving
    before = run.steps <= 100
    # the plate: no pose and no force before it went in, the identity pose after (a wall without a motion)
    assert np.isnan(pl.t[before]).all() and np.isnan(pl.R[before]).all()
    np.testing.assert_array_equal(pl.force[before], 0.0)
    np.testing.assert_array_equal(pl.t[~before], 0.0)
    np.testing.assert_array_equal(pl.R[~before], np.broadcast_to(np.eye(3), (2, 3, 3)))
    # its reaction as the simulation reported it (float64 in the file: the same bits), pushed down by the
    # sphere it overlaps (the force on the wall points along -z)
    np.testing.assert_array_equal(pl.force[-1], F_end)
    assert pl.force[-1][2] < 0 and pl.force[3][2] < 0
    # the mesh is the plane's, as for a wall present from the start
    V, _ = WriterHDF5._wall_mesh(plate, sc)
    np.testing.assert_array_equal(pl.vertices, V)
    np.testing.assert_array_equal(pl.world_vertices(4), V)
    # the lid: present up to step 100, NaN from then on
    assert np.isfinite(lid.t[before]).all() and np.isnan(lid.t[~before]).all()
    run.close()
    # the XDMF sidecar has the plate's grid; its world vertices are NaN before it went in
    xdmf = (tmp_path / "run.h5.xdmf").read_text()
    assert 'Name="wall_plate"' in xdmf and 'Name="wall_lid"' in xdmf
    import h5py
    with h5py.File(path, "r") as f:
        wv = f["walls/plate/world_vertices/value"][()]
    assert wv.shape == (5, len(V), 3) and np.isnan(wv[:3]).all()
    np.testing.assert_array_equal(wv[3:], np.broadcast_to(V, (2,) + V.shape))
