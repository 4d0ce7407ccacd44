"""Angle of repose from a straight-line fit of the free surface of a heap.

Follows Amrapurkar (thesis, *Discrete Element Simulations of Powder Spreading in Additive
Manufacturing*), §5.3.

Input is a surface profile H(x), for instance from :func:`taichidem.metrics.surface.surface_profile`
over a thin strip through the heap's apex (``method="max"``). The fit uses only the part of each
flank whose height lies in a band between the base and the apex (default 20-80 % of the heap
height), which excludes the rounded top and the toe where the surface meets the bed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HeapAngles", "slope_angle", "heap_repose_angle", "recoater_heap_repose_angle"]


def _profile(x, heights) -> tuple[np.ndarray, np.ndarray]:
    xa = np.asarray(x, dtype=np.float64)
    ha = np.asarray(heights, dtype=np.float64)
    if xa.ndim != 1 or xa.shape != ha.shape or xa.size < 3:
        raise ValueError(f"x and heights must be 1-D arrays [m] of equal length >= 3, got {xa.shape}, {ha.shape}")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ha))):
        raise ValueError("x and heights [m] must be finite")
    if np.any(np.diff(xa) <= 0.0):
        raise ValueError("x [m] must be strictly increasing")
    return xa, ha


def _band(band) -> tuple[float, float]:
    lo, hi = float(band[0]), float(band[1])
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"band must be (lo, hi) fractions of the heap height with 0 <= lo < hi <= 1, got {band!r}")
    return lo, hi


def _fit_angle(x: np.ndarray, h: np.ndarray) -> float:
    if x.size < 3:
        return float("nan")
    slope = np.polyfit(x, h, 1)[0]
    return float(np.degrees(np.arctan(abs(slope))))


def slope_angle(x, heights, *, x_min, x_max) -> float:
    """Inclination of the least-squares line through the profile points with x_min <= x <= x_max.

    Parameters
    ----------
    x : array (n,) [m]
        Increasing positions along the profile.
    heights : array (n,) [m]
        Surface heights H(x).
    x_min, x_max : float [m]
        Fit window.

    Returns
    -------
    float [deg]
        atan(|slope|); NaN with fewer than 3 points in the window.
    """
    xa, ha = _profile(x, heights)
    sel = (xa >= float(x_min)) & (xa <= float(x_max))
    return _fit_angle(xa[sel], ha[sel])


@dataclass(frozen=True)
class HeapAngles:
    """Repose angles of a free heap's two flanks [deg] (NaN where a flank has < 3 points)."""

    left: float
    right: float

    @property
    def mean(self) -> float:
        """Mean of the available flanks [deg]."""
        vals = [a for a in (self.left, self.right) if np.isfinite(a)]
        return float(np.mean(vals)) if vals else float("nan")


def heap_repose_angle(x, heights, *, base_height, band=(0.2, 0.8)) -> HeapAngles:
    """Repose angles of a free heap from straight-line fits of both flanks.

    Parameters
    ----------
    x : array (n,) [m]
        Increasing positions through the apex.
    heights : array (n,) [m]
        Surface heights H(x).
    base_height : float [m]
        Height of the floor the heap stands on.
    band : (float, float) [-]
        Fractions of the heap height (apex - base) between which flank points are fitted.

    Returns
    -------
    HeapAngles
        Left and right flank angles [deg] and their mean.
    """
    xa, ha = _profile(x, heights)
    lo, hi = _band(band)
    k = int(np.argmax(ha))
    dz = ha[k] - float(base_height)
    if dz <= 0.0:
        raise ValueError(f"the heap apex ({ha[k]:g} m) is not above base_height ({base_height:g} m)")
    in_band = (ha >= base_height + lo * dz) & (ha <= base_height + hi * dz)
    left = in_band & (np.arange(xa.size) < k)
    right = in_band & (np.arange(xa.size) > k)
    return HeapAngles(left=_fit_angle(xa[left], ha[left]), right=_fit_angle(xa[right], ha[right]))


def recoater_heap_repose_angle(x, heights, *, x_front, layer_height, direction=1, band=(0.2, 0.8)) -> float:
    """Repose angle of the heap pushed ahead of a recoater: the free flank descending away from it.

    Parameters
    ----------
    x : array (n,) [m]
        Increasing positions along the spreading direction.
    heights : array (n,) [m]
        Surface heights H(x).
    x_front : float [m]
        x of the recoater's front face.
    layer_height : float [m]
        Height the heap's toe runs onto (bed surface ahead of the recoater).
    direction : {1, -1}
        +1 when the recoater moves towards +x (the heap lies at x > x_front).
    band : (float, float) [-]
        Fractions of the heap height (apex - layer) between which flank points are fitted.

    Returns
    -------
    float [deg]
        NaN when the flank has fewer than 3 points in the band.
    """
    xa, ha = _profile(x, heights)
    if direction not in (1, -1):
        raise ValueError(f"direction must be +1 or -1, got {direction!r}")
    lo, hi = _band(band)
    ahead = direction * (xa - float(x_front)) >= 0.0
    if not np.any(ahead):
        raise ValueError(f"no profile point lies ahead of x_front={x_front:g} m")
    idx = np.nonzero(ahead)[0]
    k = idx[np.argmax(ha[idx])]
    dz = ha[k] - float(layer_height)
    if dz <= 0.0:
        return float("nan")
    beyond = ahead & (direction * (xa - xa[k]) > 0.0)
    sel = beyond & (ha >= layer_height + lo * dz) & (ha <= layer_height + hi * dz)
    return _fit_angle(xa[sel], ha[sel])
