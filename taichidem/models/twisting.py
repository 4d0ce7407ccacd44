"""Twisting (torsion) resistance (slot ``twisting``)."""

import math

import taichi as ti

from .. import checks
from .base import Term

__all__ = ["TwistingSDS"]

_LIMITS = {"marshall": 2.0 / 3.0, "hertz": 3.0 * math.pi / 16.0, "twisting_friction": None}


@ti.data_oriented
class TwistingSDS(Term):
    """Spring–dashpot–slider on the relative twist angle θ_T = ∫ Ω_T dt (LAMMPS ``twisting``, as in the
    LAMMPS granular slides on powder spreading).

    ``Ω_T = (ω_i - ω_j)·n`` [rad/s] (wall: ω_wall), θ_T [rad] is the 1 history real. Torque on i
    ``M = -(k_tw θ_T + c_tw Ω_T) n`` [N m] with

    * ``k_tw = 0.5 k_t a²`` [N m/rad], k_t = 8 G* a the Mindlin tangential stiffness (LAMMPS
      ``twisting marshall``), a the contact radius from the normal term;
    * ``c_tw = 2 η sqrt(k_tw I_t)`` with η = ``damping_ratio`` (default 0.3) and the twisting inertia
      ``I_t = 0.4 m* R_e²`` (R_e = 2R* for a pair, R_i for a wall: I/2 for two equal spheres, I for a
      sphere on a wall; symmetric in i, j);
    * slider ``|M| ≤ M_max = κ a |F_n + F_off|`` (the repulsive normal force): ``limit="marshall"``
      (default) κ = (2/3) μ with μ the pair ``friction`` (Marshall 2009, LAMMPS); ``limit="hertz"``
      κ = (3π/16) μ, the exact full-slip torque of a Hertzian contact; ``limit="twisting_friction"``
      κ = μ_tw, the pair ``twisting_friction`` [-] (Marshall's value is μ_tw = 2μ/3).

    In sliding the spring is reset to θ_T = -M/k_tw so that it holds exactly the limit. Both sides of a
    pair see the same Ω_T and θ_T, so the torques are exactly opposite. A sphere spinning about the
    contact normal stops after I ω0 / M_max. Pair properties: ``effective_shear_modulus`` and
    ``friction`` or ``twisting_friction``.
    """
    slot = "twisting"
    name = "TwistingSDS"
    pair_properties = ("effective_shear_modulus", "friction", "twisting_friction")
    history_size = 1
    history_parity = (1,)     # θ_T is the same seen from both sides
    pair_symmetric = True     # the torque along n flips with n
    applies_torque = True
    needs_rotation = True
    cohesive = False
    coefficient_names = ("G_star", "kappa")

    def __init__(self, *, limit: str = "marshall", damping_ratio: float = 0.3):
        self.limit = checks.choice("TwistingSDS", "limit", limit, sorted(_LIMITS))
        self.damping_ratio = checks.number("TwistingSDS", "damping_ratio", damping_ratio, "-", lo=0.0)
        self.requires = ("effective_shear_modulus", "twisting_friction" if limit == "twisting_friction"
                         else "friction")

    def coefficients(self, pair):
        if self.limit == "twisting_friction":
            kappa = pair["twisting_friction"]
        else:
            kappa = _LIMITS[self.limit] * pair["friction"]
        return (pair["effective_shear_modulus"], kappa)

    @ti.func
    def apply(self, c, h):
        o = ti.static(self.hoff)
        th = h[o]
        if c.touch:
            G = self.table[c.mi, c.mj, 0]
            kap = self.table[c.mi, c.mj, 1]
            W = c.wrel.dot(c.n)
            th += W * c.dt
            a = c.a
            k = 0.5 * (8.0 * G * a) * a * a
            Re = c.Rs * 2.0
            if c.is_wall:
                Re = c.Rs
            It = 0.4 * c.ms * Re * Re
            M = -k * th - 2.0 * ti.static(self.damping_ratio) * ti.sqrt(k * It) * W
            lim = kap * a * ti.abs(c.fn + c.fn_off)
            if ti.abs(M) > lim:
                M = lim if M > 0 else -lim
                th = -M / k if k > 0 else 0.0
            c.torque += M * c.n
        else:
            th = 0.0
        h[o] = th
        return c, h
