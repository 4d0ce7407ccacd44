"""The ``taichidem`` command line: run studies, inspect, export, repair and plot run files.

    taichidem run study.toml [--set key=value ...] [--resume CHECKPOINT] [--out DIR] [--view [--port N]]
    taichidem demo [--out DIR] [--smoke]
    taichidem view run.h5 [--host 127.0.0.1] [--port 8080]
    taichidem info run.h5 [--json]
    taichidem export run.h5 --format vtp|dump --out DIR
    taichidem repair run.h5 [--out FIXED.h5]
    taichidem plot run.h5 --out DIR [--frame -1]
    taichidem --version
    taichidem sweep STUDY.toml [--executor local|slurm]   (taichidem.sweep.cli: also collect, calibrate)

``run`` and ``demo`` report progress (simulated time, step, steps/s, one ETA measured after the first,
compiling block) through :mod:`taichidem.progress` on stderr: a bar on a terminal, timestamped lines
every ``--progress-interval`` seconds or 5 % otherwise (``--plain``: lines on a terminal too). Results
(metrics, JSON, the files written) go to stdout; Taichi's banner is switched off. ``run --view`` (or
``[output.view]`` in the config) serves the running simulation in the browser.

Ctrl-C (SIGINT) or SIGTERM stops after the current block of steps: the run file is closed (last frame
written) and a checkpoint is saved, so ``--resume`` continues it. A second Ctrl-C aborts inside the
block: then no checkpoint is written (the state is not at a step boundary) and the last good one is
named. A full disk stops the run with one line (exit 2), the last good checkpoint intact. Unreadable
run files (truncated, foreign, corrupt) and bad arguments give one line, exit 2. So do a scene or
simulation a builder refuses (a ValueError: ``--strict`` with a dt above the critical one, an
unphysical start state), a checkpoint that does not fit the study (``--resume``), and a run guard that
stops the run (``taichidem.guards.RunGuardError``: the file ends at its last checked frame and the last
good checkpoint is named). Exit statuses: :data:`EXIT_CODES`.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

__all__ = ["main", "EXIT_CODES"]

EXIT_CODES = """exit status:
  0    done
  1    an unexpected error (a traceback), a missing or unreadable input file, a missing optional
       dependency
  2    a user error: bad arguments or config (one line naming the key), an unreadable run file, an
       output that could not be written (disk full), a scene or checkpoint the run refuses, a run
       guard that stopped the run (the cause and the last good checkpoint named)
  130  interrupted (Ctrl-C / SIGTERM): run stops after the block, writes a checkpoint and names it"""


def _progress(args, desc):
    """The command's progress reporter (``--plain``: timestamped lines even on a terminal)."""
    from ..progress import Progress
    return Progress(0.0, desc=desc, mode="plain" if getattr(args, "plain", False) else "auto",
                    interval=getattr(args, "progress_interval", 10.0))


def _start_view(args, study, sim):
    """The live viewer of a run (``--view`` or the config's ``[output.view]``), closed with the outputs."""
    from .config import ConfigError
    cfg = study.config["output"].get("view")
    if not args.view and cfg is None:
        return None
    cfg = dict(cfg or {})
    port = args.port if args.port is not None else cfg.get("port", 8080)
    try:
        from . import viewer  # optional dependency (viser); imported lazily
        from ..triggers import Every
        op = viewer.ViewerOperation(host=cfg.get("host", "127.0.0.1"), port=port,
                                    every=Every(steps=cfg.get("every_steps", 200)), max_fps=cfg.get("max_fps", 10.0),
                                    allow_remote=cfg.get("allow_remote", False))
    except ImportError as e:
        raise ConfigError(f"--view: the viewer is not available ({e})") from None
    except ValueError as e:
        raise ConfigError(f"--view: {e}") from None
    sim.add_operation(op)
    study.operations.append(op)
    return op


def _last_good(study, args) -> str:
    """'last good checkpoint: PATH (step S)' or a plain 'no checkpoint' sentence."""
    from ..io import read_checkpoint
    ck = getattr(study, "checkpointer", None)
    cands = list(reversed(ck.existing())) if ck is not None else []
    if args.resume:
        cands.append(args.resume)
    for p in cands:
        try:
            meta = read_checkpoint(p)[1]
        except Exception:  # noqa: BLE001 -- an unreadable one is not a good one
            continue
        return f"last good checkpoint: {p} (step {meta['step']}); resume with --resume {p}"
    return "no checkpoint was written before it; the run must start again"


