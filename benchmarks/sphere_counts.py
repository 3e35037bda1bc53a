"""How frictional sphere packings sit against the 3D counting: per mu, the
contact number relative to the frictional count, the free spins, and the
share of packings outside the power-series model's 0..N' - 2.

In 3D a backbone sphere with exactly two contacts spins freely about the
chord through its contact points, so each such sphere removes one torque
equation from the balance system: with s free spins the fewest contacts
that carry a self-stress are N_c^f = ceil((6N' - 2 - s)/3) = 2N' - floor((s + 2)/3)
(docs/dimension.md), and m_max = N_c^0 - N_c^f grows past N' - 2.  The
power-series model counts m on N' with the s = 0 range, so a packing with
N_c < 2N' lies above its m_max and is left out of a fit (``above_m_max``);
its z = 2 N_c / N' < 4 is what pulls the measured <z(mu -> inf)> below 4.

    .venv/bin/python benchmarks/sphere_counts.py --db sqlite:////work/data/spheres/spheres.db \\
        sph_qs_n32 sph_qs_n64 sph_qs_n128

Rebuilds each stored packing (arrays bit for bit), recounts its backbone
with the law's frictional threshold (2 contacts for Cundall-Strack spheres),
checks the stored N', N_c and m, and checks N_c >= N_c^f(N', s) for every
packing (a jammed frictional packing carries a self-stress).  Prints a
markdown table per ensemble.
"""
from __future__ import annotations

import collections
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.physics.packing import ContactNetwork  # noqa: E402
from ensemble_table import print_tables  # noqa: E402  (benchmarks/)
from framework.store import PackingRow, Store, row_packing  # noqa: E402


def counts(store: Store, name: str, min_contacts: int = 2):
    exp = store.find_experiment(name)
    if exp is None:
        raise SystemExit(f"no experiment {name!r} in the database")
    if (exp.config or {}).get("d", 2) != 3:
        raise SystemExit(f"{name!r} holds disks; this table is about spheres")
    with store.sessions() as s:
        rows = s.query(PackingRow).filter(PackingRow.experiment_id == exp.id, PackingRow.status == "jammed").all()
        out = collections.defaultdict(list)
        for r in rows:
            net = ContactNetwork.from_packing(row_packing(r), min_contacts)
            assert (net.n_prime, net.n_contacts, net.saddle_order) == (r.n_prime, r.n_contacts, r.saddle_order), \
                f"{name} packing {r.id}: recount differs from the stored row"
            assert net.n_contacts >= net.frictional_isostatic_contacts, f"{name} packing {r.id}: below N_c^f"
            out[(r.n, r.mu)].append((net.n_prime, net.n_contacts, net.free_spins, net.saddle_order, net.z))
    return out


def table(name: str, per: dict) -> str:
    lines = [f"### {name}", "",
             "| N | mu | packings | <z> | N_c - 2N' (count) | with free spins | <s> | m > N' - 2 | <z> of m <= N' - 2 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for (n, mu), items in sorted(per.items()):
        a = np.array(items, dtype=float)
        n_prime, n_c, spins, m, z = a.T
        excess = collections.Counter((n_c - 2 * n_prime).astype(int).tolist())
        inside = m <= n_prime - 2
        lines.append(f"| {n} | {mu:g} | {len(items)} | {z.mean():.3f} | "
                     + ", ".join(f"{k:+d}: {v}" for k, v in sorted(excess.items()))
                     + f" | {np.mean(spins > 0):.2f} | {spins.mean():.2f} | {np.mean(~inside):.2f} | "
                     + (f"{z[inside].mean():.3f}" if inside.any() else "-") + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    return print_tables(lambda store, name: table(name, counts(store, name)), __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
