"""Experiment kinds ``probability_fit`` and ``z_prediction`` (paper Fig. 4).

``probability_fit`` fits one ProbabilityModel plugin to the saddle-order
histograms of one stored ensemble at one N (counts of packings of order m at
each mu, status ``jammed``), and stores the fit (``fits``) and its
parameters as observables.

``z_prediction`` takes stored fits, predicts <z(mu)> at other N with no new
parameter, and compares with the stored ensembles at those N. The measured
value compared is, by ``z_measure``:

* ``backbone`` (default): the mean of z = 2 N_c / N' over packings, rattlers
  removed: the paper's measured <z> (-> 4 at mu -> 0, -> 3 at large mu);
* ``from_m``: 2 (2N - 1 - <m>) / N, the model's formula applied to the
  measured <m>.  With rattlers (15 % of the disks at large mu) the measured
  m = 2N' - 1 - N_c saturates near N'/2 - 1 rather than N/2 - 1, so this
  comparison exposes what the model's use of N instead of N' misses.

Residuals (measured - predicted) are stored per (model, N, mu).
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select

from framework import plotting
from framework.config import ConfigError, ExperimentConfig, PluginRef
from framework.experiments import ExperimentKind, Unit
from framework.histograms import saddle_order_histograms
from framework.interfaces import FitResult
from framework.store import FitRow, Observable, PackingRow, parameters_key


class EnsembleRef(BaseModel):
    """A stored ensemble at one N."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    experiment: str = Field(min_length=1)
    n: int = Field(ge=4)
    mu_min: float = Field(0.0, ge=0, description="use only mu >= this")
    mu_max: float = Field(float("inf"), ge=0, description="use only mu <= this")


def ensemble_samples(store, ref: EnsembleRef):
    """(mu, m, z, n_prime) arrays of the jammed packings of an ensemble at N."""
    exp = store.find_experiment(ref.experiment)
    if exp is None:
        raise ConfigError("<config>", [f"experiment {ref.experiment!r} is not in the database; run it first"])
    with store.sessions() as s:
        rows = list(s.execute(
            select(PackingRow.mu, PackingRow.saddle_order, PackingRow.z, PackingRow.n_prime)
            .where(PackingRow.experiment_id == exp.id, PackingRow.n == ref.n, PackingRow.status == "jammed",
                   PackingRow.mu >= ref.mu_min, PackingRow.mu <= ref.mu_max)))
    if not rows:
        raise ConfigError("<config>", [f"experiment {ref.experiment!r} has no jammed packings at N = {ref.n} "
                                       f"with {ref.mu_min} <= mu <= {ref.mu_max}"])
    a = np.array(rows, dtype=float)
    return a[:, 0], a[:, 1].astype(int), a[:, 2], a[:, 3].astype(int)


def histograms(mu, m, n):
    """Sorted unique mu and counts[i, m] (m = 0..N/2 - 1)."""
    return saddle_order_histograms(mu, m, n)


class ProbabilityFitConfig(ExperimentConfig):
    plugin_fields = {"model": "probability"}
    kind: Literal["probability_fit"]
    ensemble: EnsembleRef
    model: PluginRef
    outside_model: Literal["drop", "error"] = Field(
        "drop", description="packings with m outside 0..N/2 - 1 (hyperstatic m < 0, or degenerate "
        "m > m_max in small cells): leave them out of the fit and count them, or refuse to fit")


