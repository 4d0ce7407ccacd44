"""Coordination, grain size by cell, force distributions, zones, agglomeration, components."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components as scipy_components

from taichidem.metrics import (
    Zone,
    agglomeration,
    classify_zones,
    connected_components,
    coordination_by_cell,
    coordination_numbers,
    find_rattlers,
    force_distribution,
    mean_coordination_number,
    mean_diameter_by_cell,
)

# hand-built contact graph (10 particles):
#   K4 on 0-1-2-3 (each 3 contacts), chain 4-5-6, star 7 - {8, 9, 3}, particle wall contact 6-wall
PAIRS = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3], [4, 5], [5, 6], [7, 8], [7, 9], [7, 3],
                  [6, -1]])


def test_coordination_numbers_exact():
    z = coordination_numbers(PAIRS, 10)
    np.testing.assert_array_equal(z, [3, 3, 3, 4, 1, 2, 1, 3, 1, 1])
    zw = coordination_numbers(PAIRS, 10, include_walls=True)
    np.testing.assert_array_equal(zw - z, [0, 0, 0, 0, 0, 0, 1, 0, 0, 0])
    assert mean_coordination_number(PAIRS, 10) == pytest.approx(22 / 10)
    # excluding particles 8, 9 (e.g. fixed): they leave the average, 7 keeps its contacts with them
    ex = np.zeros(10, dtype=bool)
    ex[[8, 9]] = True
    assert mean_coordination_number(PAIRS, 10, exclude=ex) == pytest.approx(20 / 8)


def test_rattlers_are_removed_iteratively():
    pp = PAIRS[PAIRS[:, 1] >= 0]
    # min 2 contacts: 4 and 6 go first, then 5 (left with none), 8 and 9; 7 keeps only 3 -> goes too;
    # the K4 survives with 3 each
    rat = find_rattlers(pp, 10, min_contacts=2)
    np.testing.assert_array_equal(np.nonzero(rat)[0], [4, 5, 6, 7, 8, 9])
    assert mean_coordination_number(PAIRS, 10, rattler_min_contacts=2) == pytest.approx(3.0)
    # min 4 contacts: everything cascades away
    assert find_rattlers(pp, 10, min_contacts=4).all()
    # fixed particles are never rattlers and hold their neighbours
    fixed = np.zeros(10, dtype=bool)
    fixed[[8, 9]] = True
    rat = find_rattlers(pp, 10, min_contacts=2, fixed=fixed)
    np.testing.assert_array_equal(np.nonzero(rat)[0], [4, 5, 6])


def test_coordination_and_grain_size_by_cell():
    x = np.array([0.5, 0.6, 1.5, 1.6, 2.5, 2.6, 2.7, 3.5, 3.6, 3.7]) * 1e-3
    p = np.column_stack([x, np.zeros(10), np.zeros(10)])
    edges = np.arange(5) * 1e-3
    np.testing.assert_allclose(coordination_by_cell(p, PAIRS, edges=edges), [3, 3.5, 4 / 3, 5 / 3])
    r = np.array([10, 20, 10, 10, 30, 30, 30, 10, 20, 30]) * 1e-6
    np.testing.assert_allclose(mean_diameter_by_cell(p, r, edges=edges), np.array([30, 20, 60, 40]) * 1e-6)
    d = 2 * r[:2]
    np.testing.assert_allclose(mean_diameter_by_cell(p, r, edges=edges, weighting="volume")[0],
                               np.sum(d ** 4) / np.sum(d ** 3))
    # an empty cell is NaN, particles outside the edges are ignored
    out = coordination_by_cell(p, PAIRS, edges=np.array([-2e-3, -1e-3, 1e-3]))
    assert np.isnan(out[0]) and out[1] == pytest.approx(3.0)


def test_force_distribution_normalised_by_mean():
    f = np.array([1.0, 1.0, 2.0, 4.0]) * 1e-7  # mean 2e-7 -> ratios 0.5, 0.5, 1, 2
    d = force_distribution(f, bins=4)
    assert d.mean_force == pytest.approx(2e-7)
    np.testing.assert_allclose(d.edges, [0, 0.5, 1.0, 1.5, 2.0])
    # bins [0,.5) [.5,1) [1,1.5) [1.5,2]: counts 0, 2, 1, 1 over 4 samples and width 0.5
    np.testing.assert_allclose(d.density, np.array([0, 2, 1, 1]) / 4 / 0.5)
    assert np.sum(d.density * np.diff(d.edges)) == pytest.approx(1.0)
    # vectors with normals: only the normal part counts
    vec = np.array([[0, 0, 3.0], [4.0, 0, 3.0]]) * 1e-7
    nrm = np.array([[0, 0, 2.0], [0, 0, -1.0]])
    assert force_distribution(vec, normals=nrm).mean_force == pytest.approx(3e-7)
    assert force_distribution(vec).mean_force == pytest.approx(4e-7)


def test_zone_classification():
    v = np.array([[0.2, 0, 0], [0.001, 0, 0], [0.2, 0, 0], [0.0, 0, 0.001], [0.0, 0, 0]])
    pairs = np.array([[0, 1], [1, 2], [3, 4], [4, -1]])
    fn = np.array([1e-9, 5e-7, 1e-9, 2e-6])
    zone = classify_zones(v, pairs, fn, speed_threshold=0.05, force_threshold=1e-7)
    np.testing.assert_array_equal(zone, [Zone.FREE_FLOW, Zone.COMPRESSION, Zone.COMPRESSION, Zone.LAYER,
                                         Zone.COMPRESSION])
    # in the frame of a roller moving at 0.2 m/s the fast particles are at rest
    zone = classify_zones(v, pairs, fn, speed_threshold=0.05, force_threshold=1e-7, reference_velocity=[0.2, 0, 0])
    assert zone[0] == Zone.LAYER and zone[3] == Zone.FREE_FLOW
    with pytest.raises(ValueError, match="force_threshold"):
        classify_zones(v, pairs, fn, speed_threshold=0.05, force_threshold=0.0)


def test_agglomeration_on_a_hand_built_graph():
    enduring = np.array([True] * 6 + [True, True] + [True, True, True] + [True])
    a = agglomeration(PAIRS, 10, enduring=enduring)
    # > 2 enduring contacts: 0, 1, 2 (3 each), 3 (4), 7 (3) -> 5 of 10
    assert a.percent_agglomerated == pytest.approx(50.0)
    np.testing.assert_array_equal(a.enduring_contacts, [3, 3, 3, 4, 1, 2, 1, 3, 1, 1])
    # clusters: {0,1,2,3,7,8,9} (7 via 3) and {4,5,6}; everybody is in a cluster of >= 2
    np.testing.assert_array_equal(a.cluster_sizes, [7, 3])
    assert a.percent_in_clusters == pytest.approx(100.0)
    assert agglomeration(PAIRS, 10, enduring=enduring, min_cluster_size=4).percent_in_clusters == pytest.approx(70.0)
    # break the 3-7 link and the chain: 7 drops to 2 contacts, the K4 stays
    e2 = enduring.copy()
    e2[[6, 10]] = False
    b = agglomeration(PAIRS, 10, enduring=e2)
    assert b.percent_agglomerated == pytest.approx(40.0)
    np.testing.assert_array_equal(b.cluster_sizes, [4, 3, 2])
    np.testing.assert_array_equal(b.size_values, [1, 2, 3, 4])
    np.testing.assert_array_equal(b.size_counts, [1, 1, 1, 1])
    assert b.percent_in_clusters == pytest.approx(90.0)
    # the same from contact ages (threshold 1 ms)
    age = np.where(e2, 2e-3, 1e-4)
    c = agglomeration(PAIRS, 10, contact_age=age, age_threshold=1e-3)
    assert c.percent_agglomerated == b.percent_agglomerated
    # only particles in the bin are counted (their contacts with outsiders still count)
    mask = np.zeros(10, dtype=bool)
    mask[[3, 4, 5, 6]] = True
    assert agglomeration(PAIRS, 10, enduring=enduring, mask=mask).percent_agglomerated == pytest.approx(25.0)
    # dry powder: no enduring contacts, no agglomeration (seed 004 at 0 % RH)
    d = agglomeration(PAIRS, 10, enduring=np.zeros(len(PAIRS), dtype=bool))
    assert d.percent_agglomerated == 0.0 and d.percent_in_clusters == 0.0 and d.cluster_sizes.size == 0
    with pytest.raises(ValueError, match="exactly one"):
        agglomeration(PAIRS, 10)


def test_connected_components_match_scipy():
    rng = np.random.default_rng(4)
    for n, m in ((50, 30), (2000, 1500), (20000, 30000)):
        e = rng.integers(0, n, (m, 2))
        ours = connected_components(n, e)
        k, ref = scipy_components(coo_matrix((np.ones(m), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
        assert ours.max() + 1 == k
        # same partition: the pair (ours, ref) takes exactly k distinct values
        assert np.unique(ours * k + ref).size == k
    # a long path in reverse order collapses to one component
    n = 5000
    path = np.column_stack([np.arange(n - 1, 0, -1), np.arange(n - 2, -1, -1)])
    assert np.all(connected_components(n, path) == 0)
