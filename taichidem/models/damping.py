"""Normal dissipation (slot ``damping``)."""
from __future__ import annotations

import math

import taichi as ti

from .base import Term
from .restitution import damping_coefficient

__all__ = ["DampingRestitution"]


@ti.data_oriented
class DampingRestitution(Term):
    """Viscous normal damping ``F_d = -C sqrt(S_n m*) v_n`` [N] set from the pair ``restitution`` e.

    ``S_n`` is the normal stiffness of the normal term and ``m*`` the effective mass. With the default
    ``clip=True`` the total normal force of a non-cohesive model is kept ``>= 0`` (damping never pulls
    spheres together) and C is calibrated (``models.restitution``) so that a head-on impact returns
    exactly the input e, for Hertz and Hooke alike. With ``clip=False`` C is the closed form: EDEM's
    ``-2 sqrt(5/6) β`` (Hertz) or ``-2 β`` (Hooke, the GranOO IN718 paper), β = ln e / sqrt(ln² e + π²), and the
    force may turn slightly attractive near separation, which also returns the input e exactly.
    For cohesive normal terms (JKR, DMT) the force is never clipped.

    What it takes from the normal term (bound once, when the ``ContactModel`` is built): ``exponent``,
    the normal term's declared force exponent p of ``F ∝ δ^p`` (1.5 for Hertz, JKR and DMT, 1 for Hooke;
    see ``models.SLOT_DECLARATIONS``). The calibrated C depends on it: the same e needs a different C
    for a Hertzian and a linear spring (``models.restitution.damping_coefficient(e, exponent=p)``); and
    ``normal_cohesive`` (the normal term's ``cohesive``), which turns the clip off. Both appear in
    ``describe()``.
    """
    slot = "damping"
    name = "DampingRestitution"
    pair_properties = ("restitution",)
    history_size = 0
    history_parity = ()
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = False
    coefficient_names = ("C",)

    def __init__(self, *, clip: bool = True):
        self.clip = bool(clip)
        self.exponent = 1.5
        self.normal_cohesive = False

    def _bind(self, normal):
        """Take the force exponent (``normal.exponent``) and ``normal.cohesive`` of the model's normal term."""
        self.exponent = float(normal.exponent)
        self.normal_cohesive = bool(normal.cohesive)

    def coefficients(self, pair):
        e = pair["restitution"]
        clip = self.clip and not self.normal_cohesive
        return (float(damping_coefficient(e, exponent=self.exponent, clip=clip)[0]),)

    @ti.func
    def apply(self, c, h):
        if c.touch:
            C = self.table[c.mi, c.mj, 0]
            c.fn += -C * ti.sqrt(c.kn * c.ms) * c.vn
            if ti.static(self.clip and not self.normal_cohesive):
                c.fn = ti.max(c.fn, 0.0)
        return c, h
