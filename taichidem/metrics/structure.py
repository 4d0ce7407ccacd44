"""Bed structure: coordination numbers, grain size along the bed, contact-force distributions, zones.

Contacts are index pairs (M, 2); a second index of -1 marks a particle-wall contact where a function
says so. Binning by position uses the particle centre in half-open cells ``[e_k, e_k+1)``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from taichidem.metrics._validation import as_edges, as_pairs, as_per_item, as_points, axis_index

__all__ = [
    "coordination_numbers",
    "find_rattlers",
    "mean_coordination_number",
    "coordination_by_cell",
    "mean_diameter_by_cell",
    "ForceDistribution",
    "force_distribution",
    "Zone",
    "classify_zones",
]


def _mask(name: str, value, n: int) -> np.ndarray:
    if value is None:
        return np.zeros(n, dtype=bool)
    arr = np.asarray(value)
    if arr.shape != (n,) or arr.dtype != bool:
        raise ValueError(f"{name} must be a boolean array of shape ({n},), got shape {arr.shape}, dtype {arr.dtype}")
    return arr


def coordination_numbers(pairs, n_particles, *, include_walls=False) -> np.ndarray:
    """Number of contacts of every particle.

    Parameters
    ----------
    pairs : array (M, 2) of int
        Contacts; each unordered particle pair listed once. A second index of -1 is a wall contact.
    n_particles : int
        Number of particles N.
    include_walls : bool
        Count wall contacts (second index -1) for their particle.

    Returns
    -------
    array (N,) of int64
    """
    n = int(n_particles)
    e = as_pairs("pairs", pairs, n, allow_negative_second=True)
    wall = e[:, 1] < 0
    z = np.bincount(e[~wall].ravel(), minlength=n)
    if include_walls:
        z = z + np.bincount(e[wall, 0], minlength=n)
    return z.astype(np.int64)


def find_rattlers(pairs, n_particles, *, min_contacts=4, fixed=None) -> np.ndarray:
    """Rattlers: particles that carry no load, found by iteratively removing under-connected ones.

    A free particle with fewer than ``min_contacts`` contacts among non-rattlers is a rattler; it is
    removed with its contacts and the test repeated until nothing changes. Fixed particles (walls
    made of spheres) are never rattlers and their contacts count. ``min_contacts`` = d + 1 = 4 is
    the usual 3-D mechanical-stability threshold for frictional spheres; 2 removes only dangling ones.

    Parameters
    ----------
    pairs : array (M, 2) of int
        Particle-particle contacts.
    n_particles : int
    min_contacts : int
    fixed : array (N,) of bool or None
        Fixed particles.

    Returns
    -------
    array (N,) of bool
        True for rattlers.
    """
    n = int(n_particles)
    e = as_pairs("pairs", pairs, n)
    fx = _mask("fixed", fixed, n)
    if int(min_contacts) < 1:
        raise ValueError(f"min_contacts must be >= 1, got {min_contacts!r}")
    rattler = np.zeros(n, dtype=bool)
    while True:
        live = ~(rattler[e[:, 0]] | rattler[e[:, 1]])
        z = np.bincount(e[live].ravel(), minlength=n)
        new = (z < int(min_contacts)) & ~fx & ~rattler
        if not np.any(new):
            return rattler
        rattler |= new


def mean_coordination_number(pairs, n_particles, *, exclude=None, rattler_min_contacts=None,
                             include_walls=False) -> float:
    """Mean coordination number Z = <contacts per particle> over the counted particles.

    Parameters
    ----------
    pairs : array (M, 2) of int
        Contacts (second index -1: wall contact).
    n_particles : int
    exclude : array (N,) of bool or None
        Particles left out of the average (fixed particles, particles outside the region of
        interest); their contacts with counted particles still count for the latter.
    rattler_min_contacts : int or None
        When given, rattlers (see :func:`find_rattlers`, with ``exclude`` as fixed) are removed
        with their contacts before averaging.
    include_walls : bool
        Count wall contacts.

    Returns
    -------
    float [-]
        NaN when no particle is counted.
    """
    n = int(n_particles)
    e = as_pairs("pairs", pairs, n, allow_negative_second=True)
    ex = _mask("exclude", exclude, n)
    keep = np.ones(e.shape[0], dtype=bool)
    counted = ~ex
    if rattler_min_contacts is not None:
        pp = e[e[:, 1] >= 0]
        rat = find_rattlers(pp, n, min_contacts=rattler_min_contacts, fixed=ex)
        keep = ~(rat[e[:, 0]] | np.where(e[:, 1] >= 0, rat[np.maximum(e[:, 1], 0)], False))
        counted &= ~rat
    z = coordination_numbers(e[keep], n, include_walls=include_walls)
    if not np.any(counted):
        return float("nan")
    return float(z[counted].mean())


def _bin_mean(values: np.ndarray, coord: np.ndarray, edges: np.ndarray, weights: np.ndarray | None = None
              ) -> np.ndarray:
    k = np.searchsorted(edges, coord, side="right") - 1
    ok = (k >= 0) & (k < edges.size - 1)
    w = np.ones(values.size) if weights is None else weights
    num = np.bincount(k[ok], weights=(values * w)[ok], minlength=edges.size - 1)
    den = np.bincount(k[ok], weights=w[ok], minlength=edges.size - 1)
    out = np.full(edges.size - 1, np.nan)
    np.divide(num, den, out=out, where=den > 0)
    return out


def coordination_by_cell(positions, pairs, *, edges, axis="x", mask=None, include_walls=False) -> np.ndarray:
    """Mean coordination number of the particles whose centre lies in each cell along one axis.

    The GranOO IN718 blade-spreading paper (*A 3D DEM simulation to study the influence of material and
    process parameters on spreading of metallic powder in additive manufacturing*) reports Z, packing
    fraction and grain size by cell along the plate.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Particle centres.
    pairs : array (M, 2) of int
        Contacts (second index -1: wall contact).
    edges : array (k+1,) [m]
        Cell edges along ``axis``.
    axis : {"x", "y", "z"}
    mask : array (N,) of bool or None
        Particles considered (e.g. centres inside the post-processing zone and not fixed).
    include_walls : bool

    Returns
    -------
    array (k,) [-]
        NaN for cells without particles.
    """
    p = as_points("positions", positions)
    n = p.shape[0]
    sel = np.ones(n, dtype=bool) if mask is None else _mask("mask", mask, n)
    z = coordination_numbers(pairs, n, include_walls=include_walls).astype(np.float64)
    ax = axis_index("axis", axis)
    return _bin_mean(z[sel], p[sel, ax], as_edges("edges", edges))


def mean_diameter_by_cell(positions, radii, *, edges, axis="x", mask=None, weighting="number") -> np.ndarray:
    """Mean grain diameter of the particles whose centre lies in each cell (segregation).

    As in §2.4 of the GranOO IN718 blade-spreading paper (*A 3D DEM simulation to study the influence of
    material and process parameters on spreading of metallic powder in additive manufacturing*).

    Parameters
    ----------
    positions : array (N, 3) [m]
    radii : array (N,) or scalar [m]
    edges : array (k+1,) [m]
        Cell edges along ``axis``.
    axis : {"x", "y", "z"}
    mask : array (N,) of bool or None
        Particles considered.
    weighting : {"number", "volume"}
        Number mean <d>, or volume-weighted mean sum(d^4)/sum(d^3) (the De Brouckere D[4,3]).

    Returns
    -------
    array (k,) [m]
        NaN for cells without particles.
    """
    p = as_points("positions", positions)
    n = p.shape[0]
    d = 2.0 * as_per_item("radii", radii, n, unit="m", positive=True)
    sel = np.ones(n, dtype=bool) if mask is None else _mask("mask", mask, n)
    if weighting not in ("number", "volume"):
        raise ValueError(f"weighting must be 'number' or 'volume', got {weighting!r}")
    w = None if weighting == "number" else d[sel] ** 3
    return _bin_mean(d[sel], p[sel, axis_index("axis", axis)], as_edges("edges", edges), w)


@dataclass(frozen=True)
class ForceDistribution:
    """Distribution of normalised normal-force magnitudes f = |F_n| / <|F_n|>.

    Attributes
    ----------
    edges : array (b+1,) [-]     bin edges in units of the mean force
    density : array (b,) [-]     probability density P(f) (integrates to 1 over the bins)
    mean_force : float [N]       <|F_n|> used for the normalisation
    """

    edges: np.ndarray
    density: np.ndarray
    mean_force: float


def _normal_magnitudes(forces, normals=None) -> np.ndarray:
    f = np.asarray(forces, dtype=np.float64)
    if f.ndim == 1:
        if normals is not None:
            raise ValueError("normals are only used with force vectors of shape (M, 3)")
        return np.abs(f)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"forces must have shape (M,) or (M, 3) in [N], got {f.shape}")
    if normals is None:
        return np.linalg.norm(f, axis=1)
    nrm = np.asarray(normals, dtype=np.float64)
    if nrm.shape != f.shape:
        raise ValueError(f"normals shape {nrm.shape} must match forces shape {f.shape}")
    unit = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return np.abs(np.einsum("ij,ij->i", f, unit))


def force_distribution(forces, *, normals=None, bins=50, max_ratio=None) -> ForceDistribution:
    """Histogram of contact normal-force magnitudes normalised by their mean.

    Parameters
    ----------
    forces : array (M,) [N] or (M, 3) [N]
        Normal-force magnitudes, or contact force vectors.
    normals : array (M, 3) or None [-]
        Contact normals; with vectors, |F . n| is used (the normal part), otherwise |F|.
    bins : int
        Number of bins.
    max_ratio : float or None [-]
        Upper end of the histogram in units of the mean (default: the largest value).

    Returns
    -------
    ForceDistribution
    """
    fn = _normal_magnitudes(forces, normals)
    if fn.size == 0 or not np.all(np.isfinite(fn)):
        raise ValueError(f"forces must be a non-empty finite array [N], got {fn.size} values")
    mean = float(fn.mean())
    if mean <= 0.0:
        raise ValueError("all normal forces are zero N: the normalised distribution is undefined")
    ratio = fn / mean
    top = float(ratio.max()) if max_ratio is None else float(max_ratio)
    density, edges = np.histogram(ratio, bins=int(bins), range=(0.0, top), density=True)
    return ForceDistribution(edges=edges, density=density, mean_force=mean)


class Zone(enum.IntEnum):
    """Powder zones of roller spreading.

    From §3 of the Al2O3 roller-spreading paper (*Discrete Element Simulation of the Effect of
    Roller-Spreading Parameters on Powder-Bed Density in Additive Manufacturing*).
    """

    FREE_FLOW = 0    #: fast particles with weak contact forces
    COMPRESSION = 1  #: strong normal contact forces (compressed under the recoater)
    LAYER = 2        #: slow particles with weak forces: the settled layer


def classify_zones(velocities, pairs, normal_forces, *, speed_threshold, force_threshold,
                   reference_velocity=None) -> np.ndarray:
    """Assign every particle to a roller-spreading :class:`Zone` by its speed and largest normal contact force.

    Rule (thresholds are parameters; the Al2O3 roller-spreading paper separates weak and strong forces at
    1e-7 N and gives no speed value, so pick one from the speed histogram, e.g. a fraction of the recoater
    speed):

    * largest |F_n| on the particle >= ``force_threshold``  -> ``Zone.COMPRESSION``
    * else speed |v - v_ref| >= ``speed_threshold``           -> ``Zone.FREE_FLOW``
    * else                                                    -> ``Zone.LAYER``

    Parameters
    ----------
    velocities : array (N, 3) [m/s]
    pairs : array (M, 2) of int
        Contacts (second index -1: wall contact, counted for its particle).
    normal_forces : array (M,) [N] or (M, 3) [N]
        Normal-force magnitudes, or normal force vectors (their norm is used).
    speed_threshold : float [m/s]
    force_threshold : float [N]
    reference_velocity : array (3,) or None [m/s]
        Frame in which speeds are measured (default: lab frame).

    Returns
    -------
    array (N,) of int8
        ``Zone`` values.
    """
    v = as_points("velocities", velocities, unit="m/s")
    n = v.shape[0]
    e = as_pairs("pairs", pairs, n, allow_negative_second=True)
    fn = _normal_magnitudes(normal_forces)
    if fn.shape != (e.shape[0],):
        raise ValueError(f"normal_forces must give one value per contact ({e.shape[0]}), got {fn.shape[0]}")
    vt = float(speed_threshold)
    ft = float(force_threshold)
    if not (vt > 0.0 and ft > 0.0):
        raise ValueError(f"speed_threshold [m/s] and force_threshold [N] must be > 0, got {vt:g}, {ft:g}")
    if reference_velocity is not None:
        v = v - np.asarray(reference_velocity, dtype=np.float64)[None, :]
    fmax = np.zeros(n)
    np.maximum.at(fmax, e[:, 0], fn)
    pp = e[:, 1] >= 0
    np.maximum.at(fmax, e[pp, 1], fn[pp])
    speed = np.linalg.norm(v, axis=1)
    zone = np.full(n, Zone.LAYER, dtype=np.int8)
    zone[speed >= vt] = Zone.FREE_FLOW
    zone[fmax >= ft] = Zone.COMPRESSION
    return zone