def _close_outputs(study, *, last_frame: bool, sim):
    """Close the writer (with a last frame only when the state is at a step boundary)."""
    if last_frame:
        study.close(sim)
        return
    for op in study.operations:
        close = getattr(op, "close", None)
        if close is not None:
            close()


def _cmd_run(args) -> int:
    from ..guards import RunGuardError
    from ..io import OutputError, save_checkpoint
    from .config import ConfigError, load_config, parse_override
    try:
        overrides = dict(parse_override(s) for s in args.set)
        study = load_config(args.config, overrides)
        sim = study.build(outputs=False)
    except (ConfigError, ValueError) as e:
        # a bad config, or a scene/simulation the builders refuse (--strict dt, start state)
        print(f"taichidem run: error: {e}", file=sys.stderr)
        return 2
    except OutputError as e:
        return _disk_error(e)
    try:
        if args.resume:
            sim.restore(args.resume)
            print(f"resumed from {args.resume} at step {sim.step}", flush=True)
    except (ValueError, KeyError, OSError) as e:
        # a checkpoint of another study (dt, capacity, layout), not a checkpoint, or no file at all
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"taichidem run: error: --resume {args.resume}: cannot resume from it: {msg}", file=sys.stderr)
        return 2
    try:
        study.add_outputs(sim, resume=bool(args.resume), out_dir=args.out)
        _start_view(args, study, sim)
    except ConfigError as e:
        print(f"taichidem run: error: {e}", file=sys.stderr)
        return 2
    except OutputError as e:
        return _disk_error(e)
    from ..spreading import SpreadingStudy
    spread = getattr(study, "builder_result", None)
    if isinstance(spread, SpreadingStudy):
        return _run_spreading(args, study, sim, spread)
    total = study.steps
    stop = {"flag": False}

    def handler(signum, frame):
        if stop["flag"]:
            raise KeyboardInterrupt
        stop["flag"] = True
        print(f"\ntaichidem: {signal.Signals(signum).name} received, stopping after this block "
              f"(again to abort)", file=sys.stderr, flush=True)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    prog = _progress(args, "run")
    prog.total_time, prog.start_time = total * sim.dt, sim.time
    block = 1
    aborted = failed = guard = None
    try:
        while sim.step < total and not stop["flag"]:
            n = min(block, total - sim.step)
            t0 = time.perf_counter()
            sim.run(n)
            el = time.perf_counter() - t0
            # aim for blocks of about 0.5 s so that Ctrl-C and progress respond quickly
            block = max(1, min(int(block * 2), int(n * 0.5 / el) if el > 0 else block * 2))
            prog.update(sim)
    except KeyboardInterrupt as e:
        aborted = e                  # raised anywhere inside a block: the state is not at a step boundary
    except OutputError as e:
        failed = e                   # an output could not be written (disk full): the state is good, the disk not
    except RunGuardError as e:
        guard = e                    # the state went wrong: no last frame, no checkpoint of it
    except BaseException:
        prog.close(sim)
        for s, h in old.items():
            signal.signal(s, h)
        _close_outputs(study, last_frame=False, sim=sim)
        raise
    prog.close(sim)
    # clean-up: a further Ctrl-C only says that it is waiting (the checkpoint is written atomically)
    for s in old:
        signal.signal(s, lambda *a: print("taichidem: finishing the clean-up (a few seconds)",
                                          file=sys.stderr, flush=True))
    try:
        if aborted is not None:
            _close_outputs(study, last_frame=False, sim=sim)
            print(f"taichidem: aborted inside a block (second interrupt): the state is not at a step boundary, "
                  f"so no checkpoint was written and the run file ends at its last complete frame; "
                  f"{_last_good(study, args)}", file=sys.stderr, flush=True)
            return 130
        if guard is not None:
            _close_outputs(study, last_frame=False, sim=sim)
            print(f"taichidem run: error: {guard.summary}; {_last_good(study, args)}", file=sys.stderr, flush=True)
            return 2
        if failed is not None:
            try:
                _close_outputs(study, last_frame=False, sim=sim)
            except OutputError:
                pass
            return _disk_error(failed, study, args)
        interrupted = stop["flag"] and sim.step < total
        try:
            _close_outputs(study, last_frame=True, sim=sim)
            if interrupted:
                ck = study.checkpointer
                if ck is not None:
                    path = ck(sim)
                else:
                    out = os.path.join(args.out or study.base_dir, f"checkpoint_{sim.step:012d}.h5")
                    path = save_checkpoint(sim, out)
                print(f"taichidem: interrupted at step {sim.step}; checkpoint {path}; resume with "
                      f"--resume {path}", flush=True)
        except OutputError as e:
            _close_outputs(study, last_frame=False, sim=sim)
            return _disk_error(e, study, args)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    n_open = sim.guard_report()["removed_open"]
    if n_open:
        print(f"{n_open} particle(s) left through open faces of the domain", flush=True)
    if study.writer is not None:
        print(f"wrote {study.writer.path} ({study.writer.n_frames} frames)", flush=True)
    return 130 if interrupted else 0


