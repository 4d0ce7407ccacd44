"""Mesh candidate capacity grows by itself (issue 23, part 3): fine CAD-like STL meshes run with the
default settings, nothing asks for a slot count, and a growth changes nothing in the physics.

A CAD export of a flat plate is a Delaunay-like triangulation with slivers and high-valence vertices,
so a sphere of the size of a few triangles has tens of triangles within its reach (radius + skin); a
roller of 20,000 facets has hundreds. The per-particle candidate storage starts at ``slots`` (16) and
grows (at least doubling) at the rebuild that needs more, rebuilding the candidates in that step from
the previous lists with their contact history."""
import math
import warnings

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

import taichidem as td
from taichidem.geometry import MotionLinear, WallCylinder, WallMesh, WallPlane
from taichidem.io import save_checkpoint

from helpers import faceted_roller

G = 9.81
RHO, E, NU = 7800.0, 2.1e9, 0.3                  # [kg/m^3], [Pa], [-] (sphere and plate alike)
E_STAR = 1 / (2 * (1 - NU ** 2) / E)              # [Pa]


def _mat(mu=0.5):
    return td.Material("steel", density=RHO, youngs_modulus=E, poisson_ratio=NU, restitution=0.5, friction=mu)


def _plate_stl(path, L_mm, n_points, seed, dense_from=None, n_dense=0):
    """A flat plate z = 0 of side ``L_mm`` [mm]: Delaunay triangulation of ``n_points`` random points
    plus 20 points per border edge (and ``n_dense`` more points in x > ``dense_from`` [mm]), written
    as a binary STL in mm. Returns the triangle count."""
    rng = np.random.default_rng(seed)
    pts = [rng.uniform(0, L_mm, (n_points, 2))]
    if n_dense:
        pts.append(np.c_[rng.uniform(dense_from, L_mm, n_dense), rng.uniform(0, L_mm, n_dense)])
    b = np.linspace(0, L_mm, 21)[:-1]
    z = np.zeros_like(b)
    pts.append(np.concatenate([np.c_[b, z], np.c_[L_mm + z, b], np.c_[L_mm - b, L_mm + z], np.c_[z, L_mm - b]]))
    P = np.vstack(pts)
    tri = Delaunay(P)
    trimesh.Trimesh(np.c_[P, np.zeros(len(P))], tri.simplices, process=False).export(path)
    return len(tri.simplices)


