"""Experiment kinds ``probability_fit`` and ``z_prediction`` (paper Fig. 4).

``probability_fit`` fits one ProbabilityModel plugin to the saddle-order
histograms of one stored ensemble at one N (counts of packings of order m at
each (mu, N'), status ``jammed``), and stores the fit (``fits``, with its
per-mu diagnostics in ``info["per_mu"]``), its parameters as observables,
the packings outside the model's range (hyperstatic m < 0, or m above the
m_max of the model's counting) per mu, and the ensemble's backbone sizes
per mu (``info["backbone"]``: the rattler fraction a prediction at another
N may use).

``z_prediction`` takes stored fits, predicts <z(mu)> at other N with no new
fitted parameter, and compares with the stored ensembles at those N.  A
model that counts m on the N' non-rattlers needs the distribution of N' at
the target N; ``backbone_inputs`` lists which to use, each stored as the
``input`` of its rows:

* ``rattler_fraction``: r(mu) measured on the *fitted* (small-N) ensemble,
  N' ~ Binomial(N, 1 - r(mu)) at the target N (an input measured at small N,
  not a prediction of the model);
* ``measured``: the target ensemble's own N' distribution (a consistency
  check: it uses the large-N data beyond m).

A model counting on all N disks needs neither (``input: none``).  The
measured value compared is, by ``z_measure``:

* ``backbone`` (default): the mean of z = 2 N_c / N' over packings, rattlers
  removed: the paper's measured <z> (-> 4 at mu -> 0, -> 3 at large mu);
* ``from_m``: 2 (2N - 1 - <m>) / N, the paper's formula applied to the
  measured <m>.  With rattlers (15 % of the disks at large mu) the measured
  m = 2N' - 1 - N_c saturates near (N' - 1)/2 rather than N/2 - 1, so this
  comparison exposes what a count on N instead of N' misses.

Dimension: the counting is that of the ensemble's scene (``d`` of its
configuration: N_c^0 = 2N' - 1 for disks, 3N' - 2 for spheres, with
m_max = floor((N' - 1)/2) and N' - 2; the formulas above in 2D).  A fit
records the d it counted in, and ``z_prediction`` refuses to predict an
ensemble of another dimension from it.

Residuals (measured - predicted) are stored per (model, N, mu, input); the
summary gives mean and max |residual| and the fraction within two standard
errors of the measured mean.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field
from sqlalchemy import select

from framework import plotting
from framework.config import INF_OK, LIST_MAX, N_MAX, NAME_MAX, ConfigError, ConfigModel, ExperimentConfig, PluginRef
from framework.experiments import ExperimentKind, Unit
from framework.physics.packing import isostatic_contacts
from framework.physics.histograms import (backbone_histograms, backbone_summary, measured_backbone, outside_counting,
                                  rattler_fraction_backbone)
from framework.interfaces import FitResult
from framework.store import FitRow, Observable, PackingRow, parameters_key


class EnsembleRef(ConfigModel):
    """A stored ensemble at one N."""

    experiment: str = Field(min_length=1, max_length=NAME_MAX)
    n: int = Field(ge=4, le=N_MAX)
    mu_min: float = Field(0.0, ge=0, description="use only mu >= this")
    mu_max: float = Field(float("inf"), ge=0, json_schema_extra=INF_OK, description="use only mu <= this (inf: all)")


def ensemble_dimension(store, ref: EnsembleRef) -> int:
    """The dimension d of a stored ensemble's scene (2: disks, 3: spheres),
    which sets the counting of its saddle orders (N_c^0 = d N' - (d - 1),
    m_max); an ensemble stored before d was a field holds disks."""
    exp = store.find_experiment(ref.experiment)
    if exp is None:
        raise ConfigError("<config>", [f"experiment {ref.experiment!r} is not in the database; run it first"])
    return int((exp.config or {}).get("d", 2))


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


def model_samples(model, mu, m, n_prime, n, d: int = 2):
    """Split an ensemble's packings into those the model describes and the rest.

    Returns ``(inside mask, outside report)``: a packing is outside when its
    m is below 0 (hyperstatic) or above m_max of the model's counted size in
    dimension ``d`` (in 3D a backbone with free spins can exceed it), or its
    backbone has fewer than 2 particles.  The report counts them per mu
    (JSON-ready).
    """
    tiny = n_prime < 2
    sizes = model.counted_sizes(n, np.where(tiny, 2, n_prime))
    outside = outside_counting(m, sizes, d) | tiny
    report = {"hyperstatic": int(np.sum(m < 0)), "above_m_max": int(np.sum(outside & (m >= 0) & ~tiny)),
              "no_backbone": int(np.sum(tiny)), "per_mu": []}
    for x in np.unique(mu):
        sel = mu == x
        report["per_mu"].append({"mu": float(x), "packings": int(sel.sum()),
                                 "hyperstatic": int(np.sum(sel & (m < 0))),
                                 "above_m_max": int(np.sum(sel & outside & (m >= 0) & ~tiny)),
                                 "no_backbone": int(np.sum(sel & tiny))})
    return ~outside, report


class ProbabilityFitConfig(ExperimentConfig):
    plugin_fields = {"model": "probability"}
    kind: Literal["probability_fit"]
    ensemble: EnsembleRef
    model: PluginRef
    outside_model: Literal["drop", "error"] = Field(
        "drop", description="packings with m outside 0..m_max of the model's counting (hyperstatic m < 0, "
        "or degenerate m > m_max): leave them out of the fit and count them per mu, or refuse to fit")


class ProbabilityFit(ExperimentKind):
    name = "probability_fit"
    Config = ProbabilityFitConfig
    description = "fit a ProbabilityModel to the P_m(mu) histograms of a stored ensemble"

    def check(self, cfg, store):
        """Before anything is written: the ensemble exists, and with
        ``outside_model: error`` every packing lies inside the model's range."""
        from framework.plugins import default_registry

        d = ensemble_dimension(store, cfg.ensemble)
        mu, m, _, n_prime = ensemble_samples(store, cfg.ensemble)
        if cfg.outside_model == "error":
            inside, report = model_samples(cfg.model.create("probability", default_registry()), mu, m, n_prime,
                                           cfg.ensemble.n, d)
            if not inside.all():
                raise ConfigError("<config>", [f"{int((~inside).sum())} packings lie outside the model's range "
                                               f"(hyperstatic {report['hyperstatic']}, above m_max "
                                               f"{report['above_m_max']}); outside_model: error refuses to fit"])

    def units(self, cfg, store):
        mu, m, _, n_prime = ensemble_samples(store, cfg.ensemble)
        return [Unit("fit", cfg.seed, {"mu": mu, "m": m, "n_prime": n_prime,
                                       "d": ensemble_dimension(store, cfg.ensemble)})]

    def execute(self, cfg, unit, registry):
        mu, m, n_prime, n = unit.payload["mu"], unit.payload["m"], unit.payload["n_prime"], cfg.ensemble.n
        d = unit.payload.get("d", 2)
        model = cfg.model.create("probability", registry)
        inside, report = model_samples(model, mu, m, n_prime, n, d)   # check() refused outside_model: error
        mu_r, np_r, counts = backbone_histograms(mu[inside], n_prime[inside], m[inside], n, d)
        result = model.fit(mu_r, counts, n, np_r, d=d)
        dropped = {int(k): int(v) for k, v in zip(*np.unique(m[~inside], return_counts=True))}
        return FitResult(result.params, result.errors, result.log_likelihood, result.chi2, result.dof,
                         dict(result.info, dropped_outside_model=dropped, outside_model=report,
                              packings_used=int(inside.sum()),
                              backbone=backbone_summary(mu[n_prime >= 2], n_prime[n_prime >= 2], n, d)))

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
        n = experiment.config["ensemble"]["n"]
        outside = {d["mu"]: d for d in (result.info.get("outside_model") or {}).get("per_mu", [])}
        for d in result.info.get("per_mu", []):          # the per-mu diagnostics, one query away
            p = parameters_key(n=n, mu=d["mu"])
            if d["delta"] is not None:
                session.add(Observable(experiment_id=experiment.id, observable="fit/delta_at_mu", parameters=p,
                                       value=d["delta"], error=d["delta_error"], count=d["packings"]))
            if d["chi2"] is not None:
                session.add(Observable(experiment_id=experiment.id, observable="fit/chi2_at_mu", parameters=p,
                                       value=d["chi2"], error=0.0, count=d["chi2_cells"]))
            o = outside.get(d["mu"], {})
            session.add(Observable(experiment_id=experiment.id, observable="fit/hyperstatic_at_mu", parameters=p,
                                   value=float(o.get("hyperstatic", 0)), error=0.0, count=o.get("packings", 0)))

    def finalize(self, store, experiment, cfg):
        fit = stored_fit(store, cfg.name)
        return {"fitted": fit.fitted, "errors": fit.errors, "log_likelihood": fit.log_likelihood,
                "chi2": fit.chi2, "dof": fit.dof,
                "packings_used": (fit.info or {}).get("packings_used"),
                "dropped_outside_model": (fit.info or {}).get("dropped_outside_model"),
                "outside_model": {k: v for k, v in ((fit.info or {}).get("outside_model") or {}).items()
                                  if k != "per_mu"},
                "delta_per_mu": {f"{d['mu']:g}": d["delta"] for d in (fit.info or {}).get("per_mu", [])},
                "chi2_per_mu": {f"{d['mu']:g}": d["chi2"] for d in (fit.info or {}).get("per_mu", [])}}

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


