"""Gallery example seed001_blade (EDEM blade, Hertz-Mindlin + JKR): the --smoke run writes its outputs,
every metric is finite and the particles are accounted for."""
import json
import math
import os

import pytest
from helpers import load_example

HERE = os.path.dirname(os.path.abspath(__file__))




@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("seed001")
    res = load_example("seed001_blade").main(["--smoke", "--out", str(out)])
    return out, res


def test_outputs_exist_and_metrics_finite(smoke):
    out, res = smoke
    assert os.path.isfile(out / "results.json")
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["mode"] == "smoke" and on_disk["points"]
    assert res["figures"] and all(os.path.getsize(out / f) > 0 for f in res["figures"])
    for p in on_disk["points"]:
        assert p["metrics"], "no metrics"
        for k, v in p["metrics"].items():
            assert isinstance(v, (int, float)) and math.isfinite(v), (k, v)
        for k in ("packing_density", "phi_mean", "max_overlap_rel"):
            assert k in p["metrics"], k
        assert 0.0 <= p["metrics"]["packing_density"] < 0.75
        assert p["n_particles"] > 0 and all(s > 0 for s in p["steps"])
    assert {t["status"] for t in on_disk["trends"]} <= {"PASS", "FAIL", "SKIP"}


def test_particles_accounted_for(smoke):
    # inserted = on the plate + in the heap region + elsewhere in the domain + removed (fell off the end)
    _, res = smoke
    for p in res["points"]:
        for run in p["runs"]:
            a = run["accounting"]
            assert a["balanced"], a
            assert a["inserted"] == a["on_plate"] + a["in_heap"] + a["elsewhere"] + a["removed"]
            assert a["removed"] > 0 or a["on_plate"] > 0   # the blade moved powder


def test_config_loads():
    from taichidem.app.config import load_config
    study = load_config(os.path.join(HERE, "..", "examples", "configs", "seed001_blade.toml"))
    assert study.config["scene"]["builder"] == "blade" and study.config["scene"]["gap"] > 0
