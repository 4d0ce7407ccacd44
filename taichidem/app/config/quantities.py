"""Quantities in study files: :class:`ConfigError` and :func:`parse_quantity`, which reads a bare number in
the SI unit of its dimension or a string with an explicit unit (``"50 um"``); lengths and times need
the unit.
"""
from __future__ import annotations

import decimal
import difflib
import math
import re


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
