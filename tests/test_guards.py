"""Run guards and start-state checks (taichidem.guards): a run that goes wrong stops and says why.

Scenes of steel spheres (R = 50 um, E = 2.1 GPa, the helpers' steel) in a box open at the top. The
start-state cases build no kernel (the check runs on the scene's numpy arrays first)."""
import math
import warnings

import numpy as np
import pytest
from helpers import BOX_STUDY_HEAD, RADIUS as R, steel

import taichidem as td
from taichidem.geometry import WallBox, WallPlane
from taichidem.io import Checkpointer
from taichidem.guards import RunGuardError, RunGuardWarning, StartStateError, check_start, parse_guards
from taichidem.simulation import rayleigh_time

MAT = steel(0.5, 0.3)
T_R = rayleigh_time(R, MAT.density, MAT.shear_modulus, MAT.poisson_ratio)


def _column_bed(n=80, seed=0):
    """``n`` spheres on a 4 x 4 x 5 grid spaced 2.2 R in a 20 R x 20 R box open at the top."""
    L = 20 * R
    sc = td.Scene(bounds=([0, 0, 0], [L, L, 40 * R]))
    sc.add_wall(WallBox(lo=[0, 0, 0], hi=[L, L, math.inf]), material=MAT, name="box")
    g = np.stack(np.meshgrid(np.arange(4), np.arange(4), np.arange(5), indexing="ij"), -1).reshape(-1, 3)[:n]
    x = g * 2.2 * R + 1.5 * R
    x[:, :2] += np.random.default_rng(seed).uniform(0, 0.1 * R, (n, 2))
    sc.add_particles(positions=x, radii=R, material=MAT)
    return sc


