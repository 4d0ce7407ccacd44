"""Seed-scale runs (examples/seed_scale.py): the seed scripts' ``--scale seed`` is the seeds' geometry,
a blade point killed and started again continues from its checkpoint, and the driver's tables."""
import importlib
import json
import math
import os
import sys

import numpy as np
import pytest

import taichidem as td
from taichidem import psd

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(HERE, "..", "examples")


def _example(name):
    if EXAMPLES not in sys.path:
        sys.path.insert(0, EXAMPLES)
    return importlib.import_module(name)


def test_seed_scale_is_the_seeds_geometry(tmp_path):
    # the seeds' domains (../shared/seeds/README.md): 002 a 10 mm x 2 mm platform; 003 a 4 mm x 300 um
    # periodic plate; 001 a bed 600 D x 10 D (D = 90 um); 004 350 D x 20 D (D = 120 um)
    s002 = _example("seed002_roller").SEED
    assert (s002["plate_length"], s002["width"]) == (10e-3, 2e-3)
    s003 = _example("seed003_blade_adhesion").SCALES["seed"]
    assert (s003["plate_length"], s003["width"]) == (4e-3, 0.3e-3)
    m001 = _example("seed001_blade")
    assert (m001.SCALES["seed"]["plate_length"], m001.SCALES["seed"]["width"]) == (600 * 90e-6, 10 * 90e-6)
    m004 = _example("seed004_moisture")
    assert (m004.SEED["plate_length"], m004.SEED["width"]) == (350 * 120e-6, 20 * 120e-6)
    assert sorted(m004.SEED["rh"][False]) == [0.0, 0.5, 1.0]         # the seed's RH 0 / 50 / 100 %
    # the blades stand above the seed-scale heaps (a heap taller than its blade spills over it onto the
    # layer): 001 the seed's 90 D blade
    assert m001.SCALES["seed"]["blade_height"] == pytest.approx(90 * 90e-6)
    assert m001.SCALES["seed"]["blade_height"] > m001.SCALES["seed"]["heap_height"]
    assert m004.SEED["blade_height"] >= 2 * m004.SEED["heap_height"]
    # the driver's headline jobs are the seeds' sweeps: V_s 40 / 80 / 160 mm/s; RH with and without gas
    S = _example("seed_scale")
    jobs = S.jobs("seed")
    assert [n for n, _ in jobs["002"]] == ["Vs40", "Vs80", "Vs160"]
    assert [n for n, _ in jobs["004"]] == ["rh0_off", "rh50_off", "rh100_off", "rh0_on", "rh100_on", "porosity"]
    assert S.result_file("004", "porosity") == "porosity.json" and S.result_file("004", "rh0_off") == "results.json"
    assert set(S.ORDER) == {"000", "001", "002", "004"}
    # 001 on a 150 D bed (the lower bound) and the reference point also on 300 and 600 D, once
    # each; 004 on a quarter of the seed's length
    j001 = dict(jobs["001"])
    assert all(a[a.index("--bed-length") + 1] == "150" for n, a in j001.items() if "_L" not in n)
    assert [j001[f"gap4_v0.05_L{n}"][-1] for n in (300, 600)] == ["300", "600"]
    assert [S.n_realisations("001", n, 3) for n in ("gap4_v0.05", "gap4_v0.05_L300")] == [3, 1]
    assert all(a[a.index("--length-fraction") + 1] == "0.25" for n, a in jobs["004"] if n != "porosity")
    # the scripts take the options and refuse bad values before any run (argparse: exit status 2)
    for mod, argv in ((m001, ["--scale", "seed", "--bed-length", "-1", "--out", str(tmp_path / "a")]),
                      (m004, ["--scale", "seed", "--length-fraction", "1.5", "--out", str(tmp_path / "b")])):
        with pytest.raises(SystemExit) as ei:
            mod.main(argv)
        assert ei.value.code == 2
    assert not any(tmp_path.iterdir())                  # nothing was written


POWDER = td.Material("powder", density=7980.0, youngs_modulus=2e7, poisson_ratio=0.3, restitution=0.4,
                     friction=0.5)
PSD = psd.TruncatedNormal(50e-6, 6e-6, 40e-6, 65e-6)


class _Kill(Exception):
    pass


def _point(tmp, *, kill_at=None, checkpoint=True):
    """A small blade pass through the gallery helpers (StrokeSampler + run_study), checkpointing every
    300 steps into ``tmp``; ``kill_at``: an operation raises there (a killed process)."""
    from taichidem.spreading import blade_study
    from taichidem.triggers import Every
    G = _example("_blade_gallery")
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.3, plate_length=0.4e-3, width=0.2e-3,
                     heap_length=0.25e-3, heap_height=0.3e-3, heap_fraction=0.3, seed=3)
    sim = st.build(td.models.hertz_mindlin())
    L = st.plate_length
    sampler = G.StrokeSampler(st, x_lo=0.0, x_hi=L + 0.2e-3, repose=False)
    sim.add_operation(sampler, Every(steps=100))
    def kill(s):                     # in every run, so that the operations line up with the checkpoint's
        if kill_at is not None and s.step >= kill_at:
            raise _Kill()
    sim.add_operation(kill, Every(steps=1000))
    lm, steps = G.run_study(st, settle_time=0.5e-3, checkpoint=str(tmp) if checkpoint else None,
                            checkpoint_every=300)
    snap = sim.snapshot()
    out = (lm, steps, snap["position"], sampler.summary(), len(sampler.samples), st.resume_info)
    sim.close()
    return out


