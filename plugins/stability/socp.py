"""StabilityEstimator ``socp``: mu_min with second-order friction cones
(cvxpy + clarabel, the optional extra ``socp``), so spheres can follow.

Same problem as :mod:`plugins.stability.lp`: balance ``A f = 0``
(:mod:`framework.physics.balance`), ``f_n >= 0``, and the smallest mu with
``||f_t|| <= mu f_n`` at every contact (in 2D ``||f_t|| = |f_t|``); the
certificate is returned with ``sum f_n = 1``.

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

Certificate.  Each stable solve is repaired into exact forces
(:func:`framework.physics.balance.repair_certificate`): contacts with
``|f_n| <= zero_force`` of the largest normal force and ``|f_t| <= 1e-6`` of
it are set to zero, and the balance residual this leaves (of the order of
the solver tolerance) is removed by the least-norm correction on the
remaining contacts (sparse LSQR); contacts the correction leaves at a tiny
negative f_n are unloaded too.  At mu = 0 the repair uses the f_n columns
only, so a network stable without friction gets exactly 0.  The returned mu_min is the largest
``||f_t||/f_n`` of the best repaired forces, checked by
:func:`framework.physics.balance.check_certificate`; the bisection's lower end is
``info["mu_lower"]`` (a solver decision, not a proof).

Bisection in the angle ``atan(mu)`` over ``[0, atan(mu_max)]`` to ``rtol``
in mu: a stable solve moves ``hi`` to ``min(mu, own ratio)`` (a Dinkelbach
jump).  A final centering step (:meth:`SOCPEstimator._center`) removes the
solver noise from the certificate.  mu = 0 is tried first (normal
forces alone); no stable solve at ``mu_max`` gives mu_min = inf (status
"infeasible").

cvxpy is imported inside :meth:`SOCPEstimator.mu_min`, so this module
imports without it; a missing cvxpy is a clear ImportError there.
"""
from __future__ import annotations

import math
import time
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


