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


# -- strict types, limits, non-finite numbers, -0.0, duplicate keys, --set ---------------
def _parse(data, registry=None):
    from framework.config import parse_config
    from framework.experiments import experiment_kinds

    return parse_config(data, "x.yaml", experiment_kinds(registry), registry)


SMALL_DATA = {"name": "small", "kind": "jamming_ensemble", "seed": 3, "n": 6, "trials": 4, "trials_per_unit": 2}


@pytest.mark.parametrize("value", [True, 4.0, "4", "1e3", 1e3])
def test_counts_take_integers_only(value):
    from framework.config import ConfigError

    with pytest.raises(ConfigError) as exc:
        _parse(dict(SMALL_DATA, trials=value))
    assert exc.value.problems == [f"trials: expected an integer (got {value!r})"]


def test_floats_take_integers_and_yaml_spellings_but_not_booleans():
    from framework.config import ConfigError

    cfg = _parse(dict(SMALL_DATA, diameter_ratio=2, grouping={"phi_tol": "1e-6"}))
    assert cfg.diameter_ratio == 2.0 and cfg.grouping.phi_tol == 1e-6
    with pytest.raises(ConfigError, match=r"diameter_ratio: expected a number, not a boolean \(got True\)"):
        _parse(dict(SMALL_DATA, diameter_ratio=True))


def test_limits_say_what_is_accepted_and_why():
    from framework.config import N_MAX, SEED_MAX, ConfigError

    assert N_MAX == 4096 and SEED_MAX == 2 ** 62 - 1
    _parse(dict(SMALL_DATA, n=N_MAX, trials=2))          # the limit itself is accepted
    with pytest.raises(ConfigError, match=r"4 to 4096.*56 N\^2 bytes.*got 4098"):
        _parse(dict(SMALL_DATA, n=N_MAX + 2))
    with pytest.raises(ConfigError, match="seed: Input should be less than or equal to 4611686018427387903"):
        _parse(dict(SMALL_DATA, seed=2 ** 64 - 1))
    with pytest.raises(ConfigError, match=r"trials: .* GiB of packings .* at most 4 GiB"):
        _parse(dict(SMALL_DATA, n=[30, 64], trials=1_000_000))


def test_unit_seeds_stay_in_signed_64_bits_at_the_largest_master_seed():
    from framework.config import SEED_MAX
    from framework.kinds.jamming_ensemble import JammingEnsemble

    units = JammingEnsemble().units(_parse(dict(SMALL_DATA, seed=SEED_MAX)), None)
    assert units and all(0 <= u.seed < 2 ** 63 for u in units)


def test_names_are_file_names_of_bounded_length():
    from framework.config import ConfigError

    _parse(dict(SMALL_DATA, name="a" * 200))
    for bad in ("a" * 201, "a/b", "-x", "", "a b", "..", "x\0y"):
        with pytest.raises(ConfigError) as exc:
            _parse(dict(SMALL_DATA, name=bad))
        assert exc.value.problems[0].startswith("name: must be 1 to 200 characters"), bad


def test_minus_zero_is_zero_for_unit_keys_and_hash():
    from framework.kinds.jamming_ensemble import JammingEnsemble

    a = _parse(dict(SMALL_DATA, mu=[-0.0]))
    b = _parse(dict(SMALL_DATA, mu=[0]))
    assert a.config_hash() == b.config_hash()
    assert [u.key for u in JammingEnsemble().units(a, None)] == [u.key for u in JammingEnsemble().units(b, None)]
    assert str(a.mu[0]) == "0.0"


def _registry_with_inf_param():
    """A contact law whose parameter `cap` takes inf (INF_OK) beside one that does not."""
    import types

    from pydantic import Field

    from framework.config import INF_OK
    from framework.plugins import Registry, hookimpl
    from plugins.contact_laws.frictionless import Frictionless, FrictionlessParams

    class CapParams(FrictionlessParams):
        cap: float = Field(1.0, gt=0, json_schema_extra=INF_OK)
        scale: float = Field(1.0, gt=0)

    class Capped(Frictionless):
        name = "capped"
        Params = CapParams

    mod = types.ModuleType("capped_law")
    mod.families_plugins = hookimpl(lambda: [Capped])
    return Registry(modules=[mod])


def test_non_finite_plugin_parameters_need_a_field_that_takes_inf():
    from framework.config import ConfigError

    reg = _registry_with_inf_param()
    law = lambda **p: dict(SMALL_DATA, contact_law={"name": "capped", "params": p})  # noqa: E731
    with pytest.raises(ConfigError) as exc:
        _parse(law(scale=float("inf")), reg)
    assert exc.value.problems == ["contact_law.params.scale: must be finite (got inf)"]
    with pytest.raises(ConfigError) as exc:
        _parse(law(cap=float("nan")), reg)
    assert exc.value.problems == ["contact_law.params.cap: Input should be greater than 0 (got nan)"]
    cfg = _parse(law(cap=float("inf")), reg)
    assert cfg.contact_law.params["cap"] == float("inf")


def _leaves(x, path=()):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(x, list):
        for k, v in enumerate(x):
            yield from _leaves(v, path + (k,))
    else:
        yield path, x


def _get(x, path):
    for k in path:
        x = x[k]
    return x


