"""Figures of spring-network experiments (Shen et al., Figs. 1b, 2c and 3).

Each function has the signature of :attr:`ExperimentKind.plots`:
``(store, experiment_row, config, path) -> path``.
"""
from __future__ import annotations


import matplotlib.pyplot as plt
import numpy as np
from sqlalchemy import func, select

from framework.plotting import figure, save
from framework.store import BranchPointRow, BranchRow, PackingRow, VolumeRow


def _branches(store, experiment_id: int, m: int) -> list[BranchRow]:
    with store.sessions() as s:
        return list(s.scalars(select(BranchRow).where(BranchRow.experiment_id == experiment_id,
                                                      BranchRow.m == m).order_by(BranchRow.id)))


def _points(store, branch_id: int) -> list[tuple[BranchPointRow, PackingRow]]:
    with store.sessions() as s:
        q = (select(BranchPointRow, PackingRow).join(PackingRow, PackingRow.id == BranchPointRow.packing_id)
             .where(BranchPointRow.branch_id == branch_id).order_by(BranchPointRow.index))
        return [(bp, p) for bp, p in s.execute(q)]


def _packing(store, packing_id: int) -> PackingRow | None:
    with store.sessions() as s:
        return s.get(PackingRow, packing_id)


def showcase_parent(store, experiment_id: int) -> int | None:
    """The parent the single-parent figures show: the densest one (the
    paper circles a packing in the lower right of the q2-phi_J plane)."""
    parents = {b.parent_packing_id for b in _branches(store, experiment_id, 1)} or \
        {b.parent_packing_id for b in _branches(store, experiment_id, 2)}
    rows = [r for r in (_packing(store, pid) for pid in parents) if r is not None]
    return max(rows, key=lambda r: r.phi).id if rows else None


def cundall_strack_m1(store, n: int) -> list[PackingRow]:
    """Jammed m = 1 packings of N disks from frictional (mu > 0)
    jamming_ensemble experiments stored in the same database."""
    out = []
    for exp in store.experiments():
        if exp.kind != "jamming_ensemble":
            continue
        law = (exp.config or {}).get("contact_law", {})
        if (law.get("name") if isinstance(law, dict) else law) != "cundall_strack":
            continue
        out += [r for r in store.packings(exp.id, n=n, saddle_order=1) if r.status == "jammed" and r.mu > 0]
    return out


# one colour each for up to 10 lines, then the same colours dashed, dotted, ...
LINE_STYLES = ("-", "--", ":", "-.")


