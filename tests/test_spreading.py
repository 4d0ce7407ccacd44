"""Spreading workflow: blade and roller runs, layers, particle accounting, bad input."""
import math

import numpy as np
import pytest

import taichidem as td
from taichidem import psd
from taichidem.spreading import blade_study, roller_study

# softened powder (E = 0.21 GPa) keeps these smoke runs to seconds; the physics tests use real moduli
POWDER = td.Material("powder", density=7980.0, youngs_modulus=2.1e8, poisson_ratio=0.3, restitution=0.4,
                     friction=0.5)
PSD = psd.TruncatedNormal(50e-6, 6e-6, 40e-6, 65e-6)
SMALL = dict(plate_length=0.6e-3, width=0.2e-3, heap_length=0.5e-3, heap_height=0.45e-3, heap_fraction=0.3)


def test_blade_run_forms_layer_and_conserves_particles():
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.15, **SMALL)
    res = st.run(settle_time=4e-3)
    m = res.metrics
    sim = st.sim
    assert m["n_on_plate"] >= 5
    # a layer, not a few stray grains: at gap/D ≈ 2.2 and 0.15 m/s the seeds report sparse layers
    # (seed 002: φ̄ = 0.15 at a 50 µm layer of 48 µm powder), so ask for more than 0.05
    assert m["phi_mean"] > 0.05
    # inserted = on the bed + in the heap + anywhere else in the domain + removed
    assert st.n_inserted == sim.n_particles + sim.n_removed
    assert sum(len(r["ids"]) for r in sim.removed) == sim.n_removed
    # the blade ended beyond the plate
    assert sim.wall_pose("blade")["t"][0] > st.plate_length - st.recoater_start


def test_roller_moves_as_prescribed_and_drags_powder_forward():
    omega = -2 * math.pi * 200 / 60
    st = roller_study(material=POWDER, psd=PSD, gap=110e-6, roller_speed=0.15, roller_diameter=1e-3,
                      angular_velocity=omega, **SMALL)
    sim = st.build(td.models.hertz_mindlin())
    # the roller parks clear of the heap: settling loses no powder (a roller parked inside the heap's
    # back ejected a fifth of it)
    assert sim.snapshot()["position"][:, 0].min() - PSD.support()[1] / 2 > st.motion.center[0] + 0.5e-3
    st.settle(max_time=3e-3)
    assert sim.n_removed == 0
    st.open_gate()                       # the heap's gate is taken out when the stroke starts
    t0 = sim.time
    s0 = sim.snapshot()
    x0 = dict(zip(s0["id"].tolist(), s0["position"][:, 0]))
    st.motion.add_stroke(start=t0, duration=2e-3, velocity=[0.15, 0, 0], spin=omega)
    sim.run(until=t0 + 2e-3)
    pose = sim.wall_pose("roller")
    # translation of the axis and rotation angle after 2 ms
    R = pose["R"]
    ang = math.atan2(R[0, 2], R[0, 0])
    tau = min(sim.time - t0, 2e-3)           # the stroke ends at t0 + 2 ms; sim.time is on the dt grid
    assert ang == pytest.approx(omega * tau, rel=1e-9)
    c = R @ np.array(st.motion.center) + pose["t"]
    assert c[0] - st.motion.center[0] == pytest.approx(0.15 * tau, rel=1e-9)
    s1 = sim.snapshot()
    moved = np.array([x - x0[i] for i, x in zip(s1["id"].tolist(), s1["position"][:, 0]) if i in x0])
    # powder pushed by the roller moves forward (+x) on average (removed ones fell off ahead of it)
    assert len(moved) > 0 and moved.mean() > 0


