"""Cohesive normal laws (JKR, DMT) and cohesion terms (constant adhesion, LIGGGHTS sjkr).

Surface-energy convention (one for all of taichidem)
---------------------------------------------------
The pair property ``surface_energy`` γ [J/m²] is the γ of the EDEM and LAMMPS JKR force law
(physics-notes §4)::

    F(a) = 4 E* a³ / (3 R*) - 4 sqrt(π γ E*) a^{3/2}          [N, positive repulsive]
    δ(a) = a² / R* - 2 sqrt(π γ a / E*)                       [m, positive overlap]

so that the load-controlled JKR pull-off force is **3 π γ R***. Conversions:

* classical JKR/DMT written with the work of adhesion w [J/m²]: ``w = 2 γ`` (pull-off 1.5 π w R*);
* DMT with this γ: constant attraction ``4 π γ R*`` (= 2 π w R*), see :class:`NormalDMT`;
* the GranOO IN718 paper: constant adhesion ``γ R*``: :class:`CohesionConstantAdhesion` with ``factor=1``
  uses the same number γ (its pull-off is then 1/(3π) of the JKR one with the same γ);
* LIGGGHTS ``sjkr``/``sjkr2`` cohesion energy density ``k_coh`` [J/m³] is not a surface energy:
  :class:`CohesionSJKR` takes it as a parameter. (For a Hertzian contact with π a² = π R* δ,
  sjkr gives F = k_coh π R* δ, which has no pull-off at touch; there is no exact conversion to γ.)

Characteristic JKR points (with ℓ = (R* γ² / E*²)^{1/3}): zero force at a0³ = 9πγR*²/E*; at first
touch (δ = 0) F = -(8/3)πγR*; maximum pull 3πγR* at δ ≈ -1.2277 ℓ; fixed-grip point (minimum of δ(a))
a_fg³ = πγR*²/(4E*), δ_fg ≈ -2.5537 ℓ, F_fg = -(5/3)πγR*; EDEM critical gap δ_c ≈ 0.99654 δ_fg
(a_c on the unstable branch, F(a_c) = -1.5πγR*); on the stable branch at δ_c the force is ≈ -1.832πγR*.

Note (physics-notes §8): the spreading studies reduce E by ~100×; cohesive behaviour (pull-off distance ∝ E*^{-2/3},
bond energy) is *not* invariant under that reduction.
"""

import math

import taichi as ti

from .. import fmath

from .. import checks
from .base import Term

__all__ = ["NormalJKR", "NormalDMT", "CohesionConstantAdhesion", "CohesionSJKR", "jkr_curve",
           "JKR_CRITICAL_XI", "JKR_CRITICAL_DELTA", "JKR_FIXED_GRIP_DELTA"]

# Dimensionless JKR: with a_s = (π γ R*² / E*)^{1/3}, δ_s = a_s² / R*, F_s = π γ R*, ξ = a/a_s, s = sqrt(ξ):
#   δ/δ_s = s⁴ - 2 s,   F/F_s = (4/3) s⁶ - 4 s³.
_S_FG = 0.5 ** (1.0 / 3.0)                     # stable/unstable branch point (fixed grip), ξ_fg³ = 1/4
JKR_FIXED_GRIP_DELTA = _S_FG ** 4 - 2 * _S_FG  # δ_fg/δ_s ≈ -1.19055
JKR_CRITICAL_XI = (4.5 * (0.75 - 1.0 / math.sqrt(2.0))) ** (1.0 / 3.0)   # EDEM a_c / a_s
JKR_CRITICAL_DELTA = JKR_CRITICAL_XI ** 2 - 2.0 * math.sqrt(JKR_CRITICAL_XI)  # δ_c/δ_s ≈ -1.18643


# The stable branch s(d) of s⁴ - 2s = d for 0 ≤ d < 2^24 - 2 as a table of degree-4 polynomials, one per
# eighth of an octave of y = d + 2 (a bin is found from y's float64 exponent and its three top mantissa
# bits); one Newton step takes the table's error (≤ 1e-8 relative) to round-off. 184 rows of
# (y_lo, 1/width, c0..c4), 10 kB.
_TAB_BINS, _TAB_DEG, _TAB_EMAX = 8, 4, 24
_TAB_SHIFT = 52 - (_TAB_BINS.bit_length() - 1)     # y's top mantissa bits that number its bin
_TAB_D_MAX = 2.0 ** _TAB_EMAX - 2.0
_TAB = {}


