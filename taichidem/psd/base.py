"""The base class of the particle size distributions, :class:`ParticleSizeDistribution` (CDF, inverse,
moments and sampling in either basis from a subclass's stated CDF), the base of the distributions known
in closed form in both bases, and the numeric helpers they share: the standard normal CDF and its inverse
(no scipy) and :func:`as_generator`. Diameters in metres [m].
"""
from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from .. import checks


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
