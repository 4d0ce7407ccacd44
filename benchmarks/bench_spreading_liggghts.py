"""Blade and roller spreading, taichidem vs LIGGGHTS 3.8, from the same settled heap (CPU).

Run:  python benchmarks/bench_spreading_liggghts.py            # everything (see the results file
                                                              # for how long it took)
      python benchmarks/bench_spreading_liggghts.py --quick    # tiny version (smoke test, < 3 min)
      python benchmarks/bench_spreading_liggghts.py --only blade --configs td2,lig2   # a subset
      python benchmarks/bench_spreading_liggghts.py --size seed --out benchmarks/results/spreading_seed.json
                                       # the seed-scale blade stroke (4 mm plate, 5,000 spheres), below
      python benchmarks/bench_spreading_liggghts.py probe --size seedrough   # speeds behind the blade
      python benchmarks/bench_spreading_liggghts.py --size seedlayer --out benchmarks/results/spreading_seedlayer.json
                                       # a layer at rest behind the blade (rough plate, 0.1 m/s)

The seed-scale blade stroke (``--size seed``): a 4 mm plate (the plate length of the GranOO IN718
blade-spreading study, docs/references.md) behind a heap of 5,000 spheres 1.5 mm long, periodic width
0.6 mm (10 d; that study's 0.3 mm holds only 5 of these 60 um spheres), blade only, plain variant,
skin = the smallest radius (taichidem's default skin, passed to LIGGGHTS too). Configurations
(``CONFIGS_SEED``, interleaved): taichidem 1 and 2 threads with the settings a user gets from
``blade_study`` (no Sleep: ``SpreadingStudy.build``/``run`` attach none unless asked), the same with
the Sleep operation ``SpreadingStudy.attach_sleep`` attaches by default (``td1s``, ``td2s``; speed 1 %
of the blade's, 3 checks 100 steps apart, window 4 d_max, lookahead heap length + 2 d_max, the blade
mesh as the recoater), LIGGGHTS 1 rank with its default atom sorting and without (``lig1u``: forces
summed in another order, so the two differ by round-off only: LIGGGHTS's run-to-run scatter) and 2 ranks.
The Sleep runs record the time spent in the operation and the awake/asleep counts over the stroke.
``--size seedrough``: the same heap and stroke over a rough plate, as that study's: 655 fixed spheres
of 60 um (``geometry.builders.rough_substrate``, regular hexagonal lattice over x in [0, L]) with their
centres on the plate plane (tops 30 um above it); taichidem ``fixed=True`` particles, LIGGGHTS atom
type 2 never integrated (``liggghts/in.spread_blade_rough``: no gravity or wall contacts on them, their
mutual pairs excluded). ``--size seedlayer``: the rough plate with a gap of 3 D50 (180 um) and the
recoater speed of that study's parametric runs (0.1 m/s, 106,546 steps): a continuous layer is laid
and most of it is at rest behind the blade (``probe --size seedlayer``), the case where ``Sleep``
has something to skip; configurations ``CONFIGS_SEEDLAYER``. On the smooth plate the spheres the blade releases roll on (EPSD rolling
resistance decelerates a rolling sphere by ~(5/7) mu_r g) and most of the heap leaves the plate; the
rough plate holds a layer. The bed metrics count the powder only.

What it does
  1. ``prepare`` (once per size; cached in benchmarks/cache/, not committed): N spheres (narrow PSD,
     d = 60 ± 3 µm truncated to 54–66 µm) on a jittered FCC lattice (``insertion.lattice_fill``) in the
     heap box x in [-L_h, 0], y periodic over the width W, z from 0, between two analytic walls
     (x = -L_h behind, x = 0 in front) on the plate plane z = 0; compacted by taichidem (f64) under
     30 g (free collapse, then quenches: velocities zeroed), then relaxed at 1 g with quenches. The final positions
     and radii are the initial state of every run of both codes: at rest, zero contact history.
  2. The recoater surface is an ASCII STL (metres, world coordinates at t = 0) written with trimesh
     from ``geometry.builders.blade_mesh`` / ``roller_mesh``; both codes read that one file
     (taichidem ``WallMesh.from_stl``, LIGGGHTS ``fix mesh/surface``). The plate is the analytic plane
     z = 0 in both (``WallPlane`` / ``fix wall/gran ... primitive zplane 0.0``), infinite in x: powder
     pushed beyond the plate travels on until it leaves the domain at x = x_hi, where both codes
     delete it (taichidem removes particles outside its bounds at a rebuild; LIGGGHTS x boundary
     ``f`` with ``thermo_modify lost ignore``). At t = 0 the front wall of the preparation is gone:
     the blade (leading face at the heap's back, x = -L_h) or the roller (front at x = -L_h) starts
     at speed V and runs until it has passed the whole plate (blade face at x = L + 2 gap; roller
     axis at x = L + 2 gap); the run is exactly that many steps in both codes.
  3. Physics, the same constants in both: Hertz–Mindlin with tangential history and tangential
     damping, restitution damping in the closed form (taichidem ``DampingRestitution(clip=False)``
     = LIGGGHTS hertz without limitForce), Coulomb friction, EPSD rolling resistance (taichidem
     ``RollingEPSD`` = LIGGGHTS ``rolling_friction epsd3`` with coefficientRollingStiffness 3.375,
     which turns LIGGGHTS's secant k_n = 4/3 E* a into taichidem's 2.25 x tangent 2 E* a); the
     cohesive variant adds SJKR (taichidem ``CohesionSJKR(area="sjkr2")`` = A = 2 pi R* delta,
     LIGGGHTS ``cohesion sjkr`` = the exact intersection-circle area, equal to first order in
     delta/R). taichidem's JKR (``NormalJKR``) runs alone as the "with JKR" cost point:
     LIGGGHTS-PUBLIC 3.8 has no JKR model. Same dt, same skin (``neighbor SKIN bin``,
     ``neigh_modify delay 0``), f64 in taichidem.
  4. Runs interleaved (taichidem 1 thread, LIGGGHTS 1 rank, taichidem 2 threads, LIGGGHTS 2 ranks,
     per scene), each in its own process; wall time of the stepping (taichidem: ``sim.run`` after a
     one-step warm-up that compiles the kernels; LIGGGHTS: its "Loop time"), CPU time of the
     stepping (taichidem ``time.process_time``; LIGGGHTS: the children's CPU time of the whole
     mpirun, set-up included, from ``resource.getrusage(RUSAGE_CHILDREN)`` deltas; MPI ranks
     busy-wait, so with 2 ranks on shared cores CPU ~ 2 x wall), load averages, particles left,
     LIGGGHTS's own Pair/Neigh/Comm/Modify/Output/Other breakdown, taichidem's rebuild count and time.
  5. Bed metrics of both final states with the same function (``spreading.bed_metrics``) over
     x in [0.1 L, 0.9 L], layer 0 ≤ z ≤ gap, y periodic: mean packing fraction, its std, packing
     density, roughness R_q of the top profile, coverage.
Results: benchmarks/results/spreading_liggghts.json (numbers) and printed tables; the write-up
is benchmarks/results/spreading_liggghts.md.

Units: SI everywhere.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_throughput as bt  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.path.join(HERE, "cache")
LIGG = {"blade": os.path.join(HERE, "liggghts", "in.spread_blade"),
        "roller": os.path.join(HERE, "liggghts", "in.spread_roller")}
LIGG_ROUGH = {"blade": os.path.join(HERE, "liggghts", "in.spread_blade_rough")}
RESULTS = os.path.join(HERE, "results", "spreading_liggghts.json")

# ---------------------------------------------------------------------------------- parameters (SI)
D_MEAN, D_STD, D_LO, D_HI = 60e-6, 3e-6, 54e-6, 66e-6   # [m] diameters, truncated normal
DENSITY = 7980.0                # [kg/m^3] 316L
YOUNG = 2.1e7                   # [Pa] reduced Young's modulus (real steel ~2e11; seeds use 2.1e8-2.1e9)
POISSON = 0.3
RESTITUTION = float(os.environ.get("SPREAD_RESTITUTION", "0.5"))   # env override: diagnostics only
FRICTION = 0.5
ROLLING = float(os.environ.get("SPREAD_ROLLING", "0.05"))   # mu_r (env override: diagnostics only)
ROLL_DAMP = 0.3                 # eta_r (RollingEPSD damping_ratio / LIGGGHTS coefficientRollingViscousDamping)
ROLL_STIFF_LIG = 3.375          # LIGGGHTS epsd3 prefactor = 2.25 * (2 E* a) / (4/3 E* a)
K_COH = 3e5                     # [J/m^3] SJKR cohesion energy density (cohesive variant)
GAMMA_JKR = 5e-5                # [J/m^2] taichidem JKR surface energy (pull-off 3 pi gamma R* ~ 7e-9 N ~ m g)
G = 9.81                        # [m/s^2]
# [m] ~0.33 r_min, both codes; --skin (passed to the children as TD_BENCH_SKIN) sets another for both
SKIN = float(os.environ.get("TD_BENCH_SKIN", "9e-6"))
DT = 5.5e-7                     # [s] = 0.19 Rayleigh times of the smallest sphere (T_R = 2.88e-6 s)
GAP = 120e-6                    # [m] recoater gap (2 D50)
SPEED = 0.3                     # [m/s] recoater speed
BLADE_T, BLADE_H = 0.2e-3, 2.4e-3   # [m] blade thickness and height
ROLLER_D, ROLLER_SEG = 3.0e-3, 128   # [m] roller diameter, facets around the axis
ROLLER_OMEGA = -100.0           # [rad/s] about +y: counter-rotating (bottom surface speed V + |w| R)

SIZES = {
    # N, width W, heap length L_h, plate length L
    "full": dict(n=20000, width=2.4e-3, heap_length=1.0e-3, plate_length=1.2e-3),
    "quick": dict(n=2000, width=0.6e-3, heap_length=0.6e-3, plate_length=0.6e-3),
    # a 4 mm plate (the plate of the GranOO IN718 blade-spreading study, docs/references.md) behind a heap of 5,000 spheres,
    # 10 diameters wide (periodic): the heap holds ~4x the powder of one 120 um layer on the plate, so
    # a layer is laid over the whole plate and comes to rest behind the blade (``--size seed``)
    "seed": dict(n=5000, width=0.6e-3, heap_length=1.5e-3, plate_length=4.0e-3),
    # the same on a rough plate: fixed 60 um spheres on a hexagonal lattice over x in [0, L], centres on
    # the plate plane (half buried, tops 30 um up), as that study's rough plates (``--size seedrough``)
    "seedrough": dict(n=5000, width=0.6e-3, heap_length=1.5e-3, plate_length=4.0e-3, heap="seed",
                      substrate_d=60e-6),
    # a layer that stays behind the blade at rest (``--size seedlayer``): the rough plate, a gap of 3 D50
    # (150 um above the substrate spheres' tops) and the recoater speed of the GranOO IN718 study's
    # parametric runs (0.1 m/s); the same heap
    "seedlayer": dict(n=5000, width=0.6e-3, heap_length=1.5e-3, plate_length=4.0e-3, heap="seed",
                      substrate_d=60e-6, gap=180e-6, speed=0.1),
}
# [m] the skin of a size when --skin is not given: the seed size runs at taichidem's default skin (r_min),
# passed to LIGGGHTS too; the others at 9 um (SKIN)
SIZE_SKIN = {"seed": D_LO / 2, "seedrough": D_LO / 2, "seedlayer": D_LO / 2}


def _size(name):
    """The size ``name`` as a dict; a size with its own ``gap`` [m] or ``speed`` [m/s] sets the module's
    GAP and SPEED (every entry point, parent and children, reads its size first)."""
    global GAP, SPEED
    s = dict(SIZES[name])
    s["name"] = name
    GAP = float(s.get("gap", GAP))
    SPEED = float(s.get("speed", SPEED))
    return s


def rayleigh_time(r):
    Gm = YOUNG / (2 * (1 + POISSON))
    return math.pi * r * math.sqrt(DENSITY / Gm) / (0.1631 * POISSON + 0.8766)


# ---------------------------------------------------------------------------------- geometry
def geometry(scene, size):
    """Domain box, recoater start, travel and number of steps of a scene [m, s]."""
    L, W, Lh = size["plate_length"], size["width"], size["heap_length"]
    xb = -Lh
    if scene == "blade":
        x_end = L + 2 * GAP
        travel = x_end - xb
        lo = [xb - BLADE_T - 1e-4, -0.5 * W, -1e-4]
        hi = [x_end + 1e-4, 0.5 * W, GAP + BLADE_H + 3e-4]
        extra = {}
    else:
        R = 0.5 * ROLLER_D
        cx0, cz = xb - R, GAP + R
        x_end = L + 2 * GAP
        travel = x_end - cx0
        lo = [cx0 - R - 1e-4, -0.5 * W, -1e-4]
        hi = [x_end + R + 1e-4, 0.5 * W, cz + R + 3e-4]
        extra = {"center": [cx0, 0.0, cz]}
    steps = int(math.ceil(travel / (SPEED * DT)))
    return dict(lo=lo, hi=hi, travel=travel, steps=steps, x_back=xb, **extra)


def write_stl(scene, size, path):
    """The recoater surface in world coordinates at t = 0, ASCII STL in metres (both codes read it)."""
    import trimesh
    from taichidem.geometry.builders import blade_mesh, roller_mesh
    W = size["width"]
    if scene == "blade":
        m = blade_mesh(thickness=BLADE_T, height=BLADE_H, width=W)
        m.apply_translation([-size["heap_length"], 0.0, GAP])      # leading face at x = -L_h, edge at z = gap
    else:
        m = roller_mesh(diameter=ROLLER_D, length=W, segments=ROLLER_SEG)
        m.apply_translation(geometry("roller", size)["center"])
    # drop the end caps (y = ±W/2): across the periodic boundary they coincide, which LIGGGHTS rejects as
    # duplicate elements, and without them the faces tile the periodic width seamlessly in both codes
    v = m.vertices
    fy = v[m.faces][:, :, 1]
    cap = np.ptp(fy, axis=1) < 1e-12 * W           # all three vertices on one end: a cap triangle
    m = trimesh.Trimesh(vertices=v, faces=m.faces[~cap], process=False)
    txt = trimesh.exchange.stl.export_stl_ascii(m)
    with open(path, "w") as f:
        f.write(txt)
    return path


def _material(td, surface_energy=0.0):
    return td.Material("steel", density=DENSITY, youngs_modulus=YOUNG, poisson_ratio=POISSON,
                       restitution=RESTITUTION, friction=FRICTION, rolling_friction=ROLLING,
                       surface_energy=surface_energy)


def _quiet():
    import warnings
    warnings.filterwarnings("ignore")


def heap_path(size):
    return os.path.join(CACHE, f"spread_heap_{size.get('heap', size['name'])}.npz")


def substrate(size):
    """The fixed spheres of a rough plate (positions (M,3) [m], radii (M,) [m]); empty if the size has
    none. ``geometry.builders.rough_substrate``, regular hexagonal lattice, centres at z = 0."""
    d = size.get("substrate_d")
    if not d:
        return np.zeros((0, 3)), np.zeros(0)
    from taichidem.geometry.builders import rough_substrate
    return rough_substrate(length=size["plate_length"], width=size["width"], sphere_diameter=d,
                           pattern="regular", z=-0.5 * d, periodic_y=True)


# ---------------------------------------------------------------------------------- 1. the heap
def prepare(args):
    import taichidem as td
    from taichidem import psd
    from taichidem.insertion import lattice_fill
    _quiet()
    size = _size(args.size)
    td.init(arch="cpu", precision="f64", cpu_threads=args.threads)
    t0 = time.perf_counter()
    W, Lh, n = size["width"], size["heap_length"], size["n"]
    dist = psd.TruncatedNormal(D_MEAN, D_STD, D_LO, D_HI)
    vmean = math.pi / 6 * (D_MEAN ** 3) * (1 + 3 * (D_STD / D_MEAN) ** 2)
    h0 = n * vmean / (0.42 * W * Lh)       # lattice_fill reaches ~0.48 with this PSD
    lo, hi = [-Lh, -0.5 * W, 0.0], [0.0, 0.5 * W, h0]
    x, r = lattice_fill(lo, hi, dist, count=n, rng=7, periodic=(False, True, False))
    mat = _material(td)
    bounds = ([-Lh - 1e-4, -0.5 * W, -1e-4], [1e-4, 0.5 * W, h0 + 1e-3])
    sc = td.Scene(bounds=bounds, periodic=(False, True, False), gravity=(0, 0, -30 * G))
    sc.add_particles(positions=x, radii=r, material=mat)
    P = td.geometry.WallPlane
    sc.add_wall(P(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    sc.add_wall(P(origin=[-Lh, 0, 0], normal=[1, 0, 0]), material=mat, name="back")
    sc.add_wall(P(origin=[0, 0, 0], normal=[-1, 0, 0]), material=mat, name="front")
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=DT, skin=SKIN)
    m_tot = float(sim.snapshot()["mass"].sum())

    def quench(sim):
        e = sim.engine
        for fld in (e.v, e.vp, e.w, e.wp):
            fld.fill(0.0)

    def vrms(sim):
        return math.sqrt(2 * sim.kinetic_energy() / m_tot)

    # stage A, 30 g: the lattice (volume fraction 0.42) collapses (~2.5 ms), then quenched cycles
    sim.run(steps=args.prep_steps)
    print(f"  prepare 30 g: step {sim.step} v_rms {vrms(sim):.3e} m/s", flush=True)
    for _ in range(3):
        quench(sim)
        sim.run(steps=400)
        print(f"  prepare 30 g quenched: step {sim.step} v_rms after 400 free steps {vrms(sim):.3e} m/s", flush=True)
    # stage B, 1 g: a new Simulation from the compacted positions (gravity is part of the scene)
    s = sim.snapshot()
    sc2 = td.Scene(bounds=bounds, periodic=(False, True, False), gravity=(0, 0, -G))
    sc2.add_particles(positions=s["position"], radii=s["radius"], material=mat)
    sc2.add_wall(P(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    sc2.add_wall(P(origin=[-Lh, 0, 0], normal=[1, 0, 0]), material=mat, name="back")
    sc2.add_wall(P(origin=[0, 0, 0], normal=[-1, 0, 0]), material=mat, name="front")
    sim = td.Simulation(sc2, td.models.hertz_mindlin(), dt=DT, skin=SKIN)
    for k in range(4):
        quench(sim)
        sim.run(steps=400)
        print(f"  prepare 1 g quenched: step {sim.step} v_rms after 400 free steps {vrms(sim):.3e} m/s", flush=True)
    s = sim.snapshot(contacts=True)
    xs, rs = s["position"], s["radius"]
    z = 2.0 * float(np.count_nonzero(s["contact_touching"])) / len(rs)
    os.makedirs(CACHE, exist_ok=True)
    np.savez(heap_path(size), position=xs, radius=rs, v_rms=vrms(sim), contacts_per_particle=z,
             prepare_wall_s=time.perf_counter() - t0, h0=h0, v_rms_final=vrms(sim))
    print(f"  heap: {len(rs)} spheres, top {float((xs[:, 2] + rs).max()):.4e} m, contacts/particle {z:.2f}, "
          f"{time.perf_counter() - t0:.0f} s", flush=True)


def load_heap(size):
    b = np.load(heap_path(size))
    return b["position"], b["radius"]


def write_liggghts_data(path, x, r, lo, hi, W, sub=None):
    """``sub``: optional (positions, radii) of the fixed spheres, written as atom type 2."""
    ntype = 1
    types = np.ones(len(r), int)
    if sub is not None and len(sub[1]):
        x = np.concatenate([x, sub[0]])
        r = np.concatenate([r, sub[1]])
        types = np.concatenate([types, np.full(len(sub[1]), 2)])
        ntype = 2
    n = len(r)
    xs = x.copy()
    xs[:, 1] = (xs[:, 1] + 0.5 * W) % W - 0.5 * W
    with open(path, "w") as f:
        f.write("LIGGGHTS data file: settled heap from benchmarks/bench_spreading_liggghts.py\n\n")
        f.write(f"{n} atoms\n{ntype} atom types\n\n")
        f.write(f"{lo[0]!r} {hi[0]!r} xlo xhi\n{lo[1]!r} {hi[1]!r} ylo yhi\n{lo[2]!r} {hi[2]!r} zlo zhi\n\nAtoms\n\n")
        for i in range(n):
            f.write("%d %d %.17g %.17g %.17g %.17g %.17g\n" % (i + 1, types[i], 2 * r[i], DENSITY, xs[i, 0], xs[i, 1],
                                                               xs[i, 2]))


# ---------------------------------------------------------------------------------- metrics
def metrics_of(pos, rad, size):
    from taichidem.spreading import bed_metrics
    W, L = size["width"], size["plate_length"]
    p = np.array(pos, float)
    p[:, 1] = (p[:, 1] + 0.5 * W) % W - 0.5 * W
    snap = {"position": p, "radius": np.asarray(rad, float)}
    m = bed_metrics(snap, x_range=(0.1 * L, 0.9 * L), width=W, layer_top=GAP, floor=0.0,
                    periodic_y=W)
    on = (p[:, 0] >= 0) & (p[:, 0] <= L)
    m["n_on_plate"] = int(on.sum())
    m["n_in_layer_region"] = int((on & (p[:, 2] < GAP)).sum())
    m["n_final"] = int(len(rad))
    return m


# ---------------------------------------------------------------------------------- 2. taichidem
def _model(td, variant):
    M = td.models
    roll = M.RollingEPSD(damping_ratio=ROLL_DAMP)
    if variant == "jkr":
        return M.ContactModel(normal=M.NormalJKR(), damping=M.DampingRestitution(clip=False),
                              tangential=M.TangentialMindlin(), rolling=roll)
    kw = {}
    if variant == "sjkr":
        kw["cohesion"] = M.CohesionSJKR(k_coh=K_COH, area="sjkr2")
    return M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution(clip=False),
                          tangential=M.TangentialMindlin(), rolling=roll, **kw)


def time_rebuilds(sim):
    """Count and time the rebuilds (neighbour list, sorting, mesh candidates, removals) inside
    ``sim.run``: returns the dict ``{"n": rebuilds, "s": seconds}`` that they update."""
    reb = {"n": 0, "s": 0.0}
    orig = sim._rebuild

    def timed_rebuild(*a, **k):
        t = time.perf_counter()
        out = orig(*a, **k)
        reb["s"] += time.perf_counter() - t
        reb["n"] += 1
        return out
    sim._rebuild = timed_rebuild
    return reb


def build_td(td, scene, size, variant="plain", steps=None, skin=SKIN, **sim_kw):
    """The taichidem Simulation of a scene from the cached heap and STL (``td.init`` done before):
    returns (sim, mesh). ``steps``: the run's length (the roller's stroke lasts 10 steps longer;
    default the whole travel); ``skin`` [m]; ``sim_kw`` go to ``td.Simulation``."""
    from taichidem.geometry import WallMesh, WallPlane, MotionLinear
    from taichidem.spreading import RecoaterMotion
    x, r = load_heap(size)
    geo = geometry(scene, size)
    steps = steps or geo["steps"]
    mat = _material(td, surface_energy=GAMMA_JKR if variant == "jkr" else 0.0)
    sc = td.Scene(bounds=(geo["lo"], geo["hi"]), periodic=(False, True, False), gravity=(0, 0, -G))
    sc.add_particles(positions=x, radii=r, material=mat)
    sp, sr = substrate(size)
    if len(sr):
        sc.add_particles(positions=sp, radii=sr, material=mat, fixed=True)
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="plate")
    stl = os.path.join(CACHE, f"spread_{scene}_{size['name']}.stl")
    mesh = WallMesh.from_stl(stl, units="m", slots=32, name=scene)
    if scene == "blade":
        motion = MotionLinear([SPEED, 0.0, 0.0])
    else:
        motion = RecoaterMotion(center=geo["center"], axis=(0.0, 1.0, 0.0))
        motion.add_stroke(start=0.0, duration=(steps + 10) * DT, velocity=[SPEED, 0.0, 0.0], spin=ROLLER_OMEGA)
    sc.add_wall(mesh, material=mat, motion=motion, name=scene)
    return td.Simulation(sc, _model(td, variant), dt=DT, skin=skin, **sim_kw), mesh


def SLEEP_SETTINGS(size):
    """The Sleep settings ``SpreadingStudy.attach_sleep`` gives a blade scene by default [m, m/s]: speed
    1 % of the blade's, 3 checks 100 steps apart, window 4 d_max, lookahead heap length + 2 d_max, batch
    0.1 (``BENCH_SLEEP_BATCH`` overrides it)."""
    return dict(speed=0.01 * SPEED, checks=3, window=4 * D_HI, lookahead=size["heap_length"] + 2 * D_HI,
                every=100, batch=float(os.environ.get("BENCH_SLEEP_BATCH", "0.1")))


def attach_sleep(td, sim, scene, size):
    """Attach ``td.Sleep`` with the blade study's default settings (``SLEEP_SETTINGS``)."""
    kw = SLEEP_SETTINGS(size)
    every = kw.pop("every")
    return sim.add_operation(td.Sleep(recoater=scene, **kw), td.Every(steps=every))


