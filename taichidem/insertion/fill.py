"""Filling a box with non-overlapping spheres: :func:`fill_box` (random sequential addition) and
:func:`lattice_fill` (jittered FCC lattice), and the argument checks of the region, the avoided spheres
and the diameters (a list or a PSD) shared with the pour sources. Lengths in metres [m].
"""
from __future__ import annotations

import math

import numpy as np

from .. import checks
from ..psd import Discrete, Monodisperse, ParticleSizeDistribution, as_generator
from .rsa import InsertionJammedError, MAX_VOLUME_FRACTION, _Jam, _SUGGEST, _check_fit, _check_reachable, _rsa


# ----------------------------------------------------------------------------------------------
# argument checking
# ----------------------------------------------------------------------------------------------
def _box(owner, lo, hi, domain=None, names=("lo", "hi")):
    """``(lo, hi)`` [m] as float arrays with ``hi > lo`` on every axis, inside ``domain`` if given."""
    lo = checks.vector(owner, names[0], lo, "m")
    hi = checks.vector(owner, names[1], hi, "m")
    for a in range(3):
        if not hi[a] > lo[a]:
            checks.fail(owner, f"{names[1]}[{a}]", float(hi[a]), "m",
                        f"must be > {names[0]}[{a}] = {float(lo[a])!r} m")
    if domain is not None:
        try:
            dlo, dhi = domain
        except (TypeError, ValueError):
            checks.fail(owner, "domain", domain, "m", "must be a pair (lo, hi)")
        dlo = checks.vector(owner, "domain lo", dlo, "m")
        dhi = checks.vector(owner, "domain hi", dhi, "m")
        tol = 1e-12 * float(np.max(dhi - dlo))
        for a in range(3):
            if lo[a] < dlo[a] - tol or hi[a] > dhi[a] + tol:
                checks.fail(owner, f"region [{names[0]}[{a}], {names[1]}[{a}]]",
                            (float(lo[a]), float(hi[a])), "m",
                            f"must lie inside the domain [{float(dlo[a])!r}, {float(dhi[a])!r}] m")
    return lo, hi


def _volume_fraction(owner, value) -> float:
    return checks.number(owner, "volume_fraction", value, "-", lo=0.0, hi=MAX_VOLUME_FRACTION,
                         lo_open=True, hi_open=True)


def _avoid(owner, positions, radii):
    if positions is None and radii is None:
        return np.zeros((0, 3)), np.zeros(0)
    if positions is None or radii is None:
        missing, given = ("avoid_radii", "avoid_positions") if radii is None else ("avoid_positions", "avoid_radii")
        checks.fail(owner, missing, None, "m", f"is required with {given} (shapes (M, 3) and (M,))")
    p = checks.array(owner, "avoid_positions", positions, "m", shape=(None, 3))
    r = checks.array(owner, "avoid_radii", np.asarray(radii, dtype=float).reshape(-1), "m", shape=(p.shape[0],),
                     why="one per avoid position")
    if np.any(r < 0):
        k = int(np.argmax(r < 0))
        checks.fail(owner, f"avoid_radii[{k}]", float(r[k]), "m", "must be >= 0")
    return p, r


def _diameters_spec(owner, spec):
    """Return ('psd', psd) or ('list', diameters array)."""
    if isinstance(spec, ParticleSizeDistribution) or hasattr(spec, "sample") and \
            hasattr(spec, "mean_volume"):
        return "psd", spec
    if np.ndim(spec) == 0:
        try:
            return "psd", Monodisperse(float(spec))
        except (TypeError, ValueError):
            checks.fail(owner, "diameters_or_psd", spec, "m",
                        "must be a positive diameter, an array of diameters or a PSD")
    d = np.asarray(spec, dtype=float).reshape(-1)
    if d.size == 0:
        checks.fail(owner, "diameters_or_psd", "[]", "m", "the diameter list is empty")
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        bad = d[~(np.isfinite(d) & (d > 0))][0]
        checks.fail(owner, "diameters_or_psd", float(bad), "m", "every diameter must be > 0")
    return "list", d


