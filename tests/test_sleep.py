"""Sleeping particles (taichidem.Sleep): a settled bed falls asleep, a disturbance wakes what it hits,
a moving blade's window wakes powder before contact, snapshots/metrics see sleepers as powder, and
checkpoints restart bit-for-bit with sleepers present.

The bed is a simple-cubic lattice of equal spheres in contact (8 x 8 columns of 3, periodic in x and y
unless a blade needs an open end), which settles under gravity to a kinetic energy of ~1e-33 J in
8000 steps: a state at rest whose timing of sleep is predictable. SI units throughout."""
import math

import numpy as np
import pytest

import taichidem as td
from taichidem import spreading

R = 50e-6                 # [m]
NX, NZ = 8, 3
L = NX * 2 * R
DT_CHECK = 100            # [steps] between Sleep checks


def _mat():
    return td.Material("steel", density=7800.0, youngs_modulus=2.1e8, poisson_ratio=0.3, restitution=0.3,
                       friction=0.5)


def _lattice(pitch=2 * R):
    g = (np.arange(NX) + 0.5) * pitch
    X, Y, Z = np.meshgrid(g, g, R + 2 * R * np.arange(NZ), indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)


def _bed(*, blade=None, reserve=4, settle=8000, pitch=2 * R):
    """The settled lattice (horizontal ``pitch`` [m]; optionally a blade wall). Returns the Simulation."""
    mat = _mat()
    periodic_x = blade is None
    Ly = NX * pitch
    lo = [0.0 if periodic_x else -1e-3, 0.0, -2 * R]
    hi = [Ly if periodic_x else Ly + 1e-3, Ly, 30 * R]
    sc = td.Scene(bounds=(lo, hi), periodic=(periodic_x, True, False), gravity=(0, 0, -9.81))
    sc.add_particles(positions=_lattice(pitch), radii=np.full(NX * NX * NZ, R), material=mat)
    sc.add_wall(td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=mat, name="floor")
    if blade is not None:
        sc.add_wall(blade["wall"], material=mat, motion=blade["motion"], name="blade")
    sim = td.Simulation(sc, td.models.hertz_mindlin(), reserve=reserve)
    sim.run(steps=settle)
    return sim


def _drop(sim, *, column=(3, 4), speed=0.05):
    """Insert one sphere 1.6 R above the top of lattice column ``column`` moving down at ``speed``."""
    s = sim.snapshot()
    x = s["position"]
    cx, cy = (np.asarray(column) + 0.5) * 2 * R
    top = float(x[:, 2].max())
    pid = sim.insert_particles(positions=[[cx, cy, top + 3.6 * R]], radii=[R], material=sim.scene.materials[0],
                               velocities=[[0.0, 0.0, -speed]])
    return int(pid[0]), np.array([cx, cy])


class _Watch:
    """Per firing: ids of awake particles, lowest sphere bottom (z - r), particle count."""

    def __init__(self, track=None):
        self.awake, self.zmin, self.count, self.steps, self.vz = [], [], [], [], []
        self.track = track

    def __call__(self, sim):
        s = sim.snapshot()
        if self.track is not None:
            self.vz.append(float(s["velocity"][s["id"] == self.track][0, 2]))
        self.awake.append(set(s["id"][~s["sleeping"] & ~s["fixed"]].tolist()))
        self.zmin.append(float((s["position"][:, 2] - s["radius"]).min()))
        self.count.append(len(s["id"]))
        self.steps.append(sim.step)