def _same(a: dict, b: dict) -> bool:
    """Equal dicts of numbers, NaN equal to NaN (an unmeasured metric)."""
    return a.keys() == b.keys() and all(
        (isinstance(a[k], float) and isinstance(b[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        or a[k] == b[k] for k in a)


@pytest.mark.slow     # three small blade runs (the reference, the killed one, the continued one): ~25 s idle
def test_a_killed_blade_point_continues_from_its_checkpoint(tmp_path, f64):
    ref = _point(tmp_path / "ref", checkpoint=False)
    assert ref[4] > 3 and ref[1] > 1200           # the pass is sampled, and runs past the kill below
    with pytest.raises(_Kill):
        _point(tmp_path / "ck", kill_at=1000)
    assert sorted(os.listdir(tmp_path / "ck")) == ["checkpoint_000000000900.h5"]   # the last one kept
    lm, steps, pos, samp, n, info = _point(tmp_path / "ck")
    assert info["resumed_from_step"] == 900
    # CPU f64 runs are deterministic: the continued run ends where the uninterrupted one does, with
    # the stroke samples taken before the kill carried in the checkpoint
    assert steps == ref[1]
    np.testing.assert_array_equal(pos, ref[2])
    assert n == ref[4] and _same(samp, ref[3])
    assert _same(lm, ref[0])
    assert info["wall_time_s"] > 0


def test_a_sleeping_blade_point_says_so_and_continues_from_its_checkpoint(tmp_path, f64, monkeypatch):
    # --sleep (the scripts set _blade_gallery.SLEEP): the study's Sleep operation is attached before
    # the checkpointer, its checks are counted in the run's info, and a killed run continues as the
    # uninterrupted one does (the Sleep state travels in the checkpoint)
    G = _example("_blade_gallery")
    monkeypatch.setattr(G, "SLEEP", True)
    ref = _point(tmp_path / "ref", checkpoint=False)
    info = ref[5]
    assert info["sleep"]["checks"] >= ref[1] // 100 - 1        # a check every 100 steps
    assert 0.0 <= info["sleep"]["asleep_share"] < 1.0
    with pytest.raises(_Kill):
        _point(tmp_path / "ck", kill_at=1000)
    lm, steps, pos, samp, n, info2 = _point(tmp_path / "ck")
    assert info2["resumed_from_step"] == 900 and info2["sleep"]["checks"] == info["sleep"]["checks"]
    assert steps == ref[1]
    np.testing.assert_array_equal(pos, ref[2])
    assert _same(lm, ref[0])


def _fake_002(d, vs, k, phi, S, n=3000):
    os.makedirs(d, exist_ok=True)
    # the roller's force: mean over the plate (1 + k) µN, max 10 µN; 500 grains in the layer zone
    pt = {"params": {"V_s": vs}, "seed": k, "metrics": {"phi_mean": phi, "phi_std": S, "valid": True,
                                                        "n_particles": n, "wall_time_s": 7200.0,
                                                        "Fz_mean_over_plate": (1 + k) * 1e-6, "Fz_max": 1e-5,
                                                        "n_layer_zone": 500,
                                                        "Fz_series": {"x_axis": [-1e-3, 0.0, 5e-3],
                                                                      "Fz": [1e-5, 2e-6, 1e-6]}}}
    with open(os.path.join(d, "results.json"), "w") as fh:
        json.dump({"setup": {"plate_length_mm": 10.0, "width_mm": 2.0}, "points": [pt]}, fh)


def test_summary_table_and_verdicts(tmp_path):
    S = _example("seed_scale")
    # three realisations at 40 mm/s (phi 0.50, 0.52, 0.51) and at 160 mm/s (0.44, 0.42, 0.43): the
    # change -0.08 is far beyond its 95 % interval (SE = 0.01 sqrt(2/3) = 0.00816, Welch df = 4,
    # t = 2.776: +- 0.0227)
    for k, (a, b) in enumerate([(0.50, 0.44), (0.52, 0.42), (0.51, 0.43)]):
        _fake_002(S.job_dir(str(tmp_path), "002", "Vs40", k), 0.04, k, a, 0.05)
        _fake_002(S.job_dir(str(tmp_path), "002", "Vs160", k), 0.16, k, b, 0.08)
    text = S.summary(str(tmp_path), ["002"], md=str(tmp_path / "t.md"))
    assert "| 40 | 0.51 | 0.510 ± 0.010 (n=3) | +0.000 |" in text
    assert "| 80 | — | — |" in text                         # not run: said, not invented
    assert "φ̄ falls (0.51 → 0.43) | reproduced: Δ = -0.080 (95 % interval ± 0.023, n = 3 + 3)" in text
    assert "S rises (0.048 → 0.084) | reproduced" in text     # no scatter, SE 0: any rise counts
    assert "| 2.0 ± 1.0 (n=3) | 10.0 ± 0.0 (n=3) | 500 ± 0 (n=3) | 3000 | 10.0 × 2.0 | 2.00 h |" in text
    assert (tmp_path / "t.md").read_text() == text
    # the committed form: the runs' results in one JSON give the same tables without the run folders
    S.summary(str(tmp_path), ["002"], json_path=str(tmp_path / "r.json"))
    again = S.summary(str(tmp_path / "nowhere"), ["002"], from_json=str(tmp_path / "r.json"))
    assert again.split("\n")[3:] == text.split("\n")[3:]     # all but the line naming the source
    # the figure: drawn from the same results, one PNG per seed
    S.summary(str(tmp_path), ["002"], png_dir=str(tmp_path / "img"))
    assert (tmp_path / "img" / "seed002_seed_scale.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the verdict rules
    assert S.verdict((0.5, 0.02, 3), (0.49, 0.02, 3), -1).startswith("within the scatter")
    assert S.verdict((0.5, 0.01, 3), (0.55, 0.01, 3), -1).startswith("opposite")
    assert S.verdict((0.5, None, 1), (0.4, None, 1), -1) == ("same direction as the seed: Δ = -0.100 "
                                                             "(one realisation: scatter unknown)")
    assert S.verdict((50e-6, 1e-6, 3), (60e-6, 1e-6, 3), +1, 1e6, " µm") == ("reproduced: Δ = +10.000 µm "
                                                                             "(95 % interval ± 2.267 µm, n = 3 + 3)")
    assert S.verdict((50e-6, 1e-6, 3), (60e-6, 1e-6, 3), +1, 1e6, " µm", 1) == ("reproduced: Δ = +10.0 µm "
                                                                                "(95 % interval ± 2.3 µm, n = 3 + 3)")
    # two realisations a side: SE = 0.01, Welch df = 2, t = 4.303: a change of 0.03 (3 SE) is within the
    # scatter
    assert S.verdict((0.50, 0.01, 2), (0.53, 0.01, 2), +1) == ("within the scatter: Δ = +0.030 "
                                                              "(95 % interval ± 0.043, n = 2 + 2)")
    # both SDs zero: df = n_lo + n_hi - 2 (here 4), and any change is resolved
    assert S.verdict((0.0, 0.0, 3), (0.01, 0.0, 3), +1).startswith("reproduced: Δ = +0.010 (95 % interval ± 0.000")
    # a scatter below the printed digits is shown with the digits it needs; an exact 0 stays 0
    assert S._fmt(0.5682, 0.00042, 3) == "0.568 ± 0.0004 (n=3)"
    assert S._fmt(0.0, 0.0, 2, digits=0) == "0 ± 0 (n=2)"
    # the t quantiles (two-sided 95 %): exact at tabulated df, the next lower row between them
    assert [S.t975(d) for d in (1, 2, 4, 11, 100)] == [12.706, 4.303, 2.776, 2.228, 1.96]
    with pytest.raises(ValueError):
        S.t975(0.5)
    assert S.verdict((math.nan, None, 0), (0.4, None, 1), -1) == "not run"


def test_summary_of_seed004_names_each_trend_and_the_seeds_porosity_check(tmp_path):
    S = _example("seed_scale")
    # void fraction 0.85 / 0.86 / 0.84 dry and 0.95 / 0.96 / 0.97 at RH 100 %: +0.110 against the 95 %
    # interval t(4) sqrt(2 * 0.01**2 / 3) = 2.776 * 0.00816 = 0.023; no grain agglomerated when dry, 40 %
    # at RH 100 %
    for k, (dry, wet) in enumerate([(0.85, 0.95), (0.86, 0.96), (0.84, 0.97)]):
        for name, v, agg in (("rh0_off", dry, 0.0), ("rh100_off", wet, 40.0)):
            d = S.job_dir(str(tmp_path), "004", name, k)
            os.makedirs(d)
            m = {"void_fraction": v, "Rq": 50e-6, "Rku": 2.0, "agglomerated_pct": agg, "in_clusters_pct": agg,
                 "mass_flow_rate": 1e-4, "T_x_V1": 50.0, "n_bed": 900, "n_particles": 8000, "wall_time_s": 1800.0}
            with open(os.path.join(d, "results.json"), "w") as fh:
                json.dump({"setup": {"plate_mm": 10.5, "width_mm": 2.4000000000000004}, "points": [{"metrics": m}]}, fh)
        d = S.job_dir(str(tmp_path), "004", "porosity", k)
        os.makedirs(d)
        with open(os.path.join(d, "porosity.json"), "w") as fh:
            json.dump({"box": {"side_d": 12}, "runs": [{"porosity": 0.44 + 0.01 * (k - 1) * (-1) ** k,
                                                        "n_particles": 2500}]}, fh)
    text = S.summary(str(tmp_path), ["004"], png_dir=str(tmp_path / "img"))
    assert "| 0 | off | 0.850 ± 0.010 (n=3) |" in text and "| 10.5 × 2.4 | 0.50 h |" in text
    assert "| 50 | off | — |" in text                                   # not run: said
    assert "(RH 0 → 100 %, no gas) | reproduced: Δ = +0.110 (95 % interval ± 0.023, n = 3 + 3) |" in text
    assert "| no agglomeration when dry | reproduced: 0 % |" in text
    assert "| about half of the particles agglomerate once moist (RH 50 / 100 %) | not run |" in text  # no RH 50 %
    assert "| moisture raises the mass flow rate through the blade's sensor (RH 0 → 100 %) | within the scatter" in text
    assert "porosity 0.440 ± 0.010 (n=3), 2500 grains, box 12 D × 12 D" in text
    assert (tmp_path / "img" / "seed004_seed_scale.png").exists()


def test_seed004_porosity_check_settles_a_random_packing(tmp_path, f64):
    # the seed's check (§2.6): dry grains poured into a box and settled. A random packing of equal
    # frictional spheres lies between random close packing (φ 0.64, porosity 0.36) and random loose
    # packing (φ ≈ 0.55 at μ 0.5, porosity 0.45); the smoke box's slab is only ~2 D thick above the
    # floor's layering, so the upper bound is taken a little looser, 0.50. Grains left unsettled (no
    # gravity, too short a fall) leave the fill's 0.70.
    m = _example("seed004_moisture")
    out = m.main(["--scale", "smoke", "--porosity-check", "--out", str(tmp_path)])
    (run,) = out["runs"]
    assert 0.36 < run["porosity"] < 0.50, run
    assert run["n_in_domain"] == run["n_particles"] > 200
    assert run["ke_end_per_grain_over_mgd"] < 10.0        # near rest: kinetic energy below 10 m g (D/100)
    assert json.load(open(tmp_path / "porosity.json"))["runs"][0]["porosity"] == run["porosity"]


def _flow_point(tmp, monkeypatch, stop=None):
    """A settle-stroke-rest flow written step by step, as seed004_moisture's RH point, through
    examples/_resume.Flow (checkpoints every 300 steps into ``tmp``); ``stop``: the run stops there."""
    from taichidem.spreading import blade_study
    R = _example("_resume")
    if stop is None:
        monkeypatch.delenv("SEED_SCALE_STOP_AT_STEP", raising=False)
    else:
        monkeypatch.setenv("SEED_SCALE_STOP_AT_STEP", str(stop))
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.3, plate_length=0.4e-3, width=0.2e-3,
                     heap_length=0.25e-3, heap_height=0.3e-3, heap_fraction=0.3, seed=4)
    sim = st.build(td.models.hertz_mindlin())
    fl = R.Flow(str(tmp), every=300).start(sim, ["settle", "stroke", "rest"])
    v = fl.values
    if fl.at("settle"):
        v["t_settle"] = st.settle(max_time=0.5e-3, _state=fl.pos["settle"])
        fl.advance("settle")
    if fl.at("stroke"):
        if not fl.started("stroke"):
            st.open_gate()
            st.motion.add_stroke(start=sim.time, duration=0.5e-3 / 0.3, velocity=[0.3, 0, 0])
            fl.mark("stroke")
        sim.run(until=st.motion.end_time())
        v["rest_end"] = sim.time + 0.2e-3
        fl.advance("stroke")
    if fl.at("rest"):
        sim.run(until=v["rest_end"])
        fl.advance("rest")
    out = (sim.step, sim.snapshot()["position"], dict(v), fl.resumed_from_step, fl.pos["phase"])
    sim.close()
    return out


@pytest.mark.slow     # three small blade runs, as the test above
def test_a_stopped_scripted_flow_continues_from_its_checkpoint(tmp_path, monkeypatch, f64):
    ref = _flow_point(tmp_path / "ref", monkeypatch)
    assert ref[4] == "done" and ref[0] > 1000
    with pytest.raises(SystemExit, match="stopped at step 1000"):
        _flow_point(tmp_path / "ck", monkeypatch, stop=1000)
    assert sorted(os.listdir(tmp_path / "ck")) == ["checkpoint_000000000900.h5"]
    step, pos, values, resumed, phase = _flow_point(tmp_path / "ck", monkeypatch)
    assert resumed == 900 and phase == "done"
    # the same end as the run that was not stopped: steps, positions, settling time, stroke end
    assert step == ref[0]
    np.testing.assert_array_equal(pos, ref[1])
    assert values == ref[2]


def test_seed003_summary_merges_an_earlier_summary_and_names_the_seeds_values(tmp_path):
    # the committed seed-scale summary read back through --merge alone gives the same groups (the runs
    # summarised before the adhesion and roughness points are the reference's: γ 0, 30 µm, μ 0.3)
    M = _example("seed003_seed_scale_summary")
    import json
    from pathlib import Path
    committed = Path(__file__).resolve().parents[1] / "docs" / "gallery" / "seed003_seed_scale.json"
    out = M.main(["--merge", str(committed), "--json", str(tmp_path / "s.json"), "--png", str(tmp_path / "s.png")])
    old = json.loads(committed.read_text())
    key = lambda g: (g["stiffness"], g["speed"], g.get("gamma", 0.0), g.get("rough", 30e-6))  # noqa: E731
    got = {key(g): (g["n_realisations"], g["phi_mean_gap"]) for g in out["groups"]}
    want = {key(g): (g["n_realisations"], g["phi_mean_gap"]) for g in old["groups"]}
    assert got == want
    ref = dict(M.REF)
    assert [M.seed_phi(dict(ref, speed=v)) for v in (0.05, 0.10, 0.25)] == ["> 0.60", "0.54", "0.40-0.50"]
    assert M.seed_phi(dict(ref, speed=0.10, rough=0.0)) == "0.496 (at 100 mm/s)"
    assert M.seed_phi(dict(ref, speed=0.05, gamma=1e-3)).startswith("falls above ~1 mJ/m²")
    assert M.seed_phi(dict(ref, speed=0.10, gamma=5e-4)).startswith("≈ γ 0")        # the seed: 0.5 and 1 like 0
    assert M.seed_phi(dict(ref, speed=0.10, gamma=10e-3)).startswith("lower")


def test_driver_runs_the_pending_jobs_two_at_a_time_and_skips_the_finished(tmp_path, monkeypatch):
    # the driver's scheduling with a stand-in for the seed scripts: each "job" records when it ran, sleeps
    # 2 s (far above a loaded machine's interpreter start, so two started together overlap) and writes its
    # result file; seed 004's realisation 1 fails (exit status 3, no result)
    S = _example("seed_scale")
    out = tmp_path / "out"
    stamps = tmp_path / "stamps"
    stamps.mkdir()
    fake = ("import json, os, sys, time; d = sys.argv[1]; t0 = time.time(); time.sleep(2.0); "
            "open(os.path.join(sys.argv[2], os.path.basename(d)), 'w').write(f'{t0} {time.time()}'); "
            "sys.exit(3) if 'fail' in d else json.dump({}, open(os.path.join(d, sys.argv[3]), 'w'))")

    def command(seed, args, k, d, scale, nice=19):
        name = os.path.basename(d).rsplit("_r", 1)[0]
        return [sys.executable, "-c", fake, d + ("_fail" if (seed, k) == ("004", 1) else ""), str(stamps),
                S.result_file(seed, name)]
    monkeypatch.setattr(S, "command", command)
    done = out / "seed002" / "Vs250_r0"
    done.mkdir(parents=True)
    (done / "results.json").write_text("{}")                 # finished before: skipped
    left = S.pending(str(out), ["002", "004"], 2, "smoke")
    assert [(s, n, r) for s, n, _, r in left] == [("004", "dry", 0), ("004", "dry", 1), ("002", "Vs250", 1)]
    failures = S.run(str(out), ["002", "004"], 2, "smoke", workers=2, poll_s=0.05)
    assert failures == 1                                      # the one that exited 3
    ran = {p.name: tuple(map(float, p.read_text().split())) for p in stamps.iterdir()}
    assert sorted(ran) == ["Vs250_r1", "dry_r0", "dry_r1_fail"]
    # the first two ran side by side, the third started only when one of them had ended
    (a0, a1), (b0, b1), (c0, _) = ran["dry_r0"], ran["dry_r1_fail"], ran["Vs250_r1"]
    assert max(a0, b0) < min(a1, b1)
    assert c0 >= min(a1, b1)
    status = json.load(open(out / "status.json"))
    assert status["004/dry_r0"]["state"] == "done" and status["004/dry_r1"]["state"] == "failed (rc 3)"
    assert not (out / "driver.pid").exists()
    assert [r for *_, r in S.pending(str(out), ["002", "004"], 2, "smoke")] == [1]    # only the failed one
    # seed 001's longer beds (one realisation each) come after its headline points' three realisations
    order = [(n, r) for s, n, _, r in S.pending(str(tmp_path / "none"), ["001"], 3, "seed")]
    assert order[-2:] == [("gap4_v0.05_L300", 1), ("gap4_v0.05_L600", 1)] and len(order) == 17
    assert order[:4] == [("gap1.5_v0.05", 1), ("gap2.5_v0.05", 1), ("gap4_v0.05", 1), ("gap4_v0.16", 1)]
    # a job already started (a checkpoint in its ckpt/) goes first, the rest keep their order
    ck = tmp_path / "started" / "seed001" / "gap4_v0.16_r3" / "ckpt" / "point_s3"
    ck.mkdir(parents=True)
    (ck / "checkpoint_000000060000.h5").write_text("")
    again = [(n, r) for s, n, _, r in S.pending(str(tmp_path / "started"), ["001"], 3, "seed")]
    assert again == [("gap4_v0.16", 3)] + [q for q in order if q != ("gap4_v0.16", 3)]
    # ``list`` reports a killed job's newest checkpoint (the scripts keep one per point folder)
    ck = tmp_path / "ck" / "Vs0.04_s0"
    ck.mkdir(parents=True)
    assert S.checkpoint_step(str(tmp_path / "ck")) is None
    for step in (20000, 920000, 140000):
        (ck / f"checkpoint_{step:012d}.h5").write_text("")
    assert S.checkpoint_step(str(tmp_path / "ck")) == 920000
    with pytest.raises(ValueError, match="workers = 0"):
        S.run(str(out), ["004"], 1, "smoke", workers=0)
    with pytest.raises(ValueError, match="threads = 0 CPU threads per job"):
        S.run(str(out), ["004"], 1, "smoke", threads=0)
    # ``threads``: each job gets that many CPU threads through TAICHIDEM_THREADS (here it writes what it got)
    seen = tmp_path / "threads.txt"
    monkeypatch.setattr(S, "command", lambda seed, args, k, d, scale, nice=19: [
        sys.executable, "-c", f"import json, os; open({str(seen)!r}, 'w').write(os.environ['TAICHIDEM_THREADS']); "
        f"json.dump({{}}, open({os.path.join(d, S.result_file(seed, 'dry'))!r}, 'w'))"])
    assert S.run(str(tmp_path / "out2"), ["004"], 1, "smoke", poll_s=0.05, threads=2) == 0
    assert seen.read_text() == "2"
    # ``names``: only the jobs named (here the failed one again, now passing), and a name no seed has refused
    monkeypatch.setattr(S, "command", lambda seed, args, k, d, scale, nice=19: [
        sys.executable, "-c", f"import json; json.dump({{}}, open({os.path.join(d, S.result_file(seed, 'dry'))!r}, 'w'))"])
    assert S.run(str(out), ["002", "004"], 2, "smoke", poll_s=0.05, names=["Vs250"]) == 0
    assert [(n, r) for _, n, _, r in S.pending(str(out), ["002", "004"], 2, "smoke")] == [("dry", 1)]
    with pytest.raises(ValueError, match=r"jobs \['Vs40'\] are not among"):
        S.run(str(out), ["004"], 1, "smoke", names=["Vs40"])


def test_restore_puts_committed_results_back_and_run_keeps_the_json_current(tmp_path, monkeypatch):
    # a new machine: the finished jobs of a committed results JSON go back into their realisation's folder
    # (from the realisation number the results carry, not from their order in the file), the driver then
    # takes only the others, and ``run --json`` rewrites the file as each job finishes
    S = _example("seed_scale")
    old = tmp_path / "old"
    _fake_002(S.job_dir(str(old), "002", "Vs160", 2), 0.16, 2, 0.43, 0.08)
    _fake_002(S.job_dir(str(old), "002", "Vs40", 0), 0.04, 0, 0.50, 0.05)
    committed = tmp_path / "seed002.json"
    S.summary(str(old), ["002"], json_path=str(committed))
    new = tmp_path / "new"
    assert sorted(S.restore(str(new), str(committed))) == [("002", "Vs160", 2), ("002", "Vs40", 0)]
    assert json.load(open(S.job_dir(str(new), "002", "Vs160", 2) + "/results.json"))["points"][0]["seed"] == 2
    left = [(n, r) for _, n, _, r in S.pending(str(new), ["002"], 3, "seed")]
    assert len(left) == 7 and ("Vs40", 0) not in left and ("Vs160", 2) not in left and ("Vs160", 0) in left
    assert S.restore(str(new), str(committed)) == []           # already there: not written twice
    assert S.restore(str(new), str(tmp_path / "none.json")) == []   # no file yet: nothing finished
    # the same tables from the restored folder as from the old one (all but the line naming the folder)
    assert S.summary(str(new), ["002"]).split("\n")[3:] == S.summary(str(old), ["002"]).split("\n")[3:]
    # results that do not say which realisation they are, or a job the seed does not have: refused
    bad = json.load(open(committed))
    bad["002"]["Vs40"][0]["points"][0].pop("seed")
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="002/Vs40 carry realisation numbers"):
        S.restore(str(tmp_path / "x"), str(tmp_path / "bad.json"))
    # seed 001's results say it in the point's params, as the gallery's list of one seed per point
    one = {"001": {"gap4_v0.05": [{"points": [{"params": {"gap_D": 4.0, "seed": [2]}, "runs": [{}]}]}]}}
    (tmp_path / "s001.json").write_text(json.dumps(one))
    assert S.restore(str(tmp_path / "y"), str(tmp_path / "s001.json")) == [("001", "gap4_v0.05", 2)]
    one["001"]["gap4_v0.05"][0]["points"].append({"params": {"seed": [3]}})      # two realisations in one: refused
    (tmp_path / "s001b.json").write_text(json.dumps(one))
    with pytest.raises(ValueError, match=r"001/gap4_v0.05 carry realisation numbers \[2, 3\]"):
        S.restore(str(tmp_path / "z"), str(tmp_path / "s001b.json"))
    (tmp_path / "bad2.json").write_text(json.dumps({"002": {"Vs999": []}}))
    with pytest.raises(ValueError, match="no job 'Vs999'"):
        S.restore(str(tmp_path / "x"), str(tmp_path / "bad2.json"))
    # run --json: a stand-in job writes a result; the file then holds it beside the restored ones
    fake = "import json, os, sys; json.dump(json.load(open(sys.argv[2])), open(os.path.join(sys.argv[1], 'results.json'), 'w'))"
    src = tmp_path / "one.json"
    src.write_text(open(S.job_dir(str(old), "002", "Vs40", 0) + "/results.json").read().replace('"seed": 0', '"seed": 1'))
    monkeypatch.setattr(S, "command", lambda seed, args, k, d, scale, nice=19: [sys.executable, "-c", fake, d, str(src)])
    monkeypatch.setattr(S, "pending", lambda out, seeds, realisations, scale: [("002", "Vs40", [], 1)])
    assert S.run(str(new), ["002"], 3, "seed", poll_s=0.05, json_path=str(committed)) == 0
    now = json.load(open(committed))["002"]
    assert sorted(p["points"][0]["seed"] for p in now["Vs40"]) == [0, 1] and len(now["Vs160"]) == 1


def test_seed002_jam_bound_is_a_force_per_roller_width(tmp_path):
    # the roller's load grows with its width: 2.5 N/m is 1 mN on the gallery's 0.4 mm roller and 5 mN on
    # the seed's 2 mm one; the table judges a finished job with its own width, not the flag stored with it
    R = _example("seed002_roller")
    S = _example("seed_scale")
    m = {"phi_mean": 0.3, "Fz_max": 1.35e-3}
    assert not R.point_valid(m)                               # no width given: the gallery's 0.4 mm
    assert not R.point_valid(m, 0.4e-3) and R.point_valid(m, 2e-3)
    assert R.point_valid(dict(m, Fz_max=0.99e-3), 0.4e-3) and not R.point_valid(dict(m, Fz_max=5.01e-3), 2e-3)
    assert R.point_valid(dict(m, roller_width_m=2e-3), 0.4e-3)    # the run's own width comes first
    assert not R.point_valid(dict(m, Fz_max=1e-6, phi_mean=float("nan")), 2e-3)
    for k in range(2):
        _fake_002(S.job_dir(str(tmp_path), "002", "Vs40", k), 0.04, k, 0.50 + 0.02 * k, 0.05)
        _fake_002(S.job_dir(str(tmp_path), "002", "Vs160", k), 0.16, k, 0.40 + 0.02 * k, 0.08)
    for k, fz in ((0, 1.35e-3), (1, 6e-3)):                  # on the 2 mm roller: kept, left out
        p = S.job_dir(str(tmp_path), "002", "Vs160", k) + "/results.json"
        r = json.load(open(p))
        r["points"][0]["metrics"].update(Fz_max=fz, valid=False)
        json.dump(r, open(p, "w"))
    text = S.summary(str(tmp_path), ["002"])
    assert "| 160 | 0.43 | 0.400 (n=1) |" in text
    assert "Left out as blown up (roller force above the script's jam bound): 160 mm/s realisation 1 (max F_z 6000 µN)." in text


def _run_001(pd_box, profile, seed, D=90e-6, L=150 * 90e-6):
    """A stand-in for one finished run of seed001_blade at 4 D (what the table reads of it)."""
    x = list(np.linspace(0.15 * L, 0.85 * L, len(profile)))
    return {"params": {"gap_D": 4.0, "gap": 4.0 * D, "speed": 0.05, "seed": seed},
            "metrics": {"packing_density": pd_box, "mfr_abs": 1e-6, "repose_deg": 30.0},
            "n_particles": 29854, "wall_time_s": 7200.0,
            "pd_profile": {"x_m": x, "window_m": 0.1 * L, "pd": list(profile)}}


def test_seed001_table_gives_the_packing_density_along_the_bed_and_its_slope(tmp_path):
    S = _example("seed_scale")
    # window centres 22.5, 37.5, ..., 127.5 D; realisation k's profile rises linearly by (1 + k) 0.01 per
    # 100 D from 0.50 at 22.5 D: least-squares slopes exactly 0.01, 0.02, 0.03 per 100 D, mean 0.02,
    # SD 0.01, 95 % interval t(2) 0.01 / sqrt(3) = 4.303 * 0.005774 = 0.0248 per 100 D: not resolved
    xd = 22.5 + 15.0 * np.arange(8)
    res = {"gap4_v0.05": [{"scale": {"plate_length": 150 * 90e-6, "width": 10 * 90e-6},
                           "points": [{"runs": [_run_001(0.5, 0.5 + (1 + k) * 1e-4 * (xd - 22.5), k + 1)]}]}
                          for k in range(3)]}
    prof = S.profile_001(res, "gap4_v0.05")
    assert np.allclose(prof[0], xd, rtol=1e-12)
    assert np.allclose(prof[4], [1e-4, 2e-4, 3e-4], rtol=1e-9)
    assert prof[3] == 3
    # the last window: 0.5 + (1, 2, 3) 0.0105 -> mean 0.521, SD 0.0105
    assert prof[1][-1] == pytest.approx(0.521) and prof[2][-1] == pytest.approx(0.0105)
    text = S.table_001(res)
    assert ("least-squares slope +0.0200 per 100 D (95 % interval ± 0.0248, n = 3: not resolved from 0)"
            in text), text
    assert "22.5 D 0.500 ± 0.000, 37.5 D 0.503 ± 0.002," in text and "127.5 D 0.521 ± 0.011;" in text
    assert "| 4 | 0.05 | N(90, 18) µm, 36–162 | 0.500 ± 0.000 (n=3) |" in text and "| 150 D: 13.5 × 0.90 mm | 2.00 h |" in text
    assert "| 1.5 | 0.05 | N(90, 18) µm, 36–162 | — | — | — | — | 150 D | — |" in text   # not run: said, not invented
    assert "| 4 | 0.05 | N(90, 18) µm, 60–120 | — |" in text
    assert "| capping the PSD at 60–120 µm raises packing density (4 D, 0.05 m/s) | not run |" in text
    # the capped PSD against the normal one: PD 0.52, 0.53, 0.54 (mean 0.53, SD 0.01) against 0.5 (SD 0,
    # n = 3): Δ = +0.030, SE = 0.01 / sqrt(3) = 0.005774, Welch ν = n - 1 = 2, t 4.303: ± 0.0248, resolved;
    # MFR 1 mg/s at 0.05 against 20, 30, 40 mg/s at 0.16 m/s: Δ = +29 mg/s, SE 10 / sqrt(3) = 5.774 mg/s,
    # ν = 2: ± 4.303 * 5.774 = 24.8 mg/s, resolved
    capped = [{"scale": {}, "points": [{"runs": [dict(_run_001(0.52 + 0.01 * k, [0.5] * 8, k + 1))]}]} for k in range(3)]
    fast = [{"scale": {}, "points": [{"runs": [dict(_run_001(0.3, [0.3] * 8, k + 1),
                                                    metrics={"packing_density": 0.3, "mfr_abs": (2 + k) * 1e-5})]}]}
            for k in range(3)]
    text = S.table_001({**res, "gap4_v0.05_capped": capped, "gap4_v0.16": fast})
    assert ("| capping the PSD at 60–120 µm raises packing density (4 D, 0.05 m/s) | reproduced: Δ = +0.030 "
            "(95 % interval ± 0.025, n = 3 + 3) |") in text, text
    assert ("| mass flow rate rises with blade speed (0.05 → 0.16 m/s, 4 D) | reproduced: Δ = +29.0 mg/s "
            "(95 % interval ± 24.8 mg/s, n = 3 + 3) |") in text, text
    assert "| 1.0 ± 0.0 (n=3) | 30.0 ± 0.0 (n=3) |" in text      # MFR [mg/s] and repose [deg] columns
    assert "| angle of repose does not change with the gap (1.5 → 4 D, 0.05 m/s) | not run |" in text
    # the 0.16 m/s stand-ins have no repose angle: that row is not run, the level names the one point
    assert "| angle of repose does not change with blade speed (0.05 → 0.16 m/s, 4 D; §5.3.2: 23–25° at every point) | not run |" in text
    assert ("| angle of repose 23–25° (§5.3.2) | 1 point: 1 above (mean ± 95 % interval): "
            "4 D, 0.05 m/s: 30.0° ± 0.0 (above) |") in text, text
    # one realisation: the slope without an interval; a job without profiles adds no line
    one = {"gap4_v0.16": [res["gap4_v0.05"][0]]}
    assert "slope +0.0100 per 100 D (one realisation: scatter unknown)" in S.table_001(one)
    assert S.profile_001(one, "gap4_v0.05") is None
    assert S.profile_001({"gap4_v0.05": [{"points": [{"runs": [{"metrics": {}}]}]}]}, "gap4_v0.05") is None
    # the figure draws the profile beside the gap, speed and bed-length panels
    png = tmp_path / "seed001_seed_scale.png"
    S.figure_001(res, str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_seed001_repose_verdicts_are_equivalence_tests_at_the_seeds_spread():
    S = _example("seed_scale")
    assert S.AOR_MARGIN_001 == 2.0                    # the seed's 23–25° over its gaps and speeds
    # 24, 25, 26 (mean 25, SD 1) against 24.5 (SD 0, n = 3): Δ = -0.5, SE = 1 / sqrt(3) = 0.5774, Welch
    # ν = 2, t 4.303: ± 2.48; |Δ| + h = 2.98 > 2 and |Δ| < h: within the scatter
    lo, hi = (25.0, 1.0, 3), (24.5, 0.0, 3)
    assert S.same_verdict(lo, hi, 2.0, unit="°") == ("within the scatter of ±2°: Δ = -0.5° "
                                                     "(95 % interval ± 2.5°, n = 3 + 3)")
    # SD 0.1 at both ends, n = 10: SE = 0.04472, ν = 18, t(15-row) 2.131: ± 0.095; 0.5 + 0.095 < 2
    assert S.same_verdict((25.0, 0.1, 10), (24.5, 0.1, 10), 2.0, unit="°").startswith(
        "reproduced (inside ±2°): Δ = -0.5° (95 % interval ± 0.1°")
    # Δ = +8 with the same scatter: resolved and above the margin
    assert S.same_verdict((25.0, 1.0, 3), (33.0, 0.0, 3), 2.0, unit="°").startswith(
        "not reproduced (changes by more than ±2°): Δ = +8.0°")
    # one realisation at an end: only the size against the margin
    assert S.same_verdict((34.3, None, 1), (26.6, 1.7, 3), 2.0, unit="°") == (
        "outside ±2°: Δ = -7.7° (one realisation: scatter unknown)")
    assert S.same_verdict((0.0, None, 0), (26.6, 1.7, 3), 2.0) == "not run"
    # the level: mean 26.6, SD 1.7, n = 3: ± 4.303 * 1.7 / sqrt(3) = 4.22, 22.4–30.8 spans 25: not resolved;
    # 34.3 alone is above (no interval); the capped PSD's angle is not the seed's normal-PSD range: left out
    aor = {"gap4_v0.05": (34.3, None, 1), "gap4_v0.16": (26.6, 1.7, 3), "gap4_v0.05_capped": (24.0, None, 1)}
    assert S.aor_level_001(aor) == ("2 points: 1 not resolved, 1 above (mean ± 95 % interval): 4 D, 0.05 m/s: "
                                    "34.3° (above; one realisation); 4 D, 0.16 m/s: 26.6° ± 4.2 (not resolved)")
    # SD 0.5, n = 3 at 24: ± 4.303 * 0.5 / sqrt(3) = 1.24, 22.76–25.24 spans both edges: not resolved; SD
    # 0.2: ± 0.50, 23.5–24.5 lies inside; 20 ± 0.5 (SD 0.2) wholly below; one realisation at 24: inside
    aor = {"gap1.5_v0.05": (24.0, 0.5, 3), "gap2.5_v0.05": (24.0, 0.2, 3), "gap4_v0.05": (20.0, 0.2, 3),
           "gap4_v0.16": (24.0, None, 1)}
    assert S.aor_level_001(aor) == (
        "4 points: 2 inside, 1 not resolved, 1 below (mean ± 95 % interval): 1.5 D, 0.05 m/s: 24.0° ± 1.2 "
        "(not resolved); 2.5 D, 0.05 m/s: 24.0° ± 0.5 (inside); 4 D, 0.05 m/s: 20.0° ± 0.5 (below); "
        "4 D, 0.16 m/s: 24.0° (inside; one realisation)")
    assert S.aor_level_001({}) == "not run"
