"""Bad input: one clear message naming file, field and accepted values; exit 2; nothing written."""
import os
from pathlib import Path

import pytest
from sqlalchemy import create_engine, inspect, text

from framework.cli import main

GOOD = """
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 4
trials_per_unit: 2
"""


def no_rows(db_path):
    if not os.path.exists(db_path):
        return True
    eng = create_engine(f"sqlite:///{db_path}")
    if "experiments" not in inspect(eng).get_table_names():
        return True
    with eng.connect() as c:
        return c.execute(text("SELECT COUNT(*) FROM experiments")).scalar() == 0


CASES = [
    ("unknown key", GOOD + "trails: 5\n", ["trails", "unknown key", "trials"]),
    ("unknown plugin", GOOD + "minimizer: newton\n", ["minimizer", "newton", "fire"]),
    ("unknown plugin param", GOOD + "minimizer: {name: fire, params: {dt: 0.1}}\n", ["minimizer", "params.dt", "dt0"]),
    ("plugin param out of bounds", GOOD + "minimizer: {name: fire, params: {dt0: -1}}\n", ["params.dt0", "greater than 0"]),
    ("odd N", GOOD.replace("n: 6", "n: 7"), ["n", "even", "7"]),
    ("negative N", GOOD.replace("n: 6", "n: -6"), ["n", "even", "-6"]),
    ("value out of bounds", GOOD.replace("trials: 4", "trials: 0"), ["trials", "greater than or equal to 1"]),
    ("negative mu", GOOD + "mu: -0.1\n", ["mu", ">= 0"]),
    ("friction without a frictional law", GOOD + "mu: 0.1\n", ["mu", "frictionless", "no friction"]),
    ("unknown kind", GOOD.replace("jamming_ensemble", "jaming"), ["kind", "jaming", "jamming_ensemble"]),
    ("malformed YAML", GOOD + "enumerator: {name: jamming\n", ["malformed YAML", "line"]),
    ("unknown figure", GOOD + "figures: [nope]\n", ["figures", "nope", "q2_phi"]),
    ("missing field", GOOD.replace("trials: 4\n", ""), ["trials", "missing"]),
    ("mu in the law's params", GOOD + "contact_law: {name: cundall_strack, params: {mu: 0.1}}\n",
     ["contact_law.params.mu", "top-level `mu`"]),
    ("duplicate mu", GOOD + "mu: [0.1, 0.1]\ncontact_law: cundall_strack\n", ["mu", "twice"]),
    ("negative mu with friction", GOOD + "mu: -1\ncontact_law: cundall_strack\n", ["mu", ">= 0"]),
    ("k_t <= 0", GOOD + "mu: 0.1\ncontact_law: {name: cundall_strack, params: {kt_ratio: 0}}\n",
     ["kt_ratio", "greater than 0"]),
]


@pytest.mark.parametrize("label, text_, expected", CASES, ids=[c[0] for c in CASES])
def test_bad_config_exits_2_with_clear_message(label, text_, expected, write_yaml, tmp_path, capsys):
    path = write_yaml(text_)
    db = tmp_path / "bad.db"
    code = main(["--db", f"sqlite:///{db}", "run", str(path), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert str(path) in err
    for word in expected:
        assert word in err, (word, err)
    assert err.count("\n") <= 4, err  # one message, not a traceback
    assert no_rows(db)


def test_unwritable_database_path(write_yaml, tmp_path, capsys):
    path = write_yaml(GOOD)
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    # /proc refuses new files even to root (tests may run as root, for whom
    # permission bits on an ordinary folder mean nothing)
    for url in (f"sqlite:///{tmp_path}/missing/dir/x.db", "notadialect://what", f"sqlite:///{a_file}/x.db",
                "sqlite:////proc/families.db"):
        code = main(["--db", url, "run", str(path), "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2, url
        assert "database" in err and url in err


def test_missing_file(tmp_path, capsys):
    code = main(["--db", f"sqlite:///{tmp_path}/x.db", "run", str(tmp_path / "nope.yaml")])
    assert code == 2
    assert "nope.yaml" in capsys.readouterr().err


def test_changed_config_under_same_name_is_refused(write_yaml, db_url, capsys):
    path = write_yaml(GOOD)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 0
    path.write_text(GOOD.replace("seed: 3", "seed: 4"))
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 2
    assert "--replace" in capsys.readouterr().err
    assert main(["--db", db_url, "run", str(path), "--no-progress", "--replace"]) == 0


def test_minimizer_that_cannot_serve_the_law_is_a_config_error():
    import types

    from framework.config import ConfigError, parse_config
    from framework.experiments import experiment_kinds
    from framework.plugins import Registry, hookimpl
    from plugins.minimizers.fire import Fire

    class TranslationsOnly(Fire):
        name = "translations_only"

        def supports(self, law):
            return not law.needs_rotation

    mod = types.ModuleType("tr_only")
    mod.families_plugins = hookimpl(lambda: [TranslationsOnly])
    reg = Registry(modules=[mod])
    data = {"name": "x", "kind": "jamming_ensemble", "n": 6, "trials": 1, "mu": [0.0, 0.1],
            "contact_law": "cundall_strack", "minimizer": "translations_only"}
    with pytest.raises(ConfigError) as exc:
        parse_config(data, "x.yaml", experiment_kinds(reg), reg)
    assert "cannot serve" in str(exc.value) and "mu = 0.1" in str(exc.value)
    # at mu = 0 alone the frictionless law serves the scene: accepted
    parse_config(dict(data, mu=[0.0]), "x.yaml", experiment_kinds(reg), reg)


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "experiments").glob("*.yaml")),
                         ids=lambda p: p.name)
def test_every_shipped_experiment_validates(path):
    # the YAML files in experiments/ are what users copy: each must load, with every
    # plugin and parameter valid (pipelines validate their stages too), without running
    from framework.experiments import load
    cfg = load(path)
    assert cfg.name
