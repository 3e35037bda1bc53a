"""Tests of the StabilityEstimator ``monte_carlo`` against physics and the exact lp.

Tolerances, and why:

* A returned value is a certificate: the max |f_t|/f_n of the returned forces,
  recomputed here by ``check_certificate``, must equal it to 1e-12 relative
  (the same arithmetic on the same floats, up to the rescaling to sum f_n = 1),
  with balance residual <= 1e-10 of max f_n (the estimator's stated bound; the
  repair leaves ~1e-15) and every f_n >= 0.
* A certificate can never be below the true mu_min, and lp's ``mu_lower`` is
  below the true mu_min up to HiGHS's tolerance: monte_carlo >= mu_lower (1 -
  1e-9).  (It can be below lp's own certificate by up to lp's rtol, 1e-8.)
* Closeness to lp is a property of the search, not a guarantee: each bound is
  a measured error (seed 0) rounded up, so a regression of the search fails.
"""
import math

import numpy as np
import pytest

import plugins.stability.monte_carlo as mc_module
from framework.physics.balance import balance_problem, check_certificate
from framework.interfaces import EnumerationTask
from framework.physics.packing import ContactNetwork, Packing, bidisperse_diameters
from packing_factory import (isolated_triangle, jammed_onset_packing, network, order_m_network,
                             two_disk_cell)
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.enumerators.jamming import Jamming
from plugins.minimizers.fire import Fire
from plugins.stability.lp import LPEstimator as LP

MC = mc_module.MonteCarloEstimator


def checked(result, net, tol=1e-10):
    """The certificate recomputed from the returned forces: equal to the claim."""
    assert math.isfinite(result.mu_min), result.info
    cert = check_certificate(net, result.f_n, result.f_t)
    assert cert.residual <= tol and result.residual <= tol
    assert cert.min_fn >= 0.0
    assert np.sum(result.f_n) == pytest.approx(1.0, rel=1e-12)
    assert cert.max_ratio == pytest.approx(result.mu_min, rel=1e-12, abs=1e-15)
    return cert.max_ratio


def not_below_lp(mu, lp_result):
    assert mu >= lp_result.info["mu_lower"] * (1 - 1e-9) - 1e-12


def cs_packing(n, mu, seed, trial, count=20, require_jammed=True):
    """Trial ``trial`` of the jamming enumerator's task (n, mu, seed, count): the
    packing the ``jamming_ensemble`` kind would store (Cundall-Strack, FIRE,
    V/N in 1e-16..2e-16), made alone from its spawned seed.  A trial the
    enumerator gives up on fails the test, or gives None without
    ``require_jammed``."""
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}),
                           minimizer=Fire(), seed=seed, count=count)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(count)[trial])
    p = Jamming().jam_one(task, rng)
    if p.meta["status"] != "jammed":
        assert not require_jammed, p.meta
        return None
    return p


@pytest.fixture(scope="module")
def frozen():
    """N = 30 Cundall-Strack packings at mu = 1 with one- and two-dimensional
    null spaces, keyed by (dimension, phase-1 walk needed).  Before the phase-1
    walk, monte_carlo gave inf on (1, False) and (2, True), where lp proves them
    stable (mu_min 0.7673 and 0.8410): unloading moves ran before any state with
    all f_n >= 0 (the old least-squares start was not the minimum-norm one and
    had an f_n < 0 on both) and used up the null space.  (1, True): seed 2,
    trial 13, whose start has an f_n < 0 (the old code solved it)."""
    cases = {(1, False): (1, 1), (1, True): (2, 13), (2, True): (3, 6)}
    return {key: ContactNetwork.from_packing(cs_packing(30, 1.0, seed, t), 2)
            for key, (seed, t) in cases.items()}


@pytest.fixture(scope="module")
def networks30():
    """Self-made networks (tests/test_stability.py): an isostatic N = 30 packing
    with backbone contacts deleted to order m (the hard case: structures that
    need friction in one place, optima with many unloaded contacts)."""
    net = network(jammed_onset_packing(30, 0), 3)
    return {m: order_m_network(net, m, seed=m, min_contacts=2) for m in (1, 2, 4)}


