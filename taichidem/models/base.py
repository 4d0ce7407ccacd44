"""Contact-term plugin machinery.

A *term* is one slot of a contact law (normal, damping, cohesion, tangential, rolling, twisting). It
declares the pair properties it needs, the coefficients it derives from them (one row of a
``(n_materials, n_materials, n_coefficients)`` table held in a Taichi field), the number of history
reals it keeps per contact, how far beyond touch it acts, and one ``@ti.func apply(c, h)`` that reads
and updates the contact record ``c`` and the history vector ``h``.

:class:`ContactModel` holds one term per slot. Its ``evaluate`` unrolls the terms with ``ti.static``,
so a slot left empty generates no code; coefficients live in fields, so changing them never recompiles.
Walls use the same model with ``R_j = ∞`` (``R* = R_i``, ``m* = m_i``).

The contact record (see :func:`contact_type`) carries, for particle *i* against *j* (or a wall):
``n`` unit normal from *j* to *i*; ``delta`` overlap [m] (negative: gap); ``Rs`` R* [m]; ``ms`` m* [kg];
``Ri`` radius of *i* [m]; ``vn`` normal relative velocity v_rel·n [m/s] (negative when approaching);
``vt`` tangential relative velocity of the contact point [m/s]; ``wi`` ω_i and ``wrel`` ω_i − ω_j
[rad/s]; ``Ii`` moment of inertia of *i* [kg m²]; ``dt`` [s]; ``mi``, ``mj`` material indices;
``is_wall``; outputs ``fn`` normal force on *i* along n [N] (positive repulsive), ``kn`` normal contact
stiffness dF/dδ [N/m], ``fn_off`` [N] the amount that, added to ``fn``, gives the force used by the
Coulomb and rolling limits (``|fn + fn_off|``: cohesive terms add their attraction to it, JKR adds
2 F_pull-off as LAMMPS does), ``a`` contact radius [m], ``touch`` (1 while a contact area exists),
``ft`` tangential force on *i* [N], ``torque`` extra torque on *i* [N m] (rolling, twisting),
``bond`` (1 while a cohesive bond acts: JKR neck, liquid bridge).
"""
from __future__ import annotations

import copy
import math
from typing import ClassVar, Sequence

import numpy as np
import taichi as ti

from .. import checks
from ..materials import PAIR_PROPERTIES, PairProperties, PairProperty, declare_pair_property

__all__ = ["Term", "ContactModel", "contact_type", "SLOTS", "DECLARATIONS", "SLOT_DECLARATIONS",
           "registered_terms", "term_class"]

#: Evaluation order of the slots.
SLOTS = ("normal", "damping", "cohesion", "tangential", "rolling", "twisting")


def contact_type(real):
    """The Taichi struct type of a contact record for floating type ``real``."""
    v3 = ti.types.vector(3, real)
    return ti.types.struct(
        n=v3, delta=real, Rs=real, ms=real, Ri=real, vn=real, vt=v3, wi=v3, wrel=v3, Ii=real, dt=real,
        mi=ti.i32, mj=ti.i32, is_wall=ti.i32,
        fn=real, kn=real, fn_off=real, a=real, touch=ti.i32, ft=v3, torque=v3, bond=ti.i32,
    )


#: What each required declaration of a term class controls (checked when the class is defined).
DECLARATIONS = {
    "slot": "str, one of SLOTS: where the term sits in the model and the order it is evaluated in",
    "name": "str: the registry key, the term's TOML name ([model] normal = \"<name>\") and the 'type' of "
            "describe()",
    "pair_properties": "tuple of pair-property names or materials.PairProperty declarations: what the term "
                       "may read (units, bounds and mixing rule live in the declaration); a missing value "
                       "for a pair is reported when the model is built",
    "history_size": "int >= 0: history reals per contact (an instance may lower it, e.g. an option)",
    "history_parity": "tuple of +1/-1, one per history real: the sign of that real seen from the other "
                      "side of the pair (tangential spring: -1); the half list stores one history per "
                      "pair and flips these entries for j",
    "pair_symmetric": "bool: evaluating from j gives exactly the mirrored result (see Term.pair_symmetric); "
                      "a model whose terms all say True is evaluated once per pair (faster list layout)",
    "applies_torque": "bool: the term adds to c.torque; the half list then adds -c.torque to j",
    "needs_rotation": "bool: the term produces or reads rotation; the engine then integrates ω",
    "cohesive": "bool: the term can attract; damping then never clips the normal force at 0",
}
#: Extra declarations of the terms of one slot.
SLOT_DECLARATIONS = {
    "normal": {"exponent": "float > 0: force exponent p of the elastic law F ∝ δ^p (Hertz 1.5, Hooke 1); "
                           "DampingRestitution calibrates its coefficient for it and the LIGGGHTS rolling "
                           "form divides kn δ by it to get the elastic force"},
}

