"""One touch of a sphere with a mesh gives one contact, however fine the tessellation (WallMesh's
one-contact-per-touch rule, module docstring of ``taichidem.geometry.mesh``).

Triangles smaller than the contact patch (radius about sqrt(R delta)) each see the sphere: on a finely
faceted curved surface several facets' planes are penetrated with the closest point in each facet's
face region, and summing those contacts made the wall several times too stiff (a sphere dropped on a
5000-section cylinder rebounded at a quarter of the analytic cylinder's speed). A contact is dropped
when a deeper one of the same mesh has a normal within the feature angle (20 deg) and a point within
one radius, or is a face contact whose plane holds its point; a genuine corner keeps one contact per
face."""
import math
import warnings

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

import taichidem as td
from taichidem.geometry import WallCylinder, WallMesh, WallPlane

from helpers import faceted_roller

RHO, E, NU = 7800.0, 2.1e9, 0.3                   # [kg/m^3], [Pa], [-] (sphere and wall alike)
E_STAR = 1 / (2 * (1 - NU ** 2) / E)               # [Pa]


def _mat(e=0.5, mu=0.5):
    return td.Material("steel", density=RHO, youngs_modulus=E, poisson_ratio=NU, restitution=e, friction=mu)


def _hertz(R, delta):
    """Hertz force [N] of a sphere of radius R [m] on a plane at overlap delta [m] (R* = R)."""
    return 4 / 3 * E_STAR * math.sqrt(R) * np.maximum(delta, 0.0) ** 1.5


def _mesh(tm, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")               # open plates are not watertight (a warning)
        return WallMesh.from_trimesh(tm, **kw)


def _cylinder_y(rho, L, sections):
    """trimesh's cylinder (``sections`` facets around, fan caps), axis along y. Built in mm and scaled
    to m: trimesh merges vertices closer than 1e-8, which collapses a fine cylinder built in metres."""
    c = trimesh.creation.cylinder(radius=rho * 1e3, height=L * 1e3, sections=sections)
    c.apply_scale(1e-3)
    c.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    assert len(c.faces) == 4 * sections
    return c


def _delaunay_plate(L, n_points, seed):
    """A flat plate z = 0, [0, L]^2 [m]: Delaunay triangulation of random points (slivers and
    high-valence vertices, like a CAD export) plus 40 points per border edge."""
    rng = np.random.default_rng(seed)
    b = np.linspace(0, L, 41)[:-1]
    z = np.zeros_like(b)
    P = np.vstack([rng.uniform(0, L, (n_points, 2)),
                   np.c_[b, z], np.c_[L + z, b], np.c_[L - b, L + z], np.c_[z, L - b]])
    tri = Delaunay(P)
    return trimesh.Trimesh(np.c_[P, np.zeros(len(P))], tri.simplices, process=False)


def _grid_roller(Rc, L, n, m):
    """A closed faceted roller, axis along y: ``n`` facets around, ``m`` rows along (2 n m side
    triangles: each facet of a row is a planar quad cut along a diagonal), fan caps."""
    return faceted_roller(Rc, L, n, m, phase=0.0)


def _closest_on_mesh(tm, p):
    """Closest point [m] of mesh ``tm`` to each point ``p`` and its distance (numpy, brute force over
    the triangles: the plane foot if inside the triangle, else the nearest point of the 3 edges)."""
    tri = np.asarray(tm.triangles)
    out_q, out_d = [], []
    for x in np.atleast_2d(p):
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1)[:, None]
        foot = x - np.einsum("ij,ij->i", x - a, n)[:, None] * n
        inside = np.ones(len(tri), bool)
        for u, v in ((a, b), (b, c), (c, a)):
            inside &= np.einsum("ij,ij->i", np.cross(v - u, foot - u), n) >= 0
        best = np.where(inside[:, None], foot, np.nan)
        dbest = np.where(inside, np.linalg.norm(x - foot, axis=1), np.inf)
        for u, v in ((a, b), (b, c), (c, a)):
            t = np.clip(np.einsum("ij,ij->i", x - u, v - u) / np.einsum("ij,ij->i", v - u, v - u), 0, 1)
            q = u + t[:, None] * (v - u)
            d = np.linalg.norm(x - q, axis=1)
            better = d < dbest
            best[better], dbest[better] = q[better], d[better]
        k = int(np.argmin(dbest))
        out_q.append(best[k])
        out_d.append(dbest[k])
    return np.array(out_q), np.array(out_d)