def test_settled_bed_falls_asleep_after_checks(f64):
    sim = _bed()
    n = sim.n_particles
    assert sim.kinetic_energy() < 1e-30          # the lattice is at rest (|v| ~ 1e-13 m/s)
    op = sim.add_operation(td.Sleep(speed=1e-4, checks=3), td.Every(steps=DT_CHECK))
    assert sim.engine.total[None] > 0
    sim.run(steps=3 * DT_CHECK)
    # at rest at every check: nothing sleeps after 1 or 2 checks, everything at the 3rd
    assert [h[3] for h in op.history] == [0, 0, n]
    snap = sim.snapshot()
    assert snap["sleeping"].all() and not snap["fixed"].any()
    assert sim.kinetic_energy() == 0.0
    assert sim.engine.total[None] == 0             # no neighbour entries left: a step does no pair work
    x0 = snap["position"].copy()
    sim.run(steps=1000)
    s1 = sim.snapshot()
    assert np.array_equal(s1["position"], x0)      # positions stop changing exactly
    assert not s1["velocity"].any() and not s1["angular_velocity"].any()
    assert op.n_sleeping() == n


def test_drop_wakes_the_particles_it_hits_only(f64):
    sim = _bed()
    op = sim.add_operation(td.Sleep(speed=1e-4, checks=3, wake_speed=2e-4), td.Every(steps=DT_CHECK))
    sim.run(steps=3 * DT_CHECK)
    assert op.n_sleeping() == sim.n_particles
    n0 = sim.n_particles
    pid, c = _drop(sim)
    watch = sim.add_operation(_Watch(track=pid), td.Every(steps=20))
    sim.run(steps=15000)                          # 4.5 ms: the drop lands and bounces
    s = sim.snapshot()
    ever = set().union(*watch.awake)
    x = _lattice()
    d = x[:, :2] - c
    d -= L * np.round(d / L)                      # periodic in x and y
    rho = np.linalg.norm(d, axis=1)
    column = np.flatnonzero(rho < 0.1 * R)        # lattice ids under the drop (ids = lattice order)
    far = np.flatnonzero(rho > 4.5 * R)           # more than two columns away
    assert len(column) == NZ and len(far) > 100
    # the sphere the drop hits (top of the column) and the one it presses on woke ...; the bottom sphere
    # wakes only if the middle one moves faster than wake_speed (it need not: the impact is absorbed above)
    top2 = column[np.argsort(x[column, 2])][1:]
    assert set(top2.tolist()) <= ever
    assert not (set(far.tolist()) & ever)         # ... and the far bed never did
    # the drop hit the column (it bounced: its vertical velocity turned positive) and the count is conserved
    assert min(watch.vz) < -0.05 and max(watch.vz) > 0.01
    assert all(cnt == n0 + 1 for cnt in watch.count) and sim.n_removed == 0
    # nothing crosses the floor: the deepest overlap with the plane stays below 1 % of R (Hertz overlap of
    # a 0.05 m/s impact under a 3-sphere column is ~0.1 % R here)
    assert min(watch.zmin) > -0.01 * R


def _blade(speed):
    # a solid blade moving along +x, its edge at z = 2 R: it plows the two top layers
    return {"motion": td.geometry.MotionLinear([speed, 0.0, 0.0], start_time=0.0)}


