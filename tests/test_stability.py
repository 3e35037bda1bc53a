"""Tests of the StabilityEstimator plugins lp, socp and monte_carlo (monte_carlo's own
tests are in tests/test_monte_carlo.py).

Tolerances: lp is exact to rtol 1e-9 plus the HiGHS feasibility tolerance
(1e-10 on forces of mean 1), so closed forms are checked to 1e-8; balance
residuals of certificates are checked to 1e-8 (LP tolerance times the
number of contacts per disk, relative to max f_n ~ a few).
"""
import math

import numpy as np
import pytest

import plugins.stability.lp as lp_module
import plugins.stability.monte_carlo as mc_module
import plugins.stability.socp as socp_module
from framework.physics.balance import balance_problem, check_certificate, repair_certificate
from framework.physics.packing import Packing
from framework.plugins import Registry
from packing_factory import (isolated_triangle, jammed_onset_packing, network, order_m_network,
                             two_disk_cell, without_contacts)

LP = lp_module.LPEstimator
MC = mc_module.MonteCarloEstimator
SOCP = socp_module.SOCPEstimator


@pytest.fixture(scope="module")
def onset30():
    return jammed_onset_packing(30, 0)


@pytest.fixture(scope="module")
def networks30(onset30):
    net = network(onset30, 3)
    return {m: order_m_network(net, m, seed=m, min_contacts=2) for m in (1, 2, 4)}


def checked(result, network, tol=1e-8):
    """Recompute the certificate from the forces and compare with the claim."""
    if math.isinf(result.mu_min):
        return result.mu_min
    cert = check_certificate(network, result.f_n, result.f_t)
    assert cert.residual <= tol
    assert cert.min_fn >= 0.0
    assert cert.max_ratio == pytest.approx(result.mu_min, rel=1e-12, abs=1e-15)
    return cert.max_ratio


def test_registry_finds_the_four_estimators():
    reg = Registry(modules=[lp_module, socp_module, mc_module], load_entry_points=False)
    assert reg.names("stability") == ["lp", "lp_pyramid", "monte_carlo", "socp"]


@pytest.mark.parametrize("method", ["newton", "bisection"])
@pytest.mark.parametrize("backend", ["highs_warm", "highs_edge", "linprog"])
@pytest.mark.parametrize("deg", [5.0, 20.0, 30.0, 45.0, 50.0])
def test_lp_two_disk_closed_form(deg, method, backend):
    # each disk is a two-force member: mu_min = tan(a) exactly; 1e-8 = rtol + LP tolerance
    net = network(two_disk_cell(np.radians(deg)), 2)
    r = LP({"method": method, "backend": backend}).mu_min(net)
    assert r.status == "optimal"
    assert checked(r, net) == pytest.approx(np.tan(np.radians(deg)), rel=1e-8)
    assert r.info["mu_lower"] <= r.mu_min


def test_infeasible_cluster_has_infinite_mu_min():
    # a cluster that does not span the cell: the virial forces every f_n to 0
    net = network(isolated_triangle(), 2)
    for est in (LP(), MC({"n_moves": 100})):
        r = est.mu_min(net)
        assert r.mu_min == math.inf and r.status == "infeasible"


def test_socp_gives_exactly_zero_without_friction(onset30):
    # stable without friction: the certificate is normal forces alone, repaired over
    # the f_n columns, so its ratio is exactly 0 (as lp's)
    pytest.importorskip("cvxpy")
    net = network(onset30, 3)
    r = SOCP().mu_min(net)
    assert checked(r, net, tol=1e-10) == 0.0 and np.all(r.f_t == 0.0)


def test_socp_mu_max_bounds_and_failures_are_not_called_infeasible(networks30):
    pytest.importorskip("cvxpy")
    net = networks30[1]
    a = SOCP().mu_min(net)
    b = SOCP({"mu_max": 1e8}).mu_min(net)
    assert b.mu_min == pytest.approx(a.mu_min, abs=1e-6)
    with pytest.raises(ValueError):
        SOCP({"mu_max": 1e12})


def test_jammed_m0_packing_needs_no_friction(onset30):
    net = network(onset30, 3)
    assert net.saddle_order == 0
    r = LP().mu_min(net)
    assert r.status == "optimal" and checked(r, net) == 0.0  # exact: frictionless certificate


def test_removing_a_backbone_contact_needs_friction(onset30):
    net = network(onset30, 3)
    c = int(np.flatnonzero(net.backbone)[3])
    reduced = without_contacts(net, [c], min_contacts=2)
    r = LP().mu_min(reduced)
    assert r.mu_min > 1e-6  # > 0 beyond the LP tolerance, or inf
    checked(r, reduced)


