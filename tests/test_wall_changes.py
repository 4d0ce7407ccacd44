"""Walls taken out, put in, set moving and their history cleared during a run (Simulation.remove_wall,
add_wall, set_wall_motion, clear_wall_history), checked against closed-form motions."""
import math

import numpy as np
import pytest

import taichidem as td
from taichidem.io import save_checkpoint
from taichidem.geometry import MotionLinear, WallMesh, WallPlane

R = 1e-3                     # sphere radius [m]
G = 9.81
# a soft material keeps dt large (E = 10 MPa: dt ~ 3e-5 s); e = 0.1 lets a drop come to rest in a few bounces
MAT = td.Material("m", density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.1, friction=0.5)


def _scene(z0, *, plate=True, gravity=(0.0, 0.0, -G), vx=0.0):
    """One sphere at height z0 [m] over a plane z = 0 (name "plate"), in a 20 R box open below."""
    sc = td.Scene(bounds=([-10 * R, -10 * R, -30 * R], [10 * R, 10 * R, 10 * R]), gravity=gravity)
    sc.add_particles(positions=[[0.0, 0.0, z0]], radii=[R], material=MAT, velocities=[[vx, 0.0, 0.0]])
    if plate:
        sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="plate")
    return sc


def _sim(sc):
    return td.Simulation(sc, td.models.hertz_mindlin(), dt=2e-5)


def _z(sim):
    return float(sim.snapshot()["position"][0, 2])


def _rest_overlap():
    """Hertz static overlap of the sphere on the plane: m g = 4/3 E* sqrt(R) delta^1.5, E* of two equal
    materials E / (2 (1 - nu^2))."""
    m = 4 / 3 * math.pi * R ** 3 * MAT.density
    e_star = MAT.youngs_modulus / (2 * (1 - MAT.poisson_ratio ** 2))
    return (m * G / (4 / 3 * e_star * math.sqrt(R))) ** (2 / 3)


def test_removed_plate_lets_the_resting_sphere_fall_freely_and_checkpoints_keep_it_out(tmp_path):
    sim = _sim(_scene(R))
    sim.run(steps=600)                                  # settles on the plate (e = 0.1)
    d = _rest_overlap()
    assert abs((R - _z(sim)) - d) < 0.02 * d           # resting at the Hertz overlap (2 %: residual bounce)
    from taichidem.io import WriterHDF5, open_run
    writer = sim.add_operation(WriterHDF5(tmp_path / "run.h5", trigger=td.Every(steps=50)))
    sim.run(steps=50)
    snap = sim.snapshot()
    z0, v0, t0 = snap["position"][0, 2], snap["velocity"][0, 2], sim.time
    entry = sim.remove_wall("plate")
    assert entry.name == "plate" and sim.wall_names() == [] and "plate" not in sim.wall_reactions()
    assert sim.wall_changes[-1]["change"] == "removed"
    ck = tmp_path / "ck.h5"
    save_checkpoint(sim, ck)
    for _ in range(3):
        sim.run(steps=50)
        t = sim.time - t0
        # velocity Verlet is exact for a constant acceleration: only round-off (1e-15 m on 1e-3 m) remains.
        # A first half kick with the plate's force still in it would be off by g dt t / 2 ~ 1e-8 m here
        assert abs(_z(sim) - (z0 + v0 * t - 0.5 * G * t * t)) < 1e-14
    writer.close()
    run = open_run(tmp_path / "run.h5")
    (plate,) = run.walls
    assert np.isfinite(plate.t[0]).all() and np.isnan(plate.t[-1]).all()    # the frames after it went: no pose
    np.testing.assert_array_equal(plate.force[-1], 0.0)
    run.close()
    # a fresh simulation of the original scene (plate in it) restores the checkpoint without the plate
    other = _sim(_scene(R))
    assert other.wall_names() == ["plate"]
    other.restore(ck)
    assert other.wall_names() == []
    other.run(steps=150)
    assert _z(other) == _z(sim)                        # the same run, bit for bit


def test_plate_put_under_a_falling_sphere_stops_it():
    sim = _sim(_scene(1.5 * R, plate=False))
    sim.run(steps=20)
    with pytest.raises(ValueError, match="not a material of this simulation"):
        sim.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT.replace(name="other"))
    sim.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="plate")
    with pytest.raises(ValueError, match="'plate' exists already"):
        sim.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="plate")
    sim.run(until=0.04)             # 0.5 R of fall (10 ms), then bounces of e^2 = 1 % of the height
    d = _rest_overlap()
    v = sim.snapshot()["velocity"][0]
    assert abs((R - _z(sim)) - d) < 0.02 * d and np.linalg.norm(v) < 1e-3
    # the plate carries the sphere's weight
    F = sim.wall_reactions()["plate"][0]
    m = 4 / 3 * math.pi * R ** 3 * MAT.density
    assert abs(-F[2] - m * G) < 0.02 * m * G


