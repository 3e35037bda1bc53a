"""mu_min of sphere networks (d = 3): socp exact, lp_pyramid's proven bracket.

Networks with a known answer, built by hand in a periodic cell
(constructions shared with tests/test_packing_3d.py):

* the compressed one-cell-per-side FCC crystal (32 spheres, 12 contacts
  each): equal normal forces balance it, mu_min = 0 exactly;
* the closed zigzag chain: every sphere has two contacts whose normals make
  angle theta with the chain, its only self-stress is compression along x,
  so the forces are fixed up to scale and mu_min = tan(theta) exactly;
* the same chain with one sphere lifted out of the plane: its contact
  points are no longer collinear, no self-stress exists, mu_min = inf;
* random overlapping bidisperse spheres (generic geometry, finite mu_min
  of order 1-10), where socp is compared with the lp bracket;
* two stored networks (tests/data/socp_3d_cases.npz, made by
  tests/data/make_socp_3d_cases.py) on which socp once counted an
  inaccurate solve as unstable: the N = 64 bench network seed 2 and a
  jammed N = 16 packing with monte_carlo's checked certificate.

Every tolerance says where it comes from.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from framework.physics.balance import balance_problem, check_certificate
from framework.physics.packing import ContactNetwork, Packing
from framework.plugins import default_registry

from packing_factory import fcc_packing
from test_packing_3d import random_spheres, zigzag

pytest.importorskip("cvxpy")

#: socp bisects in the angle to rtol = 1e-8 in mu; its certificate is an upper
#: bound and its own ratio, so it is within 1e-8 (relative) of an exact answer
#: whenever the decisions are exact (measured: 1e-15 on the zigzag chains, the
#: Dinkelbach jump lands on the exact value)
SOCP_RTOL = 1e-8


def estimator(name, **params):
    return default_registry().get("stability", name)(params)


def chain(theta):
    return ContactNetwork.from_packing(zigzag(6, theta), 2)


def broken_chain():
    """The zigzag with sphere 2 lifted by 0.02 in z: all six contacts remain
    (distance sqrt(0.999^2 + 0.02^2) < 1), the contact points leave the line
    the forces must follow, and the balance matrix has full column rank
    (smallest singular value 5e-3, no self-stress)."""
    p = zigzag(6, 0.3)
    pos = p.positions.copy()
    pos[2, 2] += 0.02
    return ContactNetwork.from_packing(Packing(pos, p.diameters, p.box), 2)


def random_network(seed):
    return ContactNetwork.from_packing(random_spheres(32, 0.7, seed), 3)


def assert_certificate(net, r, mu):
    """The returned forces are what the result says: balanced (residual
    1e-12 of max f_n: the repair leaves ~1e-15), f_n >= 0, sum f_n = 1
    (1e-12: a rescaling) and their own largest Euclidean ratio is mu_min
    (recomputed, so equal to rounding, 1e-12)."""
    cert = check_certificate(net, r.f_n, r.f_t)
    assert r.f_t.shape == (len(net.pairs), 3)
    assert cert.residual < 1e-12 and cert.min_fn >= 0.0
    assert abs(np.sum(r.f_n) - 1.0) < 1e-12
    assert cert.max_ratio == pytest.approx(mu, rel=1e-12, abs=1e-15)


# --------------------------------------------------------------------------
# socp: exact in 3D
# --------------------------------------------------------------------------
def test_socp_solves_three_dimensions():
    assert estimator("socp").dimensions == (2, 3)


def test_socp_compressed_fcc_needs_no_friction():
    """Every contact of the squeezed FCC crystal carries the same normal
    force (cubic symmetry), so mu = 0 is tried first and succeeds; the
    certificate is exactly frictionless (the repair uses the f_n columns)."""
    net = ContactNetwork.from_packing(fcc_packing(2), 3)
    r = estimator("socp").mu_min(net)
    assert r.status == "optimal" and r.mu_min == 0.0
    assert np.all(r.f_t == 0.0)
    assert_certificate(net, r, 0.0)


@pytest.mark.parametrize("theta", [0.1, 0.3, 0.7])
def test_socp_zigzag_needs_exactly_tan_theta(theta):
    """The chain's forces are unique up to scale, with |f_t|/f_n = tan(theta)
    at every contact: socp must land there to its bisection tolerance, the
    forces must be the compression along x (f_n = cos theta / sum, 1e-9:
    the bisection's forces before the final rescaling are exact to the
    tolerance of mu), and the bisection's lower end must not pass it."""
    net = chain(theta)
    r = estimator("socp").mu_min(net)
    assert r.status == "optimal"
    assert r.mu_min == pytest.approx(math.tan(theta), rel=SOCP_RTOL)
    assert r.info["mu_lower"] <= math.tan(theta) * (1 + 1e-12)
    np.testing.assert_allclose(r.f_n, np.full(6, 1 / 6), rtol=1e-9)
    assert_certificate(net, r, r.mu_min)


