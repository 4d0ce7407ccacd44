"""One argument-check format (taichidem.checks) and the reported messages it fixed: wrong array shapes at
Scene entry points, rigid-rigid pairs, the watertight warning of STL meshes, a mesh in the wrong units;
declared units (builder arguments, material and pair properties) are what the study files read."""
import inspect
import math
import warnings

import numpy as np
import pytest

import taichidem as td
from taichidem import checks
from taichidem.app import config
from taichidem.geometry import WallMesh, WallPlane, builders
from taichidem.materials import MATERIAL_PROPERTIES, PAIR_PROPERTIES, Material


def _mat(name="m", E=1e7):
    return Material(name, density=2500, youngs_modulus=E, poisson_ratio=0.3, restitution=0.5, friction=0.5)


# --- the format -------------------------------------------------------------------------------------------
def test_one_format():
    with pytest.raises(ValueError, match=r"^Thing: size=-1\.0 \[m\] must be > 0$"):
        checks.number("Thing", "size", -1, "m", lo=0, lo_open=True)
    with pytest.raises(ValueError, match=r"^Thing: e=1\.5 \[-\] must lie in \[0, 1\]$"):
        checks.number("Thing", "e", 1.5, "-", lo=0, hi=1)
    with pytest.raises(ValueError, match=r"^Thing: t=nan \[s\] must be finite$"):
        checks.number("Thing", "t", math.nan, "s")
    with pytest.raises(TypeError, match=r"^Thing: n='x' \[count\] must be an integer >= 1$"):
        checks.integer("Thing", "n", "x", lo=1)
    with pytest.raises(ValueError):                  # ArgumentTypeError is also a ValueError
        checks.integer("Thing", "n", 2.0)
    with pytest.raises(KeyError, match=r"mode='lamps' is not a known mode.*\(did you mean 'lammps'\?\)"):
        checks.name("Thing", "mode", "lamps", ("edem", "lammps"), what="mode")
    with pytest.raises(ValueError, match=r"^Thing: v=\[1\.0, 2\.0\] \[m/s\] must be 3 numbers"):
        checks.vector("Thing", "v", [1.0, 2.0], "m/s")
    assert checks.number("Thing", "x", "2.5", "m") == 2.5


def test_deprecated_alias_warns_and_forwards():
    def new_name(a, *, b=1):
        return a + b
    old = checks.deprecated_alias(new_name, "old_name")
    with pytest.warns(DeprecationWarning, match=r"old_name\(\) is deprecated; use new_name\(\)"):
        assert old(1, b=2) == 3


# --- Scene entry points -----------------------------------------------------------------------------------
def test_scene_shapes_are_named():
    sc = td.Scene(bounds=((0, 0, 0), (1, 1, 1)))
    x = np.full((5, 3), 0.5)
    with pytest.raises(ValueError, match=r"^Scene.add_particles: radii has shape \(3,\) \[m\]; must have shape "
                                         r"\(5,\) \(one per position, or one number for all; 5 positions\)$"):
        sc.add_particles(positions=x, radii=[0.1] * 3, material=_mat())
    with pytest.raises(ValueError, match=r"^Scene.add_particles: velocities has shape \(4, 3\) \[m/s\]; must "
                                         r"have shape \(5, 3\)"):
        sc.add_particles(positions=x, radii=0.1, material=_mat(), velocities=np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"^Scene.add_particles: angular_velocities has shape \(5, 2\) \[rad/s\]"):
        sc.add_particles(positions=x, radii=0.1, material=_mat(), angular_velocities=np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"^Scene.add_particles: radii\[1\]=-1\.0 \[m\] must be finite and > 0$"):
        sc.add_particles(positions=x[:2], radii=[0.1, -1.0], material=_mat())
    with pytest.raises(ValueError, match=r"^Scene: bounds lo=\(0, 0\) \[m\] must be 3 numbers"):
        td.Scene(bounds=((0, 0), (1, 1)))
    with pytest.raises(ValueError, match=r"^Scene: bounds=.* \[m\] must be \(lo, hi\), two 3-vectors$"):
        td.Scene(bounds=((0, 0, 0),))
    idx = sc.add_particles(positions=x, radii=0.1, material=_mat(), velocities=[1.0, 0.0, 0.0])
    assert len(idx) == 5 and np.all(sc.particle_arrays()["velocity"][:, 0] == 1.0)   # one (3,) for all


def test_rigid_rigid_pair_names_both_materials():
    sc = td.Scene(bounds=((0, 0, 0), (1, 1, 1)))
    sc.add_particles(positions=[[0.5, 0.5, 0.5]], radii=0.1, material=_mat("steel", math.inf))
    sc.add_wall(WallPlane(origin=[0, 0, 0], normal=[0, 0, 1]), material=_mat("tool", math.inf))
    with pytest.raises(ValueError) as e:
        td.models.hertz_mindlin()._tables(sc.pair_properties())
    msg = str(e.value)
    assert "NormalHertz needs effective_modulus for the pair ('steel', 'steel')" in msg
    assert "pair ('steel', 'tool'): effective_modulus is undefined: both materials are rigid" in msg
    assert "missing effective_modulus" not in msg


