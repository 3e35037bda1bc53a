"""StabilityEstimator ``lp``: exact mu_min of a 2D contact network with HiGHS.

Problem.  Over contact forces ``f = [f_n | f_t]`` of the backbone
(:mod:`framework.balance`): balance ``A f = 0``, ``f_n >= 0`` and the
normalisation ``mean f_n = 1`` (internally; the returned certificate is
rescaled to ``sum f_n = 1``), find the smallest ``mu`` with
``|f_t| <= mu f_n`` at every contact.  In 2D the friction cone is two
half-planes, so feasibility at fixed mu is a linear program.

Parametrisation by the cone half-angle ``phi`` (``mu = tan phi``) keeps every
coefficient in [0, 1] and makes ``mu = inf`` the ordinary point phi = pi/2::

    G(phi) = min_f  max_c ( |f_t,c| cos phi - f_n,c sin phi )
             s.t.  A f = 0,  f_n >= 0,  sum f_n = k          (an LP in f, s)

G is non-increasing, and ``G(phi) <= 0`` exactly when forces exist with
``|f_t| <= tan(phi) f_n`` (contacts with f_n = 0 then carry f_t = 0), so
``phi* = min {phi : G(phi) <= 0}`` and ``mu_min = tan phi*``.

Methods
-------
``dinkelbach`` (default): the Dinkelbach / Crouzeix-Ferland-Schaible
iteration for generalized linear-fractional programs.  From the forces
``f_k`` solving ``G(phi_k)``, the next angle is the largest contact angle
``phi_{k+1} = max_c atan2(|f_t,c|, f_n,c)`` of those forces; ``phi_k``
decreases monotonically to phi* (each step is a certificate), typically in
3-6 LPs.  When two successive iterates agree to the tolerance, one LP at
``mu_lo = mu_up (1 - rtol) - atol`` must come out infeasible
(``G > 0``): that proves ``mu_lo < mu_min <= mu_up``.  If it does not (the
iteration can stall on degenerate networks where a contact must stay
unloaded), the estimator falls back to bisection on the bracket, so the
answer is always proven to the tolerance.

``bisection``: the plain baseline, bisection of phi on the sign of G, with
the upper end moved to each feasible certificate's own largest angle.

Both first solve the frictionless LP (``f_t = 0``); if normal forces alone
balance the network, mu_min = 0 with an exactly frictionless certificate.
If no balancing forces with ``f_n >= 0`` exist at all, or none at any
finite mu, mu_min = inf with status "infeasible".

Tolerance.  ``mu_up`` is the largest |f_t|/f_n of the returned forces (a
certificate whose balance residual is reported), and the proven lower end is
``mu_lo``; their gap is at most ``rtol * mu_up + atol``.  The lower end is
proven up to the LP's feasibility tolerance ``lp_tolerance`` (forces of
order 1): ``G(phi_lo)`` must exceed it.
"""
from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
import scipy.sparse as sp
from pydantic import Field
from scipy.optimize import linprog

from framework.balance import BalanceProblem, balance_problem, check_certificate, unloaded_mask
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.packing import ContactNetwork
from framework.plugins import hookimpl

HALF_PI = 0.5 * math.pi


class LPSolveError(RuntimeError):
    """HiGHS failed for a reason other than infeasibility."""


