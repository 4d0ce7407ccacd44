"""Damping coefficient that reproduces a requested coefficient of restitution exactly.

For a normal force ``F = K δ^p`` (Hooke p = 1, Hertz p = 3/2) with stiffness ``S = dF/dδ = p K δ^(p-1)``
and a viscous force ``F_d = C sqrt(S m*) dδ/dt``, scaling ``δ = δ0 x``, ``t = t0 τ`` with
``δ0 = (m* v0² / K)^(1/p+1)`` and ``t0 = δ0 / v0`` gives the impact-speed-independent equation

    x'' = -x^p - C sqrt(p) x^((p-1)/2) x',      x(0) = 0, x'(0) = 1,

whose exit speed ``-x'`` at ``x = 0`` is the restitution ``e(C)``. When the total normal force is kept
non-negative (``clip=True``: damping never pulls the spheres together, the physical choice used by
taichidem's ``DampingRestitution``), ``e(C)`` has no closed form; it is tabulated here once per process by
integrating that equation with RK4 for a fine grid of ``C`` and inverted by interpolation (the Thornton et
al. 2013 approach: a corrected damping law so that the input restitution is the measured one).

For ``p = 1`` without clipping the exact result is ``C = -2 ln e / sqrt(ln² e + π²)`` (the GranOO IN718 paper), which
the tests use to check the tabulation.
"""
from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["damping_coefficient", "restitution_from_coefficient", "beta", "build_table"]

_E_MIN = 0.01


def _rhs(x, v, C, p, clip):
    xp = np.maximum(x, 0.0)
    f = xp ** p + C * math.sqrt(p) * xp ** (0.5 * (p - 1.0)) * v
    if clip:
        f = np.maximum(f, 0.0)
    return -f


def restitution_from_coefficient(C, *, exponent: float = 1.5, clip: bool = True,
                                 dtau: float = 5e-4, tau_max: float = 400.0) -> np.ndarray:
    """Coefficient of restitution [-] for dimensionless damping coefficients ``C`` (array) [-]."""
    C = np.atleast_1d(np.asarray(C, dtype=float))
    p = float(exponent)
    x = np.zeros_like(C)
    v = np.ones_like(C)
    e = np.full_like(C, np.nan)
    alive = np.ones(C.shape, bool)
    n_steps = int(tau_max / dtau)
    h = dtau
    for _ in range(n_steps):
        idx = np.nonzero(alive)[0]
        if idx.size == 0:
            break
        xs, vs, Cs = x[idx], v[idx], C[idx]
        k1x, k1v = vs, _rhs(xs, vs, Cs, p, clip)
        k2x, k2v = vs + 0.5 * h * k1v, _rhs(xs + 0.5 * h * k1x, vs + 0.5 * h * k1v, Cs, p, clip)
        k3x, k3v = vs + 0.5 * h * k2v, _rhs(xs + 0.5 * h * k2x, vs + 0.5 * h * k2v, Cs, p, clip)
        k4x, k4v = vs + h * k3v, _rhs(xs + h * k3x, vs + h * k3v, Cs, p, clip)
        xn = xs + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        vn = vs + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        out = xn <= 0.0
        if out.any():
            # crossing: linear interpolation of the velocity at x = 0
            s = xs[out] / np.maximum(xs[out] - xn[out], 1e-300)
            e[idx[out]] = -(vs[out] + s * (vn[out] - vs[out]))
            alive[idx[out]] = False
        x[idx], v[idx] = xn, vn
    return e


@functools.lru_cache(maxsize=8)
def _table(exponent: float, clip: bool):
    """(e increasing, C) for the clipped law, from the stored table (see :func:`build_table`)."""
    from . import _restitution_table as tab
    if not clip:
        raise ValueError("unclipped damping has a closed form; no table")
    e = np.asarray({1.0: tab.E_HOOKE, 1.5: tab.E_HERTZ}[float(exponent)])
    C = np.linspace(0.0, tab.C_MAX, tab.N)
    return e[::-1].copy(), C[::-1].copy()


def build_table(exponent: float, *, n: int = 961, c_max: float = 12.0, dtau: float = 1e-4):
    """Recompute the stored e(C) table for the clipped law (slow: about a minute). Returns (C, e)."""
    C = np.linspace(0.0, c_max, n)
    return C, restitution_from_coefficient(C, exponent=exponent, clip=True, dtau=dtau)


def beta(restitution: float) -> float:
    """EDEM's β = ln e / sqrt(ln² e + π²) [-] (negative for e < 1)."""
    le = math.log(restitution)
    return le / math.sqrt(le * le + math.pi ** 2)


def damping_coefficient(restitution, *, exponent: float = 1.5, clip: bool = True) -> np.ndarray:
    """Dimensionless damping coefficient ``C`` [-] in ``F_d = C sqrt(S_n m*) v_n`` giving ``restitution``.

    ``exponent`` is the power of the elastic normal force (1 Hooke, 1.5 Hertz). Without clipping the
    closed forms are exact: Hertz (EDEM) ``C = -2 sqrt(5/6) β``, Hooke ``C = -2 β``. With clipping the
    stored table (RK4, dτ = 1e-4, 961 nodes) is inverted by 4-point Lagrange interpolation; the tests
    check the result against a fresh integration to 1e-5 in e.
    """
    e = np.atleast_1d(np.asarray(restitution, dtype=float))
    if np.any(~np.isfinite(e)) or np.any(e <= 0.0) or np.any(e > 1.0):
        raise ValueError(f"restitution {e} must lie in (0, 1]")
    if np.any(e < _E_MIN):
        raise ValueError(f"restitution {e.min()} below the supported minimum {_E_MIN}")
    if not clip:
        b = np.array([-beta(x) for x in e])
        return (2.0 * math.sqrt(5.0 / 6.0) if float(exponent) == 1.5 else 2.0) * b
    et, Ct = _table(float(exponent), True)
    j = np.clip(np.searchsorted(et, e) - 1, 1, len(et) - 3)
    xs = np.stack([et[j - 1], et[j], et[j + 1], et[j + 2]])
    ys = np.stack([Ct[j - 1], Ct[j], Ct[j + 1], Ct[j + 2]])
    out = np.zeros_like(e)
    for a in range(4):
        term = ys[a].copy()
        for b in range(4):
            if a != b:
                term *= (e - xs[b]) / (xs[a] - xs[b])
        out += term
    return np.where(e >= 1.0, 0.0, out)
