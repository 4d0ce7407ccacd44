"""Sweeps (taichidem.sweep): study files, case hashing, the local executor, collect."""
from __future__ import annotations

import csv
import json
import math
import os
import textwrap

import numpy as np
import pytest

from taichidem.sweep import SweepError, case_hash, collect, dump_toml, load_sweep, run_local
from taichidem.sweep.collect import axis_value
from taichidem.sweep.executors import available_cores

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

# A tiny settling box: 0.5 mm x 0.5 mm periodic, 100 um spheres filled to `fill_height` at solid fraction
# 0.25, a few hundred steps (the cases test the machinery, not the settled state).
BASE = """
[base]
study = {name = "tiny", seed = 1}
runtime = {precision = "f64"}
materials.steel = {density = 7800, youngs_modulus = "5 MPa", poisson_ratio = 0.3, restitution = 0.3, friction = 0.5}
psd = {type = "Monodisperse", diameter = "100 um"}
model = {normal = "NormalHertz", damping = "DampingRestitution", tangential = "TangentialMindlin"}
scene = {builder = "box", size = ["0.5 mm", "0.5 mm", "1.2 mm"], fill_height = "0.8 mm", volume_fraction = 0.25, material = "steel"}
simulation = {dt = "auto"}
run = {steps = %(steps)d}
"""


def write_study(tmp_path, body, steps=300, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(body) + BASE % {"steps": steps})
    return str(p)


# --------------------------------------------------------------------------------------------- parsing
def test_grid_cases_and_realisations_make_the_product(tmp_path):
    p = write_study(tmp_path, """
        [sweep]
        name = "g"
        out = "runs"
        realisations = 3
        [grid]
        "materials.steel.friction" = [0.1, 0.5]
        "scene.fill_height" = ["0.6 mm", "0.8 mm"]
        [[cases]]
        "materials.steel.friction" = 0.9
    """)
    sw = load_sweep(p)
    # (2 x 2 grid points + 1 explicit case) x 3 realisations
    assert len(sw.cases) == 15
    assert sw.axes == ["materials.steel.friction", "scene.fill_height"]
    assert sorted({c.seed for c in sw.cases}) == [1, 2, 3]          # base seed 1, then 2, 3
    assert sw.out == str(tmp_path / "runs")
    assert all(os.path.dirname(c.dir) == sw.out and os.path.basename(c.dir) == f"case-{c.id}" for c in sw.cases)
    sw.check()                                                      # every case's config is valid


def test_case_hash_depends_on_the_overrides_only():
    a = {"materials.steel.friction": 0.1, "study.seed": 2}
    b = {"study.seed": 2, "materials.steel.friction": 0.1}
    assert case_hash(a) == case_hash(b)                             # order-independent
    assert len(case_hash(a)) == 10
    assert case_hash(a) != case_hash({"materials.steel.friction": 0.1, "study.seed": 3})
    assert case_hash(a) != case_hash({"materials.steel.friction": 0.10000000000000002, "study.seed": 2})


def test_adding_an_axis_value_keeps_the_other_cases_directories(tmp_path):
    body = """
        [sweep]
        out = "runs"
        [grid]
        "materials.steel.friction" = %s
    """
    ids1 = {c.id for c in load_sweep(write_study(tmp_path, body % "[0.1, 0.5]", name="a.toml")).cases}
    ids2 = {c.id for c in load_sweep(write_study(tmp_path, body % "[0.1, 0.5, 0.9]", name="b.toml")).cases}
    assert ids1 < ids2 and len(ids2 - ids1) == 1


def test_resolved_config_round_trips_through_toml(tmp_path):
    p = write_study(tmp_path, """
        [sweep]
        out = "runs"
        checkpoint_every = 100
        [grid]
        "scene.fill_height" = ["0.6 mm"]
    """)
    sw = load_sweep(p)
    cfg = sw.resolved(sw.cases[0])
    assert cfg["scene"]["fill_height"] == "0.6 mm" and cfg["study"]["seed"] == 1
    assert cfg["output"]["hdf5"]["path"] == "run.h5"
    assert cfg["output"]["checkpoint"] == {"directory": "checkpoints", "every_steps": 100, "keep": 2}
    assert tomllib.loads(dump_toml(cfg)) == cfg
    odd = {"a b": {"x.y": [1, 2.5, "3 mm", True]}, "pairs": [{"a": "s", "b": "t", "friction": 0.2}],
           "t": {"inline": {"k": 1e-9}}}
    assert tomllib.loads(dump_toml(odd)) == odd


