"""Tests of taichidem.psd (pure numpy PSDs).

Statistical tolerances: every sample-based check uses n = 1e5 draws and a 5-standard-error band
(two-sided probability of a false failure ≈ 6e-7 per check for a normal estimator), with the
standard error computed from the sample itself (mean: s/√n; std: √((m4 - s⁴)/n)/(2s);
CDF value at a fixed point: √(q(1-q)/n), exact binomial). The Kolmogorov–Smirnov checks use
√n·D < 2.2 (false-failure probability 2·exp(-2·2.2²) ≈ 1.3e-4). All draws are seeded, so the
tests are deterministic; the bands say how far a *correct* implementation may stray.
"""
import math

import numpy as np
import pytest
from scipy import integrate, special, stats

from taichidem.psd import (Discrete, FromPercentiles, LogNormal, Monodisperse, Normal, Tabulated,
                           TruncatedNormal, standard_normal_cdf, standard_normal_ppf)

N = 100_000
UM = 1e-6


def _se_mean(x):
    return x.std(ddof=1) / math.sqrt(x.size)


def _se_std(x):
    c = x - x.mean()
    s2 = np.mean(c ** 2)
    m4 = np.mean(c ** 4)
    return math.sqrt(max(m4 - s2 ** 2, 0.0) / x.size) / (2.0 * math.sqrt(s2))


def _ks(x, cdf):
    x = np.sort(x)
    F = cdf(x)
    n = x.size
    d = max(np.max(np.arange(1, n + 1) / n - F), np.max(F - np.arange(n) / n))
    return math.sqrt(n) * d


PSDS = {
    "normal_003": Normal(30 * UM, 10 * UM),
    "capped_001": TruncatedNormal(90 * UM, 18 * UM, 60 * UM, 120 * UM),
    "trunc_003": TruncatedNormal(30 * UM, 10 * UM, 7 * UM, 70 * UM),
    "lognormal": LogNormal(40 * UM, 1.4),
    "lognormal_mass": LogNormal(40 * UM, 1.4, basis="mass"),
    "percentiles_002": FromPercentiles(24 * UM, 48 * UM, 72 * UM),
    "percentiles_002_bounded": FromPercentiles(24 * UM, 48 * UM, 72 * UM, lo=10 * UM,
                                               hi=100 * UM),
    "tabulated_mass": Tabulated([10 * UM, 20 * UM, 40 * UM, 80 * UM], [0, 0.2, 0.7, 1.0],
                                basis="mass"),
    "trunc_mass": TruncatedNormal(90 * UM, 18 * UM, 60 * UM, 120 * UM, basis="mass"),
}


# --------------------------------------------------------------------------------------------
# normal helpers
# --------------------------------------------------------------------------------------------
def test_standard_normal_ppf_matches_scipy_to_1e_12():
    q = np.concatenate([np.logspace(-300, -1, 3000), np.linspace(0.01, 0.99, 2001),
                        1.0 - np.logspace(-16, -1, 1000)])
    x = standard_normal_ppf(q)
    ref = special.ndtri(q)
    # 1e-12 relative (absolute near 0) is the accuracy the module promises
    assert np.max(np.abs(x - ref) / np.maximum(1.0, np.abs(ref))) < 1e-12
    assert standard_normal_ppf(0.5) == 0.0
    assert standard_normal_ppf(0.0) == -math.inf and standard_normal_ppf(1.0) == math.inf
    with pytest.raises(ValueError):
        standard_normal_ppf(1.5)


def test_standard_normal_cdf_matches_scipy_in_both_tails():
    x = np.linspace(-37, 8, 4001)
    # relative accuracy 1e-12 even deep in the lower tail: erfc has no cancellation there; the
    # only loss is rounding x/√2, amplified by the condition number x² ≈ 1400 at x = -37
    assert np.max(np.abs(standard_normal_cdf(x) / special.ndtr(x) - 1.0)) < 1e-12


# --------------------------------------------------------------------------------------------
# sample statistics
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(PSDS))
def test_sample_mean_std_match_distribution(name):
    psd = PSDS[name]
    x = psd.sample(N, rng=12345)
    assert x.shape == (N,) and np.all(x > 0)
    assert abs(x.mean() - psd.mean_diameter()) < 5 * _se_mean(x)
    assert abs(x.std() - psd.std_diameter()) < 5 * _se_std(x)