def _draw_diameters(owner, spec, volume_fraction, count, region_volume, gen):
    """Diameters [m] to place: a given list, ``count`` draws, or draws whose total volume is
    the nearest to ``volume_fraction · region_volume`` (within one particle's volume)."""
    kind, obj = _diameters_spec(owner, spec)
    if kind == "list":
        if volume_fraction is None and count is None:
            return obj.copy()
        # a list with a volume fraction or a count: the list is a sample of the powder, drawn from
        # with replacement (each entry one particle's worth of number fraction)
        vals, counts = np.unique(obj, return_counts=True)
        obj = Discrete(tuple(vals), tuple(counts / counts.sum()), basis="number")
    if (volume_fraction is None) == (count is None):
        checks.fail(owner, "volume_fraction, count", (volume_fraction, count), None,
                    "must give exactly one of them (volume_fraction [-] or count [count])")
    if count is not None:
        return np.asarray(obj.sample(checks.integer(owner, "count", count, lo=1), rng=gen), float)
    phi = _volume_fraction(owner, volume_fraction)
    target = phi * region_volume
    v_mean = float(obj.mean_volume())
    chunks, total = [], 0.0
    while total < target:
        n = int(max(64, 1.05 * (target - total) / v_mean + 4.0 * math.sqrt((target - total)
                                                                              / v_mean) + 1))
        d = np.asarray(obj.sample(n, rng=gen), float)
        chunks.append(d)
        total += float(np.sum(math.pi / 6.0 * d ** 3))
    d = np.concatenate(chunks)
    cum = np.cumsum(math.pi / 6.0 * d ** 3)
    n1 = int(np.searchsorted(cum, target, side="left"))  # cum[n1] >= target
    below = cum[n1 - 1] if n1 > 0 else 0.0
    n = n1 + 1 if (cum[n1] - target) <= (target - below) else n1
    if n == 0:
        checks.fail(owner, "volume_fraction", volume_fraction, "-",
                    "is smaller than half a particle's volume in this region; use count=")
    return d[:n]


