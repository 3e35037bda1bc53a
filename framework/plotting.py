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


# the paper's Fig. 1a: mu = 0 circles, 0.002 triangles, 0.02 squares, 0.2 crosses
Q2_MARKERS = "o^sxD+v*"


def visible_marker(marker: str, colour, lw: float = 1.0) -> dict:
    """scatter() keywords that draw ``marker`` visibly: an open symbol for a
    filled marker (edge in ``colour``), the strokes themselves in ``colour``
    for a line-only marker such as ``x`` or ``+`` (with facecolors="none"
    matplotlib draws those in no colour at all)."""
    from matplotlib.markers import MarkerStyle

    if MarkerStyle(marker).is_filled():
        return {"marker": marker, "facecolors": "none", "edgecolors": colour, "linewidths": lw}
    return {"marker": marker, "color": colour, "linewidths": lw}


def q2_phi(store, experiment, cfg, path):
    """Fig. 1a: q2 versus phi_J of the distinct packings (one point per family,
    marker area by how often it was found), one series per mu, m = 0 and 1."""
    fig, ax = figure(5.0, 5.0)
    mus = sorted({r.mu for r in store.packings(experiment.id)})
    for k, mu in enumerate(mus):
        rows = [r for r in store.packings(experiment.id, mu=mu) if r.family is not None]
        fams = sorted({(r.n, r.family) for r in rows})
        phi = np.array([np.mean([r.phi for r in rows if (r.n, r.family) == f]) for f in fams])
        q2 = np.array([np.mean([r.q2 for r in rows if (r.n, r.family) == f]) for f in fams])
        cnt = np.array([sum((r.n, r.family) == f for r in rows) for f in fams])
        m = np.array([[r.saddle_order for r in rows if (r.n, r.family) == f][0] for f in fams])
        keep = (m >= 0) & (m <= 1)
        ax.scatter(phi[keep], q2[keep], s=12 + 60 * cnt[keep] / max(cnt.max(), 1),
                   **visible_marker(Q2_MARKERS[k % len(Q2_MARKERS)], f"C{k}"), zorder=3 + len(mus) - k,
                   label=f"mu = {mu:g}: {int(np.sum(keep & (m == 0)))} distinct with m = 0, "
                         f"{int(np.sum(keep & (m == 1)))} with m = 1")
    ax.set_xlabel(r"packing fraction at jamming onset $\phi_J$")
    ax.set_ylabel(r"$q_2$ of the distance matrix (non-rattlers)")
    ax.set_title(f"{experiment.name}: distinct packings with m = 0 and 1\n"
                 "(marker area grows with how often it was found; lower mu on top)", fontsize=8)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=1 if len(mus) <= 4 else 2,
              frameon=False)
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
                   label=labels[k] + (" (error 0, drawn at the floor)" if exact else ""))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(_two_five_formatter())   # 2x10^-2, 3x10^-2 ... ran into each other
    what, per, over = _tradeoff_quantity({r.subject for r in rows})
    ax.set_xlabel(f"seconds per {per}")
    ax.set_ylabel(f"mean {what}\n(against the reference setting, {over})", fontsize=9)
    ax.set_title(f"{experiment.name}: speed and accuracy", fontsize=10)
    ax.legend(fontsize=7)
    return save(fig, path)


def _two_five_label(x, _pos=None) -> str:
    """Minor log-tick labels at 2 and 5 times a power of ten only."""
    if x <= 0:
        return ""
    mantissa = x / 10 ** np.floor(np.log10(x))
    return f"{x:g}" if np.isclose(mantissa, 2) or np.isclose(mantissa, 5) else ""


def _two_five_formatter():
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(_two_five_label)


