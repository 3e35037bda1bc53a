"""StabilityEstimator ``lp``: exact mu_min of a 2D contact network with HiGHS.

Problem.  Over the backbone's contact forces ``f = [f_n | f_t]``
(:mod:`framework.balance`): balance ``A f = 0``, ``f_n >= 0``, a
normalisation (mean ``f_n = 1`` inside the LP; the returned certificate is
rescaled to ``sum f_n = 1``), and the smallest ``mu`` with
``|f_t| <= mu f_n`` at every contact.  In 2D the friction cone is two
half-planes, so at a fixed cone half-angle phi (``mu = tan phi``) this is the
linear program ``G(phi)`` of :mod:`plugins.stability.cone_lp`:
``G(phi) <= 0`` iff the network is stable at ``mu = tan phi``, and
``mu_min = tan phi*`` with ``phi* = min {phi : G(phi) <= 0}``.  The angle
keeps every coefficient in [0, 1] and puts ``mu = inf`` at phi = pi/2.

Methods
-------
``newton`` (default): a safeguarded root finder on a bracket
``lo < phi* <= hi``.  Below phi*, G is positive and its slope comes from
the LP duals (envelope theorem), so Newton steps approach phi* from below;
each trial is placed a quarter-tolerance above the Newton estimate so that
it lands on the feasible side, whose LP solution is a certificate whose own
largest angle becomes ``hi`` (a Dinkelbach step for free).  After such a
landing one LP at ``mu_up (1 - rtol) - atol`` must come out infeasible,
which proves the bracket.  Steps that would leave the bracket or that
reduce G by less than half fall back to bisection, so the method never
does worse than bisection.  Typically 4-6 warm-started LPs.

``bisection``: the baseline, bisection of phi on the sign of G (with ``hi``
moved to each feasible certificate's own largest angle).

Both start at phi = 0: ``G(0) <= lp_tolerance`` means normal forces alone
balance the network, and the frictionless LP then gives mu_min = 0 with an
exactly frictionless certificate.  If no balancing forces with f_n >= 0
exist, or none at any finite mu, mu_min = inf with status "infeasible".

Tolerance.  The reported mu_min is the largest |f_t|/f_n of the returned
forces (a certificate; its balance residual is reported).  The proven lower
end ``info["mu_lower"]`` satisfies ``mu_min - mu_lower <= rtol mu_min + atol``;
"proven" means HiGHS found ``G > lp_tolerance`` there (forces of order 1).
"""
from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
from pydantic import Field

from framework.balance import balance_problem, check_certificate, unloaded_mask
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.packing import ContactNetwork
from framework.plugins import hookimpl
from plugins.stability.cone_lp import ConeSolve, cone_model

HALF_PI = 0.5 * math.pi


def clean_forces(f: np.ndarray, k: int, zero_force: float) -> np.ndarray:
    """Zero the contacts whose |f_n| and |f_t| are both below
    ``zero_force * max f_n`` and clip LP round-off negatives of f_n."""
    fn, ft = f[:k].copy(), f[k:].copy()
    off = unloaded_mask(fn, ft, zero_force)
    fn[off] = 0.0
    ft[off] = 0.0
    return np.concatenate([np.maximum(fn, 0.0), ft])


def max_angle(f: np.ndarray, k: int) -> float:
    """Largest contact-force angle from the normal, ``atan2(|f_t|, f_n)``,
    over loaded contacts (unloaded ones are exactly zero after cleaning)."""
    fn, ft = f[:k], np.abs(f[k:])
    loaded = (fn > 0.0) | (ft > 0.0)
    if not loaded.any():
        return 0.0
    return float(np.max(np.arctan2(ft[loaded], fn[loaded])))