def test_socp_the_broken_chain_is_infeasible():
    r = estimator("socp").mu_min(broken_chain())
    assert r.status == "infeasible" and r.mu_min == math.inf


def test_socp_uses_the_euclidean_cone_not_a_box():
    """On the zigzag at theta = 0.7 the tangential forces are split over
    both basis vectors (the test of tests/test_packing_3d.py shows the
    larger component is below 0.99 |f_t|): a program on the box
    max(|f_1|, |f_2|) <= mu f_n would accept mu < tan(theta).  socp at
    mu_max = 0.99 tan(theta) finds nothing."""
    theta = 0.7
    r = estimator("socp", mu_max=0.99 * math.tan(theta)).mu_min(chain(theta))
    assert r.status == "infeasible" and r.mu_min == math.inf


@pytest.mark.parametrize("seed", [0, 1])
def test_socp_random_networks_give_checked_certificates(seed):
    """Generic networks with finite mu_min (1.7 and 2.3): an optimal status
    and a checked certificate.  Seed 0 is one where clarabel's first answer
    at mu_max = 1e6 (angle form) is inaccurate (rejected): a retry with
    another formulation decides it (measured: the force form without
    equilibration, info["decided_by_retry"]), or else the estimator steps
    down by factors of 100 (info["mu_top"] < 1e6)."""
    net = random_network(seed)
    r = estimator("socp").mu_min(net)
    assert r.status == "optimal" and 0.5 < r.mu_min < 10.0
    assert r.info["mu_lower"] <= r.mu_min
    assert_certificate(net, r, r.mu_min)
    if seed == 0:
        assert r.info["mu_top"] < 1e6 or r.info["decided_by_retry"] >= 1


# --------------------------------------------------------------------------
# lp_pyramid: the inscribed / circumscribed polyhedral bracket
# --------------------------------------------------------------------------
#: slack of the bracket's ratio bound (1 + rtol) / cos(pi/K): the root finder's
#: rtol = 1e-8 plus a certificate's excess over its trial angle on lightly loaded
#: contacts (~lp_tolerance / f_n, measured up to 2e-8 relative in 2D, 7e-9 here)
RATIO_SLACK = 1e-7


def bound(k):
    return 1.0 / math.cos(math.pi / k)


def assert_bracket(r, k):
    """mu_lower <= mu_min <= mu_pyramid and mu_min / mu_lower <= 1/cos(pi/K)."""
    lo, up = r.info["mu_lower"], r.info["mu_pyramid"]
    assert r.status == "bracket" and r.info["facets"] == k
    assert r.info["bracket_bound"] == pytest.approx(bound(k), rel=1e-15)
    assert 0.0 < lo <= r.mu_min <= up * (1 + 1e-12)
    assert up / lo <= bound(k) * (1 + RATIO_SLACK)


def test_lp_pyramid_is_for_three_dimensions_only():
    est = estimator("lp_pyramid")
    assert est.dimensions == (3,) and est.params.facets == 16
    with pytest.raises(ValueError, match=r"'lp_pyramid' solves d in \(3,\), not a 2D network"):
        from packing_factory import network, two_disk_cell
        est.mu_min(network(two_disk_cell(0.3), 2))
    for bad in (2, 0, 1025):
        with pytest.raises(ValueError):
            estimator("lp_pyramid", facets=bad)


def test_lp_pyramid_compressed_fcc_is_exactly_frictionless():
    """G(0) = 0: normal forces alone balance the crystal; mu_min = 0 is then
    exact (a frictionless certificate), so the status is optimal, not a bracket."""
    net = ContactNetwork.from_packing(fcc_packing(2), 3)
    r = estimator("lp_pyramid", facets=4).mu_min(net)
    assert r.status == "optimal" and r.mu_min == 0.0 and r.info["mu_lower"] == 0.0
    assert np.all(r.f_t == 0.0)
    assert_certificate(net, r, 0.0)


