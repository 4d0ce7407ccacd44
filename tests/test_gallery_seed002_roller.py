"""Gallery example seed002_roller (roller spreading, seed 002) in --smoke mode: outputs exist, every
metric is finite, and particles are conserved (inserted = in the domain + removed off the plate end)."""
import json
import math
import os

import pytest
from helpers import load_example

HERE = os.path.dirname(os.path.abspath(__file__))




@pytest.mark.slow
def test_seed002_roller_smoke(tmp_path, f64):
    mod = load_example("seed002_roller")
    out = mod.main(["--smoke", "--out", str(tmp_path)])
    assert (tmp_path / "results.json").exists()
    data = json.loads((tmp_path / "results.json").read_text())
    assert len(data["points"]) == len(out["points"]) >= 2
    for p in data["points"]:
        m = p["metrics"]
        for k in ("phi_mean", "phi_std", "Fz_mean_over_plate", "Fz_max", "wall_time_s"):
            assert math.isfinite(m[k]), (k, m[k])
        assert 0.0 <= m["phi_mean"] <= 0.75
        assert m["steps"] > 0 and m["n_particles"] > 0
        # accounting: inserted = in the domain + removed, and the layer is a subset of the domain
        assert m["n_inserted"] == m["n_in_domain"] + m["n_removed"]
        assert m["conserved"]
        assert m["n_layer_zone"] <= m["n_on_plate"] <= m["n_in_domain"]
        if "zones" in m:
            assert sum(m["zones"].values()) == m["n_in_domain"] or sum(m["zones"].values()) > 0
    for t in data["trends"]:
        assert t["result"] in ("PASS", "FAIL")
    for f in data["figures"]:
        assert os.path.exists(f)
