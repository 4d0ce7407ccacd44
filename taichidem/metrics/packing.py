"""Packing fraction from the exact volume of each sphere inside axis-aligned boxes.

The solid volume in a cell counts the part of every sphere that lies inside the cell (not whole
spheres by centre), so cells smaller than a few diameters still give unbiased fractions; the whole-sphere
count by centre of the GranOO IN718 blade-spreading paper (*A 3D DEM simulation to study the influence of
material and process parameters on spreading of metallic powder in additive manufacturing*, section 2.4)
is the option ``count="centre"`` of :func:`packing_fraction_grid` and :func:`packing_fraction_box`.
The definitions are those of the Al2O3 roller-spreading paper (*Discrete Element
Simulation of the Effect of Roller-Spreading Parameters on Powder-Bed Density in Additive
Manufacturing*, eqs 12-14), of Amrapurkar (thesis, *Discrete Element Simulations of Powder Spreading in
Additive Manufacturing*, eq 5.3) and of Chakraborty (thesis, *Computational Studies of the Effect of
Moisture on Powder Bed Quality in Metal Additive Manufacturing*, eq 4.1).

Method (exact, closed form)
---------------------------
For the unit ball, let ``W(a, b, c) = vol{x > a, y > b, z > c, |p| < 1}`` with ``a, b, c >= 0``.
Integrating the area of the disc-quadrant slice over z gives a closed form in ``asin``/``atan``
(see :func:`_octant_volume`). A box ``[x0, x1] x [y0, y1] x [z0, z1]`` relative to the centre is
the product of three interval indicators. Using the reflection symmetry of the ball along each
axis separately, every interval indicator is an integer combination of at most three half-line
indicators ``1[x > t]`` with ``t >= 0``:

* ``0 <= x0``:        ``1[x>x0] - 1[x>x1]``
* ``x1 <= 0``:        ``1[x>-x1] - 1[x>-x0]``
* ``x0 < 0 < x1``:    ``2*1[x>0] - 1[x>-x0] - 1[x>x1]``

so the box volume is a sum of at most 27 values of ``W`` (exact up to round-off, about 1e-15 of
the sphere volume). Only sphere-cell pairs whose bounding intervals overlap are evaluated, and a
sphere lying wholly inside one cell takes a shortcut (4/3 pi r^3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taichidem.metrics._cells import expand_ranges, first_last_cell, periodic_images
from taichidem.metrics._validation import as_box, as_edges, as_per_item, as_points, positive_scalar

__all__ = [
    "GridPacking",
    "sphere_box_volume",
    "packing_fraction_grid",
    "packing_fraction_box",
    "void_fraction_box",
    "packing_fraction_profile",
    "core_packing_fraction",
]

_CHUNK = 40_000  # sphere-cell pairs per vectorised batch (27 terms each): bounds temporary memory


def _octant_volume(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Volume of {x > a, y > b, z > c} inside the unit ball, for a, b, c >= 0 (same shape).

    W = integral over z in [c, h], h = sqrt(1 - a^2 - b^2), of the slice area
    Q(z) = ab - b X/2 - a Y/2 + rho^2/2 (pi/2 - asin(a/rho) - asin(b/rho)),
    rho^2 = 1 - z^2, X = sqrt(rho^2 - b^2), Y = sqrt(rho^2 - a^2); each term has an elementary
    antiderivative (the asin term by parts, giving an atan term).
    """
    a, b, c = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64),
                                  np.asarray(c, dtype=np.float64))
    out = np.zeros(a.shape)
    inside = a * a + b * b + c * c < 1.0
    if not np.any(inside):
        return out
    a = a[inside]
    b = b[inside]
    c = c[inside]
    # t_s(z) = sqrt(1 - s^2 - z^2); every asin is written as an atan2 of (value, t), which stays
    # well conditioned where the asin argument approaches 1, and t takes its exact value at z = h
    h = np.sqrt(np.maximum(1.0 - a * a - b * b, 0.0))

    def seg(z, s, t):
        # antiderivative of sqrt(1 - s^2 - z^2)
        return 0.5 * (z * t + (1.0 - s * s) * np.arctan2(z, t))

    def asin_part(z, s, t):
        # antiderivative of (1 - z^2) asin(s / sqrt(1 - z^2))
        return ((z - z ** 3 / 3.0) * np.arctan2(s, t) + s * (3.0 + s * s) / 6.0 * np.arctan2(z, t)
                + s * z * t / 6.0 - 2.0 / 3.0 * np.arctan2(s * z, t))

    def antiderivative(z, ta, tb):
        return (a * b * z - 0.5 * b * seg(z, b, tb) - 0.5 * a * seg(z, a, ta)
                + 0.25 * np.pi * (z - z ** 3 / 3.0)
                - 0.5 * asin_part(z, a, ta) - 0.5 * asin_part(z, b, tb))

    ta_c = np.sqrt(np.maximum(1.0 - a * a - c * c, 0.0))
    tb_c = np.sqrt(np.maximum(1.0 - b * b - c * c, 0.0))
    upper = antiderivative(h, b, a)
    lower = antiderivative(c, ta_c, tb_c)
    out[inside] = np.maximum(upper - lower, 0.0)
    return out


