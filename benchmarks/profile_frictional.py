"""Where the FIRE steps of a frictional packing go (issue 15, docs/performance.md).

The compress/decompress protocol of ``plugins/enumerators/jamming.py:
jam_frictional`` is replayed here relaxation by relaxation from Python (the
same relax kernel, the same decisions, the same arithmetic: the script checks
that its final positions equal the enumerator's bit for bit), so that every
relaxation's steps can be attributed to a phase:

* compress: relaxations before the first over-jammed state (phi_start up to
  jamming, one ``dphi`` at a time);
* search: the compress/decompress walk after it, except the last relaxation;
* final: the relaxation that ends in the window.

and to a class: relaxations ending below the floor (the state is compressed
next), above v_high (decompressed next), or in the window. ``long`` is the
share of steps spent in relaxations of more than 10,000 steps (the tail).

    .venv/bin/python benchmarks/profile_frictional.py [--n 30] [--trials 100]
        [--mu 1e-4 0.0121 0.0825 1.47 10] [--compress-floor 1e-9] [--regrow-factor 2 1.5] [--seed 777]

Steps are counts, not times, so they do not depend on the load of the
machine; the seconds are CPU seconds of this process (one core).
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.interfaces import EnumerationTask  # noqa: E402
from framework.jit import bind  # noqa: E402
from framework.physics.packing import bidisperse_diameters, box_for_fraction  # noqa: E402
from plugins.contact_laws.cundall_strack import CundallStrack  # noqa: E402
from plugins.enumerators.jamming import Jamming, disk_fraction, initial_state, next_step, rescale  # noqa: E402
from plugins.minimizers.fire import Fire, fire_relax_rot  # noqa: E402

LONG = 10_000


def replay(n, mu, trials, seed, compress_floor=None, regrow_factor=2.0):
    """Per trial: CPU seconds, steps per phase, steps per class, long-relaxation
    steps, cycles, final positions."""
    law = CundallStrack({"mu": mu})
    diam = bidisperse_diameters(n)
    fk, lp = law.force_kernel(n, box_for_fraction(diam, 0.95), diam)
    _, mp = Fire().kernel(law)
    relax = bind(fire_relax_rot, fk)
    p = Jamming({"compress_floor": compress_floor, "regrow_factor": regrow_factor}).params
    out = []
    for ss in np.random.SeedSequence(seed).spawn(trials):
        pos, box = initial_state(n, diam, p.phi_start, np.random.default_rng(ss))
        theta, state = np.zeros(n), law.new_state(n)
        phi, dphi, direction, same = disk_fraction(diam, box), p.dphi, 1.0, 0
        floor = p.floor
        phase = dict(compress=0, search=0, final=0)
        klass = dict(below=0, above=0, window=0)
        long_steps, turned, status = 0, False, "max_cycles"
        t0 = time.process_time()
        for cycle in range(p.max_cycles):
            e, fmax, steps, code = relax(pos, theta, diam, box, lp, state, mp, floor)
            v = e / n
            long_steps += steps if steps > LONG else 0
            if code == 0 and p.v_low < v < p.v_high:
                phase["final"] += steps
                klass["window"] += steps
                status = "jammed"
                break
            phase["search" if turned else "compress"] += steps
            if (code == 2 and v <= p.v_high) or code == 3:
                # the trial fails as the enumerator's does (minimizer_not_converged or
                # capacity_exceeded); its steps and seconds still count
                klass["below" if v <= p.v_low else "above"] += steps
                status = "failed"
                break
            klass["below" if (code == 1 or v <= p.v_low) else "above"] += steps
            direction, dphi, same = next_step(v if code != 1 else 0.0, p.v_low, direction, dphi, p.dphi, same,
                                              p.regrow, p.regrow_factor)
            if direction < 0.0:
                turned, floor = True, p.v_low
            if dphi < p.dphi_min:
                status = "failed"
                break
            phi = rescale(pos, box, phi, phi + direction * dphi)
        out.append(dict(seconds=time.process_time() - t0, cycles=cycle + 1, long=long_steps, pos=pos.copy(),
                        status=status, **phase, **klass))
    return out


def check_against_enumerator(n, mu, seed, compress_floor, rows, count=3, regrow_factor=2.0):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}),
                           minimizer=Fire(), seed=seed, count=count)
    params = {"compress_floor": compress_floor, "regrow_factor": regrow_factor}
    for row, packing in zip(rows, Jamming(params).generate(task)):
        box = packing.box
        if not np.array_equal(np.mod(row["pos"], box), packing.positions):
            raise AssertionError(f"replay differs from the enumerator at mu = {mu}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--mu", type=float, nargs="+", default=[1e-4, 0.0121, 0.0825, 1.47, 10.0])
    ap.add_argument("--compress-floor", nargs="+", default=["None"],
                    help="protocols to profile (None: the default, v_low)")
    ap.add_argument("--regrow-factor", type=float, nargs="+", default=[2.0],
                    help="growth factors of the step after `regrow` same-direction relaxations (2: the default)")
    ap.add_argument("--seed", type=int, default=777)
    args = ap.parse_args(argv)
    floors = [None if f == "None" else float(f) for f in args.compress_floor]
    replay(args.n, args.mu[0], 1, args.seed)    # compile
    print(f"N = {args.n}, {args.trials} trials per mu, seed {args.seed}; steps are means per packing\n")
    print("| mu | compress_floor | regrow_factor | s mean | s median | s p99 | s max | steps | compress | search | "
          "final | below floor | above v_high | long (>1e4) | cycles | cycles max | failed |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for mu in args.mu:
        for floor, factor in [(f, g) for f in floors for g in args.regrow_factor]:
            rows = replay(args.n, mu, args.trials, args.seed, floor, factor)
            check_against_enumerator(args.n, mu, args.seed, floor, rows, regrow_factor=factor)
            sec = np.array([r["seconds"] for r in rows])
            total = np.array([r["compress"] + r["search"] + r["final"] for r in rows], dtype=float)
            share = {k: sum(r[k] for r in rows) / total.sum() for k in ("compress", "search", "final", "below",
                                                                          "above", "long")}
            cycles = [r["cycles"] for r in rows]
            print(f"| {mu:g} | {floor if floor is not None else '-'} | {factor:g} | {sec.mean():.4f} | {np.median(sec):.4f} | "
                  f"{np.quantile(sec, 0.99):.4f} | {sec.max():.2f} | {total.mean():.0f} | {share['compress']:.2f} | "
                  f"{share['search']:.2f} | {share['final']:.2f} | {share['below']:.2f} | {share['above']:.2f} | "
                  f"{share['long']:.2f} | {np.mean(cycles):.0f} | {max(cycles)} | "
                  f"{sum(r['status'] != 'jammed' for r in rows)} |", flush=True)


if __name__ == "__main__":
    main()