def test_lp_methods_and_backends_agree(networks30):
    # newton vs bisection vs cold linprog: all exact to rtol 1e-9 + LP tolerance -> 1e-7 rel
    for net in networks30.values():
        ref = LP({"method": "bisection", "backend": "linprog"}).mu_min(net).mu_min
        for params in ({}, {"backend": "linprog"}, {"method": "bisection"}, {"backend": "highs_edge"},
                       {"backend": "highs_edge", "ipm_min_contacts": 0},
                       {"backend": "highs_warm", "ipm_min_contacts": 0}):
            r = LP(params).mu_min(net)
            assert checked(r, net) == pytest.approx(ref, rel=1e-7, abs=1e-10)


def test_edge_cone_model_matches_cone_rows_and_its_slope(networks30):
    # the edge form of the cone has the same zero set as the cone-row LP, and its
    # envelope-theorem slope -D matches a finite difference of its value
    from framework.physics.balance import balance_problem
    from plugins.stability.cone_lp import EdgeConeModel, WarmConeModel
    net = networks30[2]
    prob = balance_problem(net)
    phi_star = math.atan(LP().mu_min(net).mu_min)
    edge, rows = EdgeConeModel(prob, 1e-10), WarmConeModel(prob, 1e-10)
    for phi in (0.3 * phi_star, 0.9 * phi_star):
        for ipm in (False, True):
            a, b = edge.solve(phi, ipm=ipm), edge.solve(phi + 1e-7)
            assert a.value > 1e-6 and rows.solve(phi).value > 1e-6   # both infeasible below phi*
            assert (b.value - a.value) / 1e-7 == pytest.approx(-a.descent, rel=1e-4)
            # its forces balance with f_n >= 0
            fn, ft = prob.split(a.forces)
            assert check_certificate(net, fn, ft).residual <= 1e-8 and np.min(a.forces[:prob.k]) >= -1e-10
    assert edge.n_ipm == 2
    for phi in (1.001 * phi_star, 1.2 * phi_star):
        s = edge.solve(phi)
        assert s.value <= 1e-10 and rows.solve(phi).value <= 1e-10
        fn, ft = np.maximum(s.forces[:prob.k], 0), s.forces[prob.k:]
        loaded = fn > 1e-9 * fn.max()
        assert np.all(np.abs(ft[loaded]) <= math.tan(phi) * fn[loaded] * (1 + 1e-6) + 1e-9)


def _transform(packing, perm=None, shift=None, rotate=False):
    pos, d, box = packing.positions.copy(), packing.diameters.copy(), packing.box.copy()
    if rotate:  # 90 degrees in the square cell: (x, y) -> (-y, x)
        pos = np.stack([-pos[:, 1], pos[:, 0]], axis=1)
    if shift is not None:
        pos = pos + shift
    if perm is not None:
        pos, d = pos[perm], d[perm]
    return Packing(np.mod(pos, box), d, box)


def test_invariance_under_relabelling_translation_rotation(onset30):
    # mu_min of a network must not depend on labels or rigid motions; from each copy the
    # same physical contact is removed (found by geometry: the shortest backbone contact
    # of the disk that started leftmost), so the same physical network results
    rng = np.random.default_rng(5)
    variants = [onset30, _transform(onset30, perm=rng.permutation(30)),
                _transform(onset30, shift=np.array([1.234, -2.5])), _transform(onset30, rotate=True)]
    values = []
    key = onset30.positions[np.argmin(onset30.positions[:, 0])]  # a marked disk, by geometry
    for p in variants:
        net = network(p, 3)
        # locate the marked disk after the transformation and drop its first backbone contact
        cand = p.positions
        if p is variants[3]:
            key_t = np.mod(np.array([-key[1], key[0]]), p.box)
        elif p is variants[2]:
            key_t = np.mod(key + np.array([1.234, -2.5]), p.box)
        else:
            key_t = key
        i = int(np.argmin(np.linalg.norm(cand - key_t, axis=1)))
        cs = [c for c in np.flatnonzero(net.backbone) if i in net.pairs[c]]
        c = cs[int(np.argmin([net.distances[cc] for cc in cs]))]
        values.append(LP().mu_min(without_contacts(net, [c], 2)).mu_min)
    # 1e-7 relative: rtol 1e-9 plus LP tolerance under reordered rows
    assert np.allclose(values, values[0], rtol=1e-7, atol=1e-10)
    assert values[0] > 0