@pytest.mark.parametrize("k", [3, 4, 8, 16])
@pytest.mark.parametrize("theta", [0.1, 0.7])
def test_lp_pyramid_brackets_the_zigzag(theta, k):
    """The chain's forces are unique up to scale, so the certificate is the
    compression itself: its Euclidean ratio is tan(theta) (1e-8: the LP's
    feasibility tolerance 1e-10 on forces of mean 1, and rtol), whatever K;
    the bracket's ends enclose it and obey the ratio bound."""
    net = chain(theta)
    r = estimator("lp_pyramid", facets=k).mu_min(net)
    assert_bracket(r, k)
    assert r.mu_min == pytest.approx(math.tan(theta), rel=1e-8)
    assert r.info["mu_lower"] <= math.tan(theta) * (1 + 1e-12)
    assert_certificate(net, r, r.mu_min)


def test_lp_pyramid_the_broken_chain_is_infeasible():
    r = estimator("lp_pyramid").mu_min(broken_chain())
    assert r.status == "infeasible" and r.mu_min == math.inf


@pytest.fixture(scope="module")
def socp_random():
    return {seed: estimator("socp").mu_min(random_network(seed)) for seed in (0, 1, 2)}


@pytest.mark.parametrize("k", [4, 8, 16, 64])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lp_pyramid_bracket_contains_socp_and_narrows_as_one_over_cos(socp_random, seed, k):
    """On generic networks (mu_min 1.7, 2.3 and 8.1): socp's exact value lies
    in the bracket and the bracket's width obeys 1/cos(pi/K) (1.414 at K = 4,
    1.0012 at K = 64).  mu_lower is a proof (<= the true value) and socp's a
    certificate (>= it), so mu_lower <= socp needs only the LP's tolerance
    (1e-8 relative); socp <= lp's certificate needs socp's own bisection
    gap (rtol 1e-8; measured 1e-8 on seed 2) to be small against the
    bracket (7.5e-5 relative at K = 256, larger below)."""
    net = random_network(seed)
    r = estimator("lp_pyramid", facets=k).mu_min(net)
    assert_bracket(r, k)
    assert_certificate(net, r, r.mu_min)
    exact = socp_random[seed]
    assert exact.status == "optimal"
    assert r.info["mu_lower"] <= exact.mu_min * (1 + 1e-8)
    assert exact.mu_min <= r.mu_min * (1 + 1e-8)


def test_lp_pyramid_methods_agree_and_the_slope_is_the_finite_difference():
    """newton and bisection find the same pyramid optimum m* (to rtol, 1e-8,
    each), bisection with more LPs; and the envelope-theorem slope -D of the
    pyramid LP below m* matches a forward difference of G (rel 1e-4, the
    2D edge model's tolerance: step 1e-7 against G's curvature)."""
    from framework.physics.balance import balance_problem
    from plugins.stability.cone_lp import PyramidConeModel

    net = random_network(1)
    a = estimator("lp_pyramid", facets=8).mu_min(net)
    b = estimator("lp_pyramid", facets=8, method="bisection").mu_min(net)
    assert a.info["mu_pyramid"] == pytest.approx(b.info["mu_pyramid"], rel=2e-8)
    assert b.info["lp_solves"] > a.info["lp_solves"]
    model = PyramidConeModel(balance_problem(net), 1e-10, 8)
    phi_star = math.atan(a.info["mu_pyramid"])
    for phi in (0.3 * phi_star, 0.9 * phi_star):
        s, t = model.solve(phi), model.solve(phi + 1e-7)
        assert s.value > 1e-6
        assert (t.value - s.value) / 1e-7 == pytest.approx(-s.descent, rel=1e-4)
    above = model.solve(1.001 * phi_star)
    assert above.value <= 1e-10
    f = model.clean(above.forces, 1e-9)
    assert model.angle(f) <= 1.001 * phi_star * (1 + 1e-6)


def test_a_capped_warm_simplex_is_redone_by_interior_point():
    """A solve that hits the simplex iteration cap (forced here with a cap of
    1) is redone from no basis by IPM with crossover and gives the same G
    (1e-9 absolute: two HiGHS optima at feasibility tolerance 1e-10, forces
    of mean 1) and the same slope (1e-6 relative: duals of the same vertex or
    of an equivalent one)."""
    from framework.physics.balance import balance_problem
    from plugins.stability.cone_lp import PyramidConeModel

    prob = balance_problem(random_network(1))
    free, capped = PyramidConeModel(prob, 1e-10, 8), PyramidConeModel(prob, 1e-10, 8)
    capped._h.setOptionValue("simplex_iteration_limit", 1)
    for phi in (0.5, 1.0):
        a, b = free.solve(phi), capped.solve(phi)
        assert b.value == pytest.approx(a.value, abs=1e-9)
        assert b.descent == pytest.approx(a.descent, rel=1e-6)
    assert free.n_capped == 0 and capped.n_capped == 2 and capped.n_ipm == 2


