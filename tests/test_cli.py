"""The command line through the real entry point: run (with the live viewer, interrupted by SIGINT: valid
file + checkpoint), info, export, repair, plot; --help everywhere."""
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import h5py
import pytest

from taichidem.app import cli
from taichidem.io import open_run
from helpers import BOX_STUDY_HEAD

CONFIG = BOX_STUDY_HEAD + """gravity = [0.0, 0.0, -5e4]
[run]
steps = 10000000
[output.hdf5]
path = "out/run.h5"
every_steps = 20
[output.checkpoint]
directory = "out/ckpt"
every_steps = 100000
"""


def _cmd():
    exe = shutil.which("taichidem")
    return [exe] if exe else [sys.executable, "-m", "taichidem.app.cli"]


def _run(args, cwd, timeout=120):
    p = subprocess.run(_cmd() + args, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stdout + p.stderr
    return p.stdout


@pytest.mark.parametrize("sub", [[], ["run"], ["demo"], ["view"], ["info"], ["export"], ["repair"], ["plot"]])
def test_help_everywhere(sub, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(sub + ["--help"])
    assert e.value.code == 0
    assert "usage: taichidem" in capsys.readouterr().out


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_run_sigint_then_info_export_repair_plot(tmp_path):
    """One run with the live viewer (``--view --port N``: viser's HTTP port answers while it steps),
    interrupted by SIGINT (exit 130, checkpoint); stdout carries no Taichi banner and ``info --json``
    stdout is JSON; then export, repair and plot of its file."""
    (tmp_path / "study.toml").write_text(CONFIG)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    port = _free_port()
    fo, fe = open(tmp_path / "out.txt", "w"), open(tmp_path / "err.txt", "w")
    proc = subprocess.Popen(_cmd() + ["run", "study.toml", "--set", "study.name=cli", "--progress-interval", "0.5",
                                      "--view", "--port", str(port)], cwd=tmp_path, stdout=fo, stderr=fe, env=env)
    h5 = tmp_path / "out" / "run.h5"
    deadline = time.time() + 240
    frames, html = 0, None
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
        if h5.exists():
            try:
                with open_run(h5) as r:
                    frames = r.n_frames
            except (OSError, KeyError):
                frames = 0
            if frames >= 3 and html is None:
                try:
                    html = urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=5).read().decode()
                except OSError:
                    pass
            if frames >= 3 and html is not None:
                break
    assert frames >= 3, "the run did not write frames in time"
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=120)
    fo.close()
    fe.close()
    out, err = (tmp_path / "out.txt").read_text(), (tmp_path / "err.txt").read_text()
    assert proc.returncode == 130, out + err
    assert html is not None and "<html" in html.lower(), "the live viewer did not answer"
    assert "live viewer" in out and "[Taichi]" not in out
    with socket.socket() as s:                         # the viewer stopped with the run
        assert s.connect_ex(("127.0.0.1", port)) != 0
    assert "steps/s" in err and "ETA" in err           # plain progress lines on stderr (not a TTY)
    assert "checkpoint" in out
    ck = [f for f in os.listdir(tmp_path / "out" / "ckpt") if f.endswith(".h5")]
    assert len(ck) == 1
    with h5py.File(h5, "r") as f:                      # closed cleanly: a plain HDF5 open works
        n = int(f["particles/all/n_frames"][()])
        assert n >= frames
    assert (tmp_path / "out" / "run.h5.xdmf").exists()
    # info: stdout is the JSON document and nothing else
    info = json.loads(_run(["info", "out/run.h5", "--json"], tmp_path))
    assert info["frames"] == n and info["walls"] == ["floor"] and info["seed"] == 2
    # export
    _run(["export", "out/run.h5", "--format", "vtp", "--out", "vtp"], tmp_path)
    assert (tmp_path / "vtp" / "particles.pvd").exists() and (tmp_path / "vtp" / "particles_000000.vtp").exists()
    _run(["export", "out/run.h5", "--format", "dump", "--out", "dump"], tmp_path)
    assert len(os.listdir(tmp_path / "dump")) == n
    # repair (of a clean file: a plain copy with the complete frames)
    _run(["repair", "out/run.h5", "--out", "fixed.h5"], tmp_path)
    with open_run(tmp_path / "fixed.h5") as r:
        assert r.n_frames == n
    # plot
    _run(["plot", "out/run.h5", "--out", "plots"], tmp_path)
    for name in ("packing_fraction.png", "packing_fraction.csv", "surface_height.png", "surface_profile.csv",
                 "timeseries.png", "timeseries.csv", "summary.png", "summary.json"):
        assert (tmp_path / "plots" / name).exists(), name


def test_run_bad_config_exit_code(tmp_path):
    (tmp_path / "bad.toml").write_text(CONFIG.replace("density = 7800", "densty = 7800"))
    assert cli.main(["run", str(tmp_path / "bad.toml")]) == 2


BLADE_CONFIG = """
[materials.powder]
density = 7980
youngs_modulus = "0.2 GPa"
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
[psd]
type = "TruncatedNormal"
mean = "50 um"
std = "5 um"
lo = "40 um"
hi = "60 um"
[model]
normal = "NormalHertz"
damping = "DampingRestitution"
tangential = "TangentialMindlin"
[scene]
builder = "blade"
material = "powder"
gap = "110 um"
blade_speed = "0.3 m/s"
plate_length = "0.5 mm"
width = "0.2 mm"
heap_length = "0.3 mm"
heap_height = "0.3 mm"
[run]
duration = "3 ms"
[output.hdf5]
path = "blade.h5"
every_time = "1 ms"
"""


def test_run_blade_config_runs_the_spreading_schedule(tmp_path, capsys):
    """`taichidem run` on a blade study settles, opens the gate, strokes the blade and writes the layer
    metrics (it used to only settle: the blade never moved), with progress lines through the schedule
    and the units of every metric."""
    cfg = tmp_path / "blade.toml"
    cfg.write_text(BLADE_CONFIG)
    rc = cli.main(["run", str(cfg), "--out", str(tmp_path / "out"), "--plain"])
    assert rc == 0
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if "spreading:" in ln and "ETA" in ln]
    assert any("layer 1/1 settle" in ln for ln in lines) and "layer 1/1 spread" in lines[-1]
    # the planned schedule (settling shortened to what it took, then the stroke) ends where the run does
    assert " 100.0 %" in lines[-1]
    t_end, t_plan = map(float, re.search(r"t = (\S+) / (\S+) s", lines[-1]).groups())
    # within a step (0.15 µs here, 3e-5 of 5 ms) and the 4-digit print (5e-5 relative each)
    assert abs(t_end - t_plan) <= 2e-4 * t_plan
    assert re.search(r"^ +Rq = \S+ m$", out, re.M) and re.search(r"^ +phi_mean = [0-9.]+$", out, re.M)
    m = json.load(open(tmp_path / "out" / "metrics.json"))
    (layer,) = m["layers"]
    assert set(layer) <= set(m["units"]) and m["units"]["Rq"] == "m" and "?" not in m["units"].values()
    # settling is capped at 3 ms; the stroke (0.3 m/s over ≥ 0.8 mm) adds ≥ 2.6 ms
    assert layer["time"] > 3e-3 + 0.8e-3 / 0.3
    assert layer["n_inserted"] == layer["n_particles"] + layer["n_removed"]
    with open_run(str(tmp_path / "out" / "blade.h5")) as r:
        assert r.n_frames >= 5
