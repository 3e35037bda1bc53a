"""Experiment kind ``crossover``: the crossover friction mu* of stored
jamming ensembles (:mod:`framework.physics.crossover` has the definition).

Reads one or more stored ``jamming_ensemble`` experiments (their jammed
packings: mu and z = 2 N_c / N' per packing) and, per (experiment, N),
stores the observables

* ``mu_star``: mu*, error = bootstrap standard deviation, count = packings;
* ``log10_mu_star``: log10 mu*, error = bootstrap standard deviation;
* ``z_low``, ``z_high``: the two limits (error = standard error of the
  mean at the smallest and the largest mu), count = packings there;
* ``bootstrap_undefined``: the replicates without a crossing (count =
  resamples).

with parameters ``{"experiment": name, "n": N}``.  One work unit per
(experiment, N); its bootstrap generator is seeded by the unit seed, which
derives from the master ``seed`` and the unit's position through numpy's
SeedSequence (stored with the unit), so the errors are reproducible.
Figure ``z_mu``: <z(mu)> of every ensemble with mu* and its error marked.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from framework.config import LIST_MAX, NAME_MAX, ConfigError, ExperimentConfig
from framework.experiments import ExperimentKind, Unit
from framework.kinds.probability import EnsembleRef, ensemble_samples
from framework.physics.crossover import mu_star
from framework.store import Observable, parameters_key


class CrossoverConfig(ExperimentConfig):
    kind: Literal["crossover"]
    ensembles: list[str] = Field(min_length=1, max_length=LIST_MAX, description="names of stored "
                                 "jamming_ensemble experiments; mu* is measured for each at each of its N")
    resamples: int = Field(1000, ge=10, le=100_000, description="bootstrap resamples per (experiment, N): the "
                           "error of an error from B resamples is ~1/sqrt(2B) of it (2% at 1000)")

    @field_validator("ensembles")
    @classmethod
    def _names(cls, names):
        for x in names:
            if not 1 <= len(x) <= NAME_MAX:
                raise ValueError(f"an ensemble name has 1 to {NAME_MAX} characters (got {x!r})")
        if len(set(names)) != len(names):
            raise ValueError(f"ensembles lists a name twice: {names}")
        return names


def _ensemble_sizes(store, name: str) -> list[int]:
    exp = store.find_experiment(name)
    if exp is None:
        raise ConfigError("<config>", [f"ensembles: experiment {name!r} is not in the database; run it first"])
    if exp.kind != "jamming_ensemble":
        raise ConfigError("<config>", [f"ensembles: experiment {name!r} is a {exp.kind}, not a jamming_ensemble"])
    n = exp.config["n"]
    return list(n) if isinstance(n, list) else [int(n)]


def curve(store, name: str, n: int):
    """(mu, z) of the jammed packings of one stored ensemble at N, mu finite."""
    mu, _, z, _ = ensemble_samples(store, EnsembleRef(experiment=name, n=n))
    keep = np.isfinite(mu)
    return mu[keep], z[keep]


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _params(text):
    import json

    return json.loads(text) if isinstance(text, str) else text


def _observables(store, experiment):
    from sqlalchemy import select

    with store.sessions() as s:
        return list(s.scalars(select(Observable).where(Observable.experiment_id == experiment.id)))


def z_mu_star(store, experiment, cfg, path):
    """<z(mu)> of every ensemble read (mean and standard error per mu, one
    series per (experiment, N)), the halfway value as a dotted line and mu*
    as a vertical line with its bootstrap error shaded."""
    from framework import plotting

    fig, ax = plotting.figure(6.0, 4.5)
    stars = {(_params(r.parameters)["experiment"], _params(r.parameters)["n"]): r
             for r in _observables(store, experiment) if r.observable == "mu_star"}
    k = 0
    for name in cfg.ensembles:
        for n in _ensemble_sizes(store, name):
            mu, z = curve(store, name, n)
            grid = np.unique(mu[mu > 0])
            zm = np.array([z[mu == m].mean() for m in grid])
            ze = np.array([z[mu == m].std(ddof=1) / math.sqrt(np.sum(mu == m)) if np.sum(mu == m) > 1 else 0.0
                           for m in grid])
            colour = f"C{k % 10}"
            r = stars.get((name, n))
            label = f"{name}, N = {n}"
            if r is not None and r.value is not None:
                label += f": mu* = {r.value:.3g} +- {r.error or float('nan'):.2g}"
                ax.axvline(r.value, color=colour, lw=1.0)
                if r.error:
                    ax.axvspan(max(r.value - r.error, grid[0] * 0.5), r.value + r.error, color=colour, alpha=0.12)
                lo, hi = z[mu == mu.min()].mean(), z[mu == mu.max()].mean()
                ax.axhline(0.5 * (lo + hi), color=colour, lw=0.8, ls=":")
            ax.errorbar(grid, zm, yerr=ze, fmt="osd^v<>"[k % 7] + "-", color=colour, mfc="none", ms=4, lw=0.8,
                        label=label)
            k += 1
    ax.set_xscale("log")
    ax.set_xlabel(r"friction coefficient $\mu$")
    ax.set_ylabel(r"$\langle z \rangle$ (non-rattlers)")
    ax.set_title(f"{experiment.name}: mu* where <z> is halfway between its limits (dotted)", fontsize=8)
    ax.legend(fontsize=6, loc="best")
    return plotting.save(fig, path)


class CrossoverKind(ExperimentKind):
    name = "crossover"
    Config = CrossoverConfig
    description = "mu*, where <z(mu)> is halfway between its limits, per stored ensemble and N (bootstrap error)"

    plots = {"z_mu": z_mu_star}

    def check(self, cfg, store):
        for name in cfg.ensembles:
            for n in _ensemble_sizes(store, name):
                mu, _ = curve(store, name, n)
                if np.unique(mu[mu > 0]).size < 2:
                    raise ConfigError("<config>", [f"ensembles: {name!r} at N = {n} has jammed packings at "
                                                   f"fewer than two positive mu ({np.unique(mu).tolist()})"])

    def units(self, cfg, store):
        out = []
        for k, name in enumerate(cfg.ensembles):
            for n in _ensemble_sizes(store, name):
                seed = int(np.random.SeedSequence([cfg.seed, k, n]).generate_state(1, np.uint64)[0] >> np.uint64(1))
                mu, z = curve(store, name, n)
                out.append(Unit(f"{name}/n={n}", seed, {"experiment": name, "n": n, "mu": mu, "z": z}))
        return out

    def execute(self, cfg, unit, registry):
        p = unit.payload
        return p["experiment"], p["n"], mu_star(p["mu"], p["z"], cfg.resamples, unit.seed), p["mu"], p["z"]

    def persist(self, session, experiment, unit_row, result):
        name, n, c, mu, z = result
        params = parameters_key(experiment=name, n=int(n))

        def add(observable, value, error, count):
            session.add(Observable(experiment_id=experiment.id, observable=observable, parameters=params,
                                   value=_finite(value), error=_finite(error), count=int(count)))

        add("mu_star", c.mu_star, c.error, c.packings)
        add("log10_mu_star", math.log10(c.mu_star) if c.mu_star > 0 else float("nan"), c.log10_error, c.packings)
        for label, at, value in (("z_low", c.mu_low, c.z_low), ("z_high", c.mu_high, c.z_high)):
            sel = z[mu == at]
            add(label, value, sel.std(ddof=1) / math.sqrt(sel.size) if sel.size > 1 else float("nan"), sel.size)
        add("bootstrap_undefined", c.undefined, 0.0, c.resamples)

    def finalize(self, store, experiment, cfg):
        table = []
        for r in _observables(store, experiment):
            if r.observable == "mu_star":
                key = _params(r.parameters)
                table.append({"experiment": key["experiment"], "n": key["n"], "mu_star": r.value,
                              "error": r.error, "packings": r.count})
        table.sort(key=lambda row: (cfg.ensembles.index(row["experiment"]), row["n"]))
        return {"mu_star": table}
