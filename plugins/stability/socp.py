"""StabilityEstimator ``socp``: mu_min with second-order friction cones
(cvxpy + clarabel, the optional extra ``socp``), for disks and spheres.

Same problem as :mod:`plugins.stability.lp`: balance ``A f = 0``
(:mod:`framework.physics.balance`), ``f_n >= 0``, and the smallest mu with
``||f_t|| <= mu f_n`` at every contact; the certificate is returned with
``sum f_n = 1``.  In 2D ``||f_t|| = |f_t|`` (two half-planes).  In 3D f_t
is the pair ``(f_1, f_2)`` of components in the contact's tangent basis
(:func:`framework.physics.balance.tangent_basis`, orthonormal, so its
Euclidean norm is that of the lab-frame tangential force) and the Coulomb
cone ``sqrt(f_1^2 + f_2^2) <= mu f_n`` is a true second-order cone: the
same programs below are then exact for spheres, not an approximation of
their cone (cvxpy ``SOC`` constraints, one 3-dimensional cone per contact).
Everything else (decision, checks, repair, centering) is the same in both
dimensions, with ``|.|`` read as the Euclidean norm of the d - 1 components,
except where clarabel's accuracy in 3D asked for more (measured on random
32-sphere networks, see :func:`_decision_program`):

* mu_min = inf is proven by one LP first (:func:`_some_balance`: no
  balancing forces with f_n >= 0 at all, tangential forces free), not by a
  clarabel decision at mu_max;
* above ``ANGLE_FORM_ABOVE`` = 100 the program is written in the angle
  (``f_n = cos(phi) a``, ``f_t = sin(phi) b``), below it in the forces;
* a solve's violations are measured relative to its largest f_n (in 2D the
  program's bound f_n <= 1 makes the absolute test the same thing);
* when no formulation decides at mu_max (see "Undecided" below; at 1e6 the
  angle form's answer is often inaccurate, the force form without
  equilibration decides), it is retried at mu_max / 100, / 10^4, ... down
  to 1 (stable there is stable at mu_max; ``info["mu_top"]`` is the
  friction that decided it); unstable at such a lower mu decides nothing
  above it and the status is "failed".

In both dimensions a certificate whose checked residual exceeds
``CERTIFICATE_RESIDUAL`` = 1e-10 of max f_n is "failed", never "optimal"
(the repair leaves ~1e-15).

Decision problem.  At fixed mu the conic program::

    V(mu) = max sum f_n   s.t.  A f = 0,  0 <= f_n <= 1,  ||f_t|| <= mu f_n

is always feasible (f = 0) and bounded, so clarabel never has to certify
infeasibility.  ``V(mu) = 0`` when the network is unstable at mu, and
``V(mu) >= 1`` when it is stable (any balancing forces, scaled to
``max f_n = 1``, are feasible): V jumps at mu_min, and the threshold
``V >= 1/2`` separates the two cases with a margin of order one.  (The
earlier formulation, ``min s`` with ``|f_t| <= mu f_n + s`` and fixed
``sum f_n``, has ``s = 0`` exactly on a whole interval above mu_min whenever
the optimum leaves contacts unloaded; deciding ``s <= tolerance`` there put
the bisection up to ~4e-6 off.)

Checked, not trusted.  A solve counts as *stable at mu* only when V >= 1/2
and the returned forces themselves satisfy balance, ``f_n >= 0`` and the
cones to ``accept_tolerance`` (absolute, forces of largest ``f_n = 1``).
Clarabel's ``optimal_inaccurate`` solutions near mu_min typically violate
the cones by ~1e-6 with V ~ 70 (measured at N = 128); counting them stable
moved the bracket ~1e-7 below the exact mu_min, so they are rejected unless
their violations are small.

Undecided.  A rejected solve is not a proof of anything: it is neither
stable nor unstable.  (Counting it unstable, as this estimator once did,
moved the bisection's lower end past the true mu_min while the status
stayed "optimal": on the N = 64 network seed 2 of
benchmarks/bench_mu_min_3d.py the very first step, mu = 0.9999 with
V = 156, had a balance residual 2.5e-7 of max f_n, and socp returned 0.9999
against lp_pyramid's proven [0.3884, 0.3961]; on a jammed N = 16 packing
cone violations of 1-2.4e-8 just above mu_min left it 1.2e-5 above
monte_carlo's checked certificate.)  Only an *optimal* solve with V < 1/2
counts as unstable.  Any other answer ("rejected", or a solver failure) is
retried with the formulations of ``RETRIES`` in turn until one decides:

* ``null``: the program over ``f = N c``, N an orthonormal basis of the
  self-stresses (SVD of the dense balance matrix, computed once, when first
  needed): no equality constraints, balance exact to round-off.  Measured:
  it decides where all the others are "optimal_inaccurate" (jammed 16-sphere
  packings, 2-10 null directions, just above mu_lower), and it is too slow
  to be the first form on overcompressed networks (N = 64 bench network,
  180 directions: 47 s against 3 s);
* the force form with every balance row scaled to unit norm
  (:func:`_unit_rows`: same constraints, other conditioning; it decides the
  0.9999 step above, residual 3e-11);
* the force form without clarabel's equilibration (it decides mu = 1e6 on
  random 32-sphere networks where the angle form is inaccurate);
* in 3D the angle form.

A friction none decides is *undecided*: lo does not move, and the
bisection goes on in the widest gap (in the angle) between lo, the
undecided frictions inside (lo, hi), and hi (without undecided frictions,
the plain bisection, unchanged).  Deciding a friction on either side of an
undecided one makes it irrelevant, since V is non-decreasing.  The forces
of a rejected solve are still repaired: if they pass the certificate test
they lower hi to their ratio, and they serve as the support of centering.
If undecided frictions still separate lo from hi when the gaps are below a
quarter of the tolerance, or after ``MAX_UNDECIDED`` of them, the status is
"inexact": mu_min is still the checked certificate (an upper bound),
``info["undecided"] = [mu_lower, hi]`` is the interval clarabel could not
decide (hi: the smallest friction decided stable, or the certificate if
lower) and ``info["undecided_mu"]`` the undecided frictions.  Without the
null form, 2 of 10 random 32-sphere networks and 3 of 6 jammed 16-sphere
packings ended "inexact" (intervals 2e-8 to 3e-6 relative); with it, none
(measured).  ``info``: ``retries`` (solves after the first),
``decided_by_retry``, ``undecided_decisions``, ``rejected_certificates``.

Certificate.  Each stable solve is repaired into exact forces
(:func:`framework.physics.balance.repair_certificate`): contacts with
``|f_n| <= zero_force`` of the largest normal force and ``|f_t| <= 1e-6`` of
it are set to zero, and the balance residual this leaves (of the order of
the solver tolerance) is removed by the least-norm correction on the
remaining contacts (sparse LSQR); contacts the correction leaves at a tiny
negative f_n are unloaded too.  At mu = 0 the repair uses the f_n columns
only, so a network stable without friction gets exactly 0.  The returned
mu_min is the largest ``||f_t||/f_n`` of the best repaired forces, checked
by :func:`framework.physics.balance.check_certificate`; the bisection's
lower end is ``info["mu_lower"]``, the largest friction an optimal solve
called unstable (a solver decision, not a proof).

Bisection in the angle ``atan(mu)`` over ``[0, atan(mu_max)]`` to ``rtol``
in mu: a stable solve moves ``hi`` to ``min(mu, own ratio)`` (a Dinkelbach
jump).  A final centering step (:meth:`SOCPEstimator._center`) removes the
solver noise from the certificate when it is more than 10 rtol (2D) or
rtol (3D) above the lower end; in 3D the bisection's certificates were
measured 2e-8 to 1e-7 above mu_lower, 1e-8 after centering, and its
margin program is also solved over ``f = N c`` (:func:`_margin_null`) when
the force variables give no positive margin.  When the bracket stays
undecided, centering is tried at hi too.  The certificate can remain above
mu_lower by more than rtol where the stable decisions themselves are off:
accept_tolerance (1e-8 of max f_n) admits cone violations worth ~1e-7 in mu
on lightly loaded contacts (measured up to 2.2e-7 on jammed 16-sphere
packings; 3.2e-7 in 2D on the N = 30 network of the tests, as before).  mu = 0 is tried
first (normal forces alone); no stable solve at ``mu_max`` gives mu_min =
inf (status "infeasible").  Status "optimal": a checked certificate and
``mu_lower`` within rtol of the bisection's hi.

Reproduce (the bisection trace of both networks above, each friction with
its formulation, clarabel status, V and outcome, against lp_pyramid and
the stored monte_carlo certificate)::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/socp_trace.py

cvxpy is imported inside :meth:`SOCPEstimator.mu_min`, so this module
imports without it; a missing cvxpy is a clear ImportError there.
"""
from __future__ import annotations

