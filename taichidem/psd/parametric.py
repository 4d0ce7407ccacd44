"""Parametric particle size distributions: :class:`Monodisperse`, :class:`TruncatedNormal`, :class:`Normal`
and :class:`LogNormal` (diameters in metres [m]).
"""
from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass
from functools import cached_property

import numpy as np

from .. import checks
from .base import (ParticleSizeDistribution, _BASES, _BothBases, _SQRT2, _erfc, standard_normal_cdf,
                   standard_normal_ppf)


# ----------------------------------------------------------------------------------------------
# Monodisperse
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Monodisperse(ParticleSizeDistribution):
    """All particles have the same diameter ``diameter`` [m] (number and mass bases coincide)."""

    diameter: float
    _: KW_ONLY
    basis: str = "number"

    def __post_init__(self):
        object.__setattr__(self, "diameter", checks.number("Monodisperse", "diameter", self.diameter, "m",
                                                           lo=0.0, lo_open=True))
        checks.choice("Monodisperse", "basis", self.basis, _BASES)

    def support(self):
        """(diameter, diameter) [m]."""
        return (self.diameter, self.diameter)

    def _stated_cdf(self, d):
        return np.where(np.asarray(d) >= self.diameter, 1.0, 0.0)

    def _stated_ppf(self, q):
        return np.full(np.shape(q), self.diameter)

    _other_cdf = _stated_cdf
    _other_ppf = _stated_ppf

    def _number_moment(self, k):
        return self.diameter ** k