# ------------------------------------------------------------ the frozen cases
@pytest.mark.parametrize("case", [(1, False), (1, True), (2, True)])
def test_small_null_spaces_give_the_optimum(frozen, case):
    net = frozen[case]
    exact = LP().mu_min(net)
    r = MC().mu_min(net)
    assert r.info["null_dim"] == case[0]
    assert r.info["start"] == ("walk" if case[1] else "least_squares")
    assert r.status == "approximate"
    mu = checked(r, net)
    not_below_lp(mu, exact)
    # measured 2.6e-5, 1.5e-4 and 2.9e-5 at the default budget (the default schedule's
    # precision: sharpness to 1e5, Dinkelbach gap to 1e-4)
    assert mu == pytest.approx(exact.mu_min, rel=1e-3)


@pytest.mark.parametrize("dim", [1, 2])
def test_lp_start_when_the_walk_is_not_allowed(frozen, dim):
    # feasibility_moves = 0 on a start with an f_n < 0: the start is the cone LP at
    # mu = 1e3, a strictly feasible state (its G < 0); the search from there still
    # gives a certificate near lp (measured 7.3e-5 and 1.2e-5)
    net = frozen[dim, True]
    exact = LP().mu_min(net)
    r = MC({"feasibility_moves": 0}).mu_min(net)
    assert r.info["start"] == "lp" and r.status == "approximate"
    mu = checked(r, net)
    not_below_lp(mu, exact)
    assert mu == pytest.approx(exact.mu_min, rel=1e-3)


def test_a_network_needing_more_than_start_mu_goes_to_lp(frozen):
    # the cone LP at start_mu = 0.01 has no solution (G > 0) but G(pi/2) < 0: forces
    # with f_n >= 0 exist, so inf would be wrong; the exact lp answers, marked
    net = frozen[1, True]
    exact = LP().mu_min(net)
    r = MC({"feasibility_moves": 0, "start_mu": 0.01}).mu_min(net)
    assert r.status == "lp_fallback" and "start_mu" in r.info["fallback_reason"]
    assert checked(r, net, tol=1e-8) == exact.mu_min


def test_unloading_that_would_freeze_the_search_is_never_committed(frozen):
    # a two-dimensional null space and every contact a candidate (unload_below = 1):
    # an unloading removes both directions, so it is only scored, never committed,
    # and the moves keep running
    net = frozen[2, True]
    r = MC({"unload_below": 1.0}).mu_min(net)
    assert r.info["unloaded_moves"] == 0
    assert r.info["accepted"] > 1000
    checked(r, net)


def test_contacts_zero_in_every_balanced_state_are_pinned(networks30):
    # m = 7 (seed 3): 18 contacts carry no force in any balanced state, so no state
    # has every f_n > 0: the walk cannot succeed and the cone LP's G is exactly 0; its
    # vertex sits on the cone's edge at mu = start_mu = 1e3 and every move makes a zero
    # contact negative (the search stayed at 1000.0; before the phase-1 rework: inf).
    # The most-positive LP start pins the 18, and the search runs (measured +8.0 % at
    # the default budget, 1.4e-4 at 4 x 25000 moves against lp's 2.4606)
    net = order_m_network(network(jammed_onset_packing(30, 0), 3), 7, seed=3, min_contacts=2)
    exact = LP().mu_min(net)
    r = MC({"feasibility_moves": 0}).mu_min(net)
    assert r.info["start"] == "lp" and r.info["pinned"] == 18
    mu = checked(r, net)
    not_below_lp(mu, exact)
    assert mu <= 1.1 * exact.mu_min
    zero = np.flatnonzero(exact.f_n[net.backbone] == 0.0)
    assert zero.size == 18 and np.all(r.f_n[net.backbone][zero] == 0.0)


