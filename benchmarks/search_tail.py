"""Where the tail of a jamming ensemble's cost lies: packings with many relaxations.

    .venv/bin/python benchmarks/search_tail.py --db sqlite:///paper.db cs_n30 cs_n64 cs_n128
        [--mu-min 0.2] [--cycles 1000]

Per (ensemble, mu) from the stored packings (their ``meta``: ``cycles``, the
relaxations of the compress/decompress search, and ``minimizer_steps``, its
FIRE steps): packings, FIRE steps per packing, the packings that took more
than ``--cycles`` relaxations, their share of all the steps, and the most
relaxations of one packing.  Counts, not times: they do not depend on the
load of the machine.  docs/performance.md, 'The regrowth lattice'.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import framework  # noqa: E402


def tail_rows(store, names: list[str], mu_min: float, cycles: int) -> list[tuple]:
    out = []
    for name in names:
        exp = store.find_experiment(name)
        if exp is None:
            raise SystemExit(f"search_tail: no experiment {name!r} in the database")
        _, rows = store.sql("select mu, meta from packings where experiment_id = :e and mu >= :m",
                            {"e": exp.id, "m": mu_min})
        per_mu: dict[float, list[tuple[int, int]]] = {}
        for mu, meta in rows:
            m = json.loads(meta)
            per_mu.setdefault(float(mu), []).append((int(m.get("cycles", 0)), int(m.get("minimizer_steps", 0))))
        for mu in sorted(per_mu):
            cs = per_mu[mu]
            steps = sum(s for _, s in cs)
            long = [(c, s) for c, s in cs if c > cycles]
            out.append((name, mu, len(cs), steps / len(cs), len(long),
                        sum(s for _, s in long) / steps if steps else 0.0, max(c for c, _ in cs)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", required=True)
    ap.add_argument("names", nargs="+", help="jamming_ensemble experiments")
    ap.add_argument("--mu-min", type=float, default=0.2)
    ap.add_argument("--cycles", type=int, default=1000)
    args = ap.parse_args(argv)
    store = framework.open(args.db).store
    print(f"| ensemble | mu | packings | FIRE steps per packing | packings with > {args.cycles} relaxations | "
          "their share of the steps | most relaxations |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for name, mu, n, steps, n_long, share, most in tail_rows(store, args.names, args.mu_min, args.cycles):
        print(f"| {name} | {mu:g} | {n} | {steps:,.0f} | {n_long} | {share:.2f} | {most:,} |")


if __name__ == "__main__":
    main()