def _wrap_operation(sim, op, timed):
    """Replace ``op`` by ``timed`` in the simulation's operation list (to time its calls)."""
    for lst_name in ("_operations", "operations", "_ops"):
        lst = getattr(sim, lst_name, None)
        if isinstance(lst, list):
            for k, item in enumerate(lst):
                if item is op:
                    lst[k] = timed
                    return
                if isinstance(item, (tuple, list)) and any(x is op for x in item):
                    lst[k] = type(item)(timed if x is op else x for x in item)
                    return
    print("  (Sleep operation not timed: operation list not found)", flush=True)


def probe(args):
    """Speeds of the spheres behind the blade during a taichidem stroke with Sleep (why they do or do not
    fall asleep): every ``--every`` steps, those more than 0.5 mm behind the blade's face [m/s, m]."""
    import taichidem as td
    _quiet()
    size = _size(args.size)
    if size["name"] in SIZE_SKIN and not os.environ.get("TD_BENCH_SKIN"):
        global SKIN
        SKIN = float(load_heap(size)[1].min())
    td.init(arch="cpu", precision="f64", cpu_threads=1)
    os.makedirs(CACHE, exist_ok=True)
    write_stl("blade", size, os.path.join(CACHE, f"spread_blade_{size['name']}.stl"))
    sim, _ = build_td(td, "blade", size, "plain")
    attach_sleep(td, sim, "blade", size)
    steps = args.steps or geometry("blade", size)["steps"]
    while sim.step + args.every <= steps:
        sim.run(steps=args.every)
        s = sim.snapshot()
        mob = ~s["fixed"]
        x, r = s["position"][mob], s["radius"][mob]
        sp = np.linalg.norm(s["velocity"][mob], axis=1)
        rim = np.linalg.norm(s["angular_velocity"][mob], axis=1) * r
        face = -size["heap_length"] + SPEED * sim.time
        b = x[:, 0] < face - 0.5e-3
        q = (lambda a: np.quantile(a[b], [0.1, 0.5, 0.9]) if b.any() else np.zeros(3))
        print(f"step {sim.step}: blade face x {face * 1e3:.2f} mm, {int(b.sum())} spheres > 0.5 mm behind it, "
              f"asleep {int(s['sleeping'].sum())}; speed 10/50/90 % {np.round(q(sp), 4).tolist()} m/s, "
              f"rim speed {np.round(q(rim), 4).tolist()} m/s, top z {float(x[b, 2].max()) if b.any() else 0:.2e} m",
              flush=True)