def _disk_error(e, study=None, args=None) -> int:
    """One line for a failed output (a full disk); exit status 2."""
    tail = f"; {_last_good(study, args)}" if study is not None else ""
    print(f"taichidem run: error: {e}{tail}", file=sys.stderr, flush=True)
    return 2


def _run_spreading(args, study, sim, spread) -> int:
    """A blade/roller study runs its whole schedule (settle behind the gate, strokes, layers); the
    config's run length caps the settling time of each layer. With ``--resume`` the checkpoint holds
    the schedule's position too (phase, layer, settling state, layers measured so far: the study's
    ``_ScheduleState`` operation), so the study continues where the checkpoint was written."""
    import json
    if args.resume:
        pos = spread._pos
        print(f"taichidem run: resuming the spreading schedule at layer {pos['layer'] + 1}/{spread.layers}, "
              f"phase {pos['phase']}", flush=True)
    settle = study.steps * sim.dt
    print(f"taichidem run: spreading study, {sim.n_particles} particles, dt = {sim.dt:.3e} s, "
          f"{spread.layers} layer(s), settle ≤ {settle:.3g} s each", flush=True)
    prog = _progress(args, "spreading")
    try:
        res = spread.run(settle_time=settle, progress=prog)
    finally:
        prog.close(sim)
        study.close(sim)
    out = args.out or study.base_dir
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "metrics.json")
    with open(path, "w") as fh:
        json.dump({"layers": res.layers, "wall_time_s": res.wall_time, "steps": res.steps,
                   "units": {**res.units, "wall_time_s": "s", "steps": "count"}}, fh, indent=2)
    from ..metrics import Metrics
    for line in Metrics(res.metrics).lines():
        print(line)
    print(f"wrote {path}" + (f" and {study.writer.path} ({study.writer.n_frames} frames)"
                             if study.writer is not None else ""), flush=True)
    return 0


def _cmd_info(args) -> int:
    from ..io import open_run
    with open_run(args.run) as r:
        p = r.parameters
        info = {"file": r.path, "frames": r.n_frames, "capacity": r.capacity,
                "particles": [int(r.counts.min()), int(r.counts.max())] if r.n_frames else [0, 0],
                "steps": [int(r.steps[0]), int(r.steps[-1])] if r.n_frames else [],
                "times_s": [float(r.times[0]), float(r.times[-1])] if r.n_frames else [],
                "removed": int(len(r.removed["id"])), "fields": list(r.fields),
                "observables": sorted(r.observables), "walls": [w.name for w in r.walls],
                "dt_s": p.get("dt"), "precision": p.get("precision"), "arch": p.get("arch"),
                "materials": [m.get("name") for m in p.get("scene", {}).get("materials", [])],
                "model": {k: (v or {}).get("type") if isinstance(v, dict) else v
                          for k, v in p.get("model", {}).items()},
                "versions": r.versions, "git_revision": r.git_revision, "seed": r.seed}
    if args.json:
        print(json.dumps(info, indent=1, default=str))
        return 0
    for k, v in info.items():
        print(f"{k:>13}: {v}")
    return 0


