"""Study files: TOML configs validated strictly, turned into a Simulation with its outputs.

``load_config(path, overrides={"run.steps": 100})`` returns a :class:`Study`; ``study.build()`` returns
the :class:`~taichidem.Simulation` with the configured outputs attached (``study.operations``).

Rules
-----
* Unknown keys are errors (with a "did you mean" suggestion); wrong types are errors naming the key.
* Units: every value is SI. A number may be given bare in the unit of the table below, or as a string
  with an explicit unit, ``"50 um"``, ``"7.8 g/cm3"``, ``"200 GPa"``, ``"1 ms"``. **Lengths and times
  need an explicit unit** (``diameter = 50`` is an error: 50 m or 50 µm?), as do builder keyword
  arguments declared as lengths or times in :data:`BUILDER_UNITS` (the declared dimension of every
  builder argument; docstrings play no part in what a file means).

==================  ============  =================================================
quantity            bare number   accepted unit strings
==================  ============  =================================================
length              (unit req.)   m, cm, mm, um, µm, nm
time                (unit req.)   s, ms, us, µs, ns
density             kg/m3         kg/m3, kg/m^3, g/cm3
pressure / modulus  Pa            Pa, kPa, MPa, GPa
velocity            m/s           m/s, mm/s, um/s
acceleration        m/s2          m/s2, m/s^2
angular velocity    rad/s         rad/s, rpm, deg/s
angle               rad           rad, deg
surface energy      J/m2          J/m2, J/m^2, mJ/m2
stiffness, tension  N/m           N/m, mN/m
volume              m3            m3, m^3, mm3, um3, pl, nl
==================  ============  =================================================

Sections
--------
``[study]`` name, seed (int).  ``[runtime]`` arch, precision ("f32"/"f64"), cpu_threads.
``[materials.<name>]`` the fields of :class:`~taichidem.Material`.  ``[[pairs]]`` a, b and pair
overrides (``Scene.set_pair``).  ``[psd]`` ``type`` = Monodisperse | Normal | TruncatedNormal |
LogNormal | FromPercentiles | Tabulated and that class's arguments (diameters with units).
``[model]`` slots normal, damping, tangential, rolling, twisting, cohesion: the ``name`` of a registered
term of that slot (``taichidem.models.registered_terms(slot)``) or ``{type = "...", <keyword options>}``
(cohesion: also a list).
``[scene]`` ``builder`` = "box" | "blade" | "roller" and the builder's keyword arguments (checked
against its signature: :func:`box_scene`, ``taichidem.spreading.blade_scene`` / ``roller_scene``); a
string naming a material becomes that :class:`Material`; ``psd`` defaults to the ``[psd]`` table.
``[simulation]`` dt ("auto" or a time), dt_fraction, skin, capacity, reserve, max_radius, impact_velocity,
guards (a mode "error"/"warn"/"off" for every run guard, or a table such as ``{ speed = "warn", start =
"relax" }``: ``taichidem.guards``).
``[run]`` steps or duration.  ``[output.hdf5]`` path, every_steps | every_time, precision, contacts,
compression, initial.  ``[output.checkpoint]`` directory, every_steps, keep, format ("h5"/"npz").
``[output] view = true`` or ``[output.view]`` enabled, host, port, every_steps, max_fps, allow_remote: the
live browser viewer of ``taichidem run`` (as ``--view``).
``[metrics]`` observables: names from :data:`OBSERVABLES` recorded in the HDF5 file.
"""
from __future__ import annotations

import copy
import decimal
import difflib
import inspect
import math
import os
import re

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

import numpy as np

__all__ = ["load_config", "Study", "ConfigError", "box_scene", "parse_quantity", "OBSERVABLES", "BUILDERS"]


class ConfigError(ValueError):
    """A study file is invalid; the message names the offending key (``section.key``)."""


# ---------------------------------------------------------------------------------------------- units
_UNITS = {
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6, "nm": 1e-9},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6, "ns": 1e-9},
    "density": {"kg/m3": 1.0, "kg/m^3": 1.0, "g/cm3": 1e3, "g/cm^3": 1e3},
    "pressure": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "GPa": 1e9},
    "velocity": {"m/s": 1.0, "mm/s": 1e-3, "um/s": 1e-6},
    "acceleration": {"m/s2": 1.0, "m/s^2": 1.0},
    "angular_velocity": {"rad/s": 1.0, "rpm": 2 * math.pi / 60, "deg/s": math.pi / 180},
    "angle": {"rad": 1.0, "deg": math.pi / 180},
    "surface_energy": {"J/m2": 1.0, "J/m^2": 1.0, "mJ/m2": 1e-3},
    "stiffness": {"N/m": 1.0, "mN/m": 1e-3},
    "volume": {"m3": 1.0, "m^3": 1.0, "mm3": 1e-9, "um3": 1e-18, "pl": 1e-15, "nl": 1e-12},
    "force": {"N": 1.0, "mN": 1e-3, "uN": 1e-6},
    "dimensionless": {"": 1.0, "-": 1.0},
}
_NEEDS_UNIT = {"length", "time"}
_SI = {"length": "m", "time": "s", "density": "kg/m3", "pressure": "Pa", "velocity": "m/s", "acceleration": "m/s2",
       "angular_velocity": "rad/s", "angle": "rad", "surface_energy": "J/m2", "stiffness": "N/m", "volume": "m3",
       "force": "N", "dimensionless": "-"}
