"""Surface height maps, profile roughness and autocorrelation (taichidem.metrics.surface)."""

import numpy as np
import pytest

from taichidem.metrics import (
    autocorrelation,
    correlation_length,
    coverage,
    empty_patches,
    normalised_profile,
    roughness,
    surface_height_map,
    surface_profile,
)


def _sine(n_periods=8, per_period=64, amplitude=3e-5, wavelength=4e-4, mean=1e-4):
    dx = wavelength / per_period
    x = dx * np.arange(n_periods * per_period)
    return x, dx, mean + amplitude * np.sin(2 * np.pi * x / wavelength + 0.3)


def test_sine_roughness_is_analytic():
    # whole periods, uniform samples: the discrete means of sin^2 and sin^4 are exactly 1/2 and 3/8,
    # so Rq = A/sqrt2 and Rku = 1.5 hold to round-off; Rsk = 0 likewise. Ra = 2A/pi only in the
    # continuum: the 64-point midpoint-type sum is within 1e-3 relative of it.
    a = 3e-5
    x, dx, h = _sine(amplitude=a)
    rough = roughness(h)
    assert rough.rq == pytest.approx(a / np.sqrt(2), rel=1e-12)
    assert rough.rku == pytest.approx(1.5, rel=1e-12)
    assert rough.rsk == pytest.approx(0.0, abs=1e-12)
    assert rough.ra == pytest.approx(2 * a / np.pi, rel=1e-3)
    assert rough.mean == pytest.approx(1e-4, rel=1e-12)
    # the statistics are about the mean: shifting the surface changes nothing
    assert roughness(h + 1.0).rq == pytest.approx(rough.rq, rel=1e-9)


def test_sine_period_and_correlation_length_from_acf():
    wavelength = 4e-4
    x, dx, h = _sine(wavelength=wavelength)
    for periodic in (True, False):
        lags, acf = autocorrelation(h, dx=dx, periodic=periodic)
        assert acf[0] == pytest.approx(1.0, rel=1e-12)
        # the first maximum after the first minimum is one period (to one sample)
        first_min = np.argmax(acf < -0.99)
        peak = first_min + np.argmax(acf[first_min:])
        assert lags[peak] == pytest.approx(wavelength, abs=dx)
        # ACF of a sine is cos(2 pi x / lambda): exact for the circular estimator. The unbiased linear
        # one adds -1/2 <cos(2 theta i + phi)> over the n - k overlapping samples (theta = 2 pi dx /
        # lambda), (h = sqrt2 sin, so h h' = cos(k theta) - cos(2 theta i + phi)),
        # bounded by the Dirichlet sum: 1 / ((n - k) sin theta)
        n = h.size
        k = np.arange(lags.size)
        bound = 1e-12 if periodic else 1.0 / ((n - k) * np.sin(2 * np.pi * dx / wavelength)) + 1e-12
        assert np.all(np.abs(acf - np.cos(2 * np.pi * lags / wavelength)) <= bound)
        # 1/e crossing of cos at lambda acos(1/e) / (2 pi); linear interpolation between samples of
        # spacing lambda/64 errs by < dx^2 * max|cos''| / 8 / |slope| ~ 1e-3 lambda
        expected = wavelength * np.arccos(np.exp(-1)) / (2 * np.pi)
        assert correlation_length(lags, acf) == pytest.approx(expected, abs=0.003 * wavelength)


def test_gaussian_noise_kurtosis_and_skewness():
    # for n iid Gaussian samples the sample kurtosis has standard error sqrt(24/n) and the skewness
    # sqrt(6/n): with n = 40000 that is 0.0245 and 0.0122; 4 standard errors keep a false failure
    # below 1e-4 (seeded, so the run is deterministic anyway)
    n = 40000
    rng = np.random.default_rng(2024)
    h = 5e-5 + 1e-5 * rng.standard_normal(n)
    rough = roughness(h)
    assert rough.rku == pytest.approx(3.0, abs=4 * np.sqrt(24 / n))
    assert rough.rsk == pytest.approx(0.0, abs=4 * np.sqrt(6 / n))
    assert rough.rq == pytest.approx(1e-5, rel=4 / np.sqrt(2 * n))
    # white noise decorrelates within one sample
    lags, acf = autocorrelation(h, dx=1e-6, max_lag=50)
    assert np.max(np.abs(acf[1:])) < 5 / np.sqrt(n)
    assert correlation_length(lags, acf) < 1e-6


def test_normalised_profile():
    x, dx, h = _sine()
    hn = normalised_profile(h)
    assert hn.mean() == pytest.approx(0.0, abs=1e-12)
    assert hn.std() == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(ValueError, match="sigma_H"):
        normalised_profile(np.ones(10))


