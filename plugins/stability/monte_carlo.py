"""StabilityEstimator ``monte_carlo``: random search in the null space of
the force/torque balance matrix, the paper's method (after Shaebani, Unger
and Kertesz 2007).

Every balanced force set with mean normal force 1 is ``f = f0 + B y``: ``f0``
is the balanced set closest (least squares) to uniform normal forces with
no friction, and the columns of ``B`` are an orthonormal basis of the null
space of ``[A ; sum f_n]`` (balance plus normalisation), so every move keeps
balance and the normalisation exactly (up to round-off).

A move adds ``B z`` with ``z`` Gaussian of norm ~ the current step size
(an isotropic random direction in the null space: single basis directions
stall at the kinks of the max-ratio landscape, where two contacts tie);
it is accepted when the cost does not increase.  The cost is lexicographic: first the largest violation
``max(0, -min f_n)`` of ``f_n >= 0`` (so a start outside the cone walks into
it), then ``max |f_t| / f_n``.  The step size decays geometrically from
``step_start`` to ``step_end`` over the ``n_moves`` of each restart;
restart r > 0 starts from the best state so far plus a random null-space
kick of size ``step_start``.  The hot loop is a numba kernel; a seed fixes
every random number.

The answer is the largest |f_t|/f_n of the best forces actually found,
recomputed from the returned forces (never below the true optimum up to
the round-off of the balance); inf when no state with all f_n > 0 was met.
Status is "approximate" (a search, not a proof), or "infeasible" when the
balance equations with the normalisation have no solution at all.
"""
from __future__ import annotations

import math
import time

import numba
import numpy as np
import scipy.linalg
from pydantic import Field

from framework.balance import balance_problem, check_certificate, null_space_basis
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.packing import ContactNetwork
from framework.plugins import hookimpl


@numba.njit(cache=True)
def _cost(f, k):
    """(violation of f_n >= 0, max |f_t| / f_n); ratio inf when violated."""
    viol = 0.0
    ratio = 0.0
    for c in range(k):
        fn = f[c]
        if fn <= 0.0:
            viol = max(viol, -fn)
            if fn < 0.0 or f[k + c] != 0.0:
                ratio = np.inf
        else:
            r = abs(f[k + c]) / fn
            if r > ratio:
                ratio = r
    return viol, ratio


@numba.njit(cache=True)
def mc_search(f0, basis, n_moves, step_start, step_end, restarts, seed):
    """Null-space random search; returns (best forces, accepted moves)."""
    np.random.seed(seed)
    n, d = basis.shape
    k = n // 2
    best = f0.copy()
    best_v, best_r = _cost(best, k)
    accepted = 0
    if d == 0:
        return best, accepted
    decay = (step_end / step_start) ** (1.0 / max(n_moves - 1, 1))
    trial = np.empty(n)
    z = np.empty(d)
    scale = 1.0 / math.sqrt(d)
    for rst in range(restarts):
        cur = best.copy()
        if rst > 0:
            for j in range(d):
                kick = step_start * np.random.standard_normal()
                for i in range(n):
                    cur[i] += kick * basis[i, j]
        cur_v, cur_r = _cost(cur, k)
        step = step_start
        for _ in range(n_moves):
            for j in range(d):
                z[j] = step * np.random.standard_normal() * scale
            for i in range(n):
                acc = cur[i]
                for j in range(d):
                    acc += basis[i, j] * z[j]
                trial[i] = acc
            v, r = _cost(trial, k)
            if v < cur_v or (v == 0.0 and cur_v == 0.0 and r <= cur_r):
                cur[:] = trial
                cur_v, cur_r = v, r
                accepted += 1
            step *= decay
        if cur_v < best_v or (cur_v == 0.0 and best_v == 0.0 and cur_r < best_r):
            best[:] = cur
            best_v, best_r = cur_v, cur_r
    return best, accepted


class MonteCarloEstimator(StabilityEstimator):
    """mu_min by random search in the balance null space (an upper bound)."""

    name = "monte_carlo"

    class Params(Params):
        n_moves: int = Field(20000, ge=1, le=100_000_000, description="moves per restart")
        step_start: float = Field(0.3, gt=0.0, le=10.0,
                                  description="initial move size (forces of mean 1)")
        step_end: float = Field(1e-6, gt=0.0, le=10.0, description="final move size of each restart")
        restarts: int = Field(1, ge=1, le=1000, description="independent search restarts")
        seed: int = Field(0, ge=0, le=2**32 - 1, description="random seed (fixes the result)")

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        t0 = time.perf_counter()
        p = self.params
        prob = balance_problem(network, frictional=True)
        k = prob.k
        a = prob.dense
        norm = np.concatenate([np.ones(k), np.zeros(k)])[None, :]
        aug = np.vstack([a, norm])
        rhs = np.zeros(aug.shape[0])
        rhs[-1] = float(k)
        # balanced forces nearest uniform normal forces without friction
        target = norm[0].copy()
        basis = null_space_basis(aug)
        f0 = target + scipy.linalg.lstsq(aug, rhs - aug @ target)[0]  # minimum-norm correction
        n_all = len(network.pairs)
        if np.max(np.abs(aug @ f0 - rhs)) > 1e-8 * k:
            return MuMinResult(math.inf, np.zeros(n_all), np.zeros(n_all), "infeasible",
                               time.perf_counter() - t0, math.nan,
                               {"reason": "no balanced forces with sum f_n > 0 exist"})
        best, accepted = mc_search(f0, np.ascontiguousarray(basis), p.n_moves, p.step_start,
                                   p.step_end, p.restarts, p.seed)
        fn, ft = prob.split(best)
        total = float(np.sum(fn))
        fn, ft = fn / total, ft / total
        cert = check_certificate(network, fn, ft)
        mu = cert.max_ratio if cert.min_fn > 0.0 else math.inf
        info = {"accepted": int(accepted), "null_dim": int(basis.shape[1]),
                "moves": p.n_moves * p.restarts, "found_positive": bool(cert.min_fn > 0.0)}
        return MuMinResult(mu, fn, ft, "approximate", time.perf_counter() - t0, cert.residual, info)


@hookimpl
def families_plugins():
    return [MonteCarloEstimator]
