"""Velocity-free jumps of any prescribed motion (geometry.Motion.add_jump): exact poses after the jump,
and a plate that jumps up under a falling sphere in a running Simulation."""
import math

import numpy as np
import pytest

import taichidem as td
from taichidem.geometry import (MotionCompose, MotionLinear, MotionRotation, MotionSequence, MotionStatic,
                                WallPlane, rotation_matrix)
from taichidem.spreading import RecoaterMotion

TIMES = np.array([0.0, 0.1, 0.2, 0.25, 0.3, 0.7])     # [s]
D = np.array([1e-3, -2e-3, 5e-4])                       # [m]


def _motions():
    return {"static": MotionStatic(translation=[1e-3, 0.0, 0.0]),
            "linear": MotionLinear([0.1, 0.0, -0.05], start_time=0.05),
            "rotation": MotionRotation([0.0, 1.0, 0.0], [1e-3, 0.0, 2e-3], 30.0),
            "compose": MotionCompose(MotionLinear([0.1, 0.0, 0.0]), MotionRotation([0, 1, 0], [0, 0, 0], -20.0))}


@pytest.mark.parametrize("name", list(_motions()))
def test_a_jump_adds_its_displacement_from_its_time_on_and_nothing_else(name):
    m = _motions()[name]
    R0, t0, v0, w0 = m.poses(TIMES)
    m.add_jump(time=0.25, displacement=D)
    R1, t1, v1, w1 = m.poses(TIMES)
    after = TIMES >= 0.25
    # exact: the jump adds D to t (0 + 1.0 * D is D to the bit), rotation and velocities untouched
    np.testing.assert_array_equal(t1[~after], t0[~after])
    np.testing.assert_array_equal(t1[after], t0[after] + D)
    for a, b in ((R1, R0), (v1, v0), (w1, w0)):
        np.testing.assert_array_equal(a, b)
    p = m.pose(0.3)                                       # the scalar evaluation agrees
    np.testing.assert_array_equal(p.t, t1[4])
    m.add_jump(time=0.3, displacement=-D)                 # jumps add up: back where it was from 0.3 s on
    t2 = m.poses(TIMES)[1]
    # (the offsets are summed first, D + (-D) = 0 exactly, then added to t)
    np.testing.assert_array_equal(t2[TIMES >= 0.3], t0[TIMES >= 0.3])
    assert [tj for tj, _ in m.jumps] == [0.25, 0.3]


def test_a_jump_of_a_part_moves_with_the_composed_motion():
    # outer rotation about y by a fixed angle, inner at rest: t = R_a (t_b + D) + t_a
    ang = 0.3
    outer = MotionStatic(rotation=rotation_matrix([0, 1, 0], ang), translation=[0.0, 0.0, 1e-3])
    inner = MotionStatic()
    m = MotionCompose(outer, inner)
    inner.add_jump(time=0.1, displacement=D)
    t = m.poses(TIMES)[1]
    # one rotation of D plus a translation: round-off ~1e-19 m on 1e-3 m
    want = rotation_matrix([0, 1, 0], ang) @ D + [0, 0, 1e-3]
    np.testing.assert_allclose(t[TIMES >= 0.1], np.broadcast_to(want, (5, 3)), rtol=0, atol=1e-17)
    np.testing.assert_array_equal(t[TIMES < 0.1], np.broadcast_to([0.0, 0.0, 1e-3], (int((TIMES < 0.1).sum()), 3)))


def test_a_jump_of_a_sequence_segment_shifts_the_later_segments_too():
    seq = MotionSequence([(MotionLinear([0.01, 0, 0]), 0.2), (MotionLinear([0, 0, 0.01]), 0.4)])
    t0 = seq.poses(TIMES)[1]
    seq.motions[0].add_jump(time=0.1, displacement=D)    # local time of segment 0 = world time
    t1 = seq.poses(TIMES)[1]
    np.testing.assert_array_equal(t1[TIMES < 0.1], t0[TIMES < 0.1])
    # the start pose of segment 1 now includes D (sums of 1e-3 m terms: round-off ~1e-18 m)
    np.testing.assert_allclose(t1[TIMES >= 0.1], t0[TIMES >= 0.1] + D, rtol=0, atol=1e-17)


