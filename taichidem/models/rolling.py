"""Rolling resistance terms (slot ``rolling``).

Both terms read the pair property ``rolling_friction`` μ_r [-] (torque = μ_r × length × force). The
force is the repulsive normal force ``|fn + fn_off|`` [N] (for cohesive laws this is the LAMMPS
convention: the elastic part plus 2 F_pull-off for JKR, the Hertz part for DMT, the force without the
adhesion for cohesion terms), except in ``RollingConstantTorque(convention="liggghts")``, which uses
the elastic normal force k_n δ_n as LIGGGHTS does. The relative rolling angular velocity is the
tangential part of ω_i − ω_j (``ω_r = wrel - (wrel·n) n``); its normal part is twisting (see
``models.twisting``). Walls use ω_i − ω_wall (again except the ``liggghts`` convention: ω_i alone).
``RollingConstantTorque(convention="edem")`` applies each side's torque to its own particle only
(evaluated from both sides); ``RollingEPSD`` and the ``liggghts`` convention are pair-symmetric.
"""

import math

import taichi as ti

from .. import checks
from .base import Term

__all__ = ["RollingConstantTorque", "RollingEPSD"]


@ti.data_oriented
class RollingConstantTorque(Term):
    """Constant directional torque (rolling friction), in one of two named conventions.

    ``convention="edem"`` (default; EDEM "standard" rolling friction, type A, and this term's behaviour
    before the option existed): ``τ_i = -μ_r |F_n| R_i ω̂_r`` [N m], with ω̂_r the unit relative rolling
    angular velocity (the part of ω_i − ω_j normal to n; ω_i − ω_wall on a wall), |F_n| = ``|fn + fn_off|``
    the total normal force [N] (elastic + damping; the repulsive part for cohesive laws) and R_i [m]
    the radius of particle i (distance from its centre to the contact point). Each side of a pair
    applies its own torque to its own particle (evaluated from both sides, so not pair-symmetric); for
    two equal spheres each receives μ_r |F_n| R. On a plane this decelerates pure rolling at
    (5/7) μ_r g and stops the sphere after 7 v0² / (10 μ_r g) (``tests/test_rolling.py``,
    ``tests/test_conventions.py``).

    Limiter of the ``edem`` convention (no chatter): the torque may not reverse the relative rotation
    within one step, ``|τ_i| ≤ s I_i |ω_r| / dt``. With the engine's velocity Verlet (torques evaluated
    with the predicted ω(t+dt)) a capped torque acting alone gives the recursion
    u_{k+1} = u_k - s (1.5 u_k - 0.5 u_{k-1}) for the half-step ω: s = 1 leaves a neutral
    (never decaying) ±1 oscillation, s = 1/2 makes both roots |λ| < 1 (0.64, -0.39). A pair is
    evaluated from both sides and each side removes up to s of ω_r from its own particle, so each side
    uses s = 1/4 (the two add up to 1/2 for equal spheres); a wall uses s = 1/2 (``share_wall``,
    ``share_pair`` [-] override these). The cap makes the term safe at rest, but a constant directional
    torque cannot hold a *static* external torque: on an incline (tan θ < μ_r) it lets the sphere creep
    at |ω| = T_ext dt / (s I) (vanishing with dt). Use :class:`RollingEPSD` for static piles.

    ``convention="liggghts"``: LIGGGHTS-PUBLIC 3.8 ``rolling_friction cdt`` (``src/rolling_model_cdt.h``),
    exactly as that file computes it:

    * pair: ``w = ω_i − ω_j``, ``r = μ_r (k_n δ_n) R_eff w/|w|`` with ``R_eff = R_iR_j/(R_i+R_j)`` (= R*,
      ``c.Rs``), then the normal part is removed, ``r ← r − (r·n) n``; particle i receives ``−r`` and j
      ``+r`` (pair-symmetric: the pair is evaluated once on the half list). Note that w is normalised
      *before* the projection, so |τ| = μ_r k_n δ_n R_eff |w_⊥|/|w| (a twisting part of w shortens it).
    * wall: ``w = ω_i`` (the particle's own spin; the wall's rotation is not subtracted), lever arm
      ``sidata.cri = R_i − δ_n/2`` (set by ``src/surface_model_default.h`` for wall contacts), the same
      projection, ``−r`` on i.
    * ``k_n δ_n`` is the *elastic* normal force (``normal_model_hertz.h``: ``kn = 4/3 Y* sqrt(R* δ)``,
      ``Fn_contact = kn δn``; no damping): here ``k_n^tangent δ / p`` from the contact record, with p the
      normal term's force exponent: 1.5 for Hertz, JKR and DMT (whose ``kn`` is 2E*a, so this is
      4/3 E* a δ; for JKR a is the JKR contact radius), 1 for Hooke (k δ), taken from the normal term
      when the ``ContactModel`` is built (:meth:`_bind`); zero at δ ≤ 0 (a JKR neck).
    * no cap: the torque chatters (flips sign each step) on a sphere at rest, as LIGGGHTS's does.

    For equal spheres this pair torque is half the ``edem`` one (R_eff = R/2), and elastic instead of
    total normal force; on a wall the two differ by the lever arm R_i − δ/2 against R_i and the normal
    force. Pair property: ``rolling_friction`` μ_r [-].
    """
    slot = "rolling"
    name = "RollingConstantTorque"
    pair_properties = ("rolling_friction",)
    history_size = 0
    history_parity = ()
    pair_symmetric = False    # the instance says True for convention="liggghts"
    per_side_torque = True    # (convention="edem"; the instance says False for "liggghts")
    applies_torque = True
    needs_rotation = True
    cohesive = False
    coefficient_names = ("mu_r",)
    CONVENTIONS = ("edem", "liggghts")

    def __init__(self, *, convention: str = "edem", share_wall: float = 0.5, share_pair: float = 0.25):
        if convention not in self.CONVENTIONS:
            checks.choice("RollingConstantTorque", "convention", convention, self.CONVENTIONS)
        for k, v in (("share_wall", share_wall), ("share_pair", share_pair)):
            checks.number("RollingConstantTorque", k, v, "-", lo=0.0, hi=1.0, lo_open=True)
        self.convention = str(convention)
        self.share_wall = float(share_wall)
        self.share_pair = float(share_pair)
        # the LIGGGHTS form reads only pair-symmetric inputs and gives j exactly minus i's torque
        self.pair_symmetric = self.convention == "liggghts"
        # the EDEM form: each side's torque follows its own R_i, I_i and ω_r; no history, and the
        # forces are the other terms'. The half list applies it to both sides of a pair in one visit
        self.per_side_torque = self.convention == "edem"
        self._exponent = 1.5

    @classmethod
    def examples(cls):
        return (cls(), cls(convention="liggghts"))

    def _bind(self, normal):
        """Take the force exponent p of the ``normal`` term (F ∝ δ^p, ``exponent``; Hertz 1.5, Hooke 1):
        the ``liggghts`` convention's elastic normal force is ``kn δ / p``."""
        self._exponent = float(normal.exponent)

    def describe(self) -> dict:
        d = super().describe()
        d.pop("pair_symmetric", None)
        return d

    def coefficients(self, pair):
        return (pair["rolling_friction"],)

    @ti.func
    def apply(self, c, h):
        if ti.static(self.convention == "liggghts"):
            if c.touch:
                mur = self.table[c.mi, c.mj, 0]
                w = c.wrel
                lever = c.Rs
                if c.is_wall != 0:
                    w = c.wi
                    lever = c.Rs - 0.5 * c.delta
                wm = w.norm()
                if wm > 0 and mur > 0:
                    fel = c.kn * ti.max(c.delta, 0.0) * ti.static(1.0 / self._exponent)
                    r = (mur * fel * lever / wm) * w
                    r -= r.dot(c.n) * c.n
                    c.torque += -r
        else:
            if c.touch:
                mur = self.table[c.mi, c.mj, 0]
                wr = c.wrel - c.wrel.dot(c.n) * c.n
                wm = wr.norm()
                if wm > 0 and mur > 0:
                    M = mur * ti.abs(c.fn + c.fn_off) * c.Ri
                    if c.dt > 0:
                        share = ti.select(c.is_wall != 0, ti.static(self.share_wall), ti.static(self.share_pair))
                        M = ti.min(M, share * c.Ii * wm / c.dt)
                    c.torque += -M / wm * wr
        return c, h