class ConeLP:
    """The LP of ``G(phi)`` for one balance problem; the constraint matrix
    is assembled once and only its cone coefficients change with phi."""

    def __init__(self, prob: BalanceProblem, lp_tolerance: float):
        k = prob.k
        self.k = k
        self.prob = prob
        a = prob.matrix.tocsr()
        # equalities: A f = 0 and sum f_n = k (mean normal force 1)
        norm_row = sp.csr_matrix((np.ones(k), (np.zeros(k, dtype=int), np.arange(k))), shape=(1, 2 * k + 1))
        self.a_eq = sp.vstack([sp.hstack([a, sp.csr_matrix((a.shape[0], 1))]), norm_row]).tocsc()
        self.b_eq = np.zeros(a.shape[0] + 1)
        self.b_eq[-1] = float(k)
        eye = sp.identity(k, format="csr")
        ones = sp.csr_matrix(np.ones((k, 1)))
        self._ub_blocks = (eye, ones)
        self.b_ub = np.zeros(2 * k)
        self.c = np.zeros(2 * k + 1)
        self.c[-1] = 1.0
        self.bounds = [(0.0, None)] * k + [(None, None)] * (k + 1)
        self.options = dict(primal_feasibility_tolerance=lp_tolerance,
                            dual_feasibility_tolerance=lp_tolerance, presolve=True)
        # frictionless LP: A_n f_n = 0, sum f_n = k, f_n >= 0
        an = a[:2 * prob.n_disks, :k]
        self.a_eq_n = sp.vstack([an, sp.csr_matrix(np.ones((1, k)))]).tocsc()
        self.b_eq_n = np.zeros(an.shape[0] + 1)
        self.b_eq_n[-1] = float(k)
        self.n_solves = 0

    def _a_ub(self, phi: float) -> sp.csc_matrix:
        eye, ones = self._ub_blocks
        c, s = math.cos(phi), math.sin(phi)
        return sp.vstack([sp.hstack([-s * eye, c * eye, -ones]),
                          sp.hstack([-s * eye, -c * eye, -ones])]).tocsc()

    def solve(self, phi: float):
        """``(G(phi), f)`` or ``(None, None)`` if no balancing f_n >= 0 exist."""
        self.n_solves += 1
        res = linprog(self.c, A_ub=self._a_ub(phi), b_ub=self.b_ub, A_eq=self.a_eq, b_eq=self.b_eq,
                      bounds=self.bounds, method="highs", options=self.options)
        if res.status == 2:
            return None, None
        if res.status != 0:
            raise LPSolveError(f"HiGHS failed at phi = {phi!r}: {res.message}")
        return float(res.fun), res.x[:-1]

    def solve_frictionless(self):
        """Normal forces alone that balance every disk, or None."""
        self.n_solves += 1
        k = self.k
        res = linprog(np.zeros(k), A_eq=self.a_eq_n, b_eq=self.b_eq_n, bounds=[(0.0, None)] * k,
                      method="highs", options=self.options)
        if res.status == 2:
            return None
        if res.status != 0:
            raise LPSolveError(f"HiGHS failed on the frictionless problem: {res.message}")
        return np.concatenate([res.x, np.zeros(k)])


def clean_forces(f: np.ndarray, k: int, zero_force: float) -> np.ndarray:
    """Zero the contacts whose |f_n| and |f_t| are both below
    ``zero_force * max f_n`` and clip LP round-off negatives of f_n."""
    fn, ft = f[:k].copy(), f[k:].copy()
    off = unloaded_mask(fn, ft, zero_force)
    fn[off] = 0.0
    ft[off] = 0.0
    fn = np.maximum(fn, 0.0)
    return np.concatenate([fn, ft])


def max_angle(f: np.ndarray, k: int) -> float:
    """Largest contact-force angle from the normal, atan2(|f_t|, f_n), over
    loaded contacts (cleaned forces: unloaded ones are exactly zero)."""
    fn, ft = f[:k], np.abs(f[k:])
    loaded = (fn > 0.0) | (ft > 0.0)
    if not loaded.any():
        return 0.0
    return float(np.max(np.arctan2(ft[loaded], fn[loaded])))


