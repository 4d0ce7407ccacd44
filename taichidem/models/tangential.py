"""Tangential friction terms (slot ``tangential``)."""
from __future__ import annotations

import math

import taichi as ti

from .. import fmath

from .. import checks
from .base import Term
from .restitution import beta

__all__ = ["TangentialMindlin", "TangentialRegularizedCoulomb"]


@ti.data_oriented
class TangentialMindlin(Term):
    """Mindlin no-slip tangential spring and dashpot with a Coulomb limit (Hertz–Mindlin).

    ``S_t = 8 G* sqrt(R* δ)`` = 8 G* a [N/m]; spring ``F_s = -S_t δ_t`` [N], dashpot
    ``F_d = -C_t sqrt(S_t m*) v_t`` [N] with ``C_t = -2 sqrt(5/6) β(e)`` (0 with ``damping=False``);
    Coulomb limit ``μ |F_n + F_off|`` [N] (``F_n`` the total normal force, damping included, ``F_off`` the
    cohesive part, so the limit uses the repulsive force). ``δ_t`` [m] is the accumulated tangential
    displacement (3 history reals): each step it is rotated onto the current tangent plane keeping its
    length, then ``v_t dt`` is added; it is cleared when the contact ends. Pair properties:
    ``effective_shear_modulus`` G* [Pa], ``friction`` μ [-], ``restitution`` e [-].

    What the Coulomb limit caps, and what is left in the spring while sliding (``sliding=``):

    * ``"edem"`` (default, this term's behaviour before the option existed; EDEM's Hertz–Mindlin as
      documented: the tangential force is limited by μ F_n): the total ``F_t = F_s + F_d`` is capped,
      ``|F_t| ≤ μ|F_n|``, and when capped the spring is reset to ``δ_t = -F_t / S_t`` (the spring alone
      then carries the limit).
    * ``"liggghts"``: LIGGGHTS-PUBLIC 3.8 ``tangential_model history`` (``src/tangential_model_history.h``):
      the test is on the spring alone. If ``|F_s| > μ|F_n|`` the spring is rescaled to the limit
      (``shear = -F_t/kt``, so ``|S_t δ_t| = μ|F_n|``) and the dashpot is dropped: ``F_t = F_s``, of
      magnitude μ|F_n|. Otherwise ``F_t = F_s + F_d``, *not* capped (a sticking contact with a fast
      tangential velocity can exceed μ|F_n|). LIGGGHTS's Fn there is its total normal force (damping
      included), as here.
    * ``"lammps"``: LAMMPS ``pair granular`` ``tangential mindlin`` (``src/GRANULAR/pair_granular.cpp``,
      ``contact_tangential_models.cpp`` ``TangentialMindlin::calculate_forces``): the total
      ``F_s + F_d`` is capped at μ F_ncrit (F_ncrit = |F_n total| for Hertz), the dashpot is kept, and the
      spring is set to ``δ_t = -(F_t + C_t sqrt(S_t m*) v_t) / S_t``, so that spring plus dashpot equal
      the capped force. (For JKR and DMT LAMMPS's F_ncrit is the elastic force plus 2 F_pull-off,
      without damping; here the limit is ``μ |F_n + F_off|`` in every option.)

    All three share the spring update above (LIGGGHTS adds v_t dt first and then projects without
    restoring the length; LAMMPS rotates keeping the length, as here) and give |F_t| = μ|F_n| in
    steady gross sliding; they differ while the dashpot force is comparable to the limit (onset of
    sliding, impacts) and in the spring left after sliding (``tests/test_conventions.py``).
    """
    slot = "tangential"
    name = "TangentialMindlin"
    pair_properties = ("effective_shear_modulus", "friction", "restitution")
    history_size = 3
    history_parity = (-1, -1, -1)     # the tangential displacement flips with the side
    pair_symmetric = True
    applies_torque = False
    needs_rotation = True
    cohesive = False
    coefficient_names = ("G_star", "mu", "C_t")
    SLIDING = ("edem", "liggghts", "lammps")

    def __init__(self, *, damping: bool = True, sliding: str = "edem"):
        if sliding not in self.SLIDING:
            checks.choice("TangentialMindlin", "sliding", sliding, self.SLIDING)
        self.damping = bool(damping)
        self.sliding = str(sliding)

    @classmethod
    def examples(cls):
        return (cls(),)

    def coefficients(self, pair):
        ct = -2.0 * math.sqrt(5.0 / 6.0) * beta(pair["restitution"]) if self.damping else 0.0
        return (pair["effective_shear_modulus"], pair["friction"], ct)

    @ti.func
    def apply(self, c, h):
        o = ti.static(self.hoff)
        s = ti.Vector([h[o], h[o + 1], h[o + 2]])
        ft = ti.Vector([0.0, 0.0, 0.0])
        if c.touch:
            G = self.table[c.mi, c.mj, 0]
            mu = self.table[c.mi, c.mj, 1]
            Ct = self.table[c.mi, c.mj, 2]
            # rotate the spring onto the current tangent plane keeping its length (one square root)
            l0 = s.dot(s)
            if l0 > 0:
                s -= s.dot(c.n) * c.n
                l1 = s.dot(s)
                if l1 > 0:
                    s *= ti.sqrt(l0 / l1)
            s += c.vt * c.dt
            kt = 8.0 * G * c.a
            lim = mu * ti.abs(c.fn + c.fn_off)
            fd = -Ct * ti.sqrt(kt * c.ms) * c.vt
            if ti.static(self.sliding == "liggghts"):
                ft = -kt * s
                f2 = ft.dot(ft)
                if f2 > lim * lim:      # spring beyond the limit: rescale it, no dashpot while sliding
                    ft *= lim / ti.sqrt(f2)
                    s = ft * (-1.0 / kt)
                else:
                    ft += fd
            else:
                ft = -kt * s + fd
                f2 = ft.dot(ft)
                if f2 > lim * lim:          # Coulomb test on squares: a sticking contact needs no norm
                    ft *= lim / ti.sqrt(f2)
                    if kt > 0:
                        if ti.static(self.sliding == "lammps"):
                            s = (ft - fd) * (-1.0 / kt)
                        else:
                            s = ft * (-1.0 / kt)
                    else:
                        s *= 0.0
        else:
            s *= 0.0
        h[o], h[o + 1], h[o + 2] = s[0], s[1], s[2]
        c.ft += ft
        return c, h


@ti.data_oriented
class TangentialRegularizedCoulomb(Term):
    """History-free regularised Coulomb friction (the GranOO IN718 paper):
    ``F_t = -μ tanh(|v_t| / v_reg) |F_n + F_off| v_t/|v_t|`` [N]. ``v_reg`` [m/s] sets the regularisation."""
    slot = "tangential"
    name = "TangentialRegularizedCoulomb"
    pair_properties = ("friction",)
    history_size = 0
    history_parity = ()
    pair_symmetric = True
    applies_torque = False
    needs_rotation = True
    cohesive = False
    coefficient_names = ("mu",)

    def __init__(self, *, v_reg: float = 1e-4):
        self.v_reg = checks.number("TangentialRegularizedCoulomb", "v_reg", v_reg, "m/s", lo=0.0, lo_open=True)

    def coefficients(self, pair):
        return (pair["friction"],)

    @ti.func
    def apply(self, c, h):
        if c.touch:
            mu = self.table[c.mi, c.mj, 0]
            vm = c.vt.norm()
            if vm > 0:
                c.ft += -mu * fmath.tanh(vm / self.v_reg) * ti.abs(c.fn + c.fn_off) * c.vt / vm
        return c, h