# --------------------------------------------------------------------------
# socp where clarabel's decisions are inaccurate (tests/data/socp_3d_cases.npz)
# --------------------------------------------------------------------------
CASES = Path(__file__).parent / "data" / "socp_3d_cases.npz"


def stored_network(name):
    """A network of tests/data/socp_3d_cases.npz, field by field."""
    z = np.load(CASES)
    fields = {key.split("/", 1)[1]: z[key] for key in z.files if key.startswith(name + "/")
              and not key.startswith(name + "/mc_")}
    fields["min_contacts"] = int(fields["min_contacts"])
    return ContactNetwork(**fields)


def assert_inside(r, proof):
    """socp's value inside lp_pyramid's proven bracket: above its lower end (a
    proof; 1e-8 relative, the LP's tolerance) and at most its checked
    certificate (1e-8: socp's rtol, which is far below the bracket's width,
    1/cos(pi/K) - 1 = 2e-2 at K = 16).  socp's own lower end (a clarabel
    decision) must not pass its own certificate, nor lp_pyramid's."""
    assert proof.info["mu_lower"] <= r.mu_min * (1 + 1e-8)
    assert r.mu_min <= proof.mu_min * (1 + 1e-8)
    assert r.info["mu_lower"] <= min(r.mu_min, proof.mu_min) * (1 + 1e-12)


def test_socp_is_inside_the_proven_bracket_where_a_decision_is_inaccurate():
    """The N = 64 bench network seed 2 (`bench_mu_min_3d.py:sphere_network(64, 2)`):
    the first bisection step, mu = 0.9999, is stable (V = 156) but clarabel's
    force-form answer is "optimal_inaccurate" with a balance residual 2.5e-7
    of max f_n, rejected.  socp counted it unstable and returned 0.9999
    "optimal"; the proven bracket (K = 16) is [0.3884, 0.3961].  Now the retry
    in the null-space form decides it and socp gives 0.39306660 (measured,
    8.7e-9 above its lower end), inside the bracket.
    Either that, or a status that does not claim optimality.  ~7 s (socp
    2-4 s, lp_pyramid 2-3.5 s)."""
    net = stored_network("bench64s2")
    r = estimator("socp").mu_min(net)
    proof = estimator("lp_pyramid", facets=16).mu_min(net)
    assert_certificate(net, r, r.mu_min)
    assert r.status in ("optimal", "inexact")
    if r.status == "optimal":
        assert_inside(r, proof)
    else:
        assert proof.info["mu_lower"] <= r.mu_min * (1 + 1e-8)


def test_socp_agrees_with_monte_carlo_on_a_jammed_packing():
    """Cundall-Strack spheres at jamming onset (N = 16, mu = 0.3, trial 0):
    monte_carlo's stored certificate, checked here, has ratio 0.28659221620.
    socp returned 0.2865956 (1.2e-5 above it): near mu_min clarabel's stable
    answers violate the cones by 1-2.4e-8 (> accept_tolerance 1e-8) and were
    counted unstable, pushing mu_lower past the certificate.  Now they are
    retried (the null-space form decides them) and socp must agree: not
    above the certificate by more than its rtol (1e-8; measured 3.8e-9, the
    final certificate's repair noise) and its lower end not above it at all
    (1e-12: rounding; measured 1.7e-9 below)."""
    z = np.load(CASES)
    net = stored_network("jammed16")
    mc = check_certificate(net, z["jammed16/mc_f_n"], z["jammed16/mc_f_t"])
    assert mc.residual < 1e-12 and mc.min_fn >= 0.0
    assert mc.max_ratio == pytest.approx(0.28659221620, abs=1e-11)
    r = estimator("socp").mu_min(net)
    assert r.status == "optimal"
    assert_certificate(net, r, r.mu_min)
    assert r.mu_min <= mc.max_ratio * (1 + SOCP_RTOL)
    assert r.info["mu_lower"] <= mc.max_ratio * (1 + 1e-12)


