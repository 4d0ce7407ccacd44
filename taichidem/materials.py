"""Materials and pair-property mixing.

A :class:`Material` carries intrinsic properties in SI units. Contact terms need *pair* properties;
each pair property is declared once (:class:`PairProperty` in :data:`PAIR_PROPERTIES`: unit, bounds of an
override, mixing rule), mixed from the two materials by that rule and can
be overridden for a given pair of materials with ``Scene.set_pair``. Walls use the same machinery (a
wall has a material too; a rigid wall has ``youngs_modulus=math.inf``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable, Optional

from . import checks

__all__ = ["Material", "MaterialProperty", "MATERIAL_PROPERTIES", "PairProperty", "PAIR_PROPERTIES",
           "declare_pair_property", "PairProperties", "MIXING_RULES", "mix"]


@dataclass(frozen=True)
class MaterialProperty:
    """Declaration of one intrinsic :class:`Material` property: SI ``unit`` and allowed range (``lo``/``hi``,
    inclusive unless ``*_open``; ``allow_inf`` admits +inf, ``optional`` admits None). Read by
    :class:`Material`'s validation and by the study-file schema (``app.config``)."""
    name: str
    unit: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False
    hi_open: bool = False
    allow_inf: bool = False
    optional: bool = False

    def check(self, obj: str, value):
        return checks.number(obj, self.name, value, self.unit, lo=self.lo, hi=self.hi, lo_open=self.lo_open,
                             hi_open=self.hi_open, allow_inf=self.allow_inf, allow_none=self.optional)


_MP = MaterialProperty
#: Declared intrinsic material properties (every field of :class:`Material` but ``name``).
MATERIAL_PROPERTIES = {p.name: p for p in (
    _MP("density", "kg/m^3", lo=0.0, lo_open=True),
    _MP("youngs_modulus", "Pa", lo=0.0, lo_open=True, allow_inf=True),
    _MP("poisson_ratio", "-", lo=-1.0, hi=0.5, lo_open=True, hi_open=True),
    _MP("restitution", "-", lo=0.01, hi=1.0),
    _MP("friction", "-", lo=0.0),
    _MP("rolling_friction", "-", lo=0.0),
    _MP("twisting_friction", "-", lo=0.0),
    _MP("surface_energy", "J/m^2", lo=0.0),
    _MP("stiffness", "N/m", lo=0.0, lo_open=True, optional=True),
    _MP("surface_tension", "N/m", lo=0.0),
    _MP("contact_angle", "rad", lo=0.0, hi=math.pi / 2, hi_open=True),
    _MP("liquid_volume", "m^3", lo=0.0),
)}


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
    stiffness: linear contact stiffness k [N/m] for ``NormalHooke`` (the GranOO IN718 paper: 0.1 N/m), or None.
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
            checks.fail("Material", "name", self.name, None, "must be a non-empty string")
        o = f"Material {self.name!r}"
        for key, decl in MATERIAL_PROPERTIES.items():
            object.__setattr__(self, key, decl.check(o, getattr(self, key)))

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
        raise ValueError(_rigid(a, b, "effective_modulus"))
    return 1.0 / (ca + cb)


def _rigid(a: Material, b: Material, key: str) -> str:
    return (f"pair ({a.name!r}, {b.name!r}): {key} is undefined: both materials are rigid "
            f"(youngs_modulus=inf [Pa]); give one of them a finite youngs_modulus, or set {key} [Pa] for "
            f"this pair with set_pair({a.name!r}, {b.name!r}, {key}=...)")


def _effective_shear(a: Material, b: Material) -> float:
    ca = 0.0 if math.isinf(a.youngs_modulus) else (2 - a.poisson_ratio) / a.shear_modulus
    cb = 0.0 if math.isinf(b.youngs_modulus) else (2 - b.poisson_ratio) / b.shear_modulus
    if ca + cb == 0:
        raise ValueError(_rigid(a, b, "effective_shear_modulus"))
    return 1.0 / (ca + cb)


@dataclass(frozen=True)
class PairProperty:
    """Declaration of one pair property: the one place that says what it is.

    ``name`` (the key terms read and ``set_pair`` sets), SI ``unit``, allowed range of a ``set_pair``
    override (``lo``/``hi``, inclusive unless ``*_open``), ``rule`` (the mixing rule in words, for
    documentation and output files) and ``mix`` (a function of the two :class:`Material` objects giving
    the mixed value; it raises ``ValueError`` with a message naming both materials when the pair has no
    value, e.g. two rigid materials). ``mix=None``: the property has no mixing rule; it is ``default``
    unless ``set_pair`` gives it (NaN ``default``: required from ``set_pair`` by any term that reads it).
    Terms list the pair properties they read in ``Term.pair_properties`` (by name, or a new
    :class:`PairProperty`, which is declared then).
    """
    name: str
    unit: str
    rule: str
    mix: Optional[Callable] = None
    lo: Optional[float] = 0.0
    hi: Optional[float] = None
    lo_open: bool = False
    hi_open: bool = False
    default: float = math.nan

    def check(self, obj: str, value) -> float:
        return checks.number(obj, self.name, value, self.unit, lo=self.lo, hi=self.hi, lo_open=self.lo_open,
                             hi_open=self.hi_open)


