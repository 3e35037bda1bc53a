"""Figures drawn from the result database (matplotlib, Agg backend)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def figure(width: float = 5.0, height: float = 4.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(width, height), constrained_layout=True)
    return fig, ax


def save(fig, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def q2_phi(store, experiment, cfg, path):
    """Fig. 1a: q2 versus phi_J of the distinct packings (one point per family,
    marker size by how often it was found), one series per mu."""
    fig, ax = figure()
    markers = "os^xD+v*"
    for k, mu in enumerate(sorted({r.mu for r in store.packings(experiment.id)})):
        rows = [r for r in store.packings(experiment.id, mu=mu) if r.family is not None]
        fams = sorted({(r.n, r.family) for r in rows})
        phi = np.array([np.mean([r.phi for r in rows if (r.n, r.family) == f]) for f in fams])
        q2 = np.array([np.mean([r.q2 for r in rows if (r.n, r.family) == f]) for f in fams])
        cnt = np.array([sum((r.n, r.family) == f for r in rows) for f in fams])
        m = np.array([[r.saddle_order for r in rows if (r.n, r.family) == f][0] for f in fams])
        keep = m <= 1
        ax.scatter(phi[keep], q2[keep], s=12 + 60 * cnt[keep] / max(cnt.max(), 1), marker=markers[k % len(markers)],
                   facecolors="none", edgecolors=f"C{k}", label=f"mu = {mu:g} ({len(fams)} distinct)")
    ax.set_xlabel(r"$\phi_J$")
    ax.set_ylabel(r"$q_2$ (non-rattlers)")
    ax.set_title(f"{experiment.name}: distinct packings, m <= 1")
    ax.legend(fontsize=8)
    return save(fig, path)


def _short_labels(settings: list[dict]) -> list[str]:
    """Legend labels for benchmark settings: for settings of the form
    ``{"estimator": name, "params": {...}}``, the name and only the params
    that differ between settings of the same name; else the stored label."""
    out = []
    for st in settings:
        name, params = st.get("estimator"), st.get("params")
        if name is None or not isinstance(params, dict):
            out.append(str(st.get("label", "?"))[:60])
            continue
        same = [o["params"] for o in settings if o.get("estimator") == name and isinstance(o.get("params"), dict)]
        differ = sorted(k for k in params if any(o.get(k) != params[k] for o in same))
        out.append(" ".join([name] + [f"{k}={params[k]}" for k in differ]))
    return out


def tradeoff(store, experiment, cfg, path):
    """Speed against accuracy: mean seconds and mean error against the
    reference of every setting in a ``benchmarks`` table of one experiment."""
    from sqlalchemy import select

    from framework.store import BenchmarkRow

    with store.sessions() as s:
        rows = list(s.scalars(select(BenchmarkRow).where(BenchmarkRow.experiment_id == experiment.id)))
    fig, ax = figure()
    nonzero = [r.error for r in rows if r.error]
    floor = min(nonzero) / 10 if nonzero else 1e-12
    labels = _short_labels([r.setting for r in rows])
    for k, r in enumerate(rows):
        exact = not r.error
        # an error of exactly zero (the reference, or a setting that reproduced it
        # bit for bit) is drawn as a down-triangle on the floor of the axis
        ax.scatter([r.seconds], [floor if exact else r.error], marker="v" if exact else "o", color=f"C{k % 10}",
                   label=labels[k] + (" (error 0)" if exact else ""))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("seconds per evaluation")
    ax.set_ylabel("mean |error| against the reference")
    ax.set_title(f"{experiment.name}: speed and accuracy")
    ax.legend(fontsize=7)
    return save(fig, path)


def _log_mu(mu):
    """Finite positive mu only (a log axis cannot show 0 or inf)."""
    mu = np.asarray(mu, dtype=float)
    return np.isfinite(mu) & (mu > 0)


def _observable_series(store, experiment_id, observable, key):
    """{group: [(parameters dict, value, error)]} of one observable."""
    import json

    out = {}
    for o in store.observables(experiment_id):
        if o.observable == observable:
            p = json.loads(o.parameters)
            out.setdefault(tuple(p[k] for k in key), []).append((p, o.value, o.error))
    return out


def ensemble_z_mu(store, experiment, cfg, path):
    """<z(mu)> of a jamming ensemble, one series per N (symbols of Fig. 4c)."""
    fig, ax = figure()
    series = _observable_series(store, experiment.id, "z_mean", ("n",))
    for k, ((n,), pts) in enumerate(sorted(series.items())):
        pts = sorted((p["mu"], v, e) for p, v, e in pts)
        mu, z, e = (np.array(x, dtype=float) for x in zip(*pts))
        ok = _log_mu(mu)
        ax.errorbar(mu[ok], z[ok], yerr=e[ok], fmt="sdv^o"[k % 5], mfc="none", label=f"N = {n}")
    ax.set_xscale("log")
    ax.set_xlabel(r"$\mu$")
    ax.set_ylabel(r"$\langle z \rangle$ (non-rattlers)")
    ax.legend()
    ax.set_title(experiment.name)
    return save(fig, path)


def ensemble_pm(store, experiment, cfg, path):
    """Measured P_m(mu) of a jamming ensemble at its first N (symbols of Fig. 4b)."""
    fig, ax = figure()
    n0 = cfg.n[0]
    series = _observable_series(store, experiment.id, "P_m", ("n", "m"))
    for (n, m), pts in sorted(series.items()):
        if n != n0:
            continue
        pts = sorted((p["mu"], v, e) for p, v, e in pts)
        mu, pm, e = (np.array(x, dtype=float) for x in zip(*pts))
        ok = _log_mu(mu)
        ax.errorbar(mu[ok], pm[ok], yerr=e[ok], fmt="o", ms=3, color=f"C{m % 10}", label=f"m = {m}")
    ax.set_xscale("log")
    ax.set_xlabel(r"$\mu$")
    ax.set_ylabel(r"$P_m(\mu)$")
    ax.set_title(f"{experiment.name}, N = {n0}")
    ax.legend(fontsize=6, ncol=2)
    return save(fig, path)


def model_pm(store, experiment, cfg, path):
    """Fig. 4a: P_m(mu) of a (fitted) model for the ensemble's N."""
    from framework.kinds.probability import fitted_model
    from framework.plugins import default_registry

    model, row = fitted_model(store, experiment.name, default_registry())
    n = row.n
    mu = np.logspace(-5, 2, 400)
    p = model.probabilities(mu, n)
    fig, ax = figure()
    for m in range(p.shape[1]):
        ax.plot(mu, p[:, m], color=f"C{m % 10}", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel(r"$\mu$")
    ax.set_ylabel(r"$P_m(\mu)$")
    ax.set_title(f"{row.model} {row.model_params.get('c_m', '')} N = {n}, {_fmt_params(row.fitted or row.model_params)}")
    return save(fig, path)


def _fmt_params(d):
    return ", ".join(f"{k} = {v:.3g}" for k, v in d.items() if isinstance(v, (int, float)))


def measured_pm(store, fit_names, ensemble, path):
    """Fig. 4b: measured P_m(mu) (symbols) with each stored fit's curves."""
    from framework.kinds.probability import ensemble_samples, fitted_model, histograms
    from framework.plugins import default_registry

    mu_s, m_s, _, _ = ensemble_samples(store, ensemble)
    inside = (m_s >= 0) & (m_s <= ensemble.n // 2 - 1)   # what the model describes (as in the fit)
    mu_u, counts = histograms(mu_s[inside], m_s[inside], ensemble.n)
    tot = counts.sum(axis=1, keepdims=True)
    p = counts / np.maximum(tot, 1)
    err = np.sqrt(p * (1 - p) / np.maximum(tot, 1))
    fig, ax = figure(6, 4.5)
    ok = _log_mu(mu_u)
    markers = "osxD^v<>ph*+d1234"
    for m in range(counts.shape[1]):
        if counts[:, m].sum() == 0:
            continue
        ax.errorbar(mu_u[ok], p[ok, m], yerr=err[ok, m], fmt=markers[m % len(markers)], ms=4, mfc="none",
                    color=f"C{m % 10}", label=f"m = {m}")
    grid = np.logspace(np.log10(mu_u[ok].min()) - 0.5, np.log10(mu_u[ok].max()) + 0.5, 300) if ok.any() \
        else np.logspace(-4, 1, 300)
    styles = ["-", "--", ":", "-."]
    for k, name in enumerate(fit_names):
        model, row = fitted_model(store, name, default_registry())
        curves = model.probabilities(grid, ensemble.n)
        for m in range(curves.shape[1]):
            ax.plot(grid, curves[:, m], styles[k % 4], color=f"C{m % 10}", lw=1,
                    label=f"{name}" if m == 0 else None)
    ax.set_xscale("log")
    ax.set_xlabel(r"$\mu$")
    ax.set_ylabel(r"$P_m(\mu)$")
    ax.set_title(f"N = {ensemble.n}: measured (symbols) and fitted (lines)")
    ax.legend(fontsize=5, ncol=3)
    return save(fig, path)


def z_of_mu(store, experiment, cfg, path):
    """Fig. 4c: measured <z(mu)> per N (symbols) with each fit's prediction (lines)."""
    from framework.kinds.probability import fitted_model
    from framework.plugins import default_registry

    meas = _observable_series(store, experiment.id, "z_measured", ("fit", "n"))
    fig, ax = figure(6, 4.5)
    ns = sorted({n for _, n in meas})
    styles = ["-", "--", ":", "-."]
    models = [fitted_model(store, fit, default_registry())[0] for fit in cfg.fits]
    first_fit = cfg.fits[0]
    lo, hi = np.inf, -np.inf
    for k, n in enumerate(ns):
        pts = sorted((p["mu"], v, e) for p, v, e in meas[(first_fit, n)])
        mu, z, e = (np.array(x, dtype=float) for x in zip(*pts))
        ok = _log_mu(mu)
        if ok.any():
            lo, hi = min(lo, mu[ok].min()), max(hi, mu[ok].max())
        ax.errorbar(mu[ok], z[ok], yerr=e[ok], fmt="sD^ov"[k % 5], mfc="none", color=f"C{k}", label=f"N = {n}")
    grid = np.logspace(np.log10(lo) - 0.3, np.log10(hi) + 0.3, 300) if np.isfinite(lo) else np.logspace(-4, 1, 300)
    for k, n in enumerate(ns):
        for j, (fit, model) in enumerate(zip(cfg.fits, models)):
            ax.plot(grid, model.mean_z(grid, n), styles[j % 4], color=f"C{k}", lw=1,
                    label=fit if k == 0 else None)
    ax.set_xscale("log")
    ax.set_xlabel(r"$\mu$")
    ax.set_ylabel(r"$\langle z \rangle$")
    ax.set_title(f"{experiment.name} (measured: {cfg.z_measure}; lines: predictions)")
    ax.legend(fontsize=7)
    return save(fig, path)