@pytest.mark.parametrize("name", sorted(PSDS))
def test_sample_percentiles_and_ks(name):
    psd = PSDS[name]
    x = psd.sample(N, rng=777)
    for q in (0.1, 0.5, 0.9):
        dq = psd.ppf(q)
        assert abs(np.mean(x <= dq) - q) < 5 * math.sqrt(q * (1 - q) / N)
        assert psd.cdf(dq) == pytest.approx(q, abs=1e-9)  # ppf is cdf's inverse
    assert _ks(x, psd.cdf) < 2.2


def test_truncated_normal_matches_scipy_truncnorm_and_bounds():
    psd = TruncatedNormal(90 * UM, 18 * UM, 60 * UM, 120 * UM)  # seed 001 capped PSD
    ref = stats.truncnorm((60 - 90) / 18, (120 - 90) / 18, loc=90 * UM, scale=18 * UM)
    # the moments come from an ~8000-node table: accurate to ~1e-7 relative
    assert psd.mean_diameter() == pytest.approx(ref.mean(), rel=1e-6)
    assert psd.std_diameter() == pytest.approx(ref.std(), rel=1e-5)
    d = np.linspace(55, 125, 141) * UM
    assert np.max(np.abs(psd.cdf(d) - ref.cdf(d))) < 1e-12
    x = psd.sample(N, rng=5)
    assert x.min() >= 60 * UM and x.max() <= 120 * UM
    # both caps are populated: about 4.5 % of draws lie within 5 µm of each bound
    assert np.mean(x < 65 * UM) > 0.02 and np.mean(x > 115 * UM) > 0.02


def test_normal_default_lower_bound_is_mean_over_ten():
    psd = Normal(30 * UM, 10 * UM)
    assert psd.lo == pytest.approx(3 * UM)
    ref = stats.truncnorm((3 - 30) / 10, np.inf, loc=30 * UM, scale=10 * UM)
    assert psd.mean_diameter() == pytest.approx(ref.mean(), rel=1e-6)
    x = psd.sample(N, rng=1)
    assert x.min() >= 3 * UM
    assert Normal(30 * UM, 10 * UM, lo=7 * UM).sample(N, rng=1).min() >= 7 * UM


# --------------------------------------------------------------------------------------------
# number vs mass basis
# --------------------------------------------------------------------------------------------
def test_hoshino_hatch_median_shift_for_mass_basis_lognormal():
    sg = 1.5
    s = math.log(sg)
    psd = LogNormal(48 * UM, sg, basis="mass")
    d50n = 48 * UM * math.exp(-3 * s * s)
    assert psd.percentile(50) == pytest.approx(d50n, rel=1e-12)
    assert psd.percentile(50, basis="mass") == pytest.approx(48 * UM, rel=1e-12)
    x = psd.sample(N, rng=3)
    # the sample's number median: fraction below the Hoshino-Hatch value is 1/2 ± binomial SE
    assert abs(np.mean(x <= d50n) - 0.5) < 5 * 0.5 / math.sqrt(N)
    # Hatch-Choate number mean exp(mu_N + s²/2)
    mean_n = d50n * math.exp(0.5 * s * s)
    assert abs(x.mean() - mean_n) < 5 * _se_mean(x)


def _weighted_cdf_check(psd, x, points):
    w = x ** 3
    W = w.sum()
    for d in points:
        ind = (x <= d).astype(float)
        F_hat = np.sum(w * ind) / W
        # delta-method SE of a ratio estimator: sqrt(E[w²(1{x≤d} - F)²]/n)/E[w]
        se = math.sqrt(np.mean(w ** 2 * (ind - F_hat) ** 2) / x.size) / np.mean(w)
        F = psd.cdf(d, basis="mass")
        assert abs(F_hat - F) < 5 * se + 1e-12, (d, F_hat, F, se)


@pytest.mark.parametrize("name", ["lognormal_mass", "tabulated_mass", "trunc_mass"])
def test_mass_weighted_cdf_of_samples_matches_stated_cdf(name):
    psd = PSDS[name]
    assert psd.basis == "mass"
    x = psd.sample(N, rng=99)
    pts = psd.ppf(np.array([0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95]), basis="mass")
    _weighted_cdf_check(psd, x, pts)


