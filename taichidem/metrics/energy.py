"""Kinetic energies and contact overlaps of a snapshot."""

from __future__ import annotations

import numpy as np

from taichidem.metrics._validation import as_pairs, as_per_item, as_points

__all__ = [
    "translational_kinetic_energy",
    "rotational_kinetic_energy",
    "contact_overlaps",
    "max_relative_overlap",
]


def translational_kinetic_energy(masses, velocities, *, per_particle=False):
    """Translational kinetic energy sum_i m_i |v_i|^2 / 2.

    Parameters
    ----------
    masses : array (N,) or scalar [kg]
    velocities : array (N, 3) [m/s]
    per_particle : bool
        Return the (N,) array instead of the total.

    Returns
    -------
    float or array (N,) [J]
    """
    v = as_points("velocities", velocities, unit="m/s")
    m = as_per_item("masses", masses, v.shape[0], unit="kg", nonnegative=True)
    e = 0.5 * m * np.einsum("ij,ij->i", v, v)
    return e if per_particle else float(e.sum())


def rotational_kinetic_energy(masses, radii, angular_velocities, *, inertia_factor=0.4, per_particle=False):
    """Rotational kinetic energy sum_i I_i |omega_i|^2 / 2 with I_i = inertia_factor m_i r_i^2.

    Parameters
    ----------
    masses : array (N,) or scalar [kg]
    radii : array (N,) or scalar [m]
    angular_velocities : array (N, 3) [rad/s]
    inertia_factor : float [-]
        2/5 for solid spheres (default), 2/3 for thin shells.
    per_particle : bool

    Returns
    -------
    float or array (N,) [J]
    """
    w = as_points("angular_velocities", angular_velocities, unit="rad/s")
    n = w.shape[0]
    m = as_per_item("masses", masses, n, unit="kg", nonnegative=True)
    r = as_per_item("radii", radii, n, unit="m", positive=True)
    k = float(inertia_factor)
    if not k > 0.0:
        raise ValueError(f"inertia_factor must be > 0, got {inertia_factor!r}")
    e = 0.5 * k * m * r * r * np.einsum("ij,ij->i", w, w)
    return e if per_particle else float(e.sum())


def contact_overlaps(positions, radii, pairs, *, periodic_y=None) -> np.ndarray:
    """Normal overlap delta = r_i + r_j - |x_i - x_j| of particle pairs (negative: a gap).

    Parameters
    ----------
    positions : array (N, 3) [m]
    radii : array (N,) or scalar [m]
    pairs : array (M, 2) of int
    periodic_y : float or None [m]
        Period of y (nearest image).

    Returns
    -------
    array (M,) [m]
    """
    p = as_points("positions", positions)
    r = as_per_item("radii", radii, p.shape[0], unit="m", positive=True)
    e = as_pairs("pairs", pairs, p.shape[0])
    d = p[e[:, 1]] - p[e[:, 0]]
    if periodic_y is not None:
        d[:, 1] -= float(periodic_y) * np.round(d[:, 1] / float(periodic_y))
    return r[e[:, 0]] + r[e[:, 1]] - np.linalg.norm(d, axis=1)


def max_relative_overlap(overlaps, pairs, radii, *, radius="min") -> float:
    """Largest overlap relative to a radius of the contact, max_c delta_c / R_c.

    Parameters
    ----------
    overlaps : array (M,) [m]
        Normal overlaps (as from :func:`contact_overlaps` or the engine).
    pairs : array (M, 2) of int
        Contacts; j = -1 is a wall contact, for which R = r_i.
    radii : array (N,) [m]
    radius : {"min", "mean", "effective"}
        R_c = min(r_i, r_j), (r_i + r_j)/2, or R* = r_i r_j / (r_i + r_j).

    Returns
    -------
    float [-]
        0 when there are no contacts.
    """
    rad = np.asarray(radii, dtype=np.float64)
    if rad.ndim != 1:
        raise ValueError(f"radii must have shape (N,) in [m], got {rad.shape}")
    rad = as_per_item("radii", rad, rad.size, unit="m", positive=True)
    e = as_pairs("pairs", pairs, rad.size, allow_negative_second=True)
    dl = np.asarray(overlaps, dtype=np.float64)
    if dl.shape != (e.shape[0],):
        raise ValueError(f"overlaps must have shape ({e.shape[0]},) in [m], got {dl.shape}")
    if dl.size == 0:
        return 0.0
    ri = rad[e[:, 0]]
    wall = e[:, 1] < 0
    rj = np.where(wall, ri, rad[np.maximum(e[:, 1], 0)])  # placeholder for walls, replaced below
    if radius == "min":
        rc = np.where(wall, ri, np.minimum(ri, rj))
    elif radius == "mean":
        rc = np.where(wall, ri, 0.5 * (ri + rj))
    elif radius == "effective":
        rc = np.where(wall, ri, ri * rj / (ri + rj))
    else:
        raise ValueError(f"radius must be 'min', 'mean' or 'effective', got {radius!r}")
    return float(np.max(dl / rc))