def test_the_json_form_is_strict_json_and_parses_back_to_the_same_config():
    """inf in a typed field, in a plugin parameter and inside a pipeline stage:
    the dump holds "Infinity" (never a bare token, never null) and parses back
    to the same config and hash."""
    import json

    from framework.config import canonical_json

    reg = _registry_with_inf_param()
    stage = dict(SMALL_DATA, name="s", mu=[0.0], contact_law={"name": "capped", "params": {"cap": float("inf")}})
    for data in (dict(SMALL_DATA, contact_law={"name": "capped", "params": {"cap": float("inf")}}),
                 {"name": "p", "kind": "pipeline", "stages": [stage]},
                 {"name": "f", "kind": "probability_fit", "ensemble": {"experiment": "e", "n": 12},
                  "model": "power_series"}):
        cfg = _parse(data, reg)
        dumped = cfg.model_dump(mode="json")
        text = json.dumps(dumped, allow_nan=False)           # strict JSON: PostgreSQL takes it
        assert "Infinity" in text
        # null only where a field's value is None (e.g. an unset optional knob), never for inf
        nulls = [k for k, v in _leaves(dumped) if v is None]
        assert all(_get(cfg.model_dump(), k) is None for k in nulls), nulls
        assert canonical_json(cfg) == json.dumps(dumped, sort_keys=True)
        again = _parse(json.loads(text), reg)
        assert again == cfg and again.config_hash() == cfg.config_hash()


def test_the_hash_of_a_config_with_inf_is_the_one_it_had_before_the_json_form():
    """Stored runs keep resuming: the hash is over the bare-token text, as before."""
    import hashlib
    import json

    cfg = _parse({"name": "f", "kind": "probability_fit", "ensemble": {"experiment": "e", "n": 12},
                  "model": "power_series"})
    old = json.dumps(cfg.model_dump(mode="python"), sort_keys=True)   # mu_max: Infinity, as canonical_json gave
    assert "Infinity" in old and cfg.config_hash() == hashlib.sha256(old.encode()).hexdigest()[:16]


def test_duplicate_keys_are_refused_with_their_lines(tmp_path):
    from framework.config import ConfigError, read_yaml

    path = tmp_path / "d.yaml"
    path.write_text("name: a\nkind: x\nblock:\n  k: 1\n  k: 2\n")
    with pytest.raises(ConfigError) as exc:
        read_yaml(path)
    assert exc.value.problems == ["duplicate key: line 5, column 3: key 'k' given twice (first at line 4); "
                                  "YAML would keep the last silently: give each key once"]
    # a merge key is not a duplicate: the mapping's own key overrides the merged one
    path.write_text("base: &b {k: 1, j: 2}\nother:\n  <<: *b\n  k: 3\n")
    assert read_yaml(path)["other"] == {"k": 3, "j": 2}


def test_messages_carry_no_top_level_prefix_nor_a_repeated_value():
    from framework.config import ConfigError

    for data in (dict(SMALL_DATA, minimizer={"name": "fire", "params": {"dt0": float("nan")}}),
                 dict(SMALL_DATA, mu=[float("nan")], contact_law="cundall_strack"),
                 dict(SMALL_DATA, minimizer="newton")):
        with pytest.raises(ConfigError) as exc:
            _parse(data)
        text = str(exc.value)
        assert "(top level)" not in text and text.count("nan") <= 1, text
        assert exc.value.problems[0].split(":")[0] in ("minimizer.params.dt0", "mu", "minimizer")


def test_set_overrides_land_in_the_config_and_its_hash(tmp_path):
    from framework.config import load_config
    from framework.experiments import experiment_kinds

    kinds = experiment_kinds()
    path = tmp_path / "e.yaml"
    path.write_text(GOOD)
    plain = load_config(path, kinds)
    cfg = load_config(path, kinds, overrides=["trials=40", "enumerator.params.dphi=2e-3", "mu=[0, 0.1]",
                                              "contact_law=cundall_strack"])
    assert (cfg.trials, cfg.enumerator.params["dphi"], cfg.mu) == (40, 2e-3, [0.0, 0.1])
    assert cfg.enumerator.name == "jamming"          # the block the file leaves out starts from its default
    path.write_text(GOOD.replace("trials: 4", "trials: 40") +
                    "mu: [0, 0.1]\ncontact_law: cundall_strack\nenumerator: {name: jamming, params: {dphi: 2.0e-3}}\n")
    assert cfg.config_hash() == load_config(path, kinds).config_hash() != plain.config_hash()


def test_set_reaches_pipeline_stages_given_inline_or_as_files(tmp_path):
    from framework.config import load_config
    from framework.experiments import experiment_kinds

    (tmp_path / "stage.yaml").write_text(GOOD.replace("name: small", "name: second"))
    path = tmp_path / "p.yaml"
    path.write_text("name: p\nkind: pipeline\nstages:\n  - {name: first, kind: jamming_ensemble, n: 6, trials: 2}\n"
                    "  - stage.yaml\n")
    cfg = load_config(path, experiment_kinds(), overrides=["stages.0.trials=3", "stages.1.trials=10",
                                                           "stages.1.minimizer.params.ftol=1e-6"])
    assert [s["trials"] for s in cfg.stages] == [3, 10]
    assert cfg.stages[1]["minimizer"] == {"name": "fire", "params": {"ftol": 1e-6}}


@pytest.mark.parametrize("item, message", [
    ("trials", "expected KEY=VALUE"),
    ("stages.0.trials=1", "stages is not a list in the file"),
    ("trials.x=1", "trials is 4, not a mapping"),
    ("n=[6", "the value is not YAML"),
    ("a..b=1", "empty part"),
])
def test_a_bad_set_names_the_option_and_the_key(item, message, tmp_path):
    from framework.config import ConfigError, load_config
    from framework.experiments import experiment_kinds

    path = tmp_path / "e.yaml"
    path.write_text(GOOD)
    with pytest.raises(ConfigError) as exc:
        load_config(path, experiment_kinds(), overrides=[item])
    assert exc.value.problems[0].startswith(f"--set {item}: ") and message in exc.value.problems[0]
    assert exc.value.source == str(path)