def test_number_basis_of_mass_normal_matches_quadrature():
    psd = TruncatedNormal(90 * UM, 18 * UM, 60 * UM, 120 * UM, basis="mass")
    f = stats.truncnorm((60 - 90) / 18, (120 - 90) / 18, loc=90, scale=18).pdf  # µm units
    Z = integrate.quad(lambda d: f(d) / d ** 3, 60, 120, epsabs=0, epsrel=1e-12)[0]
    for d in (65.0, 80.0, 90.0, 100.0, 115.0):
        Fn = integrate.quad(lambda t: f(t) / t ** 3, 60, d, epsabs=0, epsrel=1e-12)[0] / Z
        # node-table conversion: constant density over ~8000 intervals, error ~1e-8
        assert psd.cdf(d * UM) == pytest.approx(Fn, abs=1e-7)
    # number mean by quadrature
    m = integrate.quad(lambda t: f(t) / t ** 2, 60, 120, epsrel=1e-12)[0] / Z
    assert psd.mean_diameter() / UM == pytest.approx(m, rel=1e-7)


def test_tabulated_mass_lognormal_reproduces_hoshino_hatch():
    # a fine measured-style table of a mass-basis log-normal: the generic conversion must give
    # the analytic number median (table spacing Δln d = 0.0075: interpolation error < 1e-4)
    ln = LogNormal(48 * UM, 1.6, basis="mass")
    d = np.geomspace(ln.ppf(1e-7, basis="mass"), ln.ppf(1 - 1e-7, basis="mass"), 800)
    F = ln.cdf(d, basis="mass")
    F = (F - F[0]) / (F[-1] - F[0])
    tab = Tabulated(d, F, basis="mass")
    assert tab.percentile(50) == pytest.approx(ln.percentile(50), rel=1e-3)
    assert tab.mean_diameter() == pytest.approx(ln.mean_diameter(), rel=1e-3)
    # and the other way round: number-basis table -> mass basis
    ln2 = LogNormal(20 * UM, 1.6)
    d2 = np.geomspace(ln2.ppf(1e-7), ln2.ppf(1 - 1e-7), 800)
    F2 = ln2.cdf(d2)
    tab2 = Tabulated(d2, (F2 - F2[0]) / (F2[-1] - F2[0]))
    assert tab2.percentile(50, basis="mass") == pytest.approx(ln2.percentile(50, basis="mass"),
                                                              rel=1e-3)


def test_mass_moments_consistent_with_number_moments():
    psd = PSDS["capped_001"]
    x = psd.sample(N, rng=8)
    d43 = np.sum(x ** 4) / np.sum(x ** 3)
    # SE of a ratio estimator by the delta method
    a, b = x ** 4, x ** 3
    se = math.sqrt(np.var(a - d43 * b) / N) / np.mean(b)
    assert abs(d43 - psd.mean_diameter(basis="mass")) < 5 * se
    assert psd.sauter_mean_diameter() == pytest.approx(psd.moment(3) / psd.moment(2))
    assert psd.mean_volume() == pytest.approx(math.pi / 6 * psd.moment(3))


# --------------------------------------------------------------------------------------------
# FromPercentiles and Tabulated
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("basis", ["number", "mass"])
@pytest.mark.parametrize("bounds", [(None, None), (10 * UM, 100 * UM)])
def test_from_percentiles_reproduces_seed_002_within_2_percent(basis, bounds):
    psd = FromPercentiles(24 * UM, 48 * UM, 72 * UM, basis=basis, lo=bounds[0], hi=bounds[1])
    got = psd.percentiles(basis=basis)
    for g, want in zip(got, (24 * UM, 48 * UM, 72 * UM)):
        assert abs(g / want - 1) < 0.02
    assert psd.fit_residual < 1e-12
    # and the samples (weighted by d³ for the mass basis): quantile SE at n=1e5 is < 0.5 %
    x = np.sort(psd.sample(N, rng=21))
    w = np.ones_like(x) if basis == "number" else x ** 3
    c = np.cumsum(w) / w.sum()
    for q, want in ((0.1, 24 * UM), (0.5, 48 * UM), (0.9, 72 * UM)):
        assert abs(x[np.searchsorted(c, q)] / want - 1) < 0.02
    if bounds[0] is not None:
        assert x.min() >= bounds[0] and x.max() <= bounds[1]


