"""monte_carlo against the exact lp, by budget, on Cundall-Strack packings at
jamming onset: N = 30 and 128 read from a result database, N = 1024 made
here with the repo's jamming enumerator (a few, cached as .npz).

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/mc_vs_lp.py \\
        [--db /work/data/fig4.db] [--sets cs_n30:1.47:40 cs_n30:0.0825:40 ...] \\
        [--budgets 5000x4 25000x4 100000x4 ...] [--make N:MU:SEEDS] [--cache DIR] [--inf-check 50]

A set ``NAME:MU:COUNT`` is the first COUNT jammed packings (by id) of
experiment NAME at friction MU in the database; ``npz:N:MU[:COUNT or FROM-TO]``
reads the cached ``cs_n{N}_mu{MU}_s*.npz`` in ``--cache`` (sorted by name; made
by ``--make N:MU:1,2,3``:
the jamming enumerator with Cundall-Strack, FIRE, phi_start 0.75 to skip the
dilute compression, the V/N window 1e-16..2e-16 of the ensembles).
Networks are built from positions, diameters and box with the frictional
rattler threshold (2 contacts), as the ``stability`` kind does.

A budget ``MOVESxRESTARTS`` is ``n_moves`` per restart and ``restarts``; the
phase-1 walk (at most ``feasibility_moves``, stopping when every f_n >= 1e-4)
comes on top.  Per set and budget it prints: the relative error
``(mu_mc - mu_lp) / mu_lp`` (median, 95th percentile, max), the share of
packings within 1 % of lp, the number of inf results where lp is finite,
the count of lp fallbacks, and mean seconds: lp, the QR (start and null
space, computed once per packing and reused across budgets) and monte_carlo
without the QR.  Every
monte_carlo value is also checked not to be below lp's proven lower end
(an error, printed, if it ever is).  One process, one core.

``--inf-check K`` instead runs the default monte_carlo on K packings per mu
of every mu in [1e-3, 10] of ``cs_n30`` and counts inf results where lp is
finite (the issue's "must be 0"), with the error against lp.  Results are in
docs/stability.md ("monte_carlo against lp by budget").
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import glob
import math
import sqlite3
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from framework.physics.packing import ContactNetwork, Packing, bidisperse_diameters  # noqa: E402
from framework.store import decode_array  # noqa: E402
import plugins.stability.monte_carlo as mc_module  # noqa: E402
from plugins.stability.lp import LPEstimator  # noqa: E402
from plugins.stability.monte_carlo import MonteCarloEstimator  # noqa: E402

_BASES: dict = {}
_QR_SECONDS = [0.0]   # spent on cache misses, subtracted from the seconds of the call
_qr = mc_module.start_and_null_space


def _cached_qr(aug, rhs, target):
    """The start and null-space basis once per packing (the same matrix at
    every budget): at N = 1024 the QR costs 4-8 s, the search at small
    budgets little more.  ``mc s`` is the rest (the QR subtracted where it ran);
    ``basis s`` is the QR alone."""
    key = (aug.shape, hash(aug.tobytes()), hash(rhs.tobytes()), hash(target.tobytes()))
    if key not in _BASES:
        t = time.perf_counter()
        _BASES[key] = (_qr(aug, rhs, target), time.perf_counter() - t)
        _QR_SECONDS[0] += _BASES[key][1]
    f0, bt = _BASES[key][0]
    return f0.copy(), bt.copy()


mc_module.start_and_null_space = _cached_qr

FRICTIONAL_MIN_CONTACTS = 2
BUDGETS = ("5000x4", "25000x4", "100000x4", "250000x4")


def stored(db: str, name: str, mu: float, count: int | None):
    """[(label, network)] of the first ``count`` jammed packings of ``name`` at ``mu``
    (read-only SQLite, no ORM: the arrays are decoded with the store's own codec)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    sql = ("SELECT p.id, p.positions, p.diameters, p.box FROM packings p JOIN experiments e "
           "ON e.id = p.experiment_id WHERE e.name = ? AND p.status = 'jammed' AND abs(p.mu - ?) < 1e-9 "
           "ORDER BY p.id")
    args: tuple = (name, mu)
    if count is not None:
        sql += " LIMIT ?"
        args += (count,)
    rows = con.execute(sql, args).fetchall()
    con.close()
    return [(f"id {r[0]}", ContactNetwork.from_packing(
        Packing(decode_array(r[1]), decode_array(r[2]), decode_array(r[3])), FRICTIONAL_MIN_CONTACTS))
        for r in rows]


