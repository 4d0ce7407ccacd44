"""Throughput of taichidem vs LIGGGHTS on a settled bed of spheres (CPU), through the public API.

Run:  python benchmarks/bench_throughput.py                      # 50,000 spheres, Hertz–Mindlin, f32/f64
                                                                 # x 1/2 threads + LIGGGHTS 1/2 ranks
      python benchmarks/bench_throughput.py --quick              # one short round (smoke test)
      python benchmarks/bench_throughput.py --n 10000 --model ct --configs f64:1:full f64:1:half \
          f64:2:full f64:2:half --rounds 3 --no-liggghts         # constant-torque rolling, both layouts
      python benchmarks/bench_throughput.py --source before=/path/to/old/checkout --source after=.  ...
                                                                 # two code versions, alternately

What it does
  1. ``prepare`` (once; cached in benchmarks/cache/, not committed): 50,000 steel-like spheres of radius
     30 µm on a jittered FCC lattice (``insertion.lattice_fill`` at volume fraction 0.55) in a box
     2.4 x 2.4 x 2.4 mm periodic in x and y with a floor plane at z = 0, compressed by gravity with
     taichidem (f64): stage A under 300 g (dt 8e-8 s) so that the lattice closes in a few thousand
     steps; stage B at 1 g (dt 5e-8 s), quenched (velocities zeroed) every 50 then 200 steps while the
     bed expands elastically; stage C at 1 g, quenched at kinetic-energy peaks (the slow mode is the
     elastic column, period ~7000 steps). The final positions are the benchmark state. ``--n N`` other
     than 50,000: the bed of ``bench_scaling.py`` for that N (prepared the same way in a periodic box of
     the same aspect ratio, cached in benchmarks/cache/scaling_N/).
  2. taichidem: every configuration (precision, threads, list layout, code version) runs in its own
     subprocess (``td.init`` re-initialises Taichi): a ``td.Simulation`` of the bed with the chosen
     model (``--model``: ``hm`` Hertz–Mindlin, ``ct`` plus EDEM constant-torque rolling,
     ``ct-liggghts`` plus LIGGGHTS's ``cdt`` form, ``epsd`` plus elastic–plastic rolling; zero velocities
     and history), the engine's default path choice, warm-up (compilation, first rebuild, first contacts,
     the path chooser's trial blocks), then ``sim.run`` timed in chunks: wall time, CPU time of the
     process and the blocks each path ran (``Simulation.step_paths``).
  3. LIGGGHTS 3.8 (``benchmarks/liggghts/in.throughput``) on the same particles, same constants, same dt
     and skin (``rolling_friction cdt`` for the rolling models), at 1 and 2 MPI ranks; timed by its own
     "Loop time" lines. Needs ``liggghts`` and ``mpirun`` on the PATH (``--no-liggghts`` skips it).
  4. The configurations run interleaved, ``--rounds`` times (the machine is shared), then a profile
     through the public API: the cost of each piece of physics (model variants on the same bed, one
     process, interleaved ``sim.run`` blocks).
Results: benchmarks/results/throughput.json (numbers; ``--out``) and printed tables; the write-up with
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
ROLLING_FRICTION = 0.1          # [-] μ_r of the rolling models (--model ct, ct-liggghts, epsd)
G = 9.81                        # [m/s^2]
DT = 5e-8                       # [s] = 0.158 Rayleigh times (T_R = 3.16e-7 s for these constants)
SKIN = 0.3 * RADIUS             # [m] the skin of both codes (taichidem's own default is r_min)
PREP_G, PREP_DT = 300 * G, 8e-8  # fast compression of the lattice (preparation only)


def _material(td):
    return td.Material("steel", density=DENSITY, youngs_modulus=YOUNG, poisson_ratio=POISSON,
                       restitution=RESTITUTION, friction=FRICTION, rolling_friction=ROLLING_FRICTION)


def _scene(td, x, r, v=None, w=None, gravity=G, floor=True, box=None):
    mat = _material(td)
    sc = td.Scene(bounds=([0, 0, 0], BOX if box is None else box), periodic=(True, True, False),
                  gravity=(0, 0, -gravity))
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
    """Set all velocities to zero (preparation only: removes kinetic energy, like a FIRE relaxation),
    through the checkpoint API (the contact history stays)."""
    st = sim.state_dict()
    for k in ("v", "vp", "w", "wp"):
        st["fields"][k][...] = 0.0
    sim.load_state_dict(st)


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


# ---------------------------------------------------------------------------------- beds of other sizes
def bed(n=N_TARGET):
    """(positions [m], radii [m], box [m]) of the settled bed of about ``n`` spheres: the 50,000 bed, or
    ``bench_scaling.py``'s bed of that size (prepared there on first use, a few minutes)."""
    if n == N_TARGET:
        x, r = load_bed()
        return x, r, BOX
    c = os.path.join(CACHE, f"scaling_{n}", "bed.npz")
    if not os.path.exists(c):
        subprocess.run([sys.executable, os.path.join(HERE, "bench_scaling.py"), "prepare", "--n", str(n)], check=True)
    b = np.load(c)
    side = float(b["side"])
    return b["position"], b["radius"], (side, side, side)