def test_from_percentiles_lognormal_fit_reports_residual():
    sym = FromPercentiles(24 * UM, 48 * UM, 96 * UM, method="lognormal")  # log-symmetric
    assert sym.lognormal_fit_residual < 1e-12
    assert sym.percentiles() == pytest.approx((24 * UM, 48 * UM, 96 * UM), rel=1e-12)
    asym = FromPercentiles(24 * UM, 48 * UM, 72 * UM, method="lognormal")
    # seed 002's 24/48/72 µm are symmetric in d, not in ln d: the single log-normal misses
    assert asym.lognormal_fit_residual > 0.03
    assert asym.fit_residual > 0.05
    assert FromPercentiles(24 * UM, 48 * UM, 72 * UM).fit_residual < 1e-12


def test_tabulated_inverse_cdf_exact_at_table_points():
    d = [5 * UM, 12 * UM, 20 * UM, 31 * UM, 47 * UM, 80 * UM]
    c = [0.0, 0.07, 0.3, 0.3, 0.81, 1.0]  # includes an empty class (plateau)
    for basis in ("number", "mass"):
        tab = Tabulated(d, c, basis=basis)
        for di, ci in zip(d, c):
            assert tab.cdf(di, basis=basis) == ci
        # exact where the CDF is strictly increasing into the point (at the plateau the
        # generalised inverse returns the left end, 20 µm)
        for i in (0, 1, 2, 4, 5):
            assert tab.ppf(c[i], basis=basis) == d[i]
        assert tab.ppf(0.3, basis=basis) == 20 * UM
        x = tab.sample(20_000, rng=4)
        assert np.all((x >= 5 * UM) & (x <= 80 * UM))
        assert not np.any((x > 20 * UM) & (x < 31 * UM))  # the empty class stays empty


def test_monodisperse():
    psd = Monodisperse(50 * UM)
    assert np.all(psd.sample(10, rng=1) == 50 * UM)
    assert psd.percentiles(basis="mass") == (50 * UM, 50 * UM, 50 * UM)
    assert psd.mean_volume() == pytest.approx(math.pi / 6 * (50 * UM) ** 3)
    assert psd.cdf(49 * UM) == 0.0 and psd.cdf(50 * UM) == 1.0


# --------------------------------------------------------------------------------------------
# seeds
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["capped_001", "lognormal_mass", "percentiles_002"])
def test_seeds_reproducible_and_distinct(name):
    psd = PSDS[name]
    a = psd.sample(1000, rng=42)
    b = psd.sample(1000, rng=42)
    c = psd.sample(1000, rng=43)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    g1, g2 = np.random.default_rng(7), np.random.default_rng(7)
    assert np.array_equal(psd.sample(100, rng=g1), psd.sample(100, rng=g2))