def td_child(args):
    import taichidem as td
    _quiet()
    size = _size(args.size)
    td.init(arch="cpu", precision="f64", cpu_threads=args.threads)
    t_build = time.perf_counter()
    r = load_heap(size)[1]
    steps = args.steps or geometry(args.scene, size)["steps"]
    sim, mesh = build_td(td, args.scene, size, args.variant, steps=steps)
    reb = time_rebuilds(sim)
    sleep = attach_sleep(td, sim, args.scene, size) if args.sleep else None
    op_t = {"s": 0.0}
    if sleep is not None:
        call = sleep.__call__

        class _Timed:                      # the Sleep operation with its own time counted
            def __getattr__(self, k):
                return getattr(sleep, k)

            def __call__(self, sim_):
                t = time.perf_counter()
                call(sim_)
                op_t["s"] += time.perf_counter() - t
        _wrap_operation(sim, sleep, _Timed())
    # compile the step kernels: with several threads the first blocks alternate between the serial
    # and the parallel block kernels (simulation.PathChooser), so two one-step runs compile both; and
    # run on step by step through the first neighbour rebuild, which compiles the rebuild kernel of
    # several threads (Engine.k_rebuild_par; ~6 s that would otherwise fall inside the timing)
    n_warm, nr0 = 0, sim.n_rebuilds
    while n_warm < (2 if args.threads > 1 else 1) or (sim.n_rebuilds == nr0 and n_warm < 200):
        sim.run(steps=1)
        n_warm += 1
    build_s = time.perf_counter() - t_build
    reb0 = dict(reb)
    la0 = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    sim.run(steps=steps - n_warm)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    la1 = os.getloadavg()
    s = sim.snapshot()
    mob = ~s["fixed"]                               # the powder (the rough plate's spheres are fixed)
    fin = os.path.join(CACHE, f"td_final_{args.tag}.npz")
    np.savez(fin, position=s["position"][mob], radius=s["radius"][mob], id=s["id"][mob])
    res = {"code": "taichidem", "scene": args.scene, "variant": args.variant, "threads": args.threads,
           "half_list": bool(sim.engine.half),
           "n0": int(len(r)), "n_final": int(mob.sum()), "n_removed": int(sim.n_removed),
           "n_fixed": int((~mob).sum()),
           "steps": steps, "timed_steps": steps - n_warm, "dt": sim.dt, "wall_s": wall, "cpu_s": cpu,
           "build_and_compile_s": build_s, "rebuilds": reb["n"] - reb0["n"], "rebuild_s": reb["s"] - reb0["s"],
           "loadavg_start": la0, "loadavg_end": la1, "final_file": fin,
           "kinetic_energy_J": float(sim.kinetic_energy()),
           "mesh_triangles": int(len(mesh.faces)), "sim_time_s": float(sim.time),
           "step_paths": dict(getattr(sim, "step_paths", {})), "skin_m": float(sim.skin), "sleep": bool(sleep)}
    if sleep is not None:
        h = np.array(sleep.history, float).reshape(-1, 5)       # (step, awake, asleep, slept, woken)
        n_now = h[:, 1] + h[:, 2]
        res.update(sleep_s=op_t["s"], sleep_checks=int(len(h)), sleep_settings=SLEEP_SETTINGS(size),
                   asleep_mean_fraction=float((h[:, 2] / np.maximum(n_now, 1)).mean()) if len(h) else 0.0,
                   awake_particle_steps=float((h[:, 1] * 100).sum()),
                   sleep_history=h[::max(len(h) // 40, 1)].tolist())
    print("RESULT " + json.dumps(res), flush=True)


# ---------------------------------------------------------------------------------- 3. LIGGGHTS
def run_liggghts(scene, variant, ranks, size, steps, tag, sortfreq=None):
    geo = geometry(scene, size)
    x, r = load_heap(size)
    data = os.path.join(CACHE, f"spread_{scene}_{size['name']}.data")
    sub = substrate(size)
    write_liggghts_data(data, x, r, geo["lo"], geo["hi"], size["width"], sub=sub)
    dump = os.path.join(CACHE, f"liggghts_final_{tag}.txt")
    var = {"data": data, "stl": os.path.join(CACHE, f"spread_{scene}_{size['name']}.stl"),
           "E": YOUNG, "nu": POISSON, "e": RESTITUTION, "mu": FRICTION, "mur": ROLLING, "etar": ROLL_DAMP,
           "krc": ROLL_STIFF_LIG, "coh": "sjkr" if variant == "sjkr" else "off", "kcoh": K_COH,
           "dt": DT, "skin": SKIN, "g": G, "V": SPEED, "steps": steps, "px": 1, "py": ranks,
           "thermo": max(steps // 10, 1), "dump": dump}
    if sortfreq is not None:
        var["sortfreq"] = int(sortfreq)
    if scene == "roller":
        var.update(cx=geo["center"][0], cy=geo["center"][1], cz=geo["center"][2],
                   ay=1.0 if ROLLER_OMEGA > 0 else -1.0, period=2 * math.pi / abs(ROLLER_OMEGA))
    log = os.path.join(CACHE, f"log.liggghts_{tag}")
    inp = LIGG_ROUGH[scene] if len(sub[1]) else LIGG[scene]
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(ranks), "liggghts", "-in", inp,
           "-log", log, "-echo", "none"]
    for k, v in var.items():
        cmd += ["-var", k, repr(v) if isinstance(v, float) else str(v)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    la0 = os.getloadavg()
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, errors="replace", env=env, cwd=CACHE, timeout=3600)
    total_wall = time.perf_counter() - t0
    la1 = os.getloadavg()
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    txt = p.stdout + p.stderr
    if p.returncode != 0 or "ERROR" in txt:
        raise RuntimeError("LIGGGHTS failed:\n" + txt[-4000:])
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", txt)
    assert int(loops[0][2]) == steps, loops
    wall = float(loops[0][0])
    sec = txt.split("Loop time of")[1]
    parts = {m[0]: float(m[1]) for m in re.findall(r"^(\w+)\s+time \(%\) = ([0-9.eE+-]+)", sec, flags=re.M)}
    nb = re.search(r"Neighbor list builds = (\d+)", sec)
    fin = np.loadtxt(dump, skiprows=9, ndmin=2)
    fin = fin[np.argsort(fin[:, 0])]
    warn = sorted(set(ln.strip() for ln in txt.splitlines() if "WARNING" in ln))[:10]
    return {"code": "liggghts", "scene": scene, "variant": variant, "ranks": ranks, "n0": int(len(r)),
            "n_final": int(len(fin)), "n_removed": int(len(r) - len(fin)), "steps": steps, "timed_steps": steps,
            "dt": DT, "wall_s": wall, "cpu_s_mpirun_total": (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime),
            "wall_s_mpirun_total": total_wall, "rebuilds": int(nb.group(1)) if nb else -1,
            "time_breakdown_s": parts, "atom_sort_every": sortfreq, "loadavg_start": la0, "loadavg_end": la1, "warnings": warn,
            "_pos": fin[:, 2:5], "_rad": fin[:, 1]}


# ---------------------------------------------------------------------------------- driver
def _child(argv, timeout=3600):
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, os.path.abspath(__file__)] + argv, capture_output=True, text=True,
                       timeout=timeout)
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    for ln in p.stdout.splitlines():
        if ln.startswith("RESULT "):
            res = json.loads(ln[7:])
            res["cpu_s_process_total"] = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
            res["wall_s_process_total"] = time.perf_counter() - t0
            return res
    raise RuntimeError(f"child {argv} failed:\n{p.stdout[-3000:]}\n{p.stderr[-5000:]}")


def machine():
    return bt.machine()           # the machine description of bench_throughput.py (cores, CPU, versions)


CONFIGS_DEFAULT = [("blade", "plain", "td1"), ("blade", "plain", "lig1"), ("blade", "plain", "td2"),
                   ("blade", "plain", "lig2"),
                   ("roller", "plain", "td1"), ("roller", "plain", "lig1"), ("roller", "plain", "td2"),
                   ("roller", "plain", "lig2"),
                   ("blade", "sjkr", "td2"), ("blade", "sjkr", "lig2"), ("blade", "jkr", "td2"),
                   ("blade", "sjkr", "td1"), ("blade", "sjkr", "lig1")]


# the seed-size blade stroke: both codes on one and two cores, taichidem with its defaults (no Sleep)
# and with the blade study's Sleep ("s"); LIGGGHTS 1 rank also without atom sorting ("u": forces
# summed in another order, its run-to-run scatter at the cost of one rank); 2 ranks last (MPI ranks
# busy-wait: on a loaded 2-core machine they are the slowest runs)
CONFIGS_SEED = [("blade", "plain", c) for c in ("lig1", "td1", "td1s", "td2s", "lig1u", "td2", "lig2")]
# the layer-at-rest stroke: two threads (taichidem's best) first, 2 ranks last
CONFIGS_SEEDLAYER = [("blade", "plain", c) for c in ("lig1", "td2", "td2s", "lig1u", "td1s", "td1", "lig2")]


def main_all(args):
    t_start = time.perf_counter()
    size = _size(args.size)
    os.makedirs(CACHE, exist_ok=True)
    if not os.path.exists(heap_path(size)) or args.reprepare:
        print(f"preparing the heap ({size['name']}) ...", flush=True)
        t = time.perf_counter()
        subprocess.run([sys.executable, os.path.abspath(__file__), "prepare", "--size", size["name"],
                        "--prep-steps", str(args.prep_steps)], check=True)
        print(f"  prepared in {time.perf_counter() - t:.0f} s", flush=True)
    x, r = load_heap(size)
    global SKIN
    if size["name"] in SIZE_SKIN and not args.skin:
        # taichidem's default skin (Simulation: the smallest radius), the same in LIGGGHTS
        SKIN = float(r.min())
        os.environ["TD_BENCH_SKIN"] = repr(SKIN)
    for scene in ("blade", "roller"):
        write_stl(scene, size, os.path.join(CACHE, f"spread_{scene}_{size['name']}.stl"))
    hb = np.load(heap_path(size))
    info = {"machine": machine(), "size": size,
            "heap": {"n": int(len(r)), "top_m": float((x[:, 2] + r).max()),
                     "r_min": float(r.min()), "r_max": float(r.max()), "r_mean": float(r.mean()),
                     "contacts_per_particle": float(hb["contacts_per_particle"]), "v_rms": float(hb["v_rms"])},
            "parameters": {"d_mean": D_MEAN, "d_std": D_STD, "d_lo": D_LO, "d_hi": D_HI, "density": DENSITY,
                           "youngs_modulus_Pa": YOUNG, "poisson": POISSON, "restitution": RESTITUTION,
                           "friction": FRICTION, "rolling_friction": ROLLING, "rolling_damping": ROLL_DAMP,
                           "liggghts_rolling_stiffness_prefactor": ROLL_STIFF_LIG, "k_coh": K_COH,
                           "gamma_jkr": GAMMA_JKR, "dt_s": DT, "rayleigh_time_rmin_s": rayleigh_time(float(r.min())),
                           "skin_m": SKIN, "gap_m": GAP, "speed_m_s": SPEED, "blade_thickness_m": BLADE_T,
                           "blade_height_m": BLADE_H, "roller_diameter_m": ROLLER_D, "roller_segments": ROLLER_SEG,
                           "roller_omega_rad_s": ROLLER_OMEGA},
            "geometry": {s: geometry(s, size) for s in ("blade", "roller")}, "runs": []}
    configs = (CONFIGS_SEEDLAYER if size["name"] == "seedlayer" else
               CONFIGS_SEED if size["name"].startswith("seed") else CONFIGS_DEFAULT)
    if args.only:
        configs = [c for c in configs if c[0] in args.only.split(",") or f"{c[0]}-{c[1]}" in args.only.split(",")]
    if args.configs:
        configs = [c for c in configs if c[2].split("#")[0] in args.configs.split(",")]
    if args.variants:
        configs = [c for c in configs if c[1] in args.variants.split(",")]
    if os.path.exists(args.out) and args.append:
        with open(args.out) as f:
            old = json.load(f)
        info["runs"] = old.get("runs", [])
    for scene, variant, cfg in configs:
        geo = geometry(scene, size)
        steps = args.steps or geo["steps"]
        tag = f"{size['name']}_{scene}_{variant}_{cfg.replace('#', '_')}"
        la = os.getloadavg()
        code, n_par, flag, rep = re.fullmatch(r"(td|lig)(\d+)([su]?)(?:#(\d+))?", cfg).groups()
        with_sleep = code == "td" and flag == "s"
        if code == "td":
            res = _child(["td", "--size", size["name"], "--scene", scene, "--variant", variant, "--threads", n_par,
                          "--steps", str(steps), "--tag", tag] + (["--sleep"] if with_sleep else []))
            f = np.load(res["final_file"])
            pos, rad = f["position"], f["radius"]
            label = f"taichidem {n_par} thr" + (" + Sleep" if with_sleep else "")
        else:
            res = run_liggghts(scene, variant, int(n_par), size, steps, tag, sortfreq=0 if flag == "u" else None)
            pos, rad = res.pop("_pos"), res.pop("_rad")
            label = f"LIGGGHTS {n_par} rank{'s' if n_par != '1' else ''}" + (", no atom sort" if flag == "u" else "")
        if rep:
            label += f" (run {rep})"
        res["label"], res["config"], res["loadavg_before_run"] = label, cfg, la
        res["loadavg_after_run"] = os.getloadavg()
        res["metrics"] = metrics_of(pos, rad, size)
        res["particle_steps_per_s"] = res["n0"] * res["timed_steps"] / res["wall_s"]
        m = res["metrics"]
        cpu = res.get("cpu_s", res.get("cpu_s_mpirun_total"))
        print(f"{scene:6s} {variant:5s} {label:20s} wall {res['wall_s']:7.1f} s  cpu {cpu:7.1f} s  steps {steps}  "
              f"N {res['n0']}->{res['n_final']}  phi {m['phi_mean']:.4f} ± {m['phi_std']:.4f}  Rq {m['Rq']:.3e}  "
              f"on plate {m['n_on_plate']}  load {res['loadavg_after_run'][0]:.1f}", flush=True)
        info["runs"].append(res)
        info["total_wall_s"] = time.perf_counter() - t_start
        os.makedirs(os.path.dirname(args.out), exist_ok=True)
        with open(args.out, "w") as fh:
            json.dump(info, fh, indent=1, default=float)
    info["total_wall_s"] = time.perf_counter() - t_start
    with open(args.out, "w") as fh:
        json.dump(info, fh, indent=1, default=float)
    report(info)


def report(info):
    runs = info["runs"]
    print(f"\nN = {info['heap']['n']}, dt = {info['parameters']['dt_s']} s, total {info.get('total_wall_s', 0):.0f} s")
    by = {}
    for rw in runs:
        by.setdefault((rw["scene"], rw["variant"]), {})[rw["config"]] = rw
    for (scene, variant), d in by.items():
        print(f"{scene} / {variant}")
        for cfg, rw in d.items():
            m = rw["metrics"]
            ligs = [v for k, v in d.items() if k.startswith("lig")]
            ref = min(ligs, key=lambda v: v["wall_s"]) if ligs else None      # LIGGGHTS's best run
            ratio = rw["wall_s"] / ref["wall_s"] if ref else float("nan")
            print(f"  {rw['label']:28s} wall {rw['wall_s']:7.1f} s (x{ratio:.2f} of {ref['label'] if ref else '-'})"
                  f"  phi {m['phi_mean']:.4f} S {m['phi_std']:.4f}  Rq {m['Rq']:.3e}  on plate {m['n_on_plate']}"
                  f"  N_final {rw['n_final']}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    ap.add_argument("--quick", action="store_true", help="tiny heap, few steps (smoke test)")
    ap.add_argument("--size", default="full", choices=sorted(SIZES))
    ap.add_argument("--steps", type=int, default=0, help="override the number of steps (0: run to completion)")
    ap.add_argument("--only", default="", help="scenes (blade,roller) or scene-variant (blade-sjkr) to run")
    ap.add_argument("--configs", default="", help="subset of td1,td2,lig1,lig2 (seed size also td1s,td2s: with Sleep; lig1u: no atom sort)")
    ap.add_argument("--variants", default="", help="subset of plain,sjkr,jkr")
    ap.add_argument("--append", action="store_true", help="append to the runs of an existing results file")
    ap.add_argument("--prep-steps", type=int, default=4500)
    ap.add_argument("--reprepare", action="store_true")
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--skin", type=float, default=0.0, help="neighbour skin [m] of both codes (default 9e-6)")
    p = sub.add_parser("prepare")
    p.add_argument("--size", default="full")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--prep-steps", type=int, default=4500)
    p = sub.add_parser("probe", help="speeds of the spheres behind the blade during a stroke with Sleep")
    p.add_argument("--size", default="seedrough")
    p.add_argument("--every", type=int, default=6000)
    p.add_argument("--steps", type=int, default=24000)
    p = sub.add_parser("td")
    p.add_argument("--size", default="full")
    p.add_argument("--scene", default="blade")
    p.add_argument("--variant", default="plain")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=0)
    p.add_argument("--tag", default="x")
    p.add_argument("--sleep", action="store_true", help="attach Sleep with the blade study's default settings")
    args = ap.parse_args()
    if getattr(args, "skin", 0.0):
        global SKIN
        SKIN = float(args.skin)
        os.environ["TD_BENCH_SKIN"] = repr(SKIN)
    if args.cmd == "prepare":
        prepare(args)
    elif args.cmd == "probe":
        probe(args)
    elif args.cmd == "td":
        td_child(args)
    else:
        if args.quick:
            args.size = "quick"
            if not args.steps:
                args.steps = 600
            args.prep_steps = min(args.prep_steps, 3600)
            if args.out == RESULTS:
                args.out = os.path.join(CACHE, "spreading_liggghts_quick.json")
            if not args.configs:
                args.configs = "td2,lig2"
            if not args.variants:
                args.variants = "plain,sjkr"
        main_all(args)


if __name__ == "__main__":
    main()