def test_window_wakes_powder_before_the_blade_arrives(f64):
    # free-standing columns 0.2 R apart (pitch 2.2 R): pushed spheres fly across the gap into the next
    # column, so the disturbance rule has time to wake it (a touching pack pushed as a block needs
    # `lookahead`, see taichidem.sleep)
    speed = 0.05                                  # [m/s]: 1.5 um = 0.03 R per check
    face0, edge = -3 * R, 2 * R                   # blade face and lower edge at t = 0 [m]; it plows 2 layers
    blade = {"wall": td.geometry.WallBox(lo=[-0.6e-3, -math.inf, edge], hi=[face0, math.inf, 40 * R], inside=False),
             "motion": td.geometry.MotionLinear([speed, 0.0, 0.0], start_time=0.0)}
    sim = _bed(blade=blade, settle=1, pitch=2.2 * R)
    with pytest.raises(ValueError, match="not a wall"):
        sim.add_operation(td.Sleep(speed=1e-4, recoater="nope", window=1e-4), td.Every(steps=10))
    window = R
    op = sim.add_operation(td.Sleep(speed=1e-4, checks=3, recoater="blade", window=window),
                           td.Every(steps=DT_CHECK))
    gaps, bad, asleep = [], [], []

    def watch(s_):
        s = s_.snapshot()
        x, r = s["position"], s["radius"]
        face = face0 + s_.wall_pose("blade")["t"][0]
        # signed distance to the blade's solid (negative inside): the blade is x <= face, z >= edge
        dx, dz = x[:, 0] - face, edge - x[:, 2]
        out = np.sqrt(np.maximum(dx, 0) ** 2 + np.maximum(dz, 0) ** 2)
        sd = np.where((dx < 0) & (dz < 0), np.maximum(dx, dz), out)
        gaps.append(float((sd - r).min()))
        asleep.append(int(s["sleeping"].sum()))
        if s_.step % DT_CHECK == 0:
            bad.append(int((s["sleeping"] & (sd - r < window)).sum()))

    sim.add_operation(watch, td.Every(steps=20))
    x_start = sim.snapshot()["position"]
    sim.run(steps=20000)                          # the blade travels 0.3 mm = 6 R: 3 R into the bed
    s = sim.snapshot()
    assert sum(h[3] for h in op.history) > 100    # the bed fell asleep ahead of the blade ...
    assert sum(h[4] for h in op.history) > 0      # ... and woke as it came
    assert max(bad) == 0                          # no sleeper was ever inside the window at a check
    # no particle inside the blade: the Hertz overlap of a 0.05 m/s impact is ~0.35 % R here; a sleeper
    # overrun by the blade would reach ~R
    assert min(gaps) > -0.01 * R
    assert (s["position"][:, 0] - x_start[:, 0]).max() > R    # the blade did push powder
    # when the blade first touched powder, the bed ahead of it (beyond the window) was asleep
    first = next(k for k, g in enumerate(gaps) if g < 0)
    assert asleep[first] > 100


def test_snapshot_and_bed_metrics_see_sleepers_as_powder(f64):
    sim = _bed()
    op = sim.add_operation(td.Sleep(speed=1e-4, checks=1), td.Every(steps=DT_CHECK))
    sim.run(steps=DT_CHECK)
    a = sim.snapshot(contacts=True)
    assert a["sleeping"].all() and not a["fixed"].any()
    assert sim.engine.total[None] == 0
    kw = dict(x_range=(0.0, L), width=L, layer_top=2 * NZ * R, periodic_y=L, cells_x=4)
    ma = spreading.bed_metrics(a, **kw)
    assert spreading._free_only(a)["position"].shape == a["position"].shape   # sleepers stay powder
    assert op.wake_all() == sim.n_particles
    b = sim.snapshot(contacts=True)
    assert not b["sleeping"].any() and sim.engine.total[None] > 0
    mb = spreading.bed_metrics(b, **kw)
    assert "coordination" in ma and ma["coordination"] > 1
    assert ma.keys() == mb.keys()
    np.testing.assert_equal(ma, mb)                # exact (NaN == NaN: R_ku of a flat lattice top)
    assert np.array_equal(a["position"], b["position"])
    ka = np.lexsort(a["contact_pairs"].T[::-1]); kb = np.lexsort(b["contact_pairs"].T[::-1])
    assert np.array_equal(a["contact_pairs"][ka], b["contact_pairs"][kb])
    assert np.array_equal(a["contact_overlap"][ka], b["contact_overlap"][kb])
    # the frozen contacts carry the elastic force of the pair at rest (zero velocities in both cases)
    np.testing.assert_allclose(a["contact_normal_force"][ka], b["contact_normal_force"][kb], rtol=1e-12, atol=0)