def cached(cache: str, n: int, mu: float):
    out = []
    for path in sorted(glob.glob(os.path.join(cache, f"cs_n{n}_mu{mu:g}_s*.npz"))):
        z = np.load(path)
        if str(z["status"]) != "jammed":
            continue
        out.append((Path(path).stem, ContactNetwork.from_packing(
            Packing(z["positions"], z["diameters"], z["box"]), FRICTIONAL_MIN_CONTACTS)))
    return out


def make(cache: str, n: int, mu: float, seeds: list[int]):
    """Cundall-Strack packings at onset by the repo's jamming enumerator, cached."""
    from framework.interfaces import EnumerationTask
    from plugins.contact_laws.cundall_strack import CundallStrack
    from plugins.enumerators.jamming import Jamming
    from plugins.minimizers.fire import Fire

    os.makedirs(cache, exist_ok=True)
    for seed in seeds:
        path = os.path.join(cache, f"cs_n{n}_mu{mu:g}_s{seed}.npz")
        if os.path.exists(path):
            continue
        task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}),
                               minimizer=Fire(), seed=seed, count=1)
        t = time.perf_counter()
        p = next(Jamming({"phi_start": 0.75}).generate(task))
        sec = time.perf_counter() - t
        np.savez(path, positions=p.positions, diameters=p.diameters, box=p.box, mu=mu,
                 status=p.meta["status"], seconds=sec)
        print(f"made {path}: {p.meta['status']}, {sec:.0f} s", flush=True)


def parse_budget(b: str) -> tuple[int, int]:
    moves, _, restarts = b.partition("x")
    return int(float(moves)), int(restarts or 1)


def relative_error(mu: float, ref: float) -> float:
    if ref == 0.0:
        return 0.0 if mu == 0.0 else math.inf
    return (mu - ref) / ref


def run_set(label: str, nets, budgets, seed: int):
    refs = []
    for _, net in nets:
        r = LPEstimator().mu_min(net)
        refs.append(r)
    lp_s = float(np.mean([r.seconds for r in refs]))
    n_bases = len(_BASES)
    dims = []
    rows = []
    for b in budgets:
        moves, restarts = parse_budget(b)
        est = MonteCarloEstimator({"n_moves": moves, "restarts": restarts, "seed": seed})
        errs, secs, n_inf, n_fb, below = [], [], 0, 0, 0
        for (name, net), ref in zip(nets, refs):
            spent = _QR_SECONDS[0]
            r = est.mu_min(net)
            if b == budgets[0]:
                dims.append(r.info.get("null_dim", 0))
            secs.append(r.seconds - (_QR_SECONDS[0] - spent))
            n_fb += r.status == "lp_fallback"
            if math.isinf(r.mu_min) and math.isfinite(ref.mu_min):
                n_inf += 1
            lower = ref.info.get("mu_lower", ref.mu_min)
            # a certificate is never below lp's proven lower end (1e-9: round-off of the ratios)
            if r.mu_min < lower * (1 - 1e-9) - 1e-12:
                below += 1
                print(f"  ERROR {label} {name}: monte_carlo {r.mu_min!r} below lp's lower end {lower!r}")
            errs.append(relative_error(r.mu_min, ref.mu_min))
        e = np.array(errs)
        rows.append((b, float(np.median(e)), float(np.quantile(e, 0.95)), float(np.max(e)),
                     float(np.mean(e <= 0.01)), n_inf, n_fb, below, float(np.mean(secs))))
    basis_s = float(np.mean([t for _, t in list(_BASES.values())[n_bases:]])) if len(_BASES) > n_bases else 0.0
    return lp_s, basis_s, rows, dims


