"""The gallery's seed studies at the seeds' own scale: what a point costs, a resumable background driver,
and the gallery tables.

Every headline point of seeds 002, 004, 000 and 001 is one *job*: one run of the seed's example script
(``examples/seed00N_*.py --scale seed``) for one point and one powder realisation, in its own process,
writing ``OUT/seed00N/<job>_r<k>/results.json`` (``OUT`` = ``examples/out/seed_scale``)::

    python examples/seed_scale.py measure 002 --steps 3000   # cost of one seed-scale point (no results)
    python examples/seed_scale.py list                       # the jobs and which are done
    python examples/seed_scale.py run                        # every job not yet done, cheapest seed first
    python examples/seed_scale.py summary --md tables.md     # the gallery tables from the finished jobs
    python examples/seed_scale.py restore --from-json docs/gallery/seed002_seed_scale.json   # on a new machine

``run`` takes the jobs one at a time (``--workers N``: N at a time, on N free cores; ``nice -n 19``,
one thread each: ``TAICHIDEM_THREADS=1``; ``--threads N``: N each), cheapest seed first, realisation 1 of every point of a seed
before realisation 2 (``--realisations``, default three), logs in ``OUT/logs/``, the state of each job
in ``OUT/status.json``. It is resumable by running the same command again: a finished job (its
``results.json`` exists) is skipped, and a job that was killed continues (before any new one starts)
from the checkpoint it writes every 20,000 steps into its ``ckpt/`` (the scripts' ``--checkpoint``; seed 000's packed beds,
about 5 CPU-minutes, start again). One driver at a time (``OUT/driver.pid``). ``run --json FILE``
rewrites ``FILE`` (the results of every finished job of the seeds run, as ``summary --json``) each time
a job finishes, so that a file kept in the repository holds every finished job at once; ``run --jobs
Vs80,Vs160`` takes only the jobs named (to fit what is left of a machine's time).

A checkpoint lives only as long as the machine that wrote it. On a new machine, ``restore`` writes the
finished jobs of a committed results JSON back into ``OUT`` (each into its realisation's folder, found
from the realisation number the results carry), and ``run`` then takes only the jobs not in it.

``measure`` runs the first ``--steps`` steps (after ``--warm`` steps that include compiling) of a
job in this process and extrapolates to the whole point: simulated time planned (settling at its cap)
over dt gives the steps; wall and CPU seconds per step give the hours.

SI units inside; the tables print µm, mm, mm/s, %.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT = os.path.join(HERE, "out", "seed_scale")
SCRIPTS = {"000": "seed000_passes.py", "001": "seed001_blade.py", "002": "seed002_roller.py",
           "003": "seed003_blade_adhesion.py", "004": "seed004_moisture.py"}
#: seeds in the order ``run`` takes them: cheapest per point first (measured, see docs/gallery.md)
ORDER = ("000", "004", "002", "001")
#: scripts whose blade studies checkpoint and resume (``--checkpoint``)
CHECKPOINTS = {"000", "001", "002", "003", "004"}


#: seed 001's seed-scale points: (gap [D], blade speed [m/s], bed length [D], PSD): PD against the gap at
#: 0.05 m/s and against the speed at 4 D on a 150 D bed (the seed's 600 D: its blade and heap kept), the
#: capped PSD (60-120 um, the seed's section 5.2.5) at 4 D and 0.05 m/s, and that reference point on 300 D
#: and 600 D beds (one realisation each) for the dependence on the bed length
POINTS_001 = ((1.5, 0.05, 150, "normal"), (2.5, 0.05, 150, "normal"), (4.0, 0.05, 150, "normal"),
              (4.0, 0.16, 150, "normal"), (4.0, 0.05, 150, "capped"), (4.0, 0.05, 300, "normal"),
              (4.0, 0.05, 600, "normal"))


def name_001(gap, speed, bed, psd) -> str:
    """The job name of a seed-001 point (``gap4_v0.05``, ``gap4_v0.05_capped``, ``gap4_v0.05_L300``)."""
    return f"gap{gap:g}_v{speed:g}" + ("_capped" if psd == "capped" else "") + (f"_L{bed}" if bed != 150 else "")


def jobs(scale: str = "seed") -> dict:
    """``{seed: [(job name, script arguments)]}``, the headline points of each seed at ``scale``
    (``seed``, or ``smoke`` to try the driver in a few minutes)."""
    if scale == "smoke":
        return {"002": [("Vs250", ["--point", "V_s=0.25"])],
                "004": [("dry", ["--gas", "off", "--rh", "0"])],
                "000": [("beds", ["--skip-passes"])],
                "001": [("gap4_v0.05", ["--point", "gap_D=4", "--point", "speed=0.05"])],
                "003": [("ref", ["--only", "reference"])]}
    return {
        # the seed's V_s sweep (phi-bar 0.51 -> 0.43, S 0.048 -> 0.084 over 40 -> 160 mm/s)
        "002": [(f"Vs{v * 1e3:.0f}", ["--only", "V_s", "--point", f"V_s={v}"]) for v in (0.04, 0.08, 0.16)],
        # RH 0 / 50 / 100 % without the gas, 0 / 100 % with it
        # on a quarter of the seed's 350 D (~8,000 grains instead of 32,213; docs/gallery.md, seed-scale runs)
        # and the seed's own check: the porosity of dry grains settled in a box (0.48 in the seed)
        "004": [(f"rh{rh * 100:.0f}_{g}", ["--gas", g, "--rh", f"{rh}", "--length-fraction", "0.25"])
                for g, rhs in (("off", (0.0, 0.5, 1.0)), ("on", (0.0, 1.0))) for rh in rhs]
               + [("porosity", ["--porosity-check"])],
        # packed beds (gamma 0 / 1 / 5 mJ/m2, mu 0 / 0.3 / 0.8) and four passes of each recoater
        "000": [("beds", ["--skip-passes"]), ("blade", ["--skip-beds", "--recoater", "blade"]),
                ("roller", ["--skip-beds", "--recoater", "roller"])],
        "001": [(name_001(*pt), ["--only", "psd" if pt[3] == "capped" else "gap_speed", "--point", f"gap_D={pt[0]}",
                                 "--point", f"speed={pt[1]}", "--bed-length", str(pt[2])]) for pt in POINTS_001],
        # seed 003's table is committed (docs/gallery/seed003_seed_scale.json, seed003_seed_scale_summary.py);
        # its reference point is here to compare ``measure`` with a measured whole run (k = 0.1 N/m)
        "003": [("ref_k0.1", ["--only", "reference", "--stiffness", "0.1"])],
    }


#: jobs run for fewer realisations than the driver's ``--realisations`` (the bed-length check of 001)
MAX_REALISATIONS = {("001", "gap4_v0.05_L300"): 1, ("001", "gap4_v0.05_L600"): 1}


#: jobs whose script writes another file than ``results.json`` when it has finished
RESULT_FILES = {("004", "porosity"): "porosity.json"}


def result_file(seed: str, name: str) -> str:
    return RESULT_FILES.get((seed, name), "results.json")


def n_realisations(seed: str, name: str, realisations: int) -> int:
    return min(realisations, MAX_REALISATIONS.get((seed, name), realisations))


def checkpoint_step(ckpt: str):
    """The step of the newest checkpoint under a job's ``ckpt/`` folder (``checkpoint_<step>.h5`` files,
    one folder level deep or directly), or None when there is none."""
    import glob
    steps = [int(os.path.basename(f)[len("checkpoint_"):-len(".h5")])
             for f in glob.glob(os.path.join(ckpt, "checkpoint_*.h5")) + glob.glob(os.path.join(ckpt, "*", "checkpoint_*.h5"))
             if os.path.basename(f)[len("checkpoint_"):-len(".h5")].isdigit()]
    return max(steps) if steps else None


def job_dir(out: str, seed: str, name: str, k: int) -> str:
    return os.path.join(out, f"seed{seed}", f"{name}_r{k}")


def first_realisation(seed: str) -> int:
    """The scripts number their realisations from 1 (001, 003) or 0 (the others)."""
    return 1 if seed in ("001", "003") else 0


def command(seed: str, args: list, k: int, d: str, scale: str, nice: int = 19) -> list:
    cmd = ["nice", "-n", str(nice), sys.executable, os.path.join(HERE, SCRIPTS[seed]), "--scale", scale, *args,
           "--seeds", "1", "--first-seed", str(k), "--out", d]
    if seed in CHECKPOINTS:
        cmd += ["--checkpoint", os.path.join(d, "ckpt")]
    return cmd


# ------------------------------------------------------------------------------------------------ run
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except (OSError, ValueError):
        return False
    return True


def _autogroup_nice(nice: int) -> None:
    """On Linux with scheduler autogroups (``/proc/sys/kernel/sched_autogroup_enabled`` = 1) the CPU is
    shared first between the groups of processes each terminal (or ``setsid``) starts, and ``nice`` only
    orders the processes inside one group: a job started with ``setsid``/``nohup`` would take a whole core
    from the programs of an interactive terminal. Give this driver's autogroup (it and its jobs) the same
    niceness where the kernel has autogroups, and only when the driver leads its own group (started with
    ``setsid``): an interactive shell's group is left alone."""
    if not hasattr(os, "getsid") or os.getsid(0) != os.getpid():
        return
    try:
        with open("/proc/self/autogroup", "w") as fh:
            fh.write(str(int(nice)))
    except OSError:
        pass