_UNIT_TO_DIM = {u: d for d, tab in _UNITS.items() for u in tab if u}
_QRE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf)\s*([^\d\s].*?)?\s*$")


def parse_quantity(value, dim: str, key: str = "value") -> float:
    """SI value of ``value`` (a number or a ``"<number> <unit>"`` string) of dimension ``dim``."""
    if isinstance(value, bool):
        raise ConfigError(f"{key}: expected a {dim} [{_SI[dim]}], got the boolean {value!r}")
    if isinstance(value, (int, float)):
        if dim in _NEEDS_UNIT:
            raise ConfigError(f"{key}: a {dim} needs an explicit unit, e.g. \"{value} {'um' if dim == 'length' else 'ms'}\""
                              f" (units: {', '.join(_UNITS[dim])})")
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(f"{key}: expected a {dim} [{_SI[dim]}] (number or \"<number> <unit>\"), got {value!r}")
    m = _QRE.match(value)
    if not m:
        raise ConfigError(f"{key}: cannot read {value!r} as a {dim} (e.g. \"1.5 {_SI[dim]}\")")
    num, unit = float(m.group(1)), (m.group(2) or "").strip()
    tab = _UNITS[dim]
    if unit not in tab:
        if not unit and dim in _NEEDS_UNIT:
            raise ConfigError(f"{key}: a {dim} needs an explicit unit, e.g. \"{value} {'um' if dim == 'length' else 'ms'}\"")
        near = difflib.get_close_matches(unit, list(tab), n=1)
        other = _UNIT_TO_DIM.get(unit)
        why = f" ({unit!r} is a {other})" if other else (f" (did you mean {near[0]!r}?)" if near else "")
        raise ConfigError(f"{key}: unit {unit!r} is not a {dim} unit{why}; use one of {[u for u in tab if u]}")
    fac = tab[unit]
    e = round(math.log10(fac))
    if 10.0 ** e == fac and m.group(1).lstrip("+-") != "inf":
        # decimal scaling, so that "40 um" is exactly the float 40e-6 (not 40 * 1e-6)
        return float(decimal.Decimal(m.group(1)).scaleb(e))
    return num * fac


# ---------------------------------------------------------------------------------------------- schema
_MISSING = object()


