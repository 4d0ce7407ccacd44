"""Input checks shared by the metric modules (private).

Every check raises ``ValueError`` naming the argument, the offending value and its unit.
"""

from __future__ import annotations

import numpy as np

_AXES = {"x": 0, "y": 1, "z": 2}


def as_points(name: str, value, *, unit: str = "m") -> np.ndarray:
    """Return ``value`` as a float64 array of shape (N, 3) or raise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3) in [{unit}], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} [{unit}] contains non-finite values")
    return arr


def as_per_item(name: str, value, n: int, *, unit: str, positive: bool = False,
                nonnegative: bool = False) -> np.ndarray:
    """Return ``value`` as a float64 array of shape (n,) (scalars are broadcast) or raise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) in [{unit}], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} [{unit}] contains non-finite values")
    if positive and arr.size and arr.min() <= 0.0:
        raise ValueError(f"{name} must be > 0 [{unit}], got min {arr.min():g} {unit}")
    if nonnegative and arr.size and arr.min() < 0.0:
        raise ValueError(f"{name} must be >= 0 [{unit}], got min {arr.min():g} {unit}")
    return arr


def as_vector3(name: str, value, *, unit: str) -> np.ndarray:
    """Return ``value`` as a float64 array of shape (3,) or raise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers in [{unit}], got {value!r}")
    return arr


def as_box(lo, hi, *, lo_name: str = "lo", hi_name: str = "hi") -> tuple[np.ndarray, np.ndarray]:
    """Return a box's corners (3,), (3,) in [m], checking lo < hi on every axis."""
    lo_a = as_vector3(lo_name, lo, unit="m")
    hi_a = as_vector3(hi_name, hi, unit="m")
    if np.any(hi_a <= lo_a):
        raise ValueError(f"{hi_name} must exceed {lo_name} on every axis, got {lo_name}={lo_a.tolist()} m, "
                         f"{hi_name}={hi_a.tolist()} m")
    return lo_a, hi_a


def as_edges(name: str, value) -> np.ndarray:
    """Return cell edges [m] as a strictly increasing float64 array of length >= 2 or raise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 1 or arr.size < 2:
        raise ValueError(f"{name} must be a 1-D array of at least 2 cell edges [m], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(np.diff(arr) <= 0.0):
        raise ValueError(f"{name} [m] must be finite and strictly increasing, got {arr[:6].tolist()}...")
    return arr


def as_pairs(name: str, value, n_particles: int, *, allow_negative_second: bool = False) -> np.ndarray:
    """Return contact pairs as an int64 array (M, 2) with indices in [0, n_particles) or raise.

    With ``allow_negative_second`` a second index of -1 marks a wall contact.
    """
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (M, 2) of particle indices, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer particle indices, got dtype {arr.dtype}")
    arr = arr.astype(np.int64)
    lo_second = -1 if allow_negative_second else 0
    if arr[:, 0].min() < 0 or arr[:, 0].max() >= n_particles or arr[:, 1].min() < lo_second \
            or arr[:, 1].max() >= n_particles:
        raise ValueError(f"{name} holds an index outside [0, {n_particles}) (n_particles={n_particles}), "
                         f"range {arr.min()}..{arr.max()}")
    return arr


def axis_index(name: str, value) -> int:
    """Map 'x'/'y'/'z' (or 0/1/2) to 0/1/2 or raise."""
    if isinstance(value, str) and value in _AXES:
        return _AXES[value]
    if isinstance(value, (int, np.integer)) and 0 <= int(value) <= 2:
        return int(value)
    raise ValueError(f"{name} must be 'x', 'y' or 'z', got {value!r}")


def positive_scalar(name: str, value, *, unit: str, allow_none: bool = False):
    """Return ``value`` as a positive finite float or raise (None passes when allowed)."""
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number [{unit}], got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive number [{unit}], got {value!r} {unit}")
    return v
