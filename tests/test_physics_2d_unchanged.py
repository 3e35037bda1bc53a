"""The 2D physics is bit-identical to what it was before it took d.

``tests/data/physics_2d_frozen.npz`` holds three 2D packings (isostatic at
jamming onset, overcompressed, and N = 4 in a cell small enough for
second-image contacts) with the outputs of framework/physics as it was on
main before the dimension change (commit 5eb7ac9, made by
``tests/data/make_physics_2d_frozen.py``).  Here every output is recomputed
from the stored inputs with the current code and compared with
``np.array_equal``: no tolerance, since the claim is that the 2D arithmetic
did not change at all.
"""
from pathlib import Path

import numpy as np
import pytest

from framework.physics import balance as B
from framework.physics import packing as P

DATA = np.load(Path(__file__).parent / "data" / "physics_2d_frozen.npz")
CASES = sorted({k.split("/")[0] for k in DATA.files})


def frozen(case):
    return {k.split("/", 1)[1]: DATA[k] for k in DATA.files if k.startswith(case + "/")}


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b)


@pytest.mark.parametrize("case", CASES)
def test_2d_geometry_contacts_and_invariants_are_bit_identical(case):
    f = frozen(case)
    p = P.Packing(f["positions"], f["diameters"], f["box"])
    assert p.d == 2
    assert same(P.packing_fraction(p.diameters, p.box), f["phi"])
    assert same(P.box_for_fraction(p.diameters, 0.85), f["box_for_085"])
    got = P.find_contacts(p.positions, p.diameters, p.box)
    for key, val in zip(("pairs", "shifts", "branch", "distances"), got):
        assert same(val, f[key]), key
    dm = P.distance_matrix(p.positions, p.box)
    assert same(dm, f["dmat"])
    assert same(P.q2_invariant(dm), f["q2_all"]) and same(P.spectrum(dm), f["spectrum_all"])
    for mc in (2, 3):
        net, obs = P.observe(p, mc)
        assert same(net.alive, f[f"alive_{mc}"])
        assert same(np.array([obs.n, obs.n_prime, obs.n_contacts, obs.saddle_order], dtype=np.int64),
                    f[f"obs_{mc}"])
        assert same(np.array([obs.z, obs.phi, obs.q2]), f[f"obsf_{mc}"])
        assert same(obs.spectrum, f[f"spec_{mc}"])
        assert same(np.int64(net.isostatic_contacts), f[f"iso_{mc}"])
        assert same(net.normals, f[f"normals_{mc}"]) and same(net.gaps, f[f"gaps_{mc}"])


@pytest.mark.parametrize("case", CASES)
def test_2d_balance_matrices_certificates_and_repairs_are_bit_identical(case):
    f = frozen(case)
    p = P.Packing(f["positions"], f["diameters"], f["box"])
    checked = 0
    for mc in (2, 3):
        if f"A_fric_{mc}" not in f:
            continue
        net = P.ContactNetwork.from_packing(p, mc)
        prob = B.balance_problem(net, frictional=True, require_connected=False)
        assert same(prob.dense, f[f"A_fric_{mc}"])
        assert same(B.balance_problem(net, frictional=False, require_connected=False).dense, f[f"A_fless_{mc}"])
        assert same(prob.contacts, f[f"contacts_{mc}"]) and prob.rank() == int(f[f"rank_fric_{mc}"])
        fn, ft = f[f"cert_fn_{mc}"], f[f"cert_ft_{mc}"]
        c = B.check_certificate(net, fn, ft, zero_tol=1e-3)
        assert same(np.array([c.residual, c.min_fn, c.max_ratio, c.max_fn, c.n_unloaded], dtype=np.float64),
                    f[f"cert_{mc}"])
        assert same(B.friction_ratio(fn, ft, 1e-3), f[f"ratio_{mc}"])
        assert same(B.unloaded_mask(fn, ft, 1e-3), f[f"unloaded_{mc}"])
        g = prob.gather(fn, ft)
        assert same(g, f[f"gather_{mc}"]) and same(np.stack(prob.split(g)), f[f"split_{mc}"])
        if f"noisy_{mc}" in f:
            assert same(B.repair_certificate(prob, f[f"noisy_{mc}"], 1e-6), f[f"repair_{mc}"])
            assert same(B.repair_certificate(prob, f[f"noisy_{mc}"], 1e-6, tangential=False),
                        f[f"repair_nt_{mc}"])
        checked += 1
    assert checked, "every frozen case has a backbone to balance"