# a heap lower than the blade stays in front of it: the return finds no powder on or behind the blade
@pytest.mark.filterwarnings("error:SpreadingStudy. (at the end|before)")
def test_two_layers_platform_moves_by_layer_thickness():
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.15, layers=2, layer_thickness=60e-6,
                     **SMALL)
    res = st.run(settle_time=3e-3)
    sim = st.sim
    assert sim.wall_pose("platform")["t"][2] == pytest.approx(-60e-6, rel=1e-9)
    l1, l2 = res.layers
    assert l2["n_inserted"] > l1["n_inserted"]            # re-dosed
    assert st.n_inserted == sim.n_particles + sim.n_removed
    # the second layer lands on the first: after pass 2 the plate holds powder of the second dose
    # (ids ≥ the first heap's count), and powder stands above the first layer's band (platform top
    # now at −60 µm: the second pass leaves powder up to the blade edge, 110 µm above the old plate
    # level). A sparse layer may lose some of its first-pass grains to the second heap, so the count
    # on the plate alone is no test.
    s = sim.snapshot()
    x, r = s["position"], s["radius"]
    on = (x[:, 0] >= 0) & (x[:, 0] <= st.plate_length)
    new = on & (s["id"] >= l1["n_inserted"])
    assert new.any()
    # and nothing sank into the lowered platform (top at −60 µm) by more than a contact overlap
    assert (x[on, 2] - r[on]).min() > -60e-6 - 0.01 * r.min()


def test_powder_on_top_of_or_behind_the_blade_is_reported_before_the_return():
    # seed 000 at seed scale: a 1.2 mm heap climbed over the default 1 mm blade, and the return at
    # 10 x the spreading speed threw the grains on its top over the layer
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.15, **SMALL)
    sim = st.build(td.models.hertz_mindlin())
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        st._warn_powder_over_blade()                       # the heap ahead of the blade: nothing to say
    b = next(w.wall for w in st.scene.walls if w.name == "blade")
    xc = 0.5 * (b.lo[0] + b.hi[0])
    sim.insert_particles(positions=[[xc, 0.0, b.hi[2] + 25e-6],            # resting on the top face
                                    [b.lo[0] - 40e-6, 0.05e-3, b.lo[2] + 0.4e-3]],   # behind, 0.4 mm up
                         radii=25e-6, material=POWDER)
    with pytest.warns(UserWarning, match=r"1 grain\(s\) lie on the blade's top and 1 behind it above its "
                                         r"lower edge: the pushed heap climbed over a 1 mm high blade"):
        st._warn_powder_over_blade()
    # before a stroke: the heap (0.45 mm high) is below the 1 mm blade's top, then a grain is put 0.2 mm
    # above that top, just ahead of the blade's face
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        st._warn_heap_above_blade()
    sim.insert_particles(positions=[[b.hi[0] + 0.1e-3, -0.05e-3, b.hi[2] + 0.2e-3 - 25e-6]], radii=25e-6,
                         material=POWDER)
    with pytest.warns(UserWarning, match=r"heap ahead of the blade stands 0.2 mm above its top"):
        st._warn_heap_above_blade()


@pytest.mark.parametrize("kw,match", [(dict(gap=30e-6), "gap"), (dict(layer_thickness=0.0), "layer_thickness"),
                                      (dict(blade_speed=-0.1), "speed"), (dict(width=-1e-3), "width"),
                                      (dict(overtravel=0.1e-3), "overtravel=0.0001 m must be >= blade_thickness"),
                                      (dict(overtravel=-1.0), r"overtravel=-1.0 \[m\]")])
def test_bad_inputs(kw, match):
    args = dict(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.1, **SMALL)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        blade_study(**args)


def test_insert_outside_capacity_or_material_errors():
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.1, **SMALL)
    sim = st.build(td.models.hertz_mindlin(), reserve=2)
    other = POWDER.replace(name="other")
    with pytest.raises(ValueError, match="material"):
        sim.insert_particles(positions=[[0, 0, 1e-4]], radii=25e-6, material=other)
    with pytest.raises(ValueError, match="capacity"):
        sim.insert_particles(positions=np.zeros((5, 3)), radii=25e-6, material=POWDER)


def test_gate_holds_the_heap_until_the_stroke():
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.15, **SMALL)
    sim = st.build(td.models.hertz_mindlin())
    st.settle(max_time=3e-3)
    s = sim.snapshot()
    # the gate's face is at x = 0: no sphere may reach beyond it by more than a (tiny, < 1 % R) overlap
    assert (s["position"][:, 0] + s["radius"]).max() < 0.01 * s["radius"].min()
    gz = sim.wall_pose("gate")["t"][2]
    assert gz == 0.0
    st.open_gate()
    sim.run(steps=1)
    # taken out by a pure jump: displaced, no velocity
    pose = sim.wall_pose("gate")
    assert pose["t"][2] == pytest.approx(st.gate["open_dz"], rel=1e-12)
    assert np.all(pose["v"] == 0.0)