def test_bad_parameters_are_rejected():
    with pytest.raises(Exception):
        LP({"method": "simplex"})
    with pytest.raises(Exception):
        MC({"n_moves": 0})
    with pytest.raises(Exception):
        LP({"tolerance": 1e-3})  # unknown key


# ---------------------------------------------------------------- socp
@pytest.mark.parametrize("deg", [20.0, 45.0])
def test_socp_two_disk_closed_form(deg):
    pytest.importorskip("cvxpy")
    net = network(two_disk_cell(np.radians(deg)), 2)
    r = SOCP().mu_min(net)
    # bisection rtol 1e-8 and a centred certificate: 1e-7 (measured 1e-9)
    assert checked(r, net) == pytest.approx(np.tan(np.radians(deg)), rel=1e-7)


def test_socp_infeasible():
    pytest.importorskip("cvxpy")
    r = SOCP().mu_min(network(isolated_triangle(), 2))
    assert r.mu_min == math.inf and r.status == "infeasible"


def _agree(net):
    """lp and socp on one network, both certificates checked, to the issue's 1e-6
    (absolute).  Measured on these networks: |socp - lp| <= 3.8e-8 (table in
    docs/stability.md).  socp's certificate can never be below lp's proven lower
    end, and socp's own lower end must not be above lp's certificate (1e-12
    relative: round-off of the ratios)."""
    pytest.importorskip("cvxpy")
    a = LP().mu_min(net)
    b = SOCP().mu_min(net)
    checked(b, net, tol=1e-8)
    assert b.mu_min == pytest.approx(a.mu_min, abs=1e-6)
    assert b.mu_min >= a.info["mu_lower"] * (1 - 1e-12)
    assert b.info["mu_lower"] <= a.mu_min * (1 + 1e-12)


@pytest.mark.parametrize("m", [1, 2, 4])
def test_lp_and_socp_agree(networks30, m):
    _agree(networks30[m])


@pytest.mark.parametrize("m", [1, 4])
def test_lp_and_socp_agree_second_packing(m):
    _agree(order_m_network(network(jammed_onset_packing(30, 1), 3), m, seed=m, min_contacts=2))


@pytest.mark.slow
@pytest.mark.parametrize("m", [1, 2, 4])
def test_lp_and_socp_agree_n128(m):
    _agree(order_m_network(network(jammed_onset_packing(128, 0), 3), m, seed=m, min_contacts=2))


def _lp_backbone_forces(net):
    """(balance problem, lp's certificate as a backbone vector with max f_n = 1)."""
    prob = balance_problem(net)
    a = LP().mu_min(net)
    f = np.concatenate([a.f_n[prob.contacts], a.f_t[prob.contacts]])
    return prob, f / f[:prob.k].max()


def test_certificate_repair_gives_exact_balance(networks30):
    # exact lp forces plus solver-level noise (1e-9), and 1e-10 on the contacts lp
    # leaves unloaded: the repair unloads those (below zero_force = 1e-8), keeps
    # f_n >= 0 and removes the balance residual to round-off (1e-13, forces of order 1)
    net = networks30[4]
    prob, f = _lp_backbone_forces(net)
    k = prob.k
    unloaded = np.flatnonzero(f[:k] == 0.0)
    assert unloaded.size >= 2
    rng = np.random.default_rng(0)
    noisy = f + 1e-9 * rng.standard_normal(f.size)
    noisy[unloaded], noisy[k + unloaded] = 1e-10, 1e-10
    assert np.max(np.abs(prob.matrix @ noisy)) > 1e-10
    g = repair_certificate(prob, noisy, zero_force=1e-8)
    assert np.max(np.abs(prob.matrix @ g)) <= 1e-13
    assert np.all(g[:k] >= 0.0)
    assert np.all(g[unloaded] == 0.0) and np.all(g[k + unloaded] == 0.0)
    assert np.max(np.abs(g - f)) <= 1e-7   # a correction of the order of the noise