# ----------------------------------------------------------------------------------------------
# (Truncated) normal
# ----------------------------------------------------------------------------------------------
class _TruncNormalMixin(ParticleSizeDistribution):
    mean: float
    std: float

    def _bounds(self) -> tuple[float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def support(self):
        """Truncation bounds (lo, hi) [m]; hi may be ``inf``."""
        return self._bounds()

    @cached_property
    def _tn(self):
        lo, hi = self._bounds()
        alpha = (lo - self.mean) / self.std
        beta = (hi - self.mean) / self.std
        upper = alpha > 0.0  # whole support above the mean: work with survival functions
        if upper:
            sa = 0.5 * math.erfc(alpha / _SQRT2)
            sb = 0.5 * math.erfc(beta / _SQRT2)
            z = sa - sb
        else:
            pa = 0.5 * math.erfc(-alpha / _SQRT2)
            pb = 0.5 * math.erfc(-beta / _SQRT2)
            z = pb - pa
            sa = pa  # reuse slot: lower-branch reference value
        return alpha, beta, upper, sa, z

    def _stated_cdf(self, d):
        alpha, beta, upper, ref, z = self._tn
        x = np.clip((np.asarray(d, float) - self.mean) / self.std, alpha, beta)
        if upper:
            out = (ref - 0.5 * _erfc(x / _SQRT2)) / z
        else:
            out = (0.5 * _erfc(-x / _SQRT2) - ref) / z
        return np.clip(out, 0.0, 1.0)

    def _stated_ppf(self, q):
        alpha, beta, upper, ref, z = self._tn
        qa = np.asarray(q, float)
        if upper:
            s = np.clip(ref - qa * z, 0.0, 1.0)
            x = -np.asarray(standard_normal_ppf(s))
        else:
            p = np.clip(ref + qa * z, 0.0, 1.0)
            x = np.asarray(standard_normal_ppf(p))
        x = np.clip(x, alpha, beta)
        lo, hi = self._bounds()
        out = np.clip(self.mean + self.std * x, lo, hi)
        out = np.where(qa <= 0.0, lo, np.where(qa >= 1.0, hi, out))
        return out


def _check_normal(owner, mean, std, lo, hi):
    mean = checks.number(owner, "mean", mean, "m", lo=0.0, lo_open=True)
    std = checks.number(owner, "std", std, "m")
    if std <= 0.0:
        checks.fail(owner, "std", std, "m", "must be > 0 (use Monodisperse for a single size)")
    lo = checks.number(owner, "lo", lo, "m", lo=0.0, lo_open=True)
    if not (isinstance(hi, (int, float, np.floating)) and hi == math.inf):
        hi = checks.number(owner, "hi", hi, "m")
    if hi <= lo:
        checks.fail(owner, "hi", hi, "m", f"must be > lo = {lo!r} m")
    a, b = (lo - mean) / std, (hi - mean) / std
    if a > 0:
        z = 0.5 * math.erfc(a / _SQRT2) - 0.5 * math.erfc(b / _SQRT2)
    else:
        z = 0.5 * math.erfc(-b / _SQRT2) - 0.5 * math.erfc(-a / _SQRT2)
    if not z > 1e-300:
        checks.fail(owner, "lo, hi", (lo, hi), "m",
                    f"the interval holds no probability of N(mean={mean!r} m, std={std!r} m)")
    return mean, std, lo, float(hi)


@dataclass(frozen=True)
class TruncatedNormal(_TruncNormalMixin):
    """Normal distribution N(mean, std²) of diameter truncated to [lo, hi] and renormalised [m].

    The capped PSD of Amrapurkar's thesis is ``TruncatedNormal(90e-6, 18e-6, 60e-6, 120e-6)``; that of
    the GranOO IN718 paper is ``TruncatedNormal(30e-6, 10e-6, 7e-6, 70e-6)``. ``mean`` and ``std`` are the parameters of the
    parent normal (the truncated distribution's own mean and spread differ; see
    :meth:`mean_diameter`). Requires 0 < lo < hi (hi may be ``math.inf``), std > 0.
    ``basis`` says whether the stated distribution is by number (default) or by mass.
    """

    mean: float
    std: float
    lo: float
    hi: float
    _: KW_ONLY
    basis: str = "number"

    def __post_init__(self):
        m, s, lo, hi = _check_normal("TruncatedNormal", self.mean, self.std, self.lo, self.hi)
        for k, v in (("mean", m), ("std", s), ("lo", lo), ("hi", hi)):
            object.__setattr__(self, k, v)
        checks.choice("TruncatedNormal", "basis", self.basis, _BASES)

    def _bounds(self):
        return (self.lo, self.hi)


@dataclass(frozen=True)
class Normal(_TruncNormalMixin):
    """Normal distribution of diameter, N(mean, std²) [m], made physical by truncation at a
    positive lower bound ``lo`` [m] (renormalised; no upper bound).

    Default ``lo = mean / 10``: it removes a fraction Φ((mean/10 - mean)/std) of the parent
    normal, negligible for Amrapurkar's N(90 µm, 18 µm) (3e-6) and 0.35 % for the GranOO IN718
    paper's N(30 µm, 10 µm). Pass ``lo`` explicitly (or use :class:`TruncatedNormal`) to control it; a
    mass-basis normal is very sensitive to ``lo`` because number density ∝ mass density / d³.
    ``mean`` and ``std`` are the parent normal's parameters.
    """

    mean: float
    std: float
    _: KW_ONLY
    lo: float | None = None
    basis: str = "number"

    def __post_init__(self):
        mean = checks.number("Normal", "mean", self.mean, "m", lo=0.0, lo_open=True)
        lo = mean / 10.0 if self.lo is None else self.lo
        m, s, lo, _hi = _check_normal("Normal", mean, self.std, lo, math.inf)
        for k, v in (("mean", m), ("std", s), ("lo", lo)):
            object.__setattr__(self, k, v)
        checks.choice("Normal", "basis", self.basis, _BASES)

    @property
    def hi(self) -> float:
        """Upper bound [m]: always ``inf``."""
        return math.inf

    def _bounds(self):
        return (self.lo, math.inf)

@dataclass(frozen=True)
class LogNormal(_BothBases):
    """Log-normal distribution of diameter: ln(d / 1 m) ~ N(ln median, ln(sigma_g)²).

    ``median`` [m] is the median of the stated basis (e.g. the mass median d50,3 for
    ``basis="mass"``); ``sigma_g`` (dimensionless, > 1) is the geometric standard deviation, so
    σ = ln sigma_g is the standard deviation of ln d and d84/d50 = sigma_g. To give the
    parameters of ln d directly use :meth:`from_log_params` (mu = ln(median / 1 m), sigma).
    A log-normal stays log-normal with the same σ in the other basis; the medians obey
    Hoshino–Hatch: median_number = median_mass · exp(-3 σ²).
    """

    median: float
    sigma_g: float
    _: KW_ONLY
    basis: str = "number"

    def __post_init__(self):
        object.__setattr__(self, "median", checks.number("LogNormal", "median", self.median, "m",
                                                         lo=0.0, lo_open=True))
        g = checks.number("LogNormal", "sigma_g", self.sigma_g, "-")
        if g <= 1.0:
            checks.fail("LogNormal", "sigma_g", self.sigma_g, "-",
                        "must be > 1 (geometric standard deviation; use Monodisperse for 1)")
        object.__setattr__(self, "sigma_g", g)
        checks.choice("LogNormal", "basis", self.basis, _BASES)

    @classmethod
    def from_log_params(cls, mu: float, sigma: float, *, basis: str = "number") -> "LogNormal":
        """Build from mu = mean of ln(d / 1 m) (dimensionless, e.g. ln(45e-6) = -10.01) and
        sigma = standard deviation of ln d (dimensionless, > 0)."""
        mu = checks.number("LogNormal.from_log_params", "mu", mu, "-")
        s = checks.number("LogNormal.from_log_params", "sigma", sigma, "-")
        if s <= 0.0:
            checks.fail("LogNormal.from_log_params", "sigma", sigma, "-", "must be > 0")
        return cls(math.exp(mu), math.exp(s), basis=basis)

    @property
    def sigma(self) -> float:
        """σ = ln(sigma_g), standard deviation of ln d (dimensionless)."""
        return math.log(self.sigma_g)

    def _mu(self, basis: str) -> float:
        s2 = self.sigma ** 2
        mu = math.log(self.median)
        if basis == self.basis:
            return mu
        return mu - 3.0 * s2 if self.basis == "mass" else mu + 3.0 * s2

    def support(self):
        """(0, inf) [m]; sampled values are always > 0."""
        return (0.0, math.inf)

    def _cdf_b(self, d, basis):
        da = np.asarray(d, float)
        with np.errstate(divide="ignore"):
            z = (np.log(np.maximum(da, 0.0)) - self._mu(basis)) / self.sigma
        return np.asarray(standard_normal_cdf(z), float)

    def _ppf_b(self, q, basis):
        return np.exp(self._mu(basis) + self.sigma * np.asarray(standard_normal_ppf(q), float))

    def _number_moment(self, k):
        return math.exp(k * self._mu("number") + 0.5 * (k * self.sigma) ** 2)