def line_style(k: int) -> dict:
    """Colour and line style of the k-th of many lines: no two of the first 40 alike."""
    return {"color": f"C{k % 10}", "ls": LINE_STYLES[(k // 10) % len(LINE_STYLES)]}


def _same_curve(a, b, tol: float = 1e-7) -> bool:
    """Two branches drawn as one curve (symmetric breaks often trace the same path)."""
    (xa, ya), (xb, yb) = a, b
    return (abs(min(xa) - min(xb)) <= tol and abs(max(xa) - max(xb)) <= tol
            and abs(min(ya) - min(yb)) <= tol * max(1.0, abs(min(ya))) and abs(max(ya) - max(yb)) <= tol * max(1.0, abs(max(ya))))


def fig1b_lines(store, experiment, cfg, path):
    """Fig. 1b: m = 1 branches (lines) of one parent in the q2-phi_J plane,
    with the Cundall-Strack m = 1 packings of the same N on top.  Every branch
    has its own colour or line style; a branch on the same curve as an earlier
    one is drawn dashed over it (and says so); short branches near the parent
    are shown again in a close-up inset (the paper's Fig. 1b is a close-up)."""
    fig, ax = figure(6.0, 5.6)
    pid = showcase_parent(store, experiment.id)
    if pid is None:
        ax.text(0.5, 0.5, "no m = 1 branches stored", ha="center", transform=ax.transAxes)
        return save(fig, path)
    parent = _packing(store, pid)
    phis, q2s = [parent.phi], [parent.q2]
    lines = [br for br in _branches(store, experiment.id, 1) if br.parent_packing_id == pid]
    curves = []
    for b in lines:
        pts = sorted(_points(store, b.id), key=lambda t: t[0].arclength[0])
        curves.append(([p.phi for _, p in pts], [p.q2 for _, p in pts],
                       [p for bp, p in pts if bp.mu_min == 0.0]))
    inset = _close_up(ax, curves, parent)
    # shorter branches on top: a long one passing close by must not hide them
    spans = [max(x) - min(x) + max(y) - min(y) for x, y, _ in curves]
    order = {k: r for r, k in enumerate(sorted(range(len(curves)), key=lambda k: -spans[k]))}
    starred = False
    for k, (b, (x, y, zeros)) in enumerate(zip(lines, curves)):
        phis += x
        q2s += y
        twin = next((lines[j] for j in range(k) if _same_curve((x, y), curves[j][:2])), None)
        style = line_style(k)
        if twin is not None:
            style["ls"] = (0, (4, 3))
        label = f"break {b.broken[0][:2]}" + (f" (on {twin.broken[0][:2]})" if twin is not None else "")
        for a in (ax, inset) if inset is not None else (ax,):
            a.plot(x, y, lw=1.6 if twin is not None else 1.2, label=label if a is ax else None,
                   zorder=2 + 0.01 * order[k], **style)
            if zeros:
                a.plot([p.phi for p in zeros], [p.q2 for p in zeros], "*", ms=8, color=style["color"], mec="k",
                       mew=0.4, zorder=5,
                       label=None if (starred or a is not ax) else r"$\mu_{\min} = 0$ (extremum of $L$)")
        starred = starred or bool(zeros)
    for a in (ax, inset) if inset is not None else (ax,):
        a.plot([parent.phi], [parent.q2], "o", ms=12, mfc="none", mec="k", label="m = 0 parent" if a is ax else None)
    cs = cundall_strack_m1(store, parent.n)
    if cs:
        pad_x = 0.1 * (max(phis) - min(phis)) + 1e-4
        pad_y = 0.1 * (max(q2s) - min(q2s)) + 1e-3
        near = [r for r in cs if min(phis) - pad_x <= r.phi <= max(phis) + pad_x
                and min(q2s) - pad_y <= r.q2 <= max(q2s) + pad_y]
        for mu in sorted({r.mu for r in near}):
            sel = [r for r in near if r.mu == mu]
            ax.plot([r.phi for r in sel], [r.q2 for r in sel], "^", ms=4, mfc="none", label=f"CS m = 1, mu = {mu:g}")
    ax.set_xlabel(r"packing fraction at jamming onset $\phi_J^m$")
    ax.set_ylabel(r"$q_2$ of the distance matrix")
    ax.set_title(f"{experiment.name}: m = 1 branches of packing {pid} (N = {parent.n})", fontsize=9)
    ax.legend(fontsize=6, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False)
    return save(fig, path)


def _close_up(ax, curves, parent):
    """An inset around the parent when most branches are short beside the longest
    (they would be lost in its scale); None when all fit one scale."""
    span = [max(max(x) - min(x), 1e-12) for x, _, _ in curves]
    if not curves or max(span) <= 0:
        return None
    short = [c for c, w in zip(curves, span) if w < 0.35 * max(span)]
    if len(short) < 2:
        return None
    x0 = min(min(c[0]) for c in short)
    x1 = max(max(c[0]) for c in short)
    y0 = min(min(c[1]) for c in short)
    y1 = max(max(c[1]) for c in short)
    px, py = 0.08 * (x1 - x0) + 1e-6, 0.08 * (y1 - y0) + 1e-6
    inset = ax.inset_axes([0.55, 0.07, 0.43, 0.42])
    inset.set_xlim(x0 - px, x1 + px)
    inset.set_ylim(y0 - py, y1 + py)
    inset.tick_params(labelsize=6)
    inset.set_title("close-up near the parent", fontsize=6, pad=2)
    ax.indicate_inset_zoom(inset, edgecolor="0.5")
    return inset


def fig2c_contour(store, experiment, cfg, path):
    """Fig. 2c: log10 mu_min over one m = 2 branch of the showcase parent
    (the genuine branch with most stable points), on its (lambda_1, lambda_2)
    grid and fans, zeros of mu_min starred."""
    fig, ax = figure()
    pid = showcase_parent(store, experiment.id)
    sheets = [b for b in _branches(store, experiment.id, 2) if b.genuine and (pid is None or b.parent_packing_id == pid)]
    if not sheets:
        ax.text(0.5, 0.5, "no m = 2 branches stored", ha="center", transform=ax.transAxes)
        return save(fig, path)
    # the sheet with most stable points (finite mu_min), as the paper's Fig. 2c shows one
    # sheet's mu_min landscape around its zero
    with store.sessions() as s:
        q = (select(BranchPointRow.branch_id, func.count()).where(
            BranchPointRow.branch_id.in_([b.id for b in sheets]), BranchPointRow.mu_min.is_not(None),
            BranchPointRow.mu_min < 1e300).group_by(BranchPointRow.branch_id))
        finite = dict(s.execute(q).all())
    b = max(sheets, key=lambda r: (finite.get(r.id, 0), r.n_points))
    pts = _points(store, b.id)
    lam = np.array([bp.lambdas for bp, _ in pts])
    mu = np.array([np.nan if bp.mu_min is None else bp.mu_min for bp, _ in pts], dtype=float)
    ok = np.isfinite(mu) & (mu > 0)
    if ok.sum() >= 3:
        tc = ax.tricontourf(lam[ok, 0], lam[ok, 1], np.log10(mu[ok]), levels=20, cmap="viridis")
        fig.colorbar(tc, ax=ax, label=r"$\log_{10}\mu_{\min}$")
    inf = ~np.isfinite(mu)
    ax.plot(lam[inf, 0], lam[inf, 1], "x", ms=3, color="0.5", label=r"$\mu_{\min} = \infty$")
    zero = mu == 0.0
    ax.plot(lam[zero, 0], lam[zero, 1], "*", ms=9, color="red", mec="k", mew=0.5,
            label=r"$\mu_{\min} = 0$ (critical point of $L$)")
    ax.set_xlabel(r"$\lambda_1 = r/\sigma$ of " + f"{b.broken[0][:2]}")
    ax.set_ylabel(r"$\lambda_2 = r/\sigma$ of " + f"{b.broken[1][:2]}")
    ax.set_title(f"{experiment.name}: m = 2 branch {b.id} ({b.n_points} points, end: {b.end_reason})", fontsize=8)
    if (~ok).any():
        ax.legend(fontsize=7, loc="best")
    return save(fig, path)


def fig3_volumes(store, experiment, cfg, path):
    """Fig. 3: V_m(mu)^(1/m) against mu (log-log) per m and measure, with a
    dashed slope-1 guide through each configuration-space curve."""
    fig, ax = figure()
    with store.sessions() as s:
        rows = list(s.scalars(select(VolumeRow).where(VolumeRow.experiment_id == experiment.id)
                              .order_by(VolumeRow.m, VolumeRow.measure, VolumeRow.mu)))
    marks = {1: "s", 2: "o"}
    for (m, meas) in sorted({(r.m, r.measure) for r in rows}):
        sel = [r for r in rows if r.m == m and r.measure == meas and r.volume > 0]
        if not sel:
            continue
        mu = np.array([r.mu for r in sel])
        v = np.array([r.volume for r in sel]) ** (1.0 / m)
        if meas.endswith("_all"):
            # every branch, rattler and floppy-pair families included: context only
            if meas == "configuration_all":
                ax.loglog(mu, v, "-", lw=1.0, color=f"C{m - 1}", alpha=0.5, label=f"m = {m}, all branches")
            continue
        fill = "full" if meas == "configuration" else "none"
        ax.loglog(mu, v, marks.get(m, "d") + ("-" if meas == "configuration" else ":"), ms=4, fillstyle=fill,
                  lw=0.8, color=f"C{m - 1}", label=f"m = {m}" + ("" if meas == "configuration" else f", {meas}"))
        if meas == "configuration":
            k = 0
            ax.loglog(mu, v[k] * mu / mu[k], "--", color="0.4", lw=0.8)
    ax.set_xlabel(r"friction coefficient $\mu$")
    ax.set_ylabel(r"$V_m(\mu)^{1/m}$: volume of order-m saddles with $\mu_{\min} \leq \mu$", fontsize=8)
    ax.set_title(f"{experiment.name}: genuine branches; dashed lines have slope 1", fontsize=9)
    ax.legend(fontsize=7, title="configuration space unless named", title_fontsize=7)
    return save(fig, path)


__all__ = ["fig1b_lines", "fig2c_contour", "fig3_volumes", "showcase_parent", "cundall_strack_m1"]
