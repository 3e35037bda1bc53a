"""The table of a stored ``tradeoff`` experiment, as docs/tradeoffs.md shows it.

    .venv/bin/python benchmarks/tradeoff_table.py --db sqlite:///families.db tradeoff_chain \
        [--subjects cs.packings.phi_J cs.z_mean ...]

One row per setting: its CPU seconds (work units, compilation excluded) and,
per subject, the largest |bias| against the reference over the subject's
parameters with the statistical error at that parameter (``bias (+-stat)``);
for partner comparisons the mean |difference| over partners. Markdown on
stdout.
"""
from __future__ import annotations

import argparse
import math
from collections import defaultdict

import framework

PAIRED = ("packings.phi_J", "packings.N_c", "mu_min.relative")
FRACTIONS = ("packings.same_m", "packings.same_packing")


def cell(subject: str, rows) -> str:
    if not rows:
        return "–"
    tail = subject.split(".", 1)[1]
    r = max(rows, key=lambda r: abs(r["bias"]) if math.isfinite(r["bias"]) else -1)
    if tail in FRACTIONS:
        return f"{r['mean_abs']:.2f}"
    if tail in PAIRED:
        if "mean_abs" not in r:
            return f"{r.get('finite_mismatch', 0)} inf mismatches"
        extra = f", {r['finite_mismatch']} inf" if r.get("finite_mismatch") else ""
        return f"{r['mean_abs']:.2g}{extra}"
    if tail.startswith("V_m"):
        return f"{abs(r['bias']):.2g}"
    return f"{r['bias']:+.2g} (±{r['stat_error']:.1g})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment")
    ap.add_argument("--db", default=None)
    ap.add_argument("--subjects", nargs="+", default=None)
    args = ap.parse_args(argv)
    db = framework.open(args.db)
    df = db.sql("SELECT b.subject, b.setting, b.seconds, b.error, b.info FROM benchmarks b "
                "JOIN experiments e ON e.id = b.experiment_id WHERE e.name = :n", {"n": args.experiment})
    by = defaultdict(lambda: defaultdict(list))
    labels, defaults = {}, set()
    stage_seconds = defaultdict(dict)
    for _, row in df.iterrows():
        st, info = row["setting"], row["info"]
        k = st["k"]
        labels[k] = st["label"]
        if st.get("default"):
            defaults.add(k)
        by[row["subject"]][k].append(info)
        stage_seconds[k][row["subject"].split(".", 1)[0]] = row["seconds"]
    stages = sorted({st for per in stage_seconds.values() for st in per}, key=lambda st: min(
        i for i, s in enumerate(df["subject"]) if s.split(".", 1)[0] == st))
    subjects = args.subjects or sorted(by)
    print("| setting | " + " | ".join(f"CPU s {st}" for st in stages) + " | " + " | ".join(subjects) + " |")
    print("|---|" + "---:|" * len(stages) + "---|" * len(subjects))
    for k in sorted(labels):
        name = labels[k] + (" **(default)**" if k in defaults else "")
        secs = " | ".join(f"{stage_seconds[k].get(st, float('nan')):.3g}" for st in stages)
        print(f"| {name} | {secs} | " + " | ".join(cell(s, by[s].get(k, [])) for s in subjects) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