# ----------------------------------------------------------------------------------------------
# public functions
# ----------------------------------------------------------------------------------------------
def fill_box(lo, hi, diameters_or_psd, *, volume_fraction=None, count=None, rng=None,
             periodic=(False, False, False), min_gap=0.0, max_attempts=20000,
             avoid_positions=None, avoid_radii=None, domain=None):
    """Fill the box [lo, hi] [m] with non-overlapping spheres by random sequential addition.

    Parameters
    ----------
    lo, hi : 3 floats [m]
        Box corners, ``hi > lo`` on every axis.
    diameters_or_psd :
        A :class:`~taichidem.psd.ParticleSizeDistribution` (any: ``Tabulated``, ``Discrete``, ...)
        or a single diameter [m] (monodisperse), then give ``volume_fraction`` or ``count``; or an
        array of diameters [m]: with neither it is placed as given, with ``volume_fraction`` or
        ``count`` it is a sample of the powder, drawn from with replacement (each entry counts as one
        particle's share by number).
    volume_fraction : float, keyword-only
        Solid volume / box volume (dimensionless, 0 < φ < 0.74): diameters are drawn until the
        total volume is the nearest to φ·V_box (so within one particle's volume of it).
    count : int, keyword-only
        Exact number of particles to draw.
    rng : None, int seed or numpy Generator
        Same seed, same result.
    periodic : 3 bools
        Periodic axes (minimum image; centres in [lo, hi)). Walled axes keep whole particles
        inside the box.
    min_gap : float [m]
        Extra clearance: centre distance ≥ r_i + r_j + min_gap.
    max_attempts : int
        Candidate positions tried for one particle before declaring the packing jammed.
    avoid_positions, avoid_radii : (M, 3), (M,) [m]
        Existing particles the new ones must not overlap (e.g. a fixed rough plate); they do not
        count toward ``volume_fraction``.
    domain : (lo, hi) [m], optional
        If given, the box must lie inside it.

    Returns
    -------
    positions : (N, 3) float array [m]
    radii : (N,) float array [m], in the order drawn (not sorted)

    Raises
    ------
    ValueError for invalid arguments; :class:`InsertionTooDenseError` (a ``ValueError`` and an
    ``InsertionJammedError``) at once when the particles' solid fraction exceeds
    :func:`rsa_fraction_bound`; :class:`InsertionJammedError` when RSA cannot place all
    particles (message gives the fraction reached and suggests pouring and settling).
    """
    owner = "fill_box"
    lo, hi = _box(owner, lo, hi, domain)
    per = np.array(checks.booleans(owner, "periodic", periodic), dtype=bool)
    gap = checks.number(owner, "min_gap", min_gap, "m", lo=0.0)
    max_attempts = checks.integer(owner, "max_attempts", max_attempts, lo=1)
    avp, avr = _avoid(owner, avoid_positions, avoid_radii)
    gen = as_generator(rng)
    vol = float(np.prod(hi - lo))
    d = _draw_diameters(owner, diameters_or_psd, volume_fraction, count, vol, gen)
    _check_fit(owner, lo, hi, per, float(d.max()), gap)
    _check_reachable(owner, d, vol, volume_fraction, count)
    radii = 0.5 * d
    try:
        pos, _ = _rsa(lo, hi, radii, per, gap, gen, max_attempts, avp, avr, partial=False)
    except _Jam as jam:
        order = np.argsort(-radii, kind="stable")
        reached = float(np.sum(4.0 / 3.0 * math.pi * radii[order][: jam.placed] ** 3)) / vol
        target = float(np.sum(4.0 / 3.0 * math.pi * radii ** 3)) / vol
        req = volume_fraction if volume_fraction is not None else (count or d.size)
        raise InsertionJammedError(
            f"fill_box: random sequential addition jammed at volume fraction {reached:.4f} "
            f"(placed {jam.placed} of {d.size} particles, requested "
            f"{'volume_fraction=' + repr(volume_fraction) if volume_fraction is not None else f'{d.size} particles = fraction {target:.4f}'}"
            f"; one particle failed {max_attempts} random positions). {_SUGGEST}",
            requested=req, reached_fraction=reached, placed=jam.placed, total=d.size) from None
    return pos, radii


