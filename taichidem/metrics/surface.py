"""Free-surface metrics of a powder layer: height maps, profiles H(x), autocorrelation, roughness.

Heights are absolute z [m]. Profile statistics are taken about the profile mean (Chakraborty,
thesis, *Computational Studies of the Effect of Moisture on Powder Bed Quality in Metal Additive
Manufacturing*, eqs 4.3-4.4); the autocorrelation follows the LAMMPS-granular slides
*Discrete element modeling of powder spreading and flow for metal additive manufacturing*:
h = (H - <H>)/sigma_H, ACF(x) = <h(x' + x) h(x')>.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taichidem.metrics._cells import expand_ranges, first_last_cell, periodic_images
from taichidem.metrics._validation import as_edges, as_per_item, as_points, positive_scalar
from taichidem.metrics.graph import connected_components

__all__ = [
    "Roughness",
    "EmptyPatches",
    "surface_height_map",
    "surface_profile",
    "normalised_profile",
    "autocorrelation",
    "correlation_length",
    "roughness",
    "coverage",
    "empty_patches",
]


def surface_height_map(positions, radii, *, x_edges, y_edges, floor=0.0, method="max", periodic_y=None
                       ) -> np.ndarray:
    """Top-surface height of the powder over every column of an (x, y) grid.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Sphere centres.
    radii : array (N,) or scalar [m]
        Sphere radii, > 0.
    x_edges, y_edges : arrays (nx+1,), (ny+1,) [m]
        Column edges, strictly increasing.
    floor : float [m]
        Height returned for a column that no sphere reaches above (e.g. the substrate top); sphere
        surfaces below it are ignored.
    method : {"max", "center"}
        ``"max"``: highest point of any sphere over the column's rectangle (the true sphere cap:
        z_i + sqrt(r_i^2 - d^2), d the horizontal distance from the centre to the rectangle, 0 when
        the centre lies above it). ``"center"``: height of the surface over the column's centre point
        (a point-sampled surface, like a profilometer on a line; use fine columns).
    periodic_y : float or None [m]
        Period of y; spheres are wrapped and their images across the boundary count.

    Returns
    -------
    array (nx, ny) [m]
        Surface height of each column (``floor`` where empty).
    """
    c = as_points("positions", positions)
    r = as_per_item("radii", radii, c.shape[0], unit="m", positive=True)
    ex, ey = as_edges("x_edges", x_edges), as_edges("y_edges", y_edges)
    floor = float(floor)
    if method not in ("max", "center"):
        raise ValueError(f"method must be 'max' or 'center', got {method!r}")
    if periodic_y is not None:
        c, r, _ = periodic_images(c, r, ey, positive_scalar("periodic_y", periodic_y, unit="m"))
    shape = (ex.size - 1, ey.size - 1)
    firsts, counts = [], []
    for ax, e in ((0, ex), (1, ey)):
        f, l = first_last_cell(e, c[:, ax] - r, c[:, ax] + r)
        firsts.append(f)
        counts.append(np.maximum(l - f + 1, 0))
    items = np.nonzero((counts[0] > 0) & (counts[1] > 0))[0]
    owner, (ix, iy) = expand_ranges(firsts, counts, items)
    if method == "max":
        dx = np.maximum(np.maximum(ex[ix] - c[owner, 0], c[owner, 0] - ex[ix + 1]), 0.0)
        dy = np.maximum(np.maximum(ey[iy] - c[owner, 1], c[owner, 1] - ey[iy + 1]), 0.0)
    else:
        dx = 0.5 * (ex[ix] + ex[ix + 1]) - c[owner, 0]
        dy = 0.5 * (ey[iy] + ey[iy + 1]) - c[owner, 1]
    d2 = dx * dx + dy * dy
    rr = r[owner]
    hit = d2 < rr * rr
    top = c[owner[hit], 2] + np.sqrt(rr[hit] ** 2 - d2[hit])
    height = np.full(shape[0] * shape[1], floor)
    np.maximum.at(height, np.ravel_multi_index((ix[hit], iy[hit]), shape), top)
    return height.reshape(shape)


def surface_profile(positions, radii, *, x_edges, y_edges, floor=0.0, method="max", reduce="mean",
                    periodic_y=None) -> np.ndarray:
    """Surface profile H(x): the height map reduced over the y columns.

    Chakraborty's thesis averages 20 line profiles across the width (``reduce="mean"`` with 20 y columns);
    a single y column with ``method="max"`` gives the highest point of each x slice.

    Parameters
    ----------
    positions, radii, x_edges, y_edges, floor, method, periodic_y
        As in :func:`surface_height_map` (units [m]).
    reduce : {"mean", "max", "median"}
        How the columns of one x slice are combined.

    Returns
    -------
    array (nx,) [m]
        H at each x column.
    """
    reducers = {"mean": np.mean, "max": np.max, "median": np.median}
    if reduce not in reducers:
        raise ValueError(f"reduce must be one of {sorted(reducers)}, got {reduce!r}")
    hm = surface_height_map(positions, radii, x_edges=x_edges, y_edges=y_edges, floor=floor, method=method,
                            periodic_y=periodic_y)
    return reducers[reduce](hm, axis=1)


def _heights(name: str, value, *, min_size: int = 2) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size < min_size:
        raise ValueError(f"{name} needs at least {min_size} heights [m], got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} [m] contains non-finite values")
    return arr


def normalised_profile(heights) -> np.ndarray:
    """Normalised profile h = (H - <H>) / sigma_H (LAMMPS-granular slides), sigma_H the population std.

    Parameters
    ----------
    heights : array (n,) or any shape [m]
        Surface heights H.

    Returns
    -------
    array, same shape [-]
        Zero-mean, unit-variance profile.
    """
    arr = _heights("heights", heights)
    sd = arr.std()
    if sd == 0.0:
        raise ValueError("heights are all equal (sigma_H = 0 m): the normalised profile is undefined")
    return (arr - arr.mean()) / sd


def autocorrelation(heights, *, dx, max_lag=None, periodic=False) -> tuple[np.ndarray, np.ndarray]:
    """Autocorrelation ACF(x) = <h(x' + x) h(x')> of a profile, h normalised internally.

    As in the LAMMPS-granular slides.

    Parameters
    ----------
    heights : array (n,) [m]
        Evenly spaced profile H(x) (or an already normalised h).
    dx : float [m]
        Spacing of the samples.
    max_lag : int or None
        Largest lag in samples (default n // 2).
    periodic : bool
        Circular correlation (profile periodic over its length). Otherwise the average at lag k runs
        over the n - k overlapping pairs (unbiased estimator).

    Returns
    -------
    lags : array (max_lag + 1,) [m]
        Lag distances k dx.
    acf : array (max_lag + 1,) [-]
        ACF at each lag; acf[0] = 1.
    """
    arr = _heights("heights", heights, min_size=3)
    if arr.ndim != 1:
        raise ValueError(f"heights must be 1-D, got shape {arr.shape}")
    step = positive_scalar("dx", dx, unit="m")
    n = arr.size
    k_max = n // 2 if max_lag is None else int(max_lag)
    if not 0 <= k_max < n:
        raise ValueError(f"max_lag must be in [0, {n - 1}] samples, got {max_lag!r}")
    h = normalised_profile(arr)
    if periodic:
        f = np.fft.rfft(h)
        full = np.fft.irfft(f * np.conj(f), n) / n
        acf = full[: k_max + 1]
    else:
        full = np.correlate(h, h, mode="full")[n - 1:]
        acf = full[: k_max + 1] / (n - np.arange(k_max + 1))
    return step * np.arange(k_max + 1), acf


def correlation_length(lags, acf, *, level=float(np.exp(-1.0))) -> float:
    """Correlation length: first lag at which the ACF drops to ``level`` (default 1/e), interpolated.

    Parameters
    ----------
    lags : array (k,) [m]
        Increasing lags, as from :func:`autocorrelation`.
    acf : array (k,) [-]
        ACF values, acf[0] = 1.
    level : float [-]
        Crossing level.

    Returns
    -------
    float [m]
        Linearly interpolated first crossing; NaN when the ACF never falls to ``level``.
    """
    x = np.asarray(lags, dtype=np.float64)
    y = np.asarray(acf, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"lags and acf must be 1-D arrays of equal length >= 2, got {x.shape} and {y.shape}")
    below = np.nonzero(y <= level)[0]
    if below.size == 0:
        return float("nan")
    k = int(below[0])
    if k == 0:
        return float(x[0])
    return float(x[k - 1] + (y[k - 1] - level) * (x[k] - x[k - 1]) / (y[k - 1] - y[k]))


@dataclass(frozen=True)
class Roughness:
    """Profile roughness parameters about the mean height.

    Attributes
    ----------
    mean : float [m]   mean height mu
    ra : float [m]     arithmetic mean deviation <|z - mu|>
    rq : float [m]     root-mean-square deviation sqrt(<(z - mu)^2>) (Chakraborty eq 4.4, about the mean)
    rsk : float [-]    skewness <(z - mu)^3> / Rq^3
    rku : float [-]    kurtosis <(z - mu)^4> / Rq^4 (Chakraborty eq 4.3; 3 for a Gaussian, 1.5 for a sine)
    """

    mean: float
    ra: float
    rq: float
    rsk: float
    rku: float


def roughness(heights) -> Roughness:
    """R_a, R_q, R_sk and R_ku of a surface profile or height map, relative to its mean.

    Parameters
    ----------
    heights : array, any shape, at least 2 values [m]
        Surface heights (all points are pooled).

    Returns
    -------
    Roughness
        Population moments (1/n), as in Chakraborty's thesis, eqs 4.3-4.4. Skewness and kurtosis are NaN for a
        flat surface.
    """
    z = _heights("heights", heights).ravel()
    mu = z.mean()
    d = z - mu
    m2 = np.mean(d * d)
    rq = float(np.sqrt(m2))
    if m2 > 0.0:
        rsk = float(np.mean(d ** 3) / rq ** 3)
        rku = float(np.mean(d ** 4) / m2 ** 2)
    else:
        rsk = rku = float("nan")
    return Roughness(mean=float(mu), ra=float(np.mean(np.abs(d))), rq=rq, rsk=rsk, rku=rku)


def coverage(height_map, *, threshold) -> float:
    """Fraction of columns covered by powder: columns whose surface height exceeds ``threshold``.

    Parameters
    ----------
    height_map : array, any shape [m]
        Column heights, e.g. from :func:`surface_height_map`.
    threshold : float [m]
        Height above which a column counts as covered (e.g. substrate top + a fraction of a diameter).

    Returns
    -------
    float [-]
        Covered fraction in [0, 1].
    """
    hm = _heights("height_map", height_map, min_size=1)
    return float(np.mean(hm > float(threshold)))


@dataclass(frozen=True)
class EmptyPatches:
    """Connected empty regions of a height map.

    Attributes
    ----------
    total_area : float [m^2]       area of all empty columns
    areas : array (k,) [m^2]       area of each patch, largest first
    labels : array (nx, ny) int    patch index of each column (-1 where covered)
    """

    total_area: float
    areas: np.ndarray
    labels: np.ndarray

    @property
    def count(self) -> int:
        """Number of empty patches."""
        return int(self.areas.size)


def empty_patches(height_map, *, threshold, x_edges, y_edges, periodic_y=False) -> EmptyPatches:
    """Empty-patch areas: columns at or below ``threshold``, grouped by 4-neighbour connectivity.

    Parameters
    ----------
    height_map : array (nx, ny) [m]
        Column heights.
    threshold : float [m]
        Columns with height <= threshold are empty.
    x_edges, y_edges : arrays (nx+1,), (ny+1,) [m]
        Column edges (areas come from them).
    periodic_y : bool
        Join the first and last y columns (the grid spans one period of a periodic width).

    Returns
    -------
    EmptyPatches
        Total empty area and the area of each connected patch [m^2].
    """
    hm = _heights("height_map", height_map, min_size=1)
    ex, ey = as_edges("x_edges", x_edges), as_edges("y_edges", y_edges)
    if hm.shape != (ex.size - 1, ey.size - 1):
        raise ValueError(f"height_map shape {hm.shape} does not match the edges ({ex.size - 1}, {ey.size - 1})")
    empty = hm <= float(threshold)
    area = np.diff(ex)[:, None] * np.diff(ey)[None, :]
    nx, ny = hm.shape
    ids = np.arange(nx * ny).reshape(nx, ny)
    edges = [np.column_stack([ids[:-1, :][empty[:-1, :] & empty[1:, :]], ids[1:, :][empty[:-1, :] & empty[1:, :]]]),
             np.column_stack([ids[:, :-1][empty[:, :-1] & empty[:, 1:]], ids[:, 1:][empty[:, :-1] & empty[:, 1:]]])]
    if periodic_y and ny > 2:
        both = empty[:, -1] & empty[:, 0]
        edges.append(np.column_stack([ids[both, -1], ids[both, 0]]))
    comp = connected_components(nx * ny, np.concatenate(edges).astype(np.int64))
    labels = np.full(nx * ny, -1, dtype=np.int64)
    flat_empty = empty.ravel()
    if flat_empty.any():
        _, patch = np.unique(comp[flat_empty], return_inverse=True)
        labels[flat_empty] = patch
        areas = np.bincount(patch, weights=area.ravel()[flat_empty])
        order = np.argsort(-areas, kind="stable")
        remap = np.empty_like(order)
        remap[order] = np.arange(order.size)
        labels[flat_empty] = remap[patch]
        areas = areas[order]
    else:
        areas = np.zeros(0)
    return EmptyPatches(total_area=float(area.ravel()[flat_empty].sum()), areas=areas,
                        labels=labels.reshape(nx, ny))