def _sim(sc, dt="auto", **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # the dt warning of an explicit dt above the critical one
        return td.Simulation(sc, td.models.hertz_mindlin(), dt=dt, **kw)


#: the running guards at a dt above the critical step: the dt guard (an error at build by default) is set
#: to warn so that the run starts and what happens after it can be tested
PAST_DT = {"dt": "warn"}


def test_dt_three_rayleigh_times_stops_with_the_cause_and_a_good_checkpoint(tmp_path):
    # issue 28: dt = 3 T_R sent 74 of 80 spheres out of the box and the run ended normally
    sim = _sim(_column_bed(), dt=3 * T_R, guards=PAST_DT)
    ck = sim.add_operation(Checkpointer(tmp_path, every=128, keep=2))
    with pytest.raises(RunGuardError) as ei:
        sim.run(steps=4000)
    err = ei.value
    assert err.guard in ("speed", "lost", "overlap", "nonfinite")
    assert err.step < 4000 and err.step % 128 == 0         # checked at block boundaries
    assert "critical step" in err.cause and "3.00 x the critical" not in err.cause
    assert isinstance(err.particle_id, int) and 0 <= err.particle_id < 80
    assert err.value > err.limit
    # the newest checkpoint passed the guards when it was written, and the error names it
    assert err.checkpoint == ck.latest and err.checkpoint is not None
    assert str(err).startswith(f"run guard '{err.guard}' at step {err.step}")
    good = _sim(_column_bed(), dt=3 * T_R, guards=PAST_DT)
    good.restore(err.checkpoint)
    s = good.snapshot()
    assert len(s["id"]) >= 40 and np.abs(s["velocity"]).max() < sim.guard_report()["speed_limit"]


def test_the_same_bed_at_the_automatic_dt_runs_without_a_guard_firing():
    sim = _sim(_column_bed())
    with warnings.catch_warnings():
        warnings.simplefilter("error", RunGuardWarning)     # not even the energy guard may warn
        sim.run(steps=3000)
    rep = sim.guard_report()
    assert sim.n_particles == 80 and rep["checks"] >= 3000 // 128 and rep["closed"] and not rep["warned"]
    # speed scale: sqrt(2 g H) over the domain height H = 40 R (the largest of the scene's speeds)
    assert rep["speed_scale"] == pytest.approx(math.sqrt(2 * 9.81 * 40 * R), rel=1e-12)


def test_guards_off_reproduces_the_silent_explosion():
    # what the guards protect against: with them off the run ends normally with spheres deleted
    sim = _sim(_column_bed(), dt=3 * T_R, guards="off")
    sim.run(steps=3000)
    assert sim.n_removed > 20


def test_nan_velocity_stops_the_run_naming_the_particle():
    sim = _sim(_column_bed(n=16))
    v = sim.engine.v.to_numpy()
    k = int(np.nonzero(sim.engine.pid.to_numpy()[:16] == 7)[0][0])
    v[k, 2] = np.nan
    sim.engine.v.from_numpy(v)
    with pytest.raises(RunGuardError) as ei:
        sim.run(steps=200)
    assert ei.value.guard == "nonfinite" and ei.value.particle_id == 7 and ei.value.step == 128


def test_a_speed_above_the_bound_stops_the_run_naming_the_particle_and_the_bound():
    # the bound: speed_factor (10) x the speed scale, here sqrt(2 g H) over the box height H = 40 R
    sim = _sim(_column_bed(n=16))
    v = sim.engine.v.to_numpy()
    k = int(np.nonzero(sim.engine.pid.to_numpy()[:16] == 7)[0][0])
    v[k] = [0.0, 0.0, 5.0]                                # 25 x the scale; one step changes it by g dt
    sim.engine.v.from_numpy(v)
    with pytest.raises(RunGuardError) as ei:
        sim.run(steps=1)                                  # every run ends with a check
    e = ei.value
    lim = 10 * math.sqrt(2 * 9.81 * 40 * R)
    assert e.guard == "speed" and e.particle_id == 7 and e.step == 1 and e.unit == "m/s"
    assert e.value == pytest.approx(5.0, rel=1e-4) and e.limit == pytest.approx(lim, rel=1e-12)


def test_a_stroke_scheduled_during_the_run_raises_the_speed_scale():
    # seed 000's four passes stopped on the way back: the study's return stroke (10 x the spreading
    # speed, added to the motion after the guards were set up) threw a grain at 4.9 m/s against a bound
    # of 10 x 0.48 m/s taken from the motions at the start. Here a plate under a sphere at rest is
    # given a 3 m/s upward stroke mid-run and throws the sphere off at about 3 m/s or more.
    from taichidem.spreading import RecoaterMotion
    sc = td.Scene(bounds=([0, 0, 0], [20 * R, 20 * R, 40 * R]), gravity=(0, 0, 0))
    mo = RecoaterMotion()
    sc.add_wall(WallPlane(origin=[0, 0, 5 * R], normal=[0, 0, 1]), material=MAT, motion=mo, name="paddle")
    sc.add_particles(positions=[[10 * R, 10 * R, 6 * R]], radii=R, material=MAT)
    sim = _sim(sc)
    sim.run(steps=10)
    v_start = sim.guard_report()["speed_scale"]
    # at the start: sqrt(2 g H) with g = 0 is 0, so the floor of 0.1 m/s; the bound 1 m/s
    assert v_start == pytest.approx(0.1, rel=1e-12)
    mo.add_stroke(start=sim.time, duration=R / 3.0, velocity=[0, 0, 3.0])      # 3 m/s over R
    sim.run(until=sim.time + 4 * R / 3.0)                    # the sphere leaves the plate, which stops
    vz = float(sim.snapshot()["velocity"][0, 2])
    assert vz > 2.0                                          # above the start's bound of 10 x 0.1 m/s
    rep = sim.guard_report()
    # the scale is the plate's speed (a plane: no spin), and it stays there after the plate has stopped
    assert rep["speed_scale"] == pytest.approx(3.0, rel=1e-12)
    assert rep["speed_limit"] == pytest.approx(30.0, rel=1e-12)


def test_a_pair_overlap_guard_set_to_warn_names_both_particles_and_the_run_goes_on():
    # two spheres started 40 % of R into each other (start check off); the speed guard off, so that the
    # overlap guard (set to warn) is what reports the pair
    sc = td.Scene(bounds=([0, 0, 0], [20 * R, 20 * R, 20 * R]), gravity=(0, 0, 0))
    sc.add_particles(positions=[[5 * R, 5 * R, 5 * R], [6.6 * R, 5 * R, 5 * R], [15 * R, 15 * R, 15 * R]],
                     radii=R, material=MAT)
    sim = _sim(sc, guards={"start": "off", "speed": "off", "overlap": "warn"})
    with pytest.warns(RunGuardWarning, match=r"run guard 'overlap' at step 1 \(t = [^)]*\): particle [01]: overlap with "
                                             r"particle [01] / smaller radius = 0\.[34]\d* \(-\), limit 0\.25") as w:
        sim.run(steps=1)
    assert len(w) == 1
    sim.run(steps=5)                                      # warned once per guard; the run goes on
    assert sim.step == 6 and sim.guard_report()["warned"] == ["overlap"]


def test_a_particle_tunnelling_through_the_floor_is_a_lost_particle_not_an_open_boundary(caplog):
    # one sphere at 100 m/s onto a floor plane, one thrown up and out through the open top
    sc = td.Scene(bounds=([0, 0, -2e-3], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="floor")
    sc.add_particles(positions=[[3e-4, 5e-4, 2 * R], [7e-4, 5e-4, 5e-4]], radii=R, material=MAT,
                     velocities=[[0, 0, -100.0], [0, 0, 1.0]])
    # dt = 2e-6 s: the sphere moves 4 R a step and passes the plane (which acts within one radius)
    sim = _sim(sc, dt=2e-6, guards=PAST_DT)
    with pytest.raises(RunGuardError) as ei:
        sim.run(steps=1000)
    assert ei.value.guard == "lost" and ei.value.particle_id == 0 and "'floor'" in ei.value.quantity
    assert sim.guard_report()["removed_through_walls"] == 1
    # the same throw without the fast sphere: the one leaving through the open top is allowed and counted
    sc2 = td.Scene(bounds=([0, 0, -2e-3], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc2.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="floor")
    sc2.add_particles(positions=[[7e-4, 5e-4, 5e-4]], radii=R, material=MAT, velocities=[[0, 0, 1.0]])
    sim2 = _sim(sc2, dt=1e-7)
    with caplog.at_level("INFO", logger="taichidem"):
        sim2.run(steps=6000)                               # 0.6 mm at 1 m/s: out through z = 1 mm
    assert sim2.n_removed == 1 and sim2.guard_report()["removed_open"] == 1
    assert "taichidem: 1 particle(s) left through open faces of the domain (1 in all)" in caplog.text


def test_run_until_nan_is_a_clear_error():
    sim = _sim(_column_bed(n=4))
    for bad in (float("nan"), float("inf"), "soon"):
        with pytest.raises(ValueError, match=r"Simulation.run: until=.* \[s\] must be a finite time"):
            sim.run(until=bad)


# ------------------------------------------------------------------ start state (no kernel runs)
def _pair_scene(distance):
    sc = td.Scene(bounds=([0, 0, 0], [1e-3, 1e-3, 1e-3]), gravity=(0, 0, 0))
    sc.add_particles(positions=[[5e-4, 5e-4, 5e-4], [5e-4 + distance, 5e-4, 5e-4]], radii=R, material=MAT)
    return sc


def test_ninety_percent_overlap_is_refused_with_the_ids_and_the_worst_value():
    sc = _pair_scene(1.1 * R)                 # overlap 2R - 1.1R = 0.9 R
    with pytest.raises(StartStateError) as ei:
        td.Simulation(sc, td.models.hertz_mindlin())
    e = ei.value
    assert e.check == "overlap" and e.ids == [0, 1] and e.count == 2
    assert e.worst == pytest.approx(0.9, rel=1e-9) and e.unit == "of the smaller radius"
    assert "between particles 0 and 1" in str(e) and "guards={'start': 'relax'}" in str(e)


def test_coincident_centres_and_a_sphere_below_the_floor_are_refused():
    with pytest.raises(StartStateError) as ei:
        td.Simulation(_pair_scene(0.0), td.models.hertz_mindlin())
    assert ei.value.check == "coincident" and ei.value.ids == [0, 1]
    sc = td.Scene(bounds=([0, 0, -1e-3], [1e-3, 1e-3, 1e-3]))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=MAT, name="floor")
    sc.add_particles(positions=[[5e-4, 5e-4, 3 * R], [5e-4, 5e-4, -2.5 * R]], radii=R, material=MAT)
    with pytest.raises(StartStateError) as ei:
        td.Simulation(sc, td.models.hertz_mindlin())
    # the centre 2.5 R below the surface: an overlap of 3.5 radii with the floor
    assert ei.value.check == "wall" and ei.value.ids == [1] and ei.value.worst == pytest.approx(3.5, rel=1e-9)
    assert "behind or inside wall 'floor'" in str(ei.value)


def test_touching_and_slightly_overlapping_spheres_pass():
    # 4.9 % of the radius is below the 5 % default; exactly touching is no overlap
    for d in (2 * R, 2 * R - 0.049 * R):
        assert check_start(_pair_scene(d).particle_arrays(), _pair_scene(d), parse_guards(None)) == []
    assert check_start(_pair_scene(1.8 * R).particle_arrays(), _pair_scene(1.8 * R),
                       parse_guards({"start_overlap": 0.25}))  == []


def test_start_warn_and_off_modes():
    sc = _pair_scene(1.5 * R)
    with pytest.warns(RunGuardWarning, match="overlapping pair"):
        td.guards.start_state(sc.particle_arrays(), sc, parse_guards({"start": "warn"}))
    assert td.guards.start_state(sc.particle_arrays(), sc, parse_guards({"start": "off"})) == []


def test_relaxation_pushes_sixty_overlapping_spheres_apart_and_the_run_stays_in_the_box():
    # issue 28: 49 of 60 overlapping spheres were ejected and deleted
    rng = np.random.default_rng(3)
    L = 16 * R
    sc = td.Scene(bounds=([0, 0, 0], [L, L, 30 * R]))
    sc.add_wall(WallBox(lo=[0, 0, 0], hi=[L, L, math.inf]), material=MAT, name="box")
    x = rng.uniform([R, R, R], [L - R, L - R, 8 * R], (60, 3))
    sc.add_particles(positions=x, radii=R, material=MAT)
    P = sc.particle_arrays()
    assert check_start(P, sc, parse_guards(None))[0][3] > 30          # most of them overlap
    sim = _sim(sc, guards={"start": "relax"})
    s = sim.snapshot()
    assert not check_start({"position": s["position"], "radius": s["radius"], "fixed": s["fixed"]}, sc,
                           parse_guards(None))
    assert np.all(s["velocity"] == 0)
    sim.run(steps=2000)
    assert sim.n_removed == 0


def test_bad_guard_settings_name_the_key_and_the_value():
    for arg, msg in (("stop", r"guards='stop' must be one of"), ({"sped": "off"}, r"guards\['sped'\]: unknown guard"),
                     ({"speed": "halt"}, r"guards\['speed'\]='halt' must be one of"),
                     ({"speed_factor": -1}, r"guards\['speed_factor'\]=-1 \[-\] must be a finite number >= 1"),
                     ({"start_overlap": float("nan")}, r"guards\['start_overlap'\]=nan \[of the smaller radius\]")):
        with pytest.raises(ValueError, match=msg):
            td.Simulation(_pair_scene(3 * R), td.models.hertz_mindlin(), guards=arg)


# ------------------------------------------------------------------ the command line
STUDY = BOX_STUDY_HEAD + """[simulation]
dt = "DT"
[run]
steps = 3000
[output.checkpoint]
directory = "out/ckpt"
every_steps = 256
"""


def _study(tmp_path, dt="auto", extra="", guards=None):
    p = tmp_path / "study.toml"
    text = STUDY.replace("DT", dt)
    if guards:
        text = text.replace(f'dt = "{dt}"\n', f'dt = "{dt}"\nguards = {guards}\n')
    p.write_text(text + extra)
    return str(p)


def _one_line_exit_2(capsys, argv):
    from taichidem.app import cli
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(argv)
    text = capsys.readouterr().err
    # stderr also carries the progress lines; the error is one line and there is no traceback
    err = [e for e in text.splitlines() if e.startswith("taichidem run: error: ")]
    assert code == 2 and len(err) == 1 and "Traceback" not in text, (code, text)
    return err[0]


def test_cli_dt_twenty_microseconds_stops_with_one_line_and_the_last_good_checkpoint(tmp_path, capsys):
    # issue 28: dt = "20 us" (16 Rayleigh times here) printed one warning and exited 0 with the bed gone;
    # now the dt guard refuses it before the run, naming the override
    line = _one_line_exit_2(capsys, ["run", _study(tmp_path, "20 us"), "--plain"])
    assert "dt=2.000e-05 s exceeds the critical step" in line and 'guards = { dt = "warn" }' in line
    # accepted with the dt guard set to warn: the running guards stop the run
    line = _one_line_exit_2(capsys, ["run", _study(tmp_path, "20 us", guards='{ dt = "warn" }'), "--plain"])
    assert "run guard '" in line and "critical step" in line
    assert "last good checkpoint: " in line or "no checkpoint was written" in line


def test_cli_strict_and_bad_guard_settings_are_one_line(tmp_path, capsys):
    line = _one_line_exit_2(capsys, ["run", _study(tmp_path, "20 us"), "--set", "simulation.strict=true"])
    assert "exceeds the critical step" in line
    line = _one_line_exit_2(capsys, ["run", _study(tmp_path, "auto", ""), "--set", 'simulation.guards="stop"'])
    assert "simulation.guards: guards='stop' must be one of" in line


def test_cli_builder_error_is_one_line(tmp_path, capsys):
    # issue 28: a builder's ValueError ended in a traceback (exit 1); the fill fraction 0.9 is above
    # the densest packing of equal spheres (pi / sqrt(18) = 0.74), refused before anything is compiled
    line = _one_line_exit_2(capsys, ["run", _study(tmp_path), "--set", "scene.volume_fraction=0.9"])
    assert line == "taichidem run: error: fill_box: volume_fraction=0.9 [-] must lie in (0, 0.74)"


def test_cli_resume_from_a_checkpoint_of_another_study_is_one_line(tmp_path, capsys):
    from taichidem.app.config import load_config
    from taichidem.io import save_checkpoint
    study = load_config(_study(tmp_path))
    sim = study.build(outputs=False)
    ck = save_checkpoint(sim, str(tmp_path / "ck.h5"))
    line = _one_line_exit_2(capsys, ["run", _study(tmp_path, "1e-8 s"), "--resume", ck])
    assert f"--resume {ck}: cannot resume from it: " in line and "dt=" in line
    (tmp_path / "not.h5").write_text("text")
    line = _one_line_exit_2(capsys, ["run", _study(tmp_path), "--resume", str(tmp_path / "not.h5")])
    assert f"--resume {tmp_path / 'not.h5'}: cannot resume from it: " in line


def test_the_project_builders_start_states_pass_the_start_checks():
    # the box builder of study files and the blade/roller spreading scenes of the gallery (seeds 000-004:
    # heaps by random sequential addition, a rough substrate of fixed spheres, a stepped bed)
    from taichidem.app.config import box_scene
    from taichidem.geometry.builders import rough_substrate
    from taichidem.psd import TruncatedNormal
    from taichidem.spreading import blade_study, roller_study
    psd = TruncatedNormal(30e-6, 10e-6, 7e-6, 70e-6)
    mat = steel(0.5, 0.5, name="powder")
    scenes = [box_scene(size=[4e-4, 4e-4, 8e-4], fill_height=3e-4, volume_fraction=0.25, material=mat,
                        psd=psd, seed=1),
              blade_study(material=mat, psd=psd, gap=1e-4, blade_speed=0.1, plate_length=1e-3, heap_length=3e-4,
                          heap_height=2e-4, substrate=rough_substrate(length=1e-3, width=0.3e-3,
                                                                      sphere_diameter=30e-6), seed=3).scene,
              blade_study(material=mat, psd=psd, gap=1e-4, blade_speed=0.1, plate_length=1e-3, heap_length=3e-4,
                          heap_height=2e-4, step_height=5e-5, seed=4).scene,
              roller_study(material=mat, psd=psd, gap=1e-4, roller_speed=0.1, plate_length=1e-3, heap_length=3e-4,
                           heap_height=2e-4, seed=2).scene]
    for sc in scenes:
        assert sc.n_particles > 50
        assert check_start(sc.particle_arrays(), sc, parse_guards(None)) == []