def lattice_fill(lo, hi, diameters_or_psd, *, volume_fraction=None, count=None, rng=None,
                 periodic=(False, False, False), min_gap=0.0, jitter=1.0, domain=None):
    """Place spheres on a jittered face-centred-cubic lattice in [lo, hi] [m], without overlaps.

    The lattice is stretched to the box (commensurate with periodic axes) with the largest
    nearest-neighbour spacing ``a`` ≥ d_max + min_gap that still has a site per particle; the
    particles are assigned to a random subset of sites in random order and each is moved by a
    random vector of length ≤ ``jitter`` · (a - d_i - min_gap)/2 (``jitter`` in [0, 1],
    dimensionless), which can never create an overlap. Reaches volume fractions up to about
    0.6 for monodisperse powders (FCC, 0.74, at jitter 0 and a = d); for a PSD the ceiling is
    ≈ 0.74 · E[d³]/d_max³. Arguments as in :func:`fill_box` (``rng`` seeds diameters, site
    choice and jitter). Returns (positions (N, 3) [m], radii (N,) [m]); raises ValueError if
    the box has fewer sites than particles (message gives the largest feasible fraction).
    """
    owner = "lattice_fill"
    lo, hi = _box(owner, lo, hi, domain)
    per = np.array(checks.booleans(owner, "periodic", periodic), dtype=bool)
    gap = checks.number(owner, "min_gap", min_gap, "m", lo=0.0)
    j = checks.number(owner, "jitter", jitter, "-", lo=0.0, hi=1.0)
    gen = as_generator(rng)
    vol = float(np.prod(hi - lo))
    d = _draw_diameters(owner, diameters_or_psd, volume_fraction, count, vol, gen)
    d_max = float(d.max())
    _check_fit(owner, lo, hi, per, d_max, gap)
    n = d.size
    L = hi - lo
    a_min = d_max + gap
    avail = np.where(per, L, L - d_max)  # room for centres along each axis

    def layout(a):
        half = a / math.sqrt(2.0)  # half of the cubic cell edge
        m = np.empty(3, np.int64)
        s = np.empty(3)
        for ax in range(3):
            if per[ax]:
                cells = max(1, int(math.floor(L[ax] / (2.0 * half) + 1e-12)))
                m[ax] = 2 * cells
                s[ax] = L[ax] / m[ax]
            else:
                k = int(math.floor(avail[ax] / half + 1e-12))
                m[ax] = k + 1
                s[ax] = avail[ax] / k if k > 0 else np.inf
        return m, s

    def nsites(m):
        mx, my, mz = (int(v) for v in m)
        # sites with even index parity on an mx × my × mz grid
        ev = [(v + 1) // 2 for v in (mx, my, mz)]
        od = [v // 2 for v in (mx, my, mz)]
        even = (ev[0] * ev[1] * ev[2] + ev[0] * od[1] * od[2]
                + od[0] * ev[1] * od[2] + od[0] * od[1] * ev[2])
        return even

    m0, _ = layout(a_min)
    cap = nsites(m0)
    if cap < n:
        phi_max = float(np.sum(math.pi / 6 * d ** 3)) / vol * cap / n
        raise ValueError(
            f"lattice_fill: the box holds {cap} FCC sites at spacing d_max + min_gap = "
            f"{a_min!r} m but {n} particles were requested (volume fraction about "
            f"{phi_max:.3f} is the most this PSD reaches here); use a larger box or fewer "
            "particles")
    lo_a, hi_a = a_min, 3.0 * float(np.max(L)) + a_min
    for _ in range(60):  # largest spacing with enough sites (site count is monotone in a)
        mid = 0.5 * (lo_a + hi_a)
        if nsites(layout(mid)[0]) >= n:
            lo_a = mid
        else:
            hi_a = mid
    m, s = layout(lo_a)
    grids = np.meshgrid(*[np.arange(int(v)) for v in m], indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=1)
    idx = idx[(idx.sum(axis=1) % 2) == 0]
    origin = np.where(per, lo + 0.5 * s, lo + 0.5 * d_max)
    s_fin = np.where(np.isfinite(s), s, 0.0)
    sites = origin + idx * s_fin
    sites = np.where(np.isfinite(s), sites, lo + 0.5 * L)  # single layer: centre it
    # nearest distance between distinct sites of the stretched lattice: the shortest vectors of
    # a (stretched) FCC lattice are among the even-parity index offsets in {-2..2}³
    s0 = np.where(np.isfinite(s), s, 0.0)
    a_eff = np.inf
    for o in np.stack(np.meshgrid(*([np.arange(-2, 3)] * 3), indexing="ij"), -1).reshape(-1, 3):
        if not o.any() or o.sum() % 2:
            continue
        k = np.abs(o)
        feasible = True
        for ax in range(3):
            if per[ax]:
                k[ax] = min(k[ax] % m[ax], m[ax] - k[ax] % m[ax])
            elif k[ax] > m[ax] - 1:
                feasible = False
        if feasible and k.any():
            a_eff = min(a_eff, float(np.linalg.norm(k * s0)))
    if not np.isfinite(a_eff):  # a single site: only the box (and periodic self-images) limit
        a_eff = d_max + gap
    pick = gen.permutation(sites.shape[0])[:n]
    pos = sites[pick]
    perm = gen.permutation(n)
    d = d[perm]
    room = np.maximum(0.5 * (a_eff - d - gap), 0.0) * j
    vdir = gen.normal(size=(n, 3))
    vdir /= np.maximum(np.linalg.norm(vdir, axis=1, keepdims=True), 1e-300)
    rad = room * np.cbrt(gen.random(n))
    pos = pos + vdir * rad[:, None]
    r = 0.5 * d
    # walled axes: pull particles back inside (moves them toward their site: still safe)
    pos = np.where(per, lo + np.mod(pos - lo, L), np.clip(pos, lo + r[:, None], hi - r[:, None]))
    return pos, r
