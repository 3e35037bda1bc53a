"""What the cheaper models a scene allows save (docs/architecture.md, 'Model
only what a scene requires'), each beside the full model in one run.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_scene_models.py [--trials 20]

1. Friction zero: ``CundallStrack.uses()`` hands mu = 0 to the frictionless
   law (translations only, no history, the frictionless protocol). Beside
   it, mu = 1e-12 runs the full frictional model (rotations, tangential
   history, the frictional protocol with its step regrowth) on the same
   seeds. Seconds per N = 30 packing, CPU.
2. Pair search: linked cells against all pairs for the frictionless force
   kernel at N = 1024 (phi = 0.85), microseconds per force evaluation; the
   law picks cells from N = 64 on (tests/test_frictionless.py checks that
   both give the same forces).
3. Periodic images: ``find_contacts`` looks at the 3^d images only when the
   cell is smaller than twice the largest contact distance; beside it, the
   same search forced over all 9 images on an N = 128 packing.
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

import framework.physics.packing as packing_mod  # noqa: E402
from framework.interfaces import EnumerationTask  # noqa: E402
from framework.physics.packing import bidisperse_diameters, box_for_fraction, find_contacts  # noqa: E402
from plugins.contact_laws.cundall_strack import CundallStrack  # noqa: E402
from plugins.contact_laws.frictionless import Frictionless  # noqa: E402
from plugins.enumerators.jamming import Jamming  # noqa: E402
from plugins.minimizers.fire import Fire  # noqa: E402


def per_packing(law, n, trials, seed=11):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=law, minimizer=Fire(), seed=seed, count=trials)
    list(Jamming().generate(EnumerationTask(n=n, diameters=task.diameters, law=law, minimizer=Fire(), seed=1,
                                            count=1)))        # compile / load
    t = time.process_time()
    out = list(Jamming().generate(task))
    return (time.process_time() - t) / trials, out


def kernel_us(law, n, phi, calls=200):
    d = bidisperse_diameters(n)
    box = box_for_fraction(d, phi)
    pos = np.random.default_rng(0).random((n, 2)) * box
    fk, lp = law.force_kernel(n, box, d)
    F = np.zeros_like(pos)
    fk(pos, d, box, lp, F)
    t = time.process_time()
    for _ in range(calls):
        fk(pos, d, box, lp, F)
    return (time.process_time() - t) / calls * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=20)
    args = ap.parse_args(argv)
    print("| scene | cheaper model | full model | full / cheaper |")
    print("|---|---:|---:|---:|")
    s0, a = per_packing(CundallStrack({"mu": 0.0}), 30, args.trials)
    s1, b = per_packing(CundallStrack({"mu": 1e-12}), 30, args.trials)
    same = sum(abs(x.phi - y.phi) < 1e-9 for x, y in zip(a, b))
    print(f"| N = 30, mu = 0: frictionless law vs the frictional model at mu = 1e-12 (s / packing) | {s0:.4f} | "
          f"{s1:.4f} | {s1 / s0:.1f} |")
    cells = kernel_us(Frictionless({"neighbor": "cells"}), 1024, 0.85)
    allp = kernel_us(Frictionless({"neighbor": "all_pairs"}), 1024, 0.85)
    print(f"| N = 1024 force evaluation: linked cells vs all pairs (us) | {cells:.0f} | {allp:.0f} | {allp / cells:.1f} |")
    d = bidisperse_diameters(128)
    box = box_for_fraction(d, 0.84)
    pos = np.random.default_rng(1).random((128, 2)) * box
    t = time.process_time()
    for _ in range(50):
        ref = find_contacts(pos, d, box)
    few = (time.process_time() - t) / 50
    t = time.process_time()
    for _ in range(50):
        full = _all_images(pos, d, box)
    many = (time.process_time() - t) / 50
    assert sorted(map(tuple, np.concatenate([ref[0], ref[1]], 1).tolist())) == \
        sorted(map(tuple, np.concatenate([full[0], full[1]], 1).tolist()))
    print(f"| N = 128 contacts: minimum image only vs all 9 images (ms) | {few * 1e3:.2f} | {many * 1e3:.2f} | "
          f"{many / few:.1f} |")
    print(f"\n(mu = 1e-12 and mu = 0 gave the same phi_J to 1e-9 for {same} of {args.trials} seeds)")


def _all_images(pos, d, box):
    """find_contacts' search over all 3^2 images, whatever the cell size."""
    i, j = np.triu_indices(len(pos), k=1)
    dr = pos[j] - pos[i]
    dr = dr - box * np.round(dr / box)
    s = 0.5 * (d[i] + d[j])
    pairs, shifts = [], []
    for sh in packing_mod.image_shifts(2):
        b = dr + sh * box
        hit = np.sqrt(np.einsum("kd,kd->k", b, b)) < s
        pairs.append(np.stack([i[hit], j[hit]], 1))
        shifts.append(np.broadcast_to(sh, (int(hit.sum()), 2)))
    return np.concatenate(pairs), np.concatenate(shifts)


if __name__ == "__main__":
    main()
