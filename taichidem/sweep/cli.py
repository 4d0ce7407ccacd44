"""The ``sweep``, ``collect`` and ``calibrate`` subcommands of ``taichidem``.

    taichidem sweep STUDY.toml [--executor local|slurm] [--parallel N] [--threads N] [--gpus N] [--no-wait]
    taichidem collect DIR [--no-figures]
    taichidem calibrate CALIB.toml [--parallel N]
"""
from __future__ import annotations

import sys

__all__ = ["add_parsers"]


def _err(cmd, e) -> int:
    print(f"taichidem {cmd}: error: {e}", file=sys.stderr)
    return 2


def _cmd_sweep(args) -> int:
    from .executors import run_local, submit_slurm, wait_slurm
    from .study import SweepError, load_sweep
    try:
        sw = load_sweep(args.study)
        if args.executor == "local":
            rep = run_local(sw, parallel=args.parallel, threads=args.threads, gpus=args.gpus)
        else:
            rep, jobs = submit_slurm(sw, partition=args.partition, account=args.account)
            if jobs and not args.no_wait:
                print(f"waiting for {len(jobs)} job(s) (Ctrl-C stops waiting; the jobs go on)", flush=True)
                r2 = wait_slurm(jobs, timeout=args.timeout)
                r2.skipped = rep.skipped
                rep = r2
    except SweepError as e:
        return _err("sweep", e)
    for line in rep.lines():
        print(line)
    if args.collect:
        from .collect import collect
        res = collect(sw.out)
        print(f"collected {len(res['rows'])} cases: {', '.join(res['files'][:3])}"
              + (f" and {len(res['files']) - 3} figures" if len(res["files"]) > 3 else ""))
    return 130 if getattr(rep, "stopped", False) else (1 if rep.failed else 0)


def _cmd_collect(args) -> int:
    from .collect import collect
    try:
        res = collect(args.dir, figures=not args.no_figures)
    except FileNotFoundError as e:
        return _err("collect", e)
    st = {}
    for r in res["rows"]:
        st[r["status"]] = st.get(r["status"], 0) + 1
    print(f"{len(res['rows'])} cases ({', '.join(f'{v} {k}' for k, v in st.items())}), {len(res['points'])} points, "
          f"axes {res['axes']}, metrics {res['metrics']}")
    for f in res["files"]:
        print(f"wrote {f}")
    return 0


def _cmd_calibrate(args) -> int:
    from .calibrate import calibrate_file
    from .study import SweepError
    try:
        res = calibrate_file(args.calib, parallel=args.parallel)
    except SweepError as e:
        return _err("calibrate", e)
    for line in res.lines():
        print(line)
    return 0


def add_parsers(sub) -> None:
    """Register ``sweep``, ``collect`` and ``calibrate`` on the subparsers ``sub`` of ``taichidem``."""
    s = sub.add_parser("sweep", help="run a parameter study (grid, cases, realisations) locally or on Slurm",
                       description="Run every case of a sweep file (see docs/sweeps.md); finished cases are skipped, "
                                   "interrupted ones resume from their checkpoint.")
    s.add_argument("study", help="sweep file (.toml)")
    s.add_argument("--executor", choices=("local", "slurm"), default="local")
    s.add_argument("--parallel", type=int, default=None, help="local: cases at a time (default: cores or GPUs)")
    s.add_argument("--threads", type=int, default=None, help="local: CPU threads per case (default: cores / parallel)")
    s.add_argument("--gpus", type=int, default=None, help="local: GPUs, one case on each")
    s.add_argument("--partition", default=None, help="slurm: partition (overrides the sweep file)")
    s.add_argument("--account", default=None, help="slurm: account (overrides the sweep file)")
    s.add_argument("--no-wait", action="store_true", help="slurm: submit and return")
    s.add_argument("--timeout", type=float, default=None, metavar="S", help="slurm: stop waiting after S seconds")
    s.add_argument("--collect", action="store_true", help="run `taichidem collect` on the output afterwards")
    s.set_defaults(func=_cmd_sweep)
    c = sub.add_parser("collect", help="gather a sweep's summaries into CSV/Parquet tables and figures",
                       description="One table of the case summaries under DIR (cases.csv, points.csv, cases.parquet "
                                   "with pyarrow) and figures of each metric against each axis.")
    c.add_argument("dir", help="the sweep's output directory (sweep.out)")
    c.add_argument("--no-figures", action="store_true")
    c.set_defaults(func=_cmd_collect)
    k = sub.add_parser("calibrate", help="fit contact parameters to measured targets (angle of repose, packing)",
                       description="Coarse grid then a bounded optimiser over a virtual test, on the sweep machinery.")
    k.add_argument("calib", help="calibration file (.toml)")
    k.add_argument("--parallel", type=int, default=None, help="cases at a time (default: cores)")
    k.set_defaults(func=_cmd_calibrate)