def _branch_root(d):
    """s on the stable branch for an array of d ≥ δ_fg/δ_s (numpy, float64): the closed form of
    :meth:`NormalJKR._solve` and two Newton steps (round-off)."""
    import numpy as np
    d = np.maximum(np.asarray(d, dtype=float), JKR_FIXED_GRIP_DELTA)
    u = np.cbrt(0.25 + np.sqrt(np.maximum(1.0 / 16.0 + d ** 3 / 27.0, 0.0)))
    w = d / (3.0 * u)
    X = u * u + d / 3.0 + w * w
    r = np.sqrt(1.0 / X)
    s = 0.5 * (r + np.sqrt(np.maximum(4.0 * r * X - r * r, 0.0)))
    for _ in range(2):
        s3 = s ** 3
        s = s - (s3 * s - 2.0 * s - d) / (4.0 * s3 - 2.0)
    return np.maximum(s, _S_FG)


def branch_table():
    """The table of the stable branch (see above): a ``(184, 7)`` float64 array, built once per process
    from :func:`_branch_root` at each bin's Chebyshev nodes."""
    import numpy as np
    if "t" not in _TAB:
        k = _TAB_DEG + 1
        tn = 0.5 - 0.5 * np.cos(np.pi * (np.arange(k) + 0.5) / k)       # Chebyshev nodes in [0, 1]
        V = np.vander(tn, k, increasing=True)
        rows = []
        for e in range(1, _TAB_EMAX):
            for b in range(_TAB_BINS):
                lo, hi = 2.0 ** e * (1 + b / _TAB_BINS), 2.0 ** e * (1 + (b + 1) / _TAB_BINS)
                c = np.linalg.solve(V, _branch_root(lo + tn * (hi - lo) - 2.0))
                rows.append([lo, 1.0 / (hi - lo), *c])
        _TAB["t"] = np.array(rows)
    return _TAB["t"]


def jkr_curve(a, R, E, gamma):
    """Analytic JKR law: ``(delta [m], force [N])`` at contact radius ``a`` [m] (numpy arrays work) for
    R* [m], E* [Pa], γ [J/m²] (taichidem's convention, pull-off 3πγR*)."""
    import numpy as np
    a = np.asarray(a, dtype=float)
    delta = a ** 2 / R - 2.0 * np.sqrt(math.pi * gamma * a / E)
    force = 4.0 * E * a ** 3 / (3.0 * R) - 4.0 * np.sqrt(math.pi * gamma * E) * a ** 1.5
    return delta, force


def _delta_scale(R, E, gamma):
    """δ_s = (π γ R*² / E*)^{2/3} / R* [m]."""
    return (math.pi * gamma * R * R / E) ** (2.0 / 3.0) / R