def _clarabel(cp, problem, tol: float) -> bool:
    """Solve ``problem`` with clarabel at gap/feasibility tolerance ``tol``;
    False on a solver error.  cvxpy's warm start of clarabel (on by default)
    stalls the interior point near the boundary, so it is off; "Solution may
    be inaccurate" warnings are silenced (callers judge every solution by
    its own violations)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol, warm_start=False)
    except cp.error.SolverError:
        return False
    return True


class SOCPEstimator(StabilityEstimator):
    """mu_min by bisection over bounded second-order-cone programs (module docstring)."""

    name = "socp"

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

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        self.require_dimension(network)
        cp = _import_cvxpy()
        t0 = time.perf_counter()
        p = self.params
        prob = balance_problem(network, frictional=True)
        k = prob.k
        fn, ft = cp.Variable(k), cp.Variable(k)
        mu = cp.Parameter(nonneg=True)
        problem = cp.Problem(cp.Maximize(cp.sum(fn)),
                             [prob.matrix @ cp.hstack([fn, ft]) == 0, fn >= 0, fn <= 1,
                              cp.abs(ft) <= mu * fn])
        counts = {"solves": 0, "solver_failures": 0, "rejected_inaccurate": 0}

        def decide(value):
            """``(repaired forces or None, outcome)`` at friction ``value``; outcome is
            "stable", "unstable" (V < 1/2 in an optimal solve), "rejected" (the forces
            violate the constraints beyond accept_tolerance) or "failed"."""
            counts["solves"] += 1
            mu.value = value
            if not _clarabel(cp, problem, p.solver_tolerance):
                counts["solver_failures"] += 1
                return None, "failed"
            if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or fn.value is None:
                counts["solver_failures"] += 1
                return None, "failed"
            if not problem.value >= 0.5:
                return None, "unstable" if problem.status == cp.OPTIMAL else "rejected"
            x, y = fn.value, ft.value
            # the cone violation measured perpendicular to the cone's edge, so that it
            # stays a force whatever mu (|f_t| - mu f_n grows like mu at large mu)
            viol = max(float(np.max(np.abs(y) - value * x)) / math.hypot(1.0, value), float(-np.min(x)),
                       float(np.max(np.abs(prob.matrix @ np.concatenate([x, y])))))
            if viol > p.accept_tolerance * max(1.0, float(np.max(x))):
                counts["rejected_inaccurate"] += 1
                return None, "rejected"
            if value == 0.0:
                # stable without friction: normal forces alone, repaired over the f_n
                # columns (the tangential components are round-off)
                return repair_certificate(prob, np.concatenate([x, 0.0 * y]), p.zero_force,
                                          tangential=False), "stable"
            return repair_certificate(prob, np.concatenate([x, y]), p.zero_force), "stable"

        def stable(value):
            return decide(value)[0]

        def ratio(f):
            return friction_ratio(f[:k], f[k:])

        n_all = len(network.pairs)
        f_best, outcome = decide(p.mu_max)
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
        while hi - lo > p.rtol * hi + p.atol:
            mid = math.tan(0.5 * (math.atan(lo) + math.atan(hi)))
            if not lo < mid < hi:
                break
            f = stable(mid)
            if f is None:
                lo = mid
                continue
            r = ratio(f)
            if r < best:
                f_best, best = f, r
            hi = min(mid, r)
        n_center = 0
        if best > lo * (1.0 + 10.0 * p.rtol) + 10.0 * p.atol:
            f_c, n_center = self._center(cp, prob, stable, lo, best)
            if f_c is not None and ratio(f_c) < best:
                f_best, best = f_c, ratio(f_c)
        counts["centering_solves"] = n_center
        fnf, ftf = prob.split(f_best)
        total = float(np.sum(fnf))
        fnf, ftf = fnf / total, ftf / total
        cert = check_certificate(network, fnf, ftf)
        status = "optimal" if math.isfinite(cert.max_ratio) and cert.min_fn >= 0.0 else "failed"
        return self.result(cert.max_ratio if status == "optimal" else math.inf, fnf, ftf, status,
                           time.perf_counter() - t0, cert.residual, {**counts, "mu_lower": lo})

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
        offset, P is cut harder when the margin is not positive (contacts
        that must be unloaded at mu_c would pin t to 0), and only a better
        certificate than ``best`` is returned.  Returns ``(forces or None,
        number of max-t programs)``; the stable solves at mu_c count in
        ``info["solves"]``.
        """
        p, k = self.params, prob.k
        n, f_best, r_best = 0, None, best
        for rel in (1e-8, 1e-7, 1e-6, 1e-5):
            mu_c = lo * (1.0 + rel) + p.atol
            if mu_c >= r_best:
                break
            f = stable(mu_c)
            if f is None:
                continue
            for cut in (p.zero_force, 1e-6, 1e-4):
                keep = np.flatnonzero(f[:k] > cut * float(np.max(f[:k])))
                fn, ft, t = cp.Variable(keep.size), cp.Variable(keep.size), cp.Variable()
                sub = prob.matrix[:, np.concatenate([keep, k + keep])]
                problem = cp.Problem(cp.Maximize(t), [sub @ cp.hstack([fn, ft]) == 0, cp.sum(fn) == keep.size,
                                                      fn >= 0, t <= 1, cp.abs(ft) + t <= mu_c * fn])
                n += 1
                if not _clarabel(cp, problem, p.solver_tolerance):
                    continue
                if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or t.value is None \
                        or not t.value > 0.0:
                    continue
                # judged by the repaired forces alone (an exact certificate whatever the status)
                g = np.zeros(2 * k)
                g[keep], g[k + keep] = fn.value, ft.value
                g = repair_certificate(prob, g, p.zero_force)
                r = friction_ratio(g[:k], g[k:])
                if r < r_best:
                    f_best, r_best = g, r
                if r <= mu_c:
                    return f_best, n
        return f_best, n


@hookimpl
def families_plugins():
    return [SOCPEstimator]