def test_roller_feed_piston_rises_by_the_dose_and_feeds_the_plate():
    st = roller_study(material=POWDER, psd=PSD, gap=110e-6, roller_speed=0.15, roller_diameter=1e-3,
                      feed="piston", plate_length=0.4e-3, width=0.2e-3, heap_length=0.4e-3, dose_factor=1.5)
    # dose = dose_factor × gap × plate length / pocket length; the pocket holds 2.2 doses + 4 d_max
    assert st.piston["rises"][0] == pytest.approx(1.5 * 110e-6 * 0.4e-3 / 0.4e-3, rel=1e-12)
    assert st.piston["depth"] == pytest.approx(2.2 * st.piston["rises"][0] + 4 * 65e-6, rel=1e-12)
    sim = st.build(td.models.hertz_mindlin())
    st.settle(max_time=10e-3)           # the loose fill (φ 0.3) needs ≈ 8 ms to fall to φ ≈ 0.6
    n0 = sim.n_particles
    st.raise_piston(0)
    z = sim.wall_pose("piston")["t"][2]
    # the piston moved up by the dose plus the lift that brings the settled surface to the plate level
    assert z == pytest.approx(st.piston["raised"], rel=1e-9) and z >= st.piston["rises"][0] * (1 - 1e-9)
    s = sim.snapshot()
    top = np.percentile(s["position"][:, 2] + s["radius"], 95)
    assert top > 0.0                    # powder now stands above the plate level, ready for the roller
    assert sim.n_particles + sim.n_removed == n0


def test_gap_below_the_largest_particle_warns_of_jamming():
    # PSD 40–65 µm: a 60 µm gap passes the smallest particles but can jam the largest
    with pytest.warns(UserWarning, match="jam"):
        blade_study(material=POWDER, psd=PSD, gap=60e-6, blade_speed=0.1, **SMALL)


def test_unbounded_psd_gives_a_finite_domain():
    # psd.Normal has no upper bound: the domain ends at its 1 − 1e-6 quantile beyond the plate
    st = blade_study(material=POWDER, psd=psd.Normal(50e-6, 5e-6), gap=110e-6, blade_speed=0.1, **SMALL)
    hi = st.scene.hi
    assert np.all(np.isfinite(hi))
    assert hi[0] == pytest.approx(SMALL["plate_length"] + 2 * psd.Normal(50e-6, 5e-6).ppf(1 - 1e-6), rel=1e-12)


def test_bed_metrics_empty_bed_and_fixed_spheres_excluded():
    from taichidem.spreading import _free_only, bed_metrics
    empty = {"position": np.zeros((0, 3)), "radius": np.zeros(0)}
    m = bed_metrics(empty, x_range=(0, 1e-3), width=1e-4, layer_top=1e-4)
    assert m["phi_mean"] == 0.0 and m["packing_density"] == 0.0
    # one free sphere fully inside the measuring box and one fixed substrate sphere: only the free counts
    r = 20e-6
    snap = {"position": np.array([[0.5e-3, 0.0, 50e-6], [0.2e-3, 0.0, 50e-6]]), "radius": np.array([r, r]),
            "fixed": np.array([False, True]), "contact_pairs": np.array([[0, 1]]),
            "contact_touching": np.array([True])}
    free = _free_only(snap)
    assert len(free["radius"]) == 1 and len(free["contact_pairs"]) == 0
    m = bed_metrics(free, x_range=(0, 1e-3), width=1e-4, layer_top=1e-4)
    vol = 1e-3 * 1e-4 * 1e-4
    assert m["packing_density"] == pytest.approx(4 / 3 * math.pi * r ** 3 / vol, rel=1e-12)