def _parse_frames(text):
    """``"0,3,-1"`` -> [0, 3, -1]; raises ValueError with a one-line reason."""
    out = []
    for x in text.split(","):
        x = x.strip()
        try:
            out.append(int(x))
        except ValueError:
            raise ValueError(f"--frames {text!r}: {x!r} is not a frame index (give integers, e.g. 0,5,-1)") from None
    return out


def _usage_error(cmd, msg) -> int:
    print(f"taichidem {cmd}: error: {msg}", file=sys.stderr)
    return 2


def _cmd_export(args) -> int:
    from ..io import export_dump, export_vtp, open_run
    try:
        frames = None if args.frames is None else _parse_frames(args.frames)
    except ValueError as e:
        return _usage_error("export", e)
    with open_run(args.run) as r:
        bad = [k for k in (frames or []) if not -r.n_frames <= k < r.n_frames]
        if bad:
            return _usage_error("export", f"--frames: frame {bad[0]} out of range ({args.run} has {r.n_frames} "
                                          f"frames: 0..{r.n_frames - 1}, or -1 for the last)")
        if args.format == "vtp":
            files = export_vtp(r, args.out, frames=frames)
        else:
            files = export_dump(r, args.out, frames=frames, single_file=args.single_file)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


def _cmd_repair(args) -> int:
    from ..io import open_run, repair
    rep = {}
    out = repair(args.run, args.out, report=rep)
    with open_run(out) as r:
        if rep.get("salvaged"):
            n = rep.get("frames_in_file")
            print(f"salvaged {args.run} (truncated) -> {out}: {r.n_frames} complete frames"
                  + (f" of {n}" if n is not None else "") + " (the frames after them are lost)")
        else:
            print(f"repaired {args.run} -> {out}: {r.n_frames} complete frames")
    return 0


def _cmd_plot(args) -> int:
    import math
    from .config import ConfigError, parse_quantity
    from .plots import plot_run
    cell = None
    if args.cell is not None:
        try:
            cell = parse_quantity(args.cell, "length", "--cell")
        except ConfigError as e:
            return _usage_error("plot", e)
        if not (isinstance(cell, (int, float)) and math.isfinite(cell) and cell > 0):
            return _usage_error("plot", f"--cell {args.cell!r}: the cell size must be a positive length")
    from ..io import open_run
    with open_run(args.run) as r:
        nf = r.n_frames
    if nf == 0:
        return _usage_error("plot", f"{args.run}: no complete frame to plot")
    if not -nf <= args.frame < nf:
        return _usage_error("plot", f"--frame {args.frame} out of range ({args.run} has {nf} frames: "
                                    f"0..{nf - 1}, or -1 for the last)")
    files = plot_run(args.run, args.out, frame=args.frame, cell=cell)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


def _cmd_demo(args) -> int:
    try:
        from .. import spreading  # imported lazily (heavy)
    except ImportError as e:
        print(f"taichidem demo: error: taichidem.spreading is not available ({e})", file=sys.stderr)
        return 1
    prog = _progress(args, "demo")
    try:
        spreading.run_demo(args.out, smoke=args.smoke, progress=prog)
    finally:
        prog.close()
    return 0


def _cmd_view(args) -> int:
    try:
        from . import viewer  # optional dependency (viser); imported lazily
    except ImportError as e:
        print(f"taichidem view: error: the viewer is not available ({e})", file=sys.stderr)
        return 1
    try:
        viewer.serve_replay(args.run, host=args.host, port=args.port, allow_remote=args.allow_remote)
    except ValueError as e:
        print(f"taichidem view: error: {e}", file=sys.stderr)
        return 2
    return 0


