"""Throughput of taichidem vs LIGGGHTS on a settled bed of 50,000 spheres (CPU).

Run:  python benchmarks/bench_throughput.py            # everything: ~10 min on 2 cores (+ ~20 min once
                                                       # to prepare the bed)
      python benchmarks/bench_throughput.py --quick    # one round of 300 steps (smoke test)
      python benchmarks/bench_throughput.py --profile-only   # redo only the profile in the results file

What it does
  1. ``prepare`` (once; cached in benchmarks/cache/, not committed): 50,000 steel-like spheres of radius
     30 µm on a jittered FCC lattice (``insertion.lattice_fill`` at volume fraction 0.55) in a box
     2.4 x 2.4 x 2.4 mm periodic in x and y with a floor plane at z = 0, compressed by gravity with
     taichidem (f64): stage A under 300 g (dt 8e-8 s) so that the lattice closes in a few thousand
     steps; stage B at 1 g (dt 5e-8 s), quenched (velocities zeroed) every 50 then 200 steps while the
     bed expands elastically; stage C at 1 g, quenched at kinetic-energy peaks (the slow mode is the
     elastic column, period ~7000 steps). The final positions are the benchmark state.
  2. taichidem: every configuration (f32/f64 x 1/2 threads) runs in its own subprocess (``td.init``
     re-initialises Taichi): build the Simulation from the cached bed (zero velocities and history),
     warm up (compile, first rebuild, first contacts), time ``sim.run(steps=K)``.
  3. LIGGGHTS 3.8 (``benchmarks/liggghts/in.throughput``) on the same particles, same constants, same dt
     and skin, at 1 and 2 MPI ranks; timed by its own "Loop time" line.
  4. The configurations run interleaved, ``--rounds`` times (the machine is shared), then a profile
     of taichidem's kernels (called directly) and a few model/scene variants.
Results: benchmarks/results/throughput.json (numbers) and printed tables; the write-up with
interpretation is benchmarks/results/throughput.md.

Units: SI. Particle-steps/s = N K / wall time of the timed K steps.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.path.join(HERE, "cache")
BED = os.path.join(CACHE, "bed.npz")
LIGG_IN = os.path.join(HERE, "liggghts", "in.throughput")
RESULTS = os.path.join(HERE, "results", "throughput.json")

# ---------------------------------------------------------------------------------- parameters (SI)
RADIUS = 30e-6                  # [m] monodisperse
N_TARGET = 50_000
BOX = (40 * 2 * RADIUS, 40 * 2 * RADIUS, 40 * 2 * RADIUS)   # 2.4 mm cube; x, y periodic, floor at z = 0
DENSITY = 7800.0                # [kg/m^3] steel
YOUNG = 2.1e9                   # [Pa] reduced Young's modulus of seeds 001/004 (real steel: 211 GPa)
POISSON = 0.3
RESTITUTION = 0.5
FRICTION = 0.5
G = 9.81                        # [m/s^2]
DT = 5e-8                       # [s] = 0.158 Rayleigh times (T_R = 3.16e-7 s for these constants)
SKIN = 0.3 * RADIUS             # [m] the skin of both codes (taichidem's own default is r_min)
PREP_G, PREP_DT = 300 * G, 8e-8  # fast compression of the lattice (preparation only)


def _material(td):
    return td.Material("steel", density=DENSITY, youngs_modulus=YOUNG, poisson_ratio=POISSON,
                       restitution=RESTITUTION, friction=FRICTION)


def _scene(td, x, r, v=None, w=None, gravity=G, floor=True):
    mat = _material(td)
    sc = td.Scene(bounds=([0, 0, 0], BOX), periodic=(True, True, False), gravity=(0, 0, -gravity))
    sc.add_particles(positions=x, radii=r, material=mat, velocities=v, angular_velocities=w)
    if floor:
        # the floor is the same finite-stiffness steel (LIGGGHTS cannot take E = inf)
        sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    return sc


def _quiet():
    import warnings
    warnings.filterwarnings("ignore")


def _contacts_per_particle(sim):
    s = sim.snapshot(contacts=True)
    n = len(s["radius"])
    pair = 2.0 * float(np.count_nonzero(s["contact_touching"])) / n
    wall = float(np.count_nonzero(s["position"][:, 2] < s["radius"])) / n
    return pair, wall, s


# ---------------------------------------------------------------------------------- 1. the bed
def _quench(sim):
    """Set all velocities to zero (preparation only: removes kinetic energy, like a FIRE relaxation)."""
    e = sim.engine
    for fld in (e.v, e.vp, e.w, e.wp):
        fld.fill(0.0)


def _v_rms(sim, m_tot):
    return math.sqrt(2 * sim.kinetic_energy() / m_tot)


def prepare(args):
    import taichidem as td
    from taichidem.insertion import lattice_fill
    _quiet()
    td.init(arch="cpu", precision="f64", cpu_threads=args.threads)
    d = 2 * RADIUS
    t0 = time.perf_counter()
    stage_a = os.path.join(CACHE, "bed_stage_300g.npz")
    os.makedirs(CACHE, exist_ok=True)
    if not os.path.exists(stage_a):
        h0 = N_TARGET * math.pi / 6 * d ** 3 / (0.55 * BOX[0] * BOX[1])
        x, r = lattice_fill([0, 0, 0], [BOX[0], BOX[1], h0], d, count=N_TARGET, rng=1,
                            periodic=(True, True, False))
        # stage A: 300 g collapses the lattice (free fall of the upper layers, ~0.4 ms), then 6 quenched
        # cycles (velocities zeroed every 100 steps); v_rms 100 free steps after a quench falls to ~2 mm/s
        # (0.1 % of the 300 g free-fall speed over those steps): the structure is set, stage B relaxes it
        sim = td.Simulation(_scene(td, x, r, gravity=PREP_G), td.models.hertz_mindlin(), dt=PREP_DT)
        m_tot = float(sim.snapshot()["mass"].sum())
        sim.run(steps=6000)
        print(f"  prepare 300 g: step {sim.step} v_rms {_v_rms(sim, m_tot):.3e} m/s", flush=True)
        for _ in range(6):
            for _ in range(4):
                _quench(sim)
                sim.run(steps=100)
            _quench(sim)
            sim.run(steps=100)
            vr = _v_rms(sim, m_tot)
            print(f"  prepare 300 g (quenched): step {sim.step} v_rms after 100 free steps {vr:.3e} m/s", flush=True)
        s = sim.snapshot()
        np.savez(stage_a, position=s["position"], radius=s["radius"], steps=sim.step)
    stage_b = os.path.join(CACHE, "bed_stage_1g_quenched.npz")
    if not os.path.exists(stage_b):
        b = np.load(stage_a)
        # stage B: 1 g; the bed expands elastically (~0.5 µm) while quenched, first every 50 steps, then
        # every 200 steps
        sim = td.Simulation(_scene(td, b["position"], b["radius"]), td.models.hertz_mindlin(), dt=DT)
        m_tot = float(sim.snapshot()["mass"].sum())
        for _ in range(30):
            _quench(sim)
            sim.run(steps=50)
        for _ in range(10):
            _quench(sim)
            sim.run(steps=200)
            vr = _v_rms(sim, m_tot)
            print(f"  prepare 1 g: step {sim.step} v_rms after 200 free steps {vr:.3e} m/s", flush=True)
            if vr < 1e-5:
                break
        sim.run(steps=500)
        s = sim.snapshot()
        np.savez(stage_b, position=s["position"], radius=s["radius"])
    # stage C: 1 g, quench at kinetic-energy maxima (the slow mode is the elastic column, period ~7000
    # steps): zero the velocities whenever the kinetic energy, sampled every 100 steps, has passed a peak;
    # stop when a peak stays below v_rms = 2e-4 m/s (or after 16,000 steps)
    b = np.load(stage_b)
    sim = td.Simulation(_scene(td, b["position"], b["radius"]), td.models.hertz_mindlin(), dt=DT)
    m_tot = float(sim.snapshot()["mass"].sum())
    prev = 0.0
    while sim.step < 16_000:
        sim.run(steps=100)
        vr = _v_rms(sim, m_tot)
        if vr < prev:
            print(f"  prepare 1 g (KE-peak quench): step {sim.step} peak v_rms {prev:.3e} m/s", flush=True)
            _quench(sim)
            if prev < 2e-4:
                break
            vr = 0.0
        prev = vr
    sim.run(steps=500)
    vr = _v_rms(sim, m_tot)
    cpp, wall, s = _contacts_per_particle(sim)
    np.savez(BED, position=s["position"], radius=s["radius"], v_rms=vr, contacts_per_particle=cpp,
             wall_contacts_per_particle=wall, wall_time=time.perf_counter() - t0)
    ov = s["contact_overlap"][s["contact_touching"]]
    print(json.dumps({"n": len(s["radius"]), "contacts_per_particle": cpp, "wall_contacts_per_particle": wall,
                      "v_rms": vr, "z_top": float(s["position"][:, 2].max()),
                      "max_overlap_over_R": float(ov.max() / RADIUS), "wall_time_s": time.perf_counter() - t0}))


def load_bed():
    b = np.load(BED)
    return b["position"], b["radius"]


def bed_stats(x, r):
    n = len(r)
    vol = float(np.sum(4 / 3 * math.pi * r ** 3))
    top = float(np.percentile(x[:, 2], 99))
    return {"n": n, "z_top_99": top, "phi_bulk": vol / (BOX[0] * BOX[1] * top)}


# ---------------------------------------------------------------------------------- 2. taichidem
def _list_kw(name):
    return {"half": {"half_list": True}, "full": {"half_list": False}}[name]


def td_child(args):
    import taichidem as td
    _quiet()
    td.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    x, r = load_bed()
    t0 = time.perf_counter()
    # --list half: the default (each pair once, reactions added directly); --list full: every pair
    # from both sides. With several threads the parallel
    # per-step kernels (serial_below=0): on this dense bed they are the faster path, and the default's
    # block-by-block choice spends its first blocks trying both
    sim = td.Simulation(_scene(td, x, r), td.models.hertz_mindlin(), dt=DT, skin=SKIN, **_list_kw(args.list),
                        serial_below=0 if args.threads > 1 else None)
    sim.run(steps=args.warmup)
    t_build = time.perf_counter() - t0
    x0 = sim.snapshot()["position"]
    nb0 = sim.n_rebuilds
    chunks = []
    cpu0 = time.process_time()
    for _ in range(args.steps // args.chunk):
        t0 = time.perf_counter()
        sim.run(steps=args.chunk)
        chunks.append(time.perf_counter() - t0)
    wall = float(sum(chunks))
    cpu = time.process_time() - cpu0
    cpp, wcp, s = _contacts_per_particle(sim)
    dx = s["position"] - x0
    dx[:, :2] -= np.array(BOX[:2]) * np.round(dx[:, :2] / np.array(BOX[:2]))
    n = sim.n_particles
    out = {"code": "taichidem", "precision": args.precision, "threads": args.threads, "n": n,
           "steps": args.steps, "wall_s": wall, "particle_steps_per_s": n * args.steps / wall,
           "us_per_step": 1e6 * wall / args.steps, "cpu_s": cpu,
           "particle_steps_per_cpu_s": n * args.steps / cpu, "chunk_steps": args.chunk, "chunk_s": chunks,
           "best_chunk_particle_steps_per_s": n * args.chunk / min(chunks),
           "median_chunk_particle_steps_per_s": n * args.chunk / float(np.median(chunks)),
           "rebuilds_timed": sim.n_rebuilds - nb0, "rebuilds_total": sim.n_rebuilds,
           "setup_and_warmup_s": t_build, "contacts_per_particle": cpp, "wall_contacts_per_particle": wcp,
           "list_entries_per_particle": int(sim.engine.total[None]) / n,
           "kinetic_energy_J": sim.kinetic_energy(), "mean_z": float(s["position"][:, 2].mean()),
           "max_z": float(s["position"][:, 2].max()), "max_disp_timed_m": float(np.linalg.norm(dx, axis=1).max()),
           "skin_m": sim.skin, "dt_s": sim.dt}
    if args.positions_out:
        np.save(args.positions_out, s["position"])
    print("RESULT " + json.dumps(out), flush=True)


# ---------------------------------------------------------------------------------- 3. LIGGGHTS
def write_liggghts_data(path, x, r):
    n = len(r)
    with open(path, "w") as f:
        f.write("LIGGGHTS data file: settled bed from benchmarks/bench_throughput.py\n\n")
        f.write(f"{n} atoms\n1 atom types\n\n")
        f.write(f"0 {BOX[0]!r} xlo xhi\n0 {BOX[1]!r} ylo yhi\n0 {BOX[2]!r} zlo zhi\n\nAtoms\n\n")
        xs = x.copy()
        xs[:, :2] = np.mod(xs[:, :2], np.array(BOX[:2]))
        for i in range(n):
            f.write("%d 1 %.17g %.17g %.17g %.17g %.17g\n" % (i + 1, 2 * r[i], DENSITY, xs[i, 0], xs[i, 1], xs[i, 2]))


def run_liggghts(ranks, steps, warmup, chunk, tag):
    data = os.path.join(CACHE, "bed.data")
    if not os.path.exists(data) or os.path.getmtime(data) < os.path.getmtime(BED):
        write_liggghts_data(data, *load_bed())
    nch = steps // chunk
    dump = os.path.join(CACHE, f"liggghts_final_{tag}.txt")
    var = {"data": data, "E": YOUNG, "nu": POISSON, "e": RESTITUTION, "mu": FRICTION, "dt": DT, "skin": SKIN,
           "g": G, "warm": warmup, "chunk": chunk, "nrest": nch - 1, "dump": dump}
    cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(ranks), "liggghts", "-in", LIGG_IN,
           "-log", os.path.join(CACHE, f"log.liggghts_{tag}"), "-echo", "none"]
    for k, v in var.items():
        cmd += ["-var", k, repr(v) if isinstance(v, float) else str(v)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=CACHE, timeout=1200)
    txt = p.stdout + p.stderr
    if p.returncode != 0:
        raise RuntimeError("LIGGGHTS failed:\n" + txt[-3000:])
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", txt)
    timed = loops[1:1 + nch]
    assert len(timed) == nch and all(int(t[2]) == chunk for t in timed), loops
    chunks = [float(t[0]) for t in timed]
    lt, n = float(sum(chunks)), int(timed[0][3])
    # thermo lines: step atoms ke erot csum zav zmx (first and last step of every run)
    num = r"[-0-9.eE+]+"
    rows = [list(map(float, ln.split())) for ln in txt.splitlines()
            if re.match(r"^\s*\d+\s+\d+" + (r"\s+" + num) * 5 + r"\s*$", ln)]
    end = [rw for rw in rows if int(rw[0]) == warmup + steps][-1]
    start = [rw for rw in rows if int(rw[0]) == warmup][0]
    fin = np.loadtxt(dump, skiprows=9)
    fin = fin[np.argsort(fin[:, 0])]
    # time breakdown (Pair, Neigh, Comm, ...; averages over ranks) and list builds, summed over the chunks
    secs = txt.split("Loop time of")[2:2 + nch]
    parts, builds = {}, 0
    for sec in secs:
        for m in re.findall(r"^(\w+)\s+time \(%\) = ([0-9.eE+-]+)", sec, flags=re.M):
            parts[m[0].strip()] = parts.get(m[0].strip(), 0.0) + float(m[1])
        nb = re.search(r"Neighbor list builds = (\d+)", sec)
        builds += int(nb.group(1)) if nb else 0
    return {"code": "liggghts", "ranks": ranks, "n": n, "steps": nch * chunk, "wall_s": lt,
            "particle_steps_per_s": n * nch * chunk / lt, "us_per_step": 1e6 * lt / (nch * chunk),
            "chunk_steps": chunk, "chunk_s": chunks,
            "best_chunk_particle_steps_per_s": n * chunk / min(chunks),
            "median_chunk_particle_steps_per_s": n * chunk / float(np.median(chunks)),
            "rebuilds_timed": builds,
            "contacts_per_particle": end[4] / n, "contacts_per_particle_start": start[4] / n,
            "kinetic_energy_J": end[2] + end[3], "mean_z": end[5], "max_z": end[6],
            "time_breakdown_s": parts, "final_positions_file": dump, "_final": fin[:, 1:4]}


# ---------------------------------------------------------------------------------- 4. profile
def profile_child(args):
    """Time the engine's kernels one by one, then scene/model variants through the public API.

    The machine is shared: every quantity is timed in blocks, the blocks of all quantities are
    interleaved, repeated ``--reps`` times, and the minimum and the median per call are reported."""
    import taichi as ti
    import taichidem as td
    from taichidem import models
    _quiet()
    td.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    x, r = load_bed()
    sim = td.Simulation(_scene(td, x, r), td.models.hertz_mindlin(), dt=DT, skin=SKIN, **_list_kw(args.list))
    sim.run(steps=args.warmup)
    e, n, B = sim.engine, sim.n_particles, args.steps
    st = sim._store
    res = {"precision": args.precision, "threads": args.threads, "n": n, "block": B, "reps": args.reps,
           "pose_block": e.pose_block, "list_entries_per_particle": int(e.total[None]) / n}
    res["contacts_per_particle"] = _contacts_per_particle(sim)[0]

    def k_step_of(s):
        return lambda: s.engine.k_step(s._store, 1, 1, True)

    # (name, callable, calls per block); per-step quantities in µs, rebuild kernels in ms
    items = [("run_per_step", lambda: sim.run(steps=B), 1, B),
             ("k_step", k_step_of(sim), B, 1),
             ("k_step_plus_maxdisp_read", lambda: (e.maxdisp[None], e.k_step(st, 1, 1, True)), B, 1),
             ("maxdisp_read", lambda: e.maxdisp[None], 5 * B, 1),
             ("k_kick_drift", e.k_kick_drift, B, 1),
             ("set_poses", lambda: sim._set_poses((sim.step + np.arange(e.pose_block + 1)) * sim.dt), 10, 1),
             ("rebuild", sim._rebuild, 2, 1),
             ("k_save_old", lambda: e.k_save_old(st), 2, 1), ("k_sort", e.k_sort, 2, 1),
             ("k_permute", e.k_permute, 2, 1), ("k_count", lambda: e.k_count(sim._store), 2, 1),
             ("k_fill", lambda: e.k_fill(sim._store), 2, 1)]
    check = dict
    if not e.half:      # the stand-alone design experiment derives its half list from a full one
        kernels, check = halflist_experiment(sim)
        items += [(f"halfexp_{name}", fn, B, 1) for name, fn in kernels.items()]
    if args.variants:
        # variants through the public API: what each piece of physics costs inside k_step
        def variant(model, floor=True, spread=1.0):
            xs = x.copy()
            xs[:, 2] *= spread
            v = td.Simulation(_scene(td, xs, r, floor=floor), model, dt=DT, skin=SKIN)
            v.run(steps=20)
            return v
        vs = {"no_floor": variant(td.models.hertz_mindlin(), floor=False),
              "hertz_damping_only": variant(models.ContactModel(normal=models.NormalHertz(),
                                                                damping=models.DampingRestitution())),
              "hertz_only": variant(models.ContactModel(normal=models.NormalHertz())),
              # the bed stretched vertically by 1.2: gaps of a few µm < skin, same lists, nothing touches
              "no_contacts": variant(td.models.hertz_mindlin(), spread=1.2)}
        for name, v in vs.items():
            items.append((f"variant_{name}_k_step", k_step_of(v), B, 1))
            res[f"variant_{name}_entries_per_particle"] = int(v.engine.total[None]) / n
            res[f"variant_{name}_contacts_per_particle"] = _contacts_per_particle(v)[0]
    times = {name: [] for name, *_ in items}
    cpu = {name: [] for name, *_ in items}
    for _, fn, _, _ in items:
        fn()
    for _ in range(args.reps):
        for name, fn, calls, per in items:
            ti.sync()
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(calls):
                fn()
            ti.sync()
            times[name].append((time.perf_counter() - t0) / (calls * per))
            cpu[name].append((time.process_time() - c0) / (calls * per))
    for name, *_ in items:
        unit, f = ("ms", 1e3) if name in ("rebuild", "k_save_old", "k_sort", "k_permute", "k_count", "k_fill") \
            else ("us", 1e6)
        res[f"{name}_{unit}_min"] = f * min(times[name])
        res[f"{name}_{unit}_median"] = f * float(np.median(times[name]))
        res[f"{name}_cpu_over_wall"] = float(np.sum(cpu[name]) / np.sum(times[name]))
    res.update(check())
    res["list"] = args.list
    res["entries"] = int(e.total[None])
    print("RESULT " + json.dumps(res), flush=True)


def halflist_experiment(sim):
    """Stand-alone re-implementations of the Hertz–Mindlin pair loop (not the engine's code) on the
    engine's own neighbour list, to measure design options side by side:
    full_gather  full list, per-particle gather (the engine's design; each pair evaluated twice);
    half_atomic  half list, float atomics on both partners (each pair once);
    two_pass     half list into a pair-force buffer, then a gather through the full list (no atomics);
    full_fast    full_gather with fewer square roots (see pair_fast).
    Closed-form EDEM damping; the physics of all four agrees to rounding (checked)."""
    import taichi as ti
    from taichidem import runtime
    real = runtime.real()
    e = sim.engine
    n = sim.n_particles
    st = e.nb_start.to_numpy()[: n + 1]
    jj = sim._store.j.to_numpy()[: st[n]]
    rows = np.repeat(np.arange(n), np.diff(st))
    half = jj > rows
    hj = jj[half]
    hst = np.concatenate([[0], np.cumsum(np.bincount(rows[half], minlength=n))]).astype(np.int32)
    E = YOUNG / (2 * (1 - POISSON ** 2))
    Gs = 1.0 / (2 * 2 * (2 - POISSON) * (1 + POISSON) / YOUNG)
    lne = math.log(RESTITUTION)
    beta = lne / math.sqrt(lne ** 2 + math.pi ** 2)
    C = -2 * math.sqrt(5 / 6) * beta
    Lx, Ly = BOX[0], BOX[1]
    v3 = ti.types.vector(3, real)
    x = ti.Vector.field(3, real, n); v = ti.Vector.field(3, real, n); w = ti.Vector.field(3, real, n)
    r = ti.field(real, n); m = ti.field(real, n)
    f = ti.Vector.field(3, real, n); tq = ti.Vector.field(3, real, n)
    sF = ti.field(ti.i32, n + 1); jF = ti.field(ti.i32, max(1, len(jj))); hF = ti.Vector.field(3, real, max(1, len(jj)))
    sH = ti.field(ti.i32, n + 1); jH = ti.field(ti.i32, max(1, len(hj))); hH = ti.Vector.field(3, real, max(1, len(hj)))
    npr = np.float64 if real == ti.f64 else np.float32
    x.from_numpy(e.x.to_numpy()[:n].astype(npr)); v.from_numpy(e.v.to_numpy()[:n].astype(npr))
    w.from_numpy(e.w.to_numpy()[:n].astype(npr)); r.from_numpy(e.r.to_numpy()[:n].astype(npr))
    m.from_numpy(e.m.to_numpy()[:n].astype(npr))
    sF.from_numpy(st.astype(np.int32)); jF.from_numpy(jj.astype(np.int32))
    sH.from_numpy(hst); jH.from_numpy(hj.astype(np.int32))
    dt = DT
    # two-pass variant: each pair evaluated once into a pair buffer (half list), then gathered per
    # particle through the full list (no atomics); map full entry -> half entry
    hkeys = rows[half].astype(np.int64) * n + hj
    order = np.argsort(hkeys)
    fkeys = np.minimum(rows, jj).astype(np.int64) * n + np.maximum(rows, jj)
    pos = np.searchsorted(hkeys[order], fkeys)
    pos = np.minimum(pos, len(order) - 1)
    found = hkeys[order][pos] == fkeys
    hmap = np.where(found, order[pos], -1).astype(np.int32)
    sgn = np.where(rows < jj, 1.0, -1.0)
    mapF = ti.field(ti.i32, max(1, len(jj))); sgnF = ti.field(real, max(1, len(jj)))
    mapF.from_numpy(hmap); sgnF.from_numpy(sgn.astype(npr))
    PF = ti.Vector.field(3, real, max(1, len(hj))); PT = ti.Vector.field(3, real, max(1, len(hj)))
    hP = ti.Vector.field(3, real, max(1, len(hj)))
    hQ = ti.Vector.field(3, real, max(1, len(jj)))
    sq2E, sq8G = math.sqrt(2 * E), math.sqrt(8 * Gs)

    @ti.func
    def pair(a, b, h):
        d = x[a] - x[b]
        d[0] -= Lx * ti.round(d[0] / Lx)
        d[1] -= Ly * ti.round(d[1] / Ly)
        dist = d.norm()
        delta = r[a] + r[b] - dist
        Fc = v3(0.0, 0.0, 0.0)
        ft = v3(0.0, 0.0, 0.0)
        nrm = v3(0.0, 0.0, 1.0)
        if delta > 0 and dist > 0:
            nrm = d / dist
            vrel = v[a] - v[b] - (r[a] * w[a] + r[b] * w[b]).cross(nrm)
            vn = vrel.dot(nrm)
            vt = vrel - vn * nrm
            Rs = r[a] * r[b] / (r[a] + r[b])
            ms = m[a] * m[b] / (m[a] + m[b])
            aa = ti.sqrt(Rs * delta)
            kn = 2.0 * E * aa
            fn = ti.max(4.0 / 3.0 * E * aa * delta - C * ti.sqrt(kn * ms) * vn, 0.0)
            len0 = h.norm()
            h -= h.dot(nrm) * nrm
            len1 = h.norm()
            if len1 > 0:
                h *= len0 / len1
            h += vt * dt
            kt = 8.0 * Gs * aa
            ft = -kt * h - C * ti.sqrt(kt * ms) * vt
            lim = 0.5 * fn
            fm = ft.norm()
            if fm > lim:
                ft *= lim / fm
                h = -ft / kt
            Fc = fn * nrm + ft
        else:
            h = v3(0.0, 0.0, 0.0)
        return Fc, ft, nrm, h

    @ti.func
    def pair_fast(a, b, h):
        """The same force law with fewer square roots: squared-distance test before the sqrt, cheap
        periodic wrap (|d| < L), one sqrt for both dashpots, one for the history projection and none
        for the Coulomb test while sticking."""
        d = x[a] - x[b]
        if d[0] > 0.5 * Lx:
            d[0] -= Lx
        elif d[0] < -0.5 * Lx:
            d[0] += Lx
        if d[1] > 0.5 * Ly:
            d[1] -= Ly
        elif d[1] < -0.5 * Ly:
            d[1] += Ly
        d2 = d.dot(d)
        R = r[a] + r[b]
        Fc = v3(0.0, 0.0, 0.0)
        ft = v3(0.0, 0.0, 0.0)
        nrm = v3(0.0, 0.0, 1.0)
        if d2 < R * R and d2 > 0:
            dist = ti.sqrt(d2)
            nrm = d * (1.0 / dist)
            delta = R - dist
            vrel = v[a] - v[b] - (r[a] * w[a] + r[b] * w[b]).cross(nrm)
            vn = vrel.dot(nrm)
            vt = vrel - vn * nrm
            Rs = r[a] * r[b] / R
            ms = m[a] * m[b] / (m[a] + m[b])
            aa = ti.sqrt(Rs * delta)
            q = ti.sqrt(aa * ms)
            fn = ti.max(4.0 / 3.0 * E * aa * delta - C * sq2E * q * vn, 0.0)
            l0 = h.dot(h)
            h -= h.dot(nrm) * nrm
            l1 = h.dot(h)
            if l1 > 0:
                h *= ti.sqrt(l0 / l1)
            h += vt * dt
            kt = 8.0 * Gs * aa
            ft = -kt * h - C * sq8G * q * vt
            lim = 0.5 * fn
            f2 = ft.dot(ft)
            if f2 > lim * lim:
                ft *= lim / ti.sqrt(f2)
                h = -ft / kt
            Fc = fn * nrm + ft
        else:
            h = v3(0.0, 0.0, 0.0)
        return Fc, ft, nrm, h

    @ti.kernel
    def k_full_fast():
        for a in range(n):
            F = v3(0.0, 0.0, 0.0)
            T = v3(0.0, 0.0, 0.0)
            for k in range(sF[a], sF[a + 1]):
                Fc, ft, nrm, h = pair_fast(a, jF[k], hQ[k])
                hQ[k] = h
                F += Fc
                T += (-r[a] * nrm).cross(ft)
            f[a] = F
            tq[a] = T

    @ti.kernel
    def k_pairs():
        for a in range(n):
            for k in range(sH[a], sH[a + 1]):
                Fc, ft, nrm, h = pair(a, jH[k], hP[k])
                hP[k] = h
                PF[k] = Fc
                PT[k] = nrm.cross(ft)

    @ti.kernel
    def k_gather():
        for a in range(n):
            F = v3(0.0, 0.0, 0.0)
            T = v3(0.0, 0.0, 0.0)
            for k in range(sF[a], sF[a + 1]):
                q = mapF[k]
                if q >= 0:
                    F += sgnF[k] * PF[q]
                    T -= r[a] * PT[q]
            f[a] = F
            tq[a] = T

    def k_two_pass():
        k_pairs()
        k_gather()

    @ti.kernel
    def k_full():
        for a in range(n):
            F = v3(0.0, 0.0, 0.0)
            T = v3(0.0, 0.0, 0.0)
            for k in range(sF[a], sF[a + 1]):
                Fc, ft, nrm, h = pair(a, jF[k], hF[k])
                hF[k] = h
                F += Fc
                T += (-r[a] * nrm).cross(ft)
            f[a] = F
            tq[a] = T

    @ti.kernel
    def k_half():
        for a in range(n):
            f[a] = v3(0.0, 0.0, 0.0)
            tq[a] = v3(0.0, 0.0, 0.0)
        for a in range(n):
            F = v3(0.0, 0.0, 0.0)
            T = v3(0.0, 0.0, 0.0)
            for k in range(sH[a], sH[a + 1]):
                b = jH[k]
                Fc, ft, nrm, h = pair(a, b, hH[k])
                hH[k] = h
                F += Fc
                T += (-r[a] * nrm).cross(ft)
                f[b] -= Fc                              # atomic scatter to the partner
                tq[b] += (-r[b] * nrm).cross(ft)
            f[a] += F
            tq[a] += T

    def check():
        out = {"halfexp_entries_half": int(len(hj)), "halfexp_pairs_unmatched": int(np.count_nonzero(~found))}
        k_full()
        f_full, t_full = f.to_numpy(), tq.to_numpy()
        scale, tscale = float(np.abs(f_full).max()) or 1.0, float(np.abs(t_full).max()) or 1.0
        for name, fn in (("half_atomic", k_half), ("two_pass", k_two_pass), ("full_fast", k_full_fast)):
            fn()
            out[f"halfexp_{name}_max_force_diff_rel"] = float(np.abs(f.to_numpy() - f_full).max() / scale)
            out[f"halfexp_{name}_max_torque_diff_rel"] = float(np.abs(tq.to_numpy() - t_full).max() / tscale)
        return out

    return {"full_gather": k_full, "half_atomic": k_half, "two_pass": k_two_pass, "full_fast": k_full_fast}, check


# ---------------------------------------------------------------------------------- driver
def _child(argv, timeout=900, script=None):
    """Run ``script`` (default: this file) with ``argv`` in a fresh Python process and return the JSON of
    its ``RESULT`` line (every configuration gets its own ``td.init``)."""
    p = subprocess.run([sys.executable, os.path.abspath(script or __file__)] + argv, capture_output=True, text=True,
                       timeout=timeout)
    for ln in p.stdout.splitlines():
        if ln.startswith("RESULT "):
            return json.loads(ln[7:])
    raise RuntimeError(f"child {argv} failed:\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")


def machine():
    model = ""
    with open("/proc/cpuinfo") as f:
        for ln in f:
            if ln.startswith("model name"):
                model = ln.split(":", 1)[1].strip()
                break
    flags = ""
    with open("/proc/cpuinfo") as f:
        for ln in f:
            if ln.startswith("flags"):
                flags = " ".join(fl for fl in ("avx2", "avx512f", "fma") if fl in ln.split())
                break
    import taichi
    return {"nproc": os.cpu_count(), "cpu_model": model, "cpu_flags": flags, "python": platform.python_version(),
            "taichi": ".".join(map(str, taichi.__version__)), "loadavg_before": os.getloadavg(),
            "liggghts": "LIGGGHTS-PUBLIC 3.8.0 (Debian 3.8.0+repack1-9+b2)"}


def main_all(args):
    t_start = time.perf_counter()
    if not os.path.exists(BED) or args.reprepare:
        print("preparing the bed ...", flush=True)
        subprocess.run([sys.executable, os.path.abspath(__file__), "prepare"], check=True)
    x, r = load_bed()
    bed = bed_stats(x, r)
    b = np.load(BED)
    bed.update(contacts_per_particle_prepared=float(b["contacts_per_particle"]), v_rms_prepared=float(b["v_rms"]))
    info = {"machine": machine(), "bed": bed,
            "parameters": {"radius_m": RADIUS, "density": DENSITY, "youngs_modulus_Pa": YOUNG, "poisson": POISSON,
                           "restitution": RESTITUTION, "friction": FRICTION, "dt_s": DT, "skin_m": SKIN,
                           "box_m": BOX, "gravity": G, "steps": args.steps, "warmup_steps": args.warmup},
            "rounds": []}
    import taichidem
    info["taichidem_source"] = os.path.dirname(taichidem.__file__)
    configs = [("td", "f32", 1), ("td", "f32", 2), ("td", "f64", 1), ("td", "f64", 2), ("lig", 1), ("lig", 2)]
    for rnd in range(args.rounds):
        rows = []
        for c in configs:
            if c[0] == "td":
                pos_out = os.path.join(CACHE, f"td_final_{c[1]}_{c[2]}.npy")
                lst = "half"
                res = _child(["td", "--precision", c[1], "--threads", str(c[2]), "--steps", str(args.steps),
                              "--warmup", str(args.warmup), "--chunk", str(args.chunk), "--positions-out", pos_out,
                              "--list", lst])
                res["_final"] = np.load(pos_out)
                res["list"] = lst
                label = f"taichidem {c[1]} {c[2]} thr"
            else:
                res = run_liggghts(c[1], args.steps, args.warmup, args.chunk, f"np{c[1]}")
                label = f"LIGGGHTS {c[1]} rank{'s' if c[1] > 1 else ''}"
            res["label"] = label
            res["loadavg_1min_after"] = os.getloadavg()[0]
            print(f"round {rnd + 1}: {label:24s} {res['particle_steps_per_s']:.3e} particle-steps/s "
                  f"({res['us_per_step']:.0f} us/step), contacts/particle {res['contacts_per_particle']:.3f}, "
                  f"rebuilds {res['rebuilds_timed']}", flush=True)
            rows.append(res)
        # physical agreement: final positions (both codes start from the same bed at rest)
        def mi(d):
            d = d.copy()
            d[:, :2] -= np.array(BOX[:2]) * np.round(d[:, :2] / np.array(BOX[:2]))
            return np.linalg.norm(d, axis=1)

        ref = [rw for rw in rows if rw["label"] == "LIGGGHTS 1 rank"][0]["_final"]
        for rw in rows:
            fin = rw.pop("_final")
            d = mi(fin - x)
            rw["max_disp_from_bed_m"] = float(d.max())
            rw["rms_disp_from_bed_m"] = float(np.sqrt(np.mean(d * d)))
            dl = mi(fin - ref)
            rw["max_diff_vs_liggghts_1rank_m"] = float(dl.max())
            rw["rms_diff_vs_liggghts_1rank_m"] = float(np.sqrt(np.mean(dl * dl)))
        info["rounds"].append(rows)
    run_profiles(args, info)
    info["total_wall_s"] = time.perf_counter() - t_start
    os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(info, f, indent=1, default=float)
    report(info)


def run_profiles(args, info):
    print("profiling ...", flush=True)
    t0 = time.perf_counter()
    info["profile"] = [_child(["profile", "--precision", p, "--threads", "2", "--steps", str(args.profile_steps),
                               "--warmup", str(args.warmup), "--reps", str(args.reps)] + (["--variants"] if p == "f32" else []))
                       for p in ("f32", "f64")]
    info["profile_wall_s"] = time.perf_counter() - t0
    info["profile_loadavg_after"] = os.getloadavg()


def report(info):
    print(f"\nN = {info['bed']['n']}, dt = {DT} s, steps = {info['parameters']['steps']}")
    for k, rows in enumerate(info["rounds"]):
        ref = {rw["label"]: rw["particle_steps_per_s"] for rw in rows}
        l1, l2 = ref["LIGGGHTS 1 rank"], ref["LIGGGHTS 2 ranks"]
        print(f"round {k + 1}")
        for rw in rows:
            v = rw["particle_steps_per_s"]
            print(f"  {rw['label']:24s} {v:.3e} (best chunk {rw['best_chunk_particle_steps_per_s']:.3e})  "
                  f"x{v / l1:.2f} of LIGGGHTS-1, x{v / l2:.2f} of LIGGGHTS-2  contacts {rw['contacts_per_particle']:.3f}"
                  f"  max disp {rw['max_disp_from_bed_m']:.2e} m  load {rw['loadavg_1min_after']:.1f}")
    for p in info["profile"]:
        print(json.dumps(p, indent=1))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    a = ap
    a.add_argument("--steps", type=int, default=1000, help="timed steps per configuration")
    a.add_argument("--warmup", type=int, default=200)
    a.add_argument("--rounds", type=int, default=2)
    a.add_argument("--chunk", type=int, default=100, help="steps per timed chunk (best/median chunk reported)")
    a.add_argument("--profile-steps", type=int, default=50, help="calls per timed block in the profile")
    a.add_argument("--reps", type=int, default=5, help="interleaved repetitions in the profile")
    a.add_argument("--profile-only", action="store_true",
                   help="rerun only the profile and replace it in an existing results file")
    a.add_argument("--quick", action="store_true", help="one round of 200 steps")
    a.add_argument("--reprepare", action="store_true", help="rebuild the cached bed")
    a.add_argument("--out", default=RESULTS)
    p = sub.add_parser("prepare")
    p.add_argument("--threads", type=int, default=2)
    for name in ("td", "profile"):
        p = sub.add_parser(name)
        p.add_argument("--precision", default="f32")
        p.add_argument("--threads", type=int, default=2)
        p.add_argument("--steps", type=int, default=1000)
        p.add_argument("--warmup", type=int, default=200)
        p.add_argument("--positions-out", default="")
        p.add_argument("--chunk", type=int, default=100)
        p.add_argument("--variants", action="store_true", help="profile: also model/scene variants")
        p.add_argument("--reps", type=int, default=5, help="profile: interleaved repetitions")
        p.add_argument("--list", choices=["half", "full"], default="half",
                       help="neighbour list: half (default) or the two-sided full list")
    args = ap.parse_args()
    if args.cmd == "prepare":
        prepare(args)
    elif args.cmd == "td":
        td_child(args)
    elif args.cmd == "profile":
        profile_child(args)
    else:
        if args.quick:
            args.steps, args.rounds, args.profile_steps, args.chunk, args.reps = 300, 1, 20, 100, 2
            args.out = os.path.join(CACHE, "throughput_quick.json")
        if args.profile_only:
            with open(args.out) as f:
                info = json.load(f)
            run_profiles(args, info)
            with open(args.out, "w") as f:
                json.dump(info, f, indent=1, default=float)
            report(info)
        else:
            main_all(args)


if __name__ == "__main__":
    main()