@pytest.mark.parametrize("body, words", [
    ("[sweep]\nrealisations = 0\n", ["sweep.realisations", "0", ">= 1"]),
    ("[sweep]\nrealisatons = 2\n", ["sweep.realisatons", "did you mean 'realisations'"]),
    ("[sweep]\n[grid]\n\"materials.steel.friction\" = 0.2\n", ["grid.materials.steel.friction", "list"]),
    ("[sweep]\n[grid]\n\"study.seed\" = [1, 2]\n", ["study.seed", "realisations"]),
    ("[sweep]\n[[cases]]\nx = 1\n[[cases]]\nx = 1\n", ["same overrides"]),
    ("[sweep]\nsummary = \"bad\"\n", ["sweep.summary", "'bad'"]),
    ("[sweep]\n[executor.slurm]\ntime = \"soon\"\n", ["executor.slurm.time", "soon"]),
    ("[sweep]\n[executor.slurm]\npartiton = \"gpu\"\n", ["executor.slurm.partiton", "did you mean 'partition'"]),
    ("[sweep]\nbase = \"missing.toml\"\n", ["give the base config once"]),
])
def test_bad_sweep_files_name_the_key_and_the_value(tmp_path, body, words):
    p = write_study(tmp_path, body)
    with pytest.raises(SweepError) as e:
        load_sweep(p)
    for w in words:
        assert w in str(e.value)


def test_a_bad_case_value_is_reported_before_anything_runs(tmp_path):
    p = write_study(tmp_path, """
        [sweep]
        out = "runs"
        [grid]
        "materials.steel.friction" = [0.3, -1.0]
    """)
    sw = load_sweep(p)
    with pytest.raises(SweepError, match=r"case-\w+ \{'materials.steel.friction': -1.0\}.*friction"):
        run_local(sw, echo=lambda *a: None)
    assert not os.path.exists(sw.out)


def test_slurm_time_limits():
    from taichidem.sweep.study import _time_limit
    assert _time_limit("30 min", "t") == 1800.0
    assert _time_limit("2 h", "t") == 7200.0
    assert _time_limit("1:30:00", "t") == 5400.0
    assert _time_limit("90 s", "t") == 90.0
    assert _time_limit("05:00", "t") == 300.0                     # mm:ss as sbatch reads it


def test_axis_values_in_si():
    assert axis_value("0.4 mm") == pytest.approx(4e-4, rel=1e-15)
    assert axis_value(0.3) == 0.3 and axis_value(2) == 2.0
    assert axis_value("7.8 g/cm3") == pytest.approx(7800.0)
    assert axis_value("NormalHertz") is None and axis_value(True) is None


# ------------------------------------------------------------------------------------- collect (no runs)
def _fake_case(out, cid, point, k, seed, metrics, axes):
    d = out / f"case-{cid}"
    d.mkdir(parents=True)
    (d / "case.json").write_text(json.dumps({"id": cid, "point": point, "seed": seed, "k": k, "axes": axes,
                                             "overrides": point | {"study.seed": seed}}))
    if metrics is not None:
        (d / "summary.json").write_text(json.dumps({"id": cid, "point": point, "seed": seed, "k": k,
                                                    "metrics": metrics, "wall_time_s": 1.0, "resumed_from": None}))
    else:
        (d / "failed.json").write_text(json.dumps({"id": cid, "rc": 1}))


