"""Shipped experiment files at reduced size, for tests that run them.

``reduced(path)`` loads a file of ``experiments/`` and returns its config
dict with every size cut (trials, packings, Monte Carlo moves, spring-network
steps and fans) but every name, kind, plugin, figure and cross-reference
kept, so the reduced file exercises the same code paths as the full one.
The same file always reduces to the same dict (and so to the same config
hash): a pipeline that names a stage already run at reduced size resumes it.
"""
from __future__ import annotations

import copy
import os
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"

TRIALS_SMALL_N = 50        # per (N, mu) of a jamming ensemble of N <= 6 (~0.1 s)
TRIALS = 4                 # per (N, mu) otherwise
TRIALS_LARGE_N = 2         # when some N >= 64
PACKINGS = 2               # per (n, mu) of a stability stage
MC_MOVES = 300             # Monte Carlo moves per restart


# what reduce_config cuts: a trade-off setting that overrides one of these is cut back
SIZE_KEYS = {"trials", "trials_per_unit", "limit", "packings_per_unit", "n_moves", "restarts", "ds", "dlambda",
             "event_refine", "fan_rays", "fan_rings", "max_points", "points"}


def _read(path: Path) -> dict:
    return yaml.safe_load(Path(path).read_text())


def _selected_mu(name: str) -> set[float]:
    """mu values at which a shipped file's stability stage selects packings of experiment ``name``."""
    out = set()
    for path in EXPERIMENTS.glob("*.yaml"):
        cfg = _read(path)
        stages = cfg.get("stages", []) if cfg.get("kind") == "pipeline" else [cfg]
        for st in stages:
            q = st.get("packings") if isinstance(st, dict) else None
            if isinstance(q, dict) and q.get("experiment") == name and q.get("mu") is not None:
                out |= set(q["mu"] if isinstance(q["mu"], list) else [q["mu"]])
    return out