def pending(out: str, seeds, realisations: int, scale: str) -> list:
    """``[(seed, job name, script arguments, realisation)]`` not yet done, in the order ``run`` takes
    them: jobs already started (a checkpoint in their ``ckpt/``) first, so that a driver started again
    finishes what it had begun before it begins anything new; then cheapest seed first, realisation 1
    of every point of a seed before realisation 2, and a seed's checks run fewer times
    (``MAX_REALISATIONS``: 001's longer beds) after its headline points."""
    todo = jobs(scale)
    left = []
    for seed in [s for s in ORDER if s in seeds]:
        checks = []
        for k in range(realisations):
            for name, args in todo[seed]:
                if k >= n_realisations(seed, name, realisations):
                    continue
                r = first_realisation(seed) + k
                if not os.path.exists(os.path.join(job_dir(out, seed, name, r), result_file(seed, name))):
                    few = n_realisations(seed, name, realisations) < realisations
                    (checks if few else left).append((seed, name, args, r))
        left += checks
    started = [q for q in left if checkpoint_step(os.path.join(job_dir(out, q[0], q[1], q[3]), "ckpt")) is not None]
    return started + [q for q in left if q not in started]


def _realisation(seed: str, name: str, result: dict) -> int:
    """The realisation number a finished job's results carry: the ``seed`` of the point (or bed) records
    in it, or of their ``params`` (a list of one where a gallery point runs over seeds, as seed 001's
    do); every record must agree."""
    ks = set()
    for key in ("points", "beds", "passes", "runs"):
        for rec in (result.get(key) or []):
            if not isinstance(rec, dict):
                continue
            got = rec["seed"] if "seed" in rec else (rec.get("params") or {}).get("seed")
            if got is not None:
                ks.update(int(v) for v in (got if isinstance(got, (list, tuple)) else [got]))
    if len(ks) != 1:
        raise ValueError(f"seed_scale restore: the results of {seed}/{name} carry realisation numbers {sorted(ks)}; "
                         "needs exactly one (the 'seed' of its points)")
    return ks.pop()


def restore(out: str, from_json: str, scale: str = "seed") -> list:
    """Write each finished job of ``from_json`` (a file of ``summary --json``) into its folder under ``out``
    unless a result is there already (none when the file does not exist yet: no job has finished). Returns
    ``[(seed, job name, realisation)]`` written."""
    if not os.path.exists(from_json):
        print(f"seed_scale restore: {from_json} does not exist yet: no finished job to restore")
        return []
    with open(from_json) as fh:
        loaded = json.load(fh)
    known = jobs(scale)
    written = []
    for seed, res in loaded.items():
        if seed not in known:
            raise ValueError(f"seed_scale restore: {from_json} holds seed {seed!r}; not among {sorted(known)}")
        names = {n for n, _ in known[seed]}
        for name, results in res.items():
            if name not in names:
                raise ValueError(f"seed_scale restore: {from_json}: seed {seed} has no job {name!r} at scale "
                                 f"{scale!r} (jobs: {sorted(names)})")
            for result in results:
                k = _realisation(seed, name, result)
                d = job_dir(out, seed, name, k)
                path = os.path.join(d, result_file(seed, name))
                if os.path.exists(path):
                    continue
                os.makedirs(d, exist_ok=True)
                with open(path, "w") as fh:
                    json.dump(result, fh)
                written.append((seed, name, k))
    return written