class LPEstimator(StabilityEstimator):
    """Exact mu_min by linear programming (HiGHS); see the module docstring."""

    name = "lp"

    class Params(Params):
        method: Literal["newton", "bisection"] = Field(
            "newton", description="safeguarded Newton on G(phi) with a proven bracket, or plain bisection")
        backend: Literal["auto", "highs_warm", "linprog"] = Field(
            "auto", description="warm-started HiGHS instance, or cold scipy.optimize.linprog per LP; "
                                "auto = highs_warm when a HiGHS binding is importable")
        rtol: float = Field(1e-9, ge=1e-13, le=0.1, description="relative tolerance on mu_min")
        atol: float = Field(1e-12, ge=0.0, le=1e-3, description="absolute tolerance on mu_min")
        lp_tolerance: float = Field(1e-10, ge=1e-12, le=1e-6,
                                    description="HiGHS primal/dual feasibility tolerance (forces of mean 1)")
        zero_force: float = Field(1e-9, ge=0.0, le=1e-6,
                                  description="contacts below this fraction of max f_n count as unloaded")
        max_lp_solves: int = Field(200, ge=2, le=10000, description="limit on LP solves per network")

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        t0 = time.perf_counter()
        prob = balance_problem(network, frictional=True)
        model = cone_model(prob, self.params.lp_tolerance, self.params.backend)
        status, f, lo, info = self._solve(model)
        info = {**info, "lp_solves": model.n_solves, "backend": model.name,
                "mu_lower": math.tan(lo) if lo < HALF_PI else math.inf}
        n_all = len(network.pairs)
        if f is None:
            return MuMinResult(math.inf, np.zeros(n_all), np.zeros(n_all), status,
                               time.perf_counter() - t0, math.nan, info)
        fn, ft = prob.split(f)
        total = float(np.sum(fn))
        fn, ft = fn / total, ft / total
        cert = check_certificate(network, fn, ft)
        return MuMinResult(cert.max_ratio, fn, ft, status, time.perf_counter() - t0, cert.residual, info)

    # ------------------------------------------------------------------
    def _gap_ok(self, lo: float, hi: float) -> bool:
        mu_hi = math.tan(hi)
        return mu_hi - math.tan(lo) <= self.params.rtol * mu_hi + self.params.atol

    def _below(self, phi: float) -> float:
        """Angle of ``tan(phi) (1 - rtol) - atol`` (clipped at 0)."""
        return math.atan(max(math.tan(phi) * (1.0 - self.params.rtol) - self.params.atol, 0.0))

    def _above(self, phi: float) -> float:
        """Angle a quarter-tolerance above ``tan(phi)``."""
        p = self.params
        return math.atan(math.tan(phi) * (1.0 + 0.25 * p.rtol) + 0.25 * p.atol)

    def _newton_trial(self, lo: float, r_lo: float, prev: tuple[float, float] | None, hi: float) -> float | None:
        """Newton estimate of phi* from the infeasible side, nudged above.

        With ``r = G / (-G')``, the model ``G ~ c (phi* - phi)^p`` gives
        ``phi* = phi + p r``; p is 1 where G crosses zero with a slope and 2
        where it touches zero (networks with contacts that must stay
        unloaded), and is estimated from the last two infeasible points
        (``p = -dphi / dr``, clipped to [1, 3]).  ``None`` when unusable.
        """
        if not (r_lo > 0.0 and math.isfinite(r_lo)):
            return None
        order = 1.0
        if prev is not None and prev[1] > r_lo:
            order = min(max((lo - prev[0]) / (prev[1] - r_lo), 1.0), 3.0)
        est = lo + order * r_lo
        if not lo < est < HALF_PI:
            return None
        trial = self._above(est)
        return trial if lo < trial < hi else None

    def _solve(self, model):
        """Returns ``(status, forces or None, proven lower angle, info)``."""
        p = self.params
        k, tol = model.k, p.lp_tolerance
        first = model.solve(0.0)
        if first is None:
            return "infeasible", None, HALF_PI, {"reason": "no balancing forces with f_n >= 0 exist"}
        if first.value <= tol:
            f0 = model.frictionless()
            f = f0 if f0 is not None else clean_forces(first.forces, k, p.zero_force)
            return "optimal", f, 0.0, {"phase": "frictionless"}
        lo, r_lo, prev = 0.0, first.value / first.descent if first.descent > 0 else math.inf, None
        g_lo = first.value
        hi, best_f, best_ang = HALF_PI, None, HALF_PI
        verify_next = force_bisect = False
        n_newton = n_bisect = n_ambiguous = 0
        while not self._gap_ok(lo, hi) and HALF_PI - lo > 1e-12:
            if model.n_solves >= p.max_lp_solves:
                return ("approximate" if best_f is not None else "infeasible"), best_f, lo, \
                    {"phase": p.method, "reason": "max_lp_solves reached"}
            trial, from_newton = None, False
            if p.method == "newton" and verify_next:
                trial = self._below(hi)
                trial = trial if lo < trial < hi else None
            elif p.method == "newton" and not force_bisect:
                trial = self._newton_trial(lo, r_lo, prev, hi)
                from_newton = trial is not None
            if trial is None:
                trial = 0.5 * (lo + hi)
                n_bisect += 1
            else:
                n_newton += 1
            verify_next = force_bisect = False
            sol = model.solve(trial)
            if sol is None:
                raise RuntimeError("HiGHS reported no balancing forces after a feasible solve")
            fc = clean_forces(sol.forces, k, p.zero_force)
            ang = max_angle(fc, k)
            if sol.value <= tol:
                # stable at the trial angle (to the LP tolerance); the forces
                # may do better (their own largest angle), or, on contacts
                # loaded at the LP-tolerance level, exceed it by ~lp_tolerance
                n_ambiguous += ang > trial
                if ang < best_ang:
                    best_f, best_ang = fc, ang
                hi = min(trial, ang, hi)
                verify_next = from_newton
                continue
            force_bisect = from_newton and sol.value > 0.5 * g_lo
            r = sol.value / sol.descent if sol.descent > 0 else math.inf
            prev = (lo, r_lo) if lo > 0.0 else None
            lo, r_lo, g_lo = trial, r, sol.value
        info = {"phase": p.method, "newton_steps": n_newton, "bisection_steps": n_bisect,
                "certificate_above_trial": n_ambiguous}
        if best_f is None or best_ang >= HALF_PI:
            return "infeasible", None, lo, {**info, "reason": "balance needs a contact without normal force"}
        return "optimal", best_f, lo, info


@hookimpl
def families_plugins():
    return [LPEstimator]