def test_height_map_of_one_sphere_is_the_cap():
    r = 20e-6
    c = np.array([[105e-6, 52e-6, 30e-6]])
    ex = np.arange(0, 211e-6, 10e-6)
    ey = np.arange(0, 101e-6, 10e-6)
    hm = surface_height_map(c, r, x_edges=ex, y_edges=ey, floor=0.0, method="max")
    # column holding the centre: the apex; other columns: cap at the nearest point of the column
    i, j = 10, 5
    assert hm[i, j] == pytest.approx(c[0, 2] + r, rel=1e-14)
    for (ii, jj) in ((12, 5), (10, 7), (12, 6), (8, 4)):
        dx = max(ex[ii] - c[0, 0], c[0, 0] - ex[ii + 1], 0.0)
        dy = max(ey[jj] - c[0, 1], c[0, 1] - ey[jj + 1], 0.0)
        assert hm[ii, jj] == pytest.approx(c[0, 2] + np.sqrt(r * r - dx * dx - dy * dy), rel=1e-14)
    assert hm[0, 0] == 0.0 and hm[-1, -1] == 0.0  # empty columns get the floor
    hc = surface_height_map(c, r, x_edges=ex, y_edges=ey, method="center")
    xc, yc = 0.5 * (ex[11] + ex[12]), 0.5 * (ey[5] + ey[6])
    assert hc[11, 5] == pytest.approx(c[0, 2] + np.sqrt(r * r - (xc - c[0, 0]) ** 2 - (yc - c[0, 1]) ** 2))
    assert np.all(hc <= hm + 1e-18)  # a point of the column is never above the column's maximum


def test_height_map_periodic_y_and_profile():
    r = 20e-6
    ly = 100e-6
    c = np.array([[50e-6, 95e-6, 0.0]])  # crosses y = ly
    ex = np.array([0, 100e-6])
    ey = np.linspace(0, ly, 11)
    wrapped = surface_height_map(c, r, x_edges=ex, y_edges=ey, periodic_y=ly, floor=-1.0)
    plain = surface_height_map(c, r, x_edges=ex, y_edges=ey, floor=-1.0)
    assert plain[0, 0] == -1.0 and wrapped[0, 0] == pytest.approx(np.sqrt(r * r - (5e-6) ** 2))
    prof = surface_profile(c, r, x_edges=ex, y_edges=ey, periodic_y=ly, floor=-1.0, reduce="max")
    assert prof[0] == pytest.approx(r)


def test_flat_monolayer_surface_and_coverage():
    # a square monolayer of touching spheres: every column (one per sphere, centred on it) has height
    # z + r exactly, so Rq = 0 and coverage is 1; removing spheres opens patches of known area
    r = 10e-6
    n = 12
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    p = np.column_stack([(g + 0.5) * 2 * r, np.full(len(g), r)])
    e = np.arange(n + 1) * 2 * r
    hm = surface_height_map(p, r, x_edges=e, y_edges=e, floor=0.0)
    np.testing.assert_allclose(hm, 2 * r, rtol=1e-14)
    assert roughness(hm).rq == pytest.approx(0.0, abs=1e-18)
    assert coverage(hm, threshold=r) == 1.0
    hm2 = hm.copy()
    hm2[2:4, 2:5] = 0.0       # a 2 x 3 hole
    hm2[8, 0] = 0.0           # a hole at y = 0 ...
    hm2[8, n - 1] = 0.0       # ... touching one at y = ly across the periodic boundary
    cell = (2 * r) ** 2
    assert coverage(hm2, threshold=r) == pytest.approx(1 - 8 / n ** 2)
    patches = empty_patches(hm2, threshold=r, x_edges=e, y_edges=e)
    assert patches.count == 3
    np.testing.assert_allclose(patches.areas, [6 * cell, cell, cell])
    assert patches.total_area == pytest.approx(8 * cell)
    periodic = empty_patches(hm2, threshold=r, x_edges=e, y_edges=e, periodic_y=True)
    np.testing.assert_allclose(periodic.areas, [6 * cell, 2 * cell])
    assert periodic.labels[8, 0] == periodic.labels[8, n - 1] != -1
    assert periodic.labels[0, 0] == -1


def test_surface_validation():
    with pytest.raises(ValueError, match="method"):
        surface_height_map(np.zeros((1, 3)), 1e-5, x_edges=[0, 1], y_edges=[0, 1], method="mean")
    with pytest.raises(ValueError, match="dx"):
        autocorrelation(np.arange(10.0), dx=0.0)
    with pytest.raises(ValueError, match="max_lag"):
        autocorrelation(np.arange(10.0), dx=1e-6, max_lag=10)