def _static_forces(walls, x, R, bounds):
    """Force [N] on each sphere starting at rest at ``x`` (spheres apart from each other) and the
    positions [m] where it was evaluated, after one step without gravity and with e = 1 (no damping):
    velocity Verlet evaluates the force after the step's drift, which moves a sphere by dt^2 F / 2m
    (17 nm here, 1 % of the overlap: the expected forces are computed at those positions)."""
    mat = _mat(e=1.0)
    sc = td.Scene(bounds=bounds, gravity=(0.0, 0.0, 0.0))
    for k, w in enumerate(walls):
        sc.add_wall(w, material=mat, name=f"w{k}")
    sc.add_particles(positions=x, radii=R, material=mat)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    sim.run(steps=1)
    snap = sim.snapshot()
    return snap["force"], snap["position"]


def test_drop_on_a_finely_faceted_cylinder_matches_the_analytic_cylinder():
    """A sphere (R = 0.25 mm) dropped head-on at 0.5 m/s on trimesh's cylinder of 5000 sections
    (rho = 2 mm: facets 2.5 um wide, against a contact patch of radius sqrt(R delta) = 20 um, so ~16
    facets are penetrated with their closest points in their face regions) and, in the same
    simulation, on the analytic WallCylinder. Measured: rebound 0.4949 V and peak overlap 1.598 um on
    both (before the rule: 0.126 V and 0.36 um, the sum of ~16 facet contacts). Tolerance 1 %: the
    kept facet's plane lies at most rho (1 - cos(pi/5000)) = 0.4 nm inside the circle (2.5e-4 of
    the overlap) and its normal within pi/5000 of the radial one; R* = R on both (the analytic wall
    is a plane locally too)."""
    rho, L, R, V = 2e-3, 2e-3, 0.25e-3, 0.5
    mat = _mat()
    sc = td.Scene(bounds=([-3e-3, -2e-3, -3e-3], [3e-3, 8e-3, 4e-3]), gravity=(0.0, 0.0, 0.0))
    sc.add_wall(_mesh(_cylinder_y(rho, L, 5000), name="mesh"), material=mat, name="mesh")
    sc.add_wall(WallCylinder(center=[0, 5e-3, 0], axis=[0, 1, 0], radius=rho, length=L), material=mat, name="cyl")
    z0 = rho + R + 2e-6
    sc.add_particles(positions=[[0, 0, z0], [0, 5e-3, z0]], radii=R, material=mat, velocities=[[0, 0, -V]] * 2)
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    zmin = np.full(2, np.inf)

    def probe(s):
        zmin[:] = np.minimum(zmin, s.snapshot()["position"][:, 2])
    sim.add_operation(probe, td.Every(steps=1))
    sim.run(until=40e-6)                            # the impact lasts ~12 us
    v = sim.snapshot()["velocity"][:, 2]
    peak = rho + R - zmin
    assert v[1] > 0.45 * V and peak[1] > 1e-6      # the analytic reference bounced (e = 0.5)
    assert v[0] == pytest.approx(v[1], rel=0.01), (v / V)
    assert peak[0] == pytest.approx(peak[1], rel=0.01), peak


def test_sphere_across_a_fine_delaunay_plate_feels_one_contact():
    """Spheres (R = 0.25 mm) at an overlap of 2 um on a 2.4 mm Delaunay plate of ~58,000 triangles
    (~14 um: a contact patch of radius sqrt(R delta) = 22 um covers ~15 triangles), at 16 points
    of a 4 x 4 grid of spacing 0.55 mm (apart from each other), at random positions relative to the
    triangles: the force equals the analytic plane's to 1 % (measured: exactly, the one contact is
    the face contact along the plate's normal; before this rule up to 11.7 times it, every triangle
    around the one under the sphere giving its nearest edge point), and Hertz's to 3 % (the step's
    drift, 17 nm of the 2 um overlap, lowers both by 1.3 %)."""
    L, R, delta = 2.4e-3, 0.25e-3, 2e-6
    plate = _delaunay_plate(L, 28800, seed=3)
    assert len(plate.faces) > 50000
    g = 0.375e-3 + 0.55e-3 * np.arange(4)
    X, Y = np.meshgrid(g, g + 0.013e-3, indexing="ij")
    x = np.c_[X.ravel(), Y.ravel(), np.full(X.size, R - delta)]
    bounds = ([0, 0, -0.5e-3], [L, L, 1e-3])
    F, xe = _static_forces([_mesh(plate, name="plate")], x, R, bounds)
    Fp, _xp = _static_forces([WallPlane(origin=[0, 0, 0], normal=[0, 0, 1])], x, R, bounds)
    assert np.allclose(F[:, :2], 0.0, atol=1e-6 * _hertz(R, delta))
    assert np.allclose(F[:, 2], Fp[:, 2], rtol=0.01), F[:, 2] / Fp[:, 2]
    assert np.allclose(F[:, 2], _hertz(R, delta), rtol=0.03)      # ... which is Hertz's, less the drift