def test_wall_at_rest_given_a_motion_later_moves_as_prescribed():
    sim = _sim(_scene(R))
    sim.run(steps=600)
    z_rest = _z(sim)
    with pytest.raises(KeyError, match=r"no wall named 'plat'; walls: \['plate'\]"):
        sim.set_wall_motion("plat", MotionLinear([0, 0, 1e-3]))
    with pytest.raises(TypeError, match="pose"):
        sim.set_wall_motion("plate", None)
    t0 = sim.time
    u = 2e-3                                           # lift speed [m/s]
    sim.set_wall_motion("plate", MotionLinear([0.0, 0.0, u], start_time=t0))
    sim.run(steps=500)
    t = sim.time - t0
    pose = sim.wall_pose("plate")
    np.testing.assert_allclose(pose["t"], [0.0, 0.0, u * t], rtol=1e-12, atol=0)
    np.testing.assert_array_equal(pose["v"], [0.0, 0.0, u])
    # the sphere rides on it: lifted by u t, give or take the change of its overlap (a 1 % oscillation)
    assert abs((_z(sim) - z_rest) - u * t) < 0.05 * _rest_overlap()


def test_cleared_wall_history_leaves_no_tangential_spring_at_the_next_step():
    # gravity tilted by atan(0.2) (below the friction angle, atan 0.5): the sphere rolls without
    # slipping, and the tangential spring holds the friction force 2/7 m g_x (a solid sphere)
    gx = 0.2 * G
    sim = _sim(_scene(R, gravity=(gx, 0.0, -G)))
    sim.run(steps=600)
    m = 4 / 3 * math.pi * R ** 3 * MAT.density
    st = sim.state_dict()
    sim.run(steps=1)
    kept = sim.wall_reactions()["plate"][0][0]
    assert abs(kept - 2 / 7 * m * gx) < 0.1 * 2 / 7 * m * gx      # 10 %: the spring still rings
    sim.load_state_dict(st)
    sim.clear_wall_history("plate")
    assert sim.wall_changes[-1]["change"] == "history_cleared"
    sim.run(steps=1)
    # a fresh spring: k_t |v_slip| dt from zero, with no slip while rolling: nothing left of 2/7 m g_x
    assert abs(sim.wall_reactions()["plate"][0][0]) < 1e-3 * m * gx
    with pytest.raises(KeyError, match="walls"):
        sim.clear_wall_history("nope")


@pytest.mark.slow               # three engines with a mesh wall compile (about 40 s each on a shared 2-core machine)
@pytest.mark.filterwarnings("ignore:WallMesh 'tile'. mesh is not watertight")
def test_mesh_tile_put_in_stops_the_sphere_and_a_far_wall_taken_out_changes_nothing():
    """A two-triangle tile (a WallMesh) put under a falling sphere holds it at the Hertz overlap; taking
    out a wall far below, which moves the tile to another index of the new engine (its candidate lists
    and reference pose follow it by name), leaves the run the same to the bit."""
    sc = _scene(1.2 * R, plate=False)
    sc.add_wall(WallPlane(origin=[0, 0, -20 * R], normal=[0, 0, 1]), material=MAT, name="floor")
    sim = _sim(sc)
    sim.run(steps=10)
    L = 5 * R
    tile = WallMesh([[-L, -L, 0], [L, -L, 0], [L, L, 0], [-L, L, 0]], [[0, 1, 2], [0, 2, 3]], name="tile")
    sim.add_wall(tile, material=MAT, name="tile")
    assert sim.wall_names() == ["floor", "tile"]
    sim.run(until=0.03)             # 0.2 R of fall (6 ms), then bounces of e^2 = 1 % of the height
    d = _rest_overlap()
    assert abs((R - _z(sim)) - d) < 0.02 * d
    st = sim.state_dict()
    sim.run(steps=100)
    ref = sim.snapshot()
    sim.load_state_dict(st)
    sim.remove_wall("floor")
    assert sim.wall_names() == ["tile"]
    sim.run(steps=100)
    got = sim.snapshot()
    for k in ("position", "velocity", "angular_velocity", "force"):
        np.testing.assert_array_equal(got[k], ref[k])
