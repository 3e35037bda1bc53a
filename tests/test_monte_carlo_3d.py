"""monte_carlo on sphere networks (d = 3), and its 2D results unchanged.

The search is checked against socp (exact up to its clarabel decisions) and
against lp_pyramid's ``mu_lower`` (an LP proof: no forces in the true cone
below it), on networks with a known answer (tests/test_stability_3d.py:
zigzag chain mu_min = tan(theta), compressed FCC mu_min = 0, a chain without
self-stress mu_min = inf), on jammed frictional spheres (the jamming
enumerator, tests/test_spheres_jamming.py, N = 16, 4-11 null directions) and
on a relaxed overcompressed packing with contacts deleted (packing_factory,
as benchmarks/bench_mu_min_3d.py) where some contacts carry no force in any
balanced state.  Every tolerance says where it comes from.
"""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

import plugins.stability.monte_carlo as mc_module
from framework.physics.balance import balance_problem, check_certificate
from framework.physics.packing import ContactNetwork, Packing, box_for_fraction
from packing_factory import (bidisperse_diameters, fcc_packing, jammed_onset_packing, network, order_m_network,
                             prerelax, relax)
from plugins.contact_laws.cundall_strack import CundallStrack
from test_spheres_jamming import spheres
from test_stability_3d import broken_chain, chain

pytest.importorskip("cvxpy")

from plugins.stability.lp import PyramidLPEstimator  # noqa: E402
from plugins.stability.socp import SOCPEstimator  # noqa: E402

MC = mc_module.MonteCarloEstimator

#: monte_carlo's certificate is checked (balance to 1e-10 of max f_n, f_n >= 0),
#: so it is an upper bound of the true mu_min; socp's value is one too, and its
#: bisection stops at decisions of clarabel.  Measured on the first jammed
#: network at mu = 0.3: monte_carlo 0.2865922, socp 0.2865956 (its mu_lower
#: 0.2865956, lp_pyramid K = 256 proves >= 0.2865798), i.e. socp 1.2e-5 above a
#: checked certificate.  Hence "not below socp" allows 5e-5 relative; the proof
#: (lp_pyramid's mu_lower) is tested with its LP tolerance only.
SOCP_SLACK = 5e-5
#: lp_pyramid's mu_lower: the root finder's proven lower end at LP feasibility
#: tolerance 1e-10 (forces of mean 1), 1e-8 relative as in tests/test_stability_3d.py
PROOF_SLACK = 1e-8


def sha(r):
    return hashlib.sha256(np.concatenate([r.f_n, np.ravel(r.f_t)]).tobytes()).hexdigest()[:16]


def net_force_torque(net, f_n, f_t):
    """Net force and torque on every sphere from full-length f_n (K,) and lab-frame
    f_t (K, 3), written out from the contact geometry (not the balance matrix):
    the force on j is ``f_n n + f_t``, on i its opposite, applied at
    ``+(d_i/2) n`` from i and ``-(d_j/2) n`` from j."""
    n_hat = net.branch / net.distances[:, None]
    force = f_n[:, None] * n_hat + f_t
    out = np.zeros((net.n, 6))
    i, j = net.pairs[:, 0], net.pairs[:, 1]
    ri, rj = 0.5 * net.diameters[i], 0.5 * net.diameters[j]
    np.add.at(out[:, :3], j, force)
    np.add.at(out[:, :3], i, -force)
    np.add.at(out[:, 3:], i, np.cross(ri[:, None] * n_hat, -force))
    np.add.at(out[:, 3:], j, np.cross(-rj[:, None] * n_hat, force))
    return out


def checked(r, net):
    """The returned forces prove what the result says: the checked residual at
    most 1e-10 of max f_n (CERTIFICATE_RESIDUAL; the repair leaves ~1e-15),
    f_n >= 0, sum f_n = 1 (1e-12: a rescaling), lab-frame f_t (K, 3) in the
    tangent planes, their own Euclidean ratio is mu_min (recomputed: 1e-12),
    and force and torque balance on every non-rattler recomputed from the
    geometry (1e-12 of max f_n: round-off of sums of O(10) unit terms, the
    certificate's 1e-15 plus the basis change)."""
    assert math.isfinite(r.mu_min), r.info
    assert r.f_t.shape == (len(net.pairs), 3)
    cert = check_certificate(net, r.f_n, r.f_t)
    assert cert.residual <= 1e-10 and r.residual <= 1e-10 and cert.min_fn >= 0.0
    assert np.sum(r.f_n) == pytest.approx(1.0, rel=1e-12)
    assert cert.max_ratio == pytest.approx(r.mu_min, rel=1e-12, abs=1e-15)
    ratio = np.linalg.norm(r.f_t, axis=1)[r.f_n > 0] / r.f_n[r.f_n > 0]
    assert np.max(ratio, initial=0.0) == pytest.approx(r.mu_min, rel=1e-12, abs=1e-15)
    fmax = float(np.max(r.f_n))
    assert np.abs(net_force_torque(net, r.f_n, r.f_t)[net.alive]).max() <= 1e-12 * fmax
    n_hat = net.branch / net.distances[:, None]
    assert np.abs(np.einsum("kd,kd->k", n_hat, r.f_t)).max() <= 1e-12 * fmax
    return r.mu_min


