"""StabilityEstimator ``socp``: mu_min with second-order friction cones
(cvxpy + clarabel, the optional extra ``socp``), so spheres can follow.

Same problem as :mod:`plugins.stability.lp`: balance ``A f = 0``
(:mod:`framework.balance`), mean ``f_n = 1`` inside the solver (certificate
returned with ``sum f_n = 1``), and the smallest mu with
``||f_t|| <= mu f_n`` at every contact, written as a second-order cone (in
2D ``||f_t|| = |f_t|``).  For fixed mu, ``min s`` subject to ``||f_t|| <= mu f_n + s``
is a conic program whose optimum is <= 0 exactly when the network is
stable at mu; mu_min is found by bisection on mu, each stable solve's own
largest |f_t|/f_n moving the upper end down.  A solve at ``mu_max`` decides first
whether any finite friction below it suffices (else mu_min = inf, status
"infeasible").

cvxpy is imported inside :meth:`SOCPEstimator.mu_min`, so this module
imports without it; a missing cvxpy is a clear ImportError there.
"""
from __future__ import annotations

import math
import time

import numpy as np
from pydantic import Field

from framework.balance import balance_problem, check_certificate
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.packing import ContactNetwork
from framework.plugins import hookimpl


def _import_cvxpy():
    try:
        import cvxpy
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the 'socp' stability estimator needs cvxpy and clarabel: "
                          "pip install 'frictional-families[socp]'") from exc
    return cvxpy


