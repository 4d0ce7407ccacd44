"""Executors of a sweep: ``local`` (parallel processes on this machine) and ``slurm`` (job arrays through
submitit). Both run :func:`taichidem.sweep.case.run_case`, one case per process, and skip the cases that
already have a summary.
"""
from __future__ import annotations

import os
import queue
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from .case import case_state, run_case, write_json
from .study import Sweep, SweepError, dump_toml

__all__ = ["prepare", "run_local", "submit_slurm", "wait_slurm", "SweepReport", "available_cores"]


def available_cores() -> int:
    """Cores this process may use (CPU affinity, e.g. a Slurm allocation), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class SweepReport:
    """What a sweep did: case ids by outcome (``done``, ``skipped``, ``failed``, ``interrupted``,
    ``submitted``) and the logs of the failed ones."""

    def __init__(self):
        self.done, self.skipped, self.failed, self.interrupted, self.submitted = [], [], [], [], []
        self.logs = {}
        self.stopped = False

    def lines(self) -> list[str]:
        out = [f"{len(self.done)} done, {len(self.skipped)} skipped (finished before), {len(self.failed)} failed"
               + (f", {len(self.interrupted)} interrupted (resume by submitting again)" if self.interrupted else "")
               + (f", {len(self.submitted)} submitted" if self.submitted else "")]
        for cid in self.failed:
            out.append(f"  failed: case-{cid}: see {self.logs.get(cid)}")
        return out


def prepare(sw: Sweep) -> tuple[list, list]:
    """Write case.json and config.toml of every case; returns (cases to run, cases already done).

    A done case whose resolved config changed since it ran (the base was edited) runs again."""
    sw.check()
    os.makedirs(sw.out, exist_ok=True)
    todo, done = [], []
    for c in sw.cases:
        os.makedirs(c.dir, exist_ok=True)
        text = dump_toml(sw.resolved(c))
        cfg = os.path.join(c.dir, "config.toml")
        old = open(cfg).read() if os.path.exists(cfg) else None
        if old is not None and old != text:
            for name in ("summary.json", "failed.json"):
                p = os.path.join(c.dir, name)
                if os.path.exists(p):
                    os.remove(p)
            import shutil
            shutil.rmtree(os.path.join(c.dir, "checkpoints"), ignore_errors=True)
        if old != text:
            with open(cfg, "w") as fh:
                fh.write(text)
        write_json(os.path.join(c.dir, "case.json"),
                   {"id": c.id, "point": c.point, "overrides": c.overrides, "seed": c.seed, "k": c.k,
                    "summary": sw.summary, "sweep": sw.name, "axes": sw.axes,
                    "base": sw.base_path})
        (done if case_state(c.dir) == "done" else todo).append(c)
    write_json(os.path.join(sw.out, "sweep.json"),
               {"name": sw.name, "axes": sw.axes, "summary": sw.summary, "realisations": sw.realisations,
                "cases": [c.id for c in sw.cases], "base": sw.base_path, "study_file": sw.path})
    return todo, done


def _gpu_ids(n):
    vis = os.environ.get("CUDA_VISIBLE_DEVICES")
    if vis:
        ids = [x for x in vis.split(",") if x.strip()]
        return ids[:n] if n else ids
    return [str(i) for i in range(n)]


def run_local(sw: Sweep, *, parallel: int | None = None, threads: int | None = None, gpus: int | None = None,
              arch: str | None = None, echo=print) -> SweepReport:
    """Run the unfinished cases on this machine, ``parallel`` at a time (default: one per GPU when
    ``gpus`` is given, else one per core), each with ``threads`` CPU threads (default: the cores divided
    among the parallel cases). With GPUs each case sees one of them (``CUDA_VISIBLE_DEVICES``)."""
    opts = sw.local
    gpus = gpus if gpus is not None else opts.get("gpus")
    arch = arch or opts.get("arch")
    cores = available_cores()
    if parallel is None:
        parallel = opts.get("parallel") or (int(gpus) if gpus else cores)
    if isinstance(parallel, bool) or not isinstance(parallel, int) or parallel < 1:
        raise SweepError(f"executor.local.parallel: {parallel!r} must be an integer >= 1 (cases at a time)")
    threads = threads or opts.get("threads_per_case") or max(1, cores // parallel)
    todo, done = prepare(sw)
    rep = SweepReport()
    rep.skipped = [c.id for c in done]
    slots = queue.Queue()
    for g in (_gpu_ids(int(gpus)) if gpus else [None] * parallel):
        slots.put(g)
    lock = threading.Lock()

    def one(c):
        g = slots.get()
        try:
            env = {"CUDA_VISIBLE_DEVICES": g} if g is not None else {}
            res = run_case(c.dir, threads=threads, arch=arch or ("cuda" if gpus else None), env=env)
        finally:
            slots.put(g)
        with lock:
            getattr(rep, res["status"] if res["status"] in ("done", "failed", "interrupted") else "failed").append(c.id)
            if res["status"] == "failed":
                rep.logs[c.id] = res.get("log")
            echo(f"case-{c.id} {c.point} seed={c.seed}: {res['status']}"
                 + (f" ({res['wall_time_s']:.1f} s{', resumed' if res.get('resumed_from') else ''})"
                    if res["status"] == "done" else "")
                 + (f"; log {res.get('log')}" if res["status"] == "failed" else ""))
        return res

    echo(f"sweep {sw.name}: {len(sw.cases)} cases, {len(done)} finished before, running {len(todo)} "
         f"({parallel} at a time, {threads} thread(s) each{', ' + str(gpus) + ' GPU(s)' if gpus else ''}) in {sw.out}")
    stop = threading.Event()

    def guarded(c):
        if stop.is_set():                    # Ctrl-C: no new case starts
            return None
        return one(c)

    ex = ThreadPoolExecutor(max_workers=min(parallel, max(1, len(todo))))
    try:
        futures = [ex.submit(guarded, c) for c in todo]
        for f in futures:
            f.result()
    except KeyboardInterrupt:
        # the running cases got the interrupt too (same process group): they checkpoint and stop
        stop.set()
        echo("taichidem sweep: interrupted; the running cases checkpoint and stop (submit again to resume them)")
        ex.shutdown(wait=True, cancel_futures=True)
        rep.stopped = True
    finally:
        ex.shutdown(wait=True)
    return rep


# --------------------------------------------------------------------------------------------- slurm
class CaseJob:
    """The callable a Slurm job runs: one case, resumed from its checkpoint. On pre-emption or the time
    limit (submitit's signal) the case is checkpointed and the job requeued; it resumes from there."""

    def __init__(self, threads=None, arch=None):
        self.threads, self.arch = threads, arch

    def __call__(self, case_dir):
        res = run_case(case_dir, threads=self.threads, arch=self.arch)
        if res["status"] == "failed":
            raise RuntimeError(f"case {case_dir} failed (exit {res.get('rc')}); see {res.get('log')}")
        return res

    def checkpoint(self, case_dir):
        import submitit
        from . import case as _case
        _case._forward(None, None)               # the running case writes a checkpoint and exits
        p = _case._child["proc"]
        if p is not None:
            # the interrupted run_case holds the Popen's wait lock: watch the process state instead
            t0 = time.time()
            while time.time() - t0 < 60.0 and _running(p.pid):
                time.sleep(0.2)
        return submitit.helpers.DelayedSubmission(CaseJob(self.threads, self.arch), case_dir)


def _running(pid: int) -> bool:
    """True while the process ``pid`` exists and has not exited (a zombie has exited)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except OSError:
            return False
        return True


def _minutes(t):
    import math
    return max(1, int(math.ceil(float(t) / 60.0)))


def submit_slurm(sw: Sweep, *, echo=print, **override) -> tuple[SweepReport, list]:
    """Submit the unfinished cases as one Slurm job array (submitit). Options from ``[executor.slurm]``
    (``override`` wins): partition, account, qos, time [s], gpus_per_task, cpus_per_task, mem (e.g.
    "8G"), array_parallelism, constraint, requeue (default true), extra (a table of further sbatch
    options), folder (submitit's logs; default OUT/.submitit). Returns the report and the jobs."""
    try:
        import submitit
    except ImportError:
        raise SweepError("the slurm executor needs submitit: pip install 'taichidem[sweep]'") from None
    opts = dict(sw.slurm)
    opts.update({k: v for k, v in override.items() if v is not None})
    todo, done = prepare(sw)
    rep = SweepReport()
    rep.skipped = [c.id for c in done]
    if not todo:
        echo(f"sweep {sw.name}: all {len(sw.cases)} cases finished before; nothing to submit")
        return rep, []
    folder = opts.get("folder") or os.path.join(sw.out, ".submitit")
    ex = submitit.SlurmExecutor(folder=os.path.join(folder, "%j"), max_num_timeout=10)
    params = {"job_name": f"taichidem-{sw.name}", "ntasks_per_node": 1, "nodes": 1,
              "cpus_per_task": int(opts.get("cpus_per_task", 1)),
              "time": _minutes(opts.get("time", 3600.0)), "signal_delay_s": 60,
              "array_parallelism": int(opts.get("array_parallelism", 256)),
              "stderr_to_stdout": True}
    for k in ("partition", "account", "qos", "constraint", "mem"):
        if opts.get(k):
            params[k] = str(opts[k])
    if opts.get("gpus_per_task"):
        params["gpus_per_task"] = int(opts["gpus_per_task"])
    extra = dict(opts.get("extra", {}))
    if opts.get("requeue", True):
        extra.setdefault("requeue", True)
    if extra:
        params["additional_parameters"] = extra
    ex.update_parameters(**params)
    arch = opts.get("arch") or ("cuda" if opts.get("gpus_per_task") else None)
    fn = CaseJob(threads=int(opts.get("cpus_per_task", 1)), arch=arch)
    jobs = ex.map_array(fn, [c.dir for c in todo])
    for c, j in zip(todo, jobs):
        write_json(os.path.join(c.dir, "job.json"), {"executor": "slurm", "job_id": j.job_id, "folder": folder,
                                                     "submitted": time.time()})
        rep.submitted.append(c.id)
    echo(f"sweep {sw.name}: {len(sw.cases)} cases, {len(done)} finished before, submitted {len(todo)} as "
         f"job array {jobs[0].job_id.split('_')[0]} (logs in {folder})")
    return rep, list(zip(todo, jobs))


def squeue_ids(job_ids) -> set:
    """The ids of ``job_ids`` that Slurm still lists (pending, running, completing), array tasks one by
    one; works without Slurm accounting (no sacct)."""
    if not job_ids:
        return set()
    arrays = sorted({str(j).split("_")[0] for j in job_ids})
    r = subprocess.run(["squeue", "-h", "-r", "-o", "%i", "-j", ",".join(arrays)], capture_output=True, text=True)
    if r.returncode != 0:
        if "Invalid job id" in r.stderr:
            return set()
        raise RuntimeError(f"squeue failed (exit {r.returncode}): {r.stderr.strip()}")
    listed = {x.strip() for x in r.stdout.split() if x.strip()}
    return {str(j) for j in job_ids if str(j) in listed}


def wait_slurm(submitted, *, poll: float = 2.0, timeout: float | None = None, echo=print) -> SweepReport:
    """Wait until every submitted case has left the queue; then read each case's outcome from its
    directory (summary.json: done; failed.json: failed with its log; neither: interrupted, e.g.
    cancelled, and resumed from its checkpoint when submitted again)."""
    rep = SweepReport()
    t0 = time.time()
    ids = [j.job_id for _, j in submitted]
    while True:
        alive = squeue_ids(ids)
        if not alive:
            # confirmed by a second look: a task being requeued (time limit, pre-emption) can be missing
            # from the queue for a moment between its old run and the new one
            time.sleep(poll)
            alive = squeue_ids(ids)
            if not alive:
                break
        if timeout is not None and time.time() - t0 > timeout:
            raise TimeoutError(f"{len(alive)} Slurm job(s) still queued after {timeout:.0f} s: {sorted(alive)}")
        time.sleep(poll)
    for c, j in submitted:
        st = case_state(c.dir)
        if st == "done":
            rep.done.append(c.id)
        elif st == "failed":
            rep.failed.append(c.id)
            rep.logs[c.id] = os.path.join(c.dir, "log.txt")
        else:
            rep.interrupted.append(c.id)
            out = os.path.join(os.path.dirname(j.paths.stdout), os.path.basename(str(j.paths.stdout)))
            rep.logs[c.id] = out
        echo(f"case-{c.id} {c.point} seed={c.seed}: {st if st in ('done', 'failed') else 'interrupted'} "
             f"(job {j.job_id})")
    return rep