def sphere_network(n, seed, below_max):
    """benchmarks/bench_mu_min_3d.py's relaxed overcompressed spheres (phi = 0.70)
    with backbone contacts deleted to saddle order m_max - ``below_max``: a
    small null space (15 directions at N = 32, seed 0, below_max = 6)."""
    rng = np.random.default_rng(seed)
    diam = bidisperse_diameters(n)
    box = box_for_fraction(diam, 0.70, 3)
    pos, energy = relax(prerelax(rng.uniform(0.0, 1.0, (n, 3)) * box, diam, box), diam, box)
    net = network(Packing(pos, diam, box, energy=energy), 2)
    net = order_m_network(net, max(1, n // 32), seed=1, min_contacts=2)
    return order_m_network(net, net.max_saddle_order - below_max, seed=1, min_contacts=2)


@pytest.fixture(scope="module")
def jammed():
    """Cundall-Strack spheres at jamming onset (N = 16, 3 per mu; the enumerator of
    tests/test_spheres_jamming.py) with the frictional rattler threshold 2."""
    return [ContactNetwork.from_packing(p, 2) for mu in (0.3, 1.0)
            for p in spheres(CundallStrack({"mu": mu}), 3, 2)]


@pytest.fixture(scope="module")
def pinned_net():
    return sphere_network(32, 0, 6)


# ------------------------------------------------------------------ 2D unchanged
#: (order m, deletion seed, params) -> (mu_min, sha256 of [f_n | f_t]) computed with
#: main at deb4852 (before the 3D kernels): the least-squares start, the phase-1 walk,
#: targeted phase-2 moves, the LP start and the LP start with 18 pinned contacts
MAIN_2D = [
    ((1, 1, {}), (0.3301560457888014, "705cb218a93af63c")),
    ((2, 2, {"n_moves": 2000, "seed": 3}), (0.16800023912903864, "9ccd610cce74de65")),
    ((4, 4, {"targeted_phase": "always", "n_moves": 3000}), (0.40189241171079626, "50b568398a74973b")),
    ((2, 2, {"feasibility_moves": 0, "n_moves": 2000}), (0.20187008563382025, "1b270929c397e5c1")),
    ((7, 3, {"feasibility_moves": 0, "n_moves": 2000}), (2.681611941207794, "e639e980e670bbf2")),
]


@pytest.mark.parametrize("case, want", MAIN_2D, ids=[str(c[0][:2]) for c in MAIN_2D])
def test_two_dimensions_give_bit_identical_results_to_main(case, want):
    m, seed, params = case
    net = order_m_network(network(jammed_onset_packing(30, 0), 3), m, seed=seed, min_contacts=2)
    r = MC(params).mu_min(net)
    assert (r.mu_min, sha(r)) == want


# --------------------------------------------------------- known answers in 3D
def test_monte_carlo_solves_three_dimensions():
    assert MC().dimensions == (2, 3)


@pytest.mark.parametrize("theta", [0.1, 0.3, 0.7])
def test_zigzag_needs_exactly_tan_theta(theta):
    # no null space beyond the compression (null_dim 0): the least-squares start is
    # the answer, tan(theta) to 1e-12 (round-off of the QR and the rescaling)
    net = chain(theta)
    r = MC().mu_min(net)
    assert r.status == "approximate" and r.info["null_dim"] == 0
    assert checked(r, net) == pytest.approx(math.tan(theta), rel=1e-12)


def test_compressed_fcc_needs_no_friction():
    # equal normal forces balance the crystal: the least-squares start has f_t at
    # round-off (measured 1.4e-16 of f_n)
    net = ContactNetwork.from_packing(fcc_packing(2), 3)
    r = MC().mu_min(net)
    assert r.info["start"] == "least_squares"
    assert checked(r, net) <= 1e-12


def test_the_broken_chain_is_infeasible():
    r = MC().mu_min(broken_chain())
    assert r.status == "infeasible" and r.mu_min == math.inf and r.f_t.shape == (6, 3)


# ------------------------------------------------------- against socp, a proof
@pytest.fixture(scope="module")
def exact(jammed):
    return [(SOCPEstimator().mu_min(net), PyramidLPEstimator().mu_min(net)) for net in jammed]


@pytest.mark.parametrize("index", range(6))
def test_jammed_spheres_match_socp(jammed, exact, index):
    """Small null spaces (4-11 directions): at the default budget monte_carlo is
    within 1e-3 of socp (measured -1.2e-5 ... 6e-5: the schedule's precision,
    sharpness to 1e5 and Dinkelbach gap to 1e-4), never below the LP proof and
    not below socp beyond SOCP_SLACK."""
    net = jammed[index]
    s, pyr = exact[index]
    r = MC().mu_min(net)
    assert s.status == "optimal" and r.status == "approximate"
    mu = checked(r, net)
    assert mu >= pyr.info["mu_lower"] * (1 - PROOF_SLACK)
    assert mu >= s.mu_min * (1 - SOCP_SLACK)
    assert mu <= s.mu_min * (1 + 1e-3)


def test_contacts_without_force_are_pinned_and_the_walk_redone(pinned_net):
    """Five contacts carry no force in any balanced state, so the walk fails and
    the LP start pins them; phase 1 is redone without them (start
    "pinned_walk").  At 4 x 25000 moves (15 null directions) the answer is
    within 3 % of socp (measured 1.05 % at seed 0 and 2.1 % at seed 1: a search,
    not a proof), and above the LP proof."""
    net = pinned_net
    s, pyr = SOCPEstimator().mu_min(net), PyramidLPEstimator().mu_min(net)
    r = MC({"n_moves": 25000}).mu_min(net)
    assert r.info["start"] == "pinned_walk" and r.info["pinned"] == 5 and r.info["null_dim"] == 15
    mu = checked(r, net)
    assert mu >= pyr.info["mu_lower"] * (1 - PROOF_SLACK)
    assert s.mu_min * (1 - SOCP_SLACK) <= mu <= 1.03 * s.mu_min


def test_a_network_needing_more_than_start_mu_goes_to_socp(pinned_net):
    # the box LP at start_mu = 0.01 has G > 0 (forces with f_n >= 0 exist, so inf
    # would be wrong): socp answers, marked, with its own certificate
    r = MC({"feasibility_moves": 0, "start_mu": 0.01}).mu_min(pinned_net)
    assert r.status == "socp_fallback" and "start_mu" in r.info["fallback_reason"]
    assert r.info["socp_status"] == "optimal"
    checked(r, pinned_net)


def test_same_seed_same_result_bit_for_bit(pinned_net):
    a = MC({"n_moves": 3000, "seed": 5}).mu_min(pinned_net)
    b = MC({"n_moves": 3000, "seed": 5}).mu_min(pinned_net)
    c = MC({"n_moves": 3000, "seed": 6}).mu_min(pinned_net)
    assert a.mu_min == b.mu_min and sha(a) == sha(b)
    assert {**a.info, "basis_seconds": 0} == {**b.info, "basis_seconds": 0}
    assert c.mu_min != a.mu_min


# ------------------------------------------------------------------ the kernels
def test_unloading_shift_zeroes_a_sphere_contact_inside_the_null_space(pinned_net):
    """_opening_shift3: the change is in the null space (its component outside
    the span of the basis rows is round-off, 1e-12 of its size: O(n) products of
    O(1) entries) and sets the contact's three components to exactly 0; the
    basis restriction removes as many rows as _drops says (3 for a generic
    contact) and leaves the contact's columns zero on the remaining rows (1e-13:
    round-off of the Householder reflections)."""
    prob = balance_problem(pinned_net)
    k = prob.k
    aug = np.vstack([prob.dense, np.concatenate([np.ones(k), np.zeros(2 * k)])[None, :]])
    rhs = np.zeros(aug.shape[0])
    rhs[-1] = float(k)
    f0, bt = mc_module.start_and_null_space(aug, rhs, np.concatenate([np.ones(k), np.zeros(2 * k)]))
    d = bt.shape[0]
    for c in range(0, k, 7):
        shift = np.empty(3 * k)
        if not mc_module._opening_shift3(bt, d, f0, c, k, shift):
            continue
        moved = f0 + shift
        assert moved[c] == 0.0 and moved[k + c] == 0.0 and moved[2 * k + c] == 0.0
        outside = shift - bt.T @ (bt @ shift)
        assert np.abs(outside).max() <= 1e-12 * max(np.abs(shift).max(), 1.0)
        drops = mc_module._drops(bt, d, c, k, 2)
        b2 = bt.copy()
        left = mc_module._restrict(b2, d, c, k, np.zeros((0, 0)), False, 2)
        assert d - left == drops
        assert np.abs(b2[:left][:, [c, k + c, 2 * k + c]]).max(initial=0.0) <= 1e-13
