"""A spreading study continued from a checkpoint (its schedule state travels in the Simulation's
checkpoint) ends in the same state as an uninterrupted run: bit-identical positions (CPU, f64 is
deterministic) and identical layer metrics, from the settling phase and from mid-stroke, in Python
and through `taichidem run --resume`."""
import json

import numpy as np
import pytest

from taichidem.app import cli
from taichidem.app.config import load_config
from taichidem.io import Checkpointer, read_checkpoint
from taichidem.progress import Progress

BLADE = """
[materials.powder]
density = 7980
youngs_modulus = "20 MPa"
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
[psd]
type = "TruncatedNormal"
mean = "50 um"
std = "5 um"
lo = "40 um"
hi = "60 um"
[model]
normal = "NormalHertz"
damping = "DampingRestitution"
tangential = "TangentialMindlin"
[scene]
builder = "blade"
material = "powder"
gap = "110 um"
blade_speed = "0.3 m/s"
plate_length = "0.3 mm"
width = "0.2 mm"
heap_length = "0.2 mm"
heap_height = "0.25 mm"
[run]
duration = "1.5 ms"
"""
EVERY = 1000     # steps between checkpoints


def _phase(path):
    st, meta = read_checkpoint(path)
    (pos,) = [op["position"] for op in st["operations"] if isinstance(op, dict) and "position" in op]
    return pos["phase"], meta["step"]


def _study(cfg):
    """(SpreadingStudy, Simulation, settling cap [s]) as `taichidem run` builds them: the cap is the
    run length in whole steps."""
    study = load_config(str(cfg))
    sim = study.build(outputs=False)
    return study.builder_result, sim, study.steps * sim.dt


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted run writing checkpoints every EVERY steps; its final positions and metrics."""
    d = tmp_path_factory.mktemp("resume")
    cfg = d / "blade.toml"
    cfg.write_text(BLADE)
    spread, sim, settle = _study(cfg)
    ck = sim.add_operation(Checkpointer(str(d / "ck" / "checkpoint_{step:012d}.h5"), every=EVERY, keep=1000))
    infos = []
    res = spread.run(settle_time=settle, progress=Progress(1.0, mode="off", callback=infos.append))
    snap = sim.snapshot()
    phases = {p: _phase(p) for p in ck.written}
    sim.close()
    return {"dir": d, "cfg": cfg, "x": snap["position"], "v": snap["velocity"], "step": res.steps,
            "layers": [dict(m) for m in res.layers], "phases": phases,
            "progress": [(i.time, i.total_time) for i in infos]}


def _same(a, b) -> bool:
    """Exact equality of metrics lists (NaN equal to NaN; key order free; floats by their repr)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def _last(reference, phase):
    """The last checkpoint written in ``phase`` (the shortest rest of the run to repeat)."""
    cands = [p for p, (ph, _) in sorted(reference["phases"].items()) if ph == phase]
    assert cands, (phase, reference["phases"])
    return cands[-1]


def test_study_resumed_mid_stroke_is_bit_identical(reference):
    path = _last(reference, "spread")
    spread, sim, settle = _study(reference["cfg"])
    sim.add_operation(Checkpointer(str(reference["dir"] / "ck2" / "c_{step:09d}.h5"), every=EVERY))
    sim.restore(path)
    _, meta = read_checkpoint(path)
    assert spread._pos["phase"] == "spread" and spread._pos["started"] and sim.step == meta["step"] > 0
    assert spread._gate_open and len(spread.motion.strokes) == 1      # the stroke was scheduled once
    res = spread.run(settle_time=settle)
    snap = sim.snapshot()
    assert res.steps == reference["step"]
    assert np.array_equal(snap["position"], reference["x"]) and np.array_equal(snap["velocity"], reference["v"])
    assert _same([dict(m) for m in res.layers], reference["layers"])
    sim.close()


def test_cli_resume_from_the_settling_gives_the_same_metrics(reference, tmp_path):
    # `taichidem run --resume` on a checkpoint written while the heap settles behind the gate: the
    # rest of the settling, the stroke and the measured layer are those of the uninterrupted run
    path = _last(reference, "settle")
    assert cli.main(["run", str(reference["cfg"]), "--resume", path, "--out", str(tmp_path), "--plain"]) == 0
    again = json.load(open(tmp_path / "metrics.json"))
    assert _same(again["layers"], reference["layers"]) and again["steps"] == reference["step"]


def test_a_resumed_study_reports_progress_against_the_whole_schedule(reference):
    # the planned end of the schedule travels in the checkpoint: a run continued mid-stroke reports the
    # same total simulated time as the uninterrupted run did at the same point (not its restart time
    # plus a whole new schedule), so its fraction done and ETA go on where they stood
    spreads = [p for p, (ph, _) in sorted(reference["phases"].items()) if ph == "spread"]
    path = spreads[0]                 # the first checkpoint of the stroke: most of the schedule still to run
    spread, sim, settle = _study(reference["cfg"])
    sim.restore(path)
    t_resume = sim.time
    infos = []
    spread.run(settle_time=settle, progress=Progress(1.0, mode="off", callback=infos.append))
    sim.close()
    # after the settling the uninterrupted run's total is fixed: every report of it is that one number
    ref_after = {tot for t, tot in reference["progress"] if t >= t_resume}
    assert len(ref_after) == 1, ref_after
    assert {i.total_time for i in infos} == ref_after
    assert infos[0].total_time < t_resume + spread._planned_time(settle)     # the old report's total
    assert len(infos) >= 2 and 0.0 < infos[0].fraction < 1.0 and infos[-1].fraction == 1.0
