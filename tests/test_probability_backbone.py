"""The power-series model counted on the N' non-rattlers (``counting: backbone``),
against the paper's count on all N disks, and the backbone-size inputs of a
prediction.  Every tolerance is stated with its reason; the file runs in a few
seconds (fits of ~10 x 15 histograms take milliseconds).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pydantic import ValidationError

from framework.physics.histograms import (backbone_histograms, backbone_summary, counted_range, interpolate_in_log_mu,
                                  measured_backbone, outside_counting, rattler_fraction_backbone)
from framework.store import Experiment, FitRow, PackingRow, Store, WorkUnit, encode_array
from plugins.probability.power_series import PowerSeries

C_M = ("unity", "exponential")
MU = np.logspace(-4, 1, 11)


def backbone_model(c_m="exponential", delta=1.0, **kw):
    return PowerSeries({"c_m": c_m, "counting": "backbone", "delta": delta, **kw})


def draw_packings(model, mu_grid, n, per_mu, rattler_fraction, seed):
    """Per-packing (mu, N', m): N' ~ Binomial(N, 1 - r(mu)), m ~ P(m | mu, N')."""
    rng = np.random.default_rng(seed)
    mu_k, np_k, m_k = [], [], []
    for x, r in zip(mu_grid, rattler_fraction):
        sizes = np.maximum(rng.binomial(n, 1.0 - r, size=per_mu), 2)
        for s in np.unique(sizes):
            k = int(np.sum(sizes == s))
            p = model.probabilities([x], n, int(s))[0]
            m_k.append(rng.choice(p.size, size=k, p=p))
            np_k.append(np.full(k, s))
            mu_k.append(np.full(k, x))
    return np.concatenate(mu_k), np.concatenate(np_k), np.concatenate(m_k)


def rattler_fractions(mu_grid):
    """Rattler fractions like the measured cs_n30 ones: 4 % at small mu, 15 % at large mu."""
    return 0.04 + 0.11 / (1.0 + (0.1 / np.asarray(mu_grid)) ** 1.2)


# --------------------------------------------------------------------------
# counting
# --------------------------------------------------------------------------
def test_counted_range_matches_the_frictional_isostatic_count():
    # 2 N_c >= 3 N' - 1 (force and torque balance, periodic cell) gives
    # m_max = 2N' - 1 - ceil((3N' - 1)/2) = floor((N' - 1)/2) for both parities
    for s in range(2, 130):
        nc0, m_max = counted_range(s)
        assert nc0 == 2 * s - 1
        assert m_max == 2 * s - 1 - math.ceil((3 * s - 1) / 2)
    with pytest.raises(ValueError):
        counted_range(1)
    assert outside_counting([-1, 0, 14, 15, 14], [30, 30, 30, 30, 29]).tolist() == [True, False, False, True, False]


def test_counting_is_a_validated_parameter():
    with pytest.raises(ValidationError):
        PowerSeries({"counting": "rattlers"})
    assert backbone_model().counts_backbone and not PowerSeries().counts_backbone
    assert PowerSeries().counted_sizes(30, [28, 29]).tolist() == [30, 30]
    assert backbone_model().counted_sizes(30, [28, 29]).tolist() == [28, 29]


@pytest.mark.parametrize("c_m", C_M)
@pytest.mark.parametrize("n", [4, 12, 30, 64, 128])
def test_rows_sum_to_one_for_every_backbone_size(c_m, n):
    model = backbone_model(c_m, 0.7)
    mu = np.concatenate([[0.0], np.logspace(-8, 8, 17), [np.inf]])
    for s in range(2, n + 1):
        p = model.probabilities(mu, n, s)
        m_max = (s - 1) // 2
        assert p.shape == (mu.size, n // 2)
        # a row is normalised after dividing by its float sum: 1e-14 covers the final rounding
        np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-14)
        assert np.all(p[:, m_max + 1:] == 0.0)             # m above m_max(N') is impossible, exactly
        assert p[0, 0] == 1.0 and p[-1, m_max] == 1.0      # the mu = 0 and inf limits are exact
    # at N' = N the backbone counting is the paper's
    np.testing.assert_array_equal(model.probabilities(mu, n, n), PowerSeries({"c_m": c_m, "delta": 0.7})
                                  .probabilities(mu, n))


def direct_mean_z(mu, n, n_prime_pmf, c_m, delta, counting):
    """<z> with Python floats and integer binomials, term by term."""
    out = []
    for i, x in enumerate(mu):
        total = 0.0
        for s, w in enumerate(n_prime_pmf[i]):
            if w == 0.0:
                continue
            size = s if counting == "backbone" else n
            m_max = (size - 1) // 2
            weights = []
            for m in range(m_max + 1):
                c = 1.0 if c_m == "unity" else math.exp(-m * (m - (m_max + 1)) / (m_max + 1))
                weights.append(c * math.comb(2 * size - 1, m) * (x / delta) ** m)
            mean_m = sum(m * v for m, v in enumerate(weights)) / sum(weights)
            total += w * 2.0 * (2 * size - 1 - mean_m) / size
        out.append(total / sum(n_prime_pmf[i]))
    return np.array(out)


@pytest.mark.parametrize("c_m", C_M)
@pytest.mark.parametrize("n", [6, 30, 64, 128])
def test_mean_z_against_a_direct_float_computation(c_m, n):
    mu = np.array([1e-3, 0.03, 0.3, 3.0])
    summary = {"n": 30, "mu": MU.tolist(), "rattler_fraction": rattler_fractions(MU).tolist()}
    bb = rattler_fraction_backbone(summary, mu, n)
    for counting in ("all", "backbone"):
        model = PowerSeries({"c_m": c_m, "counting": counting, "delta": 0.9})
        got = model.mean_z(mu, n, bb if counting == "backbone" else None)
        pmf = bb.pmf if counting == "backbone" else np.eye(n + 1)[[n] * mu.size]
        # weights up to C(255, 63) (mu/delta)^63 ~ 1e126 are fine in float; the sums
        # of <= 129 x 64 positive terms lose a few ulps each: rtol 1e-11
        np.testing.assert_allclose(got, direct_mean_z(mu, n, pmf, c_m, 0.9, counting), rtol=1e-11)
    with pytest.raises(ValueError, match="does not enter"):
        PowerSeries().mean_z(mu, n, bb)
    with pytest.raises(ValueError, match="same N and mu"):
        backbone_model().mean_z(mu[:2], n, bb)


# --------------------------------------------------------------------------
# backbone-size inputs
# --------------------------------------------------------------------------
def test_backbone_inputs():
    mu = np.array([0.1, 0.1, 0.1, 1.0, 1.0])
    n_prime = np.array([28, 29, 30, 26, 27])
    s = backbone_summary(mu, n_prime, 30)
    assert s["mu"] == [0.1, 1.0] and s["packings"] == [3, 2]
    assert s["mean_n_prime"] == [29.0, 26.5] and s["rattler_fraction"] == pytest.approx([1 / 30, 3.5 / 30])
    meas = measured_backbone(mu, n_prime, 30)
    assert meas.pmf.shape == (2, 31) and meas.pmf[0, 28:31].tolist() == pytest.approx([1 / 3] * 3)
    assert meas.source["input"] == "measured"
    bb = rattler_fraction_backbone(s, [0.01, 0.1, np.sqrt(0.1), 1.0, 50.0], 64)
    np.testing.assert_allclose(bb.pmf.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    # the binomial mean N (1 - r), r interpolated linearly in log mu, held beyond the ends
    # (the cut of N' < 2, probability ~ 1e-100 here, changes nothing visible: 1e-12)
    r = np.array([1 / 30, 1 / 30, (1 / 30 + 3.5 / 30) / 2, 3.5 / 30, 3.5 / 30])
    np.testing.assert_allclose(bb.mean(), 64 * (1 - r), rtol=1e-12)
    assert bb.source == {"input": "rattler_fraction", "form": "binomial", "measured_at_n": 30, "ensemble": ""}
    assert interpolate_in_log_mu([1.0, 0.1], [2.0, 1.0], [0.0, np.inf])[[0, 1]].tolist() == [1.0, 2.0]


def test_histograms_per_mu_and_backbone():
    mu, n_prime, counts = backbone_histograms([0.1, 0.1, 0.1, 1.0], [29, 30, 29, 28], [1, 2, 0, 3], 30)
    assert mu.tolist() == [0.1, 0.1, 1.0] and n_prime.tolist() == [29, 30, 28]
    assert counts.shape == (3, 15) and counts[0, :2].tolist() == [1, 1] and counts[1, 2] == 1
    with pytest.raises(ValueError, match="2..N"):
        backbone_histograms([0.1], [31], [0], 30)


# --------------------------------------------------------------------------
# the fit
# --------------------------------------------------------------------------
@pytest.mark.parametrize("c_m,delta", [("exponential", 0.9), ("unity", 0.4)])
def test_backbone_data_are_recovered_by_the_backbone_fit_and_misfit_by_the_all_fit(c_m, delta):
    n = 30
    truth = backbone_model(c_m, delta)
    mu_k, np_k, m_k = draw_packings(truth, MU, n, 600, rattler_fractions(MU), seed=2024)
    mu_r, np_r, counts = backbone_histograms(mu_k, np_k, m_k, n)
    fit = backbone_model(c_m).fit(mu_r, counts, n, np_r)
    assert abs(math.log(fit.params["delta"] / delta)) < 3 * fit.info["log_delta_error"]
    # a correct model: chi2 consistent with its dof (p > 1e-3 fails by chance once in 1000 seeds)
    assert fit.info["chi2_p_value"] > 1e-3
    # per-mu deltas agree with the truth: |pull| < 4 at all 11 mu (chance failure ~ 1e-3)
    for d in fit.info["per_mu"]:
        if d["delta"] is not None:
            assert abs(math.log(d["delta"] / delta)) < 4 * d["delta_error"] / d["delta"]
    # counting on N cannot put the weight where the data stop (m <= (N' - 1)/2):
    # the N fit is rejected outright and its delta is far from the truth
    paper = PowerSeries({"c_m": c_m})
    inside = ~outside_counting(m_k, np.full(m_k.size, n))
    mu_p, np_p, counts_p = backbone_histograms(mu_k[inside], np_k[inside], m_k[inside], n)
    wrong = paper.fit(mu_p, counts_p, n, np_p)
    assert wrong.chi2 / wrong.dof > 10 * fit.chi2 / fit.dof
    assert wrong.info["chi2_p_value"] < 1e-10
    assert abs(math.log(wrong.params["delta"] / delta)) > 10 * wrong.info["log_delta_error"]


def test_the_all_counting_does_not_depend_on_how_rows_are_split_by_backbone_size():
    n = 30
    truth = PowerSeries({"c_m": "exponential", "delta": 0.5})
    mu_k, np_k, m_k = draw_packings(truth, MU, n, 300, rattler_fractions(MU), seed=7)
    mu_r, np_r, counts_r = backbone_histograms(mu_k, np_k, m_k, n)
    split = truth.fit(mu_r, counts_r, n, np_r)
    mu_u, _, counts = backbone_histograms(mu_k, None, m_k, n)
    merged = truth.fit(mu_u, counts, n)
    # the same likelihood summed in another order, the same chi2 cells: rtol 1e-12
    assert split.params["delta"] == pytest.approx(merged.params["delta"], rel=1e-12)
    assert split.chi2 == pytest.approx(merged.chi2, rel=1e-12) and split.dof == merged.dof
    assert split.log_likelihood == pytest.approx(merged.log_likelihood, rel=1e-12)


def test_fit_diagnostics_are_complete():
    n = 30
    truth = backbone_model("exponential", 0.9)
    mu_k, np_k, m_k = draw_packings(truth, MU, n, 200, rattler_fractions(MU), seed=3)
    mu_r, np_r, counts = backbone_histograms(mu_k, np_k, m_k, n)
    fit = backbone_model().fit(mu_r, counts, n, np_r)
    per_mu = fit.info["per_mu"]
    assert [d["mu"] for d in per_mu] == MU.tolist()
    # every packing is in exactly one mu's observed counts; expected counts sum to the same
    assert sum(d["packings"] for d in per_mu) == mu_k.size
    for d in per_mu:
        assert sum(d["observed"]) == d["packings"]
        assert sum(d["expected"]) == pytest.approx(d["packings"], rel=1e-12)
    # the chi2 is the sum of the per-mu contributions (same floats, other order: 1e-12)
    assert sum(d["chi2"] or 0.0 for d in per_mu) == pytest.approx(fit.chi2, rel=1e-12)
    with pytest.raises(ValueError, match="exceed the m_max"):
        backbone_model().fit([0.1], [[0, 0, 0, 1]], 30, [5])   # m = 3 > m_max(5) = 2


# --------------------------------------------------------------------------
# the experiment kinds
# --------------------------------------------------------------------------
def stored_ensemble(store, name, n, mu_k, np_k, m_k):
    blob = encode_array(np.zeros(1))
    with store.transaction() as s:
        e = Experiment(name=name, kind="jamming_ensemble", config={}, config_hash=name, code_version="test",
                       status="done")
        s.add(e)
        s.flush()
        u = WorkUnit(experiment_id=e.id, key="all", seed=0, status="done", seconds=0.0, host="test")
        s.add(u)
        s.flush()
        for mu, s_, m in zip(mu_k, np_k, m_k):
            nc = 2 * int(s_) - 1 - int(m)
            s.add(PackingRow(experiment_id=e.id, unit_id=u.id, trial=0, status="jammed", n=n, n_prime=int(s_),
                             mu=float(mu), phi=0.8, energy=1e-16, pressure=1e-8, n_contacts=nc,
                             saddle_order=int(m), z=2 * nc / int(s_), q2=0.0, positions=blob, diameters=blob,
                             box=blob, contacts=blob, spectrum=blob))


def test_fit_and_prediction_kinds_store_inputs_and_hyperstatic_counts(db_url, write_yaml, tmp_path):
    from framework.cli import main

    store = Store(db_url)
    truth = backbone_model("exponential", 0.9)
    mus = MU[::2]
    for n, seed in ((12, 1), (24, 2)):
        mu_k, np_k, m_k = draw_packings(truth, mus, n, 300, rattler_fractions(mus), seed=seed)
        m_k[:4] = -1                     # four hyperstatic packings at the smallest mu
        stored_ensemble(store, f"ens{n}", n, mu_k, np_k, m_k)
    path = write_yaml(f"""
        name: chain
        kind: pipeline
        stages:
          - name: fit_backbone
            kind: probability_fit
            ensemble: {{experiment: ens12, n: 12}}
            model: {{name: power_series, params: {{counting: backbone}}}}
            figures: [fig4a, fit_diagnostics, fit_rows]
            figure_dir: {tmp_path}/figs
          - name: fit_all
            kind: probability_fit
            ensemble: {{experiment: ens12, n: 12}}
            model: {{name: power_series, params: {{counting: all}}}}
          - name: predict
            kind: z_prediction
            fits: [fit_backbone, fit_all]
            ensembles: [{{experiment: ens24, n: 24}}]
            figures: [fig4b, fig4c, fit_diagnostics]
            figure_dir: {tmp_path}/figs
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 0
    with store.sessions() as s:
        rows = {r.model_params["counting"]: r for r in s.query(FitRow).all()}
    info = rows["backbone"].info
    assert info["outside_model"]["hyperstatic"] == 4 and info["outside_model"]["per_mu"][0]["hyperstatic"] == 4
    assert info["packings_used"] == 300 * mus.size - 4 - info["outside_model"]["above_m_max"]
    assert info["backbone"]["n"] == 12 and len(info["backbone"]["rattler_fraction"]) == mus.size
    summary = store.find_experiment("predict").summary
    # the backbone fit predicts with either input; the all fit needs none
    assert set(summary) >= {"fit_backbone/n=24/rattler_fraction", "fit_backbone/n=24/measured", "fit_all/n=24"}
    # the model that made the data predicts N = 24 within its statistics (300 per mu,
    # sigma(<z>) ~ 0.01): max |residual| < 0.05, and better than the N counting
    good = summary["fit_backbone/n=24/rattler_fraction"]
    assert good["max_abs_residual"] < 0.05
    assert good["mean_abs_residual"] < summary["fit_all/n=24"]["mean_abs_residual"]
    # the prediction carries the error propagated from delta's: positive, and a
    # combined error can only widen the 2-SE band
    pred = [o for o in store.observables(store.find_experiment("predict").id) if o.observable == "z_predicted"]
    assert all(o.error > 0 for o in pred if 0.0 < json.loads(o.parameters)["mu"] < 5)
    assert good["within_2se_combined"] >= good["within_2se"]
    for f in ("fit_backbone_fig4a", "fit_backbone_fit_diagnostics", "fit_backbone_fit_rows", "predict_fig4b",
              "predict_fig4c", "predict_fit_diagnostics"):
        assert (tmp_path / "figs" / f"{f}.png").stat().st_size > 1000


def test_outside_model_error_refuses_before_anything_is_written(db_url, write_yaml, capsys):
    from framework.cli import main

    store = Store(db_url)
    mu_k, np_k, m_k = draw_packings(backbone_model(), MU[::3], 12, 50, rattler_fractions(MU[::3]), seed=1)
    m_k[0] = -1                                  # one hyperstatic packing
    stored_ensemble(store, "ens", 12, mu_k, np_k, m_k)
    path = write_yaml("""
        name: strict
        kind: probability_fit
        ensemble: {experiment: ens, n: 12}
        model: {name: power_series, params: {counting: backbone}}
        outside_model: error
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 2
    assert "hyperstatic 1" in capsys.readouterr().err
    assert store.find_experiment("strict") is None
