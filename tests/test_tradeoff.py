"""The general ``tradeoff`` kind: settings of any experiment (a pipeline too)
run on the same seeds and are compared with the first one, observable by
observable and partner by partner."""
from __future__ import annotations

import json

import pytest

from framework.cli import main
from framework.config import ConfigError
from framework.experiments import load, run_experiment
from framework.store import BenchmarkRow, Store

PIPELINE = """\
name: tt
kind: tradeoff
base:
  name: chain
  kind: pipeline
  stages:
    - name: cs
      kind: jamming_ensemble
      seed: 4
      n: 8
      mu: [0.1, 1.0]
      trials: 12
      trials_per_unit: 6
      contact_law: cundall_strack
    - name: mm
      kind: stability
      packings: {experiment: cs, limit: 6}
      estimators: [lp]
share: false        # the identical setting must really run again (determinism)
settings:
  - label: reference
    set: [cs.minimizer.params.ftol=1.0e-7]
  - label: same as the reference
    set: [cs.minimizer.params.ftol=1.0e-7]
  - label: loose
    default: true
    set: [cs.minimizer.params.ftol=1.0e-3, "mm.estimators=[socp]"]
figures: [front]
"""


@pytest.fixture(scope="module")
def tradeoff(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tradeoff")
    path = folder / "tt.yaml"
    path.write_text(PIPELINE.replace("figures: [front]", f"figures: [front]\nfigure_dir: {folder}"))
    store = Store(f"sqlite:///{folder / 't.db'}")
    exp = run_experiment(load(path), store, progress=False)
    return store, exp, folder


def _rows(store, exp):
    with store.sessions() as s:
        return s.query(BenchmarkRow).filter(BenchmarkRow.experiment_id == exp.id).all()


def test_settings_run_as_renamed_experiments_that_refer_to_each_other(tradeoff):
    store, exp, _ = tradeoff
    names = {e.name for e in store.experiments()}
    assert {f"tt.s{k}.{st}" for k in range(3) for st in ("cs", "mm")} <= names
    # the stability stage of each setting reads the packings of the same setting
    for k in range(3):
        cfg = store.find_experiment(f"tt.s{k}.mm").config
        assert cfg["packings"]["experiment"] == f"tt.s{k}.cs"
    assert store.find_experiment("tt.s2.cs").config["minimizer"]["params"]["ftol"] == 1.0e-3
    assert [e["name"] for e in store.find_experiment("tt.s2.mm").config["estimators"]] == ["socp"]


def test_an_identical_setting_has_exactly_zero_error(tradeoff):
    """Same config, same seeds: the same packings bit for bit, so every bias is
    0 exactly, every partner is the same packing, mu_min agrees exactly."""
    store, exp, _ = tradeoff
    rows = [r for r in _rows(store, exp) if r.setting["k"] == 1]
    assert rows
    assert all(r.error == 0.0 for r in rows), [(r.subject, r.error) for r in rows if r.error]
    subjects = {r.subject for r in rows}
    assert {"cs.packings.phi_J", "cs.packings.same_packing", "cs.z_mean", "cs.P_m", "mm.mu_min.relative"} <= subjects
    pairs = {r.subject: r.info["pairs"] for r in rows if "pairs" in (r.info or {})}
    assert pairs["cs.packings.phi_J"] == 24 and pairs["mm.mu_min.relative"] == 12  # limit 6 per mu


def test_a_looser_setting_reports_bias_and_statistical_error_apart(tradeoff):
    store, exp, folder = tradeoff
    rows = {r.subject: r for r in _rows(store, exp) if r.setting["k"] == 2 and r.setting["parameters"] == {}}
    phi = rows["cs.packings.phi_J"].info
    assert phi["pairs"] > 0 and phi["mean_abs"] >= abs(phi["bias"]) and phi["stat_error"] >= 0
    # socp against lp on the same packings, made with another ftol: the relative error is small but known
    assert rows["mm.mu_min.relative"].info["pairs"] == 12
    summary = store.find_experiment("tt").summary
    assert [s["label"] for s in summary["settings"]] == ["reference", "same as the reference", "loose"]
    assert summary["settings"][2]["default"] is True
    assert all(st["seconds"] > 0 for s in summary["settings"] for st in s["stages"].values())
    assert (folder / "tt_front.png").stat().st_size > 10_000


def test_a_bad_setting_is_named_with_its_index(tmp_path, capsys):
    bad = PIPELINE.replace("cs.minimizer.params.ftol=1.0e-3", "cs.minimizer.params.ftol=-1")
    path = tmp_path / "bad.yaml"
    path.write_text(bad)
    with pytest.raises(ConfigError) as err:
        load(path)
    assert "settings.2" in str(err.value) and "ftol" in str(err.value)
    db = tmp_path / "never.db"
    assert main(["--db", f"sqlite:///{db}", "run", str(path)]) == 2
    assert "settings.2" in capsys.readouterr().err
    assert not db.exists()


def test_the_benchmarks_rows_are_queryable_as_json(tradeoff, capsys):
    store, exp, _ = tradeoff
    assert main(["--db", store.url, "query", "--sql", "SELECT subject, error FROM benchmarks "
                 "WHERE subject = 'cs.packings.same_m'", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 3


def test_stages_a_setting_leaves_alone_are_shared_with_the_reference():
    """A setting that changes only the stability stage reuses the reference's
    packings (one run of the jamming stage); one that changes the jamming stage
    reruns both, since the stability stage reads it."""
    import yaml

    from framework.kinds.tradeoff import TradeoffSetting, setting_stages

    base = yaml.safe_load(PIPELINE)["base"]
    settings = [TradeoffSetting(label="ref"), TradeoffSetting(label="mc", set=["mm.estimators=[monte_carlo]"]),
                TradeoffSetting(label="loose", set=["cs.minimizer.params.ftol=1e-3"])]
    names = [{orig: st["name"] for orig, st in setting_stages("tt", base, settings, k)} for k in range(3)]
    assert names[1] == {"cs": "tt.s0.cs", "mm": "tt.s1.mm"}
    assert names[2] == {"cs": "tt.s2.cs", "mm": "tt.s2.mm"}
    reads = dict(setting_stages("tt", base, settings, 1))["mm"]["packings"]["experiment"]
    assert reads == "tt.s0.cs"
    unshared = [st["name"] for _, st in setting_stages("tt", base, settings, 1, share=False)]
    assert unshared == ["tt.s1.cs", "tt.s1.mm"]