# ---------------------------------------------------------------------------------- 2. taichidem
def model_of(td, name):
    """The contact model called ``name`` (``--model``)."""
    M = td.models
    base = dict(normal=M.NormalHertz(), damping=M.DampingRestitution(), tangential=M.TangentialMindlin())
    if name == "hm":
        return td.models.hertz_mindlin()
    if name == "ct":
        return M.ContactModel(**base, rolling=M.RollingConstantTorque())
    if name == "ct-liggghts":
        return M.ContactModel(**base, rolling=M.RollingConstantTorque(convention="liggghts"))
    if name == "epsd":
        return M.ContactModel(**base, rolling=M.RollingEPSD())
    if name == "hertz":
        return M.ContactModel(normal=M.NormalHertz())
    if name == "hertz-damping":
        return M.ContactModel(normal=M.NormalHertz(), damping=M.DampingRestitution())
    raise ValueError(f"bench_throughput: model={name!r} must be one of {MODELS}")


MODELS = ("hm", "ct", "ct-liggghts", "epsd", "hertz", "hertz-damping")
LAYOUTS = {"auto": None, "half": True, "full": False}


#: --path: ``auto`` the engine's block-by-block choice (what a user gets), ``parallel`` the parallel
#: path only (``serial_below=0``: k_block_threaded on the half list, per-step k_step on the full list)
PATHS = {"auto": None, "parallel": 0}


def _simulation(td, model, layout, n, floor=True, spread=1.0, path="auto"):
    x, r, box = bed(n)
    x = x.copy()
    x[:, 2] *= spread
    return td.Simulation(_scene(td, x, r, floor=floor, box=box), model_of(td, model), dt=DT, skin=SKIN,
                         half_list=LAYOUTS[layout], serial_below=PATHS[path])


def _warm(sim, warmup):
    # the default path choice (engine.PathChooser) tries both block paths in its first six blocks: warm up
    # through them, so that the timed steps show the settled choice
    sim.run(steps=max(warmup, 7 * sim.engine.pose_block))


def td_child(args):
    import taichidem as td
    _quiet()
    td.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    t0 = time.perf_counter()
    sim = _simulation(td, args.model, args.layout, args.n, path=args.path)
    x0 = sim.snapshot()["position"]
    box = bed(args.n)[2]
    _warm(sim, args.warmup)
    t_build = time.perf_counter() - t0
    nb0 = sim.n_rebuilds
    paths0 = dict(sim.step_paths)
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
    dx[:, :2] -= np.array(box[:2]) * np.round(dx[:, :2] / np.array(box[:2]))
    n = sim.n_particles
    steps = len(chunks) * args.chunk
    out = {"code": "taichidem", "source": os.path.dirname(td.__file__), "model": args.model, "path": args.path,
           "half_list": bool(sim.engine.half),
           "precision": args.precision, "threads": args.threads, "n": n,
           "steps": steps, "wall_s": wall, "particle_steps_per_s": n * steps / wall,
           "us_per_step": 1e6 * wall / steps, "cpu_s": cpu, "cpu_over_wall": cpu / wall,
           "particle_steps_per_cpu_s": n * steps / cpu, "chunk_steps": args.chunk, "chunk_s": chunks,
           "best_chunk_particle_steps_per_s": n * args.chunk / min(chunks),
           "median_chunk_particle_steps_per_s": n * args.chunk / float(np.median(chunks)),
           "step_paths_timed": {k: v - paths0.get(k, 0) for k, v in sim.step_paths.items()},
           "rebuilds_timed": sim.n_rebuilds - nb0, "rebuilds_total": sim.n_rebuilds,
           "setup_and_warmup_s": t_build, "contacts_per_particle": cpp, "wall_contacts_per_particle": wcp,
           "kinetic_energy_J": sim.kinetic_energy(), "mean_z": float(s["position"][:, 2].mean()),
           "max_z": float(s["position"][:, 2].max()), "max_disp_m": float(np.linalg.norm(dx, axis=1).max()),
           "skin_m": sim.skin, "dt_s": sim.dt}
    if args.positions_out:
        np.save(args.positions_out, s["position"])
    print("RESULT " + json.dumps(out, default=str), flush=True)