def _tradeoff_quantity(subjects: set[str]) -> tuple[str, str, str]:
    """(error quantity, unit of time, what is compared) of a benchmarks table's
    subjects: the jamming trade-off compares phi_J of trials from the same
    initial states, the stability trade-off mu_min of the same stored packings."""
    if subjects and all(s.startswith("mu_min") for s in subjects):
        return r"$|\mu_{\min} - \mu_{\min}^{\rm ref}|$", "packing", "same packings"
    if subjects == {"jamming"}:
        return r"$|\phi_J - \phi_J^{\rm ref}|$", "packing", "same initial states"
    return "|error| (" + ", ".join(sorted(subjects)) + ")", "evaluation", "as stored"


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
    ax.set_xlabel(r"friction coefficient $\mu$")
    ax.set_ylabel(r"mean contact number $\langle z \rangle$ (non-rattlers)")
    ax.legend()
    ax.set_title(experiment.name)
    return save(fig, path)


# the paper's Fig. 4b: m = 0 circles, 1 squares, 2 crosses, ..., one symbol per order
PM_MARKERS = "osxD^v<>ph*+d1234"


def ensemble_pm(store, experiment, cfg, path, n: int | None = None):
    """Measured P_m(mu) of a jamming ensemble (symbols of Fig. 4b), one panel
    per N of the experiment, or only ``n``.  Each P_m is the fraction of the
    jammed packings at that (N, mu) with saddle order m, over all of them:
    hyperstatic (m < 0) packings are drawn (grey) and counted in the total."""
    series = _observable_series(store, experiment.id, "P_m", ("n", "m"))
    ns = sorted({key[0] for key in series})
    if n is not None:
        if n not in ns:
            raise ValueError(f"experiment {experiment.name!r} has P_m at N in {ns}, not at N = {n}")
        ns = [n]
    from framework.physics.histograms import counted_range

    d = int((experiment.config or {}).get("d", 2))
    fig, axes = _panels(max(len(ns), 1), 4.6, 4.2)
    axes = list(np.atleast_1d(axes))
    for ax, n_ in zip(axes, ns):
        width = counted_range(n_, d)[1] + 1  # m = 0 .. m_max(N): N/2 - 1 in 2D, N - 2 in 3D
        for (nn, m), pts in sorted(series.items()):
            if nn != n_:
                continue
            pts = sorted((p["mu"], v, e) for p, v, e in pts)
            mu, pm, e = (np.array(x, dtype=float) for x in zip(*pts))
            ok = _log_mu(mu)
            # hyperstatic orders in greys, each its own symbol
            colour = _m_color(m, width) if m >= 0 else str(min(0.25 + 0.2 * (-m - 1), 0.75))
            marker = PM_MARKERS[m % len(PM_MARKERS)] if m >= 0 else "x+*.|_"[min(-m - 1, 5)]
            ax.errorbar(mu[ok], pm[ok], yerr=e[ok], fmt=marker,
                        ms=3.5, mfc="none", mew=0.9, elinewidth=0.7, color=colour,
                        label=f"m = {m}" + (" (hyperstatic)" if m < 0 else ""))
        ax.set_xscale("log")
        ax.set_xlabel(r"friction coefficient $\mu$")
        ax.set_title(f"N = {n_}", fontsize=9)
        ax.legend(fontsize=5, ncol=2)
    axes[0].set_ylabel(r"$P_m(\mu)$ = fraction of the jammed packings at $\mu$" "\n"
                       r"with saddle order $m$ (all $m$ counted, $m < 0$ too)", fontsize=8)
    fig.suptitle(f"{experiment.name}: measured P_m (bars: binomial standard error)", fontsize=9)
    return save(fig, path)


