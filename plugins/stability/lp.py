"""StabilityEstimator ``lp``: exact mu_min of a 2D contact network with HiGHS,
and ``lp_pyramid``: a proven bracket of mu_min of a 3D one (polyhedral cones,
:class:`PyramidLPEstimator`).

Problem.  Over the backbone's contact forces ``f = [f_n | f_t]``
(:mod:`framework.physics.balance`): balance ``A f = 0``, ``f_n >= 0``, a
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
``newton`` (default): a bracketed root finder driven by a model of G from
its infeasible side.  Below phi*, G is positive and smooth between basis
changes, with slope ``-D`` from the LP duals (envelope theorem); above phi*
it is often identically 0 (networks whose optimum must leave contacts
unloaded), so only the infeasible side carries information.  The root is
estimated by the Hermite cubic through the last two infeasible points
(Newton from the last one when only one exists or when the cubic's step is
not within a factor 2 of Newton's), with an uncertainty equal to the
distance between the two estimates.  Trials aim below the estimate by its
uncertainty (an infeasible landing is a new, closer model point); once the
uncertainty is under a quarter of the tolerance, one trial just above the
root (its LP solution is the certificate; its own largest angle is a
Dinkelbach jump of ``hi``) and one just below ``hi`` (the proof: it must
come out infeasible; placed at 99 % of the tolerance below ``hi``, so
that it closes the gap test).  A feasible landing where none was expected steps
down from ``hi`` by ``0.05 (hi - lo)``, four times farther each time.  An
infeasible landing that reduced G by less than half is followed by one
bisection.  Typically 8-13 warm-started LPs (the former Newton-from-below
with bisection fallback needed 24-55).

``bisection``: the baseline, bisection of phi on the sign of G (with ``hi``
moved to each feasible certificate's own largest angle).

Backends (:mod:`plugins.stability.cone_lp`).  ``auto`` uses the edge form
of the cone (no cone rows; ``highs_edge``) with interior-point solves for the
first LP and for jumps of the angle above ``ipm_jump``, on networks with at
least ``ipm_min_contacts`` backbone contacts (at N = 1024 a far jump costs
10k-37k dual simplex pivots warm, 0.5-1 s by IPM with crossover); smaller
networks keep the cone-row model ``highs_warm`` with warm dual simplex,
which is faster there (measured in docs/stability.md).

Both start at phi = 0: ``G(0) <= lp_tolerance`` means normal forces alone
balance the network, and the frictionless LP then gives mu_min = 0 with an
exactly frictionless certificate.  If no balancing forces with f_n >= 0
exist, or none at any finite mu, mu_min = inf with status "infeasible".

Tolerance.  The reported mu_min is the largest |f_t|/f_n of the returned
forces (a certificate; its balance residual is reported).  The proven lower
end ``info["mu_lower"]`` satisfies ``mu_min - mu_lower <= rtol mu_min + atol``;
"proven" means HiGHS found ``G > lp_tolerance`` there (forces of order 1).
An LP solution feasible at a trial angle satisfies its cone rows only to
HiGHS's tolerance, so on a contact loaded at the tolerance level its ratio
can exceed the trial angle's by ~lp_tolerance / f_n; every feasible
landing's forces are therefore moved exactly into the trial cone
(:func:`onto_cone`: where its ratio exceeds the trial's by more than
rtol, f_n raised by at most 10 lp_tolerance), so that the certificate's
ratio is the trial's to rtol, which the gap test compares with the lower
end.  Without that step the certificate of 2 of 2568 nodes of an N = 6
spring-network unit sat 0.8 % above the proven lower end; with it, the
measured gap ``mu_min - mu_lower`` of the 3988 nodes with 0 < mu_min < inf
of two such units is below 1e-7 relative on all but 41 and at most 5.2e-6
(before: 118 above 1e-7, 2 above 1e-4; rtol 1e-8, lp_tolerance 1e-10;
the rest are shortfalls too large to correct within 10 lp_tolerance);
the slope of G near the root (0.05-1 here) sets how small a gap HiGHS's
tolerance can prove.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Literal

import numpy as np
from pydantic import Field

from framework.physics.balance import balance_problem, check_certificate, unloaded_mask
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.physics.packing import ContactNetwork
from framework.plugins import hookimpl
from plugins.stability.cone_lp import LinprogConeModel, LPSolveError, cone_model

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


def onto_cone(f: np.ndarray, k: int, phi: float, tol: float, rtol: float) -> tuple[np.ndarray, int]:
    """Forces of an LP solution feasible at cone angle ``phi`` to HiGHS's
    tolerance, moved into that cone where the tolerance let a contact's
    ratio exceed tan(phi) by more than ``rtol``: such a contact's ``f_n`` is
    raised to ``|f_t| / tan(phi)`` when that is a raise of at most
    ``min(4 tol / sin(phi), 10 tol)`` (forces of mean 1; the LP's cone row
    and its excess are each within ``tol``), so the balance residual it adds
    is of the LP's own order.  Contacts whose excess is below ``rtol``
    relative are left as they are: moving them gains nothing against the
    root finder's tolerance and costs balance (an N = 128 network at
    mu = 0.0065 had its certificate moved 3.8e-9 below socp's proven lower
    end so).  Returns ``(forces, contacts raised)``.

    Without it a contact loaded at the tolerance level (f_n ~ 1e-8) can
    carry a ratio ~ tol / f_n above tan(phi): seen 0.8 % above the proven
    lower end on an N = 6 spring-network node, whose certificate the search
    had accepted against the trial angle instead."""
    t = math.tan(phi)
    if not 0.0 < t < math.inf:
        return f, 0
    fn, ft = f[:k], np.abs(f[k:2 * k])
    need = ft / t
    short = need - fn
    fix = (short > rtol * fn) & (short <= min(4.0 * tol / math.sin(phi), 10.0 * tol))
    n = int(np.count_nonzero(fix))
    if n == 0:
        return f, 0
    out = f.copy()
    out[:k][fix] = need[fix]
    return out, n


def first_positive_root(c3: float, c2: float, c1: float, c0: float) -> float | None:
    """Smallest t > 0 with ``c3 t^3 + c2 t^2 + c1 t + c0 = 0``, for ``c0 > 0``
    (the Hermite model of G from an infeasible point, where G > 0); ``None``
    if the polynomial stays positive on (0, inf).

    Plain floats, no eigenvalues: the positive critical points (roots of the
    derivative) cut (0, inf) into intervals where the polynomial is monotone;
    the first interval whose right end is not positive holds the root, found
    by Newton steps kept inside a shrinking bracket (bisection when a step
    leaves it) to a relative width of 4 eps.  The last interval reaches to
    infinity when the leading coefficient is negative; its right end is
    found by doubling.  ``numpy.roots`` (a companion-matrix eigenvalue
    problem) cost 0.1 ms per call here, a tenth of an N = 6 mu_min."""
    def p(t):
        return ((c3 * t + c2) * t + c1) * t + c0

    def dp(t):
        return (3.0 * c3 * t + 2.0 * c2) * t + c1

    # positive roots of p' = 3 c3 t^2 + 2 c2 t + c1 (stable quadratic formula)
    crit = []
    qa, qb, qc = 3.0 * c3, 2.0 * c2, c1
    if qa != 0.0:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            q = -0.5 * (qb + math.copysign(math.sqrt(disc), qb))
            crit = [q / qa] + ([qc / q] if q != 0.0 else [])
    elif qb != 0.0:
        crit = [-qc / qb]
    lo = 0.0
    hi = None
    for t in sorted(c for c in crit if c > 0.0 and math.isfinite(c)):
        if p(t) <= 0.0:
            hi = t
            break
        lo = t
    if hi is None:
        lead = next((c for c in (c3, c2, c1) if c != 0.0), 0.0)
        if not lead < 0.0:
            return None
        hi = max(2.0 * lo, 1e-300) if lo > 0.0 else 1.0
        for _ in range(2100):
            if p(hi) <= 0.0:
                break
            lo, hi = hi, 2.0 * hi
        else:
            return None
    if p(hi) == 0.0:
        return hi
    t = 0.5 * (lo + hi)
    for _ in range(200):
        v = p(t)
        if v == 0.0:
            return t
        if v > 0.0:
            lo = t
        else:
            hi = t
        if hi - lo <= 4.0 * sys.float_info.epsilon * hi:
            break
        d = dp(t)
        step = t - v / d if d != 0.0 else None
        t = step if step is not None and lo < step < hi else 0.5 * (lo + hi)
    return 0.5 * (lo + hi)


class LPEstimator(StabilityEstimator):
    """Exact mu_min by linear programming (HiGHS); see the module docstring."""

    name = "lp"

    class Tolerances(Params):
        """The root finder's tolerances and limits, shared with lp_pyramid."""
        rtol: float = Field(1e-8, ge=1e-13, le=0.1,
                            description="relative tolerance on mu_min (lp_pyramid: on the pyramid's m*)")
        atol: float = Field(1e-12, ge=0.0, le=1e-3,
                            description="absolute tolerance on mu_min (lp_pyramid: on the pyramid's m*)")
        lp_tolerance: float = Field(1e-10, ge=1e-12, le=1e-6,
                                    description="HiGHS primal/dual feasibility tolerance (forces of mean 1)")
        zero_force: float = Field(1e-9, ge=0.0, le=1e-6,
                                  description="contacts below this fraction of max f_n count as unloaded")
        max_lp_solves: int = Field(200, ge=2, le=10000, description="limit on LP solves per network")

    class Params(Tolerances):
        method: Literal["newton", "bisection"] = Field(
            "newton", description="safeguarded Newton on G(phi) with a proven bracket, or plain bisection")
        backend: Literal["auto", "highs_edge", "highs_warm", "linprog"] = Field(
            "auto", description="warm-started HiGHS instance with the cone by its edges (highs_edge) or by "
                                "cone rows (highs_warm, the former default), or cold scipy.optimize.linprog "
                                "per LP; auto = highs_edge for networks with at least ipm_min_contacts backbone "
                                "contacts, else highs_warm (linprog without a HiGHS binding)")
        ipm_min_contacts: int = Field(
            1000, ge=0, description="highs_edge: networks with at least this many backbone contacts solve "
                                    "the first LP, and any LP whose angle is more than ipm_jump from the last "
                                    "one, by interior point with crossover instead of warm dual simplex")
        ipm_jump: float = Field(0.01, ge=0.0, description="angle jump (radians) above which an LP counts as far")
        pricing: Literal["devex", "steepest_edge"] = Field(
            "devex", description="highs_warm: HiGHS dual simplex pricing (devex without presolve, or "
                                 "HiGHS's default dual steepest edge)")

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        return self._estimate(network, None)

    def mu_min_near(self, network: ContactNetwork, near: float) -> MuMinResult:
        """The root finder's first trial just below ``near`` (:meth:`_solve`'s
        ``start``) instead of at phi = 0: on the nodes of two N = 6
        spring-network units, started at the previous node's mu_min, 6.5 and
        6.9 LPs per network instead of 7.7 and 8.9.  The
        bracket and the certificate are proven as without it; mu_min can
        differ from :meth:`mu_min`'s within ``rtol``."""
        ok = near is not None and math.isfinite(near) and near > 0.0
        return self._estimate(network, math.atan(near) if ok else None)

    #: relative distance below the expected angle of the first trial of :meth:`mu_min_near`
    START_BELOW = 0.02

    def _estimate(self, network: ContactNetwork, start: float | None) -> MuMinResult:
        self.require_dimension(network)
        t0 = time.perf_counter()
        prob = balance_problem(network, frictional=True)
        backend = self.params.backend
        if backend == "auto" and prob.k >= self.params.ipm_min_contacts:
            backend = "highs_edge"
        model = cone_model(prob, self.params.lp_tolerance, backend, self.params.pricing)
        # HiGHS's dual simplex can end with model status "Unknown" (seen at phi = 0 on
        # N = 6 spring-network points next to a frictionless self-stress, highspy
        # 1.16, warm and cold alike): fall back to a cold dual simplex, then to the
        # interior point method, and report a failure as a status, never a crash
        errors, solves = [], 0
        for fallback in (None, "highs", "highs-ipm"):
            if fallback is not None:
                model = LinprogConeModel(prob, self.params.lp_tolerance, fallback)
            try:
                status, f, lo, info = self._solve(model, start=start if fallback is None else None)
                break
            except LPSolveError as err:
                errors.append(str(err))
                solves += model.n_solves
        else:
            n_all = len(network.pairs)
            return self.result(math.nan, np.zeros(n_all), np.zeros(n_all), "failed", time.perf_counter() - t0,
                               math.nan, {"errors": errors, "lp_solves": solves})
        if errors:
            info = {**info, "fallback": {"method": model.method, "errors": errors, "lp_solves_before": solves}}
        info = {**info, "lp_solves": model.n_solves, "backend": model.name,
                "ipm_solves": getattr(model, "n_ipm", 0),
                "mu_lower": math.tan(lo) if lo < HALF_PI else math.inf}
        n_all = len(network.pairs)
        if f is None:
            return self.result(math.inf, np.zeros(n_all), np.zeros(n_all), status,
                               time.perf_counter() - t0, math.nan, info)
        fn, ft = prob.split(f)
        total = float(np.sum(fn))
        fn, ft = fn / total, ft / total
        cert = check_certificate(network, fn, ft, problem=prob)
        return self.result(cert.max_ratio, fn, ft, status, time.perf_counter() - t0, cert.residual, info)

    # ------------------------------------------------------------------
    def _gap_ok(self, lo: float, hi: float) -> bool:
        mu_hi = math.tan(hi)
        return mu_hi - math.tan(lo) <= self.params.rtol * mu_hi + self.params.atol

    #: share of the tolerance at which the proof trial sits below a certificate: aimed at
    #: the full tolerance, an infeasible proof failed the gap test of _gap_ok by round-off
    #: on about half of the networks, and each failure cost one or two more LPs
    PROOF_SHARE = 0.99

    def _proof(self, hi: float) -> float:
        """The proof trial below a certificate at ``hi``: :meth:`_below` at
        ``PROOF_SHARE`` of the tolerance, then up towards ``hi`` by units in
        the last place while the gap test would still fail (only where the
        tolerance is a few ulps of the angle: rtol 1e-12 at mu ~ 100; at the
        default rtol the share alone suffices), at most 64 of them."""
        lo = self._below(hi, self.PROOF_SHARE)
        for _ in range(64):
            if self._gap_ok(lo, hi):
                break
            up = math.nextafter(lo, hi)
            if not up < hi:
                break
            lo = up
        return lo

    def _below(self, phi: float, share: float = 1.0) -> float:
        """Angle of ``tan(phi) (1 - share rtol) - share atol`` (clipped at 0)."""
        p = self.params
        return math.atan(max(math.tan(phi) * (1.0 - share * p.rtol) - share * p.atol, 0.0))

    def _above(self, phi: float) -> float:
        """Angle a quarter-tolerance above ``tan(phi)``."""
        p = self.params
        return math.atan(math.tan(phi) * (1.0 + 0.25 * p.rtol) + 0.25 * p.atol)

    def _root_model(self, lower: list[tuple[float, float, float]]) -> tuple[float, float] | None:
        """Root estimate of G from the infeasible points ``(phi, G, D)``.

        One point: Newton, ``phi + G / D``.  Two or more: the root in
        ``(phi_last, pi/2)`` of the Hermite cubic through the last two points
        (values and slopes ``-D``), third order where G is smooth.  The
        second number is the model's own uncertainty: the distance between
        the cubic's root and the Newton estimate from the last point (the
        Newton distance itself when there is only one point).
        """
        x1, g1, d1 = lower[-1]
        if not (d1 > 0.0 and math.isfinite(g1)):
            return None
        newton = x1 + g1 / d1
        if len(lower) < 2:
            return newton, g1 / d1
        x0, g0, d0 = lower[-2]
        h = x0 - x1
        if not h < 0.0 or not d0 > 0.0:
            return newton, g1 / d1
        # p(t) = g1 - d1 t + a t^2 + b t^3, t = phi - x1, matching G and -D at t = h
        r1 = g0 - g1 + d1 * h
        r2 = -d0 + d1
        a = (3.0 * r1 - h * r2) / h ** 2
        b = (h * r2 - 2.0 * r1) / h ** 3
        t_root = first_positive_root(b, a, -d1, g1)
        if t_root is None:
            return newton, g1 / d1
        est = x1 + t_root
        step = g1 / d1
        if not 0.5 * step <= est - x1 <= 2.0 * step:
            # the cubic spans a kink of G (a change of optimal basis): trust Newton,
            # with its own step as the uncertainty
            return newton, step
        return est, abs(est - newton)

    def _solve(self, model, clean=None, angle=None, start=None, polish=True):
        """Returns ``(status, forces or None, proven lower angle, info)``.

        ``clean(f)`` zeroes unloaded contacts of an LP solution and ``angle(f)``
        is the largest cone angle of forces, in the model's own cone (default:
        the 2D :func:`clean_forces` and :func:`max_angle`; the pyramid of
        :class:`PyramidLPEstimator` passes its gauge).  ``polish``: every
        feasible landing's forces go :func:`onto_cone` at the trial angle
        (the 2D cone; the pyramid passes False).

        ``start``: an angle near the expected root.  The first LP is then
        at ``(1 - START_BELOW) start``: infeasible there (G > lp_tolerance),
        it is the first model point and a proof that mu_min > 0, so phi = 0
        is never solved; feasible, it is a certificate (``hi``), and the
        search goes on from phi = 0 as without a start."""
        p = self.params
        k, tol = model.k, p.lp_tolerance
        if clean is None:
            def clean(f):
                return clean_forces(f, k, p.zero_force)
        if angle is None:
            def angle(f):
                return max_angle(f, k)
        n_polished = 0

        def certificate(sol, trial):
            """A feasible landing's forces, cleaned (and moved onto the trial cone), and their angle."""
            nonlocal n_polished
            fc = clean(sol.forces)
            if polish:
                fc, raised = onto_cone(fc, k, trial, tol, p.rtol)
                n_polished += raised
            return fc, angle(fc)
        big = getattr(model, "n_ipm", None) is not None and k >= p.ipm_min_contacts
        last_phi = [None]

        def solve(phi):
            far = big and (last_phi[0] is None or abs(phi - last_phi[0]) > p.ipm_jump)
            last_phi[0] = phi
            return model.solve(phi, ipm=True) if far else model.solve(phi)

        hi, best_f, best_ang = HALF_PI, None, HALF_PI
        first, lo = None, 0.0
        if start is not None and 0.0 < start < HALF_PI:
            trial = (1.0 - self.START_BELOW) * start
            sol = solve(trial)
            if sol is None:
                return "infeasible", None, HALF_PI, {"reason": "no balancing forces with f_n >= 0 exist"}
            if sol.value > tol:
                first, lo = sol, trial
            else:
                best_f, best_ang = certificate(sol, trial)
                hi = min(trial, best_ang)
        if first is None:
            first = solve(0.0)
            if first is None:
                return "infeasible", None, HALF_PI, {"reason": "no balancing forces with f_n >= 0 exist"}
            if first.value <= tol:
                # HiGHS's frictionless optimum may carry round-off negatives (-5e-11 seen): the
                # same cleaning as every other certificate, or the checked ratio is infinite
                f0 = model.frictionless()
                f = clean(f0 if f0 is not None else first.forces)
                return "optimal", f, 0.0, {"phase": "frictionless"}
        lower = [(lo, first.value, first.descent)]
        n_model = n_bisect = n_ambiguous = 0
        bisect_next = False
        last = None          # kind of the last trial: "below", "above", "proof", "down"
        n_down = 0           # consecutive feasible landings where the model expected none
        while not self._gap_ok(lo, hi) and HALF_PI - lo > 1e-12:
            if model.n_solves >= p.max_lp_solves:
                return ("approximate" if best_f is not None else "infeasible"), best_f, lo, \
                    {"phase": p.method, "reason": "max_lp_solves reached"}
            trial, kind = None, None
            est = self._root_model(lower) if p.method == "newton" and not bisect_next else None
            if est is not None:
                root, err = est
                tol_phi = hi - self._below(hi) if hi < HALF_PI else 0.0
                if best_f is not None and (last == "above"):
                    trial, kind = self._proof(hi), "proof"
                elif best_f is not None and (n_down > 0 or root >= hi - tol_phi):
                    # the model put the root at or above a certificate: step down from
                    # hi, farther each time (an infeasible landing is a model point)
                    trial, kind = hi - max(tol_phi, 0.05 * (hi - lo)) * 4.0 ** n_down, "down"
                elif best_f is not None and err <= 0.25 * tol_phi:
                    # the model is good to the tolerance: aim just above the root (a
                    # certificate); the next trial is just below it (the proof)
                    trial, kind = min(self._above(root), self._below(hi)), "above"
                else:
                    # aim below the root by its uncertainty: an infeasible landing is a
                    # new model point, a feasible one a certificate
                    trial = root - max(err, tol_phi) if len(lower) > 1 else root
                    kind = "below"
                if not lo < trial < hi:
                    trial = None
            if trial is None and hi >= HALF_PI and est is not None:
                # no certificate yet: bisection against pi/2 would land far above
                trial = min(lo + 2.0 * (est[0] - lo), 0.5 * (lo + hi))
                trial = trial if trial > lo else None
            if trial is None:
                trial = 0.5 * (lo + hi)
                n_bisect += 1
            else:
                n_model += 1
            bisect_next = False
            sol = solve(trial)
            if sol is None:
                raise RuntimeError("HiGHS reported no balancing forces after a feasible solve")
            if sol.value <= tol:
                fc, ang = certificate(sol, trial)
                # stable at the trial angle (to the LP tolerance); the forces may do
                # better (their own largest angle: a Dinkelbach jump) or, on contacts
                # whose shortfall was beyond what onto_cone corrects, exceed it
                n_ambiguous += ang > trial
                if ang < best_ang:
                    best_f, best_ang = fc, ang
                hi = min(trial, ang, hi)
                n_down = n_down + 1 if kind in ("proof", "down", "below") else 0
                last = kind
                continue
            last, n_down = kind, 0
            # an infeasible landing that barely reduced G: the model is off, bisect once
            bisect_next = sol.value > 0.5 * lower[-1][1]
            lower.append((trial, sol.value, sol.descent))
            lo = trial
        info = {"phase": p.method, "model_steps": n_model, "bisection_steps": n_bisect,
                "certificate_above_trial": n_ambiguous, "normal_forces_raised": n_polished}
        if best_f is None or best_ang >= HALF_PI:
            return "infeasible", None, lo, {**info, "reason": "balance needs a contact without normal force"}
        return "optimal", best_f, lo, info