# ---------------------------------------------------------------------------------- 3. LIGGGHTS
def write_liggghts_data(path, x, r, box=BOX):
    n = len(r)
    with open(path, "w") as f:
        f.write("LIGGGHTS data file: settled bed from benchmarks/bench_throughput.py\n\n")
        f.write(f"{n} atoms\n1 atom types\n\n")
        f.write(f"0 {box[0]!r} xlo xhi\n0 {box[1]!r} ylo yhi\n0 {box[2]!r} zlo zhi\n\nAtoms\n\n")
        xs = x.copy()
        xs[:, :2] = np.mod(xs[:, :2], np.array(box[:2]))
        for i in range(n):
            f.write("%d 1 %.17g %.17g %.17g %.17g %.17g\n" % (i + 1, 2 * r[i], DENSITY, xs[i, 0], xs[i, 1], xs[i, 2]))


#: LIGGGHTS's rolling model for the --model values it runs (its cdt is taichidem's convention="liggghts";
#: the EDEM form, ct, has no LIGGGHTS counterpart and is compared with cdt, as a user would)
LIGGGHTS_ROLLING = {"hm": "off", "ct": "cdt", "ct-liggghts": "cdt"}


def run_liggghts(ranks, steps, warmup, chunk, tag, n=N_TARGET, model="hm"):
    x, r, box = bed(n)
    data = os.path.join(CACHE, f"bed_{n}.data")
    write_liggghts_data(data, x, r, box)
    nch = steps // chunk
    dump = os.path.join(CACHE, f"liggghts_final_{tag}.txt")
    var = {"data": data, "E": YOUNG, "nu": POISSON, "e": RESTITUTION, "mu": FRICTION, "dt": DT, "skin": SKIN,
           "g": G, "warm": warmup, "chunk": chunk, "nrest": nch - 1, "dump": dump,
           "roll": LIGGGHTS_ROLLING.get(model), "mur": ROLLING_FRICTION}
    if model not in LIGGGHTS_ROLLING:
        raise ValueError(f"bench_throughput: LIGGGHTS runs --model {' or '.join(LIGGGHTS_ROLLING)}, not {model!r}")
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
    return {"code": "liggghts", "ranks": ranks, "model": model, "n": n, "steps": nch * chunk, "wall_s": lt,
            "particle_steps_per_s": n * nch * chunk / lt, "us_per_step": 1e6 * lt / (nch * chunk),
            "chunk_steps": chunk, "chunk_s": chunks,
            "best_chunk_particle_steps_per_s": n * chunk / min(chunks),
            "median_chunk_particle_steps_per_s": n * chunk / float(np.median(chunks)),
            "rebuilds_timed": builds,
            "contacts_per_particle": end[4] / n, "contacts_per_particle_start": start[4] / n,
            "kinetic_energy_J": end[2] + end[3], "mean_z": end[5], "max_z": end[6],
            "time_breakdown_s": parts, "final_positions_file": dump, "_final": fin[:, 1:4]}


