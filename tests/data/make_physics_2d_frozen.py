"""Freeze the 2D outputs of framework/physics into physics_2d_frozen.npz.

Run once, from the repository root, on the code *before* the physics became
d-dimensional (commit 5eb7ac9 on main, ``framework/physics/`` as moved there):

    python tests/data/make_physics_2d_frozen.py

It builds three 2D packings with tests/packing_factory.py (an isostatic
jamming-onset packing, an overcompressed one (N = 30, phi = 0.88), and a 4-disk packing whose
small cell holds contacts through two images), and stores their inputs
together with what the old functions returned: contacts, rattler masks,
observables, balance matrices (frictional and frictionless), certificates,
friction ratios and repaired forces.  tests/test_packing_3d.py recomputes
every output from the stored inputs with the current code and asserts
``np.array_equal``: the 2D path must stay bit-identical.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from framework.physics import balance as B  # noqa: E402
from framework.physics import packing as P  # noqa: E402
from packing_factory import jammed_onset_packing, random_packing, relax  # noqa: E402


def small_cell_packing():
    """Four disks (1, 1, 1.4, 1.4) relaxed at phi = 0.92 in a cell of side
    2.25 < 2 max(s_ij): pairs touch through two images (the N = 4 case of
    find_contacts)."""
    rng = np.random.default_rng(7)
    d = P.bidisperse_diameters(4)
    box = P.box_for_fraction(d, 0.92)
    pos, energy = relax(rng.uniform(0, 1, (4, 2)) * box, d, box)
    return P.Packing(pos, d, box, energy=energy)


def outputs(p: P.Packing, rng) -> dict:
    out = {"positions": p.positions, "diameters": p.diameters, "box": p.box,
           "phi": np.float64(P.packing_fraction(p.diameters, p.box)),
           "box_for_085": P.box_for_fraction(p.diameters, 0.85)}
    pairs, shifts, branch, dist = P.find_contacts(p.positions, p.diameters, p.box)
    out.update(pairs=pairs, shifts=shifts, branch=branch, distances=dist)
    dm = P.distance_matrix(p.positions, p.box)
    out.update(dmat=dm, q2_all=np.float64(P.q2_invariant(dm)), spectrum_all=P.spectrum(dm))
    for mc in (2, 3):
        net, obs = P.observe(p, mc)
        out[f"alive_{mc}"] = net.alive
        out[f"obs_{mc}"] = np.array([obs.n, obs.n_prime, obs.n_contacts, obs.saddle_order], dtype=np.int64)
        out[f"obsf_{mc}"] = np.array([obs.z, obs.phi, obs.q2], dtype=np.float64)
        out[f"spec_{mc}"] = obs.spectrum
        out[f"iso_{mc}"] = np.int64(net.isostatic_contacts)
        out[f"normals_{mc}"] = net.normals
        out[f"gaps_{mc}"] = net.gaps
        try:
            prob = B.balance_problem(net, frictional=True, require_connected=False)
        except B.BalanceError:
            continue
        out[f"A_fric_{mc}"] = prob.dense
        out[f"A_fless_{mc}"] = B.balance_problem(net, frictional=False, require_connected=False).dense
        out[f"contacts_{mc}"] = prob.contacts
        out[f"rank_fric_{mc}"] = np.int64(prob.rank())
        k = len(net.pairs)
        fn = rng.uniform(0.0, 1.0, k)
        ft = rng.normal(0.0, 0.3, k)
        out[f"cert_fn_{mc}"], out[f"cert_ft_{mc}"] = fn, ft
        c = B.check_certificate(net, fn, ft, zero_tol=1e-3)
        out[f"cert_{mc}"] = np.array([c.residual, c.min_fn, c.max_ratio, c.max_fn, c.n_unloaded],
                                     dtype=np.float64)
        out[f"ratio_{mc}"] = np.float64(B.friction_ratio(fn, ft, 1e-3))
        out[f"unloaded_{mc}"] = B.unloaded_mask(fn, ft, 1e-3)
        f = prob.gather(fn, ft)
        out[f"gather_{mc}"] = f
        sfn, sft = prob.split(f)
        out[f"split_{mc}"] = np.stack([sfn, sft])
        ns = prob.null_space()
        if ns.shape[1]:
            v = ns[:, 0] * np.sign(ns[:prob.k, 0].sum() or 1.0)
            noisy = v + 1e-9 * rng.normal(size=v.size)
            out[f"noisy_{mc}"] = noisy
            out[f"repair_{mc}"] = B.repair_certificate(prob, noisy, 1e-6)
            out[f"repair_nt_{mc}"] = B.repair_certificate(prob, noisy, 1e-6, tangential=False)
    return out


def main():
    rng = np.random.default_rng(20261221)
    cases = {"onset16": jammed_onset_packing(16, 0), "over30": random_packing(30, 0.88, 2),
             "small4": small_cell_packing()}
    flat = {}
    for name, p in cases.items():
        for key, val in outputs(p, rng).items():
            flat[f"{name}/{key}"] = np.asarray(val)
    np.savez_compressed(Path(__file__).with_name("physics_2d_frozen.npz"), **flat)
    print(len(flat), "arrays")


if __name__ == "__main__":
    main()
