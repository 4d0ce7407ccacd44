"""Particles inserted during a run: :class:`PourSource` (a region generating batches of spheres with a
velocity), :class:`PourBatch`, the :class:`Pour` operation, :func:`rain_source` (a slab above a bed) and
:func:`heap_box` (a box of powder ahead of a spreader). Lengths in metres [m], velocities in m/s.
"""
from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass

import numpy as np

from .. import checks
from .fill import _avoid, _box, _diameters_spec, _draw_diameters, _volume_fraction, fill_box, lattice_fill
from .rsa import MAX_VOLUME_FRACTION, _check_fit, _rsa


@dataclass(frozen=True)
class PourBatch:
    """One batch from a :class:`PourSource`: ``positions`` (N, 3) [m], ``radii`` (N,) [m],
    ``velocities`` (N, 3) [m/s], and ``unplaced_diameters`` (M,) [m] that did not fit this time
    (pass them back as ``carry_over`` to the next :meth:`PourSource.batch`)."""

    positions: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray
    unplaced_diameters: np.ndarray

    @property
    def count(self) -> int:
        """Number of particles in the batch."""
        return int(self.radii.size)


@dataclass(frozen=True)
class PourSource:
    """A region [lo, hi] [m] (usually above the bed) that generates batches of particles.

    The engine calls :meth:`batch` whenever it wants to insert (e.g. once the previous batch has
    fallen clear); each batch is an RSA fill of the region at ``volume_fraction`` (or ``count``
    particles) avoiding the particles passed in, with initial ``velocity`` [m/s] (default 0.1 m/s
    downward along -z; any vector is accepted). Batch ``i`` is seeded by ``(seed, i)`` so runs
    are reproducible whatever the call pattern. ``psd``: a PSD or one diameter [m].
    ``periodic``: periodic axes of the domain (applied to the region, which should then span the
    domain along them). ``domain`` (lo, hi) [m]: if given, the region must lie inside it.
    """

    lo: tuple
    hi: tuple
    psd: object
    _: KW_ONLY
    velocity: tuple = (0.0, 0.0, -0.1)
    volume_fraction: float | None = 0.15
    count: int | None = None
    seed: int = 0
    periodic: tuple = (False, False, False)
    min_gap: float = 0.0
    max_attempts: int = 500
    domain: tuple | None = None

    def __post_init__(self):
        o = "PourSource"
        lo, hi = _box(o, self.lo, self.hi, self.domain)
        object.__setattr__(self, "lo", tuple(float(v) for v in lo))
        object.__setattr__(self, "hi", tuple(float(v) for v in hi))
        object.__setattr__(self, "velocity", tuple(float(v) for v in checks.vector(o, "velocity", self.velocity,
                                                                                    "m/s")))
        object.__setattr__(self, "periodic", checks.booleans(o, "periodic", self.periodic))
        object.__setattr__(self, "min_gap", checks.number(o, "min_gap", self.min_gap, "m", lo=0.0))
        checks.integer(o, "max_attempts", self.max_attempts, lo=1)
        checks.integer(o, "seed", self.seed, lo=0, unit=None)
        kind, obj = _diameters_spec(o, self.psd)
        if kind != "psd":
            checks.fail(o, "psd", self.psd, "m", "must be a PSD or a single diameter")
        object.__setattr__(self, "psd", obj)
        if self.count is not None:
            checks.integer(o, "count", self.count, lo=1)
            object.__setattr__(self, "volume_fraction", None)
        else:
            if self.volume_fraction is None:
                checks.fail(o, "volume_fraction", None, "-", "is required when count is not given")
            _volume_fraction(o, self.volume_fraction)
        d_hi = obj.support()[1]
        if math.isfinite(d_hi):
            _check_fit(o, lo, hi, np.array(self.periodic), d_hi, self.min_gap)

    @property
    def volume(self) -> float:
        """Region volume [m³]."""
        return float(np.prod(np.subtract(self.hi, self.lo)))

    def batch(self, index: int, *, existing_positions=None, existing_radii=None,
              carry_over=None) -> PourBatch:
        """Generate batch number ``index`` (int ≥ 0).

        ``existing_positions`` (M, 3) [m] / ``existing_radii`` (M,) [m]: particles already in
        the simulation (only those near the region matter). ``carry_over`` [m]: diameters left
        unplaced by the previous batch; they are placed first and count toward this batch.
        Particles that cannot be placed after ``max_attempts`` tries are returned in
        ``unplaced_diameters`` instead of raising.
        """
        o = "PourSource.batch"
        checks.integer(o, "index", index, lo=0)
        gen = np.random.default_rng([int(self.seed), int(index)])
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        avp, avr = _avoid(o, existing_positions, existing_radii)
        carry = np.zeros(0) if carry_over is None else np.asarray(carry_over, float).reshape(-1)
        if carry.size and (not np.all(np.isfinite(carry)) or np.any(carry <= 0)):
            checks.fail(o, "carry_over", carry.tolist(), "m", "diameters must be > 0")
        if self.count is not None:
            n_new = max(self.count - carry.size, 0)
            fresh = np.asarray(self.psd.sample(n_new, rng=gen), float)
        else:
            target = self.volume_fraction * self.volume - float(np.sum(math.pi / 6 * carry ** 3))
            if target > 0.5 * self.psd.mean_volume():
                fresh = _draw_diameters(o, self.psd, target / self.volume, None, self.volume, gen) \
                    if target / self.volume < MAX_VOLUME_FRACTION else np.zeros(0)
            else:
                fresh = np.zeros(0)
        d = np.concatenate([carry, fresh])
        if d.size == 0:
            z = np.zeros((0, 3))
            return PourBatch(z, np.zeros(0), z.copy(), np.zeros(0))
        per = np.array(self.periodic)
        _check_fit(o, lo, hi, per, float(d.max()), self.min_gap)
        pos, ok = _rsa(lo, hi, 0.5 * d, per, self.min_gap, gen, int(self.max_attempts), avp, avr,
                       partial=True)
        vel = np.tile(np.asarray(self.velocity), (int(ok.sum()), 1))
        return PourBatch(pos[ok], 0.5 * d[ok], vel, d[~ok])