# ---------------------------------------------------------------------------------- 4. profile
#: the profile's variants: (name, model, list layout, floor, vertical stretch of the bed)
VARIANTS = [("hm", "hm", "auto", True, 1.0), ("hm_full_list", "hm", "full", True, 1.0),
            ("ct", "ct", "auto", True, 1.0), ("ct_full_list", "ct", "full", True, 1.0),
            ("ct_liggghts", "ct-liggghts", "auto", True, 1.0), ("epsd", "epsd", "auto", True, 1.0),
            ("hertz_damping_only", "hertz-damping", "auto", True, 1.0), ("hertz_only", "hertz", "auto", True, 1.0),
            ("no_floor", "hm", "auto", False, 1.0),
            # the bed stretched vertically by 1.2: gaps of a few µm < skin, same lists, nothing touches
            ("no_contacts", "hm", "auto", True, 1.2)]


def profile_child(args):
    """What each piece of physics and each list layout costs: the model variants of :data:`VARIANTS` on
    the same bed, built in one process through the public API and timed by ``sim.run`` in blocks of
    ``--steps`` steps; the blocks of all variants are interleaved and repeated ``--reps`` times (the
    machine is shared), and the minimum and the median per step are reported with CPU time / wall time."""
    import taichidem as td
    _quiet()
    td.init(arch="cpu", precision=args.precision, cpu_threads=args.threads)
    sims = {}
    for name, model, layout, floor, spread in VARIANTS:
        sim = _simulation(td, model, layout, args.n, floor=floor, spread=spread)
        _warm(sim, args.warmup)
        sims[name] = sim
    n = next(iter(sims.values())).n_particles
    res = {"precision": args.precision, "threads": args.threads, "n": n, "block": args.steps, "reps": args.reps}
    times = {k: [] for k in sims}
    cpu = {k: [] for k in sims}
    for _ in range(args.reps):
        for name, sim in sims.items():
            t0, c0 = time.perf_counter(), time.process_time()
            sim.run(steps=args.steps)
            times[name].append((time.perf_counter() - t0) / args.steps)
            cpu[name].append((time.process_time() - c0) / args.steps)
    for name, sim in sims.items():
        res[f"{name}_us_per_step_min"] = 1e6 * min(times[name])
        res[f"{name}_us_per_step_median"] = 1e6 * float(np.median(times[name]))
        res[f"{name}_cpu_over_wall"] = float(np.sum(cpu[name]) / np.sum(times[name]))
        res[f"{name}_contacts_per_particle"] = _contacts_per_particle(sim)[0]
        res[f"{name}_half_list"] = bool(sim.engine.half)
        res[f"{name}_step_paths"] = dict(sim.step_paths)
    print("RESULT " + json.dumps(res, default=str), flush=True)


# ---------------------------------------------------------------------------------- driver
def _child(argv, timeout=900, script=None, source=None):
    """Run ``script`` (default: this file) with ``argv`` in a fresh Python process and return the JSON of
    its ``RESULT`` line (every configuration gets its own ``td.init``). ``source``: a checkout whose
    ``taichidem`` the child imports (on PYTHONPATH), for comparing code versions in one run."""
    env = None
    if source:
        env = dict(os.environ, PYTHONPATH=os.path.abspath(source) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, os.path.abspath(script or __file__)] + argv, capture_output=True, text=True,
                       timeout=timeout, env=env)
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
    import shutil
    import taichi
    lig = shutil.which("liggghts")
    return {"nproc": os.cpu_count(), "cpu_model": model, "cpu_flags": flags, "python": platform.python_version(),
            "taichi": ".".join(map(str, taichi.__version__)), "loadavg_before": os.getloadavg(),
            "liggghts": "LIGGGHTS-PUBLIC 3.8.0 (Debian 3.8.0+repack1-9+b2)" if lig else "not installed"}


def _configs(args):
    """The configurations of a round: (label, kind, options). taichidem tokens
    ``PRECISION:THREADS[:LAYOUT[:PATH]]`` (LAYOUT auto, half or full; PATH auto or parallel), once per
    ``--source``; LIGGGHTS 1 and 2 ranks unless ``--no-liggghts``."""
    out = []
    sources = args.source or [None]
    for tok in args.configs:
        prec, thr, *rest = tok.split(":")
        layout = rest[0] if rest else "auto"
        path = rest[1] if len(rest) > 1 else "auto"
        if prec not in ("f32", "f64") or layout not in LAYOUTS or path not in PATHS or not thr.isdigit():
            raise SystemExit(f"bench_throughput: --configs {tok!r} must be PRECISION:THREADS[:LAYOUT[:PATH]] with "
                             f"PRECISION f32 or f64, LAYOUT one of {sorted(LAYOUTS)}, PATH one of {sorted(PATHS)}")
        for src in sources:
            name, src_path = (src.split("=", 1) if src else ("", None))
            label = f"taichidem {prec} {thr} thr" + (f" {layout}" if layout != "auto" else "") + \
                (f" {path}" if path != "auto" else "") + (f" [{name}]" if name else "")
            out.append((label, "td", {"precision": prec, "threads": int(thr), "layout": layout, "path": path,
                                      "source": src_path}))
    if not args.no_liggghts:
        for ranks in (1, 2):
            out.append((f"LIGGGHTS {ranks} rank{'s' if ranks > 1 else ''}", "lig", {"ranks": ranks}))
    return out