def test_rolling_sphere_keeps_its_tangential_history_from_triangle_to_triangle():
    """A sphere rolling at 2 cm/s down a fine Delaunay plate (gravity tilted by 0.3 rad; ~14 um
    triangles: the kept contact moves on to the next triangle several times in 1.5 ms) holds its
    stick spring (the static friction 2/7 m g sin 0.3 of rolling) at every step exactly as on
    the analytic plane: the new triangle's contact takes over the history of the one it replaces
    (which is dropped, or leaves reach, in the same step). With the hand-over disabled the sampled
    spring falls to zero at triangle changes and overshoots while it reloads (measured: ratio 0 to
    1.33), so the bound of 1e-6 is far from the failure; the motion itself is nearly insensitive (the
    spring reloads in a few steps: 3e-6 of the position), hence the check on the history."""
    L, R = 2.4e-3, 0.25e-3
    plate = _delaunay_plate(L, 28800, seed=3)

    def roll(wall, spring):
        mat = _mat(mu=0.3)
        sc = td.Scene(bounds=([0, 0, -0.5e-3], [L, L, 1e-3]),
                      gravity=(9.81 * math.sin(0.3), 0.0, -9.81 * math.cos(0.3)))
        sc.add_wall(wall, material=mat, name="plate")
        sc.add_particles(positions=[[0.3e-3, 0.5e-3, R]], radii=R, material=mat, velocities=[[0.02, 0, 0]],
                         angular_velocities=[[0, 0.02 / R, 0]])          # rolling: omega x (-R z) = -v
        sim = td.Simulation(sc, td.models.hertz_mindlin())
        sim.run(until=0.001)                          # the drop from zero overlap has died out
        out = []
        sim.add_operation(lambda s: out.append(spring(s)), td.Every(steps=1))
        sim.run(until=0.0025)
        return np.array(out), sim.snapshot()
    w = _mesh(plate, name="plate")
    hm, a = roll(w, lambda s: np.abs(w.hist.to_numpy()[0]).sum(axis=1))
    hp, b = roll(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]),
                 lambda s: np.abs(s.engine.whist.to_numpy()[0]).sum())
    assert b["position"][0, 0] - 0.3e-3 > 3 * L / math.sqrt(len(plate.faces) / 2)        # ~4 triangles
    assert np.all(hp > 0)
    assert np.all(np.count_nonzero(hm, axis=1) == 1)                   # one contact holds a history
    assert np.allclose(hm.max(axis=1), hp, rtol=1e-6, atol=0.0), (hm.max(axis=1) / hp).min()   # ~2e-10 m
    assert a["position"][0, 0] == pytest.approx(b["position"][0, 0], rel=1e-6)


