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

from ..materials import PairProperties

__all__ = ["Term", "ContactModel", "contact_type", "SLOTS"]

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


class Term:
    """Base class of a contact term. Subclasses set the class attributes and implement
    :meth:`coefficients` (host, per material pair) and ``apply`` (a ``@ti.func``)."""

    slot: ClassVar[str] = ""
    #: pair properties (see ``materials.MIXING_RULES``) this term reads
    requires: ClassVar[tuple] = ()
    #: names of the per-pair coefficients (columns of the table)
    coefficient_names: ClassVar[tuple] = ()
    #: history reals per contact
    history_size: ClassVar[int] = 0
    #: True if the term produces torque (then rotation is integrated)
    needs_rotation: ClassVar[bool] = False
    #: True if the term can attract (normal cohesion or a cohesion term)
    cohesive: ClassVar[bool] = False
    #: True if evaluating the term from the side of j gives exactly the mirrored result: it reads only
    #: pair-symmetric inputs (delta, Rs, ms, vn, dt, is_wall, the normal/cohesion outputs) or ones
    #: that flip sign with the side (n, vt, ft, wrel, the history of parity -1), does not read ``Ri``,
    #: ``Ii`` or ``wi``, and any ``c.torque`` it adds is exactly the negative seen from j (then set
    #: :attr:`applies_torque`). A model whose terms are all pair-symmetric is evaluated once per pair
    #: (engine pair buffer); otherwise from both sides.
    pair_symmetric: ClassVar[bool] = False
    #: True if the term adds to ``c.torque`` (rolling, twisting): the pair buffer then also stores it
    applies_torque: ClassVar[bool] = False

    def history_parity(self) -> tuple:
        """Sign of each history real seen from the other side of a pair (+1 symmetric, -1 flips)."""
        return (1,) * self.history_size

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
        d = {"type": type(self).__name__}
        for k, v in vars(self).items():
            if not k.startswith("_") and k not in ("table", "hoff") and isinstance(v, (int, float, str, bool)):
                d[k] = v
        return d

    def __repr__(self):
        opts = ", ".join(f"{k}={v!r}" for k, v in self.describe().items() if k != "type")
        return f"{type(self).__name__}({opts})"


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
        for slot, term in given.items():
            if term is not None and (not isinstance(term, Term) or term.slot != slot):
                raise TypeError(f"ContactModel: {slot}={term!r} is not a {slot} term")
        for term in coh:
            if not isinstance(term, Term) or term.slot != "cohesion":
                raise TypeError(f"ContactModel: cohesion={term!r} is not a cohesion term")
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

    def history_parity(self) -> tuple:
        """Sign of each real of the contact history seen from the other side of a pair."""
        out = ()
        for t in self.terms:
            par = tuple(int(v) for v in t.history_parity())
            if len(par) != t.history_size:
                raise RuntimeError(f"{type(t).__name__}.history_parity has {len(par)} entries, "
                                   f"expected {t.history_size}")
            out += par
        return out

    def required_properties(self) -> dict:
        return {type(t).__name__: tuple(t.requires) for t in self.terms}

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
                        missing.append(f"{type(t).__name__} needs {', '.join(bad)} for the pair "
                                       f"({pp.a!r}, {pp.b!r})")
                        continue
                    row = t.coefficients(pp)
                    if len(row) != len(t.coefficient_names):
                        raise RuntimeError(f"{type(t).__name__}.coefficients returned {len(row)} values")
                    tab[a, b, :] = row
            tables.append(tab)
        if missing:
            raise ValueError("contact model cannot be built; missing material properties:\n  - "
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