def main_all(args):
    t_start = time.perf_counter()
    if args.n == N_TARGET and (not os.path.exists(BED) or args.reprepare):
        print("preparing the bed ...", flush=True)
        subprocess.run([sys.executable, os.path.abspath(__file__), "prepare"], check=True)
    if not args.no_liggghts and not shutil_which("liggghts"):
        raise SystemExit("bench_throughput: liggghts is not on the PATH (install it, or pass --no-liggghts)")
    x, r, box = bed(args.n)
    info = {"machine": machine(), "bed": bed_stats(x, r, box),
            "parameters": {"radius_m": RADIUS, "density": DENSITY, "youngs_modulus_Pa": YOUNG, "poisson": POISSON,
                           "restitution": RESTITUTION, "friction": FRICTION, "rolling_friction": ROLLING_FRICTION,
                           "model": args.model, "dt_s": DT, "skin_m": SKIN, "box_m": box, "gravity": G,
                           "steps": args.steps, "warmup_steps": args.warmup},
            "command": " ".join(sys.argv), "rounds": []}
    configs = _configs(args)
    for rnd in range(args.rounds):
        rows = []
        for label, kind, o in configs:
            tag = "".join(ch if ch.isalnum() else "_" for ch in label)
            if kind == "td":
                pos_out = os.path.join(CACHE, f"td_final_{tag}.npy")
                res = _child(["td", "--precision", o["precision"], "--threads", str(o["threads"]),
                              "--steps", str(args.steps), "--warmup", str(args.warmup), "--chunk", str(args.chunk),
                              "--positions-out", pos_out, "--layout", o["layout"], "--path", o["path"],
                              "--model", args.model,
                              "--n", str(args.n)], source=o["source"])
                res["_final"] = np.load(pos_out)
            else:
                res = run_liggghts(o["ranks"], args.steps, args.warmup, args.chunk, tag, n=args.n, model=args.model)
            res["label"] = label
            res["loadavg_1min_after"] = os.getloadavg()[0]
            print(f"round {rnd + 1}: {label:32s} {res['particle_steps_per_s']:.3e} particle-steps/s "
                  f"({res['us_per_step']:.0f} us/step), cpu/wall {res.get('cpu_over_wall', float('nan')):.2f}, "
                  f"contacts/particle {res['contacts_per_particle']:.3f}, rebuilds {res['rebuilds_timed']}, "
                  f"load {res['loadavg_1min_after']:.1f}", flush=True)
            rows.append(res)
        # physical agreement: final positions (every configuration starts from the same bed at rest)
        def mi(d):
            d = d.copy()
            d[:, :2] -= np.array(box[:2]) * np.round(d[:, :2] / np.array(box[:2]))
            return np.linalg.norm(d, axis=1)

        ref = rows[0]["_final"]
        for rw in rows:
            fin = rw.pop("_final")
            d = mi(fin - x)
            rw["max_disp_from_bed_m"] = float(d.max())
            rw["rms_disp_from_bed_m"] = float(np.sqrt(np.mean(d * d)))
            dl = mi(fin - ref)
            rw["max_diff_vs_first_config_m"] = float(dl.max())
            rw["rms_diff_vs_first_config_m"] = float(np.sqrt(np.mean(dl * dl)))
        info["rounds"].append(rows)
    if not args.no_profile:
        run_profiles(args, info)
    info["total_wall_s"] = time.perf_counter() - t_start
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(info, f, indent=1, default=float)
    report(info)