# ---------------------------------------------------------------- infeasible
def _apex(p, q, rp, rq, side):
    """The point at distance rp from p and rq from q, left (side 1) or right (-1) of p -> q."""
    d = np.linalg.norm(q - p)
    x = (rp * rp - rq * rq + d * d) / (2 * d)
    u = (q - p) / d
    return p + x * u + side * math.sqrt(rp * rp - x * x) * np.array([-u[1], u[0]])


def isolated_rhombus(d=(1.0, 1.4, 1.2, 1.1), overlap=1e-6, cell=12.0):
    """Two touching triangles of unequal disks far from the cell's edges (5
    contacts): balanced forces with sum f_n > 0 exist (the lever arms differ),
    but the cluster's virial sum_c f_n r_c = 0 forbids them all f_n >= 0."""
    s = [[0.5 * (a + b) * (1 - overlap) for b in d] for a in d]
    p0 = np.array([0.5 * cell, 0.5 * cell])
    p1 = p0 + [s[0][1], 0.0]
    pos = [p0, p1, _apex(p0, p1, s[0][2], s[1][2], 1), _apex(p0, p1, s[0][3], s[1][3], -1)]
    return Packing(np.array(pos), np.array(d), np.array([cell, cell]))


def test_inf_only_with_a_proof():
    # an isolated triangle: no balanced forces with sum f_n > 0 at all (the least
    # squares residual is the proof)
    r = MC({"n_moves": 100}).mu_min(network(isolated_triangle(), 2))
    assert r.mu_min == math.inf and r.status == "infeasible" and "least squares" in r.info["reason"]
    # the rhombus: balanced states with sum f_n > 0 exist, none with every f_n >= 0;
    # the LP start proves it (HiGHS: infeasible), only then is the answer inf
    net = network(isolated_rhombus(), 2)
    assert net.backbone.all() and len(net.pairs) == 5
    r = MC().mu_min(net)
    assert r.mu_min == math.inf and r.status == "infeasible"
    assert r.info["start"] == "lp" and "f_n >= 0" in r.info["lp_start"]
    assert LP().mu_min(net).status == "infeasible"


def test_closed_form_without_freedom():
    # the two-disk cell has a one-dimensional self-stress space: after the
    # normalisation nothing moves, and the least-squares start is the answer
    net = network(two_disk_cell(np.radians(30)), 2)
    r = MC().mu_min(net)
    assert r.info["null_dim"] == 0 and r.info["start"] == "least_squares"
    assert checked(r, net, tol=1e-12) == pytest.approx(np.tan(np.radians(30)), rel=1e-12)


# ------------------------------------------------- Cundall-Strack packings
@pytest.mark.parametrize("mu", [0.1, 1.0])
def test_cundall_strack_packings_never_inf_and_never_below_lp(mu):
    # 6 N = 30 packings per mu (other seeds than the frozen ones): a checked
    # certificate, never inf, never below lp.  At mu = 1 (null spaces of 0-2
    # dimensions) the default budget reaches lp (measured <= 6.0e-5 relative); at
    # mu = 0.1 (10-15 dimensions) it is not (measured up to +0.40: the
    # budget table in docs/stability.md), so only the certificate is asserted there
    for trial in range(6):
        p = cs_packing(30, mu, 7, trial, count=6)
        net = ContactNetwork.from_packing(p, 2)
        exact = LP().mu_min(net)
        r = MC().mu_min(net)
        mu_mc = checked(r, net)
        not_below_lp(mu_mc, exact)
        if mu == 1.0:
            assert mu_mc <= exact.mu_min * (1 + 1e-3)