def _seconds(text: str) -> float:
    """argparse type of ``--progress-interval``: a positive number of seconds."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of seconds")
    return v


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__
    p = argparse.ArgumentParser(prog="taichidem", description="taichidem: DEM for powder spreading on Taichi.",
                                epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"taichidem {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    r = sub.add_parser("run", help="run a study file (TOML)", description="Run a study file (TOML).")
    r.add_argument("config", help="study file (.toml)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help='override a config key, e.g. --set run.steps=100 --set psd.mean="30 um"')
    r.add_argument("--resume", metavar="CHECKPOINT", help="continue from a checkpoint file")
    r.add_argument("--out", metavar="DIR", help="directory for relative output paths (default: the config's)")
    r.add_argument("--plain", action="store_true", help="plain progress lines even on a terminal")
    r.add_argument("--view", action="store_true",
                   help="serve the running simulation in the browser (viser; as [output.view] in the config)")
    r.add_argument("--port", type=int, default=None, metavar="N",
                   help="port of --view (default: the config's, else 8080; 0 picks a free one)")
    r.add_argument("--progress-interval", type=_seconds, default=10.0, metavar="S",
                   help="seconds between plain progress lines (default 10; also one every 5 %%)")
    r.set_defaults(func=_cmd_run)
    d = sub.add_parser("demo", help="run the spreading demo", description="Run the spreading demo.")
    d.add_argument("--out", default="taichidem-demo", metavar="DIR")
    d.add_argument("--smoke", action="store_true", help="tiny and fast (for CI)")
    d.add_argument("--plain", action="store_true", help="plain progress lines even on a terminal")
    d.add_argument("--progress-interval", type=_seconds, default=10.0, metavar="S",
                   help="seconds between plain progress lines (default 10; also one every 5 %%)")
    d.set_defaults(func=_cmd_demo)
    v = sub.add_parser("view", help="replay a run in the browser (viser)",
                       description="Replay a run in the browser. Binds 127.0.0.1 by default; from another "
                                   "machine use an SSH tunnel: ssh -L 8080:127.0.0.1:8080 user@host.")
    v.add_argument("run")
    v.add_argument("--host", default="127.0.0.1")
    v.add_argument("--allow-remote", action="store_true",
                   help="allow binding a non-loopback address (viser has no authentication)")
    v.add_argument("--port", type=int, default=8080)
    v.set_defaults(func=_cmd_view)
    i = sub.add_parser("info", help="summary of a run file", description="Summary of a run file.")
    i.add_argument("run")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.set_defaults(func=_cmd_info)
    e = sub.add_parser("export", help="export frames for OVITO / ParaView",
                       description="Export frames: VTK PolyData + PVD (vtp) or LIGGGHTS text dumps (dump).")
    e.add_argument("run")
    e.add_argument("--format", choices=("vtp", "dump"), required=True)
    e.add_argument("--out", required=True, metavar="DIR")
    e.add_argument("--frames", metavar="K,K,...", help="frame indices (default: all)")
    e.add_argument("--single-file", action="store_true", help="dump: all frames in one file")
    e.set_defaults(func=_cmd_export)
    rp = sub.add_parser("repair", help="make a killed run file readable by any HDF5 tool",
                        description="Rewrite the complete frames of a run left by a killed writer into a plain "
                                    "HDF5 file (in place, keeping RUN.bak, unless --out is given).")
    rp.add_argument("run")
    rp.add_argument("--out", metavar="FILE")
    rp.set_defaults(func=_cmd_repair)
    pl = sub.add_parser("plot", help="figures and CSV of a run", description="Packing-fraction and surface maps, "
                        "surface profile, time series and a summary figure (PNG + CSV).")
    pl.add_argument("run")
    pl.add_argument("--out", required=True, metavar="DIR")
    pl.add_argument("--frame", type=int, default=-1, help="frame for the maps (default: last)")
    pl.add_argument("--cell", metavar="LENGTH", help='map cell size, e.g. "100 um" (default: 4 mean diameters)')
    pl.set_defaults(func=_cmd_plot)
    from ..sweep.cli import add_parsers as _sweep_parsers   # sweep, collect, calibrate
    _sweep_parsers(sub)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from ..io.hdf5 import OutputError, RunFileError
    from ..runtime import default_cpu_threads
    try:
        default_cpu_threads()          # a bad TAICHIDEM_THREADS is a user error, said before any work
    except ValueError as e:
        print(f"taichidem {args.command}: error: {e}", file=sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except (RunFileError, OutputError) as e:
        # a truncated, foreign or corrupt run file; an output that could not be written (disk full)
        print(f"taichidem {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, OSError) as e:
        print(f"taichidem {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