def test_study_state_dict_restores_the_schedule():
    st = blade_study(material=POWDER, psd=PSD, gap=110e-6, blade_speed=0.1, **SMALL)
    st.motion.add_stroke(start=0.0, duration=1e-3, velocity=[0.1, 0, 0])
    state = st.state_dict()                      # not built yet: schedule only
    assert state["sim"] is None
    st.motion.add_stroke(start=2e-3, duration=1e-3, velocity=[-0.1, 0, 0])
    st.gate["motion"].add_jump(time=1e-3, displacement=[0, 0, 1e-3])
    st._gate_open, st.gate["offset"] = True, 1e-3
    st.load_state_dict(state)
    assert len(st.motion.strokes) == 1 and st.gate["motion"].jumps == [] and not st._gate_open
    assert "offset" not in st.gate
    # the restored motion gives the poses of the saved schedule
    assert st.motion.pose(5e-3).t[0] == pytest.approx(0.1 * 1e-3, rel=1e-12)


def test_bed_metrics_layer_height_and_fraction_below_the_surface_are_exact():
    # a simple-cubic bed two spheres high in a gap four diameters high: the nominal fraction is
    # (π/6)·(2D/4D) = π/12, the deposited layer is 2D high and π/6 dense. 80 surface columns of
    # one diameter each hold one sphere column at their centre, so every column's top is at 2D.
    from taichidem.spreading import bed_metrics
    D = 50e-6
    W = 2 * D
    ix, iy, iz = np.meshgrid(np.arange(80), np.arange(2), np.arange(2), indexing="ij")
    x = np.stack([(ix.ravel() + 0.5) * D, -0.5 * W + (iy.ravel() + 0.5) * D, (iz.ravel() + 0.5) * D], axis=1)
    r = np.full(len(x), 0.5 * D)
    m = bed_metrics({"position": x, "radius": r}, x_range=(0.0, 80 * D), width=W, layer_top=4 * D,
                    cells_x=20, periodic_y=W)
    assert m["phi_mean"] == pytest.approx(math.pi / 12, rel=1e-12)
    assert m["layer_height"] == pytest.approx(2 * D, rel=1e-12)
    assert m["phi_below_surface"] == pytest.approx(math.pi / 6, rel=1e-12)


def test_demo_smoke_size_leaves_a_layer(tmp_path):
    from taichidem.spreading import run_demo
    lines = []
    m = run_demo(str(tmp_path / "demo"), smoke=True, echo=lines.append)
    d_mean = 60e-6
    # a layer, not scattered grains (the former demo left φ̄ = 0.066 and a coordination number of 0):
    # more than one grain thick; its grains touching each other (scattered grains on a plate have
    # Z ≈ 0, a connected bed more than one contact per grain); and more solid than a full monolayer
    # can hold over the 5 D gap: a dense monolayer (area fraction ≈ 0.8 of discs of diameter D, i.e.
    # 0.8 · 2/3 = 0.53 of its own height D) gives a nominal φ̄ of 0.53 · D / 5 D ≈ 0.11 at most
    assert m["layer_height"] > 1.5 * d_mean
    assert m["coordination"] > 1.0
    assert m["phi_mean"] > 0.15
    assert m["n_on_plate"] >= 60
    assert m["n_inserted"] == m["n_particles"] + m["n_removed"]
    assert (tmp_path / "demo" / "metrics.json").exists()
    text = "\n".join(lines)
    assert "phi_mean" in text and "metrics.json" in text
    # lengths are printed with their unit
    assert any(ln.split("=")[0].strip() == "layer_height" and ln.rstrip().endswith(" m") for ln in lines), text


def test_scene_names_are_deprecated_aliases_of_the_study_builders():
    """blade_scene / roller_scene return a SpreadingStudy, as blade_study / roller_study do, and warn."""
    from taichidem import spreading
    for old, new, kw in (("blade_scene", "blade_study", {"blade_speed": 0.1}),
                         ("roller_scene", "roller_study", {"roller_speed": 0.1, "roller_diameter": 1e-3})):
        with pytest.warns(DeprecationWarning, match=f"{old} is deprecated.*{new}"):
            st = getattr(spreading, old)(material=POWDER, psd=PSD, gap=110e-6, **kw, **SMALL)
        assert isinstance(st, spreading.SpreadingStudy)
        ref = getattr(spreading, new)(material=POWDER, psd=PSD, gap=110e-6, **kw, **SMALL)
        # the same builder: the same heap, bit for bit
        np.testing.assert_array_equal(st.scene.particle_arrays()["position"], ref.scene.particle_arrays()["position"])
        assert [w.name for w in st.scene.walls] == [w.name for w in ref.scene.walls]
