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
