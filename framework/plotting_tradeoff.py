"""The figure of a ``tradeoff`` experiment: seconds against error, one panel per
observable, every setting a point, the shipped default marked."""
from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

# what users of the paper's chain look at first, in this order (subjects end with these)
PREFERRED = ["packings.phi_J", "packings.same_m", "z_mean", "P_m", "phi_mean", "rattler_fraction", "mu_min.relative",
             "V_m.configuration", "fit/delta_at_mu", "z_predicted", "N_s", "packings.N_c", "m_mean"]

WHAT = {
    "packings.phi_J": "mean |phi_J - phi_J,ref| over partner packings",
    "packings.N_c": "mean |N_c - N_c,ref| over partner packings",
    "packings.same_m": "fraction of partner packings with another m",
    "packings.same_packing": "fraction of partners that are another packing",
    "mu_min.relative": "mean |mu_min / mu_min,ref - 1| over packings",
}


def _what(subject: str) -> str:
    stage, _, name = subject.partition(".")
    if name in WHAT:
        return f"{stage}: {WHAT[name]}"
    if name.startswith("V_m."):
        return f"{stage}: max |V_m / V_m,ref - 1| over m, mu"
    return f"{stage}: max |{name} - ref| over parameters"


def choose_subjects(subjects: set[str], wanted: list[str], limit: int = 6) -> list[str]:
    if wanted:
        return [s for s in wanted if s in subjects]
    out = []
    for tail in PREFERRED:
        out += sorted(s for s in subjects if s.split(".", 1)[1] == tail and s not in out)
    return out[:limit]


def front(store, experiment, cfg, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from framework.store import BenchmarkRow

    with store.sessions() as s:
        rows = s.query(BenchmarkRow).filter(BenchmarkRow.experiment_id == experiment.id).all()
    # subject -> setting k -> (seconds, max |bias|, stat error at that parameter, mean |.| for paired)
    table: dict[str, dict[int, list]] = defaultdict(dict)
    labels, defaults = {}, set()
    for r in rows:
        k = r.setting["k"]
        labels[k] = r.setting["label"]
        if r.setting.get("default"):
            defaults.add(k)
        info = r.info or {}
        err = info.get("mean_abs", r.error) if r.subject.split(".", 1)[1] in WHAT else r.error
        cur = table[r.subject].get(k)
        if err is None or (isinstance(err, float) and math.isnan(err)):
            continue
        if cur is None or err > cur[1]:
            table[r.subject][k] = [r.seconds, float(err), float(info.get("stat_error") or 0.0)]
    subjects = choose_subjects(set(table), list(getattr(cfg, "compare", []) or []))
    if not subjects:
        raise ValueError(f"experiment {experiment.name!r} has no comparable observables to plot")
    ncol = min(3, len(subjects))
    nrow = math.ceil(len(subjects) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.8 * nrow), squeeze=False)
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(labels), 2)))
    from matplotlib.ticker import FuncFormatter, NullFormatter

    for ax, subject in zip(axes.flat, subjects):
        ref = table[subject].get(0)
        if ref is not None:
            name = str(labels.get(0, 0))
            ax.axvline(ref[0], color="0.6", lw=1, ls=":",
                       label=name if name.lower().startswith("reference") else f"reference: {name}")
        values = [v for k, (_, e, st) in table[subject].items() if k for v in (e, st) if v > 0]
        # an error of exactly 0 (the same packings, the same counts) sits on the floor, marked
        floor = min(values) / 10 if values else 1e-6
        for k in sorted(table[subject]):
            if k == 0:
                continue
            sec, err, stat = table[subject][k]
            star = k in defaults
            zero = err <= 0
            ax.plot([sec], [floor if zero else err], marker="*" if star else ("v" if zero else "o"),
                    ms=13 if star else 7, ls="none", color=colors[k % len(colors)], markeredgecolor="k",
                    markeredgewidth=0.6, label=labels[k] + (" (shipped default)" if star and "default" not in
                                                            labels[k] else ""))
            if stat > 0:
                ax.plot([sec], [stat], marker="_", ms=14, mew=2, ls="none", color=colors[k % len(colors)])
        ax.axhline(floor, color="0.85", lw=0.8)
        ax.text(0.01, floor, " 0", transform=ax.get_yaxis_transform(), va="bottom", fontsize=7, color="0.5")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:.3g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(f"seconds of {subject.split('.', 1)[0]} (CPU, compilation excluded)", fontsize=8)
        ax.set_ylabel(_what(subject), fontsize=8)
        ax.set_title(subject, fontsize=9)
    for ax in list(axes.flat)[len(subjects):]:
        ax.axis("off")
    handles, names = axes.flat[0].get_legend_handles_labels()
    for ax in axes.flat[1:len(subjects)]:
        for h, n in zip(*ax.get_legend_handles_labels()):
            if n not in names:
                handles.append(h)
                names.append(n)
    fig.legend(handles, names, loc="lower center", ncol=min(4, len(names)), fontsize=8, frameon=False)
    fig.suptitle(f"{experiment.name}: error against the reference (points: systematic, bars: statistical)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.04 + 0.03 * math.ceil(len(names) / 4), 1, 0.96))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