def _fit_curves(store, fit_name, grid, n):
    """(model, fit row, BackboneSizes or None, label, d) of a stored fit, the
    backbone on ``grid`` at ``n`` from the fitted ensemble's rattler fraction,
    and the dimension the fit counted in."""
    from framework.physics.histograms import rattler_fraction_backbone
    from framework.kinds.probability import fit_dimension, fitted_model
    from framework.plugins import default_registry

    model, row = fitted_model(store, fit_name, default_registry())
    backbone = None
    if model.counts_backbone:
        backbone = rattler_fraction_backbone(row.info["backbone"], grid, n)
    params = row.model_params
    d = fit_dimension(row)
    label = f"{fit_name} ({params.get('c_m', '')}, {params.get('counting', 'all')}" + (", 3D)" if d == 3 else ")")
    return model, row, backbone, label, d


def _m_color(m: int, width: int):
    """One colour per saddle order (a colormap: 15 orders would repeat the 10-colour cycle)."""
    import matplotlib

    return matplotlib.colormaps["turbo"](0.05 + 0.9 * m / max(width - 1, 1))


def _m_colorbar(fig, ax, width: int):
    """A colour bar naming the saddle order of every curve coloured by :func:`_m_color`."""
    import matplotlib
    from matplotlib.colors import BoundaryNorm, ListedColormap

    cmap = ListedColormap([_m_color(m, width) for m in range(width)])
    norm = BoundaryNorm(np.arange(width + 1) - 0.5, width)
    bar = fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, pad=0.02, aspect=30)
    bar.set_ticks(range(0, width, 1 if width <= 16 else 2))
    bar.ax.tick_params(labelsize=7)
    bar.ax.minorticks_off()
    bar.set_label("saddle order m", fontsize=8)
    return bar


RATTLER_NOTE = "N' counting: N' ~ Binomial(N, 1 - r(mu)), r measured at N = {n0} (an input)"


def model_pm(store, experiment, cfg, path):
    """Fig. 4a: P_m(mu) of a (fitted) model for the ensemble's N.  A model
    counting on N' is drawn as the mixture over N' of the fitted ensemble
    (its rattler fraction, binomial)."""
    from framework.kinds.probability import stored_fit

    mu = np.logspace(-5, 2, 400)

    n = stored_fit(store, experiment.name).n
    model, row, backbone, label, d = _fit_curves(store, experiment.name, mu, n)
    p = model.mixed_probabilities(mu, n, backbone, d=d)
    fig, ax = figure(5.6, 4.0)
    for m in range(p.shape[1]):
        ax.plot(mu, p[:, m], color=_m_color(m, p.shape[1]), lw=1.2)
    _m_colorbar(fig, ax, p.shape[1])
    ax.set_xscale("log")
    ax.set_xlabel(r"friction coefficient $\mu$")
    ax.set_ylabel(r"$P_m(\mu)$ of the model (peaks move right with $m$)")
    ax.set_title(f"{label}\nN = {n}, {_fmt_params(row.fitted or row.model_params)}", fontsize=8)
    if backbone is not None:
        ax.text(0.02, 0.5, RATTLER_NOTE.format(n0=n), transform=ax.transAxes, fontsize=6)
    return save(fig, path)


def _fmt_params(d):
    return ", ".join(f"{k} = {v:.3g}" for k, v in d.items() if isinstance(v, (int, float)))


