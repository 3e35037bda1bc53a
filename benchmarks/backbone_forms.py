"""Which distribution of the backbone size N' describes the larger ensembles:
log L of each target ensemble's measured N' under

* Binomial(N, 1 - r(mu)), r measured on the small-N ensemble (the form
  ``z_prediction``'s ``rattler_fraction`` input uses);
* a discretised normal with that mean and variance D(mu) N r (1 - r), D the
  small-N dispersion index Var N' / (N r (1 - r));
* for reference, the two shapes at the target's own mean (and variance).

    .venv/bin/python benchmarks/backbone_forms.py --db sqlite:////work/data/fig4.db \\
        [--fitted cs_n30:30] [--targets cs_n64:64 cs_n128:128]

Reads the ``packings`` table only (status ``jammed``); prints one row per mu
and a markdown summary per target.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.stats import binom, norm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.physics.histograms import backbone_summary, interpolate_in_log_mu  # noqa: E402
from framework.kinds.probability import EnsembleRef, ensemble_samples  # noqa: E402
from framework.store import Store  # noqa: E402


def normal_pmf(n: int, mean: float, var: float) -> np.ndarray:
    k = np.arange(n + 1)
    sd = np.sqrt(max(var, 1e-12))
    p = norm.cdf(k + 0.5, mean, sd) - norm.cdf(k - 0.5, mean, sd)
    return p / p.sum()


def forms(n, r_small, d_small, r_own, var_own):
    k = np.arange(n + 1)
    return [binom.pmf(k, n, 1 - r_small), normal_pmf(n, n * (1 - r_small), d_small * n * r_small * (1 - r_small)),
            binom.pmf(k, n, 1 - r_own), normal_pmf(n, n * (1 - r_own), max(var_own, 0.25))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--fitted", default="cs_n30:30")
    ap.add_argument("--targets", nargs="+", default=["cs_n64:64", "cs_n128:128"])
    args = ap.parse_args(argv)
    store = Store(args.db)

    def load(spec):
        name, n = spec.split(":")
        mu, _, _, n_prime = ensemble_samples(store, EnsembleRef(experiment=name, n=int(n)))
        return int(n), mu, n_prime

    n0, mu0, np0 = load(args.fitted)
    small = backbone_summary(mu0, np0, n0)
    names = ["Binomial(N, 1 - r_small)", "normal(r_small, D_small)", "Binomial(N, 1 - r_own)",
             "normal(own mean, own var)"]
    table = []
    for spec in args.targets:
        n, mu, n_prime = load(spec)
        own = backbone_summary(mu, n_prime, n)
        r_small = interpolate_in_log_mu(small["mu"], small["rattler_fraction"], own["mu"])
        d_small = interpolate_in_log_mu(small["mu"], small["dispersion_index"], own["mu"])
        total = np.zeros(4)
        print(f"{spec}: mu, packings, <N'>, N (1 - r_small), Var N', D; log L per packing: " + ", ".join(names))
        for i, x in enumerate(own["mu"]):
            k = n_prime[mu == x]
            pmfs = forms(n, r_small[i], d_small[i], own["rattler_fraction"][i], own["var_n_prime"][i])
            ll = np.array([np.sum(np.log(np.maximum(p[k], 1e-300))) for p in pmfs])
            total += ll
            print(f"  {x:9.3g} {k.size:5d} {own['mean_n_prime'][i]:8.3f} {n * (1 - r_small[i]):8.3f} "
                  f"{own['var_n_prime'][i]:7.3f} {own['dispersion_index'][i]:6.3f}  "
                  + " ".join(f"{v / k.size:8.4f}" for v in ll))
        dev = float(np.max(np.abs(np.array(own["mean_n_prime"]) - n * (1 - r_small))))
        table.append((n, mu.size, total, dev, min(own["dispersion_index"]), max(own["dispersion_index"])))
    print(f"\n| N | packings | " + " | ".join(f"log L: {x}" for x in names)
          + f" | max abs(<N'> - N (1 - r_small)) | D measured |")
    print("|---" * 8 + "|")
    for n, k, tot, dev, dlo, dhi in table:
        print(f"| {n} | {k} | " + " | ".join(f"{v:.1f}" for v in tot) + f" | {dev:.2f} | {dlo:.2f}–{dhi:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