_REGISTRY: dict = {}


def registered_terms(slot: str | None = None) -> dict:
    """Registered term classes by TOML name, all or those of one ``slot``, in registration order."""
    return {k: c for k, c in _REGISTRY.items() if slot is None or c.slot == slot}


def term_class(name: str, slot: str | None = None):
    """The registered term class called ``name`` (of ``slot`` when given); KeyError with a "did you mean"."""
    known = registered_terms(slot)
    checks.name("models.term_class", "name", name, known, what=f"{slot or 'contact'} term")
    return known[name]


def _declared(cls, key) -> bool:
    for k in cls.__mro__:
        if k is Term:
            return False
        if key in vars(k):
            return True
    return False


class Term:
    """Base class of a contact term. A term class declares, in its body, every entry of
    :data:`DECLARATIONS` (and of :data:`SLOT_DECLARATIONS` for its slot); a missing or malformed
    declaration is a ``TypeError`` when the class is defined, and the class is registered under its
    ``name`` (see ARCHITECTURE.md, "Adding a contact term"). It implements ``apply`` (a ``@ti.func``)
    and, when its table has columns, :meth:`coefficients`. A base class meant only to be subclassed is
    declared with ``class MyBase(Term, abstract=True)``."""

    #: per-pair coefficient columns of the term's table (default: none)
    coefficient_names: ClassVar[tuple] = ()
    #: pair properties this instance reads: the names of :attr:`pair_properties` unless an option
    #: narrows it in ``__init__`` (``TwistingSDS(limit=...)``)
    requires: ClassVar[tuple] = ()
    #: True if evaluating the term from the side of j gives exactly the mirrored result: it reads only
    #: pair-symmetric inputs (delta, Rs, ms, vn, dt, is_wall, the normal/cohesion outputs) or ones
    #: that flip sign with the side (n, vt, ft, wrel, the history of parity -1), does not read ``Ri``,
    #: ``Ii`` or ``wi``, and any ``c.torque`` it adds is exactly the negative seen from j (then set
    #: :attr:`applies_torque`). A model whose terms are all pair-symmetric is evaluated once per pair
    #: (the half neighbour list); otherwise from both sides. (Declared by every term class.)
    pair_symmetric: ClassVar[bool]
    #: (optional, default False) True for a term that is not pair-symmetric only through its own
    #: torque: it keeps no history (``history_size`` 0), its force outputs (``fn``, ``ft``, ``fn_off``,
    #: ``kn``, ``a``, ``touch``, ``bond``) are left as the symmetric terms set them, and the torque it adds
    #: to ``c.torque`` follows the side it is evaluated from (it reads ``c.Ri``, ``c.Ii`` or ``c.wi``:
    #: constant directional torque rolling). A model whose terms are all pair-symmetric or
    #: ``per_side_torque`` is still evaluated once per pair (the half list): the owner's visit applies
    #: such a term twice, to the owner's record and to the partner's mirrored record
    #: (:meth:`ContactModel.evaluate_pair`), so each sphere gets the torque of its own side.
    per_side_torque: ClassVar[bool] = False

    def __init_subclass__(cls, abstract: bool = False, **kw):
        super().__init_subclass__(**kw)
        if abstract:
            return
        where = f"term class {cls.__module__}.{cls.__qualname__}"
        keys = dict(DECLARATIONS)
        slot = vars(cls).get("slot", getattr(cls, "slot", None))
        if slot in SLOTS:
            keys.update(SLOT_DECLARATIONS.get(slot, {}))
        missing = [k for k in keys if not _declared(cls, k)]
        if missing:
            raise TypeError(f"{where}: missing declaration{'s' if len(missing) > 1 else ''} "
                            + "; ".join(f"{k} ({keys[k]})" for k in missing))
        checks.choice(where, "slot", cls.slot, SLOTS, exc=TypeError)
        if not (isinstance(cls.name, str) and cls.name.isidentifier()):
            checks.fail(where, "name", cls.name, None, "must be a Python identifier (the TOML name)", exc=TypeError)
        for k in ("pair_symmetric", "applies_torque", "needs_rotation", "cohesive", "per_side_torque"):
            if not isinstance(getattr(cls, k), bool):
                checks.fail(where, k, getattr(cls, k), None, "must be True or False", exc=TypeError)
        h = cls.history_size
        if isinstance(h, bool) or not isinstance(h, int) or h < 0:
            checks.fail(where, "history_size", h, "count", "must be an integer >= 0", exc=TypeError)
        par = cls.history_parity
        if not isinstance(par, tuple) or len(par) != h or any(v not in (1, -1) or isinstance(v, bool) for v in par):
            checks.fail(where, "history_parity", par, None,
                        f"must be a tuple of {h} entries, each +1 or -1 (one per history real)", exc=TypeError)
        if "exponent" in keys:
            checks.number(where, "exponent", cls.exponent, "-", lo=0.0, lo_open=True)
        props = cls.pair_properties
        if not isinstance(props, tuple):
            checks.fail(where, "pair_properties", props, None, "must be a tuple", exc=TypeError)
        names = []
        for p in props:
            if isinstance(p, PairProperty):
                declare_pair_property(p)
                names.append(p.name)
            elif isinstance(p, str) and p in PAIR_PROPERTIES:
                names.append(p)
            else:
                checks.name(where, "pair_properties", p, PAIR_PROPERTIES, what="pair property", exc=TypeError)
        cls.pair_properties = tuple(names)
        if "requires" not in vars(cls):
            cls.requires = tuple(names)
        if not callable(getattr(cls, "apply", None)):
            raise TypeError(f"{where}: no apply(self, c, h) (a @ti.func)")
        if cls.coefficient_names and cls.coefficients is Term.coefficients:
            raise TypeError(f"{where}: coefficient_names={cls.coefficient_names!r} but no coefficients(pair)")
        old = _REGISTRY.get(cls.name)
        if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
            raise TypeError(f"{where}: name={cls.name!r} is taken by {old.__module__}.{old.__qualname__}")
        _REGISTRY[cls.name] = cls

    @classmethod
    def examples(cls) -> tuple:
        """Instances that ``tests/test_term_conformance.py`` checks: one per option that changes a
        declaration or a code path. Default ``(cls(),)``; a term whose constructor needs arguments, or
        whose options change ``pair_symmetric`` or the history, overrides it."""
        return (cls(),)

    def parity(self) -> tuple:
        """:attr:`history_parity` for this instance's :attr:`history_size`."""
        par = tuple(self.history_parity)
        if self.history_size > len(par):
            raise RuntimeError(f"{type(self).__name__}: history_size={self.history_size} but history_parity has "
                               f"{len(par)} entries")
        return par[:self.history_size]

    def coefficients(self, pair: PairProperties) -> Sequence[float]:
        """Per-pair coefficients (same order as :attr:`coefficient_names`) from mixed properties."""
        return ()

    def reach(self, coeffs: np.ndarray, radius_max: float) -> float:
        """Largest surface gap [m] at which this term still acts, for a coefficient row ``coeffs`` and
        the largest particle radius ``radius_max`` [m]. Default 0 (contact only)."""
        return 0.0

    # -- engine side ------------------------------------------------------------------------------
    hoff: int = 0          # offset of this term's history in the contact history vector (set by the model)

    def _allocate(self, n_mat: int, real, table: np.ndarray):
        self.table = ti.field(real, shape=(n_mat, n_mat, max(1, table.shape[2])))
        if table.shape[2]:
            self.table.from_numpy(np.ascontiguousarray(table))

    def _fill(self, table: np.ndarray):
        if table.shape[2]:
            self.table.from_numpy(np.ascontiguousarray(table))

    def describe(self) -> dict:
        """A JSON-able description (class name and constructor options) for output files."""
        d = {"type": self.name}
        for k, v in vars(self).items():
            if not k.startswith("_") and k not in ("table", "hoff", "requires", "history_size", "pair_symmetric",
                                                       "per_side_torque") \
                    and isinstance(v, (int, float, str, bool)):
                d[k] = v
        return d

    def __repr__(self):
        opts = ", ".join(f"{k}={v!r}" for k, v in self.describe().items() if k != "type")
        return f"{self.name}({opts})"


