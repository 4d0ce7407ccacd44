"""Gallery example seed004_moisture (liquid bridges + argon drag, seed 004) in --smoke mode: outputs
exist, every metric is finite, particles are conserved, and dry powder has no bridges (so no
agglomeration) while moist powder does."""
import json
import math
import os

import pytest
from helpers import load_example

HERE = os.path.dirname(os.path.abspath(__file__))




@pytest.mark.slow
def test_seed004_moisture_smoke(tmp_path, f64):
    mod = load_example("seed004_moisture")
    mod.main(["--smoke", "--out", str(tmp_path)])
    data = json.loads((tmp_path / "results.json").read_text())
    pts = data["points"]
    assert len(pts) >= 2
    for p in pts:
        m = p["metrics"]
        for k in ("void_fraction", "Rq", "mass_flow_rate", "agglomerated_pct", "moisture_content", "wall_time_s"):
            assert math.isfinite(m[k]), (k, m[k])
        assert 0.0 <= m["void_fraction"] <= 1.0
        assert m["conserved"] and m["n_particles"] == m["n_in_domain"] + m["n_removed"]
        if "bin_stress" in m:
            for b in m["bin_stress"].values():
                assert all(math.isfinite(v) for v in b["T"])
    dry = [p["metrics"] for p in pts if p["params"]["RH"] == 0.0]
    wet = [p["metrics"] for p in pts if p["params"]["RH"] > 0.0]
    assert dry and wet
    # RH = 0: zero bridge volume, so no liquid bond can exist; RH > 0: bridges form at contact
    assert all(m["n_bonds"] == 0 and m["agglomerated_pct"] == 0.0 for m in dry)
    assert all(m["n_bonds"] > 0 for m in wet)
    for f in data["figures"]:
        assert os.path.exists(f)
