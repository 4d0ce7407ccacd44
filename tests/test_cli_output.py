"""Progress reporting, clean stdout, notebook-friendly figures and tables, metric units and the thread
count of a batch job (the live viewer of ``taichidem run`` and ``info --json`` on stdout: test_cli.py)."""
import io
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import taichidem as td
from taichidem import progress as P
from taichidem import runtime
from taichidem.app import cli


class _Clock:
    """A stand-in for time.perf_counter that the test advances by hand [s]."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class _State:
    def __init__(self, step, time_):
        self.step, self.time = step, time_


@pytest.fixture
def clock(monkeypatch):
    c = _Clock()
    monkeypatch.setattr(P.time, "perf_counter", c)
    return c


# ---------------------------------------------------------------------- the reporter
def test_eta_is_measured_after_the_first_block(clock):
    """The first block takes 100 s (compilation); then 100 steps of 0.01 s simulated each take 10 s. The
    rate is 10 steps/s and the ETA to 10.1 s simulated is (10.1 - 1.1) / (1.0 / 10) = 90 s: the 100 s of
    the first block are not in it (counted, they would give 110 s for 1.1 s simulated, ETA 900 s)."""
    out = io.StringIO()
    p = P.Progress(10.1, desc="run", mode="plain", interval=1e9, percent=100, stream=out)
    clock.now = 100.0
    first = p.update(_State(1, 0.1))
    assert np.isnan(first.eta) and np.isnan(first.steps_per_s)       # nothing measured yet
    clock.now = 110.0
    inf = p.update(_State(101, 1.1))
    assert inf.steps_per_s == pytest.approx(10.0, rel=1e-12)
    assert inf.eta == pytest.approx(90.0, rel=1e-12)
    assert inf.elapsed == pytest.approx(110.0, rel=1e-12)
    assert inf.fraction == pytest.approx(1.1 / 10.1, rel=1e-12)
    assert P.format_duration(inf.eta) == "0:01:30"
    line = p.line(inf)
    assert line.count("ETA") == 1 and "ETA 0:01:30" in line and "10 steps/s" in line


def test_plain_lines_every_percent_or_interval(clock):
    """Lines at the first report, then whenever 25 % more is done or 30 s have passed; never two for one step."""
    out = io.StringIO()
    p = P.Progress(1.0, desc="run", mode="plain", interval=30.0, percent=25.0, stream=out)
    for k, (frac, wall) in enumerate([(0.0, 1), (0.1, 2), (0.3, 3), (0.35, 40), (0.4, 41), (0.6, 42), (1.0, 43)]):
        clock.now = float(wall)
        p.update(_State(k + 1, frac))
    p.close(_State(7, 1.0))                        # same step as the last line: no repeat
    lines = out.getvalue().splitlines()
    # 0.0 (first), 0.3 (+30 %), 0.35 (37 s since the last line), 0.6 (+25 % since 0.35), 1.0
    assert [ln.split("%")[0].split(":")[-1].strip() for ln in lines] == ["0.0", "30.0", "35.0", "60.0", "100.0"]
    assert all(ln[:2].isdigit() and ln[2] == ":" for ln in lines)   # HH:MM:SS timestamps


def test_finish_shows_a_throttled_last_state(clock):
    out = io.StringIO()
    p = P.Progress(1.0, desc="demo", mode="plain", interval=30.0, percent=50.0, stream=out)
    p.update(_State(1, 0.0))
    clock.now = 1.0
    p.update(_State(2, 0.2))                       # neither 30 s nor 50 % since the first line
    assert len(out.getvalue().splitlines()) == 1
    p.finish()
    p.finish()                                     # shown once
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and " 20.0 %" in lines[1] and "step 2 " in lines[1]


def test_bar_fits_80_columns_with_one_eta(clock, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    out = io.StringIO()
    p = P.Progress(2.0e-3, desc="spreading", mode="bar", stream=out)
    p.set_phase("layer 12/12 settle")
    for k in range(6):
        clock.now = 300.0 + 0.5 * k
        p.update(_State(1 + 12345 * k, 4e-4 * k))
    p.close()
    frames = [f for f in out.getvalue().replace("\r", "\n").split("\n") if f.strip()]
    assert len(frames) >= 6
    for f in frames:
        assert len(f) <= 80, f
        assert f.count("ETA") == 1 and "it/s" not in f, f
    assert "100%" in frames[-1] and "ETA 0:00:00" in frames[-1]


def test_progress_rejects_bad_arguments():
    with pytest.raises(ValueError, match=r"Progress: interval=0 \[s\] must be > 0"):
        P.Progress(1.0, interval=0)
    with pytest.raises(ValueError, match=r"Progress: total_time=nan \[s\]"):
        P.Progress(float("nan"))
    with pytest.raises(ValueError, match="Progress: mode='loud'"):
        P.Progress(1.0, mode="loud")
    with pytest.raises(ValueError, match="progress=3"):
        P.resolve(3, total_time=1.0, start_time=0.0, desc="Simulation.run")


# ---------------------------------------------------------------------- Simulation.run(progress=...)
def _tiny_sim():
    from test_viewer import tiny_scene
    return td.Simulation(tiny_scene(), td.models.hertz_mindlin())


@pytest.fixture(scope="module")
def sim():
    return _tiny_sim()


def test_simulation_run_progress_callback_changes_nothing(sim):
    """A callback sees the run at block boundaries up to the target; the state is the same to the bit
    as without progress (reports only split the run at engine-block boundaries; a CPU run is
    deterministic for any split of run calls)."""
    start, s0, kb = sim.state_dict(), sim.step, sim.engine.pose_block
    n = 40 * kb + 7
    infos = []
    sim.run(steps=n, progress=infos.append)
    with_progress = sim.snapshot()
    assert sim.progress_hook is None
    steps = [i.step for i in infos]
    assert len(steps) >= 2 and steps == sorted(set(steps)) and steps[-1] == s0 + n
    assert all((s - s0) % kb == 0 for s in steps[:-1])          # whole engine blocks between reports
    assert infos[-1].fraction == 1.0 and infos[-1].time == pytest.approx(sim.time, rel=1e-12)
    sim.load_state_dict(start)
    sim.run(steps=n)
    plain = sim.snapshot()
    for k in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(with_progress[k], plain[k], err_msg=k)


def test_simulation_run_progress_true_writes_lines(sim, capsys):
    sim.run(steps=3 * sim.engine.pose_block, progress=True)
    err = capsys.readouterr().err
    assert "Simulation.run:" in err and "100.0 %" in err and "ETA" in err


def test_schedule_plan_counts_the_feed_piston():
    """The planned simulated time of a piston-fed roller study: settling cap + stroke + the piston's
    planned rise at its speed (one layer, no return)."""
    from taichidem.spreading import roller_study
    from test_spreading import POWDER, PSD
    st = roller_study(material=POWDER, psd=PSD, gap=110e-6, roller_speed=0.15, roller_diameter=1e-3,
                      feed="piston", plate_length=0.4e-3, width=0.2e-3, heap_length=0.4e-3, dose_factor=1.5)
    stroke = (0.4e-3 - st.recoater_start + 4 * 110e-6 + 1e-4) / 0.15
    rise = 1.5 * 110e-6 / st.piston["speed"]      # the dose: dose_factor × gap × plate / pocket length
    assert st._planned_time(2e-3) == pytest.approx(2e-3 + stroke + rise, rel=1e-9)


# ---------------------------------------------------------------------- figures, tables, units
@pytest.fixture(scope="module")
def run_file(sim, tmp_path_factory):
    from taichidem.io import WriterHDF5
    path = str(tmp_path_factory.mktemp("fig") / "run.h5")
    s0 = sim.step
    # At(...) fires for the last time at s0 + 200, so the closed writer is never called again
    w = sim.add_operation(WriterHDF5(path, trigger=td.At(range(s0 + 50, s0 + 201, 50))))
    sim.run(steps=200)
    w.close()
    return path


def test_figures_leave_the_backend_and_pyplot_alone(run_file, tmp_path):
    import matplotlib
    from matplotlib.figure import Figure
    from taichidem.app.plots import plot_run, run_figures
    old = matplotlib.get_backend()
    matplotlib.use("svg")                          # a backend plot_run used to replace by Agg
    try:
        import matplotlib.pyplot as plt
        figs = run_figures(run_file)
        files = plot_run(run_file, str(tmp_path / "plots"))
        assert matplotlib.get_backend() == "svg"
        assert plt.get_fignums() == []             # no figure left in pyplot's state
    finally:
        matplotlib.use(old)
    for name in ("packing_fraction", "surface_height", "surface_profile", "timeseries", "summary"):
        assert isinstance(figs[name], Figure)
    assert len(files) == 10 and all(os.path.getsize(f) > 0 for f in files)
    summary = json.load(open(tmp_path / "plots" / "summary.json"))
    assert summary["units"]["layer_top_m"] == "m" and summary["units"]["packing_fraction_mean"] == "-"
    assert summary["units"]["roughness_m"]["rq"] == "m"


def test_every_bed_metric_has_a_unit():
    from taichidem import metrics
    from taichidem.spreading import bed_metrics
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.uniform(0, 1e-3, 200), rng.uniform(-1e-4, 1e-4, 200), rng.uniform(0, 1e-4, 200)])
    m = bed_metrics({"position": x, "radius": np.full(200, 2e-5)}, x_range=(0, 1e-3), width=2e-4, layer_top=1e-4)
    units = metrics.Metrics(m).units
    assert set(units) == set(m) and "?" not in units.values()
    assert units["Rq"] == "m" and units["phi_mean"] == "-" and units["surface_mean"] == "m"
    assert metrics.unit_of("wall_time_s") == "s" and metrics.unit_of("n_whatever") == "count"
    assert metrics.unit_of("mystery") is None
    lines = metrics.Metrics({"Rq": 1.5e-6, "phi_mean": 0.5, "n_particles": 7}).lines(width=4)
    assert lines == ["    Rq = 1.5e-06 m", "  phi_mean = 0.5", "  n_particles = 7"]


def test_tables_are_records_without_pandas_and_frames_with_it(monkeypatch):
    from taichidem import metrics
    from taichidem.spreading import SpreadingResult
    layers = [metrics.Metrics({"phi_mean": 0.5, "Rq": 2e-6}), metrics.Metrics({"phi_mean": 0.55, "Rq": 3e-6})]
    res = SpreadingResult(metrics=layers[-1], layers=layers, snapshot={}, wall_time=1.0, steps=10)
    assert res.units == {"phi_mean": "-", "Rq": "m"}
    monkeypatch.setitem(sys.modules, "pandas", None)          # import pandas raises ImportError
    assert res.table() == [{"layer": 0, "phi_mean": 0.5, "Rq": 2e-6}, {"layer": 1, "phi_mean": 0.55, "Rq": 3e-6}]
    monkeypatch.delitem(sys.modules, "pandas")
    pd = pytest.importorskip("pandas")
    df = res.table()
    assert isinstance(df, pd.DataFrame) and list(df.index) == [0, 1] and df.attrs["units"]["Rq"] == "m"


# ---------------------------------------------------------------------- threads
def test_thread_count_from_env(monkeypatch):
    monkeypatch.setenv("TAICHIDEM_THREADS", "3")
    assert runtime.default_cpu_threads() == 3
    for bad in ("0", "two"):
        monkeypatch.setenv("TAICHIDEM_THREADS", bad)
        with pytest.raises(ValueError, match=f"TAICHIDEM_THREADS='{bad}' must be an integer >= 1"):
            runtime.default_cpu_threads()
    monkeypatch.delenv("TAICHIDEM_THREADS")
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "1")
    assert runtime.default_cpu_threads() == 1
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "100000")        # larger than the affinity: the affinity
    assert runtime.default_cpu_threads() == len(os.sched_getaffinity(0))


def test_cli_bad_thread_variable_is_one_line_exit_2(monkeypatch, capsys):
    monkeypatch.setenv("TAICHIDEM_THREADS", "many")
    assert cli.main(["info", "whatever.h5"]) == 2
    assert capsys.readouterr().err == ("taichidem info: error: taichidem: TAICHIDEM_THREADS='many' must be an "
                                       "integer >= 1 (threads)\n")


@pytest.mark.skipif(shutil.which("taskset") is None or not hasattr(os, "sched_getaffinity"),
                    reason="needs taskset (util-linux) and sched_getaffinity")
def test_thread_count_follows_taskset():
    env = {k: v for k, v in os.environ.items() if k not in ("TAICHIDEM_THREADS", "SLURM_CPUS_PER_TASK")}
    code = "import taichidem as td; td.init(arch='cpu'); print(td.runtime.cpu_threads())"
    p = subprocess.run(["taskset", "-c", "0", sys.executable, "-c", code], capture_output=True, text=True,
                       env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "1"                 # stdout: only the result (no Taichi banner)


# ---------------------------------------------------------------------- the command line
def test_version_and_exit_statuses(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out == f"taichidem {td.__version__}\n"
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    for code in ("0 ", "1 ", "2 ", "130"):
        assert f"\n  {code}" in out


def test_demo_ends_with_the_files_and_how_to_view_them(tmp_path):
    from taichidem.spreading import _files_written

    class W:
        path, n_frames = str(tmp_path / "run.h5"), 4
    lines = []
    _files_written(lines.append, str(tmp_path), W())
    assert lines[0] == f"wrote {tmp_path / 'metrics.json'} and {W.path} (4 frames)"
    assert any(f"taichidem view {W.path}" in ln for ln in lines)
    assert any(f"taichidem plot {W.path} --out" in ln for ln in lines)


# ---------------------------------------------------------------------- live view from a study file
def _study(tmp_path, output_view):
    from test_cli import CONFIG
    from taichidem.app.config import load_config
    (tmp_path / "s.toml").write_text(CONFIG + output_view)
    return load_config(str(tmp_path / "s.toml"))


def test_config_output_view_keys(tmp_path):
    from taichidem.app.config import ConfigError
    st = _study(tmp_path, "[output.view]\nport = 0\nevery_steps = 50\n")
    assert st.config["output"]["view"] == {"enabled": True, "host": "127.0.0.1", "port": 0, "every_steps": 50,
                                           "max_fps": 10.0, "allow_remote": False}
    assert "view" not in _study(tmp_path, "[output.view]\nenabled = false\n").config["output"]
    assert _study(tmp_path, "[output]\nview = true\n").config["output"]["view"]["port"] == 8080
    with pytest.raises(ConfigError, match="output.view.port: 70000 must be <= 65535"):
        _study(tmp_path, "[output.view]\nport = 70000\n")
    with pytest.raises(ConfigError, match="output.view.prot: unknown key"):
        _study(tmp_path, "[output.view]\nprot = 1\n")


def test_config_view_starts_the_live_viewer(sim, tmp_path):
    """A study file with [output.view] starts the viewer of `taichidem run` without --view; it serves."""
    import argparse
    import urllib.request
    st = _study(tmp_path, "[output.view]\nport = 0\n")
    op = cli._start_view(argparse.Namespace(view=False, port=None), st, sim)
    try:
        assert op is not None and op in st.operations
        html = urllib.request.urlopen(op.url, timeout=10).read().decode()
        assert "<html" in html.lower()
    finally:
        op.close()
        sim.operations[:] = [o for o in sim.operations if o[0] is not op]
    none = _study(tmp_path, "")
    assert cli._start_view(argparse.Namespace(view=False, port=None), none, sim) is None
