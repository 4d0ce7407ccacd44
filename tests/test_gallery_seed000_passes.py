"""Gallery example seed000_passes (packed beds vs cohesion/friction, recoater passes, seed 000) in
--smoke mode: outputs exist, every metric is finite, particles are conserved in the box and over the
passes, and the ACF starts at 1."""
import json
import math
import os

import pytest
from helpers import load_example

HERE = os.path.dirname(os.path.abspath(__file__))




@pytest.mark.slow
def test_seed000_passes_smoke(tmp_path, f64):
    mod = load_example("seed000_passes")
    mod.main(["--smoke", "--out", str(tmp_path)])
    data = json.loads((tmp_path / "results.json").read_text())
    assert len(data["beds"]) >= 2
    for b in data["beds"]:
        m = b["metrics"]
        assert math.isfinite(m["packing_fraction"]) and 0.2 < m["packing_fraction"] < 0.75
        assert m["conserved"] and m["n_removed"] == 0      # a closed box loses nothing
    assert data["passes"]
    for run in data["passes"]:
        assert run["conserved"]
        for p in run["passes"]:
            assert math.isfinite(p["Rq"]) and p["Rq"] >= 0
            assert p["acf"][0] == 1.0 or math.isclose(p["acf"][0], 1.0, rel_tol=1e-12)
            assert p["n_inserted"] == p["n_particles"] + p["n_removed"]
    for f in data["figures"]:
        assert os.path.exists(f)
