"""The engine-state interface operations use (Simulation.engine_state, set_engine_state,
neighbour_entries, contact_report, contact_counts, rebuild_neighbours): what it reads, what it refuses."""
import numpy as np
import pytest

import taichidem as td

R = 1e-3
MAT = td.Material("m", density=2500.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5, friction=0.5)


@pytest.mark.parametrize("half_list", [True, False])
def test_chain_of_three_touching_spheres_reads_back_in_engine_order(half_list):
    # three spheres in a row along x 1.99 R apart (overlap 0.01 R), a fourth far away; no gravity
    x = np.array([[0.0, 0, 0], [1.99 * R, 0, 0], [3.98 * R, 0, 0], [0.0, 6 * R, 0]])
    sc = td.Scene(bounds=([-5 * R, -5 * R, -5 * R], [10 * R, 10 * R, 5 * R]), gravity=(0, 0, 0))
    sc.add_particles(positions=x, radii=[R] * 4, material=MAT)
    sim = td.Simulation(sc, td.models.hertz_mindlin(), dt=2e-5, half_list=half_list, guards="off")
    st = sim.engine_state("id", "position", "flag")
    order = np.argsort(st["id"])
    np.testing.assert_array_equal(st["position"][order], x)        # engine order, same values
    assert sim.half_list is half_list and sim.history_size == sim.model.history_size
    # touching contacts per particle: the chain's ends have one, its middle two, the loner none
    np.testing.assert_array_equal(sim.contact_counts()[order], [1, 2, 1, 0])
    nb = sim.neighbour_entries(history=True)
    rep = sim.contact_report()
    np.testing.assert_array_equal(nb["row"], rep["row"])
    assert nb["history"].shape == (len(nb["row"]), sim.history_size)
    touching = (rep["flag"] & 1) > 0
    assert touching.sum() == (2 if half_list else 4)                  # each pair once, or from both rows
    np.testing.assert_allclose(rep["overlap"][touching], 0.01 * R, rtol=1e-9)   # 2 R - 1.99 R, to round-off
    # a sleeper-style write: flag 1 (fixed) on the middle sphere, then a rebuild: it has no row
    mid = order[1]
    flag = st["flag"].copy()
    flag[mid] = 1
    sim.set_engine_state(flag=flag)
    sim.rebuild_neighbours()
    st2 = sim.engine_state("id", "flag")
    assert st2["flag"][st2["id"] == 1][0] == 1
    rows = sim.neighbour_entries()["row"]
    assert not np.any(st2["id"][rows] == 1)
    np.testing.assert_array_equal(sim.contact_counts()[np.argsort(st2["id"])], [1, 2, 1, 0])
    # refused before anything is written
    v = sim.engine_state("velocity")["velocity"]
    with pytest.raises(ValueError, match="name='speed'.*position"):
        sim.engine_state("speed")
    with pytest.raises(ValueError, match="'radius' is not writable"):
        sim.set_engine_state(radius=np.ones(4))
    with pytest.raises(ValueError, match=r"velocity has shape \(3, 3\), expected \(4, 3\)"):
        sim.set_engine_state(velocity=np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"flag=\[3\] must be 0"):
        sim.set_engine_state(velocity=np.ones((4, 3)), flag=np.array([0, 3, 0, 0]))
    np.testing.assert_array_equal(sim.engine_state("velocity")["velocity"], v)     # the valid one was not written
    with pytest.raises(ValueError, match="expected"):
        sim.set_neighbour_history(np.zeros((1, 1)))
    with pytest.raises(TypeError, match="frozen_contacts"):
        sim.add_contact_source(object())