class F:
    """One config key: kind (float/int/bool/str/vec3/floats/any), dimension, default, bounds, choices."""

    def __init__(self, kind, dim="dimensionless", *, default=_MISSING, lo=None, lo_open=False, hi=None,
                 choices=None, allow_inf=False, doc=""):
        self.kind, self.dim, self.default, self.lo, self.lo_open, self.hi = kind, dim, default, lo, lo_open, hi
        self.choices, self.allow_inf, self.doc = choices, allow_inf, doc

    @property
    def required(self):
        return self.default is _MISSING

    def convert(self, value, key):
        k = self.kind
        if k == "any":
            return value
        if k == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{key}: expected true or false, got {value!r}")
            return value
        if k == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{key}: expected an integer, got {value!r}")
            self._bounds(value, key)
            return int(value)
        if k == "str":
            if not isinstance(value, str):
                raise ConfigError(f"{key}: expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                near = difflib.get_close_matches(value, self.choices, n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise ConfigError(f"{key}: {value!r} is not one of {list(self.choices)}{hint}")
            return value
        if k == "float":
            v = parse_quantity(value, self.dim, key)
            if math.isnan(v) or (math.isinf(v) and not self.allow_inf):
                raise ConfigError(f"{key}: {value!r} must be finite")
            self._bounds(v, key)
            return v
        if k in ("vec3", "floats"):
            if not isinstance(value, list) or (k == "vec3" and len(value) != 3):
                raise ConfigError(f"{key}: expected a list of {'3 ' if k == 'vec3' else ''}values [{_SI[self.dim]}],"
                                  f" got {value!r}")
            return [F("float", self.dim, lo=self.lo, lo_open=self.lo_open, hi=self.hi,
                      allow_inf=self.allow_inf).convert(v, f"{key}[{i}]") for i, v in enumerate(value)]
        if k == "bools3":
            if not (isinstance(value, list) and len(value) == 3 and all(isinstance(b, bool) for b in value)):
                raise ConfigError(f"{key}: expected three booleans, got {value!r}")
            return list(value)
        raise AssertionError(k)

    def _bounds(self, v, key):
        u = f" [{_SI[self.dim]}]" if self.dim != "dimensionless" else ""
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            raise ConfigError(f"{key}: {v}{u} must be {'>' if self.lo_open else '>='} {self.lo}")
        if self.hi is not None and v > self.hi:
            raise ConfigError(f"{key}: {v}{u} must be <= {self.hi}")


def _check_table(table, spec: dict, where: str, *, extra_ok=False) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {table!r}")
    out = {}
    for key in table:
        if key not in spec and not extra_ok:
            near = difflib.get_close_matches(key, list(spec), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"{where}.{key}: unknown key{hint}; known keys: {sorted(spec)}")
    for key, f in spec.items():
        if key in table:
            out[key] = f.convert(table[key], f"{where}.{key}")
        elif f.required:
            raise ConfigError(f"{where}.{key}: required key is missing")
        elif f.default is not None:
            out[key] = copy.deepcopy(f.default)
        else:
            out[key] = None
    return out


def _dim_of(unit: str) -> str:
    """Config dimension of a declared SI unit string (``"Pa"`` -> pressure, ``"-"`` -> dimensionless)."""
    if unit in ("-", ""):
        return "dimensionless"
    u = unit.replace("^", "")
    dim = _UNIT_TO_DIM.get(unit) or _UNIT_TO_DIM.get(u)
    if dim is None:
        raise KeyError(f"app.config: declared unit {unit!r} has no dimension in the unit table")
    return dim


def _material_spec() -> dict:
    """Schema of ``[materials.<name>]`` from the declared material properties (units, bounds, defaults)."""
    import dataclasses
    from ...materials import MATERIAL_PROPERTIES, Material
    defaults = {f.name: f.default for f in dataclasses.fields(Material)}
    out = {}
    for k, d in MATERIAL_PROPERTIES.items():
        dflt = defaults[k] if defaults[k] is not dataclasses.MISSING else _MISSING
        out[k] = F("float", _dim_of(d.unit), lo=d.lo, lo_open=d.lo_open, hi=d.hi, allow_inf=d.allow_inf, default=dflt)
    return out


def _pair_spec() -> dict:
    """Schema of the pair overrides of ``[[pairs]]`` from the declared pair properties."""
    from ...materials import PAIR_PROPERTIES
    return {k: F("float", _dim_of(p.unit), default=None, lo=p.lo, lo_open=p.lo_open, hi=p.hi)
            for k, p in PAIR_PROPERTIES.items()}

_PSD_LENGTHS = {"diameter", "mean", "std", "lo", "hi", "median", "d10", "d50", "d90"}
_SECTIONS = {"study", "runtime", "materials", "pairs", "psd", "model", "scene", "simulation", "run", "output", "metrics"}
_STUDY = {"name": F("str", default="study"), "seed": F("int", default=0, lo=0), "description": F("str", default="")}
_RUNTIME = {"arch": F("str", default=None, choices=("cpu", "gpu", "cuda", "vulkan", "metal")),
            "precision": F("str", default=None, choices=("f32", "f64")), "cpu_threads": F("int", default=None, lo=1)}
_SIM = {"dt": F("any", default="auto"), "dt_fraction": F("float", default=0.2, lo=0, lo_open=True, hi=1.0),
        "skin": F("float", "length", default=None, lo=0, lo_open=True), "capacity": F("int", default=None, lo=1),
        "reserve": F("int", default=0, lo=0), "max_radius": F("float", "length", default=None, lo=0, lo_open=True),
        "impact_velocity": F("float", "velocity", default=None, lo=0, lo_open=True), "strict": F("bool", default=False),
        "guards": F("any", default=None)}
_RUN = {"steps": F("int", default=None, lo=0), "duration": F("float", "time", default=None, lo=0)}
_HDF5 = {"path": F("str", default="run.h5"), "every_steps": F("int", default=None, lo=1),
         "every_time": F("float", "time", default=None, lo=0, lo_open=True),
         "precision": F("str", default="f32", choices=("f32", "f64")), "contacts": F("bool", default=False),
         "compression": F("bool", default=True), "initial": F("bool", default=True)}
_CKPT = {"directory": F("str", default="checkpoints"), "every_steps": F("int", default=None, lo=1),
         "keep": F("int", default=2, lo=1), "format": F("str", default="h5", choices=("h5", "npz"))}
_METRICS = {"observables": F("any", default=[])}
_VIEW = {"enabled": F("bool", default=True), "host": F("str", default="127.0.0.1"),
         "port": F("int", default=8080, lo=0, hi=65535), "every_steps": F("int", default=200, lo=1),
         "max_fps": F("float", default=10.0, lo=0, lo_open=True), "allow_remote": F("bool", default=False)}


def _obs_max_speed(sim):
    v = sim.snapshot()["velocity"]
    return float(np.linalg.norm(v, axis=1).max()) if len(v) else 0.0


def _obs_mean_speed(sim):
    v = sim.snapshot()["velocity"]
    return float(np.linalg.norm(v, axis=1).mean()) if len(v) else 0.0


def _obs_top(sim):
    s = sim.snapshot()
    return float((s["position"][:, 2] + s["radius"]).max()) if len(s["radius"]) else float("nan")


def _obs_com(sim):
    s = sim.snapshot()
    return (s["position"] * s["mass"][:, None]).sum(0) / s["mass"].sum() if len(s["mass"]) else np.full(3, np.nan)


def _obs_coord(sim):
    from ...metrics import mean_coordination_number
    s = sim.snapshot(contacts=True)
    return float(mean_coordination_number(s["contact_pairs"], len(s["id"])))


#: Named observables for ``[metrics] observables = [...]``: name -> f(sim).
OBSERVABLES = {"max_speed": _obs_max_speed, "mean_speed": _obs_mean_speed, "top_height": _obs_top,
               "center_of_mass": _obs_com, "mean_coordination_number": _obs_coord}


# ---------------------------------------------------------------------------------------------- builders
def box_scene(*, size, fill_height, material, psd, volume_fraction: float = 0.3, wall_material=None,
              periodic=(True, True, False), gravity=(0.0, 0.0, -9.81), seed: int = 0):
    """A box of powder settling on a floor: the test and tutorial scene.

    Parameters
    ----------
    size: (3,) box size [m]; the domain is [0, size].
    fill_height: height [m] of the region filled with particles (random sequential addition).
    material: particle :class:`~taichidem.Material`.
    psd: a :class:`~taichidem.psd.ParticleSizeDistribution`.
    volume_fraction: solid fraction of the filled region [-].
    wall_material: floor material (default: the particle material).
    periodic: three booleans.
    gravity: (3,) gravitational acceleration [m/s2].
    seed: random seed of the insertion.

    Returns the :class:`~taichidem.Scene` with a ``WallPlane`` named ``floor`` at z = 0.
    """
    from ... import Scene
    from ...geometry import WallPlane
    from ...insertion import fill_box
    size = np.asarray(size, float)
    per = tuple(bool(p) for p in periodic)
    sc = Scene(bounds=([0.0, 0.0, 0.0], size.tolist()), periodic=per, gravity=tuple(gravity))
    x, r = fill_box([0.0, 0.0, 0.0], [size[0], size[1], float(fill_height)], psd, volume_fraction=volume_fraction,
                    rng=seed, periodic=per)
    sc.add_particles(positions=x, radii=r, material=material)
    sc.add_wall(WallPlane(origin=[0.0, 0.0, 0.0], normal=[0.0, 0.0, 1.0]), material=wall_material or material,
                name="floor")
    return sc


#: Declared dimension of every argument of every scene builder (``[scene] builder = ...``): a unit
#: dimension of the table above (``"length"``: needs an explicit unit), ``"dimensionless"``, ``"count"``
#: or None (not a quantity: materials, the PSD, flags, option strings, seeds). This table, not the
#: builders' docstrings, says what a number in ``[scene]`` means; ``tests/test_config.py`` checks that it
#: covers every argument. A builder may carry its own table as ``fn.__arg_units__`` (then that is read).
BUILDER_UNITS = {
    "box": {"size": "length", "fill_height": "length", "material": None, "psd": None,
            "volume_fraction": "dimensionless", "wall_material": None, "periodic": None, "gravity": "acceleration",
            "seed": None},
    "blade": {"material": None, "psd": None, "gap": "length", "blade_speed": "velocity", "plate_length": "length",
              "width": "length", "heap_length": "length", "heap_height": "length", "heap_fraction": "dimensionless",
              "blade_thickness": "length", "blade_height": "length", "step_height": "length", "layers": "count",
              "layer_thickness": "length", "wall_material": None, "periodic": None, "substrate": None, "seed": None,
              "gravity": "acceleration", "gate": None, "overtravel": "length"},
    "roller": {"material": None, "psd": None, "gap": "length", "roller_speed": "velocity",
               "roller_diameter": "length", "angular_velocity": "angular_velocity", "plate_length": "length",
               "width": "length", "heap_length": "length", "heap_height": "length", "heap_fraction": "dimensionless",
               "layers": "count", "layer_thickness": "length", "wall_material": None, "periodic": None, "seed": None,
               "gravity": "acceleration", "gate": None, "feed": None, "dose_factor": "dimensionless",
               "piston_speed": "velocity"},
}
#: Where each builder lives: module and function names, the first that exists is used (the spreading
#: builders return a ``SpreadingStudy``; ``*_study`` is the name that says so, ``*_scene`` the older one).
_BUILDER_FUNCS = {"box": ("taichidem.app.config", ("box_scene",)),
                  "blade": ("taichidem.spreading", ("blade_study", "blade_scene")),
                  "roller": ("taichidem.spreading", ("roller_study", "roller_scene"))}


def _builder(name):
    import importlib
    mod, names = _BUILDER_FUNCS[name]
    m = importlib.import_module(mod)
    for fn in names:
        if hasattr(m, fn):
            return getattr(m, fn)
    raise AttributeError(f"{mod} has none of {names}")


def builder_units(name: str) -> dict:
    """Declared dimension of each argument of builder ``name`` (see :data:`BUILDER_UNITS`)."""
    fn = _builder(name)
    own = getattr(fn, "__arg_units__", None)
    return dict(own) if own is not None else dict(BUILDER_UNITS[name])


#: Scene builders for ``[scene] builder = ...``.
BUILDERS = tuple(BUILDER_UNITS)


# ---------------------------------------------------------------------------------------------- Study
def _is_bare_number(v) -> bool:
    if isinstance(v, list):
        return any(_is_bare_number(x) for x in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _suggest(key, options):
    near = difflib.get_close_matches(key, list(options), n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


class Study:
    """A validated study. Attributes: ``config`` (resolved, SI, JSON-able), ``materials``, ``psd``,
    ``model``, ``steps`` (run length in steps once built), ``seed``, ``path``. ``build()`` makes the
    Simulation; ``operations`` are the outputs it attached (writer, checkpointer)."""

    def __init__(self, raw: dict, *, path=None):
        self.path = path
        self.base_dir = os.path.dirname(os.path.abspath(path)) if path else os.getcwd()
        self.raw = copy.deepcopy(raw)
        self.operations = []
        self.writer = None
        self.checkpointer = None
        self._validate(raw)

    # ---------------------------------------------------------------- validation
    def _validate(self, raw):
        for sec in raw:
            if sec not in _SECTIONS:
                raise ConfigError(f"{sec}: unknown section{_suggest(sec, _SECTIONS)}; sections: {sorted(_SECTIONS)}")
        cfg = {"study": _check_table(raw.get("study", {}), _STUDY, "study"),
               "runtime": _check_table(raw.get("runtime", {}), _RUNTIME, "runtime")}
        self.seed = cfg["study"]["seed"]
        from ...materials import Material
        mats = raw.get("materials")
        if not isinstance(mats, dict) or not mats:
            raise ConfigError("materials: at least one [materials.<name>] table is required")
        cfg["materials"] = {}
        self.materials = {}
        for name, tab in mats.items():
            vals = _check_table(tab, _material_spec(), f"materials.{name}")
            cfg["materials"][name] = vals
            try:
                self.materials[name] = Material(name=name, **vals)
            except (TypeError, ValueError) as e:
                raise ConfigError(f"materials.{name}: {e}") from None
        cfg["pairs"] = []
        pairs = raw.get("pairs", [])
        if not isinstance(pairs, list):
            raise ConfigError("pairs: expected an array of tables [[pairs]]")
        pspec = {"a": F("str", choices=tuple(self.materials)), "b": F("str", choices=tuple(self.materials))}
        pspec.update(_pair_spec())
        for i, p in enumerate(pairs):
            vals = _check_table(p, pspec, f"pairs[{i}]")
            cfg["pairs"].append({k: v for k, v in vals.items() if v is not None})
        cfg["psd"] = self._psd(raw.get("psd"))
        cfg["model"] = self._model(raw.get("model", {}))
        cfg["simulation"] = _check_table(raw.get("simulation", {}), _SIM, "simulation")
        if cfg["simulation"]["guards"] is not None:
            from ...guards import parse_guards
            try:
                parse_guards(cfg["simulation"]["guards"], "simulation.guards")
            except ValueError as e:
                raise ConfigError(str(e)) from None
        dt = cfg["simulation"]["dt"]
        if dt != "auto":
            cfg["simulation"]["dt"] = F("float", "time", lo=0, lo_open=True).convert(dt, "simulation.dt")
        cfg["run"] = _check_table(raw.get("run", {}), _RUN, "run")
        if (cfg["run"]["steps"] is None) == (cfg["run"]["duration"] is None):
            raise ConfigError("run: give exactly one of run.steps or run.duration")
        out = raw.get("output", {})
        if not isinstance(out, dict):
            raise ConfigError("output: expected a table")
        for k in out:
            if k not in ("hdf5", "checkpoint", "view"):
                raise ConfigError(f"output.{k}: unknown output{_suggest(k, ('hdf5', 'checkpoint', 'view'))}")
        cfg["output"] = {}
        if "hdf5" in out:
            h = _check_table(out["hdf5"], _HDF5, "output.hdf5")
            if h["every_steps"] is not None and h["every_time"] is not None:
                raise ConfigError("output.hdf5: give only one of every_steps or every_time")
            if h["every_steps"] is None and h["every_time"] is None:
                h["every_steps"] = 1000
            cfg["output"]["hdf5"] = h
        if "checkpoint" in out:
            c = _check_table(out["checkpoint"], _CKPT, "output.checkpoint")
            if c["every_steps"] is None:
                raise ConfigError("output.checkpoint.every_steps: required key is missing")
            cfg["output"]["checkpoint"] = c
        if "view" in out:                # live viewer of `taichidem run`: view = true, or a table
            v = out["view"]
            if isinstance(v, bool):
                v = {"enabled": v}
            v = _check_table(v, _VIEW, "output.view")
            if v["enabled"]:
                cfg["output"]["view"] = v
        m = _check_table(raw.get("metrics", {}), _METRICS, "metrics")
        obs = m["observables"]
        if not isinstance(obs, list) or not all(isinstance(o, str) for o in obs):
            raise ConfigError(f"metrics.observables: expected a list of names, got {obs!r}")
        for o in obs:
            if o not in OBSERVABLES:
                raise ConfigError(f"metrics.observables: unknown observable {o!r}{_suggest(o, OBSERVABLES)}; "
                                  f"known: {sorted(OBSERVABLES)}")
        cfg["metrics"] = m
        cfg["scene"] = self._scene(raw.get("scene"))
        self.config = cfg
        self.seed = cfg["study"]["seed"]

    def _psd(self, tab):
        if tab is None:
            self.psd = None
            return None
        from ... import psd as psdmod
        classes = {k: getattr(psdmod, k) for k in ("Monodisperse", "Normal", "TruncatedNormal", "LogNormal",
                                                   "FromPercentiles", "Tabulated")}
        if not isinstance(tab, dict) or "type" not in tab:
            raise ConfigError(f"psd.type: required key is missing; one of {sorted(classes)}")
        t = tab["type"]
        if t not in classes:
            raise ConfigError(f"psd.type: {t!r} is not one of {sorted(classes)}{_suggest(str(t), classes)}")
        cls = classes[t]
        params = [p for p in inspect.signature(cls).parameters.values() if not p.name.startswith("_")]
        spec = {"type": F("str")}
        for p in params:
            d = _MISSING if p.default is inspect.Parameter.empty else p.default
            if p.name in _PSD_LENGTHS:
                spec[p.name] = F("float", "length", default=d, lo=0, lo_open=True, allow_inf=p.name == "hi")
            elif p.name == "diameters":
                spec[p.name] = F("floats", "length", default=d, lo=0, lo_open=True)
            elif p.name == "cumulative_fraction":
                spec[p.name] = F("floats", default=d, lo=0, hi=1)
            elif p.name in ("basis", "method"):
                spec[p.name] = F("str", default=d)
            else:
                spec[p.name] = F("float", default=d)
        vals = _check_table(tab, spec, "psd")
        kw = {k: v for k, v in vals.items() if k != "type" and not (v is None and spec[k].default is None)}
        for k in ("diameters", "cumulative_fraction"):
            if k in kw:
                kw[k] = tuple(kw[k])
        try:
            self.psd = cls(**kw)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"psd: {e}") from None
        return vals

    def _term(self, slot, value, where):
        from ...models import registered_terms
        if isinstance(value, str):
            value = {"type": value}
        if not isinstance(value, dict) or "type" not in value:
            raise ConfigError(f"{where}: expected a class name or a table with 'type', got {value!r}")
        known = registered_terms(slot)
        names = list(known)
        t = value["type"]
        if t not in names:
            raise ConfigError(f"{where}.type: {t!r} is not a {slot} term{_suggest(str(t), names)}; choose from {names}")
        cls = known[t]
        sig = inspect.signature(cls.__init__)
        params = {p.name: p for p in sig.parameters.values() if p.name != "self"}
        kw = {}
        for k, v in value.items():
            if k == "type":
                continue
            if k not in params:
                raise ConfigError(f"{where}.{k}: {t} has no option {k!r}{_suggest(k, params)}; options: {sorted(params)}")
            d = params[k].default
            if isinstance(d, bool) and not isinstance(v, bool):
                raise ConfigError(f"{where}.{k}: expected true or false, got {v!r}")
            if isinstance(d, (int, float)) and not isinstance(d, bool) and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ConfigError(f"{where}.{k}: expected a number, got {v!r}")
            if isinstance(d, str) and not isinstance(v, str):
                raise ConfigError(f"{where}.{k}: expected a string, got {v!r}")
            kw[k] = v
        try:
            return cls(**kw), {"type": t, **kw}
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{where}: {e}") from None

    def _model(self, tab):
        from ...models import SLOTS, ContactModel
        if not isinstance(tab, dict):
            raise ConfigError("model: expected a table")
        slots = tuple(s for s in SLOTS if s != "cohesion") + ("cohesion",)
        for k in tab:
            if k not in slots:
                raise ConfigError(f"model.{k}: unknown slot{_suggest(k, slots)}; slots: {list(slots)}")
        tab = dict(tab)
        if not tab:
            tab = {"normal": "NormalHertz", "damping": "DampingRestitution", "tangential": "TangentialMindlin"}
        if "normal" not in tab:
            raise ConfigError("model.normal: required key is missing (e.g. \"NormalHertz\")")
        kw, desc = {}, {}
        for slot in slots[:-1]:
            if slot in tab:
                kw[slot], desc[slot] = self._term(slot, tab[slot], f"model.{slot}")
        coh = tab.get("cohesion", [])
        coh = coh if isinstance(coh, list) else [coh]
        terms = [self._term("cohesion", c, f"model.cohesion[{i}]") for i, c in enumerate(coh)]
        if terms:
            kw["cohesion"] = tuple(t for t, _ in terms)
        desc["cohesion"] = [d for _, d in terms]
        try:
            self.model = ContactModel(**kw)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"model: {e}") from None
        return desc

    def _scene(self, tab):
        if not isinstance(tab, dict) or "builder" not in tab:
            raise ConfigError(f"scene.builder: required key is missing; one of {list(BUILDERS)}")
        b = tab["builder"]
        if b not in BUILDERS:
            raise ConfigError(f"scene.builder: {b!r} is not one of {list(BUILDERS)}{_suggest(str(b), BUILDERS)}")
        try:
            fn = _builder(b)
        except (ImportError, AttributeError) as e:
            raise ConfigError(f"scene.builder: builder {b!r} is not available ({e})") from None
        sig = inspect.signature(fn)
        params = {p.name: p for p in sig.parameters.values() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        units = builder_units(b)
        kw, resolved = {}, {"builder": b}
        for k, v in tab.items():
            if k == "builder":
                continue
            if k not in params:
                raise ConfigError(f"scene.{k}: {fn.__name__}() has no argument {k!r}{_suggest(k, params)}; "
                                  f"arguments: {sorted(params)}")
            if k not in units and _is_bare_number(v):
                raise ConfigError(f"scene.{k}={v!r}: {fn.__name__}() argument {k!r} has no declared unit "
                                  f"(app.config.BUILDER_UNITS[{b!r}]); give the value with a unit, e.g. \"1 mm\"")
            dim = units.get(k)
            if dim == "count":
                if isinstance(v, bool) or not isinstance(v, int):
                    raise ConfigError(f"scene.{k}: expected an integer (count), got {v!r}")
                dim = None
            kw[k], resolved[k] = self._scene_value(k, v, dim, params[k], f"scene.{k}")
        if "psd" in params and "psd" not in kw and self.psd is not None:
            kw["psd"], resolved["psd"] = self.psd, "psd"
        for name in ("seed", "rng"):
            if name in params and name not in kw:
                kw[name] = resolved[name] = self.seed
                break
        missing = [n for n, p in params.items() if p.default is inspect.Parameter.empty and n not in kw]
        if missing:
            raise ConfigError(f"scene: {fn.__name__}() needs {', '.join('scene.' + m for m in missing)}")
        self._builder_fn, self._builder_kw = fn, kw
        return resolved

    def _scene_value(self, name, v, dim, param, key):
        if isinstance(v, str) and v in self.materials:
            return self.materials[v], v
        if name == "psd" and v == "psd":
            if self.psd is None:
                raise ConfigError(f"{key}: 'psd' refers to the [psd] table, which is missing")
            return self.psd, v
        if isinstance(v, list):
            pairs = [self._scene_value(name, x, dim, param, f"{key}[{i}]") for i, x in enumerate(v)]
            return [p[0] for p in pairs], [p[1] for p in pairs]
        if isinstance(v, bool):
            return v, v
        if dim is not None and dim != "dimensionless":
            x = parse_quantity(v, dim, key)
            return x, x
        if isinstance(v, str):
            m = _QRE.match(v)
            if m and m.group(2) and m.group(2).strip() in _UNIT_TO_DIM:
                x = parse_quantity(v, _UNIT_TO_DIM[m.group(2).strip()], key)
                return x, x
            d = param.default
            if d is not inspect.Parameter.empty and isinstance(d, (int, float)) and not isinstance(d, bool):
                raise ConfigError(f"{key}: expected a number, got {v!r}")
            return v, v
        d = param.default
        if d is not inspect.Parameter.empty and isinstance(d, bool):
            raise ConfigError(f"{key}: expected true or false, got {v!r}")
        return v, v

    # ---------------------------------------------------------------- building
    def scene(self):
        """Build the :class:`~taichidem.Scene` (pair overrides applied). When the builder returns a
        study object (``spreading.SpreadingStudy``), it is kept as ``self.builder_result``."""
        out = self._builder_fn(**self._builder_kw)
        self.builder_result = out
        sc = out if hasattr(out, "add_particles") else (getattr(out, "scene", None) or out[0])
        for p in self.config["pairs"]:
            props = {k: v for k, v in p.items() if k not in ("a", "b")}
            sc.set_pair(p["a"], p["b"], **props)
        return sc

    def _init_runtime(self):
        from ... import runtime
        rt = self.config["runtime"]
        want_arch, want_prec = rt["arch"], rt["precision"]
        if not runtime.is_initialized():
            runtime.init(arch=want_arch, precision=want_prec or "f64", cpu_threads=rt["cpu_threads"])
            return
        if (want_arch and want_arch != runtime.arch_name()) or (want_prec and want_prec != runtime.precision()):
            runtime.init(arch=want_arch or runtime.arch_name(), precision=want_prec or runtime.precision(),
                         cpu_threads=rt["cpu_threads"])

    def build(self, *, outputs: bool = True, resume: bool = False):
        """The Simulation of this study, with the configured outputs attached when ``outputs``."""
        from ... import Simulation
        self._init_runtime()
        s = self.config["simulation"]
        scene = self.scene()
        res = self.builder_result
        if hasattr(res, "build") and hasattr(res, "scene"):
            # a spreading study builds its own Simulation (its defaults for reserve, impact velocity)
            kw = {k: s[k] for k in ("dt", "dt_fraction", "impact_velocity", "skin", "strict", "capacity",
                                    "max_radius", "guards") if s[k] is not None}
            if s["reserve"]:
                kw["reserve"] = s["reserve"]
            sim = res.build(self.model, **kw)
        else:
            sim = Simulation(scene, self.model, dt=s["dt"], dt_fraction=s["dt_fraction"],
                             impact_velocity=s["impact_velocity"], skin=s["skin"], strict=s["strict"],
                             capacity=s["capacity"], reserve=s["reserve"], max_radius=s["max_radius"],
                             guards=s["guards"])
        r = self.config["run"]
        self.steps = r["steps"] if r["steps"] is not None else int(math.ceil(r["duration"] / sim.dt - 1e-9))
        if outputs:
            self.add_outputs(sim, resume=resume)
        return sim

    def resolve_path(self, p) -> str:
        return p if os.path.isabs(p) else os.path.join(self.base_dir, p)

    def add_outputs(self, sim, *, resume: bool = False, out_dir=None) -> list:
        """Attach the configured writer and checkpointer to ``sim`` (``resume``: append to the run file)."""
        from ...io import Checkpointer, WriterHDF5
        from ...triggers import Every
        base = out_dir or None
        rp = (lambda p: os.path.join(base, p) if base and not os.path.isabs(p) else self.resolve_path(p))
        o = self.config["output"]
        if "hdf5" in o:
            h = o["hdf5"]
            trig = Every(steps=h["every_steps"]) if h["every_steps"] else Every(time=h["every_time"])
            obs = {k: OBSERVABLES[k] for k in self.config["metrics"]["observables"]}
            self.writer = WriterHDF5(rp(h["path"]), trigger=trig, precision=h["precision"], contacts=h["contacts"],
                                     compression=h["compression"], observables=obs, initial=h["initial"],
                                     seed=self.seed, config=self.config, mode="a" if resume else "w")
            sim.add_operation(self.writer)
            self.operations.append(self.writer)
        if "checkpoint" in o:
            c = o["checkpoint"]
            d = rp(c["directory"])
            ext = "npz" if c["format"] == "npz" else "h5"
            self.checkpointer = Checkpointer(os.path.join(d, "checkpoint_{step:012d}." + ext),
                                             every=c["every_steps"], keep=c["keep"])
            sim.add_operation(self.checkpointer)
            self.operations.append(self.checkpointer)
        return self.operations

    def close(self, sim=None):
        """Finalize the outputs (last frame, close, XDMF)."""
        for op in self.operations:
            if hasattr(op, "finalize"):
                op.finalize(sim)


def _set(d: dict, dotted: str, value):
    parts = dotted.split(".")
    cur = d
    for p in parts[:-1]:
        if isinstance(cur, list):
            cur = cur[int(p)]
            continue
        nxt = cur.setdefault(p, {})
        if not isinstance(nxt, (dict, list)):
            raise ConfigError(f"--set {dotted}: {p} is not a table")
        cur = nxt
    cur[parts[-1]] = value


def parse_override(text: str):
    """``"key=value"`` -> (key, value), value read as a TOML value (``10``, ``"50 um"``, ``true``) or as a
    bare string if that fails."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected key=value")
    k, v = text.split("=", 1)
    k, v = k.strip(), v.strip()
    try:
        val = tomllib.loads(f"v = {v}")["v"]
    except tomllib.TOMLDecodeError:
        val = v
    return k, val


def load_config(path_or_dict, overrides: dict | None = None) -> Study:
    """Read and validate a study (a TOML file path or an already parsed dict); ``overrides`` maps
    dotted keys to values (``{"run.steps": 100, "materials.powder.density": "7.8 g/cm3"}``)."""
    if isinstance(path_or_dict, dict):
        raw, path = copy.deepcopy(path_or_dict), None
    else:
        path = os.fspath(path_or_dict)
        with open(path, "rb") as fh:
            try:
                raw = tomllib.load(fh)
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"{path}: TOML syntax error: {e}") from None
    for k, v in (overrides or {}).items():
        _set(raw, k, v)
    try:
        return Study(raw, path=path)
    except ConfigError as e:
        if path:
            raise ConfigError(f"{os.path.basename(path)}: {e}") from None
        raise