#: Every declared pair property, by name (filled by :func:`declare_pair_property`).
PAIR_PROPERTIES: dict = {}
#: name -> (rule in words, mixing function of the two materials), kept in step with PAIR_PROPERTIES.
MIXING_RULES: dict = {}


def declare_pair_property(prop: PairProperty) -> PairProperty:
    """Register a pair property (idempotent for an equal declaration; a different declaration of a
    taken name is an error). Returns the registered declaration."""
    if not isinstance(prop, PairProperty):
        checks.fail("declare_pair_property", "prop", prop, None, "must be a materials.PairProperty", exc=TypeError)
    if not prop.name.isidentifier():
        checks.fail("PairProperty", "name", prop.name, None, "must be a Python identifier")
    old = PAIR_PROPERTIES.get(prop.name)
    if old is not None and old != prop:
        raise ValueError(f"PairProperty {prop.name!r}: declared twice with different contents "
                         f"({old.unit}, {old.rule!r} vs {prop.unit}, {prop.rule!r})")
    PAIR_PROPERTIES[prop.name] = prop
    MIXING_RULES[prop.name] = (prop.rule, prop.mix)
    return prop


def _geo(key):
    return lambda a, b: _geometric(getattr(a, key), getattr(b, key))


def _arith(key):
    return lambda a, b: _mean(getattr(a, key), getattr(b, key))


_PP = PairProperty
for _p in (
    _PP("effective_modulus", "Pa", "Hertz: 1/E* = (1-ν_i²)/E_i + (1-ν_j²)/E_j", _effective_modulus, lo_open=True),
    _PP("effective_shear_modulus", "Pa", "Mindlin: 1/G* = (2-ν_i)/G_i + (2-ν_j)/G_j", _effective_shear,
        lo_open=True),
    _PP("restitution", "-", "geometric mean", _geo("restitution"), lo=0.01, hi=1.0),
    _PP("friction", "-", "geometric mean", _geo("friction")),
    _PP("rolling_friction", "-", "geometric mean", _geo("rolling_friction")),
    _PP("twisting_friction", "-", "geometric mean", _geo("twisting_friction")),
    _PP("surface_energy", "J/m^2", "geometric mean (Berthelot)", _geo("surface_energy")),
    _PP("stiffness", "N/m", "harmonic mean 2k_i k_j/(k_i+k_j)", lambda a, b: _harmonic(a.stiffness, b.stiffness),
        lo_open=True),
    _PP("surface_tension", "N/m", "arithmetic mean", _arith("surface_tension")),
    _PP("contact_angle", "rad", "arithmetic mean", _arith("contact_angle"), hi=math.pi / 2),
    _PP("liquid_volume", "m^3", "arithmetic mean", _arith("liquid_volume")),
):
    declare_pair_property(_p)
del _p


@dataclass(frozen=True)
class PairProperties:
    """Mixed properties of one (material, material) pair. Values are SI; see :data:`PAIR_PROPERTIES`."""
    a: str
    b: str
    values: dict = field(default_factory=dict)
    #: why a property has no value for this pair (name -> message naming both materials)
    undefined: dict = field(default_factory=dict)

    def __getitem__(self, key):
        return self.values[key]

    def get(self, key, default=None):
        return self.values.get(key, default)


def check_pair_override(key: str, value, a: str, b: str):
    """Validate one ``Scene.set_pair`` override against its declaration and return it as float."""
    where = f"set_pair({a!r}, {b!r})"
    checks.name(where, "pair property", key, PAIR_PROPERTIES, what="pair property")
    return PAIR_PROPERTIES[key].check(where, value)


def mix(a: Material, b: Material, overrides: dict | None = None) -> PairProperties:
    """Pair properties of materials ``a`` and ``b`` by the declared rules, then ``overrides``."""
    vals, why = {}, {}
    for key, prop in PAIR_PROPERTIES.items():
        if prop.mix is None:
            vals[key] = prop.default
            if math.isnan(prop.default):
                why[key] = (f"pair ({a.name!r}, {b.name!r}): {key} [{prop.unit}] has no mixing rule; "
                            f"set it with set_pair({a.name!r}, {b.name!r}, {key}=...)")
            continue
        try:
            vals[key] = prop.mix(a, b)
        except ValueError as e:
            vals[key] = math.nan    # e.g. rigid-rigid modulus: only an error if a term needs it
            why[key] = str(e)
    for k, v in (overrides or {}).items():
        vals[k] = v
        why.pop(k, None)
    return PairProperties(a.name, b.name, vals, why)