def run(out: str, seeds, realisations: int, scale: str, nice: int = 19, workers: int = 1,
        poll_s: float = 5.0, json_path: str | None = None, names=None, threads: int = 1) -> int:
    """Run every job not done, ``workers`` at a time (see the module docstring); ``json_path``: rewrite the
    finished jobs' results there each time one finishes; ``names``: only these jobs (names as ``list``
    gives them, without the realisation); ``threads``: CPU threads of each job (``TAICHIDEM_THREADS``),
    so that a long job fits a machine's life (e.g. one job on two threads). Returns the failures."""
    if int(workers) < 1:
        raise ValueError(f"seed_scale run: workers = {workers!r} jobs at a time; needs 1 or more")
    if int(threads) < 1:
        raise ValueError(f"seed_scale run: threads = {threads!r} CPU threads per job; needs 1 or more")
    if names is not None:
        known = {n for s in seeds for n, _ in jobs(scale)[s]}
        unknown = sorted(set(names) - known)
        if unknown:
            raise ValueError(f"seed_scale run: jobs {unknown} are not among seeds {list(seeds)}'s jobs at scale "
                             f"{scale!r}: {sorted(known)}")
    os.makedirs(os.path.join(out, "logs"), exist_ok=True)
    lock = os.path.join(out, "driver.pid")
    if os.path.exists(lock):
        with open(lock) as fh:
            other = int(fh.read().strip() or 0)
        if other != os.getpid() and _alive(other):
            sys.exit(f"seed_scale run: another driver (pid {other}) runs on {out}; {lock}")
    with open(lock, "w") as fh:
        fh.write(str(os.getpid()))
    _autogroup_nice(nice)
    status_path = os.path.join(out, "status.json")
    status = json.load(open(status_path)) if os.path.exists(status_path) else {}
    env = dict(os.environ, TAICHIDEM_THREADS=str(int(threads)), OMP_NUM_THREADS=str(int(threads)),
               PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    failures = 0
    running = {}                          # key -> (Popen, seed, name, job folder, start time, log handle)

    def save():
        with open(status_path, "w") as fh:
            json.dump(status, fh, indent=1)

    def stop(signum, frame):              # a kill of the driver ends its jobs too (resumed next time)
        for p, *_ in running.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        sys.exit(128 + signum)
    signal.signal(signal.SIGTERM, stop)

    def finish(key):
        nonlocal failures
        p, seed, name, d, t0, fh = running.pop(key)
        fh.close()
        ok = p.returncode == 0 and os.path.exists(os.path.join(d, result_file(seed, name)))
        failures += not ok
        if ok:                            # a finished job's checkpoints are not needed
            shutil.rmtree(os.path.join(d, "ckpt"), ignore_errors=True)
        status[key].update(state="done" if ok else f"failed (rc {p.returncode})", wall_s=time.time() - t0)
        save()
        print(f"[seed_scale] {key}: {status[key]['state']} after {time.time() - t0:.0f} s", flush=True)
        if ok and json_path:
            _write_results(json_path, {s: _load(out, s, scale) for s in ORDER if s in seeds})

    try:
        queue = [q for q in pending(out, seeds, realisations, scale) if names is None or q[1] in names]
        while queue or running:
            while queue and len(running) < workers:
                seed, name, args, r = queue.pop(0)
                d = job_dir(out, seed, name, r)
                key = f"{seed}/{name}_r{r}"
                os.makedirs(d, exist_ok=True)
                log = os.path.join(out, "logs", f"seed{seed}_{name}_r{r}.log")
                cmd = command(seed, args, r, d, scale, nice)
                status[key] = {"state": "running", "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                               "log": log, "command": cmd}
                save()
                print(f"[seed_scale] {key}: started, log {log}", flush=True)
                fh = open(log, "a")
                fh.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(cmd)}\n")
                fh.flush()
                p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
                running[key] = (p, seed, name, d, time.time(), fh)
            done = [k for k, (p, *_) in running.items() if p.poll() is not None]
            for key in done:
                finish(key)
            if not done and running:
                time.sleep(poll_s)
    finally:
        if os.path.exists(lock):
            os.remove(lock)
    return failures


# -------------------------------------------------------------------------------------------- measure
class _Measured(Exception):
    pass


def measure(seed: str, steps: int, warm: int, scale: str, job: str | None = None) -> dict:
    """Run ``warm`` + ``steps`` steps of one of the seed's headline jobs (``job``, default the first) in
    this process and extrapolate (see the module docstring)."""
    sys.path.insert(0, HERE)
    import importlib

    import taichidem as td
    from taichidem.simulation import Simulation
    from taichidem.spreading.study import SpreadingStudy
    mod = importlib.import_module(SCRIPTS[seed][:-3])
    table = dict(jobs(scale)[seed])
    name = job or next(iter(table))
    if name not in table:
        raise SystemExit(f"seed_scale measure: job {name!r} of seed {seed} is not among {sorted(table)}")
    args = table[name]
    seen = {"study": None, "sim": None}
    built = SpreadingStudy.build

    def build(self, *a, **kw):
        seen["study"] = self
        return built(self, *a, **kw)
    SpreadingStudy.build = build
    orig = Simulation.run
    clock = {}

    def run_(self, *a, **kw):
        if seen["sim"] is None:
            seen["sim"] = self
            clock["step0"] = self.step
        if self is not seen["sim"]:
            return orig(self, *a, **kw)
        # one block at most per call, so that the budget is kept
        target = kw.get("steps")
        until = kw.get("until")
        if target is None and until is None and a:
            target = a[0]
        n = int(target) if target is not None else int(math.ceil((float(until) - self.time) / self.dt - 1e-9))
        done = self.step - clock["step0"]
        if "t_wall" not in clock and done >= warm:
            clock.update(t_wall=time.perf_counter(), t_cpu=time.process_time(), step1=self.step)
        budget = (warm if "t_wall" not in clock else warm + steps) - done
        n = min(n, budget)
        if n > 0:
            orig(self, steps=n, **{k: v for k, v in kw.items() if k not in ("steps", "until")})
        if "t_wall" in clock and self.step - clock["step0"] >= warm + steps:
            raise _Measured()
        if "t_wall" not in clock and self.step - clock["step0"] >= warm:
            clock.update(t_wall=time.perf_counter(), t_cpu=time.process_time(), step1=self.step)
        return None
    Simulation.run = run_
    t0 = time.perf_counter()
    try:
        mod.main(["--scale", scale, *args, "--seeds", "1", "--out", os.path.join(OUT, "measure", f"seed{seed}")])
        raise RuntimeError("seed_scale measure: the job ended before the step budget; use fewer --steps")
    except _Measured:
        pass
    finally:
        Simulation.run = orig
        SpreadingStudy.build = built
    sim, st = seen["sim"], seen["study"]
    n = sim.step - clock["step1"]
    wall = (time.perf_counter() - clock["t_wall"]) / n
    cpu = (time.process_time() - clock["t_cpu"]) / n
    plan = planned_time(seed, mod, scale, st, name)
    total = plan / sim.dt
    out = {"seed": seed, "job": name, "scale": scale, "n_particles": int(sim.n_particles),
           "n_inserted_planned": int(st.n_inserted) if st is not None else int(sim.n_particles),
           "dt_s": float(sim.dt), "steps_measured": int(n), "warm_steps": int(warm),
           "wall_s_per_step": wall, "cpu_s_per_step": cpu, "planned_sim_time_s": plan,
           "planned_steps": int(total), "planned_wall_h": wall * total / 3600, "planned_cpu_h": cpu * total / 3600,
           "setup_and_warm_wall_s": clock["t_wall"] - t0, "load_avg": os.getloadavg(),
           "plate_m": [float(st.plate_length), float(st.width)] if st is not None else None,
           "threads": td.runtime.default_cpu_threads() if hasattr(td.runtime, "default_cpu_threads") else None}
    os.makedirs(os.path.join(OUT, "measure"), exist_ok=True)
    with open(os.path.join(OUT, "measure", f"seed{seed}_{name}_cost.json"), "w") as fh:
        json.dump(out, fh, indent=1)
    print(json.dumps(out, indent=1))
    return out


def planned_time(seed: str, mod, scale: str, st, job: str = "") -> float:
    """Simulated time [s] of one point of a headline job, every settling at its cap."""
    cfg_name = {"smoke": "SMOKE", "gallery": "GALLERY", "seed": "SEED"}[scale]
    if seed in ("001", "003"):
        sc = mod.SCALES[scale]
        return st._planned_time(sc["settle_time"])
    cfg = getattr(mod, cfg_name)
    if seed == "002":         # settle, piston and top-up (about 4 rises of 1 ms rest + 0.3 mm at 0.05 m/s), stroke, 1 ms
        stroke = (st.plate_length + 0.3e-3 - st.recoater_start) / st.speed
        return cfg["settle_time"] + 4 * (1e-3 + 0.3e-3 / cfg.get("piston_speed", 0.05)) + stroke + 1e-3
    if seed == "004":         # per RH point: settle, stroke to 2 D past the plate, 1 ms
        return cfg["settle_time"] + (st.plate_length + 2 * mod.D_P - st.recoater_start) / st.speed + 1e-3
    if seed == "000" and job in ("blade", "roller"):      # the study's own schedule (four layers)
        return st._planned_time(cfg["passes"]["settle_time"])
    if seed == "000":         # the beds job: the bed points, each settled for box settle_time
        npts = len(cfg["gamma"]) + len([m for m in cfg["mu"] if m != cfg["mu_base"]])
        return npts * cfg["box"]["settle_time"]
    raise ValueError(seed)


# -------------------------------------------------------------------------------------------- summary
def _load(out: str, seed: str, scale: str) -> dict:
    """``{job name: [results.json (or the job's ``result_file``) of each finished realisation]}``."""
    res = {}
    for name, _ in jobs(scale)[seed]:
        for k in range(first_realisation(seed), first_realisation(seed) + 20):
            p = os.path.join(job_dir(out, seed, name, k), result_file(seed, name))
            if os.path.exists(p):
                with open(p) as fh:
                    res.setdefault(name, []).append(json.load(fh))
    return res


def _ms(vals):
    """(mean, sample SD or None, n) of the finite values."""
    v = [float(x) for x in vals if x is not None and math.isfinite(float(x))]
    if not v:
        return float("nan"), None, 0
    return float(np.mean(v)), (float(np.std(v, ddof=1)) if len(v) > 1 else None), len(v)


def _fmt(m, sd, n, scale=1.0, digits=3):
    if n == 0:
        return "—"
    s = f"{m * scale:.{digits}f}"
    if sd is not None:
        # a scatter below the last digit gets the digits it needs (0.568 ± 0.0004, not ± 0.000)
        sdd = digits
        while sd > 0 and round(sd * scale, sdd) == 0 and sdd < digits + 3:
            sdd += 1
        s += f" ± {sd * scale:.{sdd}f}"
    return s + f" (n={n})"


#: two-sided 95 % quantiles of Student's t by degrees of freedom (a smaller df is taken between rows)
_T975 = ((1, 12.706), (2, 4.303), (3, 3.182), (4, 2.776), (5, 2.571), (6, 2.447), (7, 2.365), (8, 2.306),
         (9, 2.262), (10, 2.228), (12, 2.179), (15, 2.131), (20, 2.086), (30, 2.042))


def t975(df: float) -> float:
    """Two-sided 95 % quantile of Student's t for ``df`` degrees of freedom (rounded down to the
    table's next row, so never below the exact value; 1.96 above 60)."""
    if not df >= 1:
        raise ValueError(f"t975: df={df!r} must be >= 1")
    if df >= 60:
        return 1.96
    return next(t for d, t in reversed(_T975) if df >= d)


def mean_h(sd: float, n: int) -> float:
    """Half-width of the 95 % interval of a mean of n ≥ 2 values with sample SD ``sd``: t₀.₉₇₅(n − 1) · SD/√n."""
    return t975(n - 1) * sd / math.sqrt(n)


def welch_h(lo, hi) -> float:
    """Half-width of the 95 % interval of hi − lo from two (mean, SD, n) with n ≥ 2 at both ends:
    t₀.₉₇₅(ν) · √(SD_lo²/n_lo + SD_hi²/n_hi) with Welch's ν (n_lo + n_hi − 2 where both SDs are 0)."""
    (_, sa, na), (_, sb, nb) = lo, hi
    va, vb = sa ** 2 / na, sb ** 2 / nb
    den = va ** 2 / (na - 1) + vb ** 2 / (nb - 1)
    df = (va + vb) ** 2 / den if den > 0 else float(na + nb - 2)
    return t975(max(1.0, df)) * math.sqrt(va + vb)


def same_verdict(lo, hi, margin: float, scale: float = 1.0, unit: str = "", digits: int = 1) -> str:
    """Verdict on a seed's "does not change" (an equivalence test at ``margin``, in the quantity's units):
    reproduced where the whole 95 % interval of Δ = hi − lo lies inside ±margin, not reproduced where
    the change is resolved (|Δ| above its half-width h) and larger than the margin, else within the
    scatter. With one realisation at an end only the size of Δ against the margin is said."""
    (a, sa, na), (b, sb, nb) = lo, hi
    if na == 0 or nb == 0:
        return "not run"
    d = b - a
    ds = f"Δ = {d * scale:+.{digits}f}{unit}"
    m = f"±{margin * scale:g}{unit}"
    if sa is None or sb is None:
        return f"{'inside' if abs(d) < margin else 'outside'} {m}: {ds} (one realisation: scatter unknown)"
    h = welch_h(lo, hi)
    tail = f"95 % interval ± {h * scale:.{digits}f}{unit}, n = {na} + {nb}"
    if abs(d) + h < margin:
        return f"reproduced (inside {m}): {ds} ({tail})"
    if abs(d) > h and abs(d) > margin:
        return f"not reproduced (changes by more than {m}): {ds} ({tail})"
    return f"within the scatter of {m}: {ds} ({tail})"


def verdict(lo, hi, sign: int, scale: float = 1.0, unit: str = "", digits: int = 3) -> str:
    """Trend verdict from two (mean, SD, n): the change Δ = hi − lo against the half-width of its 95 %
    interval, t₀.₉₇₅(ν) · SE with SE = √(SD_lo²/n_lo + SD_hi²/n_hi) and Welch's ν (the Welch–
    Satterthwaite degrees of freedom; n_lo + n_hi − 2 where both SDs are 0). With two realisations
    at each end ν is 1–2 and t 4.3–12.7: few changes are resolved at n = 2. ``sign`` +1 the seed's
    trend rises, −1 falls, 0 the seed says it barely changes (|Δ| < 0.05 taken as flat). With one
    realisation at an end the scatter is unknown and only the direction is said. ``scale``, ``unit``,
    ``digits``: how Δ is printed (e.g. 1e6, " µm", 1)."""
    (a, sa, na), (b, sb, nb) = lo, hi
    if na == 0 or nb == 0:
        return "not run"
    d = b - a
    ds = f"Δ = {d * scale:+.{digits}f}{unit}"
    if sign == 0:
        return ("reproduced" if abs(d) < 0.05 else "not reproduced") + f": {ds}"
    if sa is None or sb is None:
        return (f"{'same direction as' if d * sign > 0 else 'opposite to'} the seed: {ds} "
                "(one realisation: scatter unknown)")
    h = welch_h(lo, hi)
    tail = f"95 % interval ± {h * scale:.{digits}f}{unit}, n = {na} + {nb}"
    if d * sign > h:
        return f"reproduced: {ds} ({tail})"
    if d * sign < -h:
        return f"opposite: {ds} ({tail})"
    return f"within the scatter: {ds} ({tail})"


def _wall_h(rows, key="wall_time_s"):
    w = [r.get(key) for r in rows if r.get(key) is not None]
    return f"{np.mean(w) / 3600:.2f} h" if w else "—"


def table_002(res: dict) -> str:
    seed_phi = {"Vs40": 0.51, "Vs160": 0.43}
    seed_S = {"Vs40": 0.048, "Vs160": 0.084}
    lines = ["| V_s [mm/s] | seed φ̄ | taichidem φ̄ | Δφ̄ | seed S | taichidem S | mean F_z over the plate [µN] | "
             "max F_z [µN] | grains in the layer zone | particles | plate [mm] | wall/realisation |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    stats = {}
    flagged = []
    for name in ("Vs40", "Vs80", "Vs160"):
        # validity from the script's rule and the run's roller width, not the flag stored with the result
        # (written before the rule was a force per width)
        rows, ok = [], []
        for r in res.get(name, []):
            for p in r["points"]:
                rows.append(p)
                if _valid_002(r, p):
                    ok.append(p)
                else:
                    flagged.append((name, p))
        phi = _ms([p["metrics"]["phi_mean"] for p in ok])
        S = _ms([p["metrics"]["phi_std"] for p in ok])
        stats[name] = (phi, S)
        setup = res[name][0]["setup"] if res.get(name) else {}
        npart = _ms([p["metrics"]["n_particles"] for p in rows])[0]
        fz = _ms([p["metrics"].get("Fz_mean_over_plate", math.nan) for p in rows])
        fzmax = _ms([p["metrics"].get("Fz_max", math.nan) for p in rows])
        nlay = _ms([p["metrics"].get("n_layer_zone", math.nan) for p in rows])
        d = phi[0] - seed_phi[name] if name in seed_phi and phi[2] else float("nan")
        lines.append(f"| {name[2:]} | {seed_phi.get(name, '—')} | {_fmt(*phi)} | "
                     f"{'—' if not math.isfinite(d) else f'{d:+.3f}'} | {seed_S.get(name, '—')} | {_fmt(*S)} | "
                     f"{_fmt(*fz, scale=1e6, digits=1)} | {_fmt(*fzmax, scale=1e6, digits=1)} | {_fmt(*nlay, digits=0)} | "
                     f"{'—' if not math.isfinite(npart) else f'{npart:.0f}'} | "
                     f"{setup.get('plate_length_mm', '—')} × {setup.get('width_mm', '—')} | "
                     f"{_wall_h([p['metrics'] for p in rows])} |")
    if flagged:
        lines += ["", "Left out as blown up (roller force above the script's jam bound): " + "; ".join(
            f"{n[2:]} mm/s realisation {p.get('seed')} (max F_z {p['metrics'].get('Fz_max', math.nan) * 1e6:.0f} µN)"
            for n, p in flagged) + "."]
    lines += ["", "| trend (seed, 40 → 160 mm/s) | verdict |", "|---|---|",
              f"| φ̄ falls (0.51 → 0.43) | {verdict(stats['Vs40'][0], stats['Vs160'][0], -1)} |",
              f"| S rises (0.048 → 0.084) | {verdict(stats['Vs40'][1], stats['Vs160'][1], +1)} |"]
    return "\n".join(lines)


def _valid_002(result: dict, point: dict) -> bool:
    """seed002_roller's validity rule for one point of a finished job, with the job's roller width."""
    if HERE not in sys.path:
        sys.path.insert(0, HERE)
    import seed002_roller
    w = result.get("setup", {}).get("width_mm")
    return seed002_roller.point_valid(point["metrics"], None if w is None else w * 1e-3)


RH_JOBS_004 = ("rh0_off", "rh50_off", "rh100_off", "rh0_on", "rh100_on")


def _stats_004(res: dict) -> dict:
    """{job: {metric: (mean, SD, n)}} over the realisations of seed 004's RH points."""
    keys = ("void_fraction", "Rq", "Rku", "agglomerated_pct", "in_clusters_pct", "mass_flow_rate", "T_x_V1",
            "n_bed", "n_particles")
    st = {}
    for name in RH_JOBS_004:
        rows = [p["metrics"] for r in res.get(name, []) for p in r["points"]]
        st[name] = {k: _ms([m.get(k) for m in rows]) for k in keys}
        st[name]["rows"] = rows
    return st


def table_004(res: dict) -> str:
    st = _stats_004(res)
    lines = ["| RH [%] | gas | void fraction | R_q [µm] | R_ku | agglomerated [%] (seed's rule) | in clusters [%] "
             "| mass flow [mg/s] | T_x V1 [Pa] | grains on the bed | particles | plate [mm] | wall/realisation |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in RH_JOBS_004:
        m = st[name]
        setup = res[name][0]["setup"] if res.get(name) else {}
        rh, gas = name[2:].split("_")
        npart = m["n_particles"][0]
        plate = (f"{setup['plate_mm']:.1f} × {setup['width_mm']:.1f}" if "plate_mm" in setup else "—")
        lines.append(f"| {rh} | {gas} | {_fmt(*m['void_fraction'])} | {_fmt(*m['Rq'], scale=1e6, digits=1)} | "
                     f"{_fmt(*m['Rku'], digits=2)} | {_fmt(*m['agglomerated_pct'], digits=0)} | "
                     f"{_fmt(*m['in_clusters_pct'], digits=0)} | {_fmt(*m['mass_flow_rate'], scale=1e6, digits=0)} | "
                     f"{_fmt(*m['T_x_V1'], digits=0)} | {_fmt(*m['n_bed'], digits=0)} | "
                     f"{'—' if not math.isfinite(npart) else f'{npart:.0f}'} | {plate} | {_wall_h(m['rows'])} |")
    g = lambda n, k: st[n][k]  # noqa: E731
    a50, a100, a0 = g("rh50_off", "agglomerated_pct"), g("rh100_off", "agglomerated_pct"), g("rh0_off", "agglomerated_pct")
    c50 = g("rh50_off", "in_clusters_pct")
    lines += ["", "| trend (seed) | verdict |", "|---|---|",
              f"| void fraction rises with humidity (RH 0 → 50 %, no gas) | {verdict(g('rh0_off', 'void_fraction'), g('rh50_off', 'void_fraction'), +1)} |",
              f"| void fraction rises with humidity (RH 0 → 100 %, no gas) | {verdict(g('rh0_off', 'void_fraction'), g('rh100_off', 'void_fraction'), +1)} |",
              f"| R_q rises with humidity (RH 0 → 50 %; the seed's largest jump is at ~10 %, not run at this scale) | {verdict(g('rh0_off', 'Rq'), g('rh50_off', 'Rq'), +1, 1e6, ' µm', 1)} |",
              f"| R_q rises little above that (RH 50 → 100 %) | {verdict(g('rh50_off', 'Rq'), g('rh100_off', 'Rq'), +1, 1e6, ' µm', 1)} |",
              f"| shield gas lowers the void fraction, more when dry (RH 0) | {verdict(g('rh0_off', 'void_fraction'), g('rh0_on', 'void_fraction'), -1)} |",
              f"| shield gas lowers the void fraction a little (RH 100 %) | {verdict(g('rh100_off', 'void_fraction'), g('rh100_on', 'void_fraction'), -1)} |",
              f"| moisture raises the mass flow rate through the blade's sensor (RH 0 → 100 %) | {verdict(g('rh0_off', 'mass_flow_rate'), g('rh100_off', 'mass_flow_rate'), +1, 1e6, ' mg/s', 0)} |",
              f"| moisture raises the bin stress T_x in V1 (RH 0 → 100 %) | {verdict(g('rh0_off', 'T_x_V1'), g('rh100_off', 'T_x_V1'), +1, 1.0, ' Pa', 0)} |",
              f"| no agglomeration when dry | {'not run' if not a0[2] else ('reproduced' if a0[0] == 0 else 'not reproduced') + f': {a0[0]:.0f} %'} |",
              f"| about half of the particles agglomerate once moist (RH 50 / 100 %) | "
              + ("not run" if not a50[2] else
                 f"{'reproduced' if all(25 <= v[0] <= 75 for v in (a50, a100) if v[2]) else 'not reproduced'} by "
                 f"the seed's rule (more than two enduring contacts; about half read as 25–75 %): "
                 f"{a50[0]:.0f} / {'—' if not a100[2] else f'{a100[0]:.0f}'} %; "
                 f"in clusters of enduring contacts {c50[0]:.0f} % at RH 50 %") + " |"]
    por = res.get("porosity", [])
    if por:
        p = _ms([run["porosity"] for r in por for run in r["runs"]])
        ns = sorted({run["n_particles"] for r in por for run in r["runs"]})
        lines += ["", f"The seed's check, dry grains settled in a box (seed §2.6: porosity 0.48, the value it puts "
                  f"in eq 2.36): porosity {_fmt(*p)}, {ns[0] if ns[0] == ns[-1] else f'{ns[0]}–{ns[-1]}'} grains, box {por[0]['box']['side_d']} D × "
                  f"{por[0]['box']['side_d']} D periodic, the slab from 2 D above the floor to 2 D below the top."]
    return "\n".join(lines)


def figure_004(res: dict, path: str) -> str | None:
    """Seed 004 at seed scale: void fraction, R_q and agglomeration against RH, without and with the gas;
    mean ± sample SD over the realisations."""
    plt = _plt()
    st = _stats_004(res)
    if plt is None or not any(st[n]["void_fraction"][2] for n in RH_JOBS_004):
        return None
    fig, ax = plt.subplots(1, 3, figsize=(10, 3))
    nmax = 0
    for gas, fmt, off in (("off", "-o", -1.0), ("on", "--s", 1.0)):
        names = [n for n in RH_JOBS_004 if n.endswith("_" + gas) and st[n]["void_fraction"][2]]
        rh = [float(n[2:].split("_")[0]) + off for n in names]
        for a, k, sc in ((ax[0], "void_fraction", 1.0), (ax[1], "Rq", 1e6), (ax[2], "agglomerated_pct", 1.0)):
            a.errorbar(rh, [st[n][k][0] * sc for n in names], yerr=[(st[n][k][1] or 0.0) * sc for n in names],
                       fmt=fmt, capsize=3, label=f"gas {gas}")
        nmax = max([nmax] + [st[n]["void_fraction"][2] for n in names])
    ax[0].set_ylabel("void fraction of the layer")
    ax[1].set_ylabel("R_q of H(x) [µm]")
    ax[2].set_ylabel("agglomerated [%] (seed's rule)")
    ax[2].axhline(50, color="0.6", lw=0.8, ls=":")
    for a in ax:
        a.set_xlabel("relative humidity [%]")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    return _save(fig, plt, path, f"seed 004 at seed scale (a quarter of 350 D): mean ± SD over up to {nmax} "
                 "powder realisations")


def table_000(res: dict) -> str:
    beds = [b for r in res.get("beds", []) for b in r["beds"]]
    lines = ["| bed | packing fraction | particles | wall/realisation |", "|---|---|---|---|"]
    key = lambda b: (b["params"]["mu"], b["params"]["gamma"])  # noqa: E731
    st = {}
    for mu, g in sorted({key(b) for b in beds}):
        rows = [b["metrics"] for b in beds if key(b) == (mu, g)]
        st[(mu, g)] = _ms([m["packing_fraction"] for m in rows])
        ns = sorted({int(m["n_particles"]) for m in rows})
        lines.append(f"| μ_s {mu:g}, γ {g * 1e3:g} mJ/m² | {_fmt(*st[(mu, g)])} | "
                     f"{ns[0] if len(ns) == 1 else f'{ns[0]}–{ns[-1]}'} | "
                     f"{_wall_h(rows)} |")
    if st:
        gs = sorted(g for mu, g in st if mu == 0.3)
        ms = sorted(mu for mu, g in st if g == 0.0)
        lines += ["", "| trend (slides) | verdict |", "|---|---|"]
        if len(gs) > 1:
            lines.append(f"| packing falls with cohesion (γ {gs[0] * 1e3:g} → {gs[-1] * 1e3:g} mJ/m²) | "
                         f"{verdict(st[(0.3, gs[0])], st[(0.3, gs[-1])], -1)} |")
        if len(ms) > 1:
            lines.append(f"| packing falls with friction (μ_s {ms[0]:g} → {ms[-1]:g}) | "
                         f"{verdict(st[(ms[0], 0.0)], st[(ms[-1], 0.0)], -1)} |")
    lines += ["", "| recoater | pass | R_q [µm] | correlation length [µm] | mean H above the pass's floor [µm] | φ̄ (gap) | on plate | particles inserted | wall/realisation |",
              "|---|---|---|---|---|---|---|---|---|"]
    for rc in ("blade", "roller"):
        runs = [p for r in res.get(rc, []) for p in r["passes"]]
        for k in range(4):
            rows = [run["passes"][k] for run in runs if len(run["passes"]) > k]
            if not rows:
                continue
            lines.append(f"| {rc} | {k + 1} | {_fmt(*_ms([p['Rq'] for p in rows]), scale=1e6, digits=1)} | "
                         f"{_fmt(*_ms([p['correlation_length'] for p in rows]), scale=1e6, digits=0)} | "
                         f"{_fmt(*_ms([p['mean_height'] - p['floor'] for p in rows]), scale=1e6, digits=0)} | "
                         f"{_fmt(*_ms([p['phi_mean'] for p in rows]))} | "
                         f"{_ms([p['n_on_plate'] for p in rows])[0]:.0f} | {_ms([p['n_inserted'] for p in rows])[0]:.0f} | "
                         f"{_wall_h(runs) if k == 0 else ''} |")
    return "\n".join(lines)


PSD_LABELS_001 = {"normal": "N(90, 18) µm, 36–162", "capped": "N(90, 18) µm, 60–120"}


#: seed 001's angle of repose is "independent" of gap and speed where it changes by less than the
#: seed's own spread over its gaps and speeds (23–25°, §5.3.2): 2° [deg]
AOR_MARGIN_001 = 2.0


def aor_level_001(aor: dict) -> str:
    """Seed 001's repose angle at each normal-PSD point that has run, against the seed's 23–25°. With two
    realisations or more a point is *inside* when its whole 95 % interval (t₀.₉₇₅(n − 1) · SD/√n) lies within
    23–25°, *above* or *below* when the whole interval lies beyond the range, and *not resolved* when the
    interval spans an edge of it; with one realisation only its mean is placed (scatter unknown)."""
    parts, counts = [], {}
    for g, v, bed, psd in POINTS_001:
        if psd != "normal":                 # the seed's 23–25° is the normal PSD's, over gaps and speeds
            continue
        name = name_001(g, v, bed, psd)
        mu, sd, n = aor.get(name, (float("nan"), None, 0))
        if n == 0:
            continue
        single = sd is None               # _ms gives no SD for one realisation
        h = 0.0 if single else mean_h(sd, n)
        lo, hi = mu - h, mu + h
        c = ("inside" if lo >= 23.0 and hi <= 25.0 else "above" if lo > 25.0 else "below" if hi < 23.0
             else "not resolved")
        counts[c] = counts.get(c, 0) + 1
        parts.append(f"{g:g} D, {v:g} m/s" + (f", {bed} D bed" if bed != 150 else "") + f": {mu:.1f}°"
                     + ("" if single else f" ± {h:.1f}") + f" ({c}" + ("; one realisation" if single else "") + ")")
    if not parts:
        return "not run"
    tally = ", ".join(f"{counts[c]} {c}" for c in ("inside", "not resolved", "above", "below") if c in counts)
    return (f"{len(parts)} point{'s' if len(parts) != 1 else ''}: {tally} (mean ± 95 % interval): "
            + "; ".join(parts))


def table_001(res: dict) -> str:
    """Seed 001's table: one row per job (mean ± SD over its realisations) and the verdicts on the seed's
    trends. The thesis gives its packing densities and mass flow rates only as plots (its figures 5.2 and
    5.7), so the verdicts compare directions, and the level with the thesis's "around 50 %"."""
    lines = ["| gap [D] | speed [m/s] | PSD | packing density | MFR [mg/s] | repose [deg] | particles | bed | wall/realisation |",
             "|---|---|---|---|---|---|---|---|---|"]
    st, mfr, aor = {}, {}, {}
    for g, v, bed, psd in POINTS_001:
        name = name_001(g, v, bed, psd)
        rows = [run for r in res.get(name, []) for p in r["points"] for run in p["runs"]]
        m = lambda k: _ms([run["metrics"].get(k) for run in rows])  # noqa: E731
        st[name], mfr[name], aor[name] = m("packing_density"), m("mfr_abs"), m("repose_deg")
        sc = res[name][0]["scale"] if res.get(name) else {}
        npart = _ms([run["n_particles"] for run in rows])[0]
        lines.append(f"| {g:g} | {v:g} | {PSD_LABELS_001[psd]} | {_fmt(*st[name])} | {_fmt(*mfr[name], scale=1e6, digits=1)} | "
                     f"{_fmt(*m('repose_deg'), digits=1)} | {'—' if not math.isfinite(npart) else f'{npart:.0f}'} | "
                     f"{_bed_001(sc, bed)} | "
                     f"{_wall_h(rows)} |")
    lines += ["", "| trend (seed) | verdict |", "|---|---|",
              f"| packing density rises with the gap (1.5 → 4 D, 0.05 m/s) | {verdict(st['gap1.5_v0.05'], st['gap4_v0.05'], +1)} |",
              f"| packing density falls with blade speed (0.05 → 0.16 m/s, 4 D) | {verdict(st['gap4_v0.05'], st['gap4_v0.16'], -1)} |",
              f"| capping the PSD at 60–120 µm raises packing density (4 D, 0.05 m/s) | "
              f"{verdict(st['gap4_v0.05'], st['gap4_v0.05_capped'], +1)} |",
              f"| mass flow rate rises with blade speed (0.05 → 0.16 m/s, 4 D) | "
              f"{verdict(mfr['gap4_v0.05'], mfr['gap4_v0.16'], +1, scale=1e6, unit=' mg/s', digits=1)} |",
              f"| mass flow rate rises with the gap (1.5 → 4 D, 0.05 m/s; §5.1.1, the abstract says the gap has "
              f"no impact) | {verdict(mfr['gap1.5_v0.05'], mfr['gap4_v0.05'], +1, scale=1e6, unit=' mg/s', digits=1)} |",
              f"| angle of repose does not change with blade speed (0.05 → 0.16 m/s, 4 D; §5.3.2: 23–25° at every "
              f"point) | {same_verdict(aor['gap4_v0.05'], aor['gap4_v0.16'], AOR_MARGIN_001, unit='°')} |",
              f"| angle of repose does not change with the gap (1.5 → 4 D, 0.05 m/s) | "
              f"{same_verdict(aor['gap1.5_v0.05'], aor['gap4_v0.05'], AOR_MARGIN_001, unit='°')} |",
              f"| angle of repose 23–25° (§5.3.2) | {aor_level_001(aor)} |"]
    pd_l = [(bed, st[name_001(g, v, bed, psd)]) for g, v, bed, psd in POINTS_001
            if (g, v, psd) == (4.0, 0.05, "normal")]
    lines += ["", "Packing density against the bed length (gap 4 D, 0.05 m/s): "
              + ", ".join(f"{n} D {_fmt(*v) if v else '—'}" for n, v in pd_l) + "."]
    for name, label in PROFILE_JOBS_001:
        prof = profile_001(res, name)
        if prof is None:
            continue
        x, mean, sd, n, slopes = prof
        cells = ", ".join(f"{xi:.1f} D {m:.3f}" + (f" ± {e:.3f}" if n > 1 else "") for xi, m, e in zip(x, mean, sd))
        sl = _ms(slopes)
        if sl[2] > 1:
            h = mean_h(sl[1], sl[2])
            trend = (f"{sl[0] * 100:+.4f} per 100 D (95 % interval ± {h * 100:.4f}, n = {sl[2]}: "
                     + ("resolved" if abs(sl[0]) > h else "not resolved from 0") + ")")
        else:
            trend = f"{sl[0] * 100:+.4f} per 100 D (one realisation: scatter unknown)"
        lines += ["", f"Packing density along the bed ({label}; window centres from the bed's start, mean ± SD "
                      f"over {n} realisation{'s' if n > 1 else ''}): {cells}; least-squares slope {trend}."]
    return "\n".join(lines)


#: seed 001's jobs whose packing density along the bed the table and the figure give (those at 4 D), with
#: their labels
PROFILE_JOBS_001 = tuple((name_001(*pt), f"{pt[2]} D bed, {pt[0]:g} D, {pt[1]:g} m/s"
                          + (", capped PSD" if pt[3] == "capped" else "")) for pt in POINTS_001 if pt[0] == 4.0)


def _bed_001(scale: dict, bed_D) -> str:
    """A seed-001 job's bed: its length in D, and ``length × width`` [mm] once it has run."""
    if "plate_length" not in scale:
        return f"{bed_D} D"
    return f"{bed_D} D: {scale['plate_length'] * 1e3:.1f} × {scale['width'] * 1e3:.2f} mm"


def profile_001(res: dict, name: str):
    """Seed 001's packing density in equal windows along the bed for job ``name``: (window centres [D],
    mean, SD (0 with one realisation), realisations, least-squares slope of each realisation [1/D]), or
    None when no finished run of it has a profile. D is the run's own (gap / gap_D)."""
    rows = [run for r in res.get(name, []) for p in r["points"] for run in p["runs"] if run.get("pd_profile")]
    if not rows:
        return None
    x = np.array(rows[0]["pd_profile"]["x_m"]) / (rows[0]["params"]["gap"] / rows[0]["params"]["gap_D"])
    pd = np.array([run["pd_profile"]["pd"] for run in rows])
    slopes = [float(np.polyfit(x, row, 1)[0]) for row in pd]
    sd = pd.std(axis=0, ddof=1) if len(rows) > 1 else np.zeros(len(x))
    return x, pd.mean(axis=0), sd, len(rows), slopes


TABLES = {"002": table_002, "004": table_004, "000": table_000, "001": table_001}
TITLES = {"002": "Seed 002 (roller, Al2O3): V_s sweep", "004": "Seed 004 (moisture, shield gas)",
          "000": "Seed 000 (LAMMPS slides): packed beds and four passes", "001": "Seed 001 (blade, stainless steel)"}


def _plt():
    try:
        import matplotlib
        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def _save(fig, plt, path: str, title: str) -> str:
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_000(res: dict, path: str) -> str | None:
    """Seed 000 at seed scale: packing fraction against γ and μ_s, R_q after each pass; mean ± sample SD
    over the realisations (error bars)."""
    plt = _plt()
    if plt is None:
        return None
    beds = [b for r in res.get("beds", []) for b in r["beds"]]
    if not beds:
        return None
    fig, ax = plt.subplots(1, 3, figsize=(10, 3))

    def series(sel, x):
        pts = {}
        for b in beds:
            if sel(b["params"]):
                pts.setdefault(x(b["params"]), []).append(b["metrics"]["packing_fraction"])
        xs = sorted(pts)
        ms = [_ms(pts[k]) for k in xs]
        return xs, [m[0] for m in ms], [m[1] or 0.0 for m in ms], [m[2] for m in ms]
    xs, ys, es, ns = series(lambda p: p["mu"] == 0.3, lambda p: p["gamma"] * 1e3)
    ax[0].errorbar(xs, ys, yerr=es, fmt="-o", capsize=3)
    ax[0].set_xlabel("JKR surface energy γ [mJ/m²] (μ_s 0.3)")
    ax[0].set_ylabel("packing fraction of the bed")
    xs, ys, es, ns = series(lambda p: p["gamma"] == 0.0, lambda p: p["mu"])
    ax[1].errorbar(xs, ys, yerr=es, fmt="-o", capsize=3, color="C1")
    ax[1].set_xlabel("sliding friction μ_s (γ 0)")
    for i, rc in enumerate(("blade", "roller")):
        runs = [r for x in res.get(rc, []) for r in x["passes"]]
        if not runs:
            continue
        k = np.arange(1, max(len(r["passes"]) for r in runs) + 1)
        m = [_ms([r["passes"][j - 1]["Rq"] for r in runs if len(r["passes"]) >= j]) for j in k]
        ax[2].errorbar(k + 0.05 * (2 * i - 1), [v[0] * 1e6 for v in m], yerr=[(v[1] or 0.0) * 1e6 for v in m],
                       fmt="-o", capsize=3, label=f"{rc} (n = {m[0][2]})")
    ax[2].set_xlabel("pass")
    ax[2].set_ylabel("R_q of H(x) [µm]")
    ax[2].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    return _save(fig, plt, path, f"seed 000 at seed scale: mean ± SD over {max(ns) if ns else 0} powder "
                 "realisations")


def figure_002(res: dict, path: str) -> str | None:
    """Seed 002 at seed scale: φ̄ and S against V_s, mean ± sample SD over the realisations, with the
    seed's values at 40 and 160 mm/s; and the roller's vertical force F_z [µN] against the roller axis
    position for the first realisation of each speed."""
    plt = _plt()
    names = [n for n in ("Vs40", "Vs80", "Vs160") if res.get(n)]
    if plt is None or not names:
        return None
    fig, ax = plt.subplots(1, 3, figsize=(10.5, 3))
    nmax = 0
    for a, key, seed_vals, label in ((ax[0], "phi_mean", (0.51, 0.43), "φ̄ of the 4 × 20 cells"),
                                     (ax[1], "phi_std", (0.048, 0.084), "S (SD of the cells' φ)")):
        ms = [_ms([p["metrics"][key] for r in res[n] for p in r["points"] if _valid_002(r, p)])
              for n in names]
        v = [float(n[2:]) for n in names]
        a.errorbar(v, [m[0] for m in ms], yerr=[m[1] or 0.0 for m in ms], fmt="-o", capsize=3, label="taichidem")
        a.plot([40, 160], seed_vals, "k^", label="seed 002")
        a.set_xlabel("roller traverse speed V_s [mm/s]")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
        nmax = max([nmax] + [m[2] for m in ms])
    for n in names:
        series = res[n][0]["points"][0]["metrics"].get("Fz_series") or {}
        if series.get("x_axis"):
            ax[2].plot(np.asarray(series["x_axis"]) * 1e3, np.asarray(series["Fz"]) * 1e6, lw=0.7,
                       label=f"{n[2:]} mm/s")
    ax[2].set_xlabel("roller axis x [mm] (plate from 0)")
    ax[2].set_ylabel("F_z on the roller [µN]")
    ax[2].grid(alpha=0.3)
    ax[2].legend(fontsize=7)
    return _save(fig, plt, path, f"seed 002 at seed scale: mean ± SD over up to {nmax} powder realisations")


def figure_001(res: dict, path: str) -> str | None:
    """Seed 001 at seed scale: packing density against the gap (0.05 m/s), the blade speed (4 D) and the
    bed length; mean ± sample SD over the realisations."""
    plt = _plt()
    if plt is None or not res:
        return None

    def pd(name):
        return _ms([run["metrics"].get("packing_density") for r in res.get(name, []) for p in r["points"]
                    for run in p["runs"]])
    # one packing-density scale for all four panels (a per-panel scale would blow a 0.002 change up to
    # the panel's height), with the thesis's "around 50 %"
    fig, ax = plt.subplots(1, 4, figsize=(13, 3.2), sharey=True)
    for a in ax:
        a.axhline(0.5, ls="--", lw=0.8, color="0.5", label="seed: \u201caround 50 %\u201d" if a is ax[0] else None)
    for name, label in PROFILE_JOBS_001:
        prof = profile_001(res, name)
        if prof is not None:
            x, mean, sd, n, _ = prof
            ax[3].errorbar(x, mean, yerr=sd if n > 1 else None, fmt="-o", ms=3, capsize=2, label=f"{label} (n={n})")
    ax[3].set_xlabel("position along the bed [D]")
    ax[3].set_ylabel("packing density")
    ax[3].grid(alpha=0.3)
    if len(ax[3].lines) > 1:
        ax[3].legend(fontsize=6, loc="best")
    series = ((ax[0], [(g, f"gap{g:g}_v0.05") for g in (1.5, 2.5, 4.0)], "gap [D] (0.05 m/s, 150 D bed)"),
              (ax[1], [(v, f"gap4_v{v:g}") for v in (0.05, 0.16)], "blade speed [m/s] (4 D, 150 D bed)"),
              (ax[2], [(150, "gap4_v0.05"), (300, "gap4_v0.05_L300"), (600, "gap4_v0.05_L600")],
               "bed length [D] (4 D, 0.05 m/s)"))
    nmax = 0
    for a, pts, xl in series:
        pts = [(x, pd(n)) for x, n in pts]
        pts = [(x, m) for x, m in pts if m[2]]
        if pts:
            a.errorbar([x for x, _ in pts], [m[0] for _, m in pts], yerr=[m[1] or 0.0 for _, m in pts],
                       fmt="-o", capsize=3, label=PSD_LABELS_001["normal"] if a is ax[0] else None)
            nmax = max([nmax] + [m[2] for _, m in pts])
        else:
            a.text(0.5, 0.5, "not run yet", ha="center", va="center", transform=a.transAxes, color="0.5")
        if a is ax[0]:
            c = pd("gap4_v0.05_capped")
            if c[2]:
                # an open square, so that the full PSD's point at the same gap shows through it
                a.errorbar([4.0], [c[0]], yerr=[c[1] or 0.0], fmt="s", ms=9, mfc="none", color="C3", capsize=3,
                           label=f"{PSD_LABELS_001['capped']} (n={c[2]})")
                nmax = max(nmax, c[2])
            a.legend(fontsize=7, loc="best")
        a.set_xlabel(xl)
        a.set_ylabel("packing density")
        a.grid(alpha=0.3)
    return _save(fig, plt, path, f"seed 001 at seed scale: mean ± SD over up to {nmax} powder realisations")


FIGURES = {"000": figure_000, "004": figure_004, "002": figure_002, "001": figure_001}


def summary(out: str, seeds, scale: str = "seed", md: str | None = None, json_path: str | None = None,
            png_dir: str | None = None, from_json: str | None = None) -> str:
    """The tables of ``seeds`` from the runs in ``out`` (or from a JSON written by ``json_path`` earlier:
    ``from_json``); ``json_path``: write the finished runs' results there (one file, keyed by seed);
    ``png_dir``: the seeds' figures (``seed<NNN>_seed_scale.png``) with error bars."""
    parts = []
    saved = {}
    if from_json:
        with open(from_json) as fh:
            loaded = json.load(fh)
    for seed in [s for s in ORDER if s in seeds]:
        res = loaded.get(seed, {}) if from_json else _load(out, seed, scale)
        saved[seed] = res
        done = sum(len(v) for v in res.values())
        where = from_json if from_json else os.path.join(out, "seed" + seed)
        parts.append(f"## {TITLES[seed]}\n\n{done} finished runs (points × realisations) of "
                     f"{len(jobs(scale)[seed])} points, in {where}.\n\n"
                     + (TABLES[seed](res) if scale == "seed" else _smoke_table(seed, res)))
        if png_dir and seed in FIGURES and scale == "seed":
            os.makedirs(png_dir, exist_ok=True)
            FIGURES[seed](res, os.path.join(png_dir, f"seed{seed}_seed_scale.png"))
    text = "\n\n".join(parts) + "\n"
    if md:
        with open(md, "w") as fh:
            fh.write(text)
    if json_path:
        _write_results(json_path, saved)
    return text


def _write_results(path: str, saved: dict) -> None:
    """The finished jobs' results ``{seed: {job: [results]}}`` into one compact JSON, replaced at once."""
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(saved, fh, indent=None, separators=(",", ":"))
    os.replace(tmp, path)


def _smoke_table(seed, res):
    """At smoke scale the jobs are other points: one row per finished job with its wall time."""
    rows = ["| job | realisations | wall/realisation |", "|---|---|---|"]
    for name, rs in res.items():
        rows.append(f"| {name} | {len(rs)} | {np.mean([r.get('wall_time_s', float('nan')) for r in rs]):.0f} s |")
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("run", "list", "summary", "measure", "restore"):
        p = sub.add_parser(name)
        p.add_argument("--out", default=OUT, help="results folder (default examples/out/seed_scale)")
        p.add_argument("--scale", choices=("seed", "smoke"), default="seed")
        if name == "measure":
            p.add_argument("seed", choices=sorted(SCRIPTS))
            p.add_argument("--steps", type=int, default=3000)
            p.add_argument("--warm", type=int, default=500, help="steps before the timing starts (compiling)")
            p.add_argument("--job", default=None, help="which headline job (default the seed's first; see list)")
        elif name == "restore":
            p.add_argument("--from-json", required=True, help="a results JSON of summary --json (or run --json)")
        else:
            p.add_argument("--seeds", default=",".join(ORDER), help="comma-separated seeds (default all)")
        if name == "run":
            p.add_argument("--realisations", type=int, default=3)
            p.add_argument("--nice", type=int, default=19, help="niceness of the jobs (default 19)")
            p.add_argument("--workers", type=int, default=1,
                           help="jobs at a time, one thread each (default 1; at most the free cores)")
            p.add_argument("--threads", type=int, default=1,
                           help="CPU threads per job (default 1; workers x threads at most the free cores)")
            p.add_argument("--json", default=None, help="rewrite this results JSON (as summary --json) each "
                           "time a job finishes")
            p.add_argument("--jobs", default=None, help="comma-separated job names (as list gives them, without "
                           "_r<k>): only these, all their realisations not done")
        if name == "summary":
            p.add_argument("--md", default=None, help="also write the tables to this markdown file")
            p.add_argument("--json", default=None, help="also write the finished runs' results to this JSON file")
            p.add_argument("--png-dir", default=None, help="also draw the seeds' figures (error bars) into this folder")
            p.add_argument("--from-json", default=None, help="tables and figures from a JSON written by --json "
                           "(no run folder needed)")
    a = ap.parse_args(argv)
    if a.cmd == "measure":
        from taichidem import runtime
        runtime.init(arch="cpu", precision="f64", cpu_threads=1)
        return measure(a.seed, a.steps, a.warm, a.scale, a.job)
    if a.cmd == "restore":
        for seed, name, k in restore(a.out, a.from_json, a.scale):
            print(f"{seed} {name}_r{k}: restored from {a.from_json}")
        return 0
    seeds = [s.strip() for s in a.seeds.split(",") if s.strip()]
    bad = [s for s in seeds if s not in SCRIPTS]
    if bad:
        ap.error(f"--seeds: {bad} not among {sorted(SCRIPTS)}")
    if a.cmd == "run":
        if a.workers < 1:
            ap.error(f"--workers: {a.workers} jobs at a time; needs 1 or more")
        names = [n.strip() for n in a.jobs.split(",") if n.strip()] if a.jobs else None
        try:
            return run(a.out, seeds, a.realisations, a.scale, a.nice, a.workers, json_path=a.json, names=names,
                       threads=a.threads)
        except ValueError as e:
            ap.error(str(e))
    if a.cmd == "list":
        for seed in [s for s in ORDER if s in seeds]:
            for name, args in jobs(a.scale)[seed]:
                for k in range(n_realisations(seed, name, 3)):
                    r = first_realisation(seed) + k
                    d = job_dir(a.out, seed, name, r)
                    state = "done" if os.path.exists(os.path.join(d, result_file(seed, name))) else "to do"
                    if state != "done":
                        step = checkpoint_step(os.path.join(d, "ckpt"))
                        if step is not None:
                            state = f"checkpointed at step {step:,}"
                    print(f"{seed} {name}_r{r}: {state}")
        return 0
    print(summary(a.out, seeds, a.scale, a.md, a.json, a.png_dir, a.from_json))
    return 0


if __name__ == "__main__":
    sys.exit(main())
