"""The markdown tables of docs/probability.md and docs/spheres.md from a
result database: the fits (delta, log L, chi2/dof, p, packings left out),
delta and chi-square per mu, and the <z> residuals of a z_prediction.

    .venv/bin/python benchmarks/fit_tables.py --db sqlite:////work/data/paper/paper.db \\
        --prediction fig4_z_prediction
    .venv/bin/python benchmarks/fit_tables.py --db sqlite:////work/data/spheres/spheres.db \\
        --prediction sph_z_prediction

The fits are those the z_prediction names, in its order.  Reads the store
only (``Store(url, create=False)``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.kinds.probability import stored_fit  # noqa: E402
from framework.store import Store  # noqa: E402


def fit_table(store: Store, fits: list[str]) -> str:
    lines = ["| fit | c_m | counting | d | delta | log L | chi2/dof | p | packings used | above m_max | hyperstatic |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in fits:
        row = stored_fit(store, name)
        info, params = row.info or {}, row.model_params or {}
        out = (info.get("outside_model") or {})
        p = info.get("chi2_p_value")
        delta = row.fitted.get("delta", params.get("delta"))
        err = (row.errors or {}).get("delta")
        lines.append(f"| `{name}` | {params.get('c_m')} | {params.get('counting')} | {info.get('d', 2)} | "
                     + (f"{delta:.4f} ± {err:.4f}" if err is not None else f"{delta:.4f} (fixed)")
                     + f" | {row.log_likelihood:.1f} | {row.chi2:.0f}/{row.dof} = {row.chi2 / row.dof:.2f} | "
                     + (f"{p:.1e}" if p is not None else "-")
                     + f" | {info.get('packings_used')} | {out.get('above_m_max', 0)} | {out.get('hyperstatic', 0)} |")
    return "\n".join(lines)


def per_mu_table(store: Store, fits: list[str]) -> str:
    rows = {name: {d["mu"]: d for d in (stored_fit(store, name).info or {}).get("per_mu", [])} for name in fits}
    first = stored_fit(store, fits[0]).info or {}
    outside = {d["mu"]: d for d in (first.get("outside_model") or {}).get("per_mu", [])}
    head = "| mu | packings | hyperstatic | " + " | ".join(f"delta(mu), chi2: {f}" for f in fits) + " |"
    lines = [head, "|" + "---|" * (3 + len(fits))]
    for mu in sorted(outside):
        cells = []
        for f in fits:
            d = rows[f].get(mu)
            if d is None or d["delta"] is None:
                cells.append("-")
            else:
                cells.append(f"{d['delta']:.3f} ± {d['delta_error']:.3f}, {d['chi2'] or 0:.0f}")
        o = outside[mu]
        lines.append(f"| {mu:g} | {o['packings']} | {o['hyperstatic']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def residual_table(store: Store, prediction: str) -> str:
    exp = store.find_experiment(prediction)
    if exp is None or exp.kind != "z_prediction":
        raise SystemExit(f"no z_prediction named {prediction!r}")
    lines = ["| fit | N | N' input | mean abs residual | max abs residual | within 2 SE |",
             "|---|---|---|---|---|---|"]
    order = {f: k for k, f in enumerate(exp.config["fits"])}
    keys = [k for k in exp.summary if k != "figures"]

    def sort_key(k):
        parts = k.split("/")
        return int(parts[1].split("=")[1]), order.get(parts[0], 99), parts[2] if len(parts) > 2 else ""

    for k in sorted(keys, key=sort_key):
        v = exp.summary[k]
        parts = k.split("/")
        kind = parts[2] if len(parts) > 2 else "none"
        within = round(v["within_2se"] * v["points"])
        lines.append(f"| `{parts[0]}` | {parts[1].split('=')[1]} | {kind} | {v['mean_abs_residual']:.4f} | "
                     f"{v['max_abs_residual']:.4f} | {within}/{v['points']} = {100 * v['within_2se']:.0f} % |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--prediction", required=True, help="a stored z_prediction experiment")
    args = ap.parse_args(argv)
    store = Store(args.db, create=False)
    exp = store.find_experiment(args.prediction)
    if exp is None:
        raise SystemExit(f"no experiment {args.prediction!r} in {args.db}")
    fits = list(exp.config["fits"])
    print(fit_table(store, fits), "", per_mu_table(store, fits), "", residual_table(store, args.prediction), sep="\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