class PyramidLPEstimator(LPEstimator):
    """A proven bracket of mu_min of a 3D network by linear programming (HiGHS).

    The Coulomb cone of a sphere contact, ``|f_t| <= mu f_n`` with f_t the
    2-vector of tangential components, is round: no LP states it exactly.
    Replace the disk ``|f_t| <= mu f_n`` by a regular K-gon (``facets = K``)
    in each contact's tangent plane, P_K with vertices on the unit circle
    (:class:`plugins.stability.cone_lp.PyramidConeModel`).  Its facets lie at
    distance ``cos(pi/K)`` from the centre, so with D the unit disk::

        cos(pi/K) D  subset  P_K  subset  D.

    Let ``m*`` be the smallest m at which balancing forces with
    ``f_t in m f_n P_K`` exist (an LP problem: the same root finder on G(phi)
    as :class:`LPEstimator`, with the pyramid at half-angle phi, m = tan phi).

    * Upper bound (the inscribed pyramid, ``m P_K`` inside the cone of radius
      m): forces that fit ``m* P_K`` have ``|f_t| <= m* f_n``, so
      ``mu_min <= m*``.  The returned certificate is such a set of forces,
      and the returned ``mu_min`` is its own Euclidean ratio max |f_t|/f_n,
      checked by :func:`framework.physics.balance.check_certificate`: at most
      m*, and below it when the optimal forces do not sit on the K-gon's
      vertices (the zigzag chains of the tests; on relaxed sphere packings
      they did, and mu_min = m*).
    * Lower bound (the circumscribed pyramid, ``(mu / cos(pi/K)) P_K``
      around the cone of radius mu): if the true cone were feasible at some
      ``mu < cos(pi/K) m*``, those forces would fit ``(mu / cos(pi/K)) P_K``
      with ``mu / cos(pi/K) < m*``, against the minimality of m*.  So
      ``mu_min >= cos(pi/K) m*``; with ``m_lo`` the root finder's proven
      lower end (G > lp_tolerance there), ``info["mu_lower"] =
      cos(pi/K) m_lo``.

    One sequence of LPs gives both ends (the two pyramids are the same
    polytope at two scales), and the bracket narrows with K as::

        mu_min(returned) / mu_lower  <=  m* / (cos(pi/K) m_lo)
                                     <=  (1 + rtol) / cos(pi/K)

    (up to ``atol`` and the LP-tolerance excess of a certificate, ~2e-8
    relative as in 2D): 1.4142 at K = 4, 1.0824 at K = 8, 1.0196 at K = 16,
    1.0048 at K = 32; for large K, ``1/cos(pi/K) - 1 ~ pi^2 / (2 K^2)``, so
    each doubling of K narrows the bracket four times.  ``info`` carries
    ``mu_lower``, ``mu_pyramid`` (= tan of the best certificate's pyramid
    angle, the inscribed pyramid's mu_min to rtol), ``facets`` and
    ``bracket_bound`` (1/cos(pi/K)).

    Status: "optimal" when normal forces alone balance the network (mu_min
    = 0 is then exact: frictionless certificate, mu_lower = 0); "bracket"
    otherwise (true mu_min in ``[mu_lower, mu_min]``); "infeasible" (mu_min =
    inf) when even the circumscribed pyramid at every finite angle admits no
    balancing forces with f_n >= 0 (the LP's proof, as in 2D); "failed" if
    HiGHS fails.
    """

    name = "lp_pyramid"
    dimensions = (3,)

    class Params(LPEstimator.Tolerances):
        facets: int = Field(16, ge=3, le=1024,
                            description="K, sides of the polygon replacing each contact's Coulomb disk: "
                                        "mu_min / mu_lower <= 1/cos(pi/K) (1.0196 at 16); the LP has "
                                        "(K + 4) k columns; 3 is the fewest sides that bound a polygon")
        method: Literal["newton", "bisection"] = Field(
            "newton", description="safeguarded Newton on G(phi) with a proven bracket, or plain bisection")
        ipm_min_contacts: int = Field(
            1000, ge=0, description="networks with at least this many backbone contacts solve the first "
                                    "LP, and any LP whose angle is more than ipm_jump from the last one, by "
                                    "interior point with crossover instead of warm dual simplex")
        ipm_jump: float = Field(0.01, ge=0.0, description="angle jump (radians) above which an LP counts as far")

    def mu_min_near(self, network: ContactNetwork, near: float) -> MuMinResult:
        """:meth:`mu_min` (the 2D start of :meth:`LPEstimator.mu_min_near`
        is not carried over to the pyramid's angle)."""
        return self.mu_min(network)

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        from plugins.stability.cone_lp import PyramidConeModel

        self.require_dimension(network)
        t0 = time.perf_counter()
        p = self.params
        prob = balance_problem(network, frictional=True)
        model = PyramidConeModel(prob, p.lp_tolerance, p.facets)
        n_all = len(network.pairs)
        cos_k = math.cos(math.pi / p.facets)
        base = {"facets": p.facets, "bracket_bound": 1.0 / cos_k}
        try:
            status, f, lo, info = self._solve(model, clean=lambda g: model.clean(g, p.zero_force), polish=False,
                                              angle=model.angle)
        except LPSolveError as err:
            return self.result(math.nan, np.zeros(n_all), np.zeros((n_all, 3)), "failed",
                               time.perf_counter() - t0, math.nan,
                               {**base, "errors": [str(err)], "lp_solves": model.n_solves})
        info = {**info, **base, "lp_solves": model.n_solves, "backend": model.name, "ipm_solves": model.n_ipm,
                "capped_solves": model.n_capped,
                "mu_lower": cos_k * math.tan(lo) if lo < HALF_PI else math.inf}
        if f is None:
            return self.result(math.inf, np.zeros(n_all), np.zeros((n_all, 3)), status,
                               time.perf_counter() - t0, math.nan, info)
        ang = model.angle(f)
        info["mu_pyramid"] = math.tan(ang) if ang < HALF_PI else math.inf
        fn, ft = prob.split(f)
        total = float(np.sum(fn))
        fn, ft = fn / total, ft / total
        cert = check_certificate(network, fn, ft)
        if status == "optimal" and info.get("phase") != "frictionless":
            status = "bracket"
        return self.result(cert.max_ratio, fn, ft, status, time.perf_counter() - t0, cert.residual, info)


@hookimpl
def families_plugins():
    return [LPEstimator, PyramidLPEstimator]
