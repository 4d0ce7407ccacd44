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
"""
from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass
from functools import cached_property

import numpy as np

from .. import checks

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

_BASES = ("number", "mass")
_SQRT2 = math.sqrt(2.0)
_SQRT2PI = math.sqrt(2.0 * math.pi)
_Z90 = 1.2815515655446004  # standard normal 90th percentile
_erfc_obj = np.frompyfunc(math.erfc, 1, 1)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def as_generator(rng=None) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` from ``rng``.

    ``rng`` may be ``None`` (fresh OS entropy, not reproducible), an ``int`` seed or a
    :class:`numpy.random.SeedSequence` (reproducible), or an existing ``Generator`` (used as is,
    and advanced). No units.
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer, np.random.SeedSequence)):
        if isinstance(rng, (int, np.integer)) and rng < 0:
            raise ValueError(f"rng = {rng!r} (seed): must be a non-negative integer")
        return np.random.default_rng(rng)
    raise TypeError(
        f"rng = {rng!r}: expected None, an int seed, a SeedSequence or a numpy Generator")


def _erfc(x: np.ndarray) -> np.ndarray:
    return np.asarray(_erfc_obj(np.asarray(x, dtype=float)), dtype=float)


def standard_normal_cdf(x):
    """Standard normal CDF Φ(x) (dimensionless), accurate to rounding in both tails."""
    xa = np.asarray(x, dtype=float)
    out = 0.5 * _erfc(-xa / _SQRT2)
    return float(out) if out.ndim == 0 else out


def _acklam_lower(p: np.ndarray) -> np.ndarray:
    """Acklam's rational approximation of Φ⁻¹(p) for 0 < p ≤ 0.5 (rel. error < 1.2e-9)."""
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
         1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
         6.680131188771972e01, -1.328068155288572e01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
         -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
         3.754408661907416e00)
    x = np.empty_like(p)
    tail = p < 0.02425
    if np.any(tail):
        t = np.sqrt(-2.0 * np.log(p[tail]))
        x[tail] = ((((((c[0] * t + c[1]) * t + c[2]) * t + c[3]) * t + c[4]) * t + c[5])
                   / ((((d[0] * t + d[1]) * t + d[2]) * t + d[3]) * t + 1.0))
    mid = ~tail
    if np.any(mid):
        r = p[mid] - 0.5
        s = r * r
        x[mid] = ((((((a[0] * s + a[1]) * s + a[2]) * s + a[3]) * s + a[4]) * s + a[5]) * r
                  / (((((b[0] * s + b[1]) * s + b[2]) * s + b[3]) * s + b[4]) * s + 1.0))
    return x


def standard_normal_ppf(q):
    """Inverse standard normal CDF Φ⁻¹(q) (dimensionless) for q in [0, 1].

    Acklam's approximation refined by two Halley steps on ``Φ(x) - q`` (evaluated in the lower
    half by symmetry, where :func:`math.erfc` keeps full relative accuracy): |error| ≲ 1e-15·|x|.
    Returns ``-inf`` at 0 and ``+inf`` at 1; raises ValueError outside [0, 1] or for NaN.
    """
    qa = np.asarray(q, dtype=float)
    if np.any(~((qa >= 0.0) & (qa <= 1.0))):
        bad = qa[~((qa >= 0.0) & (qa <= 1.0))].ravel()[0]
        raise ValueError(f"standard_normal_ppf: q = {bad!r} (probability) must lie in [0, 1]")
    flat = qa.ravel()
    p = np.minimum(flat, 1.0 - flat)  # exact for q >= 0.5 (Sterbenz)
    out = np.full(p.shape, -np.inf)
    ok = p > 0.0
    if np.any(ok):
        pp = p[ok]
        x = _acklam_lower(pp)
        for _ in range(2):
            e = 0.5 * _erfc(-x / _SQRT2) - pp
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                u = e * _SQRT2PI * np.exp(0.5 * x * x)
                xn = x - u / (1.0 + 0.5 * x * u)
            x = np.where(np.isfinite(xn), xn, x)
        out[ok] = x
    out = np.where(flat > 0.5, -out, out)
    out = out.reshape(qa.shape)
    return float(out) if out.ndim == 0 else out