class Pour:
    """An operation that pours a :class:`PourSource` into a running simulation (``sim.add_operation``).

    At every ``trigger`` (default ``Every(time=1e-3)``, simulated seconds) it asks the source for its
    next batch, avoiding the particles already there, and inserts it with the source's velocity, until
    ``total`` particles (None: no limit) were inserted. Diameters that did not fit are carried over to
    the next batch. ``material`` must be one the simulation was built with; the simulation needs the
    room (``reserve=`` at construction), or insertion raises with the numbers. Attributes:
    ``inserted`` (particles so far), ``batches`` (list of counts), ``ids`` (new particle ids).
    """

    def __init__(self, source: PourSource, *, material, trigger=None, total: int | None = None):
        if not isinstance(source, PourSource):
            checks.fail("Pour", "source", source, None, "must be a PourSource", exc=TypeError)
        if total is not None:
            checks.integer("Pour", "total", total, lo=1)
        if trigger is None:
            from ..triggers import Every
            trigger = Every(time=1e-3)
        self.source, self.material, self.trigger = source, material, trigger
        self.total = None if total is None else int(total)
        self.inserted = 0
        self.batches: list[int] = []
        self.ids: list[np.ndarray] = []
        self._carry = np.zeros(0)

    @property
    def done(self) -> bool:
        """True once ``total`` particles were inserted."""
        return self.total is not None and self.inserted >= self.total

    def __call__(self, sim):
        if self.done:
            return
        snap = sim.snapshot()
        b = self.source.batch(len(self.batches), existing_positions=snap["position"],
                              existing_radii=snap["radius"], carry_over=self._carry)
        pos, rad, vel = b.positions, b.radii, b.velocities
        if self.total is not None and self.inserted + len(rad) > self.total:
            k = self.total - self.inserted
            pos, rad, vel = pos[:k], rad[:k], vel[:k]
        self._carry = b.unplaced_diameters
        if len(rad):
            self.ids.append(sim.insert_particles(positions=pos, radii=rad, material=self.material,
                                                 velocities=vel))
        self.inserted += len(rad)
        self.batches.append(int(len(rad)))