def test_sphere_across_the_convex_edges_of_a_faceted_roller_feels_one_contact():
    """A 100 x 100 grid roller (rho = 4 mm: facets 251 um around, rows 160 um long, 3.6 deg between
    neighbouring facets): spheres (R = 0.25 mm) at 24 points near the convex edges between facets
    and near the row lines (within 40 um of both, inside the contact patch of radius 22 um or just
    beyond: where a neighbouring triangle's contact used to be counted too). The force is the Hertz
    force of the overlap with the mesh (R minus the exact distance to the mesh, by brute force) to 1 %
    (measured: 1e-6; a second contact adds up to as much again), along the normal from that closest
    point; and it is at most the analytic cylinder's, by the faceting error only (the vertices lie on
    the circle, so the mesh lies inside it, up to rho (1 - cos(pi/100)) = 2 um mid-facet)."""
    Rc, Lr, R, d0 = 4e-3, 16e-3, 0.25e-3, 3e-6
    roller = _grid_roller(Rc, Lr, 100, 100)
    rng = np.random.default_rng(7)
    k = np.arange(24)
    th = 2 * np.pi * (5 * k) / 100 + rng.uniform(-1, 1, 24) * 40e-6 / Rc      # near the facet edges
    y = -Lr / 2 + 160e-6 * (20 + 2 * k) + rng.uniform(-40e-6, 40e-6, 24)        # near the row lines
    r = Rc + R - d0
    x = np.c_[r * np.cos(th), y, r * np.sin(th)]
    bounds = ([-5e-3, -9e-3, -5e-3], [5e-3, 9e-3, 5e-3])
    F, xe = _static_forces([_mesh(roller, name="roller")], x, R, bounds)
    q, dist = _closest_on_mesh(roller, xe)
    delta = R - dist
    assert np.all(delta > 0.5e-6)
    fn = np.linalg.norm(F, axis=1)
    assert np.allclose(fn, _hertz(R, delta), rtol=0.01), fn / _hertz(R, delta)
    n = (xe - q) / dist[:, None]
    assert np.all(np.einsum("ij,ij->i", F, n) > 0.9999 * fn)
    Fa, xa = _static_forces([WallCylinder(center=[0, 0, 0], axis=[0, 1, 0], radius=Rc, length=Lr)], x, R, bounds)
    # the overlap with the inscribed mesh is the circle's d0 = 3 um less the set-back, at most 1.06 um
    # within 0.01 rad of a vertex: ratio in [(1.94 / 3)^1.5, 1] = [0.52, 1] (a double count: up to 2),
    # and 1 % for the drifts of the step (17 nm, proportional to each force)
    ratio = fn / np.linalg.norm(Fa, axis=1)
    assert np.all((ratio > 0.5) & (ratio < 1.01)), (ratio.min(), ratio.max())


def test_sphere_in_a_right_angle_corner_keeps_both_contacts():
    """A genuine edge: an L-shaped mesh (a floor z = 0 and a wall x = 0 meeting at a 90 deg edge, both
    finely triangulated) and a sphere pressed into the corner, overlapping each plate by a different
    amount. Its force is the sum of the two plane contacts (to 1e-6: each is the face contact of its
    plate), not the deeper one alone: normals 90 deg apart are separate touches."""
    R = 0.25e-3
    n = 40                                            # 40 x 40 quads of 25 um on each 1 mm plate
    g = np.linspace(0, 1e-3, n + 1)
    U, W = np.meshgrid(g, g, indexing="ij")
    floor = np.c_[U.ravel(), W.ravel(), np.zeros(U.size)]           # (x, y, 0)
    wall = np.c_[np.zeros(U.size), W.ravel(), U.ravel()]             # (0, y, z)
    F = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
            F += [[a, b, c], [a, c, d]]
    F = np.array(F)
    L = trimesh.Trimesh(np.vstack([floor, wall]), np.vstack([F, F + len(floor)]), process=False)
    d_floor, d_wall = 2e-6, 3.5e-6
    x = np.array([[R - d_wall, 0.5e-3, R - d_floor]])
    bounds = ([-0.5e-3, 0, -0.5e-3], [1e-3, 1e-3, 1e-3])
    Fm, xe = _static_forces([_mesh(L, name="L")], x, R, bounds)
    Fp, _xp = _static_forces([WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]),
                              WallPlane(origin=[0, 0, 0], normal=[1, 0, 0])], x, R, bounds)
    # the sum of the two analytic plane contacts, to 1e-6 (the same face contacts; the mesh adds up
    # the two in another order): the deeper contact alone would miss the floor's 0.066 N (43 %)
    assert Fp[0, 0] > 2 * Fp[0, 2] > 0 and Fp[0, 1] == 0
    assert np.allclose(Fm[0], Fp[0], rtol=1e-6, atol=1e-9 * Fp[0, 0]), (Fm[0], Fp[0])


def test_feature_angle_is_validated():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    with pytest.raises(ValueError, match="feature_angle"):
        WallMesh(v, [[0, 1, 2]], feature_angle=95.0)
