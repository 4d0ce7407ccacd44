"""Tangential friction terms (slot ``tangential``)."""
from __future__ import annotations

import math

import taichi as ti

from .base import Term
from .restitution import beta

__all__ = ["TangentialMindlin", "TangentialRegularizedCoulomb"]


@ti.data_oriented
class TangentialMindlin(Term):
    """Mindlin no-slip tangential spring with Coulomb limit (EDEM's Hertz–Mindlin).

    ``S_t = 8 G* sqrt(R* δ)`` [N/m], ``F_t = -S_t δ_t - C_t sqrt(S_t m*) v_t`` with
    ``C_t = -2 sqrt(5/6) β(e)`` and ``|F_t| <= μ |F_n + F_off|`` (``F_off``: cohesive part, so the limit
    uses the repulsive force). ``δ_t`` [m] is the accumulated tangential displacement (3 history reals):
    each step it is rotated onto the current tangent plane keeping its length, ``v_t dt`` is added, and
    in gross sliding it is reset to ``-F_t / S_t`` so that the spring force equals the limit. It is
    cleared when the contact ends. Pair properties: ``effective_shear_modulus`` G* [Pa], ``friction``
    μ [-], ``restitution`` e [-]. Set ``damping=False`` to drop the tangential dashpot.
    """
    pair_symmetric = True
    slot = "tangential"
    requires = ("effective_shear_modulus", "friction", "restitution")
    coefficient_names = ("G_star", "mu", "C_t")
    history_size = 3
    needs_rotation = True

    def __init__(self, *, damping: bool = True):
        self.damping = bool(damping)

    def history_parity(self):
        return (-1, -1, -1)        # the tangential displacement flips with the side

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
            ft = -kt * s - Ct * ti.sqrt(kt * c.ms) * c.vt
            lim = mu * ti.abs(c.fn + c.fn_off)
            f2 = ft.dot(ft)
            if f2 > lim * lim:          # Coulomb test on squares: a sticking contact needs no norm
                ft *= lim / ti.sqrt(f2)
                if kt > 0:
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
    """History-free regularised Coulomb friction (seed 003, GranOO):
    ``F_t = -μ tanh(|v_t| / v_reg) |F_n + F_off| v_t/|v_t|`` [N]. ``v_reg`` [m/s] sets the regularisation."""
    pair_symmetric = True
    slot = "tangential"
    requires = ("friction",)
    coefficient_names = ("mu",)
    needs_rotation = True

    def __init__(self, *, v_reg: float = 1e-4):
        if not (v_reg > 0 and math.isfinite(v_reg)):
            raise ValueError(f"TangentialRegularizedCoulomb: v_reg={v_reg} [m/s] must be > 0")
        self.v_reg = float(v_reg)

    def coefficients(self, pair):
        return (pair["friction"],)

    @ti.func
    def apply(self, c, h):
        if c.touch:
            mu = self.table[c.mi, c.mj, 0]
            vm = c.vt.norm()
            if vm > 0:
                c.ft += -mu * ti.tanh(vm / self.v_reg) * ti.abs(c.fn + c.fn_off) * c.vt / vm
        return c, h