@ti.data_oriented
class RollingEPSD(Term):
    """Elastic–plastic spring–dashpot rolling resistance (EDEM type C, Ai et al. 2011; LIGGGHTS ``epsd``-family).

    Spring torque ``M_k`` [N m] (3 history reals, the torque on i): each step it is projected onto the
    current tangent plane keeping its length, ``-k_r ω_r dt`` is added with
    ``k_r = 2.25 k_n μ_r² R*²`` [N m/rad] (k_n = ``c.kn``, the normal term's tangent stiffness, e.g.
    2E*a for Hertz), and it is capped at ``|M_k| ≤ μ_r R* |F_n|``. Viscous part (only while the spring
    is below the limit, Ai et al.'s f = 0 when fully mobilised): ``M_d = -2 η_r sqrt(I_r k_r) ω_r`` with
    η_r = ``damping_ratio`` (default 0.3, Ai et al.) and the rolling inertia
    ``I_r = 1.4 m* R_e²`` (R_e = 2R* for a pair, R_i for a wall: exactly I + m R² about the contact
    point for a wall, and the equal-sphere value for a pair; symmetric, so both sides agree). The
    total torque ``M_k + M_d`` is capped at the same limit μ_r R* |F_n| (otherwise the dashpot alone
    would apply many times the limit in the first steps of a fast-rolling contact, before the spring
    has wound up).
    Reset when the contact ends. Holds a sphere on an incline at rest iff tan θ ≤ μ_r (elastic
    deflection only, no creep).
    LIGGGHTS equivalent: ``rolling_friction epsd3`` with ``rollingStiffness`` 3.375 (= 2.25 × 1.5:
    LIGGGHTS multiplies its secant stiffness 4/3 E* a, this term the tangent stiffness 2 E* a), as
    used in ``benchmarks/bench_spreading_liggghts.py``.
    Pair-symmetric: every input is symmetric in i, j or flips sign with the side (ω_r, the spring),
    so the torque on j is exactly −M on i and a pair is evaluated once (the half neighbour list).
    """
    slot = "rolling"
    name = "RollingEPSD"
    pair_properties = ("rolling_friction",)
    history_size = 3
    history_parity = (-1, -1, -1)     # the spring torque on i is minus the one on j
    pair_symmetric = True
    applies_torque = True
    needs_rotation = True
    cohesive = False
    coefficient_names = ("mu_r",)

    def __init__(self, *, damping_ratio: float = 0.3):
        self.damping_ratio = checks.number("RollingEPSD", "damping_ratio", damping_ratio, "-", lo=0.0)

    def coefficients(self, pair):
        return (pair["rolling_friction"],)

    @ti.func
    def apply(self, c, h):
        o = ti.static(self.hoff)
        M = ti.Vector([h[o], h[o + 1], h[o + 2]])
        if c.touch:
            mur = self.table[c.mi, c.mj, 0]
            wr = c.wrel - c.wrel.dot(c.n) * c.n
            l0 = M.norm()
            M -= M.dot(c.n) * c.n
            l1 = M.norm()
            if l1 > 0:
                M *= l0 / l1
            kr = 2.25 * c.kn * mur * mur * c.Rs * c.Rs
            M += -kr * c.dt * wr
            lim = mur * c.Rs * ti.abs(c.fn + c.fn_off)
            Mt = M
            mm = M.norm()
            if mm > lim:
                M *= lim / mm
                Mt = M
            else:
                Re = c.Rs * 2.0
                if c.is_wall:
                    Re = c.Rs
                Ir = 1.4 * c.ms * Re * Re
                Mt = M - 2.0 * ti.static(self.damping_ratio) * ti.sqrt(Ir * kr) * wr
                mt = Mt.norm()
                if mt > lim:
                    Mt *= lim / mt
            c.torque += Mt
        else:
            M *= 0.0
        h[o], h[o + 1], h[o + 2] = M[0], M[1], M[2]
        return c, h