# --------------------------------------------------------------------------------------------
# invalid input
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("make, words", [
    (lambda: Monodisperse(0.0), ["Monodisperse", "diameter", "0.0", "m"]),
    (lambda: Monodisperse(-5e-6), ["Monodisperse", "diameter", "-5e-06", "m"]),
    (lambda: Normal(30e-6, -1e-6), ["Normal", "std", "-1e-06", "m"]),
    (lambda: Normal(30e-6, 0.0), ["Normal", "std", "Monodisperse"]),
    (lambda: Normal(-30e-6, 1e-6), ["Normal", "mean", "-3e-05", "m"]),
    (lambda: Normal(30e-6, 1e-6, lo=0.0), ["Normal", "lo", "0.0", "m"]),
    (lambda: TruncatedNormal(90e-6, 18e-6, 120e-6, 60e-6), ["TruncatedNormal", "hi", "6e-05"]),
    (lambda: TruncatedNormal(90e-6, 18e-6, 60e-6, 60e-6), ["TruncatedNormal", "hi", "must be >"]),
    (lambda: TruncatedNormal(90e-6, 1e-6, 10e-6, 11e-6), ["TruncatedNormal", "no probability"]),
    (lambda: TruncatedNormal(90e-6, 18e-6, float("nan"), 1e-4), ["TruncatedNormal", "lo", "nan"]),
    (lambda: LogNormal(40e-6, 1.0), ["LogNormal", "sigma_g", "1.0"]),
    (lambda: LogNormal(40e-6, 0.5), ["LogNormal", "sigma_g", "0.5"]),
    (lambda: LogNormal(0.0, 1.5), ["LogNormal", "median", "0.0", "m"]),
    (lambda: LogNormal.from_log_params(-10.0, -0.2), ["LogNormal", "sigma", "-0.2"]),
    (lambda: FromPercentiles(48e-6, 24e-6, 72e-6), ["FromPercentiles", "d50", "2.4e-05", "m"]),
    (lambda: FromPercentiles(24e-6, 48e-6, 40e-6), ["FromPercentiles", "d90", "4e-05", "m"]),
    (lambda: FromPercentiles(24e-6, 48e-6, 72e-6, lo=30e-6), ["FromPercentiles", "lo", "3e-05"]),
    (lambda: FromPercentiles(24e-6, 48e-6, 72e-6, method="spline"), ["FromPercentiles", "method"]),
    (lambda: Tabulated([1e-5, 3e-5, 2e-5], [0, 0.5, 1]), ["Tabulated", "diameters[2]", "2e-05"]),
    (lambda: Tabulated([1e-5, 2e-5, 3e-5], [0, 0.6, 0.5]),
     ["Tabulated", "cumulative_fraction[2]", "0.5", "non-decreasing"]),
    (lambda: Tabulated([0.0, 2e-5], [0, 1]), ["Tabulated", "diameters", "0.0", "m"]),
    (lambda: Tabulated([1e-5, 2e-5], [0.1, 1]), ["Tabulated", "cumulative_fraction[0]"]),
    (lambda: Tabulated([1e-5, 2e-5], [0, 100]), ["Tabulated", "cumulative_fraction[-1]"]),
    (lambda: Normal(30e-6, 1e-6, basis="volume"), ["Normal", "basis", "volume"]),
])
def test_invalid_parameters_raise_with_clear_message(make, words):
    with pytest.raises(ValueError) as info:
        make()
    msg = str(info.value)
    for w in words:
        assert w in msg, (w, msg)


def test_invalid_call_arguments():
    psd = Normal(30e-6, 5e-6)
    # the messages of taichidem.checks: "<object>: <field>=<value> [<unit>] <what is allowed>"
    with pytest.raises(ValueError, match=r"^Normal\.ppf: q=1\.2 \[-\] must lie in \[0, 1\]$"):
        psd.ppf(1.2)
    with pytest.raises(ValueError, match=r"^Normal\.cdf: basis='volume' must be one of \['number', 'mass'\]$"):
        psd.cdf(1e-5, basis="volume")
    with pytest.raises(ValueError, match=r"^Normal\.sample: n=-1 \[count\] must be >= 0$"):
        psd.sample(-1)
    with pytest.raises(ValueError, match=r"^Normal\.percentile: p=150 \[%\] must lie in \[0, 100\]$"):
        psd.percentile(150)
    with pytest.raises(ValueError, match=r"^Normal: std=-1e-06 \[m\] must be > 0 \(use Monodisperse"):
        Normal(30e-6, -1e-6)
    with pytest.raises(ValueError, match=r"^Tabulated: diameters='ab' \[m\] must be a sequence of numbers$"):
        Tabulated("ab", [0, 1])
    with pytest.raises(TypeError):
        psd.sample(3, rng="seed")