class ProbabilityFit(ExperimentKind):
    name = "probability_fit"
    Config = ProbabilityFitConfig
    description = "fit a ProbabilityModel to the P_m(mu) histograms of a stored ensemble"

    def check(self, cfg, store):
        ensemble_samples(store, cfg.ensemble)

    def units(self, cfg, store):
        mu, m, _, _ = ensemble_samples(store, cfg.ensemble)
        return [Unit("fit", cfg.seed, {"mu": mu, "m": m})]

    def execute(self, cfg, unit, registry):
        mu, m, n = unit.payload["mu"], unit.payload["m"], cfg.ensemble.n
        inside = (m >= 0) & (m <= n // 2 - 1)
        if cfg.outside_model == "drop":
            mu, m = mu[inside], m[inside]
        mu_u, counts = histograms(mu, m, n)
        model = cfg.model.create("probability", registry)
        result = model.fit(mu_u, counts, n)
        dropped = {int(k): int(v) for k, v in zip(*np.unique(unit.payload["m"][~inside], return_counts=True))}
        return FitResult(result.params, result.errors, result.log_likelihood, result.chi2, result.dof,
                         dict(result.info, dropped_outside_model=dropped, packings_used=int(len(m))))

    def persist(self, session, experiment, unit_row, result: FitResult):
        session.add(FitRow(experiment_id=experiment.id, model=self_model(experiment), model_params=
                           experiment.config["model"]["params"], n=experiment.config["ensemble"]["n"],
                           fitted=result.params, errors=result.errors, log_likelihood=result.log_likelihood,
                           chi2=result.chi2, dof=result.dof, info=_jsonable(result.info)))
        params = parameters_key(n=experiment.config["ensemble"]["n"])
        for k, v in result.params.items():
            session.add(Observable(experiment_id=experiment.id, observable=f"fit/{k}", parameters=params,
                                   value=float(v), error=float(result.errors.get(k, 0.0)), count=1))
        session.add(Observable(experiment_id=experiment.id, observable="fit/chi2_per_dof", parameters=params,
                               value=result.chi2 / result.dof if result.dof else float("nan"), error=0.0,
                               count=result.dof))

    def finalize(self, store, experiment, cfg):
        fit = stored_fit(store, cfg.name)
        return {"fitted": fit.fitted, "errors": fit.errors, "log_likelihood": fit.log_likelihood,
                "chi2": fit.chi2, "dof": fit.dof,
                "packings_used": (fit.info or {}).get("packings_used"),
                "dropped_outside_model": (fit.info or {}).get("dropped_outside_model")}

    plots = {}


def self_model(experiment) -> str:
    return experiment.config["model"]["name"]


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def stored_fit(store, name: str) -> FitRow:
    exp = store.find_experiment(name)
    if exp is None or exp.kind != "probability_fit":
        raise ConfigError("<config>", [f"fits: no stored probability_fit experiment named {name!r}"])
    with store.sessions() as s:
        row = s.scalars(select(FitRow).where(FitRow.experiment_id == exp.id)).first()
    if row is None:
        raise ConfigError("<config>", [f"fits: experiment {name!r} has no fit stored (did it finish?)"])
    return row


def fitted_model(store, name: str, registry):
    """The model plugin of a stored fit, with its fitted parameters."""
    row = stored_fit(store, name)
    return registry.create("probability", row.model, {**row.model_params, **row.fitted}), row


class ZPredictionConfig(ExperimentConfig):
    kind: Literal["z_prediction"]
    fits: list[str] = Field(min_length=1, description="names of stored probability_fit experiments")
    ensembles: list[EnsembleRef] = Field(min_length=1, description="measured ensembles to compare with")
    z_measure: Literal["backbone", "from_m"] = "backbone"


class ZPrediction(ExperimentKind):
    name = "z_prediction"
    Config = ZPredictionConfig
    description = "predict <z(mu)> at other N from stored fits; residuals against stored ensembles"

    def check(self, cfg, store):
        for f in cfg.fits:
            stored_fit(store, f)
        for e in cfg.ensembles:
            ensemble_samples(store, e)

    def units(self, cfg, store):
        out = []
        for k, e in enumerate(cfg.ensembles):
            mu, m, z, n_prime = ensemble_samples(store, e)
            fits = {}
            for f in cfg.fits:
                row = stored_fit(store, f)
                fits[f] = {"model": row.model, "params": {**row.model_params, **row.fitted}}
            out.append(Unit(f"{e.experiment}/n={e.n}", cfg.seed + k,
                            {"n": e.n, "mu": mu, "m": m, "z": z, "fits": fits}))
        return out

    def execute(self, cfg, unit, registry):
        n = unit.payload["n"]
        mu, m, z = unit.payload["mu"], unit.payload["m"], unit.payload["z"]
        mus = np.unique(mu)
        rows = []
        for i, x in enumerate(mus):
            sel = mu == x
            if cfg.z_measure == "from_m":
                vals = 2.0 * ((2 * n - 1) - m[sel]) / n
            else:
                vals = z[sel]
            meas = float(vals.mean())
            err = float(vals.std(ddof=1) / np.sqrt(vals.size)) if vals.size > 1 else 0.0
            for name, spec in unit.payload["fits"].items():
                model = registry.create("probability", spec["model"], spec["params"])
                pred = float(model.mean_z(np.array([x]), n)[0])
                rows.append((name, n, float(x), meas, err, pred, int(vals.size)))
        return rows

    def persist(self, session, experiment, unit_row, result):
        for name, n, mu, meas, err, pred, count in result:
            p = parameters_key(fit=name, n=n, mu=mu)
            session.add(Observable(experiment_id=experiment.id, observable="z_measured", parameters=p,
                                   value=meas, error=err, count=count))
            session.add(Observable(experiment_id=experiment.id, observable="z_predicted", parameters=p,
                                   value=pred, error=0.0, count=count))
            session.add(Observable(experiment_id=experiment.id, observable="z_residual", parameters=p,
                                   value=meas - pred, error=err, count=count))

    def finalize(self, store, experiment, cfg):
        import json

        out = {}
        for o in store.observables(experiment.id):
            if o.observable != "z_residual":
                continue
            p = json.loads(o.parameters)
            out.setdefault(f"{p['fit']}/n={p['n']}", []).append(abs(o.value))
        return {k: {"mean_abs_residual": float(np.mean(v)), "max_abs_residual": float(np.max(v)),
                    "points": len(v)} for k, v in out.items()}

    plots = {}


ProbabilityFit.plots = {"fig4a": lambda store, exp, cfg, path: plotting.model_pm(store, exp, cfg, path),
                        "fig4b": lambda store, exp, cfg, path: plotting.measured_pm(store, [cfg.name], cfg.ensemble,
                                                                                    path)}
ZPrediction.plots = {"fig4b": lambda store, exp, cfg, path: plotting.measured_pm(
                         store, cfg.fits, _fit_ensemble(store, cfg.fits[0]), path),
                     "fig4c": lambda store, exp, cfg, path: plotting.z_of_mu(store, exp, cfg, path)}


def _fit_ensemble(store, fit_name: str) -> EnsembleRef:
    exp = store.find_experiment(fit_name)
    return EnsembleRef(**exp.config["ensemble"])