def _load_plate(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # an open plate is not watertight (a warning)
        return WallMesh.from_stl(path, units="mm", **kw)


def _sphere_on_plate(path, R, x0, v0, w0, L=20e-3, mu=0.5, **mesh_kw):
    mat = _mat(mu)
    sc = td.Scene(bounds=([0, 0, -1e-3], [L, L, 5e-3]))
    w = _load_plate(path, **mesh_kw)
    sc.add_wall(w, material=mat, name="plate")
    sc.add_particles(positions=[[x0[0], x0[1], R]], radii=R, material=mat, velocities=[v0],
                     angular_velocities=[w0])
    return td.Simulation(sc, td.models.hertz_mindlin()), w


def test_fine_cad_plate_runs_with_defaults_and_gives_the_hertz_rest_height(tmp_path):
    path = str(tmp_path / "plate_mm.stl")
    nt = _plate_stl(path, 20.0, 600, seed=0)
    assert nt >= 1200
    R = 0.5e-3                                      # a 1 mm sphere
    v = np.array([0.16, 0.10, 0.0])                 # rolling without slip: omega x (-R z) = -v
    sim, w = _sphere_on_plate(path, R, (5e-3, 5e-3), v.tolist(), [-v[1] / R, v[0] / R, 0.0])
    heights = []
    sim.add_operation(lambda s: heights.append(s.snapshot()["position"][0, 2]), td.Every(steps=500))
    sim.run(until=0.05)
    x = sim.snapshot()["position"][0]
    assert sim.n_particles == 1 and sim.n_removed == 0
    assert w.slots > 16 and w.n_grown >= 1         # the default 16 slots were too few: grown, not an error
    side = 20e-3 / math.sqrt(nt / 2)                # typical triangle size (two triangles per square)
    assert np.hypot(x[0] - 5e-3, x[1] - 5e-3) > 10 * side     # rolled across many triangles
    m = 4 / 3 * math.pi * R ** 3 * RHO
    delta = (3 * m * G / (4 * E_STAR * math.sqrt(R))) ** (2 / 3)   # Hertz rest overlap on a plane [m]
    # after 10 ms the drop from zero overlap has died out (period 2 pi sqrt(delta / 1.5 g) = 0.17 ms,
    # damping ratio 0.22 for e = 0.5: amplitude e^-130 of delta), so what is left is the contact count:
    # one face contact gives delta exactly; an edge or vertex contact counted twice (a shared edge, a
    # neighbour's face) would give 2^(2/3) - 1 = 59 % more, a dropped candidate a fall through the plate.
    # 0.3 % bounds that with room for the float32 STL coordinates (x, y only; z = 0 is exact)
    over = R - np.array(heights[20:])
    assert len(over) >= 70
    assert np.max(np.abs(over / delta - 1)) < 3e-3, (over.min() / delta - 1, over.max() / delta - 1)


def test_growth_during_a_run_keeps_the_tangential_history_bit_for_bit(tmp_path):
    """A sphere launched sliding (tangential spring loaded) on the coarse half of a plate rolls into
    its refined half: the storage grows there, in mid-run, and the trajectory is bit-identical to one
    with a storage large enough from the start. Checkpoints of either continue bit-for-bit in the
    other: a grown mesh's checkpoint (32 slots) loads into 256, and a 256-slot checkpoint makes the
    grown mesh grow again at the load."""
    path = str(tmp_path / "refined_mm.stl")
    nt = _plate_stl(path, 20.0, 40, seed=1, dense_from=10.0, n_dense=900)
    assert nt >= 1200
    R = 0.5e-3
    # launched sliding at 0.25 m/s without spin: it slides for 15 ms (to 5/7 of that speed, rolling),
    # and reaches the refined half (x > 10 mm) while still sliding, after ~13 ms
    args = (path, R, (7e-3, 10e-3), [0.25, 0.0, 0.0], [0.0, 0.0, 0.0])
    sim_g, w_g = _sphere_on_plate(*args)            # default slots=16
    sim_b, w_b = _sphere_on_plate(*args, slots=256)
    assert w_g.slots == 16 and w_g.n_grown == 0     # coarse part: few candidates, no growth at the start
    keys = ("position", "velocity", "angular_velocity", "force")

    def same(a, b):
        sa, sb = a.snapshot(), b.snapshot()
        return all(np.array_equal(sa[k], sb[k]) for k in keys)
    for sim in (sim_g, sim_b):
        sim.run(until=0.02)
    assert w_g.n_grown >= 1 and w_g.slots > 16 and w_b.n_grown == 0
    assert sim_g.snapshot()["position"][0, 0] > 10.5e-3          # on the refined half
    hist = w_g.hist.to_numpy()[0, : int(w_g.cnt.to_numpy()[0])]
    assert np.abs(hist).max() > 0                   # a live tangential history crossed the growth
    assert same(sim_g, sim_b)
    ck_g = save_checkpoint(sim_g, str(tmp_path / "grown.npz"))
    ck_b = save_checkpoint(sim_b, str(tmp_path / "wide.h5"))
    for sim in (sim_g, sim_b):
        sim.run(until=0.03)
    ref = sim_g.snapshot()
    K = w_g.slots
    sim_g.restore(ck_b)                             # 256 saved slots: grows at the load
    sim_b.restore(ck_g)                             # K saved slots into 256
    assert w_g.slots == 256 and w_g.n_grown >= 2 and w_b.slots == 256 and K < 256
    for sim in (sim_g, sim_b):
        assert sim.time < 0.03
        sim.run(until=0.03)
        s = sim.snapshot()
        assert all(np.array_equal(s[k], ref[k]) for k in keys)


def _roller_mesh(Rc, L, n, m):
    """A closed faceted roller, axis along y through the origin: ``n`` facets around, ``m`` rows along
    the length (2 n m side triangles) and fan caps; vertex columns at theta = 2 pi (i - 1/3) / n, so the
    front point (theta = 0, +x) is the centroid of a side triangle."""
    return faceted_roller(Rc, L, n, m, phase=-1 / 3)


def _pushed_spheres(kind):
    """Five spheres resting on a floor, struck head-on by a roller (axis along y at their centre height)
    translating at V: the mesh roller (20,200 triangles) or the exact analytic cylinder."""
    Rc, Lr, R, V = 4e-3, 16e-3, 0.25e-3, 0.05     # [m], [m], [m], [m/s]
    n, m = 100, 100
    h = Lr / m
    xc0 = -Rc - R - 0.1e-3                          # 0.1 mm clear of the spheres at the start
    glass = td.Material("glass", density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5,
                        friction=0.5)
    steel = td.Material("steel", density=7800.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5,
                        friction=0.5)
    sc = td.Scene(bounds=([-9e-3, -9e-3, -0.5e-3], [12e-3, 9e-3, 3e-3]))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=glass, name="floor")
    if kind == "mesh":
        mesh = _roller_mesh(Rc, Lr, n, m)
        assert len(mesh.faces) >= 20000 and mesh.is_watertight and mesh.volume > 0
        mesh.apply_translation([xc0, 0, R])
        wall = WallMesh.from_trimesh(mesh, name="roller")            # default slots
    else:
        wall = WallCylinder(center=[xc0, 0, R], axis=[0, 1, 0], radius=Rc, length=Lr)
    sc.add_wall(wall, material=steel, name="roller", motion=MotionLinear([V, 0, 0]))
    sc.set_pair(glass, steel, friction=0.0)        # a normal impact: the roller gives no spin
    # each sphere strikes a side triangle at its centroid (row j, a third of the row up)
    ys = -Lr / 2 + h * (np.array([25, 35, 45, 55, 65]) + 1 / 3)
    sc.add_particles(positions=np.c_[np.zeros(5), ys, np.full(5, R)], radii=R, material=glass)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    gaps, push = [], []

    def probe(s):
        x = s.snapshot()["position"]
        gaps.append(x[:, 0] - (xc0 + V * s.time) - Rc - R)         # clearance to the roller front [m]
        push.append(s.wall_reactions()["roller"][0][0])
    sim.add_operation(probe, td.Every(steps=10))
    sim.run(until=0.01)
    return sim, wall, np.array(gaps), np.array(push), V, R


