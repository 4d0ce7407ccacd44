"""Direct check for the roller spreading scene of bench_spreading_liggghts: every particle whose centre is
within its radius of the roller mesh has the closest triangle (or one sharing a vertex) in its candidate
list, i.e. no contact is missed between neighbour rebuilds. Usage: python benchmarks/check_mesh_contacts.py
[steps=4000] [every=10]. Needs the cached heap (bench_spreading_liggghts prepare). Units: SI."""
import sys, os, time
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import numpy as np, trimesh
import bench_spreading_liggghts as bs
import taichidem as td
from taichidem.spreading import RecoaterMotion
td.init(arch="cpu", precision="f64", cpu_threads=1)
size = bs._size("full")
x, r = bs.load_heap(size)
geo = bs.geometry("roller", size)
steps = geo["steps"]
mat = bs._material(td, surface_energy=0.0)
sc = td.Scene(bounds=(geo["lo"], geo["hi"]), periodic=(False, True, False), gravity=(0, 0, -bs.G))
sc.add_particles(positions=x, radii=r, material=mat)
sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="plate")
stl = os.path.join(bs.CACHE, f"spread_roller_{size['name']}.stl")
mesh = td.geometry.WallMesh.from_stl(stl, units="m", slots=32, name="roller")
motion = RecoaterMotion(center=geo["center"], axis=(0.0, 1.0, 0.0))
motion.add_stroke(start=0.0, duration=(steps + 10) * bs.DT, velocity=[bs.SPEED, 0.0, 0.0], spin=bs.ROLLER_OMEGA)
sc.add_wall(mesh, material=mat, motion=motion, name="roller")
sim = td.Simulation(sc, bs._model(td, "plain"), dt=bs.DT, skin=bs.SKIN)
tm = trimesh.load(stl)
V0 = np.asarray(tm.vertices, float); F = np.asarray(tm.faces)
msh = sim.engine.meshes[0]
nmax = int(sys.argv[1]) if len(sys.argv) > 1 else 4000
every = int(sys.argv[2]) if len(sys.argv) > 2 else 10
missed = checked = contacts = 0
t0 = time.perf_counter()
while sim.step < nmax:
    sim.run(steps=every)
    pose = sim.wall_pose("roller")
    Vw = V0 @ pose["R"].T + pose["t"]
    e = sim.engine; n = sim.n_particles
    xs = e.x.to_numpy()[:n]; rs = e.r.to_numpy()[:n]

    # candidates near the roller: distance to the moving axis within R_roller +- r
    axis_pt = Vw.mean(axis=0)
    dxz = np.hypot(xs[:, 0] - axis_pt[0], xs[:, 2] - axis_pt[2])
    Rr = np.hypot(Vw[:, 0] - axis_pt[0], Vw[:, 2] - axis_pt[2]).max()
    near = np.nonzero(np.abs(dxz - Rr) < rs + 5e-6)[0]
    if len(near) == 0:
        continue
    T = Vw[F]                                    # (nt, 3, 3)
    P = xs[near]
    m, nt = len(P), len(F)
    qq = trimesh.triangles.closest_point(np.repeat(T[None], m, 0).reshape(-1, 3, 3), np.repeat(P, nt, 0))
    dd = np.linalg.norm(qq - np.repeat(P, nt, 0), axis=1).reshape(m, nt)
    tri = dd.argmin(axis=1); dist = dd.min(axis=1)
    touch = dist < rs[near]
    cand = msh.cand.to_numpy()[:n]; cnt = msh.cnt.to_numpy()[:n]
    for a, t in zip(near[touch], tri[touch]):
        contacts += 1
        if t not in cand[a, :cnt[a]]:
            # an edge/vertex contact may be found through a neighbouring triangle sharing the point
            shared = [f for f in range(len(F)) if len(set(F[f]) & set(F[t])) >= 1]
            if not any(f in cand[a, :cnt[a]] for f in shared):
                missed += 1
    checked += 1
print(f"steps {sim.step}, checks {checked}, particle-roller contacts seen {contacts}, missed {missed}, rebuilds {sim.n_rebuilds}, {time.perf_counter()-t0:.0f} s")
sys.exit(1 if missed else 0)