def test_checkpoint_restarts_bit_for_bit_with_sleepers(f64):
    def build():
        sim = _bed(settle=0)
        op = sim.add_operation(td.Sleep(speed=1e-4, checks=3, wake_speed=2e-4), td.Every(steps=DT_CHECK))
        return sim, op

    a, op_a = build()
    a.run(steps=8000 + 3 * DT_CHECK)
    assert op_a.n_sleeping() == a.n_particles
    _drop(a)
    a.run(steps=1250)                             # the drop has woken its column: a mixed state
    st = a.state_dict()
    k0 = len(op_a.history)
    assert 0 < op_a.n_sleeping() < a.n_particles
    a.run(steps=3000)
    ref = a.snapshot(contacts=True)
    assert sum(h[3] + h[4] for h in op_a.history[k0:]) > 0     # transitions happen after the checkpoint
    b, op_b = build()
    b.load_state_dict(st)
    b.run(steps=3000)
    out = b.snapshot(contacts=True)
    for k in ("id", "position", "velocity", "angular_velocity", "force", "sleeping", "contact_pairs",
              "contact_overlap", "contact_normal_force", "contact_tangential_force"):
        assert np.array_equal(ref[k], out[k]), k
    assert np.array_equal(op_a.count, op_b.count) and op_a.history == op_b.history


@pytest.mark.parametrize("kw, msg", [
    (dict(speed=-1e-3), "speed=-0.001"),
    (dict(speed=0.0), "speed=0.0"),
    (dict(speed=float("nan")), "speed=nan"),
    (dict(speed=1e-3, checks=0), "checks=0"),
    (dict(speed=1e-3, checks=1.5), "checks=1.5"),
    (dict(speed=1e-3, wake_speed=-2.0), "wake_speed=-2.0"),
    (dict(speed=1e-3, wake_hops=0), "wake_hops=0"),
    (dict(speed=1e-3, window=1e-4), "needs recoater"),
    (dict(speed=1e-3, recoater="blade"), "needs window"),
    (dict(speed=1e-3, recoater="blade", window=-1e-4), "window=-0.0001"),
])
def test_bad_input(kw, msg):
    with pytest.raises(ValueError, match=msg) as ei:
        td.Sleep(**kw)
    assert "Sleep" in str(ei.value)


def test_batch_defers_small_sleep_transitions_but_never_wakes(f64):
    # the rule of Sleep(batch=...): ready particles sleep only when they are at least `batch` of the
    # awake ones, or when the same check wakes something. The classification is the real one; the bed
    # is at rest, so at the third check every sphere is ready, and the masks are then cut down to
    # choose how many are ready.
    sim = _bed()
    n = sim.n_particles
    op = sim.add_operation(td.Sleep(speed=1e-4, checks=3, batch=0.1), td.Every(steps=DT_CHECK))
    real = op._classify
    keep = {"go": 5}

    def classify(sim_, plan, reference=False):
        go, wake, counts, fixed, pid = real(sim_, plan, reference=reference)
        sel = np.nonzero(go)[0][keep["go"]:]
        go = go.copy()
        go[sel] = False
        return go, wake, (counts[0], counts[1], int(go.sum()), counts[3]), fixed, pid
    op._classify = classify
    r0 = sim.n_rebuilds
    sim.run(steps=3 * DT_CHECK)
    # third check: 5 of 192 awake ready, below 10 %: deferred, no rebuild for it, nobody asleep
    assert [h[3] for h in op.history] == [0, 0, 0] and op.n_deferred == 1
    assert not sim.snapshot()["sleeping"].any() and sim.n_rebuilds - r0 <= 1
    keep["go"] = 20                               # 20 of 192: above 10 %, they sleep at the next check
    sim.run(steps=DT_CHECK)
    assert op.history[-1][3] == 20 and int(sim.snapshot()["sleeping"].sum()) == 20
    # the deferred ones kept their counters (>= checks): they were ready again at once
    keep["go"] = 3                                # 3 ready of 172 awake: deferred again
    sim.run(steps=DT_CHECK)
    assert op.history[-1][3] == 0 and op.n_deferred == 2 and int(sim.snapshot()["sleeping"].sum()) == 20


def test_batch_share_is_checked():
    with pytest.raises(ValueError, match=r"Sleep: batch=1.0 \(share of the awake particles, -\) must be >= 0 and < 1"):
        td.Sleep(speed=1e-3, batch=1.0)