def _interval_terms(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decompose 1[lo < x < hi] (unit-ball coordinates) into 3 weighted half-lines 1[x > t], t >= 0.

    Returns coefficients and thresholds, each of shape lo.shape + (3,).
    """
    lo = np.clip(lo, -1.0, 1.0)
    hi = np.clip(hi, -1.0, 1.0)
    n = lo.shape
    coef = np.zeros(n + (3,))
    t = np.ones(n + (3,))  # t = 1 gives W = 0: an unused slot
    right = lo >= 0.0
    left = hi <= 0.0
    mid = ~(right | left)
    coef[right, 0], t[right, 0] = 1.0, lo[right]
    coef[right, 1], t[right, 1] = -1.0, hi[right]
    coef[left, 0], t[left, 0] = 1.0, -hi[left]
    coef[left, 1], t[left, 1] = -1.0, -lo[left]
    coef[mid, 0], t[mid, 0] = 2.0, 0.0
    coef[mid, 1], t[mid, 1] = -1.0, -lo[mid]
    coef[mid, 2], t[mid, 2] = -1.0, hi[mid]
    return coef, t


def _box_volume_unit(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Volume of the unit ball inside boxes [lo, hi] (shape (P, 3) each, centre at the origin)."""
    out = np.empty(lo.shape[0])
    for s in range(0, lo.shape[0], _CHUNK):
        e = min(s + _CHUNK, lo.shape[0])
        cx, tx = _interval_terms(lo[s:e, 0], hi[s:e, 0])
        cy, ty = _interval_terms(lo[s:e, 1], hi[s:e, 1])
        cz, tz = _interval_terms(lo[s:e, 2], hi[s:e, 2])
        w = _octant_volume(tx[:, :, None, None], ty[:, None, :, None], tz[:, None, None, :])
        coef = cx[:, :, None, None] * cy[:, None, :, None] * cz[:, None, None, :]
        out[s:e] = np.einsum("pijk,pijk->p", coef, w)
    return np.clip(out, 0.0, 4.0 / 3.0 * np.pi)


def sphere_box_volume(centers, radii, *, lo, hi) -> np.ndarray:
    """Exact volume of each sphere inside one axis-aligned box.

    Parameters
    ----------
    centers : array (N, 3) [m]
        Sphere centres.
    radii : array (N,) or scalar [m]
        Sphere radii, > 0.
    lo, hi : array (3,) [m]
        Opposite corners of the box, ``lo < hi`` on every axis.

    Returns
    -------
    array (N,) [m^3]
        Volume of each sphere that lies inside the box (exact to round-off).
    """
    c = as_points("centers", centers)
    r = as_per_item("radii", radii, c.shape[0], unit="m", positive=True)
    lo_a, hi_a = as_box(lo, hi)
    rel_lo = (lo_a[None, :] - c) / r[:, None]
    rel_hi = (hi_a[None, :] - c) / r[:, None]
    return _box_volume_unit(rel_lo, rel_hi) * r ** 3


@dataclass(frozen=True)
class GridPacking:
    """Packing fraction on a grid of boxes.

    Attributes
    ----------
    phi : array (nx, ny, nz) [-]
        Solid fraction of each cell (roller-spreading paper eq 12, with the exact sphere part in each cell).
    solid_volume : array (nx, ny, nz) [m^3]
        Sphere volume inside each cell.
    cell_volume : array (nx, ny, nz) [m^3]
        Volume of each cell.
    mean : float [-]
        Unweighted mean of the cell fractions, phi-bar (roller-spreading paper eq 13).
    std : float [-]
        Sample standard deviation S of the cell fractions with N - 1 (roller-spreading paper eq 14);
        NaN for one cell.
    x_edges, y_edges, z_edges : arrays [m]
        Cell edges.
    """

    phi: np.ndarray
    solid_volume: np.ndarray
    cell_volume: np.ndarray
    mean: float
    std: float
    x_edges: np.ndarray
    y_edges: np.ndarray
    z_edges: np.ndarray


def _grid_solid_volume(c: np.ndarray, r: np.ndarray, edges: tuple[np.ndarray, np.ndarray, np.ndarray]
                       ) -> np.ndarray:
    shape = tuple(e.size - 1 for e in edges)
    solid = np.zeros(int(np.prod(shape)))
    firsts, counts = [], []
    for ax in range(3):
        f, l = first_last_cell(edges[ax], c[:, ax] - r, c[:, ax] + r)
        firsts.append(f)
        counts.append(np.maximum(l - f + 1, 0))
    n_pairs = counts[0] * counts[1] * counts[2]
    # shortcut: one cell per axis and the sphere wholly inside that cell
    single = n_pairs == 1
    whole = single.copy()
    for ax in range(3):
        e = edges[ax]
        k = np.clip(firsts[ax], 0, e.size - 2)
        whole &= (c[:, ax] - r >= e[k]) & (c[:, ax] + r <= e[k + 1])
    flat_whole = np.ravel_multi_index((firsts[0][whole], firsts[1][whole], firsts[2][whole]), shape)
    solid += np.bincount(flat_whole, weights=4.0 / 3.0 * np.pi * r[whole] ** 3, minlength=solid.size)
    # exact evaluation of the remaining sphere-cell pairs
    idx = np.nonzero((n_pairs > 0) & ~whole)[0]
    if idx.size:
        sph, (ix, iy, iz) = expand_ranges(firsts, counts, idx)
        rr = r[sph]
        lo = np.stack([edges[0][ix], edges[1][iy], edges[2][iz]], axis=1)
        hi = np.stack([edges[0][ix + 1], edges[1][iy + 1], edges[2][iz + 1]], axis=1)
        vol = _box_volume_unit((lo - c[sph]) / rr[:, None], (hi - c[sph]) / rr[:, None]) * rr ** 3
        solid += np.bincount(np.ravel_multi_index((ix, iy, iz), shape), weights=vol, minlength=solid.size)
    return solid.reshape(shape)


_COUNTS = ("exact", "centre")


def _check_count(where: str, count) -> str:
    if count not in _COUNTS:
        raise ValueError(f"{where}: count={count!r} must be one of {', '.join(map(repr, _COUNTS))} "
                         "(how a sphere's volume is attributed to the cells)")
    return count


def _centre_solid_volume(c: np.ndarray, r: np.ndarray, edges: tuple[np.ndarray, np.ndarray, np.ndarray]
                         ) -> np.ndarray:
    """Whole volume 4/3 pi r^3 of each sphere in the half-open cell [e_k, e_k+1) holding its centre."""
    shape = tuple(e.size - 1 for e in edges)
    idx, ok = [], np.ones(c.shape[0], dtype=bool)
    for ax in range(3):
        k = np.searchsorted(edges[ax], c[:, ax], side="right") - 1
        ok &= (k >= 0) & (k < shape[ax])
        idx.append(k)
    flat = np.ravel_multi_index(tuple(k[ok] for k in idx), shape)
    solid = np.bincount(flat, weights=4.0 / 3.0 * np.pi * r[ok] ** 3, minlength=int(np.prod(shape)))
    return solid.reshape(shape)


def packing_fraction_grid(positions, radii, *, x_edges, y_edges, z_edges, periodic_y=None,
                          count: str = "exact") -> GridPacking:
    """Solid fraction in every cell of a rectilinear grid, with the exact sphere part per cell.

    The Al2O3 roller-spreading paper uses 4 x 20 cells of 500 um x 500 um x layer height on the build
    platform: ``x_edges = x0 + 500e-6 * np.arange(21)``, ``y_edges = y0 + 500e-6 * np.arange(5)``,
    ``z_edges = [z_plate, z_plate + layer]``.

    Two ways of attributing a sphere's volume to the cells (``count``):

    * ``"exact"`` (default): the part of every sphere that lies inside the cell,
      phi_j = sum_i V(sphere_i ∩ cell_j) / V_cell_j. Unbiased for cells of any size.
    * ``"centre"``: the whole volume of the spheres whose centre lies in the cell,
      phi_j = sum_{i: x_i in cell_j} (4/3) pi R_i^3 / V_cell_j, cells half-open [lo, hi) on every
      axis. This is the definition of the GranOO IN718 blade-spreading paper (section 2.4: "the
      ratio between the volume of each grain belonging to a cell and the volume of the cell"). It
      agrees with ``"exact"`` where the grains cut by the cell faces balance (cells many diameters
      wide inside a uniform packing); next to a face that grains cannot cross (a plate) or a free
      surface it differs, and a single cell can exceed 1.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Sphere centres.
    radii : array (N,) or scalar [m]
        Sphere radii, > 0.
    x_edges, y_edges, z_edges : arrays (nx+1,), (ny+1,), (nz+1,) [m]
        Strictly increasing cell edges (cells of any size).
    periodic_y : float or None [m]
        Period of the y axis. When given, y is wrapped into ``[y_edges[0], y_edges[0] + periodic_y)``
        and the part of a sphere that crosses the periodic boundary counts in the cells on the
        other side. The grid must then span at most one period in y. With ``count="centre"`` only
        the wrapped centre counts (no images).
    count : {"exact", "centre"}
        How a sphere's volume is attributed to the cells (see above); default ``"exact"``.

    Returns
    -------
    GridPacking
        Per-cell fractions phi (nx, ny, nz), their mean phi-bar and N-1 standard deviation S.
    """
    count = _check_count("packing_fraction_grid", count)
    c = as_points("positions", positions)
    r = as_per_item("radii", radii, c.shape[0], unit="m", positive=True)
    ex, ey, ez = as_edges("x_edges", x_edges), as_edges("y_edges", y_edges), as_edges("z_edges", z_edges)
    if periodic_y is not None:
        per = positive_scalar("periodic_y", periodic_y, unit="m")
        if count == "centre":
            # the same span check as the exact count, then the centre wrapped into the period
            periodic_images(c[:0], r[:0], ey, per)
            c = c.copy()
            c[:, 1] = ey[0] + np.mod(c[:, 1] - ey[0], per)
        else:
            c, r, _ = periodic_images(c, r, ey, per)
    solid = (_centre_solid_volume if count == "centre" else _grid_solid_volume)(c, r, (ex, ey, ez))
    cell = np.diff(ex)[:, None, None] * np.diff(ey)[None, :, None] * np.diff(ez)[None, None, :]
    phi = solid / cell
    std = float(np.std(phi, ddof=1)) if phi.size > 1 else float("nan")
    return GridPacking(phi=phi, solid_volume=solid, cell_volume=cell, mean=float(phi.mean()), std=std,
                       x_edges=ex, y_edges=ey, z_edges=ez)


def packing_fraction_box(positions, radii, *, lo, hi, periodic_y=None, count: str = "exact") -> float:
    """Packing density of one box bin: exact sphere volume inside the box / box volume (Amrapurkar eq 5.3).

    Parameters
    ----------
    positions : array (N, 3) [m]
        Sphere centres.
    radii : array (N,) or scalar [m]
        Sphere radii, > 0.
    lo, hi : array (3,) [m]
        Opposite corners of the bin.
    periodic_y : float or None [m]
        Period of y (see :func:`packing_fraction_grid`); the bin must span at most one period in y.
    count : {"exact", "centre"}
        ``"exact"`` (default): the part of each sphere inside the box; ``"centre"``: the whole volume
        of the spheres whose centre lies in the box (the GranOO IN718 paper's definition, see
        :func:`packing_fraction_grid`).

    Returns
    -------
    float [-]
        Solid fraction, in [0, 1] with ``count="exact"`` (multiply by 100 for Amrapurkar's percentage).
    """
    count = _check_count("packing_fraction_box", count)
    lo_a, hi_a = as_box(lo, hi)
    g = packing_fraction_grid(positions, radii, x_edges=[lo_a[0], hi_a[0]], y_edges=[lo_a[1], hi_a[1]],
                              z_edges=[lo_a[2], hi_a[2]], periodic_y=periodic_y, count=count)
    return float(g.phi[0, 0, 0])


def void_fraction_box(positions, radii, *, lo, hi, periodic_y=None) -> float:
    """Void fraction (porosity) of one box bin, 1 - packing fraction (Chakraborty eq 4.1 without the x100).

    Parameters and units as in :func:`packing_fraction_box`. Returns a fraction [-] in [0, 1].
    """
    return 1.0 - packing_fraction_box(positions, radii, lo=lo, hi=hi, periodic_y=periodic_y)


def packing_fraction_profile(positions, radii, *, z_edges, x_range, y_range, periodic_y=None
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Vertical profile phi(z): exact solid fraction in horizontal slabs of a box.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Sphere centres.
    radii : array (N,) or scalar [m]
        Sphere radii, > 0.
    z_edges : array (nz+1,) [m]
        Slab edges along z, strictly increasing.
    x_range, y_range : (float, float) [m]
        Lateral extent (lo, hi) of the slabs.
    periodic_y : float or None [m]
        Period of y (see :func:`packing_fraction_grid`).

    Returns
    -------
    z_centres : array (nz,) [m]
        Slab mid-heights.
    phi : array (nz,) [-]
        Solid fraction of each slab.
    """
    ez = as_edges("z_edges", z_edges)
    for name, rng in (("x_range", x_range), ("y_range", y_range)):
        rng_a = np.asarray(rng, dtype=np.float64)
        if rng_a.shape != (2,) or not rng_a[1] > rng_a[0]:
            raise ValueError(f"{name} must be (lo, hi) with hi > lo in [m], got {rng!r}")
    g = packing_fraction_grid(positions, radii, x_edges=list(x_range), y_edges=list(y_range), z_edges=ez,
                              periodic_y=periodic_y)
    return 0.5 * (ez[:-1] + ez[1:]), g.phi[0, 0, :]


def core_packing_fraction(positions, radii, *, x_range, y_range, base, surface, margin=None,
                          periodic_y=None) -> float:
    """Interior (core) packing fraction of a layer: the exact solid fraction of the slab from one margin
    above the layer's base to one margin below its mean surface, away from both the plate and the free
    surface.

    Next to a plane that grains cannot cross, and under a free surface, a packing is looser than in its
    interior over about one grain diameter (the wall effect, e.g. Amrapurkar's thesis, *Discrete Element
    Simulations of Powder Spreading in Additive Manufacturing*, section 5.2.5); a layer only a few grains
    high is mostly such boundary. This is the packing fraction of the interior alone, the bulk
    packing a random packing of the same powder is compared with (a monodisperse random close packing
    is about 0.64), and the slab convention of the bulk packing of a settled bed in the LAMMPS-granular
    slides' packed-bed study (the gallery's seed 000 example excludes 1.5 D at the floor and 2 D
    under the surface). With the default margin (one number-mean diameter) it is the ``phi_core`` of
    :func:`taichidem.spreading.bed_metrics`.

    Parameters
    ----------
    positions : array (N, 3) [m]
        Sphere centres.
    radii : array (N,) or scalar [m]
        Sphere radii, > 0.
    x_range, y_range : (float, float) [m]
        Lateral extent (lo, hi) of the slab.
    base : float [m]
        Height of the layer's base: the plate, or the tops of the spheres of a rough substrate.
    surface : float [m]
        Mean height of the layer's free surface (e.g. ``bed_metrics``' ``surface_mean``).
    margin : float or None [m]
        Thickness left out at the base and under the surface, >= 0; default: the number-mean diameter
        of the spheres whose centre lies in the lateral range between ``base`` and ``surface``.
    periodic_y : float or None [m]
        Period of y (see :func:`packing_fraction_grid`).

    Returns
    -------
    float [-]
        Solid volume inside the slab ``[x_range] x [y_range] x [base + margin, surface - margin]`` over
        the slab volume (exact sphere parts); NaN when the slab is empty (``surface - base <= 2 margin``)
        or, with the default margin, when no sphere lies between base and surface.
    """
    c = as_points("positions", positions)
    r = as_per_item("radii", radii, c.shape[0], unit="m", positive=True)
    rng = {}
    for name, value in (("x_range", x_range), ("y_range", y_range)):
        a = np.asarray(value, dtype=np.float64)
        if a.shape != (2,) or not np.all(np.isfinite(a)) or not a[1] > a[0]:
            raise ValueError(f"core_packing_fraction: {name}={value!r} [m] must be (lo, hi) with hi > lo")
        rng[name] = a
    z = {}
    for name, value in (("base", base), ("surface", surface)):
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = float("nan")
        if not np.isfinite(v):
            raise ValueError(f"core_packing_fraction: {name}={value!r} [m] must be a finite height")
        z[name] = v
    if margin is None:
        xs, ys = rng["x_range"], rng["y_range"]
        yc = c[:, 1] if periodic_y is None else ys[0] + np.mod(c[:, 1] - ys[0],
                                                              positive_scalar("periodic_y", periodic_y, unit="m"))
        inside = ((c[:, 0] >= xs[0]) & (c[:, 0] <= xs[1]) & (yc >= ys[0]) & (yc <= ys[1])
                  & (c[:, 2] >= z["base"]) & (c[:, 2] <= z["surface"]))
        if not inside.any():
            return float("nan")
        m = float(np.mean(2.0 * r[inside]))
    else:
        try:
            m = float(margin)
        except (TypeError, ValueError):
            m = float("nan")
        if not (np.isfinite(m) and m >= 0.0):
            raise ValueError(f"core_packing_fraction: margin={margin!r} [m] must be a finite length >= 0")
    lo, hi = z["base"] + m, z["surface"] - m
    if not hi > lo:
        return float("nan")
    return packing_fraction_box(c, r, lo=[rng["x_range"][0], rng["y_range"][0], lo],
                                hi=[rng["x_range"][1], rng["y_range"][1], hi], periodic_y=periodic_y)
