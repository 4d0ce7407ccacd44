"""The gallery examples (examples/seed00N_*.py) at ``--scale smoke``: each runs once and its outputs are
checked by the common checks (results.json exists and says smoke, every numeric metric is finite, the
figures exist and are not empty, particles are accounted for: inserted = in the domain + removed) and
by the example's own physical checks below.

One test per example (not a shared fixture with several tests), so that pytest-xdist never runs an
example's smoke twice on two workers."""
import json
import math
import os

import numpy as np
import pytest
from helpers import load_example

HERE = os.path.dirname(os.path.abspath(__file__))


def _mode(data):
    return data["mode"] if "mode" in data else data["setup"]["mode"]


def _numbers(d, path=""):
    """(path, value) of every int/float in a nested dict/list (bools are not numbers here)."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(d, (list, tuple)):
        for i, v in enumerate(d):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        yield path, d


def _metric_dicts(data):
    """The metrics of every result row of an example (points, beds, passes)."""
    for p in data.get("points", []):
        yield p["metrics"]
    for b in data.get("beds", []):
        yield b["metrics"]
    for run in data.get("passes", []):
        for p in run["passes"]:
            yield {k: v for k, v in p.items() if k not in ("acf", "H", "x", "lags")}


def _accounting(name, data, res):
    """(inserted, in the domain, removed) of every run of an example."""
    if name in ("seed001_blade", "seed003_blade_adhesion"):
        for p in res["points"]:
            for run in p["runs"]:
                a = run["accounting"]
                yield a["inserted"], a["on_plate"] + a["in_heap"] + a["elsewhere"], a["removed"]
    elif name == "seed000_passes":
        for run in data["passes"]:
            for p in run["passes"]:
                yield p["n_inserted"], p["n_particles"], p["n_removed"]
    elif name == "seed002_roller":
        for p in data["points"]:
            m = p["metrics"]
            yield m["n_inserted"], m["n_in_domain"], m["n_removed"]
    elif name == "seed004_moisture":
        for p in data["points"]:
            m = p["metrics"]
            yield m["n_particles"], m["n_in_domain"], m["n_removed"]


# ------------------------------------------------------------------------- each example's own checks
def check_seed000_passes(data, res, out):
    assert len(data["beds"]) >= 2
    for b in data["beds"]:
        m = b["metrics"]
        # a random packing of spheres lies between loose random (~0.2 for cohesive beds) and 0.74 (FCC)
        assert 0.2 < m["packing_fraction"] < 0.75
        assert m["conserved"] and m["n_removed"] == 0      # a closed box loses nothing
    assert data["passes"]
    for run in data["passes"]:
        assert run["conserved"]
        for p in run["passes"]:
            assert math.isfinite(p["Rq"]) and p["Rq"] >= 0
            # the autocorrelation at lag 0 is 1 by definition (normalised by the variance)
            assert math.isclose(p["acf"][0], 1.0, rel_tol=1e-12)


def check_seed001_blade(data, res, out):
    for p in data["points"]:
        for k in ("packing_density", "phi_mean", "max_overlap_rel"):
            assert k in p["metrics"], k
        assert 0.0 <= p["metrics"]["packing_density"] < 0.75
        assert p["n_particles"] > 0 and all(s > 0 for s in p["steps"])
    assert {t["status"] for t in data["trends"]} <= {"PASS", "FAIL", "SKIP"}
    for p in res["points"]:
        for run in p["runs"]:
            a = run["accounting"]
            assert a["balanced"], a
            assert a["removed"] > 0 or a["on_plate"] > 0   # the blade moved powder
            # the along-bed profile's equal windows tile the PD box exactly and the sphere-box volumes are
            # exact, so their mean is the box's PD (to rounding: 1e-9 relative, far below any grain's share)
            prof = run["pd_profile"]
            assert len(prof["pd"]) == len(prof["x_m"]) == 8
            assert np.mean(prof["pd"]) == pytest.approx(run["metrics"]["packing_density"], rel=1e-9, abs=1e-12)
            assert np.all(np.diff(prof["x_m"]) > 0) and prof["window_m"] > 0


def check_seed002_roller(data, res, out):
    assert len(data["points"]) == len(res["points"]) >= 2
    for p in data["points"]:
        m = p["metrics"]
        for k in ("phi_mean", "phi_std", "Fz_mean_over_plate", "Fz_max", "wall_time_s"):
            assert math.isfinite(m[k]), (k, m[k])
        assert 0.0 <= m["phi_mean"] <= 0.75
        assert m["steps"] > 0 and m["n_particles"] > 0
        assert m["conserved"]
        # the layer zone is part of the plate, the plate part of the domain
        assert m["n_layer_zone"] <= m["n_on_plate"] <= m["n_in_domain"]
        if "zones" in m:
            assert sum(m["zones"].values()) == m["n_in_domain"] or sum(m["zones"].values()) > 0
    for t in data["trends"]:
        assert t["result"] in ("PASS", "FAIL")


def check_seed003_blade_adhesion(data, res, out):
    for p in data["points"]:
        for k in ("packing_fraction", "coordination", "mean_diameter", "max_overlap_rel",
                  "phi_mean_gap", "layer_height", "phi_below_surface"):
            assert k in p["metrics"], k
        m = p["metrics"]
        assert 0.0 <= m["packing_fraction"] < 0.75
        # the mean surface lies below the top of the tallest grain on the blade's gap
        assert 0.0 <= m["layer_height"] <= p["params"]["gap"] + 70e-6
        assert 0.0 <= m["phi_below_surface"] < 0.75
        assert p["n_particles"] > 0 and all(s > 0 for s in p["steps"])
    assert {t["status"] for t in data["trends"]} <= {"PASS", "FAIL", "SKIP"}
    for p in res["points"]:
        run = p["runs"][0]
        a = run["accounting"]
        assert a["balanced"], a
        assert a["removed"] > 0 or a["on_plate"] > 0       # the blade moved powder
        # the rough plate's fixed spheres are not counted as powder; one value per cell in each profile
        assert a["fixed"] == run["n_substrate"] > 0
        n = len(run["cells"]["x_center"])
        assert n >= 2 and all(len(run["cells"][k]) == n for k in ("phi", "Z", "d_mean", "count"))


def check_seed004_moisture(data, res, out):
    pts = data["points"]
    assert len(pts) >= 2
    for p in pts:
        m = p["metrics"]
        for k in ("void_fraction", "Rq", "mass_flow_rate", "agglomerated_pct", "moisture_content", "wall_time_s"):
            assert math.isfinite(m[k]), (k, m[k])
        assert 0.0 <= m["void_fraction"] <= 1.0
        assert m["conserved"]
        if "bin_stress" in m:
            for b in m["bin_stress"].values():
                assert all(math.isfinite(v) for v in b["T"])
    dry = [p["metrics"] for p in pts if p["params"]["RH"] == 0.0]
    wet = [p["metrics"] for p in pts if p["params"]["RH"] > 0.0]
    assert dry and wet
    # RH = 0: zero bridge volume, so no liquid bond can exist; RH > 0: bridges form at contact
    assert all(m["n_bonds"] == 0 and m["agglomerated_pct"] == 0.0 for m in dry)
    assert all(m["n_bonds"] > 0 for m in wet)


EXAMPLES = ["seed000_passes", "seed001_blade", "seed002_roller", "seed003_blade_adhesion", "seed004_moisture"]


@pytest.mark.slow
@pytest.mark.parametrize("name", EXAMPLES)
def test_gallery_smoke(name, tmp_path, f64):
    res = load_example(name).main(["--scale", "smoke", "--out", str(tmp_path)])
    path = tmp_path / "results.json"
    assert path.is_file()
    data = json.loads(path.read_text())
    assert _mode(data) == "smoke"
    # every numeric metric is finite (NaN/inf would be written as NaN, or as null by the blade examples)
    rows = list(_metric_dicts(data))
    assert rows, "no metrics"
    for m in rows:
        assert m, "empty metrics"
        for k, v in _numbers(m):
            assert math.isfinite(v), (k, v)
        if name in ("seed001_blade", "seed003_blade_adhesion"):
            # these write NaN as null: a metric left unmeasured is listed under "unmeasured", never null
            assert all(isinstance(v, (int, float)) for v in m.values()), m
    # figures exist and are not empty
    figs = data["figures"]
    assert figs
    for f in figs:
        f = f if os.path.isabs(f) else os.path.join(tmp_path, f)
        assert os.path.isfile(f) and os.path.getsize(f) > 0, f
    # particles accounted for: inserted = in the domain + removed, for every run
    acc = list(_accounting(name, data, res))
    assert acc
    for inserted, in_domain, removed in acc:
        assert inserted > 0 and inserted == in_domain + removed, (inserted, in_domain, removed)
    globals()[f"check_{name}"](data, res, tmp_path)


@pytest.mark.parametrize("name", ["seed001_blade", "seed003_blade_adhesion"])
def test_config_loads(name):
    from taichidem.app.config import load_config
    study = load_config(os.path.join(HERE, "..", "examples", "configs", f"{name}.toml"))
    assert study.config["scene"]["builder"] == "blade" and study.config["scene"]["gap"] > 0


