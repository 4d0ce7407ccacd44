"""Overlap-free insertion of spherical particles, in pure numpy.

Positions and radii are in metres [m], velocities in m/s, volume fractions dimensionless (solid
volume / region volume). Every function returns particles that do not overlap each other nor the
particles passed in ``avoid_positions``/``avoid_radii``: for every pair the centre distance is at
least ``r_i + r_j + min_gap`` (minimum image along periodic axes). Along a non-periodic axis a
particle lies entirely inside the region (``lo + r ≤ x ≤ hi - r``; ``min_gap`` does not apply to
the region's faces); along a periodic axis its centre lies in ``[lo, hi)``.

* :func:`fill_box` — random sequential addition (RSA), largest particles first, batched and
  vectorised over a cell grid, with coverage voxels that steer candidates away from excluded
  space late in the fill (1e5 particles at φ = 0.30 in about 8 s on one core, see
  ``benchmarks/bench_insertion.py``). RSA of spheres saturates near a volume fraction of 0.38
  (monodisperse; with the default ``max_attempts`` it stops at ≈ 0.36, ≈ 0.38 for Amrapurkar's
  capped normal N(90, 18) µm and ≈ 0.40 for the wide N(30, 10) µm PSD of the GranOO IN718 paper; less in small walled boxes): above that it
  raises :class:`InsertionJammedError` with the fraction reached. For denser beds pour the particles (:class:`PourSource`) and let them settle under
  gravity, or start from :func:`lattice_fill`.
* :func:`lattice_fill` — jittered face-centred-cubic lattice, deterministic fractions up to
  ~0.6 for monodisperse powders (limited by the largest particle for wide PSDs).
* :class:`PourSource` / :func:`rain_source` — a region above the bed that generates batches of
  particles (positions, radii, downward velocities) for the engine to insert during a run.
* :func:`heap_box` — a box of powder ahead of a blade or roller.

Everything is deterministic for a given seed.

The package's modules: :mod:`~taichidem.insertion.rsa` (the random sequential addition core and its
errors), :mod:`~taichidem.insertion.fill` (:func:`fill_box`, :func:`lattice_fill`) and
:mod:`~taichidem.insertion.pour` (:class:`PourSource`, :class:`Pour`, :func:`rain_source`,
:func:`heap_box`); every name is imported from ``taichidem.insertion``.
"""
from __future__ import annotations

from .fill import fill_box, lattice_fill
from .pour import Pour, PourBatch, PourSource, heap_box, rain_source
from .rsa import MAX_VOLUME_FRACTION, InsertionJammedError, InsertionTooDenseError, rsa_fraction_bound

__all__ = [
    "fill_box",
    "lattice_fill",
    "heap_box",
    "PourSource",
    "Pour",
    "PourBatch",
    "rain_source",
    "InsertionJammedError",
    "InsertionTooDenseError",
    "MAX_VOLUME_FRACTION",
    "rsa_fraction_bound",
]
