"""Fast stress cases (taichidem.stress): the guards fire where the results go wrong, and stay quiet on
hard but valid scenes. The full sweep is ``python -m taichidem.stress --full`` (docs/reliability.md)."""
import math

import pytest

from taichidem import stress


@pytest.mark.parametrize("fraction", [0.2, 3.0])
def test_restitution_is_right_or_a_guard_fired(fraction):
    # analytic: DampingRestitution gives the sphere-plane restitution e exactly in the continuum limit;
    # at 0.2 T_R (about 15 steps per contact at 1 m/s) the time discretisation costs well under 5 %
    # a dt the default settings accept (no dt refusal at build, no running guard) gives e within 5 %
    r = stress.dt_restitution(fraction)
    if r["guard"] is None and not r["dt_refused"]:
        assert r["rel_error"] <= stress.E_BOUND, r
    if fraction == 0.2:
        assert r["guard"] is None and not r["dt_refused"] and r["rel_error"] <= stress.E_BOUND, r
    else:
        # 3 T_R is 8.3 x the critical step: refused at build, and run anyway the energy guard fires
        assert r["dt_refused"] and r["dt_over_critical"] > 1 and r["guard"] == "energy", r


def test_a_wide_psd_and_a_very_soft_bed_run_without_a_guard():
    r = stress.wide_psd(10.0, steps=1500)
    assert r["d90_d10"] > 5 and r["guard"] is None and r["removed"] == 0, r


def test_strong_cohesion_bond_number_1e3_runs_without_a_guard():
    r = stress.cohesion(1e3, steps=1500)
    assert r["guard"] is None and r["removed"] == 0, r


def test_insertion_growing_tenfold():
    r = stress.insertion(growth=10, steps_between=200)
    assert r["final"] == r["target"] and r["guard"] is None and r["removed"] == 0, r