def test_wake_hops_follow_frozen_contacts():
    # a chain of sleeper contacts 0-1-2-3-4 and an isolated sleeper 9: from 0, two extra hops reach 1, 2
    op = td.Sleep(speed=1e-3, wake_hops=3)
    op._frozen["pi"] = np.array([0, 2, 2, 3], np.int64)
    op._frozen["pj"] = np.array([1, 1, 3, 4], np.int64)
    asleep = np.array([0, 1, 2, 3, 4, 9])
    assert op._graph_spread(np.array([0]), asleep, 2).tolist() == [1, 2]
    assert op._graph_spread(np.array([0]), asleep, 10).tolist() == [1, 2, 3, 4]
    assert op._graph_spread(np.array([9]), asleep, 10).tolist() == []


def test_wall_distance_shapes():
    from taichidem.sleep import wall_distance
    x = np.array([[0.0, 0.0, 2.0], [0.5, 0.0, 0.5], [3.0, 0.0, 0.0]])
    box = td.geometry.WallBox(lo=[0, -math.inf, 0], hi=[1, math.inf, 1], inside=False)
    np.testing.assert_allclose(wall_distance(box, np.eye(3), np.zeros(3), x), [1.0, 0.0, 2.0])
    # translated by (1, 0, 0): the first point is 1 above the top face and 1 to the left
    np.testing.assert_allclose(wall_distance(box, np.eye(3), np.array([1.0, 0, 0]), x)[0], math.sqrt(2))
    cyl = td.geometry.WallCylinder(center=[0, 0, 0], axis=[0, 1, 0], radius=0.5)
    np.testing.assert_allclose(wall_distance(cyl, np.eye(3), np.zeros(3), x), [1.5, 0.5 * math.sqrt(2) - 0.5, 2.5])
    pl = td.geometry.WallPlane(origin=[0, 0, 0], normal=[0, 0, 1])
    np.testing.assert_allclose(wall_distance(pl, np.eye(3), np.zeros(3), x), [2.0, 0.5, 0.0])


def _small_blade_study():
    from taichidem.psd import TruncatedNormal
    steel = td.Material("316L", density=7980.0, youngs_modulus=2.1e8, poisson_ratio=0.3, restitution=0.5,
                        friction=0.5)
    return spreading.blade_study(material=steel, psd=TruncatedNormal(60e-6, 8e-6, 45e-6, 80e-6), gap=150e-6,
                                 blade_speed=0.5, plate_length=0.6e-3, width=0.3e-3, heap_length=0.3e-3,
                                 heap_height=0.3e-3)


def test_pickled_study_state_keeps_the_live_gate_motion():
    # regression: a state that went through pickle put a copy of the gate's motion into the gate dict, so
    # open_gate() moved the copy and the real gate never opened
    import pickle
    a, b = _small_blade_study(), _small_blade_study()
    st = pickle.loads(pickle.dumps(a.state_dict()))
    b.load_state_dict(st)
    gate = next(w for w in b.scene.walls if w.name == "gate")
    assert b.gate["motion"] is gate.motion


def test_spreading_study_attaches_sleep_with_the_recoater_window(f64):
    st = _small_blade_study()
    sim = st.build(td.models.hertz_mindlin(), sleep={"every": 50})
    op = st.sleep
    assert any(o[0] is op for o in sim.operations)
    assert op.recoater == ("blade",) and op.window > 0 and op.lookahead > op.window
    assert op.speed == pytest.approx(0.01 * 0.5) and op.batch == 0.1
    n0 = sim.n_particles
    sim.run(steps=200)                           # the checks run with the blade, gate and platform walls
    assert op.n_checks == 4 and sim.n_particles == n0
    # while the blade is parked only the window applies (the lookahead needs a direction of motion); once
    # a stroke starts, the next check wakes the whole heap ahead of it (it lies inside the lookahead)
    st.open_gate()
    st.motion.add_stroke(start=sim.time, duration=1e-3, velocity=[0.5, 0.0, 0.0])
    sim.run(steps=50)
    assert not sim.snapshot()["sleeping"].any()
