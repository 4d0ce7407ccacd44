"""Normal elastic terms (slot ``normal``)."""
from __future__ import annotations

import taichi as ti

from .base import Term

__all__ = ["NormalHertz", "NormalHooke"]


@ti.data_oriented
class NormalHertz(Term):
    """Hertz normal force ``F_n = 4/3 E* sqrt(R*) δ^(3/2)`` [N], stiffness ``S_n = 2 E* sqrt(R* δ)`` [N/m].

    Needs the pair property ``effective_modulus`` E* [Pa] (from the materials' E and ν).
    """
    slot = "normal"
    name = "NormalHertz"
    pair_properties = ("effective_modulus",)
    history_size = 0
    history_parity = ()
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = False
    exponent = 1.5
    coefficient_names = ("E_star",)
    #: the law of the contact duration that ``dt="auto"`` uses: ``"hertz"``, t_c = 2.87 (m*^2 / (R* E*^2 v))^(1/5)
    #: (Johnson, 1985); ``"linear"``, t_c = pi sqrt(m* / k) of a linear spring
    contact_time_law = "hertz"

    def coefficients(self, pair):
        return (pair["effective_modulus"],)

    @ti.func
    def apply(self, c, h):
        if c.delta > 0:
            E = self.table[c.mi, c.mj, 0]
            a = ti.sqrt(c.Rs * c.delta)
            c.a = a
            c.kn = 2.0 * E * a
            c.fn = 4.0 / 3.0 * E * a * c.delta
            c.touch = 1
        return c, h


@ti.data_oriented
class NormalHooke(Term):
    """Linear spring ``F_n = k δ`` [N] (the GranOO IN718 paper), with k the pair property ``stiffness`` [N/m]."""
    slot = "normal"
    name = "NormalHooke"
    pair_properties = ("stiffness",)
    history_size = 0
    history_parity = ()
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = False
    exponent = 1.0
    coefficient_names = ("k",)
    contact_time_law = "linear"     # t_c = pi sqrt(m* / k) (see NormalHertz.contact_time_law)

    def coefficients(self, pair):
        return (pair["stiffness"],)

    @ti.func
    def apply(self, c, h):
        if c.delta > 0:
            k = self.table[c.mi, c.mj, 0]
            c.a = ti.sqrt(c.Rs * c.delta)
            c.kn = k
            c.fn = k * c.delta
            c.touch = 1
        return c, h