# ----------------------------------------------------------------------------------------------
# Discrete (sizes with mass or number fractions, LIGGGHTS particledistribution/discrete style)
# ----------------------------------------------------------------------------------------------
def test_discrete_mass_fractions_convert_exactly_to_number_fractions():
    # mass fractions w_i -> number fractions n_i ∝ w_i / d_i³: 0.5/20³ : 0.5/40³ = 8 : 1
    p = Discrete([40 * UM, 20 * UM], [0.5, 0.5], basis="mass")
    assert p.diameters == (20 * UM, 40 * UM)                     # sorted by diameter
    assert p.number_fractions == pytest.approx((8 / 9, 1 / 9), rel=1e-15)
    assert p.mass_fractions == pytest.approx((0.5, 0.5), rel=1e-15)
    assert p.cdf(30 * UM) == pytest.approx(8 / 9, rel=1e-15)
    assert p.cdf(30 * UM, basis="mass") == pytest.approx(0.5, rel=1e-15)
    assert p.cdf(19 * UM) == 0.0 and p.cdf(40 * UM) == 1.0
    assert p.ppf(0.5) == 20 * UM and p.ppf(0.95) == 40 * UM and p.ppf(1.0) == 40 * UM
    assert p.ppf(0.5, basis="mass") == 20 * UM and p.ppf(0.51, basis="mass") == 40 * UM
    # exact moments: E_N[d³] = (8·20³ + 40³)/9 µm³, mean volume π/6 of that
    assert p.mean_volume() == pytest.approx(math.pi / 6 * (8 * 20 ** 3 + 40 ** 3) / 9 * UM ** 3, rel=1e-14)
    assert p.mean_diameter() == pytest.approx((8 * 20 + 40) / 9 * UM, rel=1e-14)
    # by mass the mean diameter is d43 = E_N[d⁴]/E_N[d³] = (0.5·20 + 0.5·40) µm
    assert p.mean_diameter(basis="mass") == pytest.approx(30 * UM, rel=1e-14)
    q = Discrete([20 * UM, 40 * UM], [8 / 9, 1 / 9], basis="number")
    assert q.mass_fractions == pytest.approx((0.5, 0.5), rel=1e-14)


def test_discrete_sample_reproduces_the_given_mass_fractions():
    sizes = np.array([15, 30, 45]) * UM
    w = np.array([0.2, 0.5, 0.3])                                 # by mass
    p = Discrete(sizes, w, basis="mass")
    d = p.sample(N, rng=11)
    assert set(np.unique(d)) <= set(sizes)                       # only the listed sizes
    counts = np.array([(d == s).sum() for s in sizes])
    # number fractions: each count is binomial(N, n_i); 5 standard errors √(n_i(1-n_i)/N)
    n = np.asarray(p.number_fractions)
    assert np.all(np.abs(counts / N - n) < 5 * np.sqrt(n * (1 - n) / N))
    # sampled mass fractions: ratio estimator Σ_k d_k³ 1[d_k = s_i] / Σ_k d_k³; its standard error by
    # the delta method is √(Var(Y_i - w_i X)/N) / E[X] with X = d³, Y_i = d³ 1[d = s_i]
    X = d ** 3
    for i, s in enumerate(sizes):
        Y = X * (d == s)
        est = Y.sum() / X.sum()
        se = np.std(Y - w[i] * X) / math.sqrt(N) / X.mean()
        assert abs(est - w[i]) < 5 * se


@pytest.mark.parametrize("kw, words", [
    (dict(diameters=[20e-6, 30e-6], fractions=[0.5, 0.5]), ["basis"]),
    (dict(diameters=[20e-6, 30e-6], fractions=[50, 50], basis="mass"), ["Discrete", "fractions", "sum to 1", "percent"]),
    (dict(diameters=[20e-6, 30e-6], fractions=[0.5, 0.4], basis="mass"), ["Discrete", "fractions", "0.9"]),
    (dict(diameters=[20e-6, 30e-6], fractions=[1.0], basis="mass"), ["Discrete", "fractions", "as many"]),
    (dict(diameters=[20e-6, -30e-6], fractions=[0.5, 0.5], basis="mass"), ["Discrete", "diameters", "-3e-05", "m"]),
    (dict(diameters=[20e-6, 20e-6], fractions=[0.5, 0.5], basis="mass"), ["Discrete", "diameters", "twice"]),
    (dict(diameters=[20e-6, 30e-6], fractions=[1.0, 0.0], basis="mass"), ["Discrete", "fractions", "0.0"]),
    (dict(diameters=[20e-6], fractions=[1.0], basis="volume"), ["Discrete", "basis", "volume"]),
])
def test_discrete_invalid_input(kw, words):
    with pytest.raises((ValueError, TypeError)) as info:
        Discrete(**kw)
    for w in words:
        assert w in str(info.value)
