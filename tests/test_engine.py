"""Engine mechanics: neighbour search, pour and settle, compile-time exclusion, precision."""
import math
import os

import numpy as np
import pytest
from scipy.spatial import cKDTree

import taichidem as td
from taichidem.engine import Engine
from taichidem.insertion import fill_box
from helpers import multi_impact


def _candidate_pairs(sim):
    e = sim.engine
    n = sim.n_particles
    start = e.nb_start.to_numpy()[: n + 1]
    j = sim._store.j.to_numpy()[: start[n]]
    pid = e.pid.to_numpy()[:n]
    rows = np.repeat(np.arange(n), np.diff(start))
    a, b = pid[rows], pid[j]
    return {(min(p, q), max(p, q)) for p, q in zip(a, b)}, len(a)


@pytest.mark.parametrize("half", [True, False])
@pytest.mark.parametrize("periodic", [(True, True, True), (True, False, True), (False, False, False)])
def test_neighbour_candidates_equal_brute_force(periodic, half):
    rng = np.random.default_rng(7)
    L = np.array([1.0e-3, 0.8e-3, 0.9e-3])
    d = rng.uniform(20e-6, 60e-6, 1500)          # D90/D10 ≈ 2.5
    x, r = fill_box([0, 0, 0], L, d, rng=2, periodic=periodic)
    mat = td.Material("m", density=2500, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    sc = td.Scene(bounds=([0, 0, 0], L), periodic=periodic, gravity=(0, 0, 0))
    sc.add_particles(positions=x, radii=r, material=mat,
                     velocities=rng.normal(0, 0.3, (len(r), 3)))
    sim = td.Simulation(sc, td.models.hertz_mindlin(), skin=8e-6, half_list=half)
    assert sim.engine.half == half
    sim.run(steps=400)          # particles moved and the list was rebuilt with re-sorting
    assert sim.n_rebuilds > 1
    got, n_entries = _candidate_pairs(sim)
    s = sim.snapshot()
    pos, rad = s["position"], s["radius"]
    lo = np.zeros(3)
    box = np.where(periodic, L, 0.0)
    if any(periodic):
        pos_t = np.where(periodic, np.mod(pos - lo, L), pos - lo + 1.0)   # shift walled axes inside
        tree = cKDTree(pos_t, boxsize=np.where(periodic, L, 10.0))
    else:
        pos_t = pos
        tree = cKDTree(pos_t)
    cut_extra = sim.skin + sim.reach
    cand = tree.query_pairs(2 * rad.max() + cut_extra, output_type="ndarray")
    dv = pos_t[cand[:, 0]] - pos_t[cand[:, 1]]
    dv -= np.where(periodic, L * np.round(dv / np.where(periodic, L, 1.0)), 0.0)
    dist = np.linalg.norm(dv, axis=1)
    cut = rad[cand[:, 0]] + rad[cand[:, 1]] + cut_extra
    # the list was built at the last rebuild, not now: compare against the positions at that build
    ref_x = sim.engine.x_ref.to_numpy()[: sim.n_particles]
    pid = sim.engine.pid.to_numpy()[: sim.n_particles]
    xb = np.empty_like(ref_x); xb[pid] = ref_x
    dvb = xb[cand[:, 0]] - xb[cand[:, 1]]
    dvb -= np.where(periodic, L * np.round(dvb / np.where(periodic, L, 1.0)), 0.0)
    distb = np.linalg.norm(dvb, axis=1)
    ids = s["id"]
    expected = {(int(ids[p]), int(ids[q])) for p, q, dd in zip(cand[:, 0], cand[:, 1], distb - cut) if dd < -1e-12}
    borderline = {(int(ids[p]), int(ids[q])) for p, q, dd in zip(cand[:, 0], cand[:, 1], distb - cut) if abs(dd) <= 1e-12}
    assert expected - got == set()
    assert got - expected - borderline == set()
    # full list: every pair from both sides; half list: once
    assert n_entries == (1 if half else 2) * len(got)
    # and every pair in actual contact now is in the list (the skin criterion holds)
    touching = {(int(ids[p]), int(ids[q])) for p, q, dd in zip(cand[:, 0], cand[:, 1], dist - rad[cand[:, 0]] - rad[cand[:, 1]]) if dd < 0}
    assert touching <= got


def test_pour_and_settle():
    L = 10e-3
    rng = np.random.default_rng(0)
    x, r = fill_box([0, 0, 0], [L, L, 40e-3], rng.uniform(0.8e-3, 1.2e-3, 2000), rng=1, periodic=(True, True, False))
    assert len(r) == 2000
    # reduced modulus (as the seed studies do) but stiff enough that the settled overlaps stay < 1 % R
    mat = td.Material("glass", density=2500, youngs_modulus=3e7, poisson_ratio=0.25, restitution=0.5, friction=0.5)
    rigid = td.Material("steel", density=7800, youngs_modulus=math.inf, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    sc = td.Scene(bounds=([0, 0, 0], [L, L, 45e-3]), periodic=(True, True, False))
    sc.add_particles(positions=x, radii=r, material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=rigid, name="floor")
    sim = td.Simulation(sc, td.models.hertz_mindlin())
    zmin = []
    sim.add_operation(lambda s: zmin.append(float((s.snapshot()["position"][:, 2] - s.snapshot()["radius"]).min())),
                      td.Every(steps=500))
    m_tot = 0.0
    for _ in range(40):
        sim.run(steps=1000)
        s = sim.snapshot(contacts=True)
        m_tot = s["mass"].sum()
        v_rms = math.sqrt(2 * sim.kinetic_energy() / m_tot)
        if sim.time > 0.1 and v_rms < 2e-3:
            break
    # at rest: rms speed below 2 mm/s, i.e. the kinetic energy is below 1e-4 of N m g d/2
    assert v_rms < 2e-3, v_rms
    assert sim.n_particles == 2000 and sim.n_removed == 0
    # none crossed the floor: during the pour the deepest impact overlap (~2 % of R at ~1 m/s, the
    # elastic Hertz estimate for these constants is 2-6 %) stays far from a crossing
    assert min(zmin) > -0.1 * 0.4e-3
    assert (s["position"][:, 2] - s["radius"]).min() > -0.01 * s["radius"].min()
    rel = s["contact_overlap"] / np.minimum(s["radius"][s["contact_pairs"][:, 0]], s["radius"][s["contact_pairs"][:, 1]])
    assert rel.max() < 0.01
    # bulk packing fraction in a slab away from floor and free surface (exact sphere–box volumes)
    from taichidem.metrics import packing_fraction_box
    top = np.percentile(s["position"][:, 2], 95)
    phi = packing_fraction_box(s["position"], s["radius"], lo=[0, 0, 3e-3], hi=[L, L, top - 3e-3], periodic_y=None)
    # periodic in x and y: the box spans the full width, wrapped parts matter only at the box sides
    assert 0.55 < phi < 0.64, phi


def _n_compiled():
    return sum(len(getattr(Engine, k)._primal.compiled_kernels) for k in ("k_step", "k_kick_drift", "k_count", "k_fill"))


def test_coefficient_changes_do_not_recompile():
    sim, rec, ref = multi_impact([(0.5, 0.3, 0.5)], v0=0.5, wall=True, steps_per_contact=50)
    sim.run(steps=10)
    n0 = _n_compiled()
    sim.set_pair("m0", "wall", restitution=0.2, friction=0.1)
    sim.run(steps=100)
    assert _n_compiled() == n0


class _Spy:
    traced = []


def test_absent_terms_generate_no_code():
    import taichi as ti
    from taichidem.models import Term

    @ti.data_oriented
    class SpyRolling(Term):
        slot = "rolling"
        name = "SpyRolling"
        pair_properties = ()
        history_size = 0
        history_parity = ()
        pair_symmetric = True
        applies_torque = False
        needs_rotation = True
        cohesive = False

        @ti.func
        def apply(self, c, h):
            ti.static(_Spy.traced.append("rolling"))     # runs while Taichi traces (compiles) the term
            return c, h

    _Spy.traced.clear()
    multi_impact([(0.5, 0.3, 0.5)], v0=0.5, wall=True, steps_per_contact=20)
    assert _Spy.traced == []
    m = td.models.hertz_mindlin(rolling=SpyRolling())
    multi_impact([(0.5, 0.3, 0.5)], v0=0.5, wall=True, steps_per_contact=20, model=m)
    assert "rolling" in _Spy.traced
    # feature flags the stepper reads with ti.static
    plain = td.models.ContactModel(normal=td.models.NormalHertz(), damping=td.models.DampingRestitution())
    assert not plain.needs_rotation and not plain.has_history and not plain.cohesive


def test_float32_runs_and_reports_error():
    from taichidem import runtime
    try:
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f32")
        cases = [(e, 0.0, 0.0) for e in (0.3, 0.7)]
        sim, rec, ref = multi_impact(cases, v0=0.5, wall=False, steps_per_contact=100, extra=2.0)
        s = sim.snapshot()
        errs = [abs((s["velocity"][2 * k + 1, 0] - s["velocity"][2 * k, 0]) / 0.5 / e - 1) for k, (e, _, _) in enumerate(cases)]
        print("float32 restitution relative errors:", errs)
        # float32 carries ~7 digits; positions of 1e-3 m resolve ~1e-10 m against overlaps of ~1e-7 m,
        # so the measured e is expected within 2 %
        assert max(errs) < 2e-2
    finally:
        td.init(arch=os.environ.get("TAICHIDEM_ARCH", "cpu"), precision="f64")


def test_bad_input_errors():
    with pytest.raises(ValueError, match="density"):
        td.Material("x", density=-1, youngs_modulus=1e9, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    with pytest.raises(ValueError, match="poisson_ratio"):
        td.Material("x", density=1, youngs_modulus=1e9, poisson_ratio=0.7, restitution=0.5, friction=0.5)
    m = td.Material("x", density=1000, youngs_modulus=1e9, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]))
    with pytest.raises(ValueError, match="radii"):
        sc.add_particles(positions=[[5e-4, 5e-4, 5e-4]], radii=-1e-5, material=m)
    with pytest.raises(ValueError, match="outside the bounds"):
        sc.add_particles(positions=[[5e-3, 5e-4, 5e-4]], radii=1e-5, material=m)
    with pytest.raises(KeyError, match="frictoin"):
        sc.set_pair(m, m, frictoin=0.2)
    sc.add_particles(positions=[[5e-4, 5e-4, 5e-4]], radii=1e-5, material=m)
    hooke = td.models.ContactModel(normal=td.models.NormalHooke(), damping=td.models.DampingRestitution())
    with pytest.raises(ValueError, match="stiffness"):
        td.Simulation(sc, hooke)
    # an explicit dt above the critical step is an error by default; guards={"dt": "warn"} accepts it
    # with a warning, and strict=True refuses it even then
    with pytest.raises(ValueError, match=r"Simulation: dt=1\.000e-03 s exceeds the critical step .* s \(.* x\)"
                       r", which is .*guards=\{'dt': 'warn'\}"):
        td.Simulation(sc, td.models.hertz_mindlin(), dt=1e-3)
    with pytest.warns(UserWarning, match="critical"):
        td.Simulation(sc, td.models.hertz_mindlin(), dt=1e-3, guards={"dt": "warn"})
    with pytest.raises(ValueError, match="critical"):
        td.Simulation(sc, td.models.hertz_mindlin(), dt=1e-3, strict=True, guards={"dt": "warn"})


def test_auto_dt_rules():
    sim, rec, ref = multi_impact([(0.5, 0.3, 0.0)], v0=0.5, wall=True, steps_per_contact=50)
    s2 = td.Simulation(sim.scene, td.models.hertz_mindlin(), impact_velocity=0.5)
    info = s2.dt_info
    assert s2.dt == pytest.approx(min(0.2 * info["rayleigh_time"], info["contact_time"] / 10))
    assert s2.dt <= info["contact_time"] / 10 * (1 + 1e-12)


def test_auto_dt_follows_the_normal_terms_contact_time_law():
    """``dt="auto"`` takes the contact duration from the law the normal term declares: a linear spring
    (``NormalHooke``, law "linear") lasts t_c = pi sqrt(m*/k) with m* = m/2 for two equal spheres, and
    dt = t_c / 10 (the linear law sets no Rayleigh-time limit); Hertz (law "hertz") uses the
    impact-speed formula instead, a different number for the same spheres."""
    assert td.models.NormalHooke.contact_time_law == "linear"
    assert td.models.NormalHertz.contact_time_law == "hertz"
    R, rho, k = 1e-5, 2500.0, 50.0
    m = td.Material("m", density=rho, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5, friction=0.3,
                    stiffness=k)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_particles(positions=[[5e-4, 5e-4, 5e-4]], radii=R, material=m)
    hooke = td.Simulation(sc, td.models.ContactModel(normal=td.models.NormalHooke()))
    mass = 4.0 / 3.0 * math.pi * R ** 3 * rho
    t_c = math.pi * math.sqrt(0.5 * mass / k)
    assert hooke.dt_info["contact_time"] == pytest.approx(t_c, rel=1e-12)     # round-off only
    assert hooke.dt == pytest.approx(t_c / 10, rel=1e-12)
    hertz = td.Simulation(sc, td.models.ContactModel(normal=td.models.NormalHertz()))
    assert hertz.dt_info["contact_time"] != pytest.approx(t_c, rel=1e-3)


def test_engine_options_are_checked_before_any_kernel():
    """EngineOptions validates every field on construction (the message names the field, the value and
    the unit), and Simulation refuses anything else as engine_options before it compiles a kernel."""
    from taichidem.engine import EngineOptions
    assert EngineOptions().threaded_blocks is True
    for kw, msg in (({"scan_block": 0}, r"scan_block=0 \[entries\] must be an integer >= 1"),
                    ({"candidate_cache": 2.5}, r"candidate_cache=2.5 \[partners per particle\]"),
                    ({"serial_light_below": -1}, r"serial_light_below=-1 \[particles\]"),
                    ({"parallel_rebuild": 1}, r"parallel_rebuild=1 must be True, False or None"),
                    ({"threaded_blocks": None}, r"threaded_blocks=None must be True or False")):
        with pytest.raises(ValueError, match=msg):
            EngineOptions(**kw)
    m = td.Material("m", density=2500.0, youngs_modulus=1e8, poisson_ratio=0.3, restitution=0.5, friction=0.3)
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]))
    sc.add_particles(positions=[[5e-4, 5e-4, 5e-4]], radii=1e-5, material=m)
    with pytest.raises(TypeError, match="engine_options"):
        td.Simulation(sc, td.models.hertz_mindlin(), engine_options={"threaded_blocks": False})