def _numbers(owner: str, field: str, value, unit: str) -> np.ndarray:
    """``value`` flattened to a float64 array (a table column); not finite values are left to the caller."""
    try:
        return np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        checks.fail(owner, field, value, unit, "must be a sequence of numbers")


def _ret(arr: np.ndarray, like):
    return float(arr) if np.ndim(like) == 0 else arr


def _avg_pow(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Mean of d**s over [a, b] for a uniform density (a < b > 0)."""
    if s == -1.0:
        return np.log(b / a) / (b - a)
    e = s + 1.0
    return (b ** e - a ** e) / (e * (b - a))


# ----------------------------------------------------------------------------------------------
# base class
# ----------------------------------------------------------------------------------------------
class ParticleSizeDistribution:
    """Base class of the PSDs. Subclasses set ``basis`` and implement the stated CDF/inverse.

    Public methods (diameters in m, probabilities and percentiles dimensionless):
    :meth:`sample`, :meth:`cdf`, :meth:`ppf`, :meth:`percentile`, :meth:`percentiles`
    (d10, d50, d90), :meth:`moment`, :meth:`mean_diameter`, :meth:`std_diameter`,
    :meth:`sauter_mean_diameter`, :meth:`mean_volume`, :meth:`support`.
    """

    basis: str
    _N_NODES = 4097

    # -- to implement ------------------------------------------------------------------------
    def support(self) -> tuple[float, float]:  # pragma: no cover - abstract
        """Smallest and largest possible diameter (m); the upper one may be ``inf``."""
        raise NotImplementedError

    def _stated_cdf(self, d: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _stated_ppf(self, q: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _extra_nodes(self) -> np.ndarray:
        return np.empty(0)

    # -- node table for the other basis -------------------------------------------------------
    def _nodes(self) -> np.ndarray:
        z = np.linspace(-8.5, 8.5, self._N_NODES)
        x = self._stated_ppf(standard_normal_cdf(z))
        lo, hi = self.support()
        extra = [v for v in (lo, hi) if math.isfinite(v) and v > 0.0]
        # plus a geometric grid over the bulk (the probit grid is sparse in the middle of a
        # narrow truncated support)
        g_lo = lo if (math.isfinite(lo) and lo > 0.0) else float(self._stated_ppf(np.array(1e-12)))
        g_hi = hi if math.isfinite(hi) else float(self._stated_ppf(np.array(1.0 - 1e-12)))
        geo = np.geomspace(g_lo, g_hi, self._N_NODES) if g_hi > g_lo > 0.0 else np.empty(0)
        x = np.concatenate([x, geo, np.asarray(extra, float), self._extra_nodes()])
        x = np.unique(x[np.isfinite(x) & (x > 0.0)])
        keep = np.concatenate([[True], np.diff(x) > 1e-10 * x[1:]])
        return x[keep]

    @cached_property
    def _table(self):
        x = self._nodes()
        F = np.clip(np.asarray(self._stated_cdf(x), float), 0.0, 1.0)
        F = np.maximum.accumulate(F)
        F[0] = 0.0  # lumps the (≤ 1e-17) stated mass below the first node into interval 0
        F[-1] = 1.0
        a, b = x[:-1], x[1:]
        p = np.diff(F)
        # weight of each interval in the *other* basis, stated density constant inside
        k = 3.0 if self.basis == "number" else -3.0
        w = p * _avg_pow(a, b, k)
        C = np.concatenate([[0.0], np.cumsum(w)])
        C /= C[-1]
        C[-1] = 1.0
        return {"x": x, "p": p, "a": a, "b": b, "C": C, "e": k + 1.0}

    def _other_cdf(self, d: np.ndarray) -> np.ndarray:
        t = self._table
        x, C, e = t["x"], t["C"], t["e"]
        dd = np.clip(d, x[0], x[-1])
        i = np.clip(np.searchsorted(x, dd, side="right") - 1, 0, len(x) - 2)
        a, b = x[i], x[i + 1]
        frac = (dd ** e - a ** e) / (b ** e - a ** e)
        out = C[i] + (C[i + 1] - C[i]) * np.clip(frac, 0.0, 1.0)
        out = np.where(d < x[0], 0.0, np.where(d >= x[-1], 1.0, out))
        return out

    def _other_ppf(self, q: np.ndarray) -> np.ndarray:
        t = self._table
        x, C, e = t["x"], t["C"], t["e"]
        i = np.clip(np.searchsorted(C, q, side="left") - 1, 0, len(x) - 2)
        a, b = x[i], x[i + 1]
        dC = C[i + 1] - C[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(dC > 0, (q - C[i]) / dC, 0.0)
        frac = np.clip(frac, 0.0, 1.0)
        out = (a ** e + frac * (b ** e - a ** e)) ** (1.0 / e)
        return np.clip(out, a, b)

    # -- public API ---------------------------------------------------------------------------
    def cdf(self, d, *, basis: str = "number"):
        """Cumulative fraction (by number or by mass, dimensionless) of diameters ≤ ``d`` [m]."""
        b = checks.choice(type(self).__name__ + ".cdf", "basis", basis, _BASES)
        da = np.asarray(d, dtype=float)
        out = self._stated_cdf(da) if b == self.basis else self._other_cdf(da)
        return _ret(np.asarray(out, float), d)

    def ppf(self, q, *, basis: str = "number"):
        """Inverse CDF: diameter [m] below which a fraction ``q`` (in [0, 1], by number or by
        mass) of the powder lies. Exact inverse of :meth:`cdf` on the same basis."""
        owner = type(self).__name__ + ".ppf"
        b = checks.choice(owner, "basis", basis, _BASES)
        qa = np.asarray(q, dtype=float)
        if np.any(~((qa >= 0.0) & (qa <= 1.0))):
            bad = qa[~((qa >= 0.0) & (qa <= 1.0))].ravel()[0]
            checks.fail(owner, "q", float(bad), "-", "must lie in [0, 1]")
        out = self._stated_ppf(qa) if b == self.basis else self._other_ppf(qa)
        return _ret(np.asarray(out, float), q)

    def percentile(self, p, *, basis: str = "number"):
        """Diameter [m] at percentile ``p`` (in percent, 0–100) by number or by mass."""
        pa = np.asarray(p, dtype=float)
        if np.any(~((pa >= 0.0) & (pa <= 100.0))):
            checks.fail(type(self).__name__ + ".percentile", "p", p, "%", "must lie in [0, 100]")
        return self.ppf(pa / 100.0 if pa.ndim else float(pa) / 100.0, basis=basis)

    def percentiles(self, *, basis: str = "number") -> tuple[float, float, float]:
        """(d10, d50, d90) [m], by number (default) or by mass."""
        return tuple(float(v) for v in self.ppf(np.array([0.1, 0.5, 0.9]), basis=basis))

    def _number_moment(self, k: float) -> float:
        t = self._table
        a, b, p = t["a"], t["b"], t["p"]
        m = p > 0
        a, b, p = a[m], b[m], p[m]
        if self.basis == "number":
            return float(np.sum(p * _avg_pow(a, b, k)))
        return float(np.sum(p * _avg_pow(a, b, k - 3.0)) / np.sum(p * _avg_pow(a, b, -3.0)))

    def moment(self, k: float, *, basis: str = "number") -> float:
        """Raw moment E[d**k] [m**k] of the diameter, by number (default) or by mass."""
        b = checks.choice(type(self).__name__ + ".moment", "basis", basis, _BASES)
        k = float(k)
        if b == "number":
            return self._number_moment(k)
        return self._number_moment(k + 3.0) / self._number_moment(3.0)

    def mean_diameter(self, *, basis: str = "number") -> float:
        """Mean diameter [m]: by number d̄ = E_N[d] (default); by mass it is the De Brouckère
        mean d43 = E_N[d⁴]/E_N[d³]."""
        return self.moment(1.0, basis=basis)

    def std_diameter(self, *, basis: str = "number") -> float:
        """Standard deviation of the diameter [m], by number (default) or by mass."""
        m1 = self.moment(1.0, basis=basis)
        m2 = self.moment(2.0, basis=basis)
        return math.sqrt(max(m2 - m1 * m1, 0.0))

    def sauter_mean_diameter(self) -> float:
        """Sauter mean diameter d32 = E_N[d³]/E_N[d²] [m]."""
        return self.moment(3.0) / self.moment(2.0)

    def mean_volume(self) -> float:
        """Mean particle volume (π/6) E_N[d³] [m³] (by number: volume per particle)."""
        return math.pi / 6.0 * self.moment(3.0)

    def sample(self, n: int, *, rng=None) -> np.ndarray:
        """Draw ``n`` particle diameters [m] by number (shape ``(n,)``).

        ``rng``: None (fresh entropy), an int seed (reproducible) or a numpy Generator.
        Uses inverse-transform sampling with uniforms strictly inside (0, 1), so the same seed
        gives the same diameters and no diameter is ever 0 or infinite.
        """
        owner = type(self).__name__ + ".sample"
        n = checks.integer(owner, "n", n, lo=0)
        gen = as_generator(rng)
        u = (gen.integers(0, 1 << 53, size=int(n), dtype=np.int64) + 0.5) / float(1 << 53)
        return np.asarray(self.ppf(u, basis="number"), dtype=float).reshape(int(n))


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

    Seed 001's capped PSD is ``TruncatedNormal(90e-6, 18e-6, 60e-6, 120e-6)``; seed 003's is
    ``TruncatedNormal(30e-6, 10e-6, 7e-6, 70e-6)``. ``mean`` and ``std`` are the parameters of the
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
    normal, negligible for seed 001's N(90 µm, 18 µm) (3e-6) and 0.35 % for seed 003's
    N(30 µm, 10 µm). Pass ``lo`` explicitly (or use :class:`TruncatedNormal`) to control it; a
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


# ----------------------------------------------------------------------------------------------
# Log-normal
# ----------------------------------------------------------------------------------------------
class _BothBases(ParticleSizeDistribution):
    """A distribution whose CDF and quantile function are known in both bases (``_cdf_b(d, basis)``,
    ``_ppf_b(q, basis)``): the stated basis and the other one read from them."""

    def _stated_cdf(self, d):
        return self._cdf_b(d, self.basis)

    def _stated_ppf(self, q):
        return self._ppf_b(q, self.basis)

    def _other_cdf(self, d):
        return self._cdf_b(d, "mass" if self.basis == "number" else "number")

    def _other_ppf(self, q):
        return self._ppf_b(q, "mass" if self.basis == "number" else "number")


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


# ----------------------------------------------------------------------------------------------
# From d10 / d50 / d90
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FromPercentiles(ParticleSizeDistribution):
    """PSD through three stated percentiles ``d10 < d50 < d90`` [m] (seed 002: 24/48/72 µm).

    ``method="split_lognormal"`` (default, the more faithful): a monotone piecewise
    interpolation of the CDF in probit–log space, z(d) = Φ⁻¹(F(d)) linear in ln d on each side of
    d50 (two log-normal halves, σ₁ = ln(d50/d10)/z90 below the median and σ₂ = ln(d90/d50)/z90
    above), so d10, d50 and d90 are reproduced exactly for any input; the tails continue the two
    halves. ``method="lognormal"``: a single log-normal fitted by least squares in log space
    (ln d_p = μ + σ z_p), which cannot pass through all three points unless they are
    log-symmetric; its residual is reported by :attr:`lognormal_fit_residual` — for seed 002's
    24/48/72 µm it misplaces d50 by ≈ 9 %, hence the default.

    Optional ``lo``/``hi`` [m] (split_lognormal only; lo < d10, hi > d90) bound the support: the
    tail below d10 (above d90) is renormalised inside [lo, d10] ([d90, hi]) so that the three
    percentiles still hold exactly. Default: unbounded tails (particles a few times smaller than
    d10 occur with small probability; bound them to protect the time step).
    """

    d10: float
    d50: float
    d90: float
    _: KW_ONLY
    basis: str = "number"
    method: str = "split_lognormal"
    lo: float | None = None
    hi: float | None = None

    def __post_init__(self):
        o = "FromPercentiles"
        d10 = checks.number(o, "d10", self.d10, "m", lo=0.0, lo_open=True)
        d50 = checks.number(o, "d50", self.d50, "m", lo=0.0, lo_open=True)
        d90 = checks.number(o, "d90", self.d90, "m", lo=0.0, lo_open=True)
        if not d50 > d10:
            checks.fail(o, "d50", d50, "m", f"must be > d10 = {d10!r} m")
        if not d90 > d50:
            checks.fail(o, "d90", d90, "m", f"must be > d50 = {d50!r} m")
        checks.choice(o, "basis", self.basis, _BASES)
        if self.method not in ("split_lognormal", "lognormal"):
            checks.fail(o, "method", self.method, None, 'must be "split_lognormal" or "lognormal"')
        if self.lo is not None:
            lo = checks.number(o, "lo", self.lo, "m", lo=0.0, lo_open=True)
            if not lo < d10:
                checks.fail(o, "lo", lo, "m", f"must be < d10 = {d10!r} m")
            object.__setattr__(self, "lo", lo)
        if self.hi is not None:
            hi = checks.number(o, "hi", self.hi, "m", lo=0.0, lo_open=True)
            if not hi > d90:
                checks.fail(o, "hi", hi, "m", f"must be > d90 = {d90!r} m")
            object.__setattr__(self, "hi", hi)
        if self.method == "lognormal" and (self.lo is not None or self.hi is not None):
            checks.fail(o, "lo/hi", (self.lo, self.hi), "m",
                        'bounds are only supported with method="split_lognormal"')
        for k, v in (("d10", d10), ("d50", d50), ("d90", d90)):
            object.__setattr__(self, k, v)

    # -- the log-normal least-squares fit -------------------------------------------------------
    @property
    def lognormal_fit(self) -> tuple[float, float]:
        """Least-squares log-normal through the three points: (median [m], sigma_g [-])."""
        l10, l50, l90 = (math.log(v) for v in (self.d10, self.d50, self.d90))
        mu = (l10 + l50 + l90) / 3.0  # z-values -z90, 0, z90 sum to zero
        sigma = (l90 - l10) / (2.0 * _Z90)
        return math.exp(mu), math.exp(sigma)

    @property
    def lognormal_fit_residual(self) -> float:
        """RMS residual of the least-squares log-normal in ln d (dimensionless; ≈ relative
        error in diameter). 0 when the three points are log-symmetric."""
        med, sg = self.lognormal_fit
        mu, s = math.log(med), math.log(sg)
        r = [math.log(d) - (mu + s * z)
             for d, z in ((self.d10, -_Z90), (self.d50, 0.0), (self.d90, _Z90))]
        return math.sqrt(sum(x * x for x in r) / 3.0)

    @property
    def fit_residual(self) -> float:
        """Largest relative error of the chosen model at the three stated percentiles
        (dimensionless): 0 (to rounding) for split_lognormal."""
        errs = [abs(self.ppf(q, basis=self.basis) / d - 1.0)
                for q, d in ((0.1, self.d10), (0.5, self.d50), (0.9, self.d90))]
        return max(errs)

    # -- model -----------------------------------------------------------------------------
    @cached_property
    def _model(self):
        if self.method == "lognormal":
            med, sg = self.lognormal_fit
            return ("lognormal", math.log(med), math.log(sg))
        s1 = math.log(self.d50 / self.d10) / _Z90
        s2 = math.log(self.d90 / self.d50) / _Z90
        g_lo = None if self.lo is None else float(standard_normal_cdf(
            math.log(self.lo / self.d50) / s1))
        g_hi = None if self.hi is None else float(standard_normal_cdf(
            math.log(self.hi / self.d50) / s2))
        return ("split", s1, s2, g_lo, g_hi)

    def support(self):
        """(lo or 0, hi or inf) [m]."""
        return (0.0 if self.lo is None else self.lo, math.inf if self.hi is None else self.hi)

    def _extra_nodes(self):
        return np.array([self.d10, self.d50, self.d90])

    def _core_cdf(self, d):
        """Untruncated model CDF G(d)."""
        m = self._model
        with np.errstate(divide="ignore"):
            ld = np.log(np.maximum(np.asarray(d, float), 0.0))
        if m[0] == "lognormal":
            return np.asarray(standard_normal_cdf((ld - m[1]) / m[2]), float)
        l50 = math.log(self.d50)
        z = np.where(ld < l50, (ld - l50) / m[1], (ld - l50) / m[2])
        return np.asarray(standard_normal_cdf(z), float)

    def _core_ppf(self, q):
        m = self._model
        z = np.asarray(standard_normal_ppf(q), float)
        if m[0] == "lognormal":
            return np.exp(m[1] + m[2] * z)
        return self.d50 * np.exp(np.where(z < 0, z * m[1], z * m[2]))

    def _stated_cdf(self, d):
        da = np.asarray(d, float)
        G = self._core_cdf(da)
        if self._model[0] == "lognormal":
            return G
        _, _, _, g_lo, g_hi = self._model
        out = G.copy()
        if g_lo is not None:
            low = da <= self.d10
            out = np.where(low, 0.1 * np.clip((G - g_lo) / (0.1 - g_lo), 0.0, 1.0), out)
        if g_hi is not None:
            high = da >= self.d90
            out = np.where(high, 0.9 + 0.1 * np.clip((G - 0.9) / (g_hi - 0.9), 0.0, 1.0), out)
        return out

    def _stated_ppf(self, q):
        qa = np.asarray(q, float)
        if self._model[0] == "lognormal":
            return self._core_ppf(qa)
        _, _, _, g_lo, g_hi = self._model
        g = qa.copy()
        if g_lo is not None:
            g = np.where(qa < 0.1, g_lo + qa / 0.1 * (0.1 - g_lo), g)
        if g_hi is not None:
            g = np.where(qa > 0.9, 0.9 + (qa - 0.9) / 0.1 * (g_hi - 0.9), g)
        out = self._core_ppf(np.clip(g, 0.0, 1.0))
        # exact knots (the probit round trip is accurate to ~1e-15 anyway)
        out = np.where(qa == 0.1, self.d10, np.where(qa == 0.5, self.d50,
                                                     np.where(qa == 0.9, self.d90, out)))
        lo, hi = self.support()
        return np.clip(out, lo, hi)


# ----------------------------------------------------------------------------------------------
# Tabulated
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tabulated(ParticleSizeDistribution):
    """PSD from a measured table: ``diameters`` [m] (strictly increasing, > 0) and
    ``cumulative_fraction`` (dimensionless, non-decreasing, first 0 and last 1) on ``basis``
    (e.g. a sieve or laser-diffraction analysis by mass). The CDF is linear between table points
    (uniform density inside each class), so :meth:`ppf` is exact at the table points; the other
    basis is integrated exactly under the same assumption.
    """

    diameters: tuple
    cumulative_fraction: tuple
    _: KW_ONLY
    basis: str = "number"

    def __post_init__(self):
        o = "Tabulated"
        d = _numbers(o, "diameters", self.diameters, "m")
        c = _numbers(o, "cumulative_fraction", self.cumulative_fraction, "-")
        if d.size < 2:
            checks.fail(o, "diameters", tuple(d), "m", "needs at least 2 table points")
        if c.size != d.size:
            checks.fail(o, "cumulative_fraction", tuple(c), "-",
                        f"must have as many entries as diameters ({d.size})")
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            bad = d[~(np.isfinite(d) & (d > 0))][0]
            checks.fail(o, "diameters", float(bad), "m", "every diameter must be finite and > 0")
        if np.any(np.diff(d) <= 0):
            i = int(np.nonzero(np.diff(d) <= 0)[0][0])
            checks.fail(o, f"diameters[{i + 1}]", float(d[i + 1]), "m",
                        f"must be > diameters[{i}] = {float(d[i])!r} m (strictly increasing)")
        if not np.all(np.isfinite(c)):
            checks.fail(o, "cumulative_fraction", tuple(c), "-", "must be finite")
        if np.any(np.diff(c) < 0):
            i = int(np.nonzero(np.diff(c) < 0)[0][0])
            checks.fail(o, f"cumulative_fraction[{i + 1}]", float(c[i + 1]), "-",
                        f"must be >= cumulative_fraction[{i}] = {float(c[i])!r} (non-decreasing)")
        if abs(c[0]) > 1e-12:
            checks.fail(o, "cumulative_fraction[0]", float(c[0]), "-",
                        "must be 0 (prepend the smallest diameter with fraction 0)")
        if abs(c[-1] - 1.0) > 1e-9:
            checks.fail(o, "cumulative_fraction[-1]", float(c[-1]), "-",
                        "must be 1 (fractions, not percent)")
        c[0], c[-1] = 0.0, 1.0
        object.__setattr__(self, "diameters", tuple(float(v) for v in d))
        object.__setattr__(self, "cumulative_fraction", tuple(float(v) for v in c))
        checks.choice(o, "basis", self.basis, _BASES)

    @cached_property
    def _arrays(self):
        return np.asarray(self.diameters), np.asarray(self.cumulative_fraction)

    def support(self):
        """(first, last) table diameter [m]."""
        return (self.diameters[0], self.diameters[-1])

    def _nodes(self):
        return self._arrays[0]

    def _stated_cdf(self, d):
        x, c = self._arrays
        return np.interp(np.asarray(d, float), x, c, left=0.0, right=1.0)

    def _stated_ppf(self, q):
        x, c = self._arrays
        qa = np.asarray(q, float)
        i = np.clip(np.searchsorted(c, qa, side="left"), 1, len(c) - 1)  # c[i-1] < q <= c[i]
        c0, c1, x0, x1 = c[i - 1], c[i], x[i - 1], x[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(c1 > c0, (c1 - qa) / (c1 - c0), 0.0)
        out = x1 - np.clip(t, 0.0, 1.0) * (x1 - x0)  # exact x1 when q == c1
        return np.where(qa <= 0.0, x[0], out)


# ----------------------------------------------------------------------------------------------
# Discrete
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Discrete(_BothBases):
    """A powder of a few sizes: ``diameters`` [m] (distinct, > 0, any order) with ``fractions``
    (dimensionless, > 0, summing to 1) on ``basis``, which must be given: ``"mass"`` when the
    fractions are mass (= solid volume) fractions, as LIGGGHTS's ``particledistribution/discrete``
    takes them, or ``"number"`` for fractions of the particle count. The two are related by
    ``w_i = n_i d_i³ / Σ_j n_j d_j³``.

    The CDF is a step function (``cdf(d)`` is the fraction in the sizes ``≤ d``), :meth:`ppf`
    returns the smallest listed diameter whose cumulative fraction reaches ``q``, :meth:`sample`
    draws each size with its number fraction, and the moments are exact sums.
    :attr:`number_fractions` and :attr:`mass_fractions` give both sets (ordered by diameter).
    """

    diameters: tuple
    fractions: tuple
    _: KW_ONLY
    basis: str

    def __post_init__(self):
        o = "Discrete"
        checks.choice(o, "basis", self.basis, _BASES)
        d = _numbers(o, "diameters", self.diameters, "m")
        w = _numbers(o, "fractions", self.fractions, "-")
        if d.size < 1:
            checks.fail(o, "diameters", tuple(d), "m", "needs at least one diameter")
        if w.size != d.size:
            checks.fail(o, "fractions", tuple(w), "-", f"must have as many entries as diameters ({d.size})")
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            bad = d[~(np.isfinite(d) & (d > 0))][0]
            checks.fail(o, "diameters", float(bad), "m", "every diameter must be finite and > 0")
        if np.unique(d).size != d.size:
            dup = d[np.nonzero(np.diff(np.sort(d)) == 0)[0][0]]
            checks.fail(o, "diameters", float(dup), "m", "is listed twice (merge its fractions)")
        if not np.all(np.isfinite(w)) or np.any(w <= 0):
            bad = w[~(np.isfinite(w) & (w > 0))][0]
            checks.fail(o, "fractions", float(bad), "-", "every fraction must be finite and > 0 "
                        "(leave out a size with no powder)")
        if abs(w.sum() - 1.0) > 1e-6:
            hint = " (fractions, not percent: divide by 100)" if abs(w.sum() - 100.0) < 1e-4 else ""
            checks.fail(o, "fractions", tuple(float(v) for v in w), "-",
                        f"must sum to 1, they sum to {float(w.sum())!r}{hint}")
        order = np.argsort(d)
        d, w = d[order], w[order] / w.sum()
        object.__setattr__(self, "diameters", tuple(float(v) for v in d))
        object.__setattr__(self, "fractions", tuple(float(v) for v in w))

    @cached_property
    def _probs(self):
        d = np.asarray(self.diameters)
        w = np.asarray(self.fractions)
        if self.basis == "number":
            pn = w
            pm = w * d ** 3 / np.sum(w * d ** 3)
        else:
            pn = w / d ** 3 / np.sum(w / d ** 3)
            pm = w
        return d, {"number": pn, "mass": pm}, {"number": np.cumsum(pn), "mass": np.cumsum(pm)}

    @property
    def number_fractions(self) -> tuple:
        """Fraction of the particle count in each size (ordered by diameter, dimensionless)."""
        return tuple(float(v) for v in self._probs[1]["number"])

    @property
    def mass_fractions(self) -> tuple:
        """Fraction of the powder mass in each size (ordered by diameter, dimensionless)."""
        return tuple(float(v) for v in self._probs[1]["mass"])

    def support(self):
        """(smallest, largest) listed diameter [m]."""
        return (self.diameters[0], self.diameters[-1])

    def _cdf_b(self, d, basis):
        x, _, C = self._probs
        i = np.searchsorted(x, np.asarray(d, float), side="right")   # number of sizes <= d
        return np.clip(np.concatenate([[0.0], C[basis]])[i], 0.0, 1.0)

    def _ppf_b(self, q, basis):
        x, _, C = self._probs
        c = C[basis].copy()
        c[-1] = 1.0
        i = np.clip(np.searchsorted(c, np.asarray(q, float), side="left"), 0, len(x) - 1)
        return x[i]

    def _number_moment(self, k):
        x, P, _ = self._probs
        return float(np.sum(P["number"] * x ** float(k)))
