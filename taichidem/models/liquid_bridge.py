"""Capillary (pendular liquid bridge) cohesion after Mikami et al. (1998), as used in Chakraborty's thesis
(slot ``cohesion``).

Helpers (pure python, also importable from here): :func:`relative_humidity_to_moisture`,
:func:`moisture_to_bridge_volume`, :func:`mikami_force` (see ``models.liquid``).
"""

import math

import taichi as ti

from .. import fmath

from .. import checks
from .base import Term
from .liquid import (WALL_B_LOG, mikami_coefficients, mikami_force, mikami_rupture_distance,
                     moisture_to_bridge_volume, relative_humidity_to_moisture)

__all__ = ["CohesionLiquidBridge", "relative_humidity_to_moisture", "moisture_to_bridge_volume",
           "mikami_force", "mikami_rupture_distance"]


@ti.data_oriented
class CohesionLiquidBridge(Term):
    """Mikami liquid-bridge force (physics-notes §6), an attraction acting along the normal.

    ``F = π R γ_l F̂`` [N], ``F̂ = exp(A ĥ + B) + C``, ``V̂ = V_b/R³``, ``ĥ = h/R`` with h the surface
    gap [m] (0 while overlapping), γ_l the pair ``surface_tension`` [N/m], θ the pair
    ``contact_angle`` [rad] and V_b the pair ``liquid_volume`` [m³] (bridge volume per contact: use
    :func:`moisture_to_bridge_volume` to derive it from a moisture content, or ``Scene.set_pair``).
    R is R_eff = 2R* (Chakraborty, thesis, eq 2.23) for two spheres and the sphere radius R_i for a sphere–wall
    contact (``c.is_wall`` selects the sphere–wall fit). A, B, C and the rupture distance ĥ_c are the
    sphere–sphere / sphere–wall fits of the notes, except the ln V̂ coefficient of the wall B term,
    ``wall_b_log`` (default -0.012, Mikami's value; the seed's -0.12 violates the 4πRγ_l limit — see
    ``models.liquid.WALL_B_LOG``).

    Hysteresis (1 history real, the bridge flag): the bridge forms at contact (δ ≥ 0), persists while
    the gap is at most h_c = R ĥ_c, ruptures beyond it and re-forms only on re-contact. While it acts:
    ``fn -= F``, ``fn_off += F`` (friction limits use the repulsive part), ``bond = 1``; ``touch`` is
    left to the normal term (a bridge across a gap has no contact area). No viscous (lubrication) force.
    ``reach`` = the largest rupture distance: the sphere–wall h_c for R = radius_max, and the
    sphere–sphere h_c, which grows as R_eff^{-0.02} for a fixed V_b, evaluated at R_eff = radius_max/100
    (valid for size ratios up to 1:100; beyond, a bridge would be cut slightly early by the neighbour
    cut-off).
    """
    slot = "cohesion"
    name = "CohesionLiquidBridge"
    pair_properties = ("surface_tension", "contact_angle", "liquid_volume")
    history_size = 1
    history_parity = (1,)     # the bridge flag
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = True
    coefficient_names = ("gamma_l", "theta", "V_b")

    def __init__(self, *, wall_b_log: float = WALL_B_LOG):
        self.wall_b_log = checks.number("CohesionLiquidBridge", "wall_b_log", wall_b_log, "-")

    def coefficients(self, pair):
        return (pair["surface_tension"], pair["contact_angle"], pair["liquid_volume"])

    def reach(self, coeffs, radius_max):
        g, th, V = (float(x) for x in coeffs)
        if g <= 0 or V <= 0:
            return 0.0
        hw = mikami_rupture_distance(radius_max, V, th, wall=True)
        hs = mikami_rupture_distance(radius_max * 1e-2, V, th, wall=False)
        return max(hw, hs) * (1.0 + 1e-9)

    @ti.func
    def apply(self, c, h):
        o = ti.static(self.hoff)
        g = self.table[c.mi, c.mj, 0]
        th = self.table[c.mi, c.mj, 1]
        V = self.table[c.mi, c.mj, 2]
        flag = h[o]
        if g > 0 and V > 0:
            R = 2.0 * c.Rs
            if c.is_wall:
                R = c.Rs
            Vh = V / (R * R * R)
            lv = fmath.log(Vh)
            t2 = th * th
            A, B, C, hc = 0.0, 0.0, 0.0, 0.0
            if c.is_wall:
                A = -1.9 * fmath.pow(Vh, -0.51)
                B = (-0.016 * lv - 0.76) * t2 + ti.static(self.wall_b_log) * lv + 1.2
                C = 0.013 * lv + 0.18
                hc = (0.22 * th + 0.95) * fmath.pow(Vh, 0.32)
            else:
                A = -1.1 * fmath.pow(Vh, -0.53)
                B = (-0.34 * lv - 0.96) * t2 - 0.019 * lv + 0.48
                C = 0.0042 * lv + 0.078
                hc = (0.62 * th + 0.99) * fmath.pow(Vh, 0.34)
            hh = ti.max(-c.delta, 0.0) / R
            if c.delta >= 0:
                flag = 1.0
            if hh > hc:
                flag = 0.0
            if flag > 0.5:
                F = ti.math.pi * R * g * (fmath.exp(A * hh + B) + C)
                c.fn -= F
                c.fn_off += F
                c.bond = 1
        else:
            flag = 0.0
        if c.dt > 0:
            h[o] = flag
        return c, h
