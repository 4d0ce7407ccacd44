"""Per-particle (Love-Weber) and bin-averaged stress tensors.

The bin tensors are those of Chakraborty (thesis, *Computational Studies of the Effect of Moisture on
Powder Bed Quality in Metal Additive Manufacturing*), eqs 4.5-4.7.

Sign convention: **compression positive** (soil-mechanics convention) by default,

    sigma_p = -(1/V_p) sum_c s_c (x) f_c,        [sigma_p]_ab = -(1/V_p) sum_c s_c,a f_c,b

with s_c the branch vector from the particle centre to contact point c and f_c the force *on* the
particle at c. Two particles pressed together then have positive normal stress. Chakraborty's eq 4.5
(EDEM) has no minus sign, i.e. tension positive, and writes f_a s_b (the transpose; identical for a
particle in moment equilibrium): pass ``convention="tension_positive"`` to match EDEM's sign.
"""

from __future__ import annotations

import numpy as np

from taichidem.metrics._validation import as_box, as_pairs, as_per_item, as_points
from taichidem.metrics.flow import in_box

__all__ = ["particle_stress", "bin_stress", "axial_stresses"]

_CONVENTIONS = {"compression_positive": -1.0, "tension_positive": 1.0}


def _sign(convention: str) -> float:
    if convention not in _CONVENTIONS:
        raise ValueError(f"convention must be one of {sorted(_CONVENTIONS)}, got {convention!r}")
    return _CONVENTIONS[convention]


def particle_stress(positions, radii, pairs, forces, *, contact_points=None, periodic_y=None,
                    convention="compression_positive") -> np.ndarray:
    """Stress tensor of every particle from its contact forces (Love-Weber; Chakraborty's thesis, eq 4.5).

    Parameters
    ----------
    positions : array (N, 3) [m]
        Particle centres.
    radii : array (N,) or scalar [m]
        Radii; V_p = 4/3 pi r^3.
    pairs : array (M, 2) of int
        Contacts (i, j); j = -1 is a wall contact (then ``contact_points`` is required).
    forces : array (M, 3) [N]
        Force on particle i from j (or from the wall); j receives the opposite force.
    contact_points : array (M, 3) [m] or None
        Contact points. Default for particle pairs: the middle of the overlap on the line of
        centres, x_i + (r_i - delta/2) e_ij.
    periodic_y : float or None [m]
        Period of y: the partner is taken at its nearest image, contact points in i's frame.
    convention : {"compression_positive", "tension_positive"}
        Sign convention (see module docstring).

    Returns
    -------
    array (N, 3, 3) [Pa]
    """
    p = as_points("positions", positions)
    n = p.shape[0]
    r = as_per_item("radii", radii, n, unit="m", positive=True)
    e = as_pairs("pairs", pairs, n, allow_negative_second=True)
    f = np.asarray(forces, dtype=np.float64).reshape(-1, 3) if e.shape[0] else np.zeros((0, 3))
    if f.shape != (e.shape[0], 3):
        raise ValueError(f"forces must have shape ({e.shape[0]}, 3) in [N], got {np.shape(forces)}")
    sign = _sign(convention)
    wall = e[:, 1] < 0
    i = e[:, 0]
    j = np.maximum(e[:, 1], 0)
    xj = p[j].copy()
    if periodic_y is not None:
        period = float(periodic_y)
        xj[:, 1] -= period * np.round((xj[:, 1] - p[i, 1]) / period)
    if contact_points is None:
        if np.any(wall):
            raise ValueError("contact_points [m] are required when pairs contain wall contacts (j = -1)")
        d = xj - p[i]
        dist = np.linalg.norm(d, axis=1)
        if np.any(dist == 0.0):
            raise ValueError("two contacting particles share a centre: the contact point is undefined")
        overlap = r[i] + r[j] - dist
        xc = p[i] + (r[i] - 0.5 * overlap)[:, None] * d / dist[:, None]
    else:
        xc = as_points("contact_points", contact_points)
        if xc.shape != (e.shape[0], 3):
            raise ValueError(f"contact_points must have shape ({e.shape[0]}, 3) in [m], got {xc.shape}")
        if periodic_y is not None:
            xc = xc.copy()
            xc[:, 1] -= period * np.round((xc[:, 1] - p[i, 1]) / period)
    s_i = xc - p[i]
    s_j = xc - xj
    pp = ~wall
    owner = np.concatenate([i, j[pp]])
    branch = np.concatenate([s_i, s_j[pp]])
    force = np.concatenate([f, -f[pp]])
    moment = np.empty((n, 9))
    for a in range(3):
        for b in range(3):
            moment[:, 3 * a + b] = np.bincount(owner, weights=branch[:, a] * force[:, b], minlength=n)
    vol = 4.0 / 3.0 * np.pi * r ** 3
    return sign * moment.reshape(n, 3, 3) / vol[:, None, None]