def measured_pm(store, fit_names, ensemble, path):
    """Fig. 4b: measured P_m(mu) (symbols) with one panel per stored fit (lines),
    so the countings sit side by side."""
    from framework.physics.histograms import counted_range, saddle_order_histograms
    from framework.kinds.probability import ensemble_dimension, ensemble_samples

    n = ensemble.n
    d = ensemble_dimension(store, ensemble)
    m_max = counted_range(n, d)[1]              # N/2 - 1 in 2D, N - 2 in 3D
    mu_s, m_s, _, _ = ensemble_samples(store, ensemble)
    inside = (m_s >= 0) & (m_s <= m_max)        # the widest range of any counting
    left_out = (int(np.sum(m_s < 0)), int(np.sum(m_s > m_max)), int(m_s.size))
    mu_u, counts = saddle_order_histograms(mu_s[inside], m_s[inside], n, d)
    tot = counts.sum(axis=1, keepdims=True)
    p = counts / np.maximum(tot, 1)
    err = np.sqrt(p * (1 - p) / np.maximum(tot, 1))
    ok = _log_mu(mu_u)
    grid = np.logspace(np.log10(mu_u[ok].min()) - 0.5, np.log10(mu_u[ok].max()) + 0.5, 300) if ok.any() \
        else np.logspace(-4, 1, 300)
    cols = min(len(fit_names), 2)
    fig, axes = _panels(cols, 5.0, 4.2, rows=-(-len(fit_names) // cols))
    axes = np.atleast_2d(axes)
    for ax in axes.flat[len(fit_names):]:
        ax.set_visible(False)
    axes = list(axes.flat)
    for ax, name in zip(axes, fit_names):
        for m in range(counts.shape[1]):
            if counts[:, m].sum() == 0:
                continue
            ax.errorbar(mu_u[ok], p[ok, m], yerr=err[ok, m], fmt=PM_MARKERS[m % len(PM_MARKERS)], ms=3, mfc="none",
                        color=_m_color(m, counts.shape[1]), label=f"m = {m}")
        model, row, backbone, label, d_fit = _fit_curves(store, name, grid, n)
        curves = model.mixed_probabilities(grid, n, backbone, d=d_fit)
        for m in range(curves.shape[1]):
            ax.plot(grid, curves[:, m], "-", color=_m_color(m, curves.shape[1]), lw=1)
        ax.set_xscale("log")
        ax.set_xlabel(r"friction coefficient $\mu$")
        ax.set_title(f"{label}\nchi2/dof = {row.chi2:.0f}/{row.dof}", fontsize=8)
        if backbone is not None:
            ax.text(0.02, 0.5, RATTLER_NOTE.format(n0=row.n), transform=ax.transAxes, fontsize=5)
    for ax in axes[::cols]:
        ax.set_ylabel(rf"$P_m(\mu)$, N = {n}: measured (symbols), fit (lines)", fontsize=8)
    axes[0].legend(fontsize=5, ncol=2)
    hyper, above, total = left_out
    fig.suptitle(rf"Measured $P_m$ normalised at each $\mu$ over the jammed packings with "
                 rf"$0 \leq m \leq m_{{max}}(N) = {m_max}$ ({d}D): left out {hyper} hyperstatic ($m < 0$)"
                 + (f" and {above} with m > {m_max}" if above else "") + f" of {total}"
                 "\n(the P_m figure of the ensemble itself counts every jammed packing, m < 0 too)", fontsize=9)
    return save(fig, path)


def _panels(k: int, width: float, height: float, rows: int = 1, sharex=True, sharey="row"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, k, figsize=(width * k, height * rows), constrained_layout=True, squeeze=False,
                             sharey=sharey, sharex=sharex)
    return fig, (axes[0] if rows == 1 else axes)


def z_of_mu(store, experiment, cfg, path):
    """Fig. 4c: measured <z(mu)> per N (symbols) with each fit's prediction
    (lines: rattler fraction of the fitted ensemble as the N' input; crosses:
    the target's measured N'), and the residuals below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    meas = _observable_series(store, experiment.id, "z_measured", ("fit", "n", "input"))
    pred = _observable_series(store, experiment.id, "z_predicted", ("fit", "n", "input"))
    resid = _observable_series(store, experiment.id, "z_residual", ("fit", "n", "input"))
    ns = sorted({n for _, n, _ in meas})
    first = next(k for k in meas if k[0] == cfg.fits[0])
    fig, (ax, axr) = plt.subplots(2, 1, figsize=(7, 7), sharex=True, constrained_layout=True,
                                  gridspec_kw={"height_ratios": [2, 1.3]})
    styles = ["-", "--", ":", "-."]
    lo, hi = np.inf, -np.inf
    for k, n in enumerate(ns):
        pts = sorted((p["mu"], v, e) for p, v, e in meas[(first[0], n, first[2])])
        mu, z, e = (np.array(x, dtype=float) for x in zip(*pts))
        ok = _log_mu(mu)
        if ok.any():
            lo, hi = min(lo, mu[ok].min()), max(hi, mu[ok].max())
        ax.errorbar(mu[ok], z[ok], yerr=e[ok], fmt="sD^ov"[k % 5], mfc="none", color=f"C{k}", label=f"N = {n}")
    grid = np.logspace(np.log10(lo) - 0.3, np.log10(hi) + 0.3, 300) if np.isfinite(lo) else np.logspace(-4, 1, 300)
    n0 = None
    for j, fit in enumerate(cfg.fits):
        for k, n in enumerate(ns):
            model, row, backbone, label, d = _fit_curves(store, fit, grid, n)
            n0 = row.n if backbone is not None else n0
            ax.plot(grid, model.mean_z(grid, n, backbone, d=d), styles[j % 4], color=f"C{k}", lw=1,
                    label=label if k == 0 else None)
            if (fit, n, "measured") in pred:
                pts = sorted((p["mu"], v) for p, v, _ in pred[(fit, n, "measured")])
                x, y = np.array(pts).T
                ok = _log_mu(x)
                ax.plot(x[ok], y[ok], "x", color=f"C{k}", ms=4,
                        label=f"{fit}, the target's measured N' as input" if k == 0 else None)
    for j, key in enumerate(sorted(resid, key=lambda t: (cfg.fits.index(t[0]), t[1], t[2]))):
        fit, n, kind = key
        if kind == "measured" and (fit, n, "rattler_fraction") in resid:
            continue                # the crosses above; its numbers are in the summary
        pts = sorted((p["mu"], v, e) for p, v, e in resid[key])
        mu, r, e = (np.array(x, dtype=float) for x in zip(*pts))
        ok = _log_mu(mu)
        shift = 1.0 + 0.04 * (cfg.fits.index(fit) - (len(cfg.fits) - 1) / 2)
        axr.errorbar(mu[ok] * shift, r[ok], yerr=e[ok], fmt="sD^ov"[ns.index(n) % 5],
                     ls=styles[cfg.fits.index(fit) % 4], lw=0.7, ms=3, mfc="none", color=f"C{ns.index(n)}",
                     label=f"{fit} N={n}" + ("" if kind == "none" else f" ({kind})"))
    axr.axhline(0.0, color="k", lw=0.5)
    axr.set_xscale("log")
    axr.set_xlabel(r"friction coefficient $\mu$")
    axr.set_ylabel(r"$\langle z \rangle$ measured $-$ predicted (bars: 1 SE)")
    axr.legend(fontsize=5, ncol=2)
    ax.set_ylabel(rf"$\langle z \rangle$ ({cfg.z_measure})")
    note = ("\n" + RATTLER_NOTE.format(n0=n0)) if n0 is not None else ""
    ax.set_title(f"{experiment.name}: measured (symbols), predicted (lines){note}", fontsize=8)
    ax.legend(fontsize=6)
    return save(fig, path)


def _stored_fits(store, fit_names):
    from framework.kinds.probability import stored_fit

    return [(name, stored_fit(store, name)) for name in fit_names]


def fit_diagnostics(store, fit_names, path):
    """Per-mu diagnostics of stored fits side by side: delta solved at each mu
    alone (with the global fit as a line), each mu's chi-square contribution,
    and the packings outside the model (hyperstatic m < 0, m > m_max) per mu."""
    fig, axes = _panels(3, 4.2, 3.6, sharex=False, sharey=False)
    for j, (name, row) in enumerate(_stored_fits(store, fit_names)):
        per_mu = (row.info or {}).get("per_mu", [])
        params = row.model_params
        label = f"{name} ({params.get('c_m', '')}, {params.get('counting', 'all')})"
        pts = [(d["mu"], d["delta"], d["delta_error"]) for d in per_mu if d["delta"] is not None]
        if pts:
            mu, d, e = np.array(pts, dtype=float).T
            axes[0].errorbar(mu * (1 + 0.05 * j), d, yerr=e, fmt="o", ms=3, color=f"C{j}", label=label)
        if row.fitted.get("delta"):
            axes[0].axhline(row.fitted["delta"], color=f"C{j}", lw=0.8, ls="--")
        pts = [(d["mu"], d["chi2"], d["chi2_cells"]) for d in per_mu if d["chi2"] is not None]
        if pts:
            mu, c, _ = np.array(pts, dtype=float).T
            axes[1].plot(mu, np.maximum(c, 1e-2), "o-", ms=3, color=f"C{j}",
                         label=f"{label}: {row.chi2:.0f}/{row.dof}")
        out = ((row.info or {}).get("outside_model") or {}).get("per_mu", [])
        if out and j == 0:
            mu = np.array([d["mu"] for d in out])
            axes[2].bar(np.arange(mu.size) - 0.2, [d["hyperstatic"] for d in out], 0.4, label="hyperstatic m < 0")
        if out:
            mu = np.array([d["mu"] for d in out])
            axes[2].plot(np.arange(mu.size) + 0.2 * j, [d["above_m_max"] for d in out], "s", ms=3,
                         color=f"C{j}", label=f"{name}: m > m_max")
            axes[2].set_xticks(np.arange(mu.size), [f"{x:.2g}" for x in mu], rotation=90, fontsize=6)
    axes[0].set_xscale("log")
    axes[0].set_yscale("log")
    axes[0].set_xlabel(r"friction coefficient $\mu$")
    axes[0].set_ylabel(r"$\delta$ solved at each $\mu$ alone (dashed: global fit)", fontsize=8)
    axes[0].legend(fontsize=5)
    axes[1].set_xscale("log")
    axes[1].set_yscale("log")
    axes[1].set_xlabel(r"friction coefficient $\mu$")
    axes[1].set_ylabel(r"$\chi^2$ contribution of each $\mu$ (legend: total/dof)", fontsize=8)
    axes[1].legend(fontsize=5)
    axes[2].set_xlabel(r"friction coefficient $\mu$")
    axes[2].set_ylabel("packings left out of the fit", fontsize=8)
    axes[2].legend(fontsize=5)
    return save(fig, path)


def fit_rows(store, fit_names, path):
    """Observed against predicted P_m at every mu of the fitted ensemble, one
    small panel per mu, one line per stored fit."""
    fits = _stored_fits(store, fit_names)
    per_mu0 = (fits[0][1].info or {}).get("per_mu", [])
    k = len(per_mu0)
    cols = 5
    rows = -(-k // cols)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.1 * rows), constrained_layout=True, squeeze=False)
    for i, entry in enumerate(per_mu0):
        ax = axes.flat[i]
        o = np.array(entry["observed"], dtype=float)
        m = np.arange(o.size)
        ax.bar(m, o / o.sum(), color="0.8", label="measured")
        for j, (name, row) in enumerate(fits):
            match = [d for d in row.info.get("per_mu", []) if d["mu"] == entry["mu"]]
            if match:
                e = np.array(match[0]["expected"])
                ax.plot(np.arange(e.size), e / e.sum(), "o-" if j == 0 else "s--", ms=2, lw=0.8, color=f"C{j}",
                        label=f"{name}: chi2 {match[0]['chi2'] or 0:.0f}")
        ax.set_title(f"mu = {entry['mu']:.3g} ({entry['packings']})", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.legend(fontsize=4)
    for ax in axes.flat[k:]:
        ax.set_visible(False)
    fig.supxlabel("saddle order m")
    fig.supylabel("P_m: measured (bars), fits (lines)")
    return save(fig, path)