def shutil_which(name):
    import shutil
    return shutil.which(name)


def bed_stats(x, r, box=BOX):
    n = len(r)
    vol = float(np.sum(4 / 3 * math.pi * r ** 3))
    top = float(np.percentile(x[:, 2], 99))
    return {"n": n, "z_top_99": top, "phi_bulk": vol / (box[0] * box[1] * top)}


def run_profiles(args, info):
    print("profiling ...", flush=True)
    t0 = time.perf_counter()
    info["profile"] = [_child(["profile", "--precision", p, "--threads", "2", "--steps", str(args.profile_steps),
                               "--warmup", str(args.warmup), "--reps", str(args.reps), "--n", str(args.n)])
                       for p in ("f32", "f64")]
    info["profile_wall_s"] = time.perf_counter() - t0
    info["profile_loadavg_after"] = os.getloadavg()


def report(info):
    print(f"\nN = {info['bed']['n']}, model {info['parameters']['model']}, dt = {DT} s, "
          f"steps = {info['parameters']['steps']}")
    for k, rows in enumerate(info["rounds"]):
        first = rows[0]["particle_steps_per_s"]
        lig = [rw["particle_steps_per_s"] for rw in rows if rw["code"] == "liggghts"]
        print(f"round {k + 1}")
        for rw in rows:
            v = rw["particle_steps_per_s"]
            vs = f"x{v / max(lig):.2f} of LIGGGHTS's best" if lig else f"x{v / first:.2f} of the first"
            print(f"  {rw['label']:32s} {v:.3e} (best chunk {rw['best_chunk_particle_steps_per_s']:.3e})  {vs}"
                  f"  cpu/wall {rw.get('cpu_over_wall', float('nan')):.2f}  contacts {rw['contacts_per_particle']:.3f}"
                  f"  max disp {rw['max_disp_from_bed_m']:.2e} m  load {rw['loadavg_1min_after']:.1f}")
    for p in info.get("profile", []):
        print(json.dumps(p, indent=1))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    a = ap
    a.add_argument("--steps", type=int, default=1000, help="timed steps per configuration")
    a.add_argument("--warmup", type=int, default=200, help="warm-up steps (at least 7 blocks of steps)")
    a.add_argument("--rounds", type=int, default=2)
    a.add_argument("--chunk", type=int, default=100, help="steps per timed chunk (best/median chunk reported)")
    a.add_argument("--n", type=int, default=N_TARGET, help="bed size [spheres] (50,000, or bench_scaling's bed)")
    a.add_argument("--model", choices=MODELS, default="hm", help="contact model (hm: Hertz–Mindlin; ct: "
                   "+ constant-torque rolling, EDEM form; ct-liggghts: its LIGGGHTS cdt form; epsd)")
    a.add_argument("--configs", nargs="+", default=["f32:1", "f32:2", "f64:1", "f64:2"],
                   help="taichidem configurations PRECISION:THREADS[:LAYOUT[:PATH]], LAYOUT auto|half|full, "
                        "PATH auto|parallel")
    a.add_argument("--source", action="append", default=[],
                   help="NAME=PATH: also run every taichidem configuration with the taichidem of the checkout "
                        "PATH (repeatable; alternated within each round)")
    a.add_argument("--no-liggghts", action="store_true", help="skip the LIGGGHTS configurations")
    a.add_argument("--no-profile", action="store_true", help="skip the profile")
    a.add_argument("--profile-steps", type=int, default=50, help="steps per timed block in the profile")
    a.add_argument("--reps", type=int, default=5, help="interleaved repetitions in the profile")
    a.add_argument("--profile-only", action="store_true",
                   help="rerun only the profile and replace it in an existing results file")
    a.add_argument("--quick", action="store_true", help="one round of 300 steps")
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
        p.add_argument("--reps", type=int, default=5, help="profile: interleaved repetitions")
        p.add_argument("--n", type=int, default=N_TARGET)
        p.add_argument("--model", choices=MODELS, default="hm")
        p.add_argument("--layout", choices=sorted(LAYOUTS), default="auto",
                       help="neighbour list: auto (the model's default), half, or the two-sided full list")
        p.add_argument("--path", choices=sorted(PATHS), default="auto",
                       help="block path: auto (the engine's choice) or parallel (serial_below=0)")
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