def inf_check(db: str, per_mu: int, module=None):
    """The default monte_carlo (or ``module``'s estimator) on ``per_mu`` packings
    of every mu in [1e-3, 10] of ``cs_n30``: inf where lp is finite, and the
    error against lp (relative where lp > 0, absolute where lp = 0)."""
    est_cls = MonteCarloEstimator if module is None else module.MonteCarloEstimator
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    mus = [m for (m,) in con.execute(
        "SELECT DISTINCT p.mu FROM packings p JOIN experiments e ON e.id = p.experiment_id "
        "WHERE e.name = 'cs_n30' AND p.mu >= 1e-3 AND p.mu <= 10 ORDER BY p.mu")]
    con.close()
    total = n_inf = n_lp_finite = n_fb = n_zero = 0
    rel, abs_zero = [], [0.0]
    t0 = time.perf_counter()
    for mu in mus:
        for name, net in stored(db, "cs_n30", mu, per_mu):
            ref = LPEstimator().mu_min(net)
            r = est_cls().mu_min(net)
            total += 1
            n_fb += r.status == "lp_fallback"
            if math.isfinite(ref.mu_min):
                n_lp_finite += 1
                n_inf += math.isinf(r.mu_min)
                if ref.mu_min == 0.0:
                    n_zero += 1
                    abs_zero.append(r.mu_min)
                elif math.isfinite(r.mu_min):
                    rel.append(relative_error(r.mu_min, ref.mu_min))
        print(f"mu = {mu:g}: {total} packings so far, inf where lp finite: {n_inf}", flush=True)
    rel = np.array(rel)
    print(f"cs_n30, mu in {mus[0]:g}..{mus[-1]:g}: {total} packings, lp finite on {n_lp_finite} "
          f"({n_zero} with lp = 0: monte_carlo at most {max(abs_zero):.2g} there), monte_carlo inf on {n_inf}, "
          f"lp fallbacks {n_fb}; where lp > 0 and monte_carlo finite: within 1% on {np.mean(rel <= 0.01):.0%}, "
          f"median relative error {np.median(rel):.2g}, max {np.max(rel):.3g} (default budget); "
          f"{time.perf_counter() - t0:.0f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", default="/work/data/fig4.db")
    ap.add_argument("--cache", default="/tmp/mc_vs_lp")
    ap.add_argument("--sets", nargs="+", default=["cs_n30:1.47:40", "cs_n30:0.0825:40"])
    ap.add_argument("--budgets", nargs="+", default=list(BUDGETS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--make", nargs="*", default=[], help="N:MU:SEED,SEED,... packings to make and cache")
    ap.add_argument("--inf-check", type=int, default=0, help="packings per mu for the inf count")
    args = ap.parse_args(argv)
    for spec in args.make:
        n, mu, seeds = spec.split(":")
        make(args.cache, int(n), float(mu), [int(s) for s in seeds.split(",")])
    if args.inf_check:
        return inf_check(args.db, args.inf_check)
    MonteCarloEstimator({"n_moves": 10}).mu_min(stored(args.db, "cs_n30", 1.47, 1)[0][1])  # compile
    print("| set | null dim (median) | lp s | basis s | budget (moves x restarts) | median err | 95% err | "
          "max err | within 1% | inf | lp fallback | below lp | mc s (without the QR) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for spec in args.sets:
        kind, a, b, *count = spec.split(":")
        if kind == "npz":
            nets = cached(args.cache, int(a), float(b))
            if count:
                lo, _, hi = count[0].partition("-")
                nets = nets[int(lo):int(hi)] if hi else nets[:int(lo)]
        else:
            nets = stored(args.db, kind, float(a), int(b))
        if not nets:
            print(f"| {spec} | no packings |")
            continue
        label = f"{spec} ({len(nets)})"
        lp_s, basis_s, rows, dims = run_set(label, nets, args.budgets, args.seed)
        for b, med, q95, mx, ok, n_inf, n_fb, below, sec in rows:
            print(f"| {label} | {int(np.median(dims))} | {lp_s:.3f} | {basis_s:.2f} | {b} | {med:.2e} | {q95:.2e} | "
                  f"{mx:.2e} | {ok:.0%} | {n_inf} | {n_fb} | {below} | {sec:.3f} |", flush=True)
        _BASES.clear()


if __name__ == "__main__":
    main()
