"""Particle size distributions from measured data: three percentiles (:class:`FromPercentiles`), a
cumulative table (:class:`Tabulated`) or a list of sizes with fractions (:class:`Discrete`); diameters in
metres [m].
"""
from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass
from functools import cached_property

import numpy as np

from .. import checks
from .base import (ParticleSizeDistribution, _BASES, _BothBases, _Z90, _numbers, standard_normal_cdf,
                   standard_normal_ppf)


# ----------------------------------------------------------------------------------------------
# From d10 / d50 / d90
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FromPercentiles(ParticleSizeDistribution):
    """PSD through three stated percentiles ``d10 < d50 < d90`` [m] (the Al2O3 roller-spreading paper's 24/48/72 µm).

    ``method="split_lognormal"`` (default, the more faithful): a monotone piecewise
    interpolation of the CDF in probit–log space, z(d) = Φ⁻¹(F(d)) linear in ln d on each side of
    d50 (two log-normal halves, σ₁ = ln(d50/d10)/z90 below the median and σ₂ = ln(d90/d50)/z90
    above), so d10, d50 and d90 are reproduced exactly for any input; the tails continue the two
    halves. ``method="lognormal"``: a single log-normal fitted by least squares in log space
    (ln d_p = μ + σ z_p), which cannot pass through all three points unless they are
    log-symmetric; its residual is reported by :attr:`lognormal_fit_residual` — for the Al2O3 roller-spreading
    paper's 24/48/72 µm it misplaces d50 by ≈ 9 %, hence the default.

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