@pytest.mark.slow
def test_cundall_strack_packings_many():
    # 40 N = 30 packings at each of mu = 0.01, 0.1, 1, 10: no inf, every value a checked
    # certificate not below lp. A trial the enumerator gives up on (status max_cycles:
    # the protocol's own outcome, stored as such and never given to an estimator) is
    # left out; nearly all jam.
    jammed = 0
    for mu in (0.01, 0.1, 1.0, 10.0):
        for trial in range(40):
            p = cs_packing(30, mu, 11, trial, count=40, require_jammed=False)
            if p is None:
                continue
            jammed += 1
            net = ContactNetwork.from_packing(p, 2)
            exact = LP().mu_min(net)
            r = MC().mu_min(net)
            not_below_lp(checked(r, net), exact)
    assert jammed >= 150


# ------------------------------------------------------ self-made networks
def test_never_below_lp(networks30):
    for net in networks30.values():
        exact = LP().mu_min(net)
        r = MC({"n_moves": 3000, "seed": 1}).mu_min(net)
        not_below_lp(checked(r, net), exact)


# measured relative errors (mu_mc - mu_lp) / mu_lp at 4 restarts x 25000 moves, seed 0,
# default schedule: m = 1: 1.04 (the search stays on a wrong set of unloaded contacts
# here whatever the budget), m = 2: 0.00624, m = 4: 0.146 (8.8e-5 with unloading from
# the first move, unload_after = 0: the default is tuned on Cundall-Strack packings,
# not on these); the bounds are those numbers rounded up, so a regression fails the test
MC_BOUND = {1: 1.1, 2: 0.01, 4: 0.2}


@pytest.mark.parametrize("m", [1, 2, 4])
def test_error_at_a_large_budget(networks30, m):
    net = networks30[m]
    exact = LP().mu_min(net)
    r = MC({"n_moves": 25000, "restarts": 4}).mu_min(net)
    mu = checked(r, net)
    not_below_lp(mu, exact)
    assert (mu - exact.mu_min) / exact.mu_min <= MC_BOUND[m]


def test_unloading_moves_reach_the_optimum(networks30):
    # m = 4: the optimum leaves 9 contacts unloaded (two of them a pair whose ratio is
    # fixed by geometry at 0.45 whenever loaded); with unloading moves 4 x 25000 moves
    # reach lp (measured 8.8e-5, unloading from the first move on: unload_after = 0),
    # without them (unload_below = 0) the search stops at +94 % (a random move never
    # makes a force exactly zero)
    net = networks30[4]
    exact = LP().mu_min(net).mu_min
    budget = {"n_moves": 25000, "restarts": 4, "unload_after": 0.0}
    on = MC(budget).mu_min(net)
    off = MC({**budget, "unload_below": 0.0}).mu_min(net)
    assert on.info["unloaded_moves"] > 0 and off.info["unloaded_moves"] == 0
    assert checked(on, net) == pytest.approx(exact, rel=1e-3)
    assert checked(off, net) > 1.5 * exact


def test_deterministic_and_honours_its_parameters(networks30):
    net = networks30[2]
    a = MC({"n_moves": 2000, "seed": 3}).mu_min(net)
    b = MC({"n_moves": 2000, "seed": 3}).mu_min(net)
    c = MC({"n_moves": 2000, "seed": 4}).mu_min(net)
    longer = MC({"n_moves": 20000, "seed": 3, "restarts": 2}).mu_min(net)
    assert a.mu_min == b.mu_min and np.array_equal(a.f_t, b.f_t) and a.info == {
        **b.info, "basis_seconds": a.info["basis_seconds"]}
    assert c.mu_min != a.mu_min
    assert longer.info["moves"] == 40000 and longer.info["accepted"] != a.info["accepted"]


