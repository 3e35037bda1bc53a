"""The power-series model of P_m(mu) for spheres (d = 3, issue 16).

The counting is the periodic cell's (docs/dimension.md): on s spheres
N_c^0 = 3s - 2, the frictional count N_c^f = 2s, so m = 0..m_max = s - 2, and
the model's coefficients are a_m = c_m binom(3s - 2, m) delta^-m.  The checks:

* the vectorised m_max and the histogram widths agree with the scalar
  counting of framework.physics.packing for every s, in 2D and 3D;
* rows are normalised, the limits mu -> 0 (P_0 = 1) and mu -> inf
  (P_m_max = 1) are exact, and the ratios of successive P_m are the
  binomials' (exactly what Eq. 2 says, written without the model's code);
* the predicted <z> runs from the frictionless 2(3N - 2)/N to exactly
  d + 1 = 4 (2 N_c^f / s = 4 for every s in 3D);
* the fit recovers delta from histograms drawn from the 3D model within
  three of its standard errors, with a calibrated chi-square, and a 3D data
  set read with the 2D counting is refused (its m exceed N/2 - 1);
* d = 2, stated or left to its default, is the disks' model bit for bit.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import comb

from framework.physics.histograms import (backbone_histograms, counted_range, max_saddle_orders, outside_counting,
                                          saddle_order_histograms, saddle_range)
from framework.physics.packing import isostatic_contacts, max_saddle_order
from plugins.probability.power_series import PowerSeries

MU = np.concatenate([[0.0], np.logspace(-8, 8, 41), [np.inf]])


def draw(model, mu, n, per_row, seed, d=3, n_prime=None):
    rng = np.random.default_rng(seed)
    p = model.probabilities(mu, n, n_prime, d=d)
    return np.array([rng.multinomial(per_row, row / row.sum()) for row in p])


@pytest.mark.parametrize("d", [2, 3])
def test_vectorised_m_max_is_the_scalar_count(d):
    s = np.arange(2, 300)
    assert np.array_equal(max_saddle_orders(s, d), [max_saddle_order(int(k), d) for k in s])
    assert np.array_equal(max_saddle_orders(s, d), s - 2 if d == 3 else (s - 1) // 2)
    m = np.array([-1, 0, 3, 4, 6, 7])
    sizes = np.full(m.size, 8)                      # m_max(8) = 3 in 2D, 6 in 3D
    assert outside_counting(m, sizes, d).tolist() == ([True, False, False, True, True, True] if d == 2
                                                      else [True, False, False, False, False, True])


def test_the_range_of_a_sphere_system():
    assert saddle_range(32, 3) == (94, 30) == counted_range(32, 3)
    assert saddle_range(33, 3) == (97, 31)          # odd N is fine for spheres
    with pytest.raises(ValueError, match="even integer"):
        saddle_range(33)                          # not for disks: m_max = N/2 - 1
    with pytest.raises(ValueError, match=">= 3"):
        saddle_range(2, 3)
    mu_rows, counts = saddle_order_histograms([0.1, 0.1, 1.0], [0, 30, 12], 32, d=3)
    assert counts.shape == (2, 31) and counts.sum() == 3
    with pytest.raises(ValueError, match="outside 0..m_max = 15"):
        saddle_order_histograms([0.1], [30], 32)  # read with the disks' counting


@pytest.mark.parametrize("c_m", ["unity", "exponential"])
@pytest.mark.parametrize("n", [3, 16, 33, 128])
def test_rows_limits_and_the_binomial_ratios(c_m, n):
    delta = 0.7
    model = PowerSeries({"c_m": c_m, "delta": delta})
    p = model.probabilities(MU, n, d=3)
    nc0, m_max = 3 * n - 2, n - 2
    assert p.shape == (MU.size, m_max + 1)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-14)   # renormalised rows
    assert p[0].tolist() == [1.0] + [0.0] * m_max                         # mu = 0: exact
    assert p[-1].tolist() == [0.0] * m_max + [1.0]                        # mu = inf: exact
    # P_(m+1)/P_m = c_(m+1)/c_m * binom(N_c^0, m+1)/binom(N_c^0, m) * mu/delta, at mu = 1e-2
    # (every P_m there is > 1e-300, so the ratios are rounding-limited: rel 1e-9
    # allows ~1e4 ulps of the logsumexp of up to 127 terms)
    mu = 1e-2
    q = model.probabilities([mu], n, d=3)[0]
    m = np.arange(m_max)
    log_c = np.zeros(m_max + 1) if c_m == "unity" else \
        -np.arange(m_max + 1) * (np.arange(m_max + 1) - (m_max + 1)) / (m_max + 1)
    expect = np.exp(log_c[m + 1] - log_c[m]) * comb(nc0, m + 1) / comb(nc0, m) * mu / delta
    keep = q[:-1] > 1e-290
    np.testing.assert_allclose(q[1:][keep] / q[:-1][keep], expect[keep], rtol=1e-9)


@pytest.mark.parametrize("n", [8, 64])
def test_mean_z_runs_from_the_frictionless_count_to_exactly_four(n):
    model = PowerSeries({"c_m": "exponential", "delta": 1.0})
    z = model.mean_z(MU, n, d=3)
    assert z[0] == 2 * (3 * n - 2) / n                     # isostatic frictionless spheres
    assert z[-1] == pytest.approx(4.0, abs=1e-15)          # 2 N_c^f / N = 2 (2N) / N
    assert np.all(np.diff(z) <= 1e-12)                     # <m> grows with mu
    # counting on N': the mixture over a backbone distribution, by hand
    from framework.physics.histograms import BackboneSizes

    pmf = np.zeros((3, n + 1))
    pmf[:, n], pmf[:, n - 2] = 0.75, 0.25
    mu = np.array([1e-3, 0.1, 10.0])
    bb = BackboneSizes(mu, n, pmf)
    back = PowerSeries({"c_m": "unity", "counting": "backbone"})
    by_hand = sum(w * 2 * (isostatic_contacts(s, 3) - back.mean_m(mu, n, s, d=3)) / s
                  for s, w in ((n, 0.75), (n - 2, 0.25)))
    np.testing.assert_allclose(back.mean_z(mu, n, bb, d=3), by_hand, rtol=1e-14)
    mixed = back.mixed_probabilities(mu, n, bb, d=3)
    assert mixed.shape == (3, n - 1) and np.allclose(mixed.sum(axis=1), 1.0)
    # m = N - 3 and N - 2 lie beyond m_max(N - 2) = N - 4: only the N' = N term holds them
    np.testing.assert_allclose(mixed[:, n - 3:], 0.75 * back.probabilities(mu, n, n, d=3)[:, n - 3:], rtol=1e-14)


@pytest.mark.parametrize("c_m,counting", [("exponential", "all"), ("unity", "backbone")])
def test_the_fit_recovers_delta_in_3d(c_m, counting):
    n, delta = 32, 0.05
    mu = np.logspace(-4, 1, 10)
    truth = PowerSeries({"c_m": c_m, "delta": delta, "counting": counting})
    n_prime = np.full(mu.size, 30) if counting == "backbone" else None
    counts = draw(truth, mu, n, 300, seed=7, n_prime=n_prime)
    res = PowerSeries({"c_m": c_m, "counting": counting}).fit(mu, counts, n, n_prime, d=3)
    assert abs(math.log(res.params["delta"] / delta)) < 3 * res.info["log_delta_error"]
    assert res.info["d"] == 3 and res.info["n_c0"] == ("3N' - 2" if counting == "backbone" else 94)
    assert res.dof > 0 and res.info["chi2_p_value"] > 1e-4   # the model's own data fit it
    # the same histograms counted as disks are refused, not misread
    with pytest.raises(ValueError, match="exceed"):
        PowerSeries({"c_m": c_m, "counting": counting}).fit(mu, counts, n, n_prime)


def test_pulls_of_the_3d_fit_are_unit_normal():
    """30 seeds: pull std in 0.6..1.5, |mean| < 0.6 (~3 standard errors of a
    mean of 30 unit normals), mean X^2 / mean dof in 0.8..1.2."""
    n, mu = 32, np.logspace(-4, 1, 10)
    truth = PowerSeries({"c_m": "exponential", "delta": 0.05})
    pulls, x2, dof = [], [], []
    for seed in range(30):
        res = PowerSeries({"c_m": "exponential", "delta": 1.0}).fit(mu, draw(truth, mu, n, 200, seed), n, d=3)
        pulls.append((res.info["log_delta"] - math.log(0.05)) / res.info["log_delta_error"])
        x2.append(res.chi2)
        dof.append(res.dof)
    assert 0.6 < np.std(pulls, ddof=1) < 1.5 and abs(np.mean(pulls)) < 0.6
    assert 0.8 < np.mean(x2) / np.mean(dof) < 1.2


def test_d2_is_the_disks_model_bit_for_bit():
    model = PowerSeries({"c_m": "exponential", "delta": 0.3})
    mu = np.logspace(-4, 1, 12)
    assert np.array_equal(model.probabilities(MU, 30), model.probabilities(MU, 30, d=2))
    assert np.array_equal(model.mean_z(MU, 30), model.mean_z(MU, 30, d=2))
    counts = draw(model, mu, 30, 100, seed=1, d=2)
    a, b = model.fit(mu, counts, 30), model.fit(mu, counts, 30, d=2)
    assert a.params == b.params and a.chi2 == b.chi2 and a.log_likelihood == b.log_likelihood
    rows = backbone_histograms(mu, None, np.zeros(mu.size, dtype=int), 30)
    assert np.array_equal(rows[2], backbone_histograms(mu, None, np.zeros(mu.size, dtype=int), 30, d=2)[2])
