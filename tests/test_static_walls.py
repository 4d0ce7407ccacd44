"""Walls at rest (added without a motion) take a compiled short cut: no pose transform, no wall velocity.

The short cut must give the same arithmetic as the general path with the identity pose, a wall's
tangential history must be cleared when its contact ends, and a wall declared at rest must not be moved
afterwards without a clear error."""
import numpy as np
import pytest

import taichidem as td
from taichidem.geometry import MotionLinear, WallBox, WallCylinder, WallPlane

R = 20e-6


def _mat():
    return td.Material("m", density=2500, youngs_modulus=5e8, poisson_ratio=0.3, restitution=0.5, friction=0.4)


def _scene(moving: bool):
    """Spheres thrown about in a box (6 faces) around a cylinder, above a tilted plane; with ``moving``
    every wall gets a motion of zero velocity, so its pose is the identity at every step."""
    mat = _mat()
    L = 0.6e-3
    sc = td.Scene(bounds=([0, 0, 0], [L, L, L]), gravity=(0, 0, -9.81))
    rng = np.random.default_rng(3)
    n = 160
    x = rng.uniform(3 * R, L - 3 * R, (n, 3))
    x = x[np.abs(np.hypot(x[:, 0] - 0.3e-3, x[:, 2] - 0.3e-3) - 0.08e-3) > 2 * R]   # not inside the cylinder
    keep = [0]
    for i in range(1, len(x)):                     # no initial overlaps
        if np.min(np.linalg.norm(x[keep] - x[i], axis=1)) > 2.2 * R:
            keep.append(i)
    x = x[keep]
    v = rng.normal(0, 2.0, x.shape)
    w = rng.normal(0, 2.0 / R, x.shape)
    sc.add_particles(positions=x, radii=R * rng.uniform(0.8, 1.2, len(x)), material=mat, velocities=v,
                     angular_velocities=w)
    def still():
        return MotionLinear([0.0, 0.0, 0.0]) if moving else None
    sc.add_wall(WallBox(lo=[0, 0, 0], hi=[L, L, L]), material=mat, motion=still(), name="box")
    sc.add_wall(WallCylinder(center=[0.3e-3, 0.3e-3, 0.3e-3], axis=[0, 1, 0], radius=0.08e-3), material=mat,
                motion=still(), name="post")
    sc.add_wall(WallPlane(origin=[0, 0, 0.1e-3], normal=[0.2, 0.1, 1.0]), material=mat, motion=still(),
                name="ramp")
    return sc


def test_walls_at_rest_match_the_general_path_to_the_bit(f64):
    out = {}
    for moving in (False, True):
        # spheres are placed without regard to the post and the ramp (some start inside them): the
        # comparison is of two code paths on the same violent start, so the guards are off
        sim = td.Simulation(_scene(moving), td.models.hertz_mindlin(), guards="off")
        assert sim.engine.wstatic == ((not moving),) * 3
        hits = 0
        for _ in range(250):
            sim.run(steps=20)
            hits += sum(int(np.any(f != 0)) for f, _ in sim.wall_reactions().values())
        # the walls were hit (the comparison is not vacuous)
        assert hits >= 50          # 149 of 750 wall-samples when written: well clear of 0
        out[moving] = (sim.snapshot(), sim.wall_reactions())
    (a, ra), (b, rb) = out[False], out[True]
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for name in ra:
        np.testing.assert_array_equal(ra[name][0], rb[name][0])
        np.testing.assert_array_equal(ra[name][1], rb[name][1])


def test_wall_history_is_cleared_when_the_contact_ends(f64):
    """An oblique bounce on a plane at rest builds a tangential spring; once the sphere has left, the
    wall history slot must be exactly zero (a later contact starts unloaded). Without normal damping the
    normal force stays positive up to separation, so the Coulomb limit leaves the spring loaded in the
    last step of contact: only the engine's clearing sets it to zero."""
    mat = _mat()
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]))
    sc.add_particles(positions=[[0.5e-3, 0.5e-3, 1.05 * R]], radii=R, material=mat,
                     velocities=[[0.05, 0.0, -0.2]])
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    M = td.models
    sim = td.Simulation(sc, M.ContactModel(normal=M.NormalHertz(), tangential=M.TangentialMindlin()))
    e = sim.engine
    seen = 0.0
    for _ in range(2000):
        sim.run(steps=2)
        seen = max(seen, float(np.abs(e.whist.to_numpy()[0, 0]).max()))
        if sim.snapshot()["position"][0, 2] > 1.05 * R:     # clear of the plane (the reach is 0)
            break
    assert seen > 1e-12                  # the spring was loaded during the contact [m]
    assert sim.snapshot()["velocity"][0, 2] > 0    # it has bounced and left
    assert np.all(e.whist.to_numpy()[0, 0] == 0.0)


def test_moving_a_wall_declared_at_rest_is_an_error(f64):
    mat = _mat()
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]))
    sc.add_particles(positions=[[0.5e-3, 0.5e-3, 2 * R]], radii=R, material=mat)
    entry = sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=1e-9)
    sim.run(steps=10)
    entry.motion = MotionLinear([0.0, 0.0, 0.1])
    with pytest.raises(ValueError, match="'floor'.*without a motion"):
        sim.run(steps=10)