class LPEstimator(StabilityEstimator):
    """Exact mu_min by linear programming (HiGHS); see the module docstring."""

    name = "lp"

    class Params(Params):
        method: Literal["dinkelbach", "bisection"] = Field(
            "dinkelbach", description="Dinkelbach iteration with a proven bracket, or plain bisection")
        rtol: float = Field(1e-9, ge=1e-13, le=0.1, description="relative tolerance on mu_min")
        atol: float = Field(1e-12, ge=0.0, le=1e-3, description="absolute tolerance on mu_min")
        lp_tolerance: float = Field(1e-10, ge=1e-12, le=1e-6,
                                    description="HiGHS primal/dual feasibility tolerance (forces of mean 1)")
        zero_force: float = Field(1e-11, ge=0.0, le=1e-6,
                                  description="contacts below this fraction of max f_n count as unloaded")
        max_lp_solves: int = Field(200, ge=2, le=10000, description="limit on LP solves per network")

    # ------------------------------------------------------------------
    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        t0 = time.perf_counter()
        prob = balance_problem(network, frictional=True)
        lp = ConeLP(prob, self.params.lp_tolerance)
        status, f, lo, info = self._solve(lp)
        return self._result(network, prob, f, status, lo, lp.n_solves, t0, info)

    # ------------------------------------------------------------------
    def _certificate(self, f: np.ndarray, k: int) -> tuple[np.ndarray, float]:
        fc = clean_forces(f, k, self.params.zero_force)
        return fc, max_angle(fc, k)

    def _gap_ok(self, lo_phi: float, up_phi: float) -> bool:
        mu_up = math.tan(up_phi)
        return mu_up - math.tan(lo_phi) <= self.params.rtol * mu_up + self.params.atol

    def _target_lo(self, up_phi: float) -> float:
        """Angle of ``mu_up (1 - rtol) - atol`` (clipped at 0)."""
        mu_lo = math.tan(up_phi) * (1.0 - self.params.rtol) - self.params.atol
        return math.atan(max(mu_lo, 0.0))

    def _solve(self, lp: ConeLP):
        """Returns (status, forces, proven lower angle, info)."""
        k = lp.k
        f0 = lp.solve_frictionless()
        if f0 is not None:
            return "optimal", f0, 0.0, {"phase": "frictionless"}
        g_inf, f = lp.solve(HALF_PI)
        if g_inf is None:
            return "infeasible", None, HALF_PI, {"reason": "no balancing forces with f_n >= 0 exist"}
        tol = self.params.lp_tolerance
        lo = 0.0  # frictionless LP infeasible: mu_min > 0
        best_f, up = self._certificate(f, k)
        if g_inf > -tol or up >= HALF_PI:
            # every balancing set leaves some contact without normal force:
            # no strictly positive start, bisect on [0, pi/2]
            best_f, up = (None, HALF_PI) if up >= HALF_PI else (best_f, up)
            return self._bisect(lp, lo, up, best_f, {"phase": "bisection (degenerate start)"})
        if self.params.method == "bisection":
            return self._bisect(lp, lo, up, best_f, {"phase": "bisection"})
        return self._dinkelbach(lp, lo, up, best_f)

    def _dinkelbach(self, lp: ConeLP, lo: float, up: float, best_f: np.ndarray):
        k, tol = lp.k, self.params.lp_tolerance
        n_verify = 0
        phi = up
        while lp.n_solves < self.params.max_lp_solves:
            g, f = lp.solve(phi)
            if g is None:  # cannot happen once G(pi/2) was feasible; be explicit
                raise LPSolveError("HiGHS reported infeasible balance after a feasible solve")
            if g > tol:
                lo = max(lo, phi)
            else:
                fc, ang = self._certificate(f, k)
                if ang < up:
                    best_f, up = fc, ang
            if self._gap_ok(lo, up):
                return "optimal", best_f, lo, {"phase": "dinkelbach", "verifications": n_verify}
            stalled = g > tol or not (up < phi - 0.5 * (phi - self._target_lo(phi)))
            if stalled:
                # converged (or stalled): prove the lower end, else bisect
                if g <= tol and n_verify >= 2:
                    return self._bisect(lp, lo, up, best_f, {"phase": "dinkelbach -> bisection"})
                n_verify += 1
                phi = self._target_lo(up)
                if phi <= lo:
                    return "optimal", best_f, lo, {"phase": "dinkelbach", "verifications": n_verify}
            else:
                phi = up
        return "approximate", best_f, lo, {"phase": "dinkelbach", "reason": "max_lp_solves reached"}

    def _bisect(self, lp: ConeLP, lo: float, up: float, best_f, info: dict):
        k, tol = lp.k, self.params.lp_tolerance
        while not self._gap_ok(lo, up):
            if lp.n_solves >= self.params.max_lp_solves:
                return ("approximate" if best_f is not None else "infeasible"), best_f, lo, \
                    {**info, "reason": "max_lp_solves reached"}
            if up >= HALF_PI and HALF_PI - lo <= 1e-12:
                break
            mid = 0.5 * (lo + up)
            g, f = lp.solve(mid)
            if g is None:
                raise LPSolveError("HiGHS reported infeasible balance after a feasible solve")
            if g > tol:
                lo = mid
            else:
                fc, ang = self._certificate(f, k)
                best_f, up = (fc, ang) if ang < up else (best_f, min(up, mid))
                if ang >= up and best_f is None:
                    best_f = fc
        if best_f is None or up >= HALF_PI:
            return "infeasible", None, lo, {**info, "reason": "balance needs a contact without normal force"}
        return "optimal", best_f, lo, info

    # ------------------------------------------------------------------
    def _result(self, network, prob, f, status, lo, n_solves, t0, info) -> MuMinResult:
        n_all = len(network.pairs)
        info = {**info, "lp_solves": n_solves, "mu_lower": math.tan(lo) if lo < HALF_PI else math.inf}
        if f is None:
            return MuMinResult(math.inf, np.zeros(n_all), np.zeros(n_all), "infeasible",
                               time.perf_counter() - t0, math.nan, info)
        fn, ft = prob.split(f)
        total = float(np.sum(fn))
        fn, ft = fn / total, ft / total
        cert = check_certificate(network, fn, ft)
        return MuMinResult(cert.max_ratio, fn, ft, status, time.perf_counter() - t0, cert.residual, info)


@hookimpl
def families_plugins():
    return [LPEstimator]