def fit_dimension(row: FitRow) -> int:
    """The dimension a stored fit counted in (a fit stored before d was
    recorded counted disks)."""
    return int((row.info or {}).get("d", 2))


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
    fits: list[str] = Field(min_length=1, max_length=LIST_MAX,
                            description="names of stored probability_fit experiments")
    ensembles: list[EnsembleRef] = Field(min_length=1, max_length=LIST_MAX,
                                         description="measured ensembles to compare with")
    z_measure: Literal["backbone", "from_m"] = "backbone"
    backbone_inputs: list[Literal["rattler_fraction", "measured"]] = Field(
        ["rattler_fraction", "measured"], min_length=1,
        description="N' distributions at the target N for models counting on N': the rattler fraction "
        "r(mu) of the fitted ensemble (N' ~ Binomial(N, 1 - r)), and/or the target ensemble's measured N'")


def backbone_input(kind: str, fit_info: dict, fit_ensemble: str, mus, n, mu_samples, n_prime, target: str,
                   d: int = 2):
    """The :class:`BackboneSizes` at N for one entry of ``backbone_inputs``."""
    if kind == "measured":
        return measured_backbone(mu_samples, n_prime, n, label=target, d=d)
    return rattler_fraction_backbone(fit_info["backbone"], mus, n, label=fit_ensemble)