def test_roller_of_20k_triangles_pushes_spheres_with_default_settings():
    """A roller of 20,200 facets (251 x 160 um triangles: a sphere has ~40 within its reach, radius +
    skin) translating at V = 0.05 m/s strikes five spheres resting on a floor. With the default
    settings: no error, the storage grows, no sphere is lost or let through, and each sphere ends
    rolling at the velocity of the same run with the exact analytic cylinder (and of the theory:
    the impulse (1 + e) m V, then sliding to rolling at 5/7 of that, 15/14 V)."""
    sim, wall, gaps, push, V, R = _pushed_spheres("mesh")
    assert sim.n_particles == 5 and sim.n_removed == 0
    assert wall.slots > 16 and wall.n_grown >= 1
    s = sim.snapshot()
    v, w = s["velocity"], s["angular_velocity"]
    # clearance to the circle never below -2 % of R (a missed candidate lets the roller through a sphere:
    # ~ -R): the Hertz impact overlap at 0.05 m/s, 1.9 um, plus the facet's set-back from the circle
    # where it is struck, 1.75 um, is 1.5 % of R
    assert gaps.min() > -0.02 * R, gaps.min()
    assert gaps.min() < -0.005 * R                  # ... and the contact did form
    assert np.all(gaps[-1] > 0)                     # rolling away ahead of the roller
    assert push.min() < 0                           # the spheres pushed back on the roller (along -x)
    assert np.allclose(w[:, 1] * R, v[:, 0], rtol=1e-3)             # rolling without slip
    ref, _, _, _, _, _ = _pushed_spheres("analytic")
    v_ref = ref.snapshot()["velocity"]
    # same within 0.3 % (measured 0.24 %): the struck facet lies 1.75 um behind the circle and its normal
    # is pi / 3n = 0.6 deg off the cylinder's radial one; a contact counted twice (what this catches,
    # besides a missed one) changes the result by several per cent
    assert np.allclose(v[:, 0], v_ref[:, 0], rtol=3e-3), (v[:, 0] / V, v_ref[:, 0] / V)
    # the theory within the 1.6 % by which the calibrated damping's restitution exceeds e = 0.5 here
    assert np.allclose(v[:, 0], 15 / 14 * V, rtol=0.02), v[:, 0] / V
    assert np.abs(v[:, 1:]).max() < 1e-6 * V
