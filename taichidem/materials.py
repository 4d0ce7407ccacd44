"""Materials and pair-property mixing.

A :class:`Material` carries intrinsic properties in SI units. Contact terms need *pair* properties;
each pair property is mixed from the two materials by the rule declared in :data:`MIXING_RULES` and can
be overridden for a given pair of materials with ``Scene.set_pair``. Walls use the same machinery (a
wall has a material too; a rigid wall has ``youngs_modulus=math.inf``).
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Optional

__all__ = ["Material", "PairProperties", "MIXING_RULES", "mix"]


def _check(obj: str, name: str, value, unit: str, *, lo=None, hi=None, lo_open=False, hi_open=False,
           allow_inf=False, allow_none=False):
    if value is None:
        if allow_none:
            return None
        raise ValueError(f"{obj}: {name} is required [{unit}]")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{obj}: {name}={value!r} must be a number [{unit}]") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{obj}: {name}={v} [{unit}] must be finite")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{obj}: {name}={v} [{unit}] must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ValueError(f"{obj}: {name}={v} [{unit}] must be {'<' if hi_open else '<='} {hi}")
    return v


@dataclass(frozen=True)
class Material:
    """Intrinsic material properties, SI units, validated on construction.

    Parameters
    ----------
    name: unique name of the material.
    density: particle density [kg/m³].
    youngs_modulus: Young's modulus E [Pa]; ``math.inf`` for a rigid wall.
    poisson_ratio: Poisson's ratio ν [-], in (-1, 0.5).
    restitution: coefficient of restitution e [-], in (0, 1].
    friction: sliding friction coefficient μ_s [-], >= 0.
    rolling_friction: rolling friction coefficient μ_r [-] (dimensionless, torque = μ_r R F_n), >= 0.
    twisting_friction: twisting (torsion) friction coefficient [-], >= 0.
    surface_energy: surface energy γ [J/m²] (taichidem's convention: EDEM/LAMMPS JKR γ; pull-off 3πγR*
        in the load-controlled JKR limit; see ``models.NormalJKR``), >= 0.
    stiffness: linear contact stiffness k [N/m] for ``NormalHooke`` (seed 003: 0.1 N/m), or None.
    surface_tension: liquid surface tension γ_l [N/m] for liquid bridges, >= 0.
    contact_angle: liquid–solid contact angle θ [rad], in [0, π/2).
    liquid_volume: liquid bridge volume per contact V_b [m³] for liquid bridges, >= 0.
    """
    name: str
    density: float
    youngs_modulus: float
    poisson_ratio: float
    restitution: float
    friction: float
    rolling_friction: float = 0.0
    twisting_friction: float = 0.0
    surface_energy: float = 0.0
    stiffness: Optional[float] = None
    surface_tension: float = 0.0
    contact_angle: float = 0.0
    liquid_volume: float = 0.0

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Material: name={self.name!r} must be a non-empty string")
        o = f"Material {self.name!r}"
        s = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        s("density", _check(o, "density", self.density, "kg/m^3", lo=0.0, lo_open=True))
        s("youngs_modulus", _check(o, "youngs_modulus", self.youngs_modulus, "Pa", lo=0.0, lo_open=True,
                                   allow_inf=True))
        s("poisson_ratio", _check(o, "poisson_ratio", self.poisson_ratio, "-", lo=-1.0, hi=0.5,
                                  lo_open=True, hi_open=True))
        s("restitution", _check(o, "restitution", self.restitution, "-", lo=0.01, hi=1.0))
        s("friction", _check(o, "friction", self.friction, "-", lo=0.0))
        s("rolling_friction", _check(o, "rolling_friction", self.rolling_friction, "-", lo=0.0))
        s("twisting_friction", _check(o, "twisting_friction", self.twisting_friction, "-", lo=0.0))
        s("surface_energy", _check(o, "surface_energy", self.surface_energy, "J/m^2", lo=0.0))
        s("stiffness", _check(o, "stiffness", self.stiffness, "N/m", lo=0.0, lo_open=True, allow_none=True))
        s("surface_tension", _check(o, "surface_tension", self.surface_tension, "N/m", lo=0.0))
        s("contact_angle", _check(o, "contact_angle", self.contact_angle, "rad", lo=0.0, hi=math.pi / 2,
                                  hi_open=True))
        s("liquid_volume", _check(o, "liquid_volume", self.liquid_volume, "m^3", lo=0.0))

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + ν)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    def replace(self, **changes) -> "Material":
        """A copy with some properties changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _inv_sum(a: float, b: float) -> float:
    s = (1.0 / a if a > 0 else math.inf) + (1.0 / b if b > 0 else math.inf)
    return 1.0 / s if s > 0 else math.inf


def _geometric(a, b):
    return math.sqrt(a * b)