@ti.data_oriented
class NormalJKR(Term):
    """JKR normal force as in EDEM's "Hertz–Mindlin with JKR" and LAMMPS ``jkr`` (slot ``normal``).

    ``F(a) = 4E*a³/(3R*) - 4 sqrt(πγE*) a^{3/2}`` [N] (positive repulsive) with the contact radius a [m]
    solved from the overlap ``δ = a²/R* - 2 sqrt(πγa/E*)`` on the stable branch a > a_fg
    (s⁴ - 2s = δ/δ_s from a table of the branch on the CPU and CUDA in f64, else in closed form by
    Ferrari and Cardano, then one Newton step, no loop: ~1e-14 relative in f64, the length scale's cube
    root; δ is clamped at δ_fg so nothing can turn NaN). γ is the pair ``surface_energy`` [J/m²] with the convention of this module (pull-off
    3πγR*); ``effective_modulus`` E* [Pa]. A pair with γ = 0 is plain Hertz.

    Modes:

    * ``hysteretic=False`` (default, EDEM "V1"): the JKR force acts whenever δ > δ_c, the EDEM critical
      gap (δ_c ≈ -1.18643 (πγR*²/E*)^{2/3}/R*), also on approach: two spheres snap together at δ_c.
    * ``hysteretic=True``: a bond forms at touch (δ ≥ 0) and breaks when δ < δ_c (1 history real: the
      bond flag). An approaching unbonded pair feels nothing until touch.

    Outputs: ``fn`` the JKR force, ``a`` the contact radius, ``touch = bond = 1`` while the JKR force
    acts (the neck is a contact area even at δ < 0), ``kn = 2 E* a`` — the Hertz stiffness at the same
    contact radius, used by ``DampingRestitution`` (the true branch slope dF/dδ diverges at the
    fixed-grip point, so it is not used), and ``fn_off = 2 F_pull-off = 6πγR*`` (LAMMPS: the Coulomb and
    rolling limits use |F_n + 2 F_pull-off|, which stays > 0 on the whole stable branch).
    ``reach`` = |δ_c| for the largest R* (a sphere against a wall: R* = radius_max).
    """
    slot = "normal"
    name = "NormalJKR"
    pair_properties = ("effective_modulus", "surface_energy")
    history_size = 1
    history_parity = (1,)     # the bond flag (used with hysteretic=True; history_size is 0 otherwise)
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = True
    exponent = 1.5
    coefficient_names = ("E_star", "gamma")

    def __init__(self, *, hysteretic: bool = False):
        self.hysteretic = bool(hysteretic)
        self.history_size = 1 if self.hysteretic else 0

    @classmethod
    def examples(cls):
        return (cls(), cls(hysteretic=True))

    def _allocate(self, n_mat, real, table):
        super()._allocate(n_mat, real, table)
        # the branch table (CPU and CUDA in float64: its bin is read from the float64 bits); elsewhere
        # the closed form alone
        from .. import runtime
        self._use_table = real == ti.f64 and not runtime.is_gfx()
        if self._use_table:
            t = branch_table()
            self._tab = ti.field(real, t.shape)
            self._tab.from_numpy(t)

    def coefficients(self, pair):
        return (pair["effective_modulus"], pair["surface_energy"])

    def reach(self, coeffs, radius_max):
        E, g = float(coeffs[0]), float(coeffs[1])
        if g <= 0:
            return 0.0
        return abs(JKR_CRITICAL_DELTA) * _delta_scale(radius_max, E, g) * (1.0 + 1e-6)

    @ti.func
    def _solve(self, dh, dh3):
        """s = sqrt(a/a_s) on the stable branch for the dimensionless overlap dh = δ/δ_s (and its cube
        dh3, computed without a cube root, so that Cardano's root below does not wait for δ_s's): the
        largest real root of s⁴ - 2s - d = 0 (d = max(dh, δ_fg/δ_s)), from the branch table where it
        covers d (:func:`branch_table`), else in closed form (Ferrari: s⁴ - 2s - d =
        (s² + m)² - 2m (s + 1/(2m))² when m solves the resolvent cubic m³ + d m - 1/2 = 0, whose
        discriminant 1/16 + d³/27 is ≥ 0 on the whole stable branch, so Cardano gives its one real root
        m > 0; then s = (√(2m) + √(4/√(2m) - 2m))/2), polished by a Newton step. With
        u = ∛(1/4 + √(1/16 + d³/27)) and w = d/(3u), Cardano's m = u - w is taken as the equal
        1/(2X), X = u² + d/3 + w² (u³ - w³ = 1/2), which subtracts no nearly equal numbers for either
        sign of d (X ≥ (u² + w²)/2) and gives 4/√(2m) = 4√(2m) X without a division."""
        d = ti.max(dh, ti.static(JKR_FIXED_GRIP_DELTA))
        s = d * 0.0
        if ti.static(self._use_table):
            if d >= 0.0 and d < ti.static(_TAB_D_MAX):
                s = self._from_table(d)
            else:
                s = self._closed_form(d, dh3)
        else:
            s = self._closed_form(d, dh3)
        # one Newton step takes the closed form's ~4e-15 or the table's ≤ 1e-8 (relative) to round-off
        s3 = s * s * s
        gp = 4.0 * s3 - 2.0
        if gp > 0.0:
            s -= (s3 * s - 2.0 * s - d) / gp
        return ti.max(s, ti.static(_S_FG))

    @ti.func
    def _closed_form(self, d, dh3):
        """Ferrari/Cardano (see :meth:`_solve`) for d ≥ δ_fg/δ_s, without the Newton step."""
        d3 = ti.max(dh3, ti.static(JKR_FIXED_GRIP_DELTA ** 3))
        u = fmath.cbrt(0.25 + ti.sqrt(ti.max(1.0 / 16.0 + d3 * (1.0 / 27.0), 0.0)))
        w = d / (3.0 * u)
        X = u * u + d * (1.0 / 3.0) + w * w
        m = 0.5 / X
        r = ti.sqrt(2.0 * m)
        return 0.5 * (r + ti.sqrt(ti.max(4.0 * r * X - 2.0 * m, 0.0)))

    @ti.func
    def _from_table(self, d):
        """The branch table's polynomial for 0 ≤ d < 2^24 - 2 (float64): bin from y = d + 2's exponent
        (≥ 1) and its top three mantissa bits."""
        y = d + 2.0
        b = ti.bit_cast(y, ti.u64)
        i = ti.cast((b >> ti.u64(52)) - ti.u64(1024), ti.i32) * ti.static(_TAB_BINS) \
            + ti.cast((b >> ti.u64(_TAB_SHIFT)) & ti.u64(_TAB_BINS - 1), ti.i32)
        t = (y - self._tab[i, 0]) * self._tab[i, 1]
        p = self._tab[i, 2 + _TAB_DEG]
        for k in ti.static(range(_TAB_DEG - 1, -1, -1)):
            p = self._tab[i, 2 + k] + t * p
        return p

    @ti.func
    def apply(self, c, h):
        E = self.table[c.mi, c.mj, 0]
        g = self.table[c.mi, c.mj, 1]
        R = c.Rs
        if g > 0:
            # a_s³ = πγR*²/E* = R*²/k and (δ/δ_s)³ = δ³k²/R* with k = E*/(πγ): the critical-gap test and
            # the solve's own cube root need no cube root of a_s first
            Fs = ti.math.pi * g * R
            k = E / (ti.math.pi * g)
            dh3 = c.delta * c.delta * c.delta * (k * k / R)
            act = 0
            if ti.static(self.hysteretic):
                o = ti.static(self.hoff)
                flag = h[o]
                if c.delta >= 0:
                    flag = 1.0
                if dh3 < ti.static(JKR_CRITICAL_DELTA ** 3):
                    flag = 0.0
                if c.dt > 0:
                    h[o] = flag
                act = 1 if flag > 0.5 else 0
            else:
                act = 1 if dh3 >= ti.static(JKR_CRITICAL_DELTA ** 3) else 0
            if act:
                a_s = fmath.cbrt(R * R / k)
                s = self._solve(c.delta * R / (a_s * a_s), dh3)
                s3 = s * s * s
                a = a_s * s * s
                c.fn = Fs * (4.0 / 3.0 * s3 * s3 - 4.0 * s3)
                c.a = a
                c.kn = 2.0 * E * a
                c.fn_off += 6.0 * Fs
                c.touch = 1
                c.bond = 1
        elif c.delta > 0:
            a = ti.sqrt(R * c.delta)
            c.a = a
            c.kn = 2.0 * E * a
            c.fn = 4.0 / 3.0 * E * a * c.delta
            c.touch = 1
        return c, h


