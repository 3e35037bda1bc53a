"""Experiment kinds end to end: stability, probability_fit, z_prediction, pipeline."""
import json

import numpy as np

from framework.cli import main
from framework.experiments import load, run_experiment
from framework.store import (BenchmarkRow, Experiment, FitRow, MuMinRow, PackingRow, Store, WorkUnit,
                             encode_array)
from plugins.probability.power_series import PowerSeries

from conftest import SMALL


def synthetic_ensemble(store, name, n, mus, per_mu, model, seed):
    """A stored 'ensemble' whose saddle orders are drawn from ``model``:
    the probability kinds read only (mu, m, z, N') and the status."""
    rng = np.random.default_rng(seed)
    blob = encode_array(np.zeros(1))
    with store.transaction() as s:
        e = Experiment(name=name, kind="jamming_ensemble", config={"contact_law": {"name": "cundall_strack"}},
                       config_hash=name, code_version="test", status="done")
        s.add(e)
        s.flush()
        u = WorkUnit(experiment_id=e.id, key="all", seed=seed, status="done", seconds=0.0, host="test")
        s.add(u)
        s.flush()
        p = model.probabilities(np.array(mus), n)
        for mu, row in zip(mus, p):
            for m in rng.choice(len(row), size=per_mu, p=row):
                nc = 2 * n - 1 - int(m)
                s.add(PackingRow(experiment_id=e.id, unit_id=u.id, trial=0, status="jammed", n=n, n_prime=n,
                                 mu=float(mu), phi=0.8, energy=1e-16, pressure=1e-8, n_contacts=nc,
                                 saddle_order=int(m), z=2 * nc / n, q2=0.0, positions=blob, diameters=blob,
                                 box=blob, contacts=blob, spectrum=blob))
    return name


MUS = [1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0]