# --- meshes -----------------------------------------------------------------------------------------------
def test_watertight_warning_only_for_open_meshes(tmp_path):
    path = tmp_path / "blade.stl"
    builders.export_stl(builders.blade_mesh(thickness=0.5e-3, height=2e-3, width=1e-3), str(path), units="mm")
    with warnings.catch_warnings():
        warnings.simplefilter("error")                      # a closed STL: no warning at all
        WallMesh.from_stl(str(path), units="mm")
    V = np.array([[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0], [1e-3, 1e-3, 0]], float)
    with pytest.warns(UserWarning, match="not watertight"):
        WallMesh(V, [[0, 1, 2], [1, 3, 2]])


def test_mesh_in_wrong_units_warns(tmp_path):
    path = tmp_path / "plate.stl"
    builders.export_stl(builders.plate_mesh(length=4e-3, width=2e-3, thickness=0.5e-3), str(path), units="mm")
    sc = td.Scene(bounds=((0, 0, 0), (4e-3, 2e-3, 4e-3)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sc.add_wall(WallMesh.from_stl(str(path), units="mm"), material=_mat(), name="right")
    with pytest.warns(UserWarning, match=r"mesh 'plate' extent=4 \[m\] is 1e\+03 times the domain's largest side "
                                         r"\(0\.004 m\); it was read with units='m'"):
        sc.add_wall(WallMesh.from_stl(str(path), units="m"), material=_mat(), name="wrong")


# --- declared units ---------------------------------------------------------------------------------------
def test_builder_units_are_declared_for_every_argument():
    for b in config.BUILDERS:
        fn = config._builder(b)
        params = {p.name for p in inspect.signature(fn).parameters.values()
                  if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        # every argument has a declared dimension (a declared name the builder lacks is never read)
        assert params <= set(config.builder_units(b)), (b, params - set(config.builder_units(b)))
        for dim in config.builder_units(b).values():
            assert dim is None or dim == "count" or dim in config._SI


def test_a_docstring_edit_cannot_change_what_a_file_means(monkeypatch):
    before = {b: config.builder_units(b) for b in config.BUILDERS}
    # box_scene's docstring now says its size is in mm and its fill height dimensionless
    monkeypatch.setattr(config.box_scene, "__doc__", "size: (3,) box size [mm]\nfill_height: height [-]\n")
    assert {b: config.builder_units(b) for b in config.BUILDERS} == before
    assert config.builder_units("box")["size"] == "length"
    st = config.load_config({
        "materials": {"m": {"density": 2500, "youngs_modulus": "10 MPa", "poisson_ratio": 0.3, "restitution": 0.5,
                            "friction": 0.5}},
        "psd": {"type": "Monodisperse", "diameter": "40 um"},
        "scene": {"builder": "box", "size": ["0.2 mm", "0.2 mm", "0.3 mm"], "fill_height": "0.1 mm",
                  "material": "m"},
        "run": {"steps": 1}})
    assert st._builder_kw["size"] == [0.0002, 0.0002, 0.0003]
    with pytest.raises(config.ConfigError, match="explicit unit"):
        config.load_config({**st.raw, "scene": {**st.raw["scene"], "fill_height": 0.1}})


def test_config_schema_is_the_declarations():
    spec = config._material_spec()
    assert set(spec) == set(MATERIAL_PROPERTIES)
    for k, d in MATERIAL_PROPERTIES.items():
        f = spec[k]
        assert (f.lo, f.hi, f.lo_open, f.allow_inf) == (d.lo, d.hi, d.lo_open, d.allow_inf), k
    assert {k: f.dim for k, f in spec.items()} == {
        "density": "density", "youngs_modulus": "pressure", "poisson_ratio": "dimensionless",
        "restitution": "dimensionless", "friction": "dimensionless", "rolling_friction": "dimensionless",
        "twisting_friction": "dimensionless", "surface_energy": "surface_energy", "stiffness": "stiffness",
        "surface_tension": "stiffness", "contact_angle": "angle", "liquid_volume": "volume"}
    pspec = config._pair_spec()
    assert set(pspec) == set(PAIR_PROPERTIES)
    for k, p in PAIR_PROPERTIES.items():
        assert pspec[k].dim == config._dim_of(p.unit) and pspec[k].lo == p.lo and pspec[k].hi == p.hi, k
    # a material property and the pair property mixed from it share a unit
    for k in set(MATERIAL_PROPERTIES) & set(PAIR_PROPERTIES):
        assert MATERIAL_PROPERTIES[k].unit == PAIR_PROPERTIES[k].unit, k