@ti.data_oriented
class NormalDMT(Term):
    """DMT normal force (slot ``normal``): Hertz minus a constant ``F_DMT = 4πγR*`` [N] (= 2πwR* with
    the work of adhesion w = 2γ; γ the pair ``surface_energy`` [J/m²] in the JKR convention of this
    module).

    ``F = 4/3 E* sqrt(R*) δ^{3/2} - 4πγR*`` while δ > 0 (``touch = 1``, ``a = sqrt(R*δ)``,
    ``kn = 2E*a``). With ``gap > 0`` [m] the constant attraction also acts at surface gaps
    0 ≤ -δ < gap (no contact area there: ``touch = 0``, so no damping or friction), which smooths the
    snap-in; default 0 (contact only, then the pull-off force is exactly 4πγR*, reached as δ → 0⁺).
    ``bond = 1`` while the attraction acts; ``fn_off += 4πγR*`` so the friction limits see the Hertz
    part. No history. ``reach = gap``.
    """
    slot = "normal"
    name = "NormalDMT"
    pair_properties = ("effective_modulus", "surface_energy")
    history_size = 0
    history_parity = ()
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = True
    exponent = 1.5
    coefficient_names = ("E_star", "gamma")

    def __init__(self, *, gap: float = 0.0):
        self.gap = checks.number("NormalDMT", "gap", gap, "m", lo=0.0)

    def coefficients(self, pair):
        return (pair["effective_modulus"], pair["surface_energy"])

    def reach(self, coeffs, radius_max):
        return self.gap if float(coeffs[1]) > 0 else 0.0

    @ti.func
    def apply(self, c, h):
        E = self.table[c.mi, c.mj, 0]
        g = self.table[c.mi, c.mj, 1]
        fa = 4.0 * ti.math.pi * g * c.Rs
        if c.delta > 0:
            a = ti.sqrt(c.Rs * c.delta)
            c.a = a
            c.kn = 2.0 * E * a
            c.fn = 4.0 / 3.0 * E * a * c.delta - fa
            c.fn_off += fa
            c.touch = 1
            if g > 0:
                c.bond = 1
        elif ti.static(self.gap > 0):
            if g > 0 and -c.delta < ti.static(self.gap):
                c.fn = -fa
                c.fn_off += fa
                c.bond = 1
        return c, h


