"""The rebuild trigger's bound on mesh-wall motion (Simulation._mesh_motion) against the exact largest
vertex displacement, for a roller mesh in world coordinates rotating about its own axis far from the
origin (the case where a bound taken about the body origin overestimated the motion 4-5x and forced
too many neighbour rebuilds)."""
import numpy as np
import pytest
import trimesh

import taichidem as td
from taichidem.geometry import WallMesh
from taichidem.geometry.motion import MotionRotation


def test_mesh_motion_bound_is_safe_and_tight_for_an_off_origin_roller():
    c = np.array([5e-3, 0.0, 2e-3])                  # [m] roller axis 5.4 mm from the origin
    rad, length = 1.5e-3, 1.0e-3
    cyl = trimesh.creation.cylinder(radius=rad, height=length, sections=64)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))   # axis along y
    cyl.apply_translation(c)
    mat = td.Material("m", density=2500.0, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5,
                      friction=0.5)
    sc = td.Scene(bounds=([0, -1e-3, 0], [8e-3, 1e-3, 4e-3]), periodic=(False, True, False), gravity=(0, 0, 0))
    sc.add_particles(positions=[[1e-3, 0, 0.2e-3]], radii=[30e-6], material=mat)
    w = 100.0                                        # [rad/s]
    sc.add_wall(WallMesh.from_trimesh(cyl), material=mat, name="roller",
                motion=MotionRotation(axis=[0, 1, 0], center=c, angular_velocity=w))
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=1e-7)
    v = np.asarray(cyl.vertices)
    for steps in (1, 10, 100):
        sim.run(steps=steps)
        R, t = sim._pose_at(0)
        R0, t0 = sim._mesh_ref[0]
        exact = float(np.linalg.norm(v @ (R - R0).T + (t - t0), axis=1).max())
        bound = sim._mesh_motion()
        # safe: never below the true motion; tight: the bounding sphere of the roller (radius
        # sqrt(rad^2 + (length/2)^2) = 1.054 rad) about its own centre, plus round-off
        assert exact <= bound * (1 + 1e-9), (steps, exact, bound)
        assert bound <= 1.1 * exact, (steps, exact, bound)
        old = float(np.linalg.norm(t - t0) + np.linalg.norm(R - R0, 2) * np.linalg.norm(v, axis=1).max())
        assert old > 3.0 * exact                     # what the origin-based bound gave (4-5x)


def test_rotation_change_norm_closed_form_bounds_the_spectral_norm():
    """sqrt(3 - tr(R R0^T)) against the SVD norm |R - R0|_2 for random rotations from 1e-9 to 3 rad:
    never below it, and above it by at most ~1.2e-7 (the guard sqrt(1e-14 + trace round-off); ~1e-7 x the mesh
    radius in the displacement bound, far below any skin) plus 1e-9 relative (round-off)."""
    from scipy.spatial.transform import Rotation
    from taichidem.wall_poses import _rotation_change_norm
    rng = np.random.default_rng(0)
    for _ in range(500):
        R0 = Rotation.random(random_state=rng).as_matrix()
        th = 10 ** rng.uniform(-9, 0.5)
        ax = rng.normal(size=3)
        R = Rotation.from_rotvec(th * ax / np.linalg.norm(ax)).as_matrix() @ R0
        exact = np.linalg.norm(R - R0, 2)
        got = _rotation_change_norm(R, R0)
        assert got >= exact
        assert got - exact <= 1.2e-7 + 1e-9 * exact     # sqrt(1e-14 + trace round-off ~1e-15)
    S = np.diag([1.0, 1.0, 1.5])                       # not a rotation: the exact norm
    assert _rotation_change_norm(S, np.eye(3)) == pytest.approx(0.5, rel=1e-12)