class SOCPEstimator(StabilityEstimator):
    """mu_min by bisection over second-order-cone feasibility problems."""

    name = "socp"

    class Params(Params):
        rtol: float = Field(1e-8, ge=1e-12, le=0.1, description="relative bisection tolerance on mu_min")
        atol: float = Field(1e-12, ge=0.0, le=1e-3, description="absolute bisection tolerance on mu_min")
        mu_max: float = Field(1e6, gt=0.0, le=1e12, description="largest friction tried; above it mu_min = inf")
        solver_tolerance: float = Field(1e-9, ge=1e-12, le=1e-4, description="clarabel gap/feasibility tolerance")
        zero_force: float = Field(1e-9, ge=0.0, le=1e-6,
                                  description="contacts below this fraction of max f_n count as unloaded")
        slack_tolerance: float = Field(1e-6, ge=0.0, le=1e-3,
                                       description="a solve with min slack below this (forces of mean 1) "
                                                   "counts as stable at its mu")
        polish_drop: float = Field(1e-6, ge=0.0, le=1e-2,
                                   description="polish: contacts below this fraction of the largest force "
                                               "are removed and the problem solved again")
        polish_tolerance: float = Field(1e-10, ge=1e-12, le=1e-4, description="clarabel tolerance of the polish")
        polish_rounds: int = Field(8, ge=0, le=50, description="most polish rounds (0: no polish)")

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        cp = _import_cvxpy()
        t0 = time.perf_counter()
        p = self.params
        prob = balance_problem(network, frictional=True)
        k = prob.k
        fn, ft = cp.Variable(k), cp.Variable(k)
        mu = cp.Parameter(nonneg=True)
        slack = cp.Variable()
        # |f_t| <= mu f_n + s: the 2D second-order cone, shifted by the margin s;
        # min s <= 0 iff stable at mu, and the optimum sits inside the cone
        # with the largest margin (better conditioned than pure feasibility)
        cons = [prob.matrix @ cp.hstack([fn, ft]) == 0, cp.sum(fn) == k, fn >= 0,
                cp.abs(ft) <= mu * fn + slack]
        problem = cp.Problem(cp.Minimize(slack), cons)
        opts = dict(solver=cp.CLARABEL, tol_gap_abs=p.solver_tolerance, tol_gap_rel=p.solver_tolerance,
                    tol_feas=p.solver_tolerance,
                    # cvxpy's warm start of clarabel (on by default) stalls the interior
                    # point near the boundary: 'optimal_inaccurate' with slack ~1e-4
                    warm_start=False)
        n_solves = n_failed = 0

        def feasible(value):
            nonlocal n_solves, n_failed
            n_solves += 1
            mu.value = value
            try:
                problem.solve(**opts)
            except cp.error.SolverError:
                # clarabel gives up near the feasibility boundary: counted
                # as not shown feasible (the bracket's upper end stays a
                # certificate either way)
                n_failed += 1
                return None, math.inf
            # slack <= 0 to the solver's tolerance: where the optimum must leave contacts
            # unloaded, min slack is exactly 0 at every mu above mu_min, and an interior
            # point returns it as +-tolerance (a strict test bisects to the wrong place)
            if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and slack.value <= p.slack_tolerance:
                f = np.concatenate([fn.value, ft.value])
                return f, self._ratio(f, k)
            return None, math.inf

        f_best, up = feasible(p.mu_max)
        n_all = len(network.pairs)
        if f_best is None:
            return MuMinResult(math.inf, np.zeros(n_all), np.zeros(n_all), "infeasible",
                               time.perf_counter() - t0, math.nan,
                               {"solves": n_solves, "reason": f"no balancing forces with mu <= {p.mu_max}"})
        lo = 0.0
        f0, r0 = feasible(0.0)
        if f0 is not None:
            f_best, up = f0, r0
        else:
            hi, best, f_last = up, up, f_best
            while hi - lo > p.rtol * hi + p.atol:
                mid = 0.5 * (lo + hi)
                f, r = feasible(mid)
                if f is None:
                    lo = mid
                    continue
                f_last = f
                if r < best:
                    f_best, best = f, r
                hi = min(r, mid)
        n_polish = 0
        if f0 is None:
            # polish the last (lowest-mu) solve, keep whichever certificate is better
            f_pol, n_polish = self._polish(cp, prob, f_last, hi, lo)
            if self._ratio(f_pol, k) < self._ratio(f_best, k):
                f_best = f_pol
        fnf, ftf = prob.split(self._clean(f_best, k))
        total = float(np.sum(fnf))
        fnf, ftf = fnf / total, ftf / total
        cert = check_certificate(network, fnf, ftf)
        return MuMinResult(cert.max_ratio, fnf, ftf, "optimal", time.perf_counter() - t0, cert.residual,
                           {"solves": n_solves, "solver_failures": n_failed, "mu_lower": lo,
                            "polish_solves": n_polish})

    def _polish(self, cp, prob, f, mu_hi, mu_lo):
        """Certificate polish, a Dinkelbach iteration on a reduced problem.

        Interior-point solutions carry forces ~solver tolerance on contacts
        that the optimum leaves unloaded; their |f_t|/f_n is noise (a cone
        violation of ~tolerance on a contact with f_n ~ 1e-6 is a ratio
        error of order one), and those contacts make ``min slack`` exactly 0
        above mu_min, which an interior point resolves badly.  So contacts
        whose force is below ``polish_drop`` of the largest are set to
        exactly zero, and the problem without them is solved at the current
        certificate's own ratio (tolerance ``polish_tolerance``): a negative
        slack gives forces with a smaller ratio, which become the next
        certificate (newly small contacts are dropped too).  Stops when the
        ratio no longer falls; a round only ever replaces the certificate by
        a better one, so the result is still a certificate.
        """
        p, k = self.params, prob.k
        best, best_r = f, self._ratio(f, k)
        n = 0
        removed = np.zeros(k, dtype=bool)
        mu_j = max(mu_hi, 0.0)
        for _ in range(p.polish_rounds):
            mag = np.hypot(best[:k], best[k:])
            removed |= mag <= p.polish_drop * float(np.max(mag))
            keep = np.flatnonzero(~removed)
            fn, ft = cp.Variable(keep.size), cp.Variable(keep.size)
            slack = cp.Variable()
            sub = prob.matrix[:, np.concatenate([keep, k + keep])]
            cons = [sub @ cp.hstack([fn, ft]) == 0, cp.sum(fn) == k, fn >= 0,
                    cp.abs(ft) <= mu_j * fn + slack]
            problem = cp.Problem(cp.Minimize(slack), cons)
            n += 1
            try:
                problem.solve(solver=cp.CLARABEL, tol_gap_abs=p.polish_tolerance,
                              tol_gap_rel=p.polish_tolerance, tol_feas=p.polish_tolerance,
                              warm_start=False)
            except cp.error.SolverError:
                break
            if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or fn.value is None:
                break
            cand = np.zeros(2 * k)
            cand[keep], cand[k + keep] = fn.value, ft.value
            r = self._ratio(cand, k)
            if not r < best_r * (1.0 - 1e-12):
                break
            best, best_r = cand, r
            mu_j = r
        return best, n

    def _clean(self, f, k):
        fn, ft = f[:k].copy(), f[k:].copy()
        scale = max(float(np.max(fn)), 0.0)
        off = (np.abs(fn) <= self.params.zero_force * scale) & (np.abs(ft) <= self.params.zero_force * scale)
        fn[off] = 0.0
        ft[off] = 0.0
        return np.concatenate([np.maximum(fn, 0.0), ft])

    def _ratio(self, f, k):
        fc = self._clean(f, k)
        fn, ft = fc[:k], np.abs(fc[k:])
        loaded = (fn > 0) | (ft > 0)
        if not loaded.any():
            return 0.0
        with np.errstate(divide="ignore"):
            return float(np.max(np.where(fn[loaded] > 0, ft[loaded] / np.where(fn[loaded] > 0, fn[loaded], 1.0), np.inf)))


@hookimpl
def families_plugins():
    return [SOCPEstimator]