def test_certificate_repair_keeps_large_negative_forces(networks30):
    # balanced forces with one clearly attractive contact (a null-space move of the
    # lp forces): the repair does not "unload" it into a certificate; it stays
    # negative and the check reports it.  tangential=False repairs over f_n only.
    net = networks30[4]
    prob, f = _lp_backbone_forces(net)
    k = prob.k
    basis = prob.null_space()
    v = basis[:, 0]
    c = int(np.argmax(np.abs(v[:k])))
    bad = f + (-0.5 - f[c]) / v[c] * v          # balanced, f_n[c] = -0.5
    assert np.max(np.abs(prob.matrix @ bad)) < 1e-12 and bad[c] == pytest.approx(-0.5)
    g = repair_certificate(prob, bad, zero_force=1e-8)
    assert g[c] == pytest.approx(-0.5)
    fn, ft = prob.split(g)
    assert check_certificate(net, fn, ft).min_fn < 0.0
    h = repair_certificate(prob, f, zero_force=1e-8, tangential=False)
    assert np.all(h[k:] == 0.0)


def test_mu_min_prints_nothing(networks30, capfd):
    # HiGHS's banner ("Running HiGHS ...") goes to the C-level stdout: capfd, not capsys
    net = networks30[2]
    LP().mu_min(net)
    LP({"backend": "linprog"}).mu_min(net)
    out, _ = capfd.readouterr()
    assert out == ""


def test_results_carry_the_estimators_parameters(networks30):
    net = networks30[1]
    for est in (LP({"rtol": 1e-7}), MC({"n_moves": 100, "seed": 3})):
        r = est.mu_min(net)
        assert r.params == est.params.model_dump(mode="json")
    assert LP({"rtol": 1e-7}).mu_min(net).params["rtol"] == 1e-7


@pytest.mark.parametrize("seed", range(4))
def test_first_positive_root_of_cubics_with_known_roots(seed):
    # p(t) = s (t - r1)(t - r2)(t - r3) (or a quadratic, or a real root and a complex
    # pair) with p(0) > 0: the smallest positive real root, to 1e-12 relative (the
    # bracket is closed to 4 eps; well separated roots), None when there is none
    rng = np.random.default_rng(seed)
    root = lp_module.first_positive_root
    for _ in range(2000):
        kind = rng.integers(3)
        if kind == 0:
            r = np.sort(rng.uniform(-3, 3, 3) * 10.0 ** rng.uniform(-3, 1, 3))
            if np.min(np.abs(np.diff(r))) < 1e-2 * np.max(np.abs(r)) or np.any(np.abs(r) < 1e-6):
                continue
            coef = np.poly(r)
        elif kind == 1:
            r = rng.uniform(-3, 3, 2)
            if abs(r[0] - r[1]) < 1e-2 or np.any(np.abs(r) < 1e-3):
                continue
            coef = np.concatenate([[0.0], np.poly(r)])
        else:
            x, a, b = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.1, 3)
            if abs(x) < 1e-3:
                continue
            r = np.array([x])
            coef = np.polymul([1.0, -x], [1.0, -2 * a, a * a + b * b])
        coef = coef * (1.0 if coef[-1] > 0 else -1.0) * rng.uniform(0.1, 10)
        positive = r[r > 0]
        got = root(*coef)
        if positive.size == 0:
            assert got is None
        else:
            assert got == pytest.approx(positive.min(), rel=1e-12)


def test_solve_lp_agrees_with_scipy_linprog_on_random_lps():
    # the direct HiGHS call of plugins.stability.highs (used by the spring network's
    # frictional margin) against scipy.optimize.linprog (the same library): the same
    # status, and the same optimum to 1e-9 (HiGHS's default tolerances, 1e-7 on
    # feasibility, on O(1) data)
    import scipy.sparse
    from scipy.optimize import linprog

    from plugins.stability.highs import solve_lp
    rng = np.random.default_rng(5)
    statuses = set()
    for _ in range(60):
        m, n = int(rng.integers(1, 8)), int(rng.integers(2, 10))
        a = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.6)
        lower, upper = -rng.uniform(0, 2, n), rng.uniform(0, 2, n)
        if rng.random() < 0.3:
            upper[:] = np.inf
        b = a @ rng.uniform(-1, 1, n) + (rng.normal(size=m) if rng.random() < 0.3 else 0.0)
        c = rng.normal(size=n)
        ref = linprog(c, A_eq=a, b_eq=b, bounds=list(zip(lower, upper)), method="highs")
        csc = scipy.sparse.csc_matrix(a)
        status, x, value = solve_lp(c, csc.indptr, csc.indices, csc.data, lower, upper, b, b)
        want = {0: "optimal", 2: "infeasible", 3: "unbounded"}[ref.status]
        assert status == want
        statuses.add(status)
        if status == "optimal":
            assert value == pytest.approx(ref.fun, abs=1e-9, rel=1e-9)
            assert np.max(np.abs(a @ x - b)) <= 1e-7
    assert statuses == {"optimal", "infeasible", "unbounded"}