def rain_source(domain_lo, domain_hi, psd, *, z_bottom, thickness, x_range=None, y_range=None,
                velocity=(0.0, 0.0, -0.1), volume_fraction=0.15, count=None, seed=0,
                periodic=(False, False, False), min_gap=0.0, max_attempts=500) -> PourSource:
    """A :class:`PourSource` for raining powder onto a bed: a slab ``z_bottom ≤ z ≤ z_bottom +
    thickness`` [m] spanning the domain [domain_lo, domain_hi] [m] in x and y (or the given
    ``x_range``/``y_range`` (min, max) [m]). ``velocity`` [m/s] (default 0.1 m/s along -z),
    ``volume_fraction`` per batch (dimensionless) or ``count`` per batch, ``seed`` (int),
    ``periodic`` axes of the domain, ``min_gap`` [m]. The slab must lie inside the domain.
    """
    o = "rain_source"
    dlo, dhi = _box(o, domain_lo, domain_hi, names=("domain_lo", "domain_hi"))
    th = checks.number(o, "thickness", thickness, "m", lo=0.0, lo_open=True)
    zb = checks.number(o, "z_bottom", z_bottom, "m")
    lo = dlo.copy()
    hi = dhi.copy()
    for ax, rng_ in ((0, x_range), (1, y_range)):
        if rng_ is not None:
            try:
                a, b = (float(v) for v in rng_)
            except (TypeError, ValueError):
                checks.fail(o, "xy"[ax] + "_range", rng_, "m", "must be (min, max)")
            if not b > a:
                checks.fail(o, "xy"[ax] + "_range", rng_, "m", "needs max > min")
            lo[ax], hi[ax] = a, b
    lo[2], hi[2] = zb, zb + th
    _box(o, lo, hi, (dlo, dhi))
    return PourSource(tuple(lo), tuple(hi), psd, velocity=velocity,
                      volume_fraction=None if count is not None else volume_fraction,
                      count=count, seed=seed, periodic=periodic, min_gap=min_gap,
                      max_attempts=max_attempts, domain=(tuple(dlo), tuple(dhi)))


def heap_box(psd, *, blade_x, z_bottom, length, height, y_range, direction=1, clearance=0.0,
             volume_fraction=0.3, count=None, rng=None, periodic=(False, False, False),
             min_gap=0.0, method="rsa", jitter=1.0, avoid_positions=None, avoid_radii=None,
             domain=None):
    """A box of powder ahead of a blade or roller (the heap it will push).

    The box spans x from ``blade_x + clearance`` to ``blade_x + clearance + length`` when the
    spreader moves toward +x (``direction=1``; mirrored for ``direction=-1``), ``blade_x`` [m]
    being the spreader's front face; ``z_bottom ≤ z ≤ z_bottom + height`` [m] and ``y_range``
    (min, max) [m]. Filled at ``volume_fraction`` (default 0.3, within RSA's reach) or with
    ``count`` particles by ``method="rsa"`` (:func:`fill_box`) or ``"lattice"``
    (:func:`lattice_fill`, denser). A heap settles to ≈ 0.5–0.6 only after pouring/settling
    under gravity. Other arguments as in :func:`fill_box`. Returns (positions (N, 3) [m],
    radii (N,) [m]).
    """
    o = "heap_box"
    if direction not in (1, -1):
        checks.fail(o, "direction", direction, None, "must be +1 (spreading toward +x) or -1")
    length = checks.number(o, "length", length, "m", lo=0.0, lo_open=True)
    height = checks.number(o, "height", height, "m", lo=0.0, lo_open=True)
    c = checks.number(o, "clearance", clearance, "m", lo=0.0)
    try:
        y0, y1 = (float(v) for v in y_range)
    except (TypeError, ValueError):
        checks.fail(o, "y_range", y_range, "m", "must be (min, max)")
    bx = float(blade_x)
    if direction == 1:
        x0, x1 = bx + c, bx + c + float(length)
    else:
        x0, x1 = bx - c - float(length), bx - c
    lo = (x0, y0, float(z_bottom))
    hi = (x1, y1, float(z_bottom) + float(height))
    _box(o, lo, hi, domain)
    if method == "rsa":
        return fill_box(lo, hi, psd, volume_fraction=None if count is not None else volume_fraction,
                        count=count, rng=rng, periodic=periodic, min_gap=min_gap,
                        avoid_positions=avoid_positions, avoid_radii=avoid_radii, domain=domain)
    if method == "lattice":
        if avoid_positions is not None:
            checks.fail(o, "method", method, None, "must be 'rsa' with avoid_positions ('lattice' cannot avoid)")
        return lattice_fill(lo, hi, psd, volume_fraction=None if count is not None
                            else volume_fraction, count=count, rng=rng, periodic=periodic,
                            min_gap=min_gap, jitter=jitter, domain=domain)
    checks.choice(o, "method", method, ("rsa", "lattice"))
