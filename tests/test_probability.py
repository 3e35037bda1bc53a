"""Tests of the power-series ProbabilityModel and the histogram helper.

Every tolerance is stated with its reason.  The whole file runs in a few
seconds (the pull study is 30 fits of 12 x 15 histograms, ~ms each).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from conftest import run_doc_examples
from framework.plugins import Registry
from plugins.probability import power_series
from framework.physics.histograms import saddle_order_histograms
from plugins.probability.power_series import PowerSeries, log_coefficients, log_power_series

C_M = ("unity", "exponential")
MU_GRID = np.concatenate([[0.0], np.logspace(-12, 12, 97), [np.inf]])


def m_max_of(n):
    return n // 2 - 1


def draw_counts(model, mu, n, per_row, seed):
    """Multinomial histograms drawn from ``model`` (numpy default_rng, fixed seed)."""
    rng = np.random.default_rng(seed)
    p = model.probabilities(mu, n)
    return np.array([rng.multinomial(per_row, row / row.sum()) for row in p])


# --------------------------------------------------------------------------
# registration and parameters
# --------------------------------------------------------------------------
def test_registered_through_the_hook():
    reg = Registry(modules=[power_series], load_entry_points=False)
    assert reg.get("probability", "power_series") is PowerSeries
    model = reg.create("probability", "power_series", {"c_m": "unity", "delta": 0.5})
    assert model.describe() == {"name": "power_series",
                                "params": {"c_m": "unity", "counting": "all", "delta": 0.5,
                                           "fit_params": ["delta"]}}


@pytest.mark.parametrize("bad", [{"c_m": "gaussian"}, {"delta": 0.0}, {"delta": -1.0}, {"delta": math.inf},
                                 {"fit_params": ["epsilon"]}, {"fit_params": ["delta", "delta"]}, {"deltaa": 1.0}])
def test_bad_params_are_rejected(bad):
    with pytest.raises(ValidationError):
        PowerSeries(bad)


# --------------------------------------------------------------------------
# the model
# --------------------------------------------------------------------------
@pytest.mark.parametrize("c_m", C_M)
@pytest.mark.parametrize("n", [4, 6, 30, 128])
@pytest.mark.parametrize("delta", [0.01, 1.0, 100.0])
def test_rows_are_normalised_probabilities(c_m, n, delta):
    p = PowerSeries({"c_m": c_m, "delta": delta}).probabilities(MU_GRID, n)
    assert p.shape == (MU_GRID.size, m_max_of(n) + 1)
    assert np.isfinite(p).all() and (p >= 0).all() and (p <= 1).all()
    # rows are divided by their sum: only the final division's rounding is left
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-14)


@pytest.mark.parametrize("c_m", C_M)
@pytest.mark.parametrize("n", [4, 30, 2048])
def test_mu_zero_and_infinity_limits_are_exact(c_m, n):
    p = PowerSeries({"c_m": c_m, "delta": 0.3}).probabilities([0.0, np.inf], n)
    expect = np.zeros((2, m_max_of(n) + 1))
    expect[0, 0] = 1.0
    expect[1, -1] = 1.0
    assert np.array_equal(p, expect)  # exact, by construction of the limits


@pytest.mark.parametrize("c_m", C_M)
@pytest.mark.parametrize("n", [4, 30, 256])
def test_mean_m_strictly_increasing(c_m, n):
    # d<m>/dlog(mu) = Var(m) > 0; on this grid the smallest step of <m> is
    # ~1e-9 (at the ends), far above float rounding (~1e-15 * m_max).
    mu = np.logspace(-8, 8, 321)
    mean = PowerSeries({"c_m": c_m, "delta": 1.0}).mean_m(mu, n)
    assert np.all(np.diff(mean) > 0)
    assert 0 < mean[0] < mean[-1] < m_max_of(n)


@pytest.mark.parametrize("c_m", C_M)
def test_extremes_n2048(c_m):
    n, delta = 2048, 0.7
    nc0, m_max = 2 * n - 1, m_max_of(n)
    model = PowerSeries({"c_m": c_m, "delta": delta})
    p = model.probabilities([1e-12, 1e12], n)
    logp = model.log_probabilities([1e-12, 1e12], n)
    assert np.isfinite(p).all() and np.isfinite(logp[:, [0, 1, -2, -1]]).all()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    # unnormalised log-probabilities: log weights reach ~3e4 here, so the
    # normalisation is good to ~|log w| * eps ~ 1e-11
    np.testing.assert_allclose(np.exp(logp).sum(axis=1), 1.0, rtol=0, atol=1e-10)
    c = np.exp(power_series.log_c_m(c_m, m_max))
    # first-order ratios are exact consequences of the model:
    # P_1/P_0 = a_1 mu with a_1 = c_1 N_c^0 / delta;
    # P_{M-1}/P_M = a_{M-1} / (a_M mu), a_{M-1}/a_M = (c_{M-1}/c_M) M/(N_c^0-M+1) delta.
    # rtol 1e-9: the differences of log weights of size ~3e4 carry ~1e-11 absolute error.
    np.testing.assert_allclose(p[0, 1] / p[0, 0], c[1] * nc0 / delta * 1e-12, rtol=1e-9)
    ratio = c[m_max - 1] / c[m_max] * m_max / (nc0 - m_max + 1) * delta / 1e12
    np.testing.assert_allclose(p[1, -2] / p[1, -1], ratio, rtol=1e-9)
    assert p[0, 0] > 1 - 1e-7 and p[1, -1] > 1 - 1e-9


def explicit_probabilities(mu, n, c_m, delta):
    """Direct float computation with integer binomials (small N only)."""
    nc0, m_max = 2 * n - 1, m_max_of(n)
    rows = []
    for x in mu:
        w = []
        for m in range(m_max + 1):
            c = 1.0 if c_m == "unity" else math.exp(-m * (m - (m_max + 1)) / (m_max + 1))
            w.append(c * math.comb(nc0, m) * delta ** (-m) * x ** m)
        s = sum(w)
        rows.append([v / s for v in w])
    return np.array(rows)


@pytest.mark.parametrize("c_m", C_M)
@pytest.mark.parametrize("n", [4, 6, 10, 30])
def test_against_explicit_binomials(c_m, n):
    mu = [1e-3, 0.05, 1.0, 20.0]
    got = PowerSeries({"c_m": c_m, "delta": 0.7}).probabilities(mu, n)
    # binomials up to C(59, 14) ~ 6e12 and powers are exact-ish in float; the
    # log-space route costs a few ulps times |log w| <= ~60: rtol 1e-12
    np.testing.assert_allclose(got, explicit_probabilities(mu, n, c_m, 0.7), rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("n", [4, 30, 512])
def test_exponential_is_unity_times_c_m(n):
    """The two variants must coincide once c_m is divided out analytically."""
    m_max = m_max_of(n)
    m = np.arange(m_max + 1)
    mu = np.logspace(-6, 6, 25)
    lp_exp = PowerSeries({"c_m": "exponential", "delta": 0.2}).log_probabilities(mu, n)
    lp_uni = PowerSeries({"c_m": "unity", "delta": 0.2}).log_probabilities(mu, n)
    log_c = -m * (m - (m_max + 1)) / (m_max + 1)
    diff = lp_exp - lp_uni - log_c  # must be the same for every m in a row
    # |log P| reaches ~1e4 for n = 512 at the grid ends: atol 1e-9 absolute
    np.testing.assert_allclose(diff - diff[:, :1], 0.0, atol=1e-9)
    # with c_m = 1 (all log c_m zero) the generic power series is the unity plugin
    generic = log_power_series(mu, log_coefficients(n, "unity", math.log(0.2)))
    assert np.array_equal(generic, lp_uni)
    # Eq. 3 = (delta -> delta/e) x exp(-m^2/(m_max+1)): a Gaussian suppression of large m
    shifted = log_power_series(mu, log_coefficients(n, "unity", math.log(0.2) - 1.0) - m**2 / (m_max + 1))
    np.testing.assert_allclose(shifted, lp_exp, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("c_m", C_M)
@pytest.mark.parametrize("n", [4, 30, 2048])
def test_mean_z_between_its_limits(c_m, n):
    nc0, m_max = 2 * n - 1, m_max_of(n)
    z = PowerSeries({"c_m": c_m, "delta": 1.0}).mean_z(MU_GRID, n)
    z0, zinf = 2 * nc0 / n, 2 * (nc0 - m_max) / n
    # exact limits at mu = 0 and inf (one-hot rows; the arithmetic is exact to an ulp)
    assert z[0] == pytest.approx(z0, rel=1e-15) and z[-1] == pytest.approx(zinf, rel=1e-15)
    assert np.all(z[1:-1] < z0) and np.all(z[1:-1] > zinf - 1e-12)
    assert np.all(np.diff(z) <= 1e-13)  # non-increasing, up to float rounding at saturation


def test_dimensions_and_bad_inputs():
    model = PowerSeries()
    assert model.probabilities(0.1, 30).shape == (1, 15)
    assert model.probabilities([0.1, 1.0, 2.0], 30).shape == (3, 15)
    assert model.mean_m([0.1, 1.0], 8).shape == (2,)
    assert model.mean_z(np.array([0.1, 1.0, 3.0]), 8).shape == (3,)
    assert model.probabilities(np.zeros(0), 30).shape == (0, 15)
    for bad_n in (2, 3, 31, 0, -4, 30.5, "30", True):
        with pytest.raises(ValueError, match="even integer"):
            model.probabilities([0.1], bad_n)
    assert model.probabilities([0.1], 30.0).shape == (1, 15)  # an integral float is an integer
    with pytest.raises(ValueError, match=">= 0"):
        model.probabilities([0.1, -1e-3], 30)
    with pytest.raises(ValueError, match="NaN"):
        model.probabilities([np.nan], 30)
    with pytest.raises(ValueError, match="1-D"):
        model.probabilities(np.ones((2, 2)), 30)


# --------------------------------------------------------------------------
# the fit
# --------------------------------------------------------------------------
FIT_MU = np.logspace(-4, 1, 12)
FIT_N = 30


@pytest.mark.parametrize("c_m,delta", [("unity", 1.0), ("exponential", 0.3), ("exponential", 5.0)])
def test_fit_recovers_delta_within_three_sigma(c_m, delta):
    truth = PowerSeries({"c_m": c_m, "delta": delta})
    counts = draw_counts(truth, FIT_MU, FIT_N, 200, seed=12345)
    res = PowerSeries({"c_m": c_m}).fit(FIT_MU, counts, FIT_N)
    assert set(res.params) == {"delta"} and set(res.errors) == {"delta"}
    assert abs(res.params["delta"] - delta) < 3 * res.errors["delta"]
    assert abs(math.log(res.params["delta"] / delta)) < 3 * res.info["log_delta_error"]
    t = res.info["log_delta"]
    fitter = PowerSeries({"c_m": c_m})

    def log_like(tt):
        lp = fitter.log_probabilities(FIT_MU, FIT_N, log_delta=tt)
        return float(np.sum(counts[counts > 0] * lp[counts > 0]))

    assert log_like(t) == pytest.approx(res.log_likelihood, rel=1e-13)
    h = 1e-3
    assert log_like(t) >= max(log_like(t - h), log_like(t + h))  # a maximum
    # the analytic Fisher information equals -d2 logL/dt2 (central difference,
    # truncation error ~h^2 * I'''' ~ 1e-6 relative)
    second = (log_like(t + h) - 2 * log_like(t) + log_like(t - h)) / h**2
    assert -second == pytest.approx(res.info["fisher_information_log_delta"], rel=1e-4)
    # a model-generated data set is fitted well: p-value not absurdly small
    assert res.dof > 0 and res.info["chi2_p_value"] > 1e-4


def test_fit_uncertainty_is_realistic_and_chi2_is_calibrated():
    """Pulls over 30 seeds: std in 0.6..1.5 and |mean| < 0.6 (~3 standard
    errors of a mean of 30 unit normals); mean X^2 / mean dof within 0.8..1.2
    (the sd of a mean of 30 chi2(~35) / 35 is ~0.04)."""
    truth = PowerSeries({"c_m": "exponential", "delta": 0.3})
    mu = np.concatenate([[0.0], FIT_MU, [np.inf]])  # the limit rows must not bias anything
    fitter = PowerSeries({"c_m": "exponential", "delta": 3.0})  # start far from the truth
    pulls, x2, dof = [], [], []
    for seed in range(30):
        res = fitter.fit(mu, draw_counts(truth, mu, FIT_N, 200, seed), FIT_N)
        pulls.append((res.info["log_delta"] - math.log(0.3)) / res.info["log_delta_error"])
        x2.append(res.chi2)
        dof.append(res.dof)
    pulls = np.array(pulls)
    assert 0.6 < pulls.std(ddof=1) < 1.5
    assert abs(pulls.mean()) < 0.6
    assert 0.8 < np.mean(x2) / np.mean(dof) < 1.2


def test_wrong_model_fits_badly():
    # exponential-c_m data fitted with c_m = 1: the chi-square must see it
    counts = draw_counts(PowerSeries({"c_m": "exponential", "delta": 0.3}), FIT_MU, FIT_N, 500, seed=7)
    good = PowerSeries({"c_m": "exponential"}).fit(FIT_MU, counts, FIT_N)
    bad = PowerSeries({"c_m": "unity"}).fit(FIT_MU, counts, FIT_N)
    assert bad.log_likelihood < good.log_likelihood - 100
    assert bad.chi2 / bad.dof > 3 > good.chi2 / good.dof


def test_fixed_delta_and_zero_rows():
    counts = draw_counts(PowerSeries({"c_m": "unity", "delta": 1.0}), FIT_MU, FIT_N, 100, seed=3)
    fixed = PowerSeries({"c_m": "unity", "delta": 1.0, "fit_params": []}).fit(FIT_MU, counts, FIT_N)
    assert fixed.params == {} and fixed.errors == {}
    assert fixed.info["log_delta"] == 0.0
    assert fixed.dof == fixed.info["chi2_cells"] - fixed.info["chi2_rows"]  # no free parameter
    free = PowerSeries({"c_m": "unity"}).fit(FIT_MU, counts, FIT_N)
    assert free.dof == fixed.dof - 1 and free.log_likelihood >= fixed.log_likelihood
    # rows without packings change nothing
    mu2 = np.concatenate([FIT_MU, [0.5, 1e-6]])
    counts2 = np.vstack([counts, np.zeros((2, 15), dtype=int)])
    again = PowerSeries({"c_m": "unity"}).fit(mu2, counts2, FIT_N)
    assert again.params == free.params and again.chi2 == free.chi2 and again.dof == free.dof
    # trailing empty columns beyond m_max are accepted and dropped
    wide = PowerSeries({"c_m": "unity"}).fit(FIT_MU, np.hstack([counts, np.zeros((12, 3), int)]), FIT_N)
    assert wide.params == free.params
    # the fitted model carries the fitted delta
    assert PowerSeries({"c_m": "unity"}).with_fit(free).params.delta == free.params["delta"]


def test_fit_rejects_bad_counts():
    model = PowerSeries()
    ok = np.zeros((2, 15))
    ok[:, :3] = 4
    mu = [0.01, 0.1]
    with pytest.raises(ValueError, match="exceed m_max"):
        model.fit(mu, np.hstack([ok, np.ones((2, 1))]), 30)
    with pytest.raises(ValueError, match="non-negative integers"):
        model.fit(mu, -ok, 30)
    with pytest.raises(ValueError, match="non-negative integers"):
        model.fit(mu, ok + 0.5, 30)
    with pytest.raises(ValueError, match="shape"):
        model.fit([0.01], ok, 30)
    with pytest.raises(ValueError, match="no packings"):
        model.fit(mu, 0 * ok, 30)
    only_zero = np.zeros((2, 15))
    only_zero[:, 0] = 10
    with pytest.raises(ValueError, match="delta -> inf"):
        model.fit(mu, only_zero, 30)
    only_top = np.zeros((2, 15))
    only_top[:, -1] = 10
    with pytest.raises(ValueError, match="delta -> 0"):
        model.fit(mu, only_top, 30)
    with pytest.raises(ValueError, match="mu = 0"):
        model.fit([0.0, 0.1], ok, 30)
    with pytest.raises(ValueError, match="mu = inf"):
        model.fit([np.inf, 0.1], ok, 30)
    with pytest.raises(ValueError, match="not determined"):
        model.fit([0.0], only_zero[:1], 30)


# --------------------------------------------------------------------------
# histograms
# --------------------------------------------------------------------------
def test_histograms():
    mu = np.array([0.1, 0.01, 0.1, np.inf, 0.01, 0.1])
    m = np.array([1, 0, 2, 3, 0, 1])
    values, counts = saddle_order_histograms(mu, m, 8)
    assert values.tolist() == [0.01, 0.1, np.inf]
    assert counts.dtype == np.int64
    assert counts.tolist() == [[2, 0, 0, 0], [0, 2, 1, 0], [0, 0, 0, 1]]
    values, counts = saddle_order_histograms([], [], 8)
    assert values.shape == (0,) and counts.shape == (0, 4)
    assert saddle_order_histograms([0.1], [2.0], 8)[1].tolist() == [[0, 0, 1, 0]]
    with pytest.raises(ValueError, match="outside 0..m_max = 3.*hyperstatic"):
        saddle_order_histograms([0.1, 0.1], [-1, 0], 8)
    with pytest.raises(ValueError, match=r"m = \[4\]"):
        saddle_order_histograms([0.1, 0.1], [4, 0], 8)
    with pytest.raises(ValueError, match="integers"):
        saddle_order_histograms([0.1], [1.5], 8)
    with pytest.raises(ValueError, match="one length"):
        saddle_order_histograms([0.1, 0.2], [1], 8)
    with pytest.raises(ValueError, match=">= 0"):
        saddle_order_histograms([-0.1], [1], 8)


def test_histograms_feed_the_fit():
    rng = np.random.default_rng(99)
    truth = PowerSeries({"c_m": "unity", "delta": 2.0})
    p = truth.probabilities(FIT_MU, FIT_N)
    mu_k = np.repeat(FIT_MU, 150)
    m_k = np.concatenate([rng.choice(15, size=150, p=row) for row in p])
    values, counts = saddle_order_histograms(mu_k, m_k, FIT_N)
    assert np.array_equal(values, FIT_MU) and counts.sum() == mu_k.size
    res = PowerSeries({"c_m": "unity"}).fit(values, counts, FIT_N)
    assert abs(res.params["delta"] - 2.0) < 3 * res.errors["delta"]


# --------------------------------------------------------------------------
# documentation
# --------------------------------------------------------------------------
def test_docs_example_runs():
    run_doc_examples("probability.md")
