"""Walls: meshes against planes, edge/vertex contacts, rollers, moving blades, STL round trips."""
import math

import numpy as np
import pytest
import trimesh

import taichidem as td
from taichidem.geometry import (WallBox, WallCylinder, WallMesh, WallPlane, MotionLinear, MotionRotation, builders)

R = 50e-6


def _mat(e=0.5, mu=0.5, name="s"):
    return td.Material(name, density=7800, youngs_modulus=2.1e9, poisson_ratio=0.3, restitution=e, friction=mu)


def grid_mesh(L, n, z=0.0):
    xs = np.linspace(0, L, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
    F = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            F += [[a, a + n + 1, a + 1], [a + 1, a + n + 1, a + n + 2]]
    return V, np.array(F)


def _rolling_run(kind):
    mat = _mat()
    sc = td.Scene(bounds=([0, 0, -1e-4], [1e-3, 1e-3, 1e-3]))
    if kind == "plane":
        sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    else:
        with pytest.warns(UserWarning, match="watertight"):
            wall = WallMesh(*grid_mesh(1e-3, 10))
        sc.add_wall(wall, material=mat, name="floor")
    # rolls along the diagonal so it crosses edges and vertices of the 100 µm triangles
    sc.add_particles(positions=[[0.1e-3, 0.1e-3, R]], radii=R, material=mat, velocities=[[0.3, 0.3, 0]],
                     angular_velocities=[[-0.3 / R, 0.3 / R, 0]])
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    fz, pos = [], []
    sim.add_operation(lambda s: (fz.append(s.wall_reactions()["floor"][0][2]), pos.append(s.snapshot()["position"][0])),
                      td.Every(steps=20))
    sim.run(steps=12000)
    return np.array(fz), np.array(pos)


def test_flat_mesh_equals_plane():
    fz_p, x_p = _rolling_run("plane")
    fz_m, x_m = _rolling_run("mesh")
    assert x_m[-1, 0] - x_m[0, 0] > 0.3e-3          # crossed several triangles
    weight = 4 / 3 * math.pi * R ** 3 * 7800 * 9.81
    # same rest overlap and the same force all along: exactly one contact, no jump at edges/vertices
    assert np.max(np.abs(fz_m - fz_p)) < 1e-6 * weight
    assert np.max(np.abs(x_m - x_p)) < 1e-9


@pytest.mark.parametrize("feature", ["edge", "vertex"])
def test_edge_and_vertex_contact_is_hertzian(feature):
    box = trimesh.creation.box(extents=[0.4e-3, 0.4e-3, 0.4e-3])   # centred at 0; edges at ±0.2 mm
    mat = _mat(e=1.0, mu=0.0)
    sc = td.Scene(bounds=([-1e-3] * 3, [1e-3] * 3), gravity=(0, 0, 0))
    sc.add_wall(WallMesh.from_trimesh(box), material=mat, name="cube")
    delta = 1e-6
    if feature == "edge":
        d = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
        corner = np.array([0.2e-3, 0.0, 0.2e-3])
    else:
        d = np.ones(3) / math.sqrt(3)
        corner = np.array([0.2e-3] * 3)
    sc.add_particles(positions=[corner + (R - delta) * d], radii=R, material=mat)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    f = sim.snapshot()["force"][0]
    E = 1 / (2 * (1 - 0.3 ** 2) / 2.1e9)
    f_ref = 4 / 3 * E * math.sqrt(R) * delta ** 1.5
    # one contact (the shared edge/vertex point counted once), along the analytic normal
    assert np.linalg.norm(f) == pytest.approx(f_ref, rel=1e-9)
    assert np.allclose(f / np.linalg.norm(f), d, atol=1e-9)


def _roller_run(kind):
    Rc, omega = 1e-3, -10.0          # rotation about +y; top surface moves along -x... sign checked below
    mat = _mat(e=0.5, mu=0.5)
    sc = td.Scene(bounds=([-2e-3, -0.5e-3, -2e-3], [2e-3, 0.5e-3, 2e-3]), periodic=(False, True, False))
    motion = MotionRotation(axis=[0, 1, 0], center=[0, 0, 0], angular_velocity=omega)
    if kind == "analytic":
        wall = WallCylinder(center=[0, 0, 0], axis=[0, 1, 0], radius=Rc, length=math.inf)
    else:
        m = builders.roller_mesh(diameter=2 * Rc, length=0.98e-3, segments=720)
        # facets 8.7 µm wide; the sphere's candidates lie within R + skin = 100 µm of its centre (the
        # default skin is R here): a 174 µm strip of the surface, ~40 triangles
        wall = WallMesh.from_trimesh(m, slots=64)
    sc.add_wall(wall, material=mat, motion=motion, name="roller")
    sc.add_particles(positions=[[0, 0, Rc + R]], radii=R, material=mat)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    sim.run(until=2e-3)
    return sim.snapshot()


def test_roller_drags_particle_with_its_surface():
    s_a = _roller_run("analytic")
    s_m = _roller_run("mesh")
    omega, Rc = -10.0, 1e-3
    for s in (s_a, s_m):
        x, v, w = s["position"][0], s["velocity"][0], s["angular_velocity"][0]
        n = x / np.linalg.norm(x)
        surf = np.cross([0, omega, 0], x - R * n)      # roller surface velocity at the contact point
        cp = v + np.cross(w, -R * n)                    # sphere's contact-point velocity
        assert np.linalg.norm(surf) > 5e-3
        # no slip after 2 ms: friction has brought the contact point to the surface velocity
        assert np.linalg.norm(cp - surf) < 2e-3 * np.linalg.norm(surf)
    # the mesh (720 facets, sagitta Rc(1-cos(π/720)) ≈ 9.5 nm) agrees with the exact cylinder
    sag = Rc * (1 - math.cos(math.pi / 720))
    assert np.linalg.norm(s_m["position"][0] - s_a["position"][0]) < 50 * sag
    assert np.linalg.norm(s_m["velocity"][0] - s_a["velocity"][0]) < 2e-2 * np.linalg.norm(s_a["velocity"][0])


def test_moving_blade_impulse_equals_momentum_change():
    V = 0.05
    mat = _mat(e=0.5, mu=0.0)
    sc = td.Scene(bounds=([-1e-3, -1e-3, -1e-3], [3e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    blade = WallBox(lo=[-0.2e-3, -0.5e-3, -0.5e-3], hi=[0.0, 0.5e-3, 0.5e-3], inside=False)
    sc.add_wall(blade, material=mat, motion=MotionLinear([V, 0, 0]), name="blade")
    x0 = np.array([[R + 2e-6, 0, z] for z in (-2 * R, 0.0, 2 * R)])     # a column of three spheres
    sc.add_particles(positions=x0, radii=R, material=mat)
    sim = td.Simulation(sc, td.models.hertz_mindlin(), impact_velocity=V)
    imp = np.zeros(3)
    vmax_overlap = []

    def op(s):
        nonlocal imp
        imp += s.wall_reactions()["blade"][0] * s.dt
        snap = s.snapshot()
        ov = R - (snap["position"][:, 0] - s.wall_pose("blade")["t"][0])
        vmax_overlap.append((ov[1], snap["velocity"][1, 0]))

    sim.add_operation(op, td.Every(steps=1))
    sim.run(until=0.3e-3)       # first touch after 40 µs, contact of a few µs, then free flight
    s = sim.snapshot()
    p = (s["mass"][:, None] * s["velocity"]).sum(0)
    # Newton's third law through the wall reaction (the sign: force of particles on the wall)
    assert np.allclose(-imp, p, rtol=1e-6, atol=1e-12 * np.abs(p).max())
    ov = np.array(vmax_overlap)
    k = int(np.argmax(ov[:, 0]))
    assert ov[k, 0] > 0
    # at the deepest overlap the particle moves with the blade
    assert ov[k, 1] == pytest.approx(V, rel=2e-2)
    # and it leaves at (1 + e) V as after an impact with an infinitely heavy wall
    assert s["velocity"][1, 0] == pytest.approx(1.5 * V, rel=1e-2)


def test_stl_round_trip_and_errors(tmp_path):
    blade = builders.blade_mesh(thickness=0.5e-3, height=2e-3, width=1e-3)
    path = tmp_path / "blade.stl"
    builders.export_stl(blade, str(path), units="mm")
    w = WallMesh.from_stl(str(path), units="mm")
    # STL stores float32 mm (1e-7 relative) and one vertex triple per face: compare the triangles
    tri_in = np.asarray(blade.vertices)[np.asarray(blade.faces)]
    tri_out = w.vertices[w.faces]
    assert tri_out.shape == tri_in.shape
    assert np.allclose(tri_out, tri_in, atol=1e-9)
    with pytest.raises(ValueError, match="units"):
        WallMesh.from_stl(str(path), units="furlong")
    with pytest.raises(TypeError):
        WallMesh.from_stl(str(path))
    with pytest.raises(FileNotFoundError):
        WallMesh.from_stl(str(tmp_path / "missing.stl"), units="mm")
    with pytest.raises(ValueError, match="degenerate"):
        WallMesh([[0, 0, 0], [1e-3, 0, 0], [2e-3, 0, 0]], [[0, 1, 2]])
    with pytest.raises(ValueError, match="empty"):
        WallMesh(np.zeros((3, 3)), np.zeros((0, 3), int))
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"\0" * 80 + (0).to_bytes(4, "little"))
    with pytest.raises(ValueError):
        WallMesh.from_stl(str(empty), units="mm")


def test_elastic_bounce_on_tilted_mesh_conserves_energy():
    tilt = math.radians(20)
    n = np.array([math.sin(tilt), 0, math.cos(tilt)])
    Rm = trimesh.geometry.align_vectors([0, 0, 1], n)[:3, :3]
    V, F = grid_mesh(2e-3, 12)
    V = (V - [1e-3, 1e-3, 0]) @ Rm.T
    res = []
    for kind in ("plane", "mesh"):
        # softened (E = 21 MPa) so that the fall, the impact and the rebound take ~2e4 steps
        mat = td.Material("soft", density=7800, youngs_modulus=2.1e7, poisson_ratio=0.3, restitution=1.0, friction=0.0)
        sc = td.Scene(bounds=([-1.5e-3] * 3, [1.5e-3] * 3))
        if kind == "plane":
            sc.add_wall(WallPlane(origin=[0, 0, 0], normal=n), material=mat)
        else:
            with pytest.warns(UserWarning):
                sc.add_wall(WallMesh(V, F), material=mat)
        sc.add_particles(positions=[[0, 0, 0.15e-3]], radii=R, material=mat)
        sim = td.Simulation(sc, td.models.hertz_mindlin())
        sim.run(until=0.008)          # falls ~0.1 mm (4.5 ms), bounces and rises again
        s = sim.snapshot()
        m = s["mass"][0]
        e_tot = 0.5 * m * np.sum(s["velocity"][0] ** 2) + m * 9.81 * s["position"][0, 2]
        res.append((e_tot, s["position"][0]))
    e0 = 4 / 3 * math.pi * R ** 3 * 7800 * 9.81 * 0.15e-3
    for e_tot, _ in res:
        # symplectic Verlet at the automatic dt (~20 steps per contact): a bounded energy error of order
        # (dt/t_c)² ≈ 2e-3 times a constant below one (measured 2e-4)
        assert abs(e_tot / e0 - 1) < 1e-3
    assert abs(res[0][0] - res[1][0]) < 1e-6 * e0
