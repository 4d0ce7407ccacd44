"""The command line through the real entry point: run (interrupted by SIGINT: valid file + checkpoint),
info, export, repair, plot; --help everywhere."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import pytest

from taichidem.app import cli
from taichidem.io import open_run

CONFIG = """
[study]
seed = 2
[materials.steel]
density = 7800
youngs_modulus = "0.1 GPa"
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
[psd]
type = "Monodisperse"
diameter = "50 um"
[model]
normal = "NormalHertz"
damping = "DampingRestitution"
[scene]
builder = "box"
size = ["0.4 mm", "0.4 mm", "0.8 mm"]
fill_height = "0.3 mm"
volume_fraction = 0.25
material = "steel"
gravity = [0.0, 0.0, -5e4]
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


@pytest.mark.slow
def test_run_sigint_then_info_export_repair_plot(tmp_path):
    (tmp_path / "study.toml").write_text(CONFIG)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(_cmd() + ["run", "study.toml", "--set", "study.name=cli", "--progress-interval", "0.5"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    h5 = tmp_path / "out" / "run.h5"
    deadline = time.time() + 240
    frames = 0
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
        if h5.exists():
            try:
                with open_run(h5) as r:
                    frames = r.n_frames
            except (OSError, KeyError):
                frames = 0
            if frames >= 3:
                break
    assert frames >= 3, "the run did not write frames in time"
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert "steps/s" in out and "ETA" in out          # plain progress lines (not a TTY)
    assert "checkpoint" in out
    ck = [f for f in os.listdir(tmp_path / "out" / "ckpt") if f.endswith(".h5")]
    assert len(ck) == 1
    with h5py.File(h5, "r") as f:                      # closed cleanly: a plain HDF5 open works
        n = int(f["particles/all/n_frames"][()])
        assert n >= frames
    assert (tmp_path / "out" / "run.h5.xdmf").exists()
    # info
    txt = _run(["info", "out/run.h5", "--json"], tmp_path)
    info = json.loads(txt[txt.index("{"):])            # after taichi's banner line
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


def test_run_blade_config_runs_the_spreading_schedule(tmp_path):
    """`taichidem run` on a blade study settles, opens the gate, strokes the blade and writes the layer
    metrics (it used to only settle: the blade never moved)."""
    cfg = tmp_path / "blade.toml"
    cfg.write_text(BLADE_CONFIG)
    rc = cli.main(["run", str(cfg), "--out", str(tmp_path / "out"), "--plain"])
    assert rc == 0
    m = json.load(open(tmp_path / "out" / "metrics.json"))
    (layer,) = m["layers"]
    # settling is capped at 3 ms; the stroke (0.3 m/s over ≥ 0.8 mm) adds ≥ 2.6 ms
    assert layer["time"] > 3e-3 + 0.8e-3 / 0.3
    assert layer["n_inserted"] == layer["n_particles"] + layer["n_removed"]
    with open_run(str(tmp_path / "out" / "blade.h5")) as r:
        assert r.n_frames >= 5
