"""Calibration (taichidem.sweep.calibrate): the search and its uncertainty on analytic models, and one
small calibration against a target made by the simulator itself."""
from __future__ import annotations

import json
import os
import textwrap

import numpy as np
import pytest

from taichidem.sweep import SweepError
from taichidem.sweep.calibrate import (InsensitiveParameterWarning, calibrate, load_calibration,
                                       synthetic_target)

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "examples", "studies")


def write_cal(tmp_path, body, name="cal.toml"):
    p = tmp_path / name
    base = os.path.abspath(os.path.join(EXAMPLES, "pour_packing.toml"))
    p.write_text(textwrap.dedent(body).replace("BASE", base))
    return str(p)


# a linear "virtual test": packing = 0.62 - 0.05 mu + e_k, the same e_k at every point (common random
# numbers: realisation k has the same powder everywhere)
NOISE = np.array([-0.004, 0.0, 0.004])


def linear_model(points, tag):
    return [{"packing_fraction": 0.62 - 0.05 * p["materials.powder.friction"] + NOISE} for p in points]


def test_grid_then_bounded_optimiser_recovers_a_linear_model_and_its_scatter(tmp_path):
    cal = load_calibration(write_cal(tmp_path, """
        [calibration]
        base = "BASE"
        out = "runs"
        realisations = 3
        grid_points = 3
        refine = 12
        [parameters]
        "materials.powder.friction" = [0.05, 0.8]
        [targets]
        packing_fraction = 0.601
    """))
    res = calibrate(cal, evaluate=linear_model, echo=lambda *a: None)
    # 0.62 - 0.05 mu = 0.601  ->  mu = 0.38; Brent's bounded search stops within xatol = h / 100 = 0.00375
    # of it, and proposals are rounded to 1/1000 of the range (0.00075)
    assert res.values["materials.powder.friction"] == pytest.approx(0.38, abs=0.00375 + 0.00075)
    assert res.optimiser_evaluations >= 1
    # each realisation alone: mu_k = mu* + e_k / 0.05 -> spread e_k / 0.05 = (-0.08, 0, 0.08), s.d. 0.08
    mu = res.values["materials.powder.friction"]
    assert res.per_realisation["materials.powder.friction"] == pytest.approx(
        list(mu + (0.62 - 0.05 * mu - 0.601 + NOISE) / 0.05), abs=1e-9)
    assert res.uncertainty["materials.powder.friction"] == pytest.approx(0.08, rel=1e-6)
    assert res.sensitivity["packing_fraction"]["materials.powder.friction"] == pytest.approx(-0.05, rel=1e-9)
    assert res.scatter["packing_fraction"] == pytest.approx(0.004, rel=1e-9)   # s.d. of (-0.004, 0, 0.004)
    assert not res.warnings
    saved = json.load(open(os.path.join(cal.out, "calibration.json")))
    assert saved["values"] == res.values


def test_a_parameter_without_effect_is_reported_insensitive(tmp_path):
    cal = load_calibration(write_cal(tmp_path, """
        [calibration]
        base = "BASE"
        out = "runs"
        realisations = 3
        grid_points = 3
        refine = 0
        [parameters]
        "materials.powder.friction" = [0.05, 0.8]
        "materials.powder.restitution" = [0.1, 0.9]
        [targets]
        packing_fraction = 0.60
    """))

    def model(points, tag):        # restitution has no effect at all; friction lowers the packing
        return [{"packing_fraction": 0.62 - 0.05 * p["materials.powder.friction"] + NOISE} for p in points]

    with pytest.warns(InsensitiveParameterWarning, match="insensitive to materials.powder.restitution") as w:
        res = calibrate(cal, evaluate=model, echo=lambda *a: None)
    assert len(res.warnings) == 1 and "restitution" in res.warnings[0] and len(w) == 1
    # the effect of friction over its bounds, 0.05 x 0.75 = 0.0375, is far above 2 x 0.004: no warning for it

    def weak(points, tag):         # friction's effect over the bounds (0.005) below 2 s.d. of the scatter
        return [{"packing_fraction": 0.62 - 0.005 / 0.75 * p["materials.powder.friction"] + NOISE} for p in points]

    cal.parameters = {"materials.powder.friction": (0.05, 0.8)}
    with pytest.warns(InsensitiveParameterWarning, match=r"friction: over \[0.05, 0.8\] packing_fraction changes by 0.005"):
        calibrate(cal, evaluate=weak, echo=lambda *a: None)