def test_projector_follows_unloading(networks30):
    # targeted moves use P = B^T B; an unloading move drops one basis direction per
    # force component (Householder), and P is downdated by the dropped row: it must
    # stay the projector of the remaining rows (1e-12: round-off of O(n) products),
    # and the unloaded contact's components must no longer move (P e_c = 0)
    net = networks30[4]
    prob = balance_problem(net)
    k = prob.k
    aug = np.vstack([prob.dense, np.concatenate([np.ones(k), np.zeros(k)])[None, :]])
    bt = mc_module.null_space_qr(aug)
    pm = bt.T @ bt
    d_act = bt.shape[0]
    c = 5
    assert mc_module._drops(bt, d_act, c, k) == 2
    for col in (c, k + c):
        mc_module._householder_drop(bt, d_act, col)
        mc_module._downdate(pm, bt[d_act - 1])
        d_act -= 1
    active = bt[:d_act]
    assert np.max(np.abs(pm - active.T @ active)) <= 1e-12
    assert np.max(np.abs(pm[[c, k + c]])) <= 1e-12
    assert np.max(np.abs(active[:, [c, k + c]])) <= 1e-12
    assert mc_module._drops(bt, d_act, c, k) == 0


@pytest.mark.parametrize("phase", ["feasibility", "always"])
def test_targeted_moves_give_certificates(networks30, phase):
    for net in networks30.values():
        exact = LP().mu_min(net)
        r = MC({"n_moves": 3000, "targeted_phase": phase}).mu_min(net)
        not_below_lp(checked(r, net), exact)


def _normalised_system(net):
    """Balance rows plus sum f_n = k, the least-squares start, the null-space
    basis and its normal-force rows: what the estimator builds before moving."""
    prob = balance_problem(net)
    k = prob.k
    weights = np.concatenate([np.ones(k), np.zeros(k)])
    aug = np.vstack([prob.dense, weights[None, :]])
    rhs = np.zeros(aug.shape[0])
    rhs[-1] = k
    f0, bt = mc_module.start_and_null_space(aug, rhs, weights)
    return k, aug, rhs, f0, bt, np.ascontiguousarray(bt[:, :k].T @ bt)


def test_phase_one_walk_reaches_the_margin(networks30):
    # the walk itself: from the least-squares start of a network with f_n < 0, it
    # ends with every f_n >= margin and the forces still balanced (1e-12: round-off
    # of a few thousand null-space moves on forces of order 1)
    for net in list(networks30.values()):
        k, aug, rhs, f0, bt, pn = _normalised_system(net)
        f, fmin, used = mc_module.mc_feasible(f0, bt, pn, 100000, 0, 0.3, 1e-12, 1.5, 0.5, 1e-4)
        if f0[:k].min() >= 1e-4:
            assert used == 0
            continue
        assert fmin >= 1e-4 and f[:k].min() == fmin and 0 < used < 100000
        assert np.max(np.abs(aug @ f - rhs)) <= 1e-12 * k


def test_long_runs_stay_balanced(frozen):
    # a 1-d null space, 250000 moves: the evolution path used to be built from
    # trial - cur, which for steps small against the forces is mostly round-off
    # of cur; path moves then left the null space (measured: residual 2.0 and a
    # "best" of 0.454 that repaired to 1.94 against lp's 1.0096 on a stored packing).
    # Now the best state stays balanced to round-off before its repair (1e-12 of
    # forces of mean 1) and a longer run is not worse than the default one (1e-3:
    # measured 4.4e-5, the precision of the default schedule)
    net = frozen[1, True]
    k, aug, rhs, f0, bt, pn = _normalised_system(net)
    start, _, _ = mc_module.mc_feasible(f0, bt, pn, 100000, 0, 0.3, 1e-12, 1.5, 0.5, 1e-4)
    best, th, *_ = mc_module.mc_search(start, bt, 250000, 1, 0, 0.3, 1e-12, 1.5, 100.0, 1e5, True, 0.3, 0.1,
                                       1e-9, 0.1, 0.3, 1e-4, np.zeros((0, 0)), 0.5, True, 0,
                                       np.zeros(k, dtype=bool))
    assert np.max(np.abs(aug @ best - rhs)) <= 1e-12 * k
    exact = LP().mu_min(net).mu_min
    assert math.tan(th) == pytest.approx(exact, rel=1e-3)
    assert MC({"n_moves": 250000}).mu_min(net).mu_min == pytest.approx(exact, rel=1e-3)
