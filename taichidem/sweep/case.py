"""Running one case of a sweep in its directory, in a fresh process (``taichidem run``).

A case directory holds ``case.json`` (its overrides and axis values), ``config.toml`` (the resolved
config), ``run.h5`` (its run file), ``checkpoints/`` and, once finished, ``summary.json`` (or
``failed.json`` with the exit status and the end of ``log.txt``). Each case runs in its own process:
Taichi keeps every field tree of a process until it exits, so one interpreter cannot build many
simulations.

``python -m taichidem.sweep.case CASE_DIR [--threads N]`` runs one case (what a Slurm job calls).
"""
from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import sys
import time

__all__ = ["run_case", "case_state", "latest_checkpoint", "write_json"]


def write_json(path: str, obj) -> None:
    """Write JSON atomically (a reader never sees half a file)."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=1, default=str)
    os.replace(tmp, path)


def _read_json(path):
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def case_state(case_dir: str) -> str:
    """``"done"`` (summary.json), ``"failed"`` (failed.json), ``"partial"`` (a checkpoint, no result) or
    ``"new"``."""
    if os.path.exists(os.path.join(case_dir, "summary.json")):
        return "done"
    if os.path.exists(os.path.join(case_dir, "failed.json")):
        return "failed"
    return "partial" if latest_checkpoint(case_dir) else "new"


def latest_checkpoint(case_dir: str) -> str | None:
    """The newest readable checkpoint of the case (``checkpoints/checkpoint_<step>.h5|npz``), or None."""
    from ..io import read_checkpoint
    files = sorted(glob.glob(os.path.join(case_dir, "checkpoints", "checkpoint_*.*")))
    for p in reversed([f for f in files if f.endswith((".h5", ".npz"))]):
        try:
            read_checkpoint(p)
        except Exception:  # noqa: BLE001 -- a truncated one (killed while writing) is skipped
            continue
        return p
    return None


def _tail(path, n=40) -> str:
    try:
        with open(path, errors="replace") as fh:
            return "".join(fh.readlines()[-n:])
    except OSError:
        return ""


_child = {"proc": None}


def _forward(signum, frame):
    p = _child["proc"]
    if p is not None and p.poll() is None:
        p.send_signal(signal.SIGTERM)        # taichidem run: checkpoint after the current block, exit 130


def run_case(case_dir: str, *, threads: int | None = None, arch: str | None = None,
             env: dict | None = None) -> dict:
    """Run (or resume) the case in ``case_dir`` to its end and write its summary.

    ``threads``: CPU threads of the case (``runtime.cpu_threads``; also OMP/MKL/OpenBLAS threads), so
    that parallel cases do not fight over cores; ``None`` reads ``SLURM_CPUS_PER_TASK``, else Taichi's
    default. ``arch``: ``TAICHIDEM_ARCH`` of the case. Returns ``{"status": "done" | "failed" |
    "interrupted", ...}``; a failure writes ``failed.json`` and raises nothing.
    """
    case_dir = os.path.abspath(case_dir)
    meta = _read_json(os.path.join(case_dir, "case.json"))
    if meta is None:
        raise FileNotFoundError(f"{case_dir}: no case.json (not a sweep case directory)")
    if os.path.exists(os.path.join(case_dir, "summary.json")):
        return {"status": "done", "skipped": True}
    try:
        os.remove(os.path.join(case_dir, "failed.json"))
    except FileNotFoundError:
        pass
    if threads is None and os.environ.get("SLURM_CPUS_PER_TASK", "").isdigit():
        threads = int(os.environ["SLURM_CPUS_PER_TASK"])
    ck = latest_checkpoint(case_dir)
    cmd = [sys.executable, "-m", "taichidem.app.cli", "run", os.path.join(case_dir, "config.toml"), "--plain",
           "--progress-interval", "5"]
    if ck:
        cmd += ["--resume", ck]
    if threads:
        cmd += ["--set", f"runtime.cpu_threads={int(threads)}"]
    e = dict(os.environ)
    e.update(env or {})
    if threads:
        for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            e[k] = str(int(threads))
    if arch:
        e["TAICHIDEM_ARCH"] = arch
    log = os.path.join(case_dir, "log.txt")
    t0 = time.time()
    with open(log, "a") as fh:
        fh.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(cmd)}\n")
        fh.flush()
        import threading
        main = threading.current_thread() is threading.main_thread()
        old = {}
        if main and hasattr(signal, "SIGUSR2"):
            # Slurm's warning signal before a time limit or pre-emption reaches every process of the job
            # step; the case ignores it (SIGUSR2 would end it) and the job's handler checkpoints it
            # (CaseJob.checkpoint): ignored dispositions survive exec, so set it around the start only
            old_usr2 = signal.signal(signal.SIGUSR2, signal.SIG_IGN)
        p = subprocess.Popen(cmd, cwd=case_dir, stdout=fh, stderr=subprocess.STDOUT, env=e)
        if main and hasattr(signal, "SIGUSR2"):
            signal.signal(signal.SIGUSR2, old_usr2)
        _child["proc"] = p
        try:
            if main and not os.environ.get("SLURM_JOB_ID"):
                # `kill RUNNER_PID` reaches the case too (Ctrl-C and Slurm signal the whole process group)
                old = {signal.SIGTERM: signal.signal(signal.SIGTERM, _forward)}
            rc = p.wait()
        finally:
            _child["proc"] = None
            for s_, h in old.items():
                signal.signal(s_, h)
    wall = time.time() - t0
    if rc == 130:
        return {"status": "interrupted", "rc": rc, "checkpoint": latest_checkpoint(case_dir)}
    if rc == 0:
        try:
            from .summary import summarise
            metrics = summarise(os.path.join(case_dir, "run.h5"), meta.get("summary", "bed"))
            metrics_json = _read_json(os.path.join(case_dir, "metrics.json"))
            if isinstance(metrics_json, dict):           # a spreading study's own metrics
                metrics.update({k: v for k, v in metrics_json.items() if isinstance(v, (int, float))})
        except Exception as err:  # noqa: BLE001 -- reported in failed.json like a failed run
            rc = -1
            with open(log, "a") as fh:
                fh.write(f"taichidem sweep: summary failed: {type(err).__name__}: {err}\n")
        else:
            write_json(os.path.join(case_dir, "summary.json"),
                       {"id": meta["id"], "point": meta["point"], "seed": meta["seed"], "k": meta["k"],
                        "metrics": metrics, "wall_time_s": wall, "resumed_from": ck, "threads": threads})
            return {"status": "done", "wall_time_s": wall, "resumed_from": ck}
    write_json(os.path.join(case_dir, "failed.json"), {"id": meta["id"], "rc": rc, "log": log, "log_tail": _tail(log)})
    return {"status": "failed", "rc": rc, "log": log}


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m taichidem.sweep.case", description="Run one sweep case.")
    p.add_argument("case_dir")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--arch", default=None)
    a = p.parse_args(argv)
    res = run_case(a.case_dir, threads=a.threads, arch=a.arch)
    print(json.dumps(res))
    return {"done": 0, "interrupted": 130}.get(res["status"], 1)


if __name__ == "__main__":
    sys.exit(main())