def _harmonic(a, b):
    if a is None or b is None:
        return a if b is None else b
    return 2.0 * a * b / (a + b)


def _mean(a, b):
    return 0.5 * (a + b)


def _effective_modulus(a: Material, b: Material) -> float:
    ca = 0.0 if math.isinf(a.youngs_modulus) else (1 - a.poisson_ratio ** 2) / a.youngs_modulus
    cb = 0.0 if math.isinf(b.youngs_modulus) else (1 - b.poisson_ratio ** 2) / b.youngs_modulus
    if ca + cb == 0:
        raise ValueError(f"pair ({a.name!r}, {b.name!r}): both materials are rigid (youngs_modulus=inf)")
    return 1.0 / (ca + cb)


def _effective_shear(a: Material, b: Material) -> float:
    ca = 0.0 if math.isinf(a.youngs_modulus) else (2 - a.poisson_ratio) / a.shear_modulus
    cb = 0.0 if math.isinf(b.youngs_modulus) else (2 - b.poisson_ratio) / b.shear_modulus
    if ca + cb == 0:
        raise ValueError(f"pair ({a.name!r}, {b.name!r}): both materials are rigid (youngs_modulus=inf)")
    return 1.0 / (ca + cb)


#: Declared mixing rule of every pair property (name -> (rule name, function of the two materials)).
MIXING_RULES = {
    "effective_modulus": ("Hertz: 1/E* = (1-ν_i²)/E_i + (1-ν_j²)/E_j", _effective_modulus),
    "effective_shear_modulus": ("Mindlin: 1/G* = (2-ν_i)/G_i + (2-ν_j)/G_j", _effective_shear),
    "restitution": ("geometric mean", lambda a, b: _geometric(a.restitution, b.restitution)),
    "friction": ("geometric mean", lambda a, b: _geometric(a.friction, b.friction)),
    "rolling_friction": ("geometric mean", lambda a, b: _geometric(a.rolling_friction, b.rolling_friction)),
    "twisting_friction": ("geometric mean", lambda a, b: _geometric(a.twisting_friction, b.twisting_friction)),
    "surface_energy": ("geometric mean (Berthelot)", lambda a, b: _geometric(a.surface_energy, b.surface_energy)),
    "stiffness": ("harmonic mean 2k_i k_j/(k_i+k_j)", lambda a, b: _harmonic(a.stiffness, b.stiffness)),
    "surface_tension": ("arithmetic mean", lambda a, b: _mean(a.surface_tension, b.surface_tension)),
    "contact_angle": ("arithmetic mean", lambda a, b: _mean(a.contact_angle, b.contact_angle)),
    "liquid_volume": ("arithmetic mean", lambda a, b: _mean(a.liquid_volume, b.liquid_volume)),
}

_UNITS = {"effective_modulus": "Pa", "effective_shear_modulus": "Pa", "restitution": "-", "friction": "-",
          "rolling_friction": "-", "twisting_friction": "-", "surface_energy": "J/m^2", "stiffness": "N/m",
          "surface_tension": "N/m", "contact_angle": "rad", "liquid_volume": "m^3"}


@dataclass(frozen=True)
class PairProperties:
    """Mixed properties of one (material, material) pair. Values are SI; see :data:`MIXING_RULES`."""
    a: str
    b: str
    values: dict = field(default_factory=dict)

    def __getitem__(self, key):
        return self.values[key]

    def get(self, key, default=None):
        return self.values.get(key, default)


def check_pair_override(key: str, value, a: str, b: str):
    """Validate one ``Scene.set_pair`` override and return it as float."""
    if key not in MIXING_RULES:
        near = difflib.get_close_matches(key, MIXING_RULES, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise KeyError(f"set_pair({a!r}, {b!r}): unknown pair property {key!r}{hint}; "
                       f"known: {sorted(MIXING_RULES)}")
    lim = {"restitution": (0.01, 1.0), "contact_angle": (0.0, math.pi / 2)}.get(key, (0.0, None))
    return _check(f"set_pair({a!r}, {b!r})", key, value, _UNITS[key], lo=lim[0], hi=lim[1],
                  lo_open=key in ("effective_modulus", "effective_shear_modulus", "stiffness"))


def mix(a: Material, b: Material, overrides: dict | None = None) -> PairProperties:
    """Pair properties of materials ``a`` and ``b`` by the declared rules, then ``overrides``."""
    vals = {}
    for key, (_, fn) in MIXING_RULES.items():
        try:
            vals[key] = fn(a, b)
        except ValueError:
            vals[key] = math.nan    # e.g. rigid-rigid modulus: only an error if a term needs it
    for k, v in (overrides or {}).items():
        vals[k] = v
    return PairProperties(a.name, b.name, vals)