def test_collect_tables_means_and_figures(tmp_path):
    out = tmp_path / "runs"
    axes = ["materials.steel.friction", "scene.fill_height"]
    vals = {(0.1, "0.6 mm"): [1.0, 2.0, 4.0], (0.5, "0.6 mm"): [3.0, 3.0, 6.0], (0.1, "0.8 mm"): [0.5, 0.5, 0.5]}
    n = 0
    for (mu, h), ys in vals.items():
        for k, y in enumerate(ys):
            _fake_case(out, f"{n:010x}", {axes[0]: mu, axes[1]: h}, k, 1 + k, {"phi": y, "n_particles": 10 + k}, axes)
            n += 1
    _fake_case(out, "f" * 10, {axes[0]: 0.9, axes[1]: "0.6 mm"}, 0, 1, None, axes)
    res = collect(str(out))
    with open(out / "cases.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 10
    assert sum(r["status"] == "failed" for r in rows) == 1
    r0 = next(r for r in rows if r["id"] == f"{0:010x}")
    assert float(r0["phi"]) == 1.0 and r0[axes[1]] == "0.6 mm" and float(r0[axes[1] + " [SI]"]) == pytest.approx(6e-4)
    with open(out / "points.csv") as fh:
        pts = {(float(r[axes[0]]), r[axes[1]]): r for r in csv.DictReader(fh)}
    p = pts[(0.1, "0.6 mm")]
    # mean of 1, 2, 4 and its sample standard deviation sqrt(((1-7/3)^2 + (2-7/3)^2 + (4-7/3)^2) / 2)
    assert float(p["phi_mean"]) == pytest.approx(7.0 / 3.0, rel=1e-12)
    assert float(p["phi_std"]) == pytest.approx(math.sqrt(7.0 / 3.0), rel=1e-12)
    assert int(p["n"]) == 3
    assert float(pts[(0.1, "0.8 mm")]["phi_std"]) == 0.0
    assert int(pts[(0.9, "0.6 mm")]["n"]) == 0
    figs = [f for f in res["files"] if f.endswith(".png")]
    # two metrics (phi, n_particles) against two axes
    assert len(figs) == 4 and all(os.path.getsize(f) > 1000 for f in figs)
    pq = pytest.importorskip("pyarrow.parquet")
    t = pq.read_table(out / "cases.parquet").to_pydict()
    assert len(t["id"]) == 10 and sorted(x for x in t["phi"] if x is not None)[:2] == [0.5, 0.5]


def test_collect_of_an_empty_directory_says_so(tmp_path):
    with pytest.raises(FileNotFoundError, match="no case directories"):
        collect(str(tmp_path))


# ------------------------------------------------------------------------------ local executor, for real
@pytest.mark.slow
def test_six_case_local_sweep_skips_finished_cases_and_reports_a_failed_one(tmp_path):
    # friction 0.1 / 0.8 x 3 realisations = 6 cases, plus one case whose filling cannot reach a solid
    # fraction of 0.7 (random sequential addition jams near 0.38): it fails in its own process
    p = write_study(tmp_path, """
        [sweep]
        name = "six"
        out = "runs"
        realisations = 3
        checkpoint_every = 100
        [grid]
        "materials.steel.friction" = [0.1, 0.8]
        [executor.local]
        parallel = 2
    """, steps=300)
    sw = load_sweep(p)
    assert len(sw.cases) == 6
    msgs = []
    rep = run_local(sw, echo=msgs.append)
    assert sorted(rep.done) == sorted(c.id for c in sw.cases) and not rep.failed
    for c in sw.cases:
        s = json.load(open(os.path.join(c.dir, "summary.json")))
        m = s["metrics"]
        assert m["step"] == 300 and s["threads"] == max(1, available_cores() // 2)   # cores / 2 parallel cases
        # fill_box stops within one particle volume of 0.25 x V_box: V = 0.5 x 0.5 x 0.8 mm3, v = pi/6 (0.1 mm)^3
        n_exact = 0.25 * 0.5 * 0.5 * 0.8 / (math.pi / 6 * 0.1 ** 3)
        assert abs(m["n_particles"] - n_exact) <= 1.0
        assert os.path.exists(os.path.join(c.dir, "config.toml")) and os.path.exists(os.path.join(c.dir, "run.h5"))
        assert os.listdir(os.path.join(c.dir, "checkpoints"))
    # the same realisation (seed) has the same particles whatever the friction; realisations differ
    by = {(c.point["materials.steel.friction"], c.seed): json.load(open(os.path.join(c.dir, "summary.json")))
          for c in sw.cases}
    for seed in (1, 2, 3):
        assert by[(0.1, seed)]["metrics"]["n_particles"] == by[(0.8, seed)]["metrics"]["n_particles"]
    assert len({by[(0.1, s)]["metrics"]["surface_height"] for s in (1, 2, 3)}) == 3
    # submitted again: all six are skipped, nothing runs
    before = {c.id: os.path.getmtime(os.path.join(c.dir, "summary.json")) for c in sw.cases}
    rep2 = run_local(load_sweep(p), echo=msgs.append)
    assert sorted(rep2.skipped) == sorted(before) and not rep2.done
    assert before == {c.id: os.path.getmtime(os.path.join(c.dir, "summary.json")) for c in sw.cases}
    # collect: 6 rows, 2 points of 3 realisations, a figure per metric and axis
    res = collect(sw.out)
    assert len(res["rows"]) == 6 and len(res["points"]) == 2
    assert {pt["n"] for pt in res["points"]} == {3}
    assert os.path.exists(os.path.join(sw.out, "figures", "packing_fraction__materials.steel.friction.png"))
    # an added case that fails is reported with its log and does not stop another added one
    p2 = write_study(tmp_path, """
        [sweep]
        name = "six"
        out = "runs"
        realisations = 1
        [[cases]]
        "scene.volume_fraction" = 0.7
        [[cases]]
        "materials.steel.friction" = 0.3
    """, steps=300, name="s2.toml")
    rep3 = run_local(load_sweep(p2), echo=msgs.append)
    assert len(rep3.failed) == 1 and len(rep3.done) == 1
    failed = json.load(open(rep3.logs[rep3.failed[0]].replace("log.txt", "failed.json")))
    assert failed["rc"] != 0 and "volume_fraction" in failed["log_tail"] + open(rep3.logs[rep3.failed[0]]).read()
    assert any("failed" in m and "log" in m for m in msgs)


def test_cli_sweep_collect_calibrate_help_and_errors(tmp_path, capsys):
    from taichidem.app import cli
    for sub in ("sweep", "collect", "calibrate"):
        with pytest.raises(SystemExit) as e:
            cli.main([sub, "--help"])
        assert e.value.code == 0 and f"usage: taichidem {sub}" in capsys.readouterr().out
    bad = write_study(tmp_path, "[sweep]\nrealisations = -2\n")
    assert cli.main(["sweep", bad]) == 2
    assert "sweep.realisations: -2" in capsys.readouterr().err
    assert cli.main(["collect", str(tmp_path / "nothing")]) == 2
    assert "is not a directory" in capsys.readouterr().err
    out = tmp_path / "runs"
    _fake_case(out, "a" * 10, {"x": 1.0}, 0, 1, {"phi": 0.5}, ["x"])
    assert cli.main(["collect", str(out), "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "1 cases (1 done), 1 points" in text and "cases.csv" in text


# ------------------------------------------------------------------------------------------ summaries
def test_bed_summary_of_a_simple_cubic_lattice_is_pi_over_six():
    from taichidem.sweep.summary import bed_summary
    d, m, n = 1e-4, 6, 10                          # 6 x 6 columns (periodic x, y), 10 layers
    g = (np.arange(m) + 0.5) * d
    x, y, z = np.meshgrid(g, g, (np.arange(n) + 0.5) * d, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    fr = {"position": pos, "radius": np.full(len(pos), d / 2), "velocity": np.zeros_like(pos),
          "mass": np.ones(len(pos)), "time": 0.0, "step": 0}
    s = bed_summary(fr, ([0, 0, 0], [m * d, m * d, 2 * n * d]), (True, True, False))
    assert s["n_particles"] == m * m * n
    assert s["surface_height"] == pytest.approx(n * d, rel=1e-12)     # every column tops out at n d
    # the slab from 2 d to (n - 2) d holds whole lattice cells: the solid fraction is pi / 6 exactly
    assert s["packing_fraction"] == pytest.approx(np.pi / 6, rel=1e-9)
    assert s["kinetic_energy"] == 0.0 and s["max_speed"] == 0.0


@pytest.mark.parametrize("theta", [25.0, 35.0])
def test_heap_summary_returns_the_angle_of_a_tent_of_spheres(theta):
    from taichidem.sweep.summary import heap_summary
    d, L = 1e-4, 6e-3
    xs = np.arange(d / 2, L, d / 4)
    tops = np.tan(np.radians(theta)) * (L / 2 - np.abs(xs - L / 2))
    pos = np.stack([xs, np.full_like(xs, d / 2), tops - d / 2], axis=1)
    keep = pos[:, 2] > d / 2
    pos = pos[keep]
    fr = {"position": pos, "radius": np.full(len(pos), d / 2), "velocity": np.zeros_like(pos),
          "mass": np.ones(len(pos)), "time": 0.0, "step": 0}
    s = heap_summary(fr, ([0, 0, 0], [L, d, L]), (False, True, False))
    # each column maximum of z + r is the top of a sphere on the tent line (spheres every d / 4, columns
    # 2 d wide), shifted along x by the same amount on every column of a flank: the fitted slope is the
    # tent's; 0.01 deg allows for the columns that straddle the apex or the 20 % / 80 % band edges
    assert s["repose_left"] == pytest.approx(theta, abs=0.01)
    assert s["repose_right"] == pytest.approx(theta, abs=0.01)
    assert s["heap_height"] == pytest.approx(np.tan(np.radians(theta)) * L / 2, rel=0.05)


def test_example_studies_and_calibrations_load():
    from taichidem.app.config import load_config
    from taichidem.sweep.calibrate import load_calibration
    here = os.path.join(os.path.dirname(__file__), "..", "examples", "studies")
    sw = load_sweep(os.path.join(here, "tiny_box.toml"))
    assert len(sw.cases) == 5
    sw.check()
    for name in ("pour_packing.toml", "heap_repose.toml"):
        load_config(os.path.join(here, name))
    for name in ("calibrate_packing.toml", "calibrate_heap.toml"):
        cal = load_calibration(os.path.join(here, name))
        cal.sweep([{k: lo for k, (lo, hi) in cal.parameters.items()}], "probe").check()