def test_recoater_motion_applies_each_jump_once():
    m = RecoaterMotion()
    m.add_jump(time=0.0, displacement=D)
    np.testing.assert_array_equal(m.pose(0.1).t, D)
    m.add_stroke(start=0.2, duration=0.1, velocity=[0.1, 0, 0])
    # (the stroke's 0.1 m/s x 0.1 s and the sum: round-off ~3e-18 m on 1e-2 m)
    np.testing.assert_allclose(m.pose(0.5).t, D + [0.01, 0, 0], rtol=0, atol=1e-17)


@pytest.mark.parametrize("kw, field, unit", [({"time": math.nan, "displacement": D}, "time", "[s]"),
                                             ({"time": 0.0, "displacement": [1.0, 2.0]}, "displacement", "[m]"),
                                             ({"time": 0.0, "displacement": [0, math.inf, 0]}, "displacement", "[m]")])
def test_bad_jumps_are_refused_naming_the_field(kw, field, unit):
    with pytest.raises((ValueError, TypeError)) as exc:
        MotionLinear([0.1, 0, 0]).add_jump(**kw)
    msg = str(exc.value)
    assert "MotionLinear.add_jump" in msg and field in msg and unit in msg


R = 1e-3                     # sphere radius [m]
G = 9.81
MAT = td.Material("m", density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.1, friction=0.5)


def test_a_plate_that_jumps_up_stops_the_falling_sphere_at_the_new_height():
    # a sphere falls from z = 3 R onto a plate at z = 0 that jumps to z = 1.5 R at t_j = 5 ms (step 250, inside
    # the second block of 128 poses); the sphere meets it at z = 2.5 R instead of R
    h, tj, dt, z0 = 1.5 * R, 5e-3, 2e-5, 3 * R
    sc = td.Scene(bounds=([-10 * R, -10 * R, -30 * R], [10 * R, 10 * R, 10 * R]), gravity=(0.0, 0.0, -G))
    sc.add_particles(positions=[[0.0, 0.0, z0]], radii=[R], material=MAT)
    plate = MotionStatic()
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, motion=plate, name="plate")
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=dt)
    plate.add_jump(time=tj, displacement=[0.0, 0.0, h])
    rec = []
    sim.add_operation(lambda s: rec.append((s.step, s.snapshot()["position"][0, 2], s.snapshot()["force"][0, 2],
                                            s.wall_pose("plate")["t"].copy())), td.Every(steps=1))
    sim.run(steps=600)
    steps = np.array([r[0] for r in rec])
    z = np.array([r[1] for r in rec])
    fz = np.array([r[2] for r in rec])
    tw = np.array([r[3] for r in rec])
    t = steps * dt
    # the pose: exactly 0 before the jump, exactly (0, 0, h) from the first step at or after t_j
    np.testing.assert_array_equal(tw[t < tj], 0.0)
    np.testing.assert_array_equal(tw[t >= tj], np.broadcast_to([0.0, 0.0, h], (int((t >= tj).sum()), 3)))
    # first step whose free-fall position touches the raised plate (gap z - h - R < 0), away from a
    # knife edge (the free-fall gap changes by ~1e-7 m per step there)
    free = z0 - 0.5 * G * t * t
    n_c = int(np.argmax(free - h - R < 0))
    assert free[n_c] - h - R < -1e-9 and free[n_c - 1] - h - R > 1e-9
    m = 4 / 3 * math.pi * R ** 3 * MAT.density
    # free fall until then: velocity Verlet is exact for a constant force (round-off 1e-15 m on 3e-3 m),
    # and the force is gravity alone (round-off of m g: 1e-16 relative)
    np.testing.assert_allclose(z[:n_c + 1], free[:n_c + 1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(fz[:n_c], -m * G, rtol=1e-12)
    assert fz[n_c] > -m * G * (1 - 1e-6)                    # the raised plate pushes from that step on
    # and it stays on the raised plate: the Hertz overlap of a 0.1 m/s impact is about 0.012 R
    assert z[n_c:].min() > h + R - 0.05 * R
