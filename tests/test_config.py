"""Study files: every example loads; strict validation (unknown keys, types, bounds, units) with messages
naming the key; overrides; the same study through the Python API and TOML gives identical snapshots."""
import glob
import os

import numpy as np
import pytest

import taichidem as td
from taichidem.app.config import ConfigError, box_scene, load_config, parse_override, parse_quantity
from taichidem.psd import Normal

EXAMPLES = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "examples", "configs", "*.toml")))
BOX = os.path.join(os.path.dirname(__file__), "..", "examples", "configs", "box_settle.toml")

SMALL = """
[study]
seed = 4
[materials.steel]
density = 7800
youngs_modulus = "0.1 GPa"
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
[psd]
type = "Normal"
mean = "40 um"
std = "5 um"
[model]
normal = "NormalHertz"
damping = "DampingRestitution"
tangential = { type = "TangentialMindlin", damping = true }
[scene]
builder = "box"
size = ["0.4 mm", "0.4 mm", "0.8 mm"]
fill_height = "0.3 mm"
volume_fraction = 0.3
material = "steel"
gravity = [0.0, 0.0, -5e4]
[run]
steps = 60
"""


def test_examples_load():
    assert len(EXAMPLES) >= 2
    for p in EXAMPLES:
        try:
            st = load_config(p)
        except ConfigError as e:
            if "not available" in str(e):   # blade/roller builders need taichidem.spreading
                pytest.skip(str(e))
            raise
        assert st.config["scene"]["builder"]
        assert st.model is not None and st.materials


@pytest.mark.parametrize("override, key, words", [
    ({"materials.steel.densty": 7800}, "materials.steel.densty", "did you mean 'density'"),
    ({"scene.fill_hieght": "1 mm"}, "scene.fill_hieght", "did you mean 'fill_height'"),
    ({"run.stepz": 3}, "run.stepz", "did you mean 'steps'"),
    ({"outptu": {}}, "outptu", "did you mean 'output'"),
    ({"model.tangential": {"type": "TangentialMindlin", "dampnig": True}}, "model.tangential.dampnig", "damping"),
    ({"materials.steel.density": "heavy"}, "materials.steel.density", "density"),
    ({"materials.steel.friction": True}, "materials.steel.friction", "boolean"),
    ({"run.steps": 1.5}, "run.steps", "integer"),
    ({"output.hdf5": {"contacts": "yes"}}, "output.hdf5.contacts", "true or false"),
    ({"materials.steel.youngs_modulus": -1.0}, "materials.steel.youngs_modulus", "must be > 0"),
    ({"materials.steel.youngs_modulus": "-3 GPa"}, "materials.steel.youngs_modulus", "must be > 0"),
    ({"psd.mean": 40}, "psd.mean", "needs an explicit unit"),
    ({"scene.fill_height": 0.5}, "scene.fill_height", "needs an explicit unit"),
    ({"scene.size": ["1 kg", "1 mm", "1 mm"]}, "scene.size[0]", "not a length unit"),
    ({"materials.steel.density": "7.8 GPa"}, "materials.steel.density", "not a density unit"),
    ({"model.normal": "NormalHertzz"}, "model.normal.type", "did you mean 'NormalHertz'"),
    ({"scene.builder": "blader"}, "scene.builder", "did you mean 'blade'"),
    ({"psd.type": "LogNormall"}, "psd.type", "did you mean 'LogNormal'"),
    ({"metrics.observables": ["max_sped"]}, "metrics.observables", "did you mean 'max_speed'"),
])
def test_invalid_configs_name_the_key(override, key, words):
    with pytest.raises(ConfigError) as e:
        load_config(BOX, override)
    msg = str(e.value)
    assert key in msg and words in msg, msg


def test_units_and_overrides():
    assert parse_quantity("50 um", "length") == pytest.approx(50e-6)
    assert parse_quantity("7.8 g/cm3", "density") == pytest.approx(7800)
    assert parse_quantity("200 GPa", "pressure") == pytest.approx(2e11)
    assert parse_quantity(30, "angle") == 30.0
    assert parse_quantity("60 rpm", "angular_velocity") == pytest.approx(2 * np.pi)
    with pytest.raises(ConfigError, match="explicit unit"):
        parse_quantity("50", "length", "x")
    assert parse_override("run.steps=10") == ("run.steps", 10)
    assert parse_override('psd.mean="30 um"') == ("psd.mean", "30 um")
    assert parse_override("study.name=abc") == ("study.name", "abc")
    st = load_config(BOX, {"psd.mean": "30 um", "run.steps": 10, "materials.steel.density": "7.9 g/cm3"})
    assert st.psd.mean == pytest.approx(30e-6) and st.config["run"]["steps"] == 10
    assert st.materials["steel"].density == pytest.approx(7900)
    with pytest.raises(ConfigError, match="run: give exactly one"):
        load_config(BOX, {"run.duration": "1 ms"})


@pytest.mark.slow
def test_api_and_toml_give_identical_snapshots(tmp_path, f64):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    study = load_config(path)
    sim_toml = study.build()
    sim_toml.run(study.steps)
    a = sim_toml.snapshot(contacts=True)

    steel = td.Material("steel", density=7800, youngs_modulus=0.1e9, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    scene = box_scene(size=[0.4e-3, 0.4e-3, 0.8e-3], fill_height=0.3e-3, material=steel, psd=Normal(40e-6, 5e-6),
                      volume_fraction=0.3, seed=4, gravity=(0.0, 0.0, -5e4))
    model = td.models.ContactModel(normal=td.models.NormalHertz(), damping=td.models.DampingRestitution(),
                                   tangential=td.models.TangentialMindlin(damping=True))
    sim_api = td.Simulation(scene, model)
    sim_api.run(60)
    b = sim_api.snapshot(contacts=True)
    assert sim_api.dt == sim_toml.dt
    for k in ("id", "position", "velocity", "angular_velocity", "force", "radius", "contact_pairs", "contact_overlap"):
        assert np.array_equal(a[k], b[k]), k


def test_discrete_psd_in_toml(tmp_path):
    """A `[psd]` table of type Discrete: diameters with units, mass fractions, the basis required."""
    disc = SMALL.replace('type = "Normal"\nmean = "40 um"\nstd = "5 um"',
                         'type = "Discrete"\ndiameters = ["20 um", "40 um"]\nfractions = [0.3, 0.7]\nbasis = "mass"')
    path = tmp_path / "disc.toml"
    path.write_text(disc)
    st = load_config(path)
    assert type(st.psd).__name__ == "Discrete"
    np.testing.assert_allclose(st.psd.diameters, [20e-6, 40e-6], rtol=1e-15)
    # number fractions n_i ∝ w_i / d_i³: 0.3/8 : 0.7/64 = 2.4 : 0.7, i.e. exactly 24/31 and 7/31
    np.testing.assert_allclose(st.psd.number_fractions, [24 / 31, 7 / 31], rtol=1e-12)
    path.write_text(disc.replace('basis = "mass"\n', ""))
    with pytest.raises(ConfigError, match="psd.basis"):
        load_config(path)
    path.write_text(disc.replace("[0.3, 0.7]", "[0.3, 1.7]"))
    with pytest.raises(ConfigError, match="psd.fractions"):
        load_config(path)
