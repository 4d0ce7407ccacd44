"""Powder flow metrics: mass flow rate through a sensor slab, heap mass, particle counts in a box.

Membership of a region is decided by the particle centre (half-open boxes ``lo <= p < hi``).
"""

from __future__ import annotations

import numpy as np

from taichidem.metrics._validation import as_box, as_per_item, as_points, as_vector3, axis_index

__all__ = [
    "in_box",
    "count_in_box",
    "mass_in_box",
    "mass_flow_rate",
    "heap_mass",
    "removed_fraction",
]


def in_box(positions, *, lo, hi, periodic_y=None) -> np.ndarray:
    """Which particle centres lie in the half-open box ``lo <= p < hi``.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Particle centres.
    lo, hi : array (3,) [m]
        Box corners.
    periodic_y : float or None [m]
        Period of y: y is wrapped into ``[lo_y, lo_y + periodic_y)`` before the test.

    Returns
    -------
    array (N,) of bool
    """
    p = as_points("positions", positions)
    lo_a, hi_a = as_box(lo, hi)
    if periodic_y is not None:
        p = p.copy()
        p[:, 1] = lo_a[1] + np.mod(p[:, 1] - lo_a[1], float(periodic_y))
    return np.all((p >= lo_a) & (p < hi_a), axis=1)


def count_in_box(positions, *, lo, hi, periodic_y=None) -> int:
    """Number of particles whose centre lies in the box (e.g. the roller-spreading paper's layer zone).

    Parameters as in :func:`in_box` ([m]). Returns an int.
    """
    return int(np.count_nonzero(in_box(positions, lo=lo, hi=hi, periodic_y=periodic_y)))


def mass_in_box(positions, masses, *, lo, hi, periodic_y=None) -> float:
    """Total mass [kg] of the particles whose centre lies in the box.

    Parameters
    ----------
    positions : array (N, 3) [m]
    masses : array (N,) or scalar [kg]
    lo, hi : array (3,) [m]
    periodic_y : float or None [m]
    """
    mask = in_box(positions, lo=lo, hi=hi, periodic_y=periodic_y)
    m = as_per_item("masses", masses, mask.size, unit="kg", nonnegative=True)
    return float(m[mask].sum())


def mass_flow_rate(positions, velocities, masses, *, lo, hi, axis="x", sensor_velocity=None,
                   periodic_y=None) -> float:
    """Mass flow rate through a sensor slab (Amrapurkar eq 5.2): M_dot = sum_i m_i (v_i - u) . l_hat / l.

    The sensor is the box ``[lo, hi)``; its length l is the box extent along ``axis`` and l_hat the
    unit vector of ``axis`` (+x by default), so a positive rate means mass moving towards +axis.
    For particles uniformly filling the slab with density rho_b and speed v this is rho_b v A, the
    flux through any cross-section of the slab (Amrapurkar's eq 5.1).

    Moving sensors: for a sensor attached to a recoater, pass the box at the recoater's current
    position and its velocity as ``sensor_velocity`` = u; velocities are then taken relative to the
    sensor, giving the flux through the moving gap (powder at rest under a blade moving at +U
    flows at -rho_b U A relative to it). With ``sensor_velocity=None`` (default) u = 0 and the rate
    uses absolute velocities, as EDEM's sensor does; say which one you report.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Particle centres.
    velocities : array (N, 3) [m/s]
        Particle velocities.
    masses : array (N,) or scalar [kg]
        Particle masses.
    lo, hi : array (3,) [m]
        Sensor box corners.
    axis : {"x", "y", "z"}
        Direction l_hat of the sensor length (the flow direction counted positive).
    sensor_velocity : array (3,) or None [m/s]
        Velocity u of the sensor.
    periodic_y : float or None [m]
        Period of y for the membership test.

    Returns
    -------
    float [kg/s]
    """
    p = as_points("positions", positions)
    v = as_points("velocities", velocities, unit="m/s")
    if v.shape != p.shape:
        raise ValueError(f"velocities shape {v.shape} must match positions shape {p.shape}")
    m = as_per_item("masses", masses, p.shape[0], unit="kg", nonnegative=True)
    ax = axis_index("axis", axis)
    lo_a, hi_a = as_box(lo, hi)
    u = np.zeros(3) if sensor_velocity is None else as_vector3("sensor_velocity", sensor_velocity, unit="m/s")
    mask = in_box(p, lo=lo_a, hi=hi_a, periodic_y=periodic_y)
    length = hi_a[ax] - lo_a[ax]
    return float(np.sum(m[mask] * (v[mask, ax] - u[ax])) / length)


def heap_mass(positions, masses, *, x_front, layer_height, direction=1, length=None, y_range=None,
              z_max=None, periodic_y=None) -> float:
    """Mass of the heap pushed ahead of a recoater: particles ahead of its front face above the layer.

    A particle belongs to the heap when its centre is ahead of ``x_front`` in the spreading
    direction (within ``length`` when given) and above ``layer_height``.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Particle centres.
    masses : array (N,) or scalar [kg]
        Particle masses.
    x_front : float [m]
        x of the recoater's front face (the side facing the heap).
    layer_height : float [m]
        z below which powder counts as bed/layer, e.g. the blade's lower edge.
    direction : {1, -1}
        Spreading direction: +1 when the recoater moves towards +x.
    length : float or None [m]
        Extent of the heap region ahead of the front (default: unbounded).
    y_range : (float, float) or None [m]
        Lateral extent (default: all y).
    z_max : float or None [m]
        Upper bound of the region (default: unbounded).
    periodic_y : float or None [m]
        Period of y, used with ``y_range``.

    Returns
    -------
    float [kg]
    """
    p = as_points("positions", positions)
    m = as_per_item("masses", masses, p.shape[0], unit="kg", nonnegative=True)
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    ahead = direction * (p[:, 0] - float(x_front))
    mask = (ahead >= 0.0) & (p[:, 2] >= float(layer_height))
    if length is not None:
        if not float(length) > 0.0:
            raise ValueError(f"length must be > 0 m, got {length!r} m")
        mask &= ahead < float(length)
    if z_max is not None:
        mask &= p[:, 2] < float(z_max)
    if y_range is not None:
        y0, y1 = (float(y_range[0]), float(y_range[1]))
        if not y1 > y0:
            raise ValueError(f"y_range must be (lo, hi) with hi > lo in [m], got {y_range!r}")
        y = p[:, 1] if periodic_y is None else y0 + np.mod(p[:, 1] - y0, float(periodic_y))
        mask &= (y >= y0) & (y < y1)
    return float(m[mask].sum())


def removed_fraction(removed_count, *, initial_count) -> float:
    """Fraction of particles removed from the domain (a counter kept by the engine).

    Parameters
    ----------
    removed_count : int
        Particles deleted so far (fell off the plate, left the domain).
    initial_count : int
        Particles inserted.

    Returns
    -------
    float [-] in [0, 1]
    """
    rem, ini = int(removed_count), int(initial_count)
    if ini <= 0:
        raise ValueError(f"initial_count must be > 0 particles, got {initial_count!r}")
    if not 0 <= rem <= ini:
        raise ValueError(f"removed_count must be in [0, initial_count={ini}] particles, got {removed_count!r}")
    return rem / ini