def test_proof_trial_closes_the_gap_test_for_certain():
    # the proof trial below a certificate at hi: an infeasible landing there makes
    # lo = trial, and the gap test must then pass, for every hi from mu = 1e-6 to 1e3
    # (no round-off escape: aimed at the full tolerance it failed on 40-70 % of these,
    # and at 99 % of it with rtol 1e-12 on 4 %, where the tolerance is a few ulps of
    # the angle; each failure costs one or two more LPs)
    rng = np.random.default_rng(3)
    for params in ({}, {"rtol": 1e-6, "atol": 1e-10}, {"rtol": 1e-12, "atol": 0.0}):
        est = LP(params)
        for hi in np.arctan(10.0 ** rng.uniform(-6, 3, 20000)):
            lo = est._proof(hi)
            assert lo < hi and est._gap_ok(lo, hi)
        # at the default tolerance the share alone closes it (the ulp steps never run)
        if not params:
            assert all(est._proof(h) == est._below(h, est.PROOF_SHARE) for h in np.arctan(10.0 ** rng.uniform(-6, 3, 2000)))


# ------------------------------------------------ a start near the answer
@pytest.mark.parametrize("m", [1, 2, 4])
@pytest.mark.parametrize("factor", [1.0, 1.005, 0.97, 3.0, 0.2, 1e-6])
def test_a_start_near_mu_min_gives_mu_min_to_the_tolerance(networks30, m, factor):
    """mu_min_near: any hint, good (1, +-0.5 %, -3 %) or bad (3x, 0.2x, 1e-6),
    gives a checked certificate within rtol-plus-tolerance of mu_min's and a
    proven lower end below both; a good one needs fewer LPs."""
    net = networks30[m]
    est = LP()
    plain = est.mu_min(net)
    near = est.mu_min_near(net, plain.mu_min * factor)
    assert near.status == plain.status == "optimal"
    mu = checked(near, net)
    assert mu == pytest.approx(plain.mu_min, rel=3e-8)
    assert near.info["mu_lower"] <= min(mu, plain.mu_min)
    assert mu - near.info["mu_lower"] <= 3e-8 * mu
    if factor in (1.0, 1.005):
        assert near.info["lp_solves"] < plain.info["lp_solves"]


def test_a_start_near_a_frictionless_network_still_proves_mu_min_zero(onset30):
    """A hint above zero on a network that normal forces balance: the first
    trial is feasible, phi = 0 is solved next, and mu_min is 0 exactly."""
    net = network(onset30, 3)
    est = LP()
    assert est.mu_min(net).mu_min == 0.0
    near = est.mu_min_near(net, 0.3)
    assert near.mu_min == 0.0 and near.info["phase"] == "frictionless"


def test_a_start_of_zero_inf_or_nan_is_no_start(networks30):
    est = LP()
    plain = est.mu_min(networks30[2])
    for bad in (0.0, -1.0, math.inf, math.nan):
        r = est.mu_min_near(networks30[2], bad)
        assert r.mu_min == plain.mu_min and r.info["lp_solves"] == plain.info["lp_solves"]


def test_onto_cone_raises_only_shortfalls_within_the_tolerance():
    """Forces [f_n | f_t] at the trial angle phi: a lightly loaded contact
    short of the cone by the LP tolerance's order (its ratio 0.5 % above) is
    raised exactly onto it; one short by more (a real violation), one well
    loaded whose ratio is above by less than rtol, and those inside are
    left alone."""
    tol, phi = 1e-10, math.atan(1.5)
    t = math.tan(phi)
    fn = np.array([1.0, 1e-8, 2e-8, 0.5, 1.0])
    # inside, tiny short, big short, on the cone, 5e-10 short on f_n = 1 (5e-10 relative)
    ft = np.array([0.5 * t, -(1e-8 + 5e-11) * t, 3e-8 * t, 0.5 * t, (1.0 + 5e-10) * t])
    out, n = lp_module.onto_cone(np.concatenate([fn, ft]), 5, phi, tol, 1e-8)
    assert n == 1
    assert out[1] == pytest.approx(abs(ft[1]) / t, rel=1e-15) and abs(ft[1]) / out[1] <= t * (1 + 1e-15)
    assert np.array_equal(out[[0, 2, 3, 4]], fn[[0, 2, 3, 4]]) and np.array_equal(out[5:], ft)
    same, n0 = lp_module.onto_cone(np.concatenate([fn, ft]), 5, 0.0, tol, 1e-8)
    assert n0 == 0