def test_fit_then_predict_z_at_another_n(db_url, write_yaml, tmp_path):
    store = Store(db_url)
    truth = PowerSeries({"c_m": "exponential", "delta": 0.02})
    synthetic_ensemble(store, "ens12", 12, MUS, 400, truth, 1)
    synthetic_ensemble(store, "ens24", 24, MUS, 400, truth, 2)
    path = write_yaml(f"""
        name: chain
        kind: pipeline
        stages:
          - name: fit12
            kind: probability_fit
            ensemble: {{experiment: ens12, n: 12}}
            model: {{name: power_series, params: {{c_m: exponential}}}}
            figures: [fig4a, fig4b]
            figure_dir: {tmp_path}/figs
          - name: fit12_unity
            kind: probability_fit
            ensemble: {{experiment: ens12, n: 12}}
            model: {{name: power_series, params: {{c_m: unity}}}}
          - name: predict
            kind: z_prediction
            fits: [fit12, fit12_unity]
            ensembles: [{{experiment: ens12, n: 12}}, {{experiment: ens24, n: 24}}]
            figures: [fig4b, fig4c]
            figure_dir: {tmp_path}/figs
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 0
    with store.sessions() as s:
        fit = s.query(FitRow).join(Experiment, Experiment.id == FitRow.experiment_id).filter(Experiment.name == "fit12").one()
    # the fit recovers the delta the counts were drawn with, within 3 sigma
    assert abs(fit.fitted["delta"] - 0.02) < 3 * fit.errors["delta"]
    summary = store.find_experiment("predict").summary
    # predicted <z> at N = 24 from the N = 12 fit: the same model made both, so the
    # residual is statistical: 400 packings per mu give sigma(<z>) ~ 0.02
    assert summary["fit12/n=24"]["max_abs_residual"] < 0.08
    # the wrong model (c_m = 1) predicts worse at the other N
    assert summary["fit12_unity/n=24"]["mean_abs_residual"] > summary["fit12/n=24"]["mean_abs_residual"]
    for f in ("fit12_fig4a", "fit12_fig4b", "predict_fig4b", "predict_fig4c"):
        assert (tmp_path / "figs" / f"{f}.png").stat().st_size > 1000


def test_pipeline_with_a_bad_stage_writes_nothing(db_url, write_yaml, capsys):
    path = write_yaml("""
        name: chain
        kind: pipeline
        stages:
          - {name: a, kind: jamming_ensemble, n: 6, trials: 2}
          - {name: b, kind: probability_fit, ensemble: {experiment: a, n: 6}, model: power_serie}
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "stages.1" in err and "power_serie" in err and "power_series" in err
    assert Store(db_url).experiments() == []


def test_stability_kind_on_frictionless_packings(db_url, write_yaml):
    store = Store(db_url)
    run_experiment(load(write_yaml(SMALL)), store, progress=False)
    cfg = load(write_yaml("""
        name: stab
        kind: stability
        packings: {experiment: small, limit: 8}
        estimators: [lp, {name: monte_carlo, params: {n_moves: 2000}}]
        packings_per_unit: 4
        """, "stab.yaml"))
    exp = run_experiment(cfg, store, progress=False)
    with store.sessions() as s:
        rows = s.query(MuMinRow).filter(MuMinRow.experiment_id == exp.id).all()
        bench = s.query(BenchmarkRow).filter(BenchmarkRow.experiment_id == exp.id).all()
    assert len(rows) == 16
    lp = {r.packing_id: r.value for r in rows if r.estimator == "lp"}
    mc = {r.packing_id: r.value for r in rows if r.estimator == "monte_carlo"}
    # frictionless m = 0 packings: their normal forces alone balance them
    assert max(lp.values()) < 1e-6
    assert all(mc[p] >= lp[p] - 1e-9 for p in lp)   # a certificate is never below the optimum
    assert {b.subject for b in bench} == {"mu_min/lp", "mu_min/monte_carlo"}
    assert [b.error for b in bench if b.subject == "mu_min/lp"] == [0.0]


def test_stability_refuses_a_missing_source(db_url, write_yaml, capsys):
    path = write_yaml("""
        name: stab
        kind: stability
        packings: {experiment: nowhere}
        estimators: [lp]
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 2
    assert "nowhere" in capsys.readouterr().err


def test_tradeoff_pairs_the_same_initial_states(db_url, write_yaml):
    store = Store(db_url)
    cfg = load(write_yaml("""
        name: to
        kind: tradeoff
        base: {name: b, kind: jamming_ensemble, seed: 5, n: 6, trials: 6, trials_per_unit: 3}
        settings:
          - {label: ref, set: [minimizer.params.ftol=1.0e-7]}
          - {label: same protocol, set: [minimizer.params.ftol=1.0e-6]}
          - {label: wide window, set: [enumerator.params.v_low=1.0e-8, enumerator.params.v_high=2.0e-8]}
        """))
    run_experiment(cfg, store, progress=False)
    with store.sessions() as s:
        rows = {(r.subject, r.setting["k"]): r.info for r in s.query(BenchmarkRow)
                if r.subject.startswith("b.packings.")}
    assert rows[("b.packings.phi_J", 0)]["mean_abs"] == 0.0 and rows[("b.packings.same_packing", 0)]["mean_abs"] == 0.0
    # a wide window stops ~sqrt(2e-8) ~ 1e-4 above onset: phi_J moves by more than
    # the default window's 1e-6 grouping tolerance, but not by a packing's spacing
    assert 1e-6 < rows[("b.packings.phi_J", 2)]["mean_abs"] < 0.05
    assert all(rows[("b.packings.phi_J", k)]["pairs"] == 6 for k in range(3))


def test_tradeoff_bad_setting_is_named(write_yaml, db_url, capsys):
    path = write_yaml("""
        name: to
        kind: tradeoff
        base: {name: b, kind: jamming_ensemble, n: 6, trials: 2}
        settings: [{label: a}, {label: b, set: [minimizer.params.ftol=2]}]
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "settings.1" in err and "ftol" in err


def test_pipeline_stage_from_another_file(db_url, write_yaml, capsys):
    write_yaml(SMALL, "ensemble.yaml")
    path = write_yaml("""
        name: chain
        kind: pipeline
        stages: [ensemble.yaml]
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 0
    assert Store(db_url).find_experiment("small").status == "done"
    bad = write_yaml("name: chain2\nkind: pipeline\nstages: [missing.yaml]\n", "bad.yaml")
    assert main(["--db", db_url, "run", str(bad), "--no-progress"]) == 2
    assert "missing.yaml" in capsys.readouterr().err


def test_pipeline_file_as_a_stage_includes_its_stages_in_order(db_url, write_yaml, tmp_path, capsys):
    (tmp_path / "sub").mkdir()
    write_yaml(SMALL, "sub/ensemble.yaml")
    write_yaml("name: inner\nkind: pipeline\nstages: [ensemble.yaml, {name: tail, kind: jamming_ensemble, "
               "seed: 4, n: 6, trials: 4}]\n", "sub/inner.yaml")
    path = write_yaml("""
        name: outer
        kind: pipeline
        stages:
          - {name: head, kind: jamming_ensemble, seed: 5, n: 6, trials: 4}
          - sub/inner.yaml
        """)
    cfg = load(path)
    assert [s["name"] for s in cfg.stages] == ["head", "small", "tail"]   # paths relative to each file
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 0
    store = Store(db_url)
    assert all(store.find_experiment(name).status == "done" for name in ("head", "small", "tail"))
    loop = write_yaml("name: loop\nkind: pipeline\nstages: [loop.yaml]\n", "loop.yaml")
    assert main(["--db", db_url, "run", str(loop), "--no-progress"]) == 2
    assert "includes itself" in capsys.readouterr().err


def test_frictional_ensemble_runs_from_yaml_and_stores_friction(db_url, write_yaml):
    store = Store(db_url)
    cfg = load(write_yaml("""
        name: cs
        kind: jamming_ensemble
        seed: 1
        n: 8
        mu: [0.01, .inf]
        trials: 4
        trials_per_unit: 2
        contact_law: {name: cundall_strack, params: {kt_ratio: 1.0}}
        """))
    assert "mu" not in cfg.contact_law.params   # the grid owns mu
    exp = run_experiment(cfg, store, progress=False)
    rows = store.packings(exp.id)
    assert sorted({r.mu for r in rows}) == [0.01, float("inf")]
    obs = {(o.observable, o.parameters): o.value for o in store.observables(exp.id)}
    assert obs[("sliding_fraction", json.dumps({"mu": float("inf"), "n": 8}))] == 0.0  # mu = inf never slides
    assert all(r.angles is not None and r.history is not None for r in rows)


def test_tradeoff_legend_names_only_the_differing_params():
    from framework.plotting import _short_labels
    settings = [{"estimator": "lp", "params": {"rtol": 1e-8}, "label": "lp:{...}"},
                {"estimator": "monte_carlo", "params": {"n_moves": 1000, "restarts": 4, "seed": 0}},
                {"estimator": "monte_carlo", "params": {"n_moves": 10000, "restarts": 4, "seed": 0}},
                {"label": "fire dt 0.1"}]
    assert _short_labels(settings) == ["lp", "monte_carlo n_moves=1000", "monte_carlo n_moves=10000",
                                       "fire dt 0.1"]


def test_ensemble_units_are_handed_out_largest_n_and_mu_first_without_changing_seeds(db_url, write_yaml):
    from framework.experiments import experiment_kinds

    cfg = load(write_yaml("""
        name: sched
        kind: jamming_ensemble
        seed: 7
        n: [6, 12]
        mu: [0.01, 1.0, 0.1]
        trials: 4
        trials_per_unit: 2
        contact_law: cundall_strack
        """))
    kind = experiment_kinds()["jamming_ensemble"]
    units = kind.units(cfg, Store(db_url))
    order = kind.schedule(cfg, units)
    assert sorted(u.key for u in order) == sorted(u.key for u in units)
    assert [(u.payload["n"], u.payload["mu"]) for u in order][::2] == [
        (12, 1.0), (12, 0.1), (12, 0.01), (6, 1.0), (6, 0.1), (6, 0.01)]
    seeds = {u.key: u.seed for u in units}
    assert all(seeds[u.key] == u.seed for u in order)     # a unit's seed follows its key, not its turn


def test_the_ensemble_counts_a_frictional_packing_with_the_frictional_rattler_threshold(db_url, write_yaml,
                                                                                          monkeypatch):
    # a packing with a disk of exactly two contacts (tests/test_packing.py), handed to the
    # kind as if the enumerator had made it: at mu > 0 that disk is part of the backbone
    from plugins.enumerators.jamming import Jamming
    from test_packing import _square_with_rattlers

    def generate(self, task):
        yield _square_with_rattlers().with_(mu=task.law.params.mu if task.law.params.mu else 0.0,
                                            energy=1.5e-16 * task.n, meta={"status": "jammed"})

    monkeypatch.setattr(Jamming, "generate", generate)
    cfg = load(write_yaml("""
        name: two_contacts
        kind: jamming_ensemble
        n: 6
        mu: [0.0, 0.5]
        trials: 1
        contact_law: cundall_strack
        store_contact_forces: false
        """))
    store = Store(db_url)
    exp = run_experiment(cfg, store, progress=False)
    rows = {r.mu: r for r in store.packings(exp.id)}
    assert (rows[0.5].n_prime, rows[0.5].n_contacts, rows[0.5].saddle_order) == (5, 8, 1)   # threshold 2
    assert (rows[0.0].n_prime, rows[0.0].n_contacts, rows[0.0].saddle_order) == (4, 6, 1)   # mu = 0: threshold 3