def test_a_badly_scaled_retry_at_large_mu_does_not_prove_a_jammed_network_unstable():
    """Cundall-Strack spheres at jamming onset (N = 32, mu = 1, trial 1, with
    free spins: N_c = 53 < 2N' = 54).  monte_carlo's stored certificate has
    ratio 0.912; lp_pyramid (K = 16) proves [0.9046, 0.9199].  At mu_top =
    1e6 the angle form's answer was rejected and the null-space retry, in
    force variables (the badly scaled form the angle form replaces above
    100), came back "optimal" with V < 1/2: socp said "infeasible".  Now such
    a V < 1/2 decides nothing, the decision steps down, and socp gives
    0.9119865 (measured), inside the bracket and below the certificate."""
    z = np.load(CASES)
    net = stored_network("jammed32s1")
    mc = check_certificate(net, z["jammed32s1/mc_f_n"], z["jammed32s1/mc_f_t"])
    assert mc.residual < 1e-12 and mc.min_fn >= 0.0 and mc.max_ratio < 1.0
    r = estimator("socp").mu_min(net)
    assert r.status == "optimal" and math.isfinite(r.mu_min)
    assert_certificate(net, r, r.mu_min)
    assert r.mu_min <= mc.max_ratio * (1 + SOCP_RTOL)
    assert_inside(r, estimator("lp_pyramid", facets=16).mu_min(net))


@pytest.mark.parametrize("seed", range(3, 13))
def test_socp_is_inside_the_proven_bracket_on_random_networks(seed):
    """Ten more random 32-sphere networks (mu_min 1.2-14): socp is a checked
    certificate inside lp_pyramid's bracket (K = 16, assert_inside).
    "optimal": within 2 rtol of its own lower end (measured: all 10, up to
    1.1e-8; 23 decisions over the ten were decided by a retry, in 28
    retried solves).  "inexact" is allowed, with its undecided interval inside the
    bracket and below the value (without the null-space retry, seeds 6 and
    12 were, at 3.1e-6 and 7.1e-8 relative).  Before the fix seed 6 came out
    "optimal" at 4.7187425, 1.9e-5 above today's 4.7186543, with mu_lower
    above its own value.  ~1-2 s each."""
    net = random_network(seed)
    r = estimator("socp").mu_min(net)
    proof = estimator("lp_pyramid", facets=16).mu_min(net)
    assert_certificate(net, r, r.mu_min)
    assert r.status in ("optimal", "inexact")
    assert_inside(r, proof)
    if r.status == "inexact":
        lo, hi = r.info["undecided"]
        assert proof.info["mu_lower"] <= hi * (1 + 1e-8) and lo <= proof.mu_min
        assert lo <= hi <= r.mu_min * (1 + 1e-12)
    else:
        # exact to its rtol: the bisection's gap (rtol) plus the centering's offset
        # (lo (1 + 1e-8) when it succeeds): 2 rtol; measured up to 1.1e-8
        assert r.mu_min <= r.info["mu_lower"] * (1 + 2 * SOCP_RTOL)


def test_socp_left_undecided_says_inexact_not_optimal(monkeypatch):
    """The honest end of the undecided path, forced: without retries and with
    no budget for undecided frictions, the first rejected decision inside
    (mu_lower, hi) on the jammed packing stops the bisection.  The status is
    then "inexact", never "optimal"; mu_min is still a checked certificate;
    info["undecided"] = [mu_lower, hi] holds the true value: mu_lower not
    above monte_carlo's certificate (1e-12, rounding), hi not above socp's
    own certificate (1e-12)."""
    import plugins.stability.socp as socp_module

    monkeypatch.setattr(socp_module, "RETRIES", ())
    monkeypatch.setattr(socp_module, "MAX_UNDECIDED", 0)
    z = np.load(CASES)
    net = stored_network("jammed16")
    mc = check_certificate(net, z["jammed16/mc_f_n"], z["jammed16/mc_f_t"]).max_ratio
    r = estimator("socp").mu_min(net)
    assert r.status == "inexact"
    assert_certificate(net, r, r.mu_min)
    lo, hi = r.info["undecided"]
    assert lo == r.info["mu_lower"] and lo <= mc * (1 + 1e-12)
    assert lo < hi <= r.mu_min * (1 + 1e-12)
    assert r.info["undecided_mu"] and all(u > lo for u in r.info["undecided_mu"])
