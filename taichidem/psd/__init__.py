"""Particle size distributions (PSDs) for powders, in pure numpy.

All diameters are in metres [m]; a 45 µm powder is ``45e-6``.

Every distribution is a frozen dataclass with a keyword-only ``basis`` field that says what the
*stated* parameters describe:

``basis="number"``
    the stated CDF is the fraction of particles (by count) with diameter ≤ d;
``basis="mass"``
    the stated CDF is the fraction of powder mass (equivalently solid volume, at uniform density)
    in particles with diameter ≤ d, as laser-diffraction and sieve analyses usually report.

The two are related by ``f_mass(d) ∝ d³ f_number(d)``. :meth:`ParticleSizeDistribution.sample`
always returns particle diameters drawn *by number* (one value per particle, to be simulated), so
that a histogram of ``d`` weighted by ``d³`` reproduces a mass-basis CDF.
:meth:`~ParticleSizeDistribution.cdf`, :meth:`~ParticleSizeDistribution.ppf`, the moments and the
percentile helpers take ``basis=`` too (default ``"number"``), whatever basis the distribution was
stated in.

Conversion between the bases is analytic for :class:`LogNormal` (Hoshino–Hatch: the number median
is the mass median times ``exp(-3 σ²)``, σ = ln σ_g), :class:`Monodisperse` and :class:`Discrete`
(exact sums over the listed sizes); for the other
classes it uses a fine node table of the stated CDF (about 8000 nodes, or the table points of
:class:`Tabulated`) with the stated density taken as constant between nodes, on which the other
basis' CDF and its inverse are integrated in closed form (exact for :class:`Tabulated`; relative
errors of order 1e-8 otherwise).

No scipy is needed: the standard normal CDF uses :func:`math.erfc` and its inverse a rational
approximation (Acklam) refined by two Halley steps, accurate to about 1e-15 relative.

The package's modules: :mod:`~taichidem.psd.base` (the base class and the shared numerics),
:mod:`~taichidem.psd.parametric` (:class:`Monodisperse`, :class:`Normal`, :class:`TruncatedNormal`,
:class:`LogNormal`) and :mod:`~taichidem.psd.measured` (:class:`FromPercentiles`, :class:`Tabulated`,
:class:`Discrete`); every name is imported from ``taichidem.psd``.
"""
from __future__ import annotations

from .base import ParticleSizeDistribution, as_generator, standard_normal_cdf, standard_normal_ppf
from .measured import Discrete, FromPercentiles, Tabulated
from .parametric import LogNormal, Monodisperse, Normal, TruncatedNormal

__all__ = [
    "ParticleSizeDistribution",
    "Monodisperse",
    "Normal",
    "TruncatedNormal",
    "LogNormal",
    "FromPercentiles",
    "Tabulated",
    "Discrete",
    "standard_normal_cdf",
    "standard_normal_ppf",
    "as_generator",
]
