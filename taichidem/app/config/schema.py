"""The schema of study files: one declared key (:class:`F`: kind, dimension, default, bounds, choices), the
table check with its "did you mean", the keys of every section (materials and pair overrides read from
their declarations in :mod:`taichidem.materials`), and the named observables (:data:`OBSERVABLES`).
"""
from __future__ import annotations

import copy
import difflib
import math

import numpy as np

from .quantities import ConfigError, _SI, _UNIT_TO_DIM, parse_quantity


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