class ZPrediction(ExperimentKind):
    name = "z_prediction"
    Config = ZPredictionConfig
    description = "predict <z(mu)> at other N from stored fits; residuals against stored ensembles"

    def check(self, cfg, store):
        """Before anything is written: the fits and ensembles are stored, and
        every fit counts in the dimension of every ensemble it predicts (a
        fit to disks says nothing of spheres)."""
        dims = {f: fit_dimension(stored_fit(store, f)) for f in cfg.fits}
        for e in cfg.ensembles:
            d = ensemble_dimension(store, e)
            ensemble_samples(store, e)
            wrong = [f for f, x in dims.items() if x != d]
            if wrong:
                raise ConfigError("<config>", [f"ensembles: {e.experiment!r} holds {d}D packings but fit(s) "
                                               f"{wrong} count in {dims[wrong[0]]}D; predict each dimension "
                                               "from a fit of the same dimension"])

    def units(self, cfg, store):
        out = []
        fits = {}
        for f in cfg.fits:
            row = stored_fit(store, f)
            fits[f] = {"model": row.model, "params": {**row.model_params, **row.fitted}, "errors": row.errors or {},
                       "info": {"backbone": (row.info or {}).get("backbone")},
                       "ensemble": store.find_experiment(f).config["ensemble"]["experiment"]}
        for k, e in enumerate(cfg.ensembles):
            mu, m, z, n_prime = ensemble_samples(store, e)
            out.append(Unit(f"{e.experiment}/n={e.n}", cfg.seed + k,
                            {"n": e.n, "experiment": e.experiment, "mu": mu, "m": m, "z": z, "n_prime": n_prime,
                             "fits": fits, "d": ensemble_dimension(store, e)}))
        return out

    def execute(self, cfg, unit, registry):
        n, d = unit.payload["n"], unit.payload.get("d", 2)
        mu, m, z, n_prime = (unit.payload[k] for k in ("mu", "m", "z", "n_prime"))
        mus = np.unique(mu)
        if cfg.z_measure == "from_m":
            vals = 2.0 * (isostatic_contacts(n, d) - m) / n
        else:
            vals = z
        meas = np.array([vals[mu == x].mean() for x in mus])
        count = np.array([np.sum(mu == x) for x in mus])
        err = np.array([vals[mu == x].std(ddof=1) / np.sqrt(c) if c > 1 else 0.0 for x, c in zip(mus, count)])
        rows = []
        for name, spec in unit.payload["fits"].items():
            model = registry.create("probability", spec["model"], spec["params"])
            if model.counts_backbone and "rattler_fraction" in cfg.backbone_inputs and not spec["info"]["backbone"]:
                raise ConfigError("<config>", [f"fit {name!r} stores no backbone sizes (re-run it)"])
            inputs = cfg.backbone_inputs if model.counts_backbone else ["none"]
            for kind in inputs:
                bb = None if kind == "none" else backbone_input(kind, spec["info"], spec["ensemble"], mus, n, mu,
                                                                n_prime, unit.payload["experiment"], d)
                pred, pred_err = _propagated(registry, spec, lambda mdl: mdl.mean_z(mus, n, bb, d=d))
                for i, x in enumerate(mus):
                    rows.append((name, n, float(x), kind, float(meas[i]), float(err[i]), float(pred[i]),
                                 float(pred_err[i]), int(count[i])))
        return rows

    def persist(self, session, experiment, unit_row, result):
        for name, n, mu, kind, meas, err, pred, pred_err, count in result:
            p = parameters_key(fit=name, n=n, mu=mu, input=kind)
            session.add(Observable(experiment_id=experiment.id, observable="z_measured", parameters=p,
                                   value=meas, error=err, count=count))
            session.add(Observable(experiment_id=experiment.id, observable="z_predicted", parameters=p,
                                   value=pred, error=pred_err, count=count))
            session.add(Observable(experiment_id=experiment.id, observable="z_residual", parameters=p,
                                   value=meas - pred, error=err, count=count))

    def finalize(self, store, experiment, cfg):
        return residual_summary(store, experiment.id)

    plots = {}