@pytest.mark.parametrize("body, words", [
    ("[calibration]\nbase = \"BASE\"\n[targets]\npacking_fraction = 0.6\n", ["[parameters]"]),
    ("[calibration]\nbase = \"BASE\"\n[parameters]\n\"materials.powder.friction\" = [0.8, 0.1]\n"
     "[targets]\npacking_fraction = 0.6\n", ["parameters.materials.powder.friction", "[0.8, 0.1]", "lo < hi"]),
    ("[calibration]\nbase = \"BASE\"\n[parameters]\n\"materials.powder.friction\" = [0.1, 0.8]\n"
     "[targets]\nrepose_angle = 30\n", ["targets.repose_angle", "summary 'bed'"]),
    ("[calibration]\nbase = \"BASE\"\n[parameters]\n\"materials.powder.friction\" = [0.1, 0.8]\n"
     "[targets]\npacking_fraction = {value = 0.6, sigma = -1}\n", ["targets.packing_fraction.sigma", "-1"]),
    ("[calibration]\nbase = \"BASE\"\ngrid_points = 1\n[parameters]\n\"materials.powder.friction\" = [0.1, 0.8]\n"
     "[targets]\npacking_fraction = 0.6\n", ["calibration.grid_points", ">= 2"]),
])
def test_bad_calibration_files_name_the_key_and_the_value(tmp_path, body, words):
    with pytest.raises(SweepError) as e:
        load_calibration(write_cal(tmp_path, body))
    for w in words:
        assert w in str(e.value)


@pytest.mark.slow
def test_calibration_recovers_the_friction_of_a_target_made_by_the_simulator(tmp_path):
    # virtual test: examples/studies/pour_packing.toml (about 290 spheres poured into a periodic box,
    # 12 ms); one parameter, a coarse grid of 3 points then 2 optimiser evaluations, 2 realisations each
    cal = load_calibration(write_cal(tmp_path, """
        [calibration]
        name = "ci"
        base = "BASE"
        out = "runs"
        realisations = 2
        grid_points = 3
        refine = 2
        [parameters]
        "materials.powder.friction" = [0.05, 0.65]
        [targets]
        packing_fraction = 0.0
        [executor.local]
        parallel = 2
    """))
    true_mu = 0.3
    target = synthetic_target(cal, {"materials.powder.friction": true_mu}, seed0=1000, realisations=2,
                              echo=lambda *a: None)
    cal.targets = {"packing_fraction": (target["packing_fraction"][0], None)}
    res = calibrate(cal, echo=print)
    mu, sd = res.values["materials.powder.friction"], res.uncertainty["materials.powder.friction"]
    print("\n".join(res.lines()), "target", target)
    # friction changes the packing of the poured bed by much more than the realisation scatter ...
    assert not res.warnings
    assert res.sensitivity["packing_fraction"]["materials.powder.friction"] < 0     # more friction, looser bed
    # ... so the fit is informative (its spread a fraction of the range) and recovers the true value within
    # twice the spread over realisations (the target's own realisations add their scatter to the fit's)
    assert sd < 0.6 / 3
    assert abs(mu - true_mu) <= 2.0 * sd


def test_points_without_a_value_are_not_used_and_none_at_all_is_an_error(tmp_path):
    cal = load_calibration(write_cal(tmp_path, """
        [calibration]
        base = "BASE"
        out = "runs"
        realisations = 3
        grid_points = 4
        refine = 0
        [parameters]
        "materials.powder.friction" = [0.05, 0.8]
        [targets]
        packing_fraction = 0.601
    """))

    def gappy(points, tag):        # no value at the lowest friction (as a heap too flat to fit)
        return [{"packing_fraction": (0.62 - 0.05 * p["materials.powder.friction"] + NOISE)
                 if p["materials.powder.friction"] > 0.1 else np.full(3, np.nan)} for p in points]

    res = calibrate(cal, evaluate=gappy, echo=lambda *a: None)
    # grid 0.05, 0.3, 0.55, 0.8: the best usable point is 0.3 (0.62 - 0.015 = 0.605, nearest to 0.601)
    assert res.values["materials.powder.friction"] == pytest.approx(0.3)
    assert res.sensitivity["packing_fraction"]["materials.powder.friction"] == pytest.approx(-0.05, rel=1e-9)
    with pytest.raises(SweepError, match="no finite value of packing_fraction"):
        calibrate(cal, evaluate=lambda pts, tag: [{"packing_fraction": np.full(3, np.nan)} for _ in pts],
                  echo=lambda *a: None)