@ti.data_oriented
class CohesionConstantAdhesion(Term):
    """Constant adhesion (slot ``cohesion``), the GranOO IN718 paper, eq 5: an attraction
    ``F_a = factor · γ R*`` [N] while the normal term reports a contact (``touch``), with γ the pair
    ``surface_energy`` [J/m²]. That study uses ``factor = 1`` ("γ taken as the whole constant"): default.
    ``factor = 3π`` gives the JKR pull-off and ``4π`` the DMT one for the same γ.
    ``fn -= F_a``, ``fn_off += F_a`` (limits use the repulsive part), ``bond = 1``. No history, no reach.
    Pair the term with a non-clipping damping (``DampingRestitution(clip=False)``) if the damping must
    not be clipped before the adhesion is added (the clip happens in the damping slot, before cohesion).
    """
    slot = "cohesion"
    name = "CohesionConstantAdhesion"
    pair_properties = ("surface_energy",)
    history_size = 0
    history_parity = ()
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = True
    coefficient_names = ("gamma",)

    def __init__(self, *, factor: float = 1.0):
        self.factor = checks.number("CohesionConstantAdhesion", "factor", factor, "-", lo=0.0)

    def coefficients(self, pair):
        return (self.factor * pair["surface_energy"],)

    @ti.func
    def apply(self, c, h):
        if c.touch:
            fa = self.table[c.mi, c.mj, 0] * c.Rs
            if fa > 0:
                c.fn -= fa
                c.fn_off += fa
                c.bond = 1
        return c, h


@ti.data_oriented
class CohesionSJKR(Term):
    """LIGGGHTS ``sjkr``-type cohesion (slot ``cohesion``): ``F = k_coh · A`` [N] attractive while in
    contact (δ > 0), with ``k_coh`` [J/m³ = N/m²] the cohesion energy density (a constructor parameter:
    there is no such pair property yet) and the contact area A [m²]:

    * ``area="sjkr2"`` (default): ``A = 2π R* δ``, the area of the sphere–sphere (or sphere–plane)
      intersection circle, i.e. LIGGGHTS ``sjkr`` to first order in δ/R (the option name is historical:
      LIGGGHTS-PUBLIC's ``sjkr2`` takes twice this area for a sphere pair; compared side by side in
      ``benchmarks/results/spreading_liggghts.md``);
    * ``area="hertz"``: ``A = π a²`` with a the contact radius of the normal term (Hertz: π R* δ).

    The exact lens area of sjkr needs both radii, which the contact record does not carry (R_j is only
    known through R*, and recovering it breaks bit-identical pair arithmetic). ``fn -= F``,
    ``fn_off += F``, ``bond = 1``. Not JKR: no pull-off at touch.
    """
    slot = "cohesion"
    name = "CohesionSJKR"
    pair_properties = ()
    history_size = 0
    history_parity = ()
    pair_symmetric = True
    applies_torque = False
    needs_rotation = False
    cohesive = True

    def __init__(self, *, k_coh: float, area: str = "sjkr2"):
        self.k_coh = checks.number("CohesionSJKR", "k_coh", k_coh, "J/m^3", lo=0.0)
        checks.choice("CohesionSJKR", "area", area, ("sjkr2", "hertz"))
        self.area = area

    @classmethod
    def examples(cls):
        return (cls(k_coh=2e5),)

    @ti.func
    def apply(self, c, h):
        if c.touch and c.delta > 0:
            A = 0.0
            if ti.static(self.area == "sjkr2"):
                A = 2.0 * ti.math.pi * c.Rs * c.delta
            else:
                A = ti.math.pi * c.a * c.a
            f = ti.static(self.k_coh) * A
            c.fn -= f
            c.fn_off += f
            c.bond = 1
        return c, h