def _propagated(registry, spec, predict):
    """``predict(model)`` at the fitted parameters, and its standard error from
    the fit's parameter errors (each parameter shifted by +-1 error, central
    difference, added in quadrature: no correlations, one parameter here)."""
    create = lambda params: registry.create("probability", spec["model"], params)  # noqa: E731
    value = predict(create(spec["params"]))
    var = np.zeros_like(value)
    for k, e in (spec.get("errors") or {}).items():
        hi = predict(create({**spec["params"], k: spec["params"][k] + e}))
        lo = predict(create({**spec["params"], k: spec["params"][k] - e}))
        var += ((hi - lo) / 2.0) ** 2
    return value, np.sqrt(var)


def residual_summary(store, experiment_id) -> dict:
    """Per ``fit/n=N[/input]``: mean and max |residual|, the number of mu, the
    fraction of mu whose residual lies within two standard errors of the
    measured mean (``within_2se``), and within two combined errors
    sqrt(SE_measured^2 + SE_predicted^2) (``within_2se_combined``; the
    prediction's error comes from the fitted parameters' errors only)."""
    import json

    out = {}
    pred_err = {}
    for o in store.observables(experiment_id):
        if o.observable not in ("z_residual", "z_predicted"):
            continue
        p = json.loads(o.parameters)
        key = f"{p['fit']}/n={p['n']}" + ("" if p.get("input", "none") == "none" else f"/{p['input']}")
        if o.observable == "z_predicted":
            pred_err[(key, p["mu"])] = o.error
        else:
            out.setdefault(key, []).append((p["mu"], abs(o.value), o.error))
    summary = {}
    for k, v in out.items():
        r = np.array([x[1] for x in v])
        e = np.array([x[2] for x in v])
        ep = np.array([pred_err.get((k, x[0]), 0.0) for x in v])
        summary[k] = {"mean_abs_residual": float(np.mean(r)), "max_abs_residual": float(np.max(r)),
                      "within_2se": float(np.mean(r <= 2 * e)),
                      "within_2se_combined": float(np.mean(r <= 2 * np.hypot(e, ep))), "points": len(v)}
    return summary


ProbabilityFit.plots = {
    "fig4a": lambda store, exp, cfg, path: plotting.model_pm(store, exp, cfg, path),
    "fig4b": lambda store, exp, cfg, path: plotting.measured_pm(store, [cfg.name], cfg.ensemble, path),
    "fit_diagnostics": lambda store, exp, cfg, path: plotting.fit_diagnostics(store, [cfg.name], path),
    "fit_rows": lambda store, exp, cfg, path: plotting.fit_rows(store, [cfg.name], path)}
ZPrediction.plots = {
    "fig4b": lambda store, exp, cfg, path: plotting.measured_pm(store, cfg.fits, _fit_ensemble(store, cfg.fits[0]),
                                                                path),
    "fig4c": lambda store, exp, cfg, path: plotting.z_of_mu(store, exp, cfg, path),
    "fit_diagnostics": lambda store, exp, cfg, path: plotting.fit_diagnostics(store, cfg.fits, path),
    "fit_rows": lambda store, exp, cfg, path: plotting.fit_rows(store, cfg.fits, path)}


def _fit_ensemble(store, fit_name: str) -> EnsembleRef:
    exp = store.find_experiment(fit_name)
    return EnsembleRef(**exp.config["ensemble"])
