"""Figures: every series visible, quantities named on the axes, one panel per N,
normalisation stated, distinct line styles (checked on the matplotlib objects)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from framework import plotting, plotting_families
from framework.store import BenchmarkRow, Experiment, Observable, PackingRow, Store, WorkUnit, encode_array


@pytest.fixture
def figures(monkeypatch):
    """The figures the plot functions save, kept open for inspection."""
    kept = []
    real_save = plotting.save

    def save(fig, path):
        kept.append(fig)
        fig.canvas.draw()
        return path

    monkeypatch.setattr(plotting, "save", save)
    yield kept
    import matplotlib.pyplot as plt

    for fig in kept:
        plt.close(fig)
    assert real_save is not None


def _experiment(store, name, kind="jamming_ensemble"):
    with store.transaction() as s:
        e = Experiment(name=name, kind=kind, config={}, config_hash=name, code_version="test", status="done")
        s.add(e)
        s.flush()
        u = WorkUnit(experiment_id=e.id, key="all", seed=0, status="done", seconds=0.0, host="test")
        s.add(u)
        s.flush()
        return e, u.id


def _families(store):
    """Four mu (the paper's Fig. 1a: 0, 0.002, 0.02, 0.2), three families each, m = 0 and 1."""
    e, uid = _experiment(store, "fam")
    blob = encode_array(np.zeros(1))
    with store.transaction() as s:
        for k, mu in enumerate([0.0, 0.002, 0.02, 0.2]):
            for fam in range(3):
                for _ in range(fam + 1):
                    s.add(PackingRow(experiment_id=e.id, unit_id=uid, trial=0, status="jammed", n=6, n_prime=6,
                                     mu=mu, phi=0.70 + 0.01 * fam + 0.001 * k, energy=1e-16, pressure=1e-8,
                                     n_contacts=11 - fam % 2, saddle_order=fam % 2, z=3.6, q2=-27.0 + fam,
                                     family=fam, positions=blob, diameters=blob, box=blob, contacts=blob,
                                     spectrum=blob))
    return e


def test_q2_phi_draws_every_series_crosses_included(tmp_path, figures):
    store = Store(f"sqlite:///{tmp_path / 'p.db'}")
    e = _families(store)
    plotting.q2_phi(store, e, None, tmp_path / "q.png")
    ax = figures[0].axes[0]
    assert len(ax.collections) == 4
    for coll in ax.collections:
        face, edge = coll.get_facecolors(), coll.get_edgecolors()
        strokes = edge if len(edge) else face
        # a visible series: some colour with alpha > 0 drawn with a line width > 0
        assert len(strokes) and (strokes[:, 3] > 0).all() and (np.asarray(coll.get_linewidths()) > 0).all()
    markers = plotting.Q2_MARKERS[:4]
    assert markers == "o^sx"                       # circles, triangles, squares, crosses as in the paper
    assert "phi_J" in ax.get_xlabel() and "q_2" in ax.get_ylabel()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[3].startswith("mu = 0.2") and "m = 1" in labels[3]


def test_visible_marker_colours_line_only_markers():
    for marker in "x+1":
        kw = plotting.visible_marker(marker, "C3")
        assert kw["color"] == "C3" and "facecolors" not in kw
    kw = plotting.visible_marker("o", "C3")
    assert kw["facecolors"] == "none" and kw["edgecolors"] == "C3"


def test_ensemble_pm_draws_every_n_in_its_own_panel_and_says_how_it_counts(tmp_path, figures):
    store = Store(f"sqlite:///{tmp_path / 'p.db'}")
    e, _ = _experiment(store, "pm")
    with store.transaction() as s:
        for n in (12, 24):
            for mu in (0.01, 0.1, 1.0):
                for m in (-1, 0, 1, 2):
                    s.add(Observable(experiment_id=e.id, observable="P_m",
                                     parameters=json.dumps({"m": m, "mu": mu, "n": n}, sort_keys=True),
                                     value=0.25, error=0.01, count=10))
    plotting.ensemble_pm(store, e, None, tmp_path / "pm.png")
    axes = [a for a in figures[0].axes if a.get_visible()]
    assert [a.get_title() for a in axes] == ["N = 12", "N = 24"]
    assert all(len(a.get_legend().get_texts()) == 4 for a in axes)
    assert "m < 0" in axes[0].get_ylabel() and "fraction of the jammed packings" in axes[0].get_ylabel()
    assert "friction coefficient" in axes[1].get_xlabel()
    plotting.ensemble_pm(store, e, None, tmp_path / "pm24.png", n=24)
    assert [a.get_title() for a in figures[1].axes] == ["N = 24"]
    with pytest.raises(ValueError, match="N in"):
        plotting.ensemble_pm(store, e, None, tmp_path / "x.png", n=30)


@pytest.mark.parametrize("subjects, quantity", [(["jamming"], r"\phi_J"),
                                                (["mu_min/lp", "mu_min/socp"], r"\mu_{\min}")])
def test_tradeoff_error_axis_names_its_quantity(tmp_path, figures, subjects, quantity):
    store = Store(f"sqlite:///{tmp_path / 'p.db'}")
    e, _ = _experiment(store, "t", kind="stability")
    with store.transaction() as s:
        for k, subject in enumerate(subjects):
            s.add(BenchmarkRow(experiment_id=e.id, subject=subject, setting={"label": f"s{k}"}, seconds=0.1 * (k + 1),
                               error=1e-3 * k, info={}))
    plotting.tradeoff(store, e, None, tmp_path / "t.png")
    ax = figures[0].axes[0]
    assert quantity in ax.get_ylabel() and "reference" in ax.get_ylabel()
    assert ax.get_xlabel() == "seconds per packing"


def test_many_lines_get_distinct_styles():
    styles = [tuple(sorted(plotting_families.line_style(k).items())) for k in range(40)]
    assert len(set(styles)) == 40


def test_same_curve_is_told_apart_from_a_different_one():
    x, y = [0.70, 0.75, 0.77], [-27.0, -26.0, -25.6]
    assert plotting_families._same_curve((x, y), (list(x), list(y)))
    assert not plotting_families._same_curve((x, y), ([0.71, 0.75, 0.77], y))


def test_m_colour_bar_names_every_order():
    fig, ax = plotting.figure()
    bar = plotting._m_colorbar(fig, ax, 15)
    assert list(bar.get_ticks()) == list(range(15)) and bar.ax.get_ylabel() == "saddle order m"
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_trade_off_minor_ticks_label_only_two_and_five():
    assert [plotting._two_five_label(x) for x in (0.02, 0.03, 0.05, 0.07, 2.0, 5e-4)] == \
        ["0.02", "", "0.05", "", "2", "0.0005"]