import math
import time
import types
import warnings

import numpy as np
from pydantic import Field

from framework.physics.balance import balance_problem, check_certificate, friction_ratio, repair_certificate
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.physics.packing import ContactNetwork
from framework.plugins import hookimpl


def _import_cvxpy():
    try:
        import cvxpy
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the 'socp' stability estimator needs cvxpy and clarabel: "
                          "pip install 'frictional-families[socp]'") from exc
    return cvxpy


def _clarabel(cp, problem, tol: float, **settings) -> bool:
    """Solve ``problem`` with clarabel at gap/feasibility tolerance ``tol``
    (``settings``: further clarabel settings, e.g. ``equilibrate_enable``);
    False on a solver error.  cvxpy's warm start of clarabel (on by default)
    stalls the interior point near the boundary, so it is off; "Solution may
    be inaccurate" warnings are silenced (callers judge every solution by
    its own violations)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, warm_start=False,
                          **settings)
    except cp.error.SolverError:
        return False
    return True


def _tangential_variable(cp, k: int, d: int):
    """The tangential unknowns: ``f_t`` (k,) in 2D, ``[f_1 ; f_2]`` (2, k) in 3D."""
    return cp.Variable(k) if d == 2 else cp.Variable((2, k))


def _stack(cp, fn, ft, d: int):
    """The balance vector ``[f_n | f_t]`` (2D) or ``[f_n | f_1 | f_2]`` (3D)."""
    return cp.hstack([fn, ft]) if d == 2 else cp.hstack([fn, ft[0], ft[1]])


def _coulomb(cp, ft, bound, d: int):
    """``|f_t| <= bound`` per contact: two half-planes in 2D (as before 3D existed,
    so 2D programs are unchanged), the second-order cone
    ``||(f_1, f_2)||_2 <= bound`` in 3D (columns of the (2, k) variable)."""
    return cp.abs(ft) <= bound if d == 2 else cp.SOC(bound, ft, axis=0)


def _decision_program(cp, prob, form: str = "force"):
    """The bounded program ``V(mu)`` of the module docstring:
    ``(problem, set_mu, forces)``, where ``set_mu(mu)`` sets the friction and
    ``forces()`` returns the solution's ``(f_n, [f_t...])`` (``(None, None)``
    without one).

    ``form = "force"``: the variables are the forces, with
    ``|f_t| <= mu f_n`` (``||(f_1, f_2)|| <= mu f_n`` in 3D; in 2D the
    program as it was before 3D existed).  ``form = "angle"`` (3D): written
    in phi = atan(mu) with ``f_n = cos(phi) a``, ``(f_1, f_2) = sin(phi) b``,
    ``||b|| <= a <= 1`` (V = max sum a), every variable bounded by 1 and
    every coefficient in [0, 1].  The two are the same program
    (a = f_n / cos phi).  Measured on random 32-sphere networks: the force
    form fails in clarabel (SolverError) at mu = 1e4 and 1e6, which the
    angle form solves; near mu_min ~ 8 the angle form's answers are
    "optimal_inaccurate" with balance residuals ~3e-7 of max f_n where the
    force form's are optimal to 1e-10.  Hence the estimator uses the force
    form up to :data:`ANGLE_FORM_ABOVE` and the angle form above it.
    ``form = "null"`` (both dimensions, a retry only, see :data:`RETRIES`):
    the variables are the coordinates c of ``f = N c`` in an orthonormal
    null-space basis N of ``prob.matrix`` (``prob.null_space()``), with
    ``f_n <= 1`` and the cones; ``prob`` must then be a
    :class:`framework.physics.balance.BalanceProblem`."""
    k, d = prob.k, prob.d
    if form == "null":
        # f = N c over an orthonormal null-space basis of A (SVD, dense): balance holds
        # to round-off by construction and the program has no equality constraints
        basis = prob.null_space()
        c = cp.Variable(basis.shape[1])
        mu = cp.Parameter(nonneg=True)
        fn, ft = basis[:k] @ c, [basis[(1 + i) * k:(2 + i) * k] @ c for i in range(d - 1)]
        cone = cp.abs(ft[0]) <= mu * fn if d == 2 else cp.SOC(mu * fn, cp.vstack(ft), axis=0)
        problem = cp.Problem(cp.Maximize(cp.sum(fn)), [fn <= 1, cone])

        def set_mu(value):
            mu.value = value

        def forces():
            return (None, None) if c.value is None else (basis[:k] @ c.value, basis[k:] @ c.value)

        return problem, set_mu, forces
    if form == "force":
        fn, ft = cp.Variable(k), _tangential_variable(cp, k, d)
        mu = cp.Parameter(nonneg=True)
        problem = cp.Problem(cp.Maximize(cp.sum(fn)),
                             [prob.matrix @ _stack(cp, fn, ft, d) == 0, fn >= 0, fn <= 1,
                              _coulomb(cp, ft, mu * fn, d)])

        def set_mu(value):
            mu.value = value

        def forces():
            return (None, None) if fn.value is None else (fn.value, np.asarray(ft.value).ravel())

        return problem, set_mu, forces
    a, b = cp.Variable(k), cp.Variable((2, k))
    cos, sin = cp.Parameter(nonneg=True), cp.Parameter(nonneg=True)
    an, at = prob.matrix[:, :k], prob.matrix[:, k:]
    problem = cp.Problem(cp.Maximize(cp.sum(a)),
                         [cos * (an @ a) + sin * (at @ cp.hstack([b[0], b[1]])) == 0, a <= 1,
                          cp.SOC(a, b, axis=0)])
    angle = [0.0]

    def set_mu(value):
        angle[0] = math.atan(value)
        cos.value, sin.value = math.cos(angle[0]), math.sin(angle[0])

    def forces():
        if a.value is None:
            return None, None
        return math.cos(angle[0]) * a.value, math.sin(angle[0]) * np.asarray(b.value).ravel()

    return problem, set_mu, forces


#: 3D: the decision at mu above this uses the angle form of :func:`_decision_program`
ANGLE_FORM_ABOVE = 100.0

#: the formulations a decision not decided by the first one is retried with, in order:
#: ``(form, rows scaled to unit norm, clarabel settings)`` (module docstring, "Undecided")
RETRIES = (("null", False, {}), ("force", True, {}), ("force", False, {"equilibrate_enable": False}),
           ("angle", False, {}))

#: stop bisecting (status "inexact") after this many undecided decisions (a budget: each
#: costs 1 + len(RETRIES) solves)
MAX_UNDECIDED = 8


def _unit_rows(prob):
    """``prob`` with every row of its balance matrix scaled to unit Euclidean
    norm: the same constraints ``A f = 0``, another conditioning for clarabel
    (the torque rows scale with the radius, the force rows do not)."""
    import scipy.sparse as sp

    m = prob.matrix.tocsr()
    norms = np.sqrt(np.asarray(m.multiply(m).sum(axis=1)).ravel())
    norms[norms == 0.0] = 1.0
    return types.SimpleNamespace(matrix=(sp.diags(1.0 / norms) @ m).tocsr(), k=prob.k, d=prob.d)


def _some_balance(prob, tol: float = 1e-10) -> bool:
    """Whether balancing forces with ``f_n >= 0`` and ``sum f_n = k`` exist,
    tangential forces free (the mu = inf relaxation; one HiGHS LP, feasibility
    tolerance ``tol`` on forces of mean 1): False proves mu_min = inf."""
    import scipy.sparse as sp
    from scipy.optimize import linprog

    k, n = prob.k, prob.n_unknowns
    a_eq = sp.vstack([prob.matrix, sp.csr_matrix((np.ones(k), (np.zeros(k), np.arange(k))), shape=(1, n))])
    b_eq = np.zeros(a_eq.shape[0])
    b_eq[-1] = float(k)
    res = linprog(np.zeros(n), A_eq=a_eq.tocsc(), b_eq=b_eq, bounds=[(0.0, None)] * k + [(None, None)] * (n - k),
                  method="highs", options=dict(primal_feasibility_tolerance=tol, dual_feasibility_tolerance=tol))
    return res.status != 2


def _components(f: np.ndarray, k: int, d: int) -> np.ndarray:
    """Tangential part of a backbone vector for :func:`friction_ratio`: (k,) in
    2D, the (k, 2) basis components in 3D (their norm is |f_t|)."""
    return f[k:] if d == 2 else f[k:].reshape(2, k).T


def _magnitude(y: np.ndarray, k: int, d: int) -> np.ndarray:
    """|f_t| per contact from the tangential unknowns ``y`` ([f_t] or [f_1 | f_2])."""
    return np.abs(y) if d == 2 else np.hypot(y[:k], y[k:])


def _margin_forces(cp, prob, keep, mu_c, tol):
    """Centering's program on the support ``keep`` (:meth:`SOCPEstimator._center`), in the
    forces: ``max t`` with ``||f_t|| + t <= mu_c f_n`` on ``keep``, nothing off it; the
    backbone vector of its forces, or None without a positive margin."""
    k, d = prob.k, prob.d
    fn, ft, t = cp.Variable(keep.size), _tangential_variable(cp, keep.size, d), cp.Variable()
    sub = prob.matrix[:, np.concatenate([c * k + keep for c in range(d)])]
    problem = cp.Problem(cp.Maximize(t), [sub @ _stack(cp, fn, ft, d) == 0, cp.sum(fn) == keep.size,
                                          fn >= 0, t <= 1, _coulomb(cp, ft, mu_c * fn - t, d)])
    if not _clarabel(cp, problem, tol):
        return None
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or t.value is None or not t.value > 0.0:
        return None
    g = np.zeros(d * k)
    g[keep] = fn.value
    for c, comp in enumerate(np.asarray(ft.value).reshape(d - 1, keep.size)):
        g[(1 + c) * k + keep] = comp
    return g


def _margin_null(cp, prob, keep, mu_c, tol):
    """:func:`_margin_forces` written over ``f = N c`` (``prob.null_space()``: the
    orthonormal null-space basis N): balance holds by construction, contacts off
    ``keep`` are held at zero force by equalities on c."""
    k, d = prob.k, prob.d
    big = prob.null_space()
    if big.shape[1] == 0:
        return None
    rows = np.concatenate([c * k + keep for c in range(d)])
    off = np.setdiff1d(np.arange(d * k), rows)
    c, t = cp.Variable(big.shape[1]), cp.Variable()
    fn = big[keep] @ c
    ft = cp.vstack([big[(1 + i) * k + keep] @ c for i in range(d - 1)])
    constraints = [cp.sum(fn) == keep.size, fn >= 0, t <= 1, cp.SOC(mu_c * fn - t, ft, axis=0)]
    if off.size:
        constraints.append(big[off] @ c == 0)
    problem = cp.Problem(cp.Maximize(t), constraints)
    if not _clarabel(cp, problem, tol):
        return None
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or t.value is None or not t.value > 0.0:
        return None
    g = np.zeros(d * k)
    g[rows] = big[rows] @ c.value
    return g


class SOCPEstimator(StabilityEstimator):
    """mu_min by bisection over bounded second-order-cone programs (module docstring)."""

    name = "socp"
    dimensions = (2, 3)

    class Params(Params):
        rtol: float = Field(1e-8, ge=1e-12, le=0.1, description="relative bisection tolerance on mu_min")
        atol: float = Field(1e-12, ge=0.0, le=1e-3, description="absolute bisection tolerance on mu_min")
        mu_max: float = Field(1e6, gt=0.0, le=1e8,
                              description="largest friction tried; above it mu_min = inf (at 1e12 clarabel's "
                                          "balance residual reached 7e-6 and the decision failed)")
        solver_tolerance: float = Field(1e-10, ge=1e-12, le=1e-4,
                                        description="clarabel gap and feasibility tolerances")
        accept_tolerance: float = Field(1e-8, ge=1e-12, le=1e-3,
                                        description="a solve counts as stable only if its forces violate "
                                                    "balance, f_n >= 0 and the cones by at most this "
                                                    "(largest f_n = 1)")
        zero_force: float = Field(1e-8, ge=0.0, le=1e-4,
                                  description="repair: contacts below this fraction of the largest f_n "
                                              "are unloaded")

    #: largest balance residual (relative to max f_n) of a certificate called optimal
    CERTIFICATE_RESIDUAL = 1e-10

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        self.require_dimension(network)
        cp = _import_cvxpy()
        t0 = time.perf_counter()
        p = self.params
        prob = balance_problem(network, frictional=True)
        k, d = prob.k, prob.d
        programs = {("force", False): _decision_program(cp, prob, "force")}
        if d == 3:
            programs[("angle", False)] = _decision_program(cp, prob, "angle")
        counts = {"solves": 0, "solver_failures": 0, "rejected_inaccurate": 0}

        def program(form, unit):
            if (form, unit) not in programs:      # built when a retry first needs it
                if form == "null" and prob.null_space().shape[1] == 0:
                    programs[(form, unit)] = None     # no self-stress: unstable at every mu
                    return None
                programs[(form, unit)] = _decision_program(cp, _unit_rows(prob) if unit else prob, form)
            return programs[(form, unit)]

        def attempt(value, form, unit, settings):
            """One clarabel solve of the decision at friction ``value``: ``(repaired forces
            or None, outcome)``; outcome is "stable", "unstable" (V < 1/2 in an optimal
            solve, except of a force-variable program in 3D above ANGLE_FORM_ABOVE: "failed"),
            "rejected" (inaccurate: the forces violate the constraints beyond
            accept_tolerance, or V < 1/2 not optimal) or "failed"."""
            if program(form, unit) is None:
                return None, "unstable"
            counts["solves"] += 1
            problem, set_mu, forces = program(form, unit)
            set_mu(value)
            if not _clarabel(cp, problem, p.solver_tolerance, **settings):
                counts["solver_failures"] += 1
                return None, "failed"
            x, y = forces()                   # y: [f_t] (2D), [f_1 | f_2] (3D)
            if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or x is None:
                counts["solver_failures"] += 1
                return None, "failed"
            if not problem.value >= 0.5:
                if problem.status != cp.OPTIMAL:
                    return None, "rejected"
                if d == 3 and form != "angle" and value > ANGLE_FORM_ABOVE:
                    # above ANGLE_FORM_ABOVE a program in the force variables is the badly
                    # scaled one the angle form replaces there: its V < 1/2 proves nothing
                    # (a jammed N = 32 sphere network, stable at 0.912, got "optimal",
                    # V < 1/2 at mu = 1e6 from the null-space retry, and was called infeasible)
                    return None, "failed"
                return None, "unstable"
            # the cone violation measured perpendicular to the cone's edge, so that it
            # stays a force whatever mu (|f_t| - mu f_n grows like mu at large mu)
            viol = max(float(np.max(_magnitude(y, k, d) - value * x)) / math.hypot(1.0, value),
                       float(-np.min(x)), float(np.max(np.abs(prob.matrix @ np.concatenate([x, y])))))
            # relative to the largest f_n, the scale of the certificate's residual: in 2D
            # f_n <= 1 is the bound of the program; in 3D f_n = cos(phi) a is far below
            # 1 at large mu, and an absolute test passed forces (mu = 1e6, no self-stress
            # at all) whose residual was 7e-9 against f_n = 1e-6
            scale = max(1.0, float(np.max(x))) if d == 2 else float(np.max(x))
            if viol > p.accept_tolerance * scale:
                counts["rejected_inaccurate"] += 1
                if value == 0.0:
                    return None, "rejected"
                # not a decision at `value`; its repaired forces are returned all the same:
                # a support for centering, and a certificate at their own ratio if they
                # pass certified()
                return repair_certificate(prob, np.concatenate([x, y]), p.zero_force), "rejected"
            if value == 0.0:
                # stable without friction: normal forces alone, repaired over the f_n
                # columns (the tangential components are round-off)
                return repair_certificate(prob, np.concatenate([x, 0.0 * y]), p.zero_force,
                                          tangential=False), "stable"
            return repair_certificate(prob, np.concatenate([x, y]), p.zero_force), "stable"

        def decide(value):
            """``(repaired forces or None, outcome)`` at friction ``value``: the first
            formulation (force form, or in 3D the angle form above ANGLE_FORM_ABOVE), and
            when it is neither "stable" nor "unstable" the RETRIES, until one decides.
            Undecided by all: outcome "rejected" if any solve was inaccurate, else "failed"
            (never "unstable": an inaccurate solve proves nothing)."""
            first = "angle" if d == 3 and value > ANGLE_FORM_ABOVE else "force"
            f, outcome = attempt(value, first, False, {})
            if outcome in ("stable", "unstable"):
                return f, outcome
            seen, candidates = outcome, [f]
            for form, unit, settings in RETRIES:
                if (form == "angle" and d == 2) or (form == first and not unit and not settings):
                    continue
                counts["retries"] = counts.get("retries", 0) + 1
                f, outcome = attempt(value, form, unit, settings)
                if outcome in ("stable", "unstable"):
                    counts["decided_by_retry"] = counts.get("decided_by_retry", 0) + 1
                    return f, outcome
                seen = "rejected" if "rejected" in (seen, outcome) else outcome
                candidates.append(f)
            counts["undecided_decisions"] = counts.get("undecided_decisions", 0) + 1
            # undecided: the best checked certificate among the rejected solves, if any
            candidates = [g for g in candidates if g is not None]
            return (min(candidates, key=ratio) if candidates else None), seen

        def stable(value):
            f, outcome = decide(value)
            return f if outcome == "stable" else None

        def support(value):
            """Forces of a solve at ``value`` with V >= 1/2, stable or rejected (centering's
            support; centering certifies its own forces)."""
            f, outcome = decide(value)
            return f if outcome in ("stable", "rejected") else None

        def certified(g):
            """Whether repaired forces are a certificate: f_n >= 0, balanced to
            CERTIFICATE_RESIDUAL of max f_n (what the final check asks of "optimal")."""
            gn = g[:k]
            top_fn = float(np.max(gn))
            return (float(np.min(gn)) >= 0.0 and top_fn > 0.0
                    and float(np.max(np.abs(prob.matrix @ g))) <= self.CERTIFICATE_RESIDUAL * top_fn)

        def ratio(f):
            return friction_ratio(f[:k], _components(f, k, d))

        n_all = len(network.pairs)
        if d == 3 and not _some_balance(prob):
            # the necessary condition of any finite mu, decided by an LP (HiGHS) rather than
            # by clarabel at mu_max, where 3D answers are inaccurate (see below)
            return self.result(math.inf, np.zeros(n_all), np.zeros((n_all, 3)), "infeasible",
                               time.perf_counter() - t0, math.nan,
                               {**counts, "reason": "no balancing forces with f_n >= 0, sum f_n > 0 (LP)"})
        f_best, outcome = decide(p.mu_max)
        f_best = f_best if outcome == "stable" else None
        top = p.mu_max
        while d == 3 and f_best is None and outcome in ("rejected", "failed") and top > 1.0:
            # 3D: near mu_max = 1e6 clarabel's answers can be inaccurate (balance residual
            # 3e-7 at 1e6, 2e-6 at 1e5 on a random 32-sphere network, rejected by
            # accept_tolerance) where 1e4 is exact; stable at a smaller mu is stable at
            # mu_max (V is non-decreasing), so step down by 100 until a solve is decided.
            # "unstable" there decides nothing about (top, mu_max]: that stays "failed".
            top = max(top / 100.0, 1.0)
            f_best, outcome = decide(top)
            f_best = f_best if outcome == "stable" else None
            if f_best is None and outcome == "unstable":
                outcome = f"undecided above mu = {top:g}, unstable at it"
        if d == 3:
            counts["mu_top"] = top
        if f_best is None:
            status = "infeasible" if outcome == "unstable" else "failed"
            reason = (f"no balancing forces with mu <= {p.mu_max}" if outcome == "unstable" else
                      f"clarabel could not decide stability at mu_max = {p.mu_max} ({outcome})")
            return self.result(math.inf, np.zeros(n_all), np.zeros(n_all), status,
                               time.perf_counter() - t0, math.nan, {**counts, "reason": reason})
        best = ratio(f_best)
        lo, hi = 0.0, min(p.mu_max, best)
        f0 = stable(0.0)
        if f0 is not None:
            f_best, best, hi = f0, 0.0, 0.0
        # bisection in the angle phi = atan(mu): ~log2(pi / (2 rtol phi*)) solves from
        # [0, atan(mu_max)], against ~log2(mu_max / (rtol mu*)) in mu itself
        # lo moves only on "unstable" (an optimal solve with V < 1/2); a friction no
        # formulation decides is kept in `undecided` and splits the bracket: the next
        # friction halves the widest (in the angle) of the gaps between lo, the undecided
        # frictions inside (lo, hi), and hi.  Without undecided ones this is the plain
        # bisection of [lo, hi].
        undecided, decided = [], True
        while hi - lo > p.rtol * hi + p.atol:
            ends = [lo] + sorted(u for u in undecided if lo < u < hi) + [hi]
            j = max(range(len(ends) - 1), key=lambda i: math.atan(ends[i + 1]) - math.atan(ends[i]))
            a, b = ends[j], ends[j + 1]
            # (a gap narrower than the tolerance is still split while an undecided friction
            # keeps lo and hi apart: deciding it moves lo or hi past that friction)
            if len(ends) > 2 and (len(undecided) >= MAX_UNDECIDED or b - a <= 0.25 * (p.rtol * hi + p.atol)):
                decided = False
                break
            mid = math.tan(0.5 * (math.atan(a) + math.atan(b)))
            if not a < mid < b:
                # round-off: as before when nothing undecided is left inside
                decided = len(ends) == 2
                break
            f, outcome = decide(mid)
            if outcome != "stable":
                if outcome == "unstable":
                    lo = mid
                    continue
                undecided.append(mid)
                if f is not None and ratio(f) < hi and certified(f):
                    # a checked certificate from a rejected solve: stable at its ratio
                    # (proven), though mid itself stays undecided unless it is above it
                    counts["rejected_certificates"] = counts.get("rejected_certificates", 0) + 1
                    hi = ratio(f)
                    if hi < best:
                        f_best, best = f, hi
                continue
            r = ratio(f)
            if r < best:
                f_best, best = f, r
            hi = min(mid, r)
        n_center = 0
        # centering when the certificate is above the lower end by more than the slack:
        # 10 rtol in 2D (as before); rtol in 3D, where the bisection's certificates were
        # measured 2e-8 to 1e-7 above mu_lower on random 32-sphere networks
        slack = 10.0 if d == 2 else 1.0
        if best > lo * (1.0 + slack * p.rtol) + slack * p.atol:
            f_c, n_center = self._center(cp, prob, support, lo, best)
            if f_c is not None and ratio(f_c) < best:
                f_best, best = f_c, ratio(f_c)
        if not decided and best > hi * (1.0 + 10.0 * p.rtol) + 10.0 * p.atol:
            # undecided between lo and hi: frictions just above lo are no help, but hi is
            # a decided stable friction; center there (3D, measured: the bisection's own
            # certificates near hi carried 3e-4 of repair noise)
            f_c, n_hi = self._center(cp, prob, support, hi, best)
            n_center += n_hi
            if f_c is not None and ratio(f_c) < best:
                f_best, best = f_c, ratio(f_c)
        if not decided and best - lo <= p.rtol * best + p.atol:
            decided, hi = True, best      # centering certified a friction within rtol of lo
        counts["centering_solves"] = n_center
        fnf, ftf = prob.split(f_best)
        total = float(np.sum(fnf))
        fnf, ftf = fnf / total, ftf / total
        cert = check_certificate(network, fnf, ftf)
        # a certificate proves stability only when it balances (the repair leaves ~1e-15)
        checked = (math.isfinite(cert.max_ratio) and cert.min_fn >= 0.0
                   and cert.residual <= self.CERTIFICATE_RESIDUAL)
        # "inexact": a checked certificate, but clarabel decided no friction between
        # mu_lower and the bisection's hi, so it may not be the minimum
        status = ("optimal" if decided else "inexact") if checked else "failed"
        info = {**counts, "mu_lower": lo}
        if not decided:
            info["undecided"] = [lo, min(hi, best)]
            info["undecided_mu"] = sorted(undecided)
        return self.result(cert.max_ratio if checked else math.inf, fnf, ftf, status,
                           time.perf_counter() - t0, cert.residual, info)

    def _center(self, cp, prob, stable, lo, best):
        """A certificate with a margin: forces strictly inside every cone.

        The bisection's certificates carry the solver's noise, ~tolerance /
        f_n on each contact, which dominates on lightly loaded contacts
        near their cone.  Just above the lower end ``lo``, at ``mu_c``, the
        support P of a stable solve (contacts above ``cut`` of the largest
        f_n) is kept and ``max t`` is solved with ``||f_t|| + t <= mu_c f_n``
        on P (``sum f_n = |P|``, nothing off P).  A positive margin t
        survives the repair, so the repaired forces have ratio <= mu_c.
        ``mu_c`` steps up from ``lo (1 + 1e-8)`` by factors of 10 in the
        offset (in 3D by 2, 2 and 2.5 up to 1e-7 first), P is cut harder
        when the margin is not positive (contacts that must be unloaded at
        mu_c would pin t to 0), and only a better
        certificate than ``best`` is returned.  Returns ``(forces or None,
        number of max-t programs)``; the stable solves at mu_c count in
        ``info["solves"]``.
        """
        p, k, d = self.params, prob.k, prob.d
        n, f_best, r_best = 0, None, best
        # 3D: finer steps below 1e-7 (measured: on the N = 64 bench network seed 2 the
        # margin at 1e-8 is -9e-10, so mu_min is there to ~1e-9, and 1e-7 is above the
        # bisection's certificate, which stayed 9e-8 above mu_lower)
        for rel in (1e-8, 1e-7, 1e-6, 1e-5) if d == 2 else (1e-8, 2e-8, 4e-8, 1e-7, 1e-6, 1e-5):
            mu_c = lo * (1.0 + rel) + p.atol
            if mu_c >= r_best:
                break
            f = stable(mu_c)
            if f is None:
                continue
            for cut in (p.zero_force, 1e-6, 1e-4):
                keep = np.flatnonzero(f[:k] > cut * float(np.max(f[:k])))
                # 3D: the same program over f = N c when the force variables give no margin
                # (measured on jammed 16-sphere packings: t ~ -2e-8 "optimal_inaccurate" in
                # the forces, a positive margin in the null space)
                for margin in (_margin_forces, _margin_null) if d == 3 else (_margin_forces,):
                    n += 1
                    g = margin(cp, prob, keep, mu_c, p.solver_tolerance)
                    if g is None:
                        continue
                    # judged by the repaired forces alone (an exact certificate whatever the status)
                    g = repair_certificate(prob, g, p.zero_force)
                    r = friction_ratio(g[:k], _components(g, k, d))
                    if r < r_best:
                        f_best, r_best = g, r
                    if r <= mu_c:
                        return f_best, n
        return f_best, n


@hookimpl
def families_plugins():
    return [SOCPEstimator]