class ContactModel:
    """A contact law composed of one term per slot.

    Parameters (keyword-only): ``normal`` (required), ``damping``, ``cohesion`` (a term or a tuple of
    terms), ``tangential``, ``rolling``, ``twisting``. Slots evaluate in the order of :data:`SLOTS`.
    """

    def __init__(self, *, normal: Term, damping: Term | None = None, tangential: Term | None = None,
                 rolling: Term | None = None, twisting: Term | None = None, cohesion=None):
        given = {"normal": normal, "damping": damping, "tangential": tangential, "rolling": rolling,
                 "twisting": twisting}
        coh = () if cohesion is None else (tuple(cohesion) if isinstance(cohesion, (tuple, list)) else (cohesion,))
        if normal is None:
            raise ValueError("ContactModel: a normal term is required")
        for slot, term in [*given.items(), *(("cohesion", t) for t in coh)]:
            if term is None:
                continue
            if not isinstance(term, Term):
                checks.fail("ContactModel", slot, term, None, f"must be a {slot} term (a models.Term); "
                            f"registered: {sorted(registered_terms(slot))}", exc=TypeError)
            if term.slot != slot:
                checks.fail("ContactModel", slot, term, None, f"is a {term.slot} term; {slot} terms: "
                            f"{sorted(registered_terms(slot))}", exc=TypeError)
            extra = [k for k in term.requires if k not in term.pair_properties]
            if extra:
                raise TypeError(f"ContactModel: {term.name}.requires reads {extra}, which its class does not "
                                f"declare in pair_properties {term.pair_properties}")
            term.parity()
            if term.per_side_torque and not term.pair_symmetric and (term.history_size or not term.applies_torque):
                raise TypeError(f"ContactModel: {term.name} declares per_side_torque=True, which needs "
                                f"history_size=0 (has {term.history_size}) and applies_torque=True (has "
                                f"{term.applies_torque}): the partner's side is evaluated on a mirrored record "
                                f"without a history of its own")
        # each model owns copies of its terms: a term object given to two models must not share the
        # history offset (hoff) or the coefficient table of one of them
        cp = lambda t: None if t is None else copy.copy(t)  # noqa: E731
        normal, damping, tangential, rolling, twisting = map(cp, (normal, damping, tangential, rolling, twisting))
        coh = tuple(copy.copy(t) for t in coh)
        self.normal, self.damping, self.tangential = normal, damping, tangential
        self.rolling, self.twisting, self.cohesion = rolling, twisting, coh
        ordered = [normal, damping, *coh, tangential, rolling, twisting]
        self.terms = tuple(t for t in ordered if t is not None)
        # terms whose law depends on the normal term (the damping's exponent, the LIGGGHTS rolling
        # form's elastic force) bind to it here, once, for every user of the model
        for t in self.terms:
            if t is not normal and hasattr(t, "_bind"):
                t._bind(normal)
        off = 0
        for t in self.terms:
            t.hoff = off
            off += t.history_size
        self.history_size = off

    # static feature flags -------------------------------------------------------------------------
    @property
    def needs_rotation(self) -> bool:
        return any(t.needs_rotation for t in self.terms)

    @property
    def has_history(self) -> bool:
        return self.history_size > 0

    @property
    def cohesive(self) -> bool:
        return any(t.cohesive for t in self.terms)

    @property
    def applies_torque(self) -> bool:
        """True if a term adds a torque of its own (``c.torque``: rolling, twisting)."""
        return any(t.applies_torque for t in self.terms)

    @property
    def pair_symmetric(self) -> bool:
        """True if every term is pair-symmetric (see :attr:`Term.pair_symmetric`)."""
        return all(t.pair_symmetric for t in self.terms)

    @property
    def once_per_pair(self) -> bool:
        """True if the model can be evaluated once per pair (the half neighbour list): every term is
        pair-symmetric or gives each side its own torque (:attr:`Term.per_side_torque`)."""
        return all(t.pair_symmetric or t.per_side_torque for t in self.terms)

    def history_parity(self) -> tuple:
        """Sign of each real of the contact history seen from the other side of a pair."""
        out = ()
        for t in self.terms:
            out += t.parity()
        return out

    def required_properties(self) -> dict:
        return {t.name: tuple(t.requires) for t in self.terms}

    def describe(self) -> dict:
        d = {"normal": self.normal.describe()}
        for slot in ("damping", "tangential", "rolling", "twisting"):
            t = getattr(self, slot)
            d[slot] = None if t is None else t.describe()
        d["cohesion"] = [t.describe() for t in self.cohesion]
        return d

    def __repr__(self):
        return "ContactModel(" + ", ".join(repr(t) for t in self.terms) + ")"

    # build ----------------------------------------------------------------------------------------
    def _tables(self, pairs: list[list[PairProperties]], active=None):
        """Coefficient tables for every term; raises one ValueError listing every missing property.
        ``active[a][b]`` False marks pairs that never meet (wall–wall): their rows stay zero."""
        n = len(pairs)
        missing = []
        tables = []
        for t in self.terms:
            tab = np.zeros((n, n, len(t.coefficient_names)))
            for a in range(n):
                for b in range(n):
                    if active is not None and not active[a][b]:
                        continue
                    pp = pairs[a][b]
                    bad = [k for k in t.requires
                           if pp.get(k) is None or (isinstance(pp.get(k), float) and math.isnan(pp.get(k)))]
                    if bad:
                        why = [pp.undefined[k] for k in bad if k in getattr(pp, "undefined", {})]
                        missing.append(f"{t.name} needs {', '.join(bad)} for the pair ({pp.a!r}, {pp.b!r})"
                                       + "".join(f"\n    {w}" for w in why))
                        continue
                    row = t.coefficients(pp)
                    if len(row) != len(t.coefficient_names):
                        raise RuntimeError(f"{type(t).__name__}.coefficients returned {len(row)} values")
                    tab[a, b, :] = row
            tables.append(tab)
        if missing:
            raise ValueError("contact model cannot be built; missing pair properties:\n  - "
                             + "\n  - ".join(dict.fromkeys(missing)))
        return tables

    def reach(self, tables, radius_max: float) -> float:
        """Largest gap [m] beyond touch at which any term acts, over all material pairs."""
        r = 0.0
        for t, tab in zip(self.terms, tables):
            n = tab.shape[0]
            for a in range(n):
                for b in range(n):
                    r = max(r, float(t.reach(tab[a, b], radius_max)))
        return r

    @ti.func
    def evaluate(self, c, h):
        for t in ti.static(self.terms):
            c, h = t.apply(c, h)
        return c, h

    @ti.func
    def evaluate_pair(self, c, h, Rj, Ij, wj):
        """One evaluation of a pair for both sides (:attr:`once_per_pair` models): ``c`` is the record
        from i's side; ``Rj`` [m], ``Ij`` [kg m^2] and ``wj`` [rad/s] are j's radius, moment of inertia
        and (predicted) angular velocity. Returns ``(c, h, tj)``: the record of i's side (``c.torque``:
        the terms' torque on i [N m]), the pair's history (seen from i) and ``tj`` [N m], the terms'
        torque on j. A pair-symmetric term's torque on j is minus its torque on i; a
        :attr:`Term.per_side_torque` term is applied a second time to j's side of the record (n, vt, ft,
        wrel negated; Ri, Ii, wi and the material indices j's), with the outputs of the terms before it,
        exactly what evaluating the pair from j would give it. The forces are i's (j gets their
        negative)."""
        tj = c.torque * 0.0
        for t in ti.static(self.terms):
            if ti.static(t.pair_symmetric and t.applies_torque):
                # its own torque apart (a term adds to c.torque: 0 + x is x, then t0 + x is what the
                # term adding to t0 gives), minus it on j
                t0 = c.torque
                c.torque = tj * 0.0
                c, h = t.apply(c, h)
                x = c.torque
                c.torque = t0 + x
                tj -= x
            elif ti.static(t.pair_symmetric):
                c, h = t.apply(c, h)
            else:
                cj = c
                cj.n = -c.n
                cj.vt = -c.vt
                cj.ft = -c.ft
                cj.wrel = -c.wrel
                cj.wi = wj
                cj.Ri = Rj
                cj.Ii = Ij
                cj.mi = c.mj
                cj.mj = c.mi
                cj.torque = tj
                c, h = t.apply(c, h)
                cj, hj = t.apply(cj, h)
                tj = cj.torque
        return c, h, tj