def bin_stress(positions, radii, stresses, *, lo, hi, masses=None, velocities=None, include_kinetic=False,
               periodic_y=None, convention="compression_positive") -> np.ndarray:
    """Average stress of a box bin: (1/V) sum over particles with centre in the bin of sigma_p V_p (eq 4.6).

    With ``include_kinetic`` the kinetic (Reynolds) part (1/V) sum m_p v'_p (x) v'_p is added
    (compressive, so with the sign of the chosen convention), v' the velocity relative to the
    bin's mass-weighted mean velocity.

    Parameters
    ----------
    positions : array (N, 3) [m]
    radii : array (N,) or scalar [m]
    stresses : array (N, 3, 3) [Pa]
        Particle stresses from :func:`particle_stress` (same ``convention``).
    lo, hi : array (3,) [m]
        Bin corners; V = prod(hi - lo).
    masses : array (N,) [kg] or None
        Needed with ``include_kinetic``.
    velocities : array (N, 3) [m/s] or None
        Needed with ``include_kinetic``.
    include_kinetic : bool
    periodic_y : float or None [m]
        Period of y for the membership test.
    convention : {"compression_positive", "tension_positive"}

    Returns
    -------
    array (3, 3) [Pa]
    """
    p = as_points("positions", positions)
    n = p.shape[0]
    r = as_per_item("radii", radii, n, unit="m", positive=True)
    s = np.asarray(stresses, dtype=np.float64)
    if s.shape != (n, 3, 3):
        raise ValueError(f"stresses must have shape ({n}, 3, 3) in [Pa], got {s.shape}")
    sign = _sign(convention)
    lo_a, hi_a = as_box(lo, hi)
    vol_bin = float(np.prod(hi_a - lo_a))
    sel = in_box(p, lo=lo_a, hi=hi_a, periodic_y=periodic_y)
    vol = 4.0 / 3.0 * np.pi * r[sel] ** 3
    out = np.einsum("p,pab->ab", vol, s[sel]) / vol_bin
    if include_kinetic:
        if masses is None or velocities is None:
            raise ValueError("include_kinetic needs masses [kg] and velocities [m/s]")
        m = as_per_item("masses", masses, n, unit="kg", nonnegative=True)[sel]
        v = as_points("velocities", velocities, unit="m/s")
        if v.shape != p.shape:
            raise ValueError(f"velocities shape {v.shape} must match positions {p.shape}")
        v = v[sel]
        if m.sum() > 0.0:
            vp = v - (m[:, None] * v).sum(axis=0) / m.sum()
            out = out - sign * np.einsum("p,pa,pb->ab", m, vp, vp) / vol_bin
    return out


def axial_stresses(stress) -> np.ndarray:
    """Axial stress magnitudes T_i = sqrt(sigma_xi^2 + sigma_yi^2 + sigma_zi^2), i = x, y, z (eq 4.7).

    Parameters
    ----------
    stress : array (..., 3, 3) [Pa]

    Returns
    -------
    array (..., 3) [Pa]
        Norm of each column of the tensor (the traction on the plane normal to axis i).
    """
    s = np.asarray(stress, dtype=np.float64)
    if s.shape[-2:] != (3, 3):
        raise ValueError(f"stress must have shape (..., 3, 3) in [Pa], got {s.shape}")
    return np.sqrt(np.sum(s * s, axis=-2))