def reduce_config(cfg: dict, base_dir: Path = EXPERIMENTS) -> dict:
    """A reduced copy of one experiment config (a dict as the YAML loads)."""
    cfg = copy.deepcopy(cfg)
    kind = cfg.get("kind")
    if kind == "pipeline":
        stages = []
        for s in cfg["stages"]:
            here = (base_dir / s).parent if isinstance(s, str) else base_dir
            sub = reduce_config(_read(base_dir / s) if isinstance(s, str) else s, here)
            # a pipeline file as a stage includes its stages (framework/kinds/pipeline.py)
            stages += sub["stages"] if sub.get("kind") == "pipeline" else [sub]
        cfg["stages"] = stages
    elif kind == "jamming_ensemble":
        ns = cfg["n"] if isinstance(cfg["n"], list) else [cfg["n"]]
        cap = TRIALS_SMALL_N if max(ns) <= 6 else TRIALS_LARGE_N if max(ns) >= 64 else TRIALS
        if max(ns) >= 128 and cfg.get("d", 2) != 3:
            # one trial per mu, and only the first mu and those another shipped file
            # selects packings at: N = 128 at large mu takes up to a minute a trial
            cap = 1
            mus = cfg["mu"] if isinstance(cfg["mu"], list) else [cfg["mu"]]
            wanted = _selected_mu(cfg["name"])
            cfg["mu"] = [m for k, m in enumerate(mus) if k == 0 or m in wanted]
        if cfg.get("d") == 3:
            # spheres: a packing costs up to ~15 s at N = 32 and large mu, ~90 s at N = 128
            # and mu = 10; one trial at the ends and the middle of the grid (a crossover
            # stage still finds both limits), at N >= 128 the first and the middle only
            # (two positive mu, what a crossover needs)
            cap = 1
            mus = cfg["mu"] if isinstance(cfg["mu"], list) else [cfg["mu"]]
            keep = {mus[0], mus[len(mus) // 2]} | ({mus[-1]} if max(ns) < 128 else set())
            cfg["mu"] = sorted(keep)
        trials = min(cfg["trials"], cap)
        cfg["trials"] = trials
        cfg["trials_per_unit"] = min(cfg.get("trials_per_unit", 50), trials, 25)
    elif kind == "tradeoff":
        # the base experiment reduced; the reference and the default setting, without
        # the overrides of the sizes reduced here (a finer reference would undo them)
        base = cfg["base"]
        cfg["base"] = reduce_config(_read(base_dir / base) if isinstance(base, str) else base, base_dir)
        keep = [dict(st, set=[x for x in st.get("set", []) if x.split("=")[0].split(".")[-1] not in SIZE_KEYS])
                for k, st in enumerate(cfg["settings"]) if k == 0 or st.get("default")]
        cfg["settings"] = keep if len(keep) >= 2 else [dict(st) for st in cfg["settings"][:2]]
    elif kind == "stability":
        q = cfg["packings"]
        q["limit"] = min(q.get("limit") or PACKINGS, PACKINGS)
        cfg["packings_per_unit"] = min(cfg.get("packings_per_unit", 20), PACKINGS)
        estimators = []
        for est in cfg["estimators"]:
            if isinstance(est, dict) and est.get("name") == "monte_carlo":
                params = dict(est.get("params") or {})
                params["n_moves"] = min(params.get("n_moves", MC_MOVES), MC_MOVES)
                params["restarts"] = 1
                est = dict(est, params=params)
            estimators.append(est)
        # two Monte Carlo budgets may now coincide; that is allowed (each is a row)
        cfg["estimators"] = estimators
    elif kind == "spring_network":
        # one parent family, coarse steps and small fans: every branch of it still
        # traced (m = 1 lines and m = 2 sheets), mu_min at every node, V_m(mu)
        cfg["parents"] = dict(cfg["parents"], families=[0])
        enum = cfg.setdefault("enumerator", {"name": "spring_network"})
        if isinstance(enum, str):
            enum = cfg["enumerator"] = {"name": enum}
        params = dict(enum.get("params") or {})
        params.update(ds=0.05, dlambda=0.1, event_refine=2, fan_rays=4, fan_rings=2, max_points=400)
        enum["params"] = params
        grid = dict(cfg.get("mu_grid") or {})
        grid["points"] = min(grid.get("points", 51), 11)
        cfg["mu_grid"] = grid
    return cfg


def reduced(path) -> dict:
    """The reduced config of a shipped file (a path, or a name in experiments/)."""
    path = Path(path)
    if not path.is_absolute() and not path.exists():
        path = EXPERIMENTS / path
    return reduce_config(_read(path), path.parent)


def write_reduced(path, folder: Path, figure_dir: Path | None = None) -> Path:
    """Write the reduced config of ``path`` into ``folder`` (same file name);
    figures go to ``figure_dir`` when given."""
    cfg = reduced(path)
    if figure_dir is not None:
        _set_figure_dir(cfg, str(figure_dir))
    out = Path(folder) / Path(path).name
    out.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return out


def _set_figure_dir(cfg: dict, folder: str) -> None:
    if cfg.get("kind") == "pipeline":
        for stage in cfg["stages"]:
            _set_figure_dir(stage, folder)
    elif cfg.get("figures"):
        cfg["figure_dir"] = folder


# -- the quick start's database, built once per test session -----------------
_DATABASES: dict[bool, str] = {}


def run_config(cfg: dict, url: str, figures: bool = False, name: str = "<reduced>") -> None:
    """Run a config dict (as YAML loads it) into ``url`` in this process."""
    from framework.config import parse_config
    from framework.experiments import experiment_kinds, run_experiment
    from framework.plugins import default_registry
    from framework.store import Store

    registry = default_registry()
    parsed = parse_config(cfg, name, experiment_kinds(registry), registry)
    run_experiment(parsed, Store(url), progress=False, figures=figures, registry=registry)


def quickstart_database(tmp_path_factory, full: bool = False) -> str:
    """URL of an SQLite file ``families.db`` holding ``experiments/quickstart.yaml``
    (reduced unless ``full``) and ``n6_frictionless`` (reduced; the README
    compares the two), built on the first call of the session and shared
    after it: tests read it and may only add to it."""
    if full not in _DATABASES:
        folder = tmp_path_factory.mktemp("quickstart_full" if full else "quickstart")
        url = f"sqlite:///{folder / 'families.db'}"
        here = os.getcwd()
        os.chdir(folder)              # figures (full run) land in folder/results
        try:
            if full:
                run_config(_read(EXPERIMENTS / "quickstart.yaml"), url, figures=True, name="quickstart.yaml")
            else:
                run_config(reduced("quickstart.yaml"), url, name="quickstart.yaml (reduced)")
                run_config(reduced("n6_frictionless.yaml"), url, name="n6_frictionless.yaml (reduced)")
        finally:
            os.chdir(here)
        _DATABASES[full] = url
    return _DATABASES[full]
