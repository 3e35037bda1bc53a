"""StabilityEstimator ``monte_carlo``: random search in the null space of
the force/torque balance matrix, the paper's method (after Shaebani, Unger
and Kertesz 2007), with a search that converges.

State.  Every balanced force set with mean normal force 1 is ``f = f0 + B y``:
``f0`` is the balanced set closest (least squares) to uniform normal forces
without friction, and the rows of ``B^T`` are an orthonormal basis of the null
space of ``[A ; sum f_n]`` (balance plus normalisation).  Every move adds a
multiple of a null-space vector, so balance and the normalisation hold
exactly up to round-off (the final forces are projected back once).

Why the plain greedy search stalled: optima that leave contacts unloaded
(at N = 30, m = 4: 9 of 53, two of them a pair whose |f_t|/f_n is fixed by
geometry whenever loaded).  A random move never makes a force exactly zero,
so the max ratio could not fall below that pair's.

The search.
* Unloading moves: after an accepted move, the weakest contact with |f_n|
  and |f_t| below ``unload_below`` (forces of mean 1) is proposed at exactly
  zero (the smallest null-space change that does it); if accepted, the
  basis is rotated (a Householder reflection per column) so that it stays
  zero.  Restarts return to the full basis from the best forces so far.
* Acceptance: moves that do not increase (ties accepted) the log-sum-exp of
  the cone violations ``v_c = |f_t| cos phi - f_n sin phi`` (``surrogate =
  "lse"``; ``"max"``: their plain max), at ``phi = (1 - gap) x`` the best
  angle so far (a Dinkelbach target; pi/2 before any state with all f_n > 0,
  which then raises min f_n).  ``v`` is continuous where a contact unloads.
  The sharpness rises from ``sharpness_start`` to ``sharpness_end`` (per unit
  force) and the gap falls from ``target_gap_start`` to ``target_gap_end``,
  geometrically over each restart in 256 stages.
* Moves: along one null-space basis vector (O(contacts) per move) with its
  own step size (x ``expand`` on acceptance, x ``expand**-1/4`` on rejection,
  never below ``step_min``), or with probability ``path_fraction`` along the
  evolution path (exponential average of accepted displacements, weight
  ``path_memory``) with its own step size.
* Every trial's true max angle over loaded contacts (above ``zero_force``
  x max f_n) is checked and the best trial kept.  Its round-off is removed by
  :func:`framework.balance.repair_certificate` (sparse LSQR with unloaded
  contacts held at zero; contacts the search left at f_n < 0 within 1e-6 of
  max f_n are unloaded too); the answer is the largest |f_t|/f_n of the
  returned forces, recomputed by
  :func:`framework.balance.check_certificate` (an upper bound).
  ``mu_min = inf`` when no state with all ``f_n >= 0`` was found.

The hot loop is a numba kernel (``cache=True``); a seed fixes every random
number.  Status is "approximate" (a search, not a proof), or "infeasible"
when the balance equations with the normalisation have no solution.

Null space.  Dense: ``[A ; sum f_n]^T`` by a pivoted QR (rank from the
diagonal of R, tolerance ``max(shape) eps |R_00|``), about 3-5x faster than
the SVD; at N = 1024 (a 3000 x 4000 matrix) it takes tens of seconds once per
packing on one core (see docs/stability.md).  ``max_unknowns`` refuses
larger problems with a clear error instead of an hour-long factorisation.
"""
from __future__ import annotations

import math
import time
from typing import Literal

import numba
import numpy as np
import scipy.linalg
from pydantic import Field

from framework.balance import balance_problem, check_certificate, repair_certificate
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.packing import ContactNetwork
from framework.plugins import hookimpl

N_STAGES = 256


@numba.njit(cache=True)
def _eval(f, direction, s, k, cphi, sphi, beta, use_lse, zero_force, trial):
    """Forces ``f + s direction`` (written to ``trial``).

    Returns (surrogate, max angle over loaded contacts): the surrogate is the
    log-sum-exp (or the max) of the cone violations
    ``v_c = |f_t| cos phi - f_n sin phi``; contacts with |f_n| and |f_t| below
    ``zero_force * max f_n`` are unloaded and have no angle; the angle is pi
    when no f_n is positive."""
    fmax = 0.0
    for c in range(k):
        fn = f[c] + s * direction[c]
        trial[c] = fn
        trial[k + c] = f[k + c] + s * direction[k + c]
        if fn > fmax:
            fmax = fn
    thr = zero_force * fmax
    m = -np.inf
    acc = 0.0
    th_max = 0.0 if fmax > 0.0 else math.pi
    for c in range(k):
        fn = trial[c]
        ft = abs(trial[k + c])
        v = ft * cphi - fn * sphi
        if use_lse:
            if v > m:
                acc = acc * math.exp(beta * (m - v)) + 1.0
                m = v
            else:
                acc += math.exp(beta * (v - m))
        elif v > m:
            m = v
        if abs(fn) > thr or ft > thr:
            th = math.atan2(ft, fn)
            if th > th_max:
                th_max = th
    if use_lse:
        return m + math.log(acc) / beta, th_max
    return m, th_max


@numba.njit(cache=True)
def _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial):
    """The surrogate's cone for the best angle so far and the current gap (a
    Dinkelbach target; pi/2 before any state with all f_n > 0): returns
    ``(cos phi, sin phi, surrogate of cur)``."""
    phi = min(best_th, 0.5 * math.pi) * (1.0 - gap)
    cphi, sphi = math.cos(phi), math.sin(phi)
    s_cur, _ = _eval(cur, zero, 0.0, cur.size // 2, cphi, sphi, beta, use_lse, zero_force, trial)
    return cphi, sphi, s_cur


@numba.njit(cache=True)
def _worst(f, k, cphi, sphi, opened):
    """The loaded contact with the largest cone violation ``|f_t| cos phi - f_n sin phi``."""
    worst, v_max = -1, -np.inf
    for c in range(k):
        if opened[c]:
            continue
        v = abs(f[k + c]) * cphi - f[c] * sphi
        if v > v_max:
            v_max, worst = v, c
    return worst


@numba.njit(cache=True)
def _downdate(pm, row):
    """``pm -= row row^T`` (the projector loses one orthonormal direction)."""
    n = row.size
    for a in range(n):
        ra = row[a]
        if ra != 0.0:
            for b in range(n):
                pm[a, b] -= ra * row[b]


@numba.njit(cache=True)
def _householder_drop(bt, d_act, col):
    """Rotate the first ``d_act`` rows of ``bt`` so that only row ``d_act - 1``
    has a non-zero entry in column ``col``; returns that row's entry."""
    n = bt.shape[1]
    norm2 = 0.0
    for i in range(d_act):
        norm2 += bt[i, col] ** 2
    norm = math.sqrt(norm2)
    last = d_act - 1
    alpha = -norm if bt[last, col] >= 0.0 else norm
    w = np.empty(d_act)
    for i in range(d_act):
        w[i] = bt[i, col]
    w[last] -= alpha
    ww = 0.0
    for i in range(d_act):
        ww += w[i] * w[i]
    if ww == 0.0:
        return bt[last, col]
    for q in range(n):
        t = 0.0
        for i in range(d_act):
            t += w[i] * bt[i, q]
        t *= 2.0 / ww
        for i in range(d_act):
            bt[i, q] -= t * w[i]
    return bt[last, col]


@numba.njit(cache=True)
def _opening_shift(bt, d_act, f, c, k, shift):
    """Smallest null-space change that makes contact c's forces exactly zero
    (written to ``shift``); False when the contact cannot be unloaded."""
    g11 = g12 = g22 = 0.0
    for i in range(d_act):
        a, b = bt[i, c], bt[i, k + c]
        g11 += a * a
        g12 += a * b
        g22 += b * b
    r1, r2 = f[c], f[k + c]
    det = g11 * g22 - g12 * g12
    if det > 1e-12 * max(g11 * g22, 1e-300):
        z1 = (g22 * r1 - g12 * r2) / det
        z2 = (g11 * r2 - g12 * r1) / det
    elif g11 > 1e-24 and abs(r2 * g11 - r1 * g12) <= 1e-12 * (abs(r1) + abs(r2)) * g11:
        z1, z2 = r1 / g11, 0.0          # f_t follows f_n along the only direction
    elif g22 > 1e-24 and abs(r1 * g22 - r2 * g12) <= 1e-12 * (abs(r1) + abs(r2)) * g22:
        z1, z2 = 0.0, r2 / g22
    else:
        return False
    shift[:] = 0.0
    for i in range(d_act):
        coef = z1 * bt[i, c] + z2 * bt[i, k + c]
        if coef != 0.0:
            for q in range(bt.shape[1]):
                shift[q] -= coef * bt[i, q]
    shift[c] = -f[c]
    shift[k + c] = -f[k + c]
    return True


@numba.njit(cache=True)
def mc_search(f0, bt_full, n_moves, restarts, seed, step_start, step_min, expand,
              sharpness_start, sharpness_end, use_lse, path_fraction, path_memory, zero_force,
              open_below, gap_start, gap_end, p_full, targeted_fraction, targeted_always):
    """Null-space random search.

    ``bt_full``: (d, n) null-space basis rows; ``p_full``: the (n, n)
    projector ``bt^T bt`` onto the null space, for targeted moves (a 0 x 0
    array when ``targeted_fraction`` is 0), made only while no state with all
    f_n > 0 has been found unless ``targeted_always``.  Returns (best forces, best
    max angle, accepted moves, moves with a new best, contacts unloaded)."""
    np.random.seed(seed)
    d, n = bt_full.shape
    k = n // 2
    zero = np.zeros(n)
    trial = np.empty(n)
    shift = np.empty(n)
    cur = f0.copy()
    best = f0.copy()
    _, best_th = _eval(f0, zero, 0.0, k, 0.0, 1.0, 1.0, False, zero_force, trial)
    accepted = 0
    improved = 0
    n_opened = 0
    if d == 0:
        return best, best_th, accepted, improved, n_opened
    bt = bt_full.copy()
    targeted = targeted_fraction > 0.0 and p_full.shape[0] == n
    pm = p_full.copy() if targeted else p_full
    sigma_t = np.empty(n)
    shrink = expand ** -0.25
    sigma = np.empty(d)
    path = np.zeros(n)
    last_try = np.empty(k)
    opened = np.zeros(k, dtype=np.bool_)
    stage_len = max(1, n_moves // N_STAGES)
    n_stage = max(1, (n_moves + stage_len - 1) // stage_len)
    ratio = sharpness_end / sharpness_start
    gap_ratio = gap_end / gap_start
    gap = gap_start
    for rst in range(restarts):
        if rst > 0:
            cur[:] = best
        bt[:, :] = bt_full
        if targeted:
            pm[:, :] = p_full
            sigma_t[:] = step_start
        d_act = d
        opened[:] = False
        last_try[:] = np.inf
        for j in range(d):
            sigma[j] = step_start
        sigma_path = step_start
        path[:] = 0.0
        path_norm = 0.0
        beta = sharpness_start
        gap = gap_start
        # the cone is that of the best forces so far (Dinkelbach): any state with all
        # violations < 0 beats them; before a positive state, phi = pi/2 (raise min f_n)
        cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial)
        for i in range(n_moves):
            if i % stage_len == 0 and i > 0:
                x = (i // stage_len) / max(n_stage - 1, 1)
                beta = sharpness_start * ratio ** x
                gap = gap_start * gap_ratio ** x
                cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial)
            if d_act == 0:
                break
            along_path = path_norm > 0.0 and np.random.random() < path_fraction
            col = -1
            if not along_path and targeted and (targeted_always or best_th >= 0.5 * math.pi) \
                    and np.random.random() < targeted_fraction:
                # targeted move: the balanced change closest to changing one force
                # component of the most violating contact, P e_col / |P e_col|
                c_w = _worst(cur, k, cphi, sphi, opened)
                if c_w >= 0:
                    col = c_w if np.random.random() < 0.5 else k + c_w
                    if pm[col, col] <= 1e-12:
                        col = -1
            if along_path:
                direction = path
                s = sigma_path * np.random.standard_normal() / path_norm
            elif col >= 0:
                direction = pm[col]
                s = sigma_t[col] * np.random.standard_normal() / math.sqrt(pm[col, col])
            else:
                j = np.random.randint(d_act)
                direction = bt[j]
                s = sigma[j] * np.random.standard_normal()
            s_new, th = _eval(cur, direction, s, k, cphi, sphi, beta, use_lse, zero_force, trial)
            moved = s_new <= s_cur
            if moved:
                # accepted (ties too); path: exponential average of displacements
                norm2 = 0.0
                for q in range(n):
                    step_q = trial[q] - cur[q]
                    path[q] = (1.0 - path_memory) * path[q] + path_memory * step_q
                    norm2 += path[q] * path[q]
                    cur[q] = trial[q]
                path_norm = math.sqrt(norm2)
                s_cur = s_new
                accepted += 1
                if along_path:
                    sigma_path *= expand
                elif col >= 0:
                    sigma_t[col] *= expand
                else:
                    sigma[j] *= expand
            elif along_path:
                sigma_path = max(sigma_path * shrink, step_min)
            elif col >= 0:
                sigma_t[col] = max(sigma_t[col] * shrink, step_min)
            else:
                sigma[j] = max(sigma[j] * shrink, step_min)
            if th < best_th:
                best[:] = trial
                best_th = th
                improved += 1
                cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial)
            if not moved or open_below <= 0.0:
                continue
            # unloading move: the weakest contact, if nearly unloaded, is set exactly to
            # zero and the null space restricted to keep it there (accepted like a move)
            c_min = -1
            mag_min = open_below
            for c in range(k):
                if not opened[c]:
                    mag = max(abs(cur[c]), abs(cur[k + c]))
                    if mag < mag_min and mag < 0.5 * last_try[c]:
                        mag_min, c_min = mag, c
            if c_min < 0:
                continue
            c = c_min
            last_try[c] = mag_min
            if not _opening_shift(bt, d_act, cur, c, k, shift):
                continue
            s_new, th = _eval(cur, shift, 1.0, k, cphi, sphi, beta, use_lse, zero_force, trial)
            if s_new > s_cur:
                continue
            cur[:] = trial
            cur[c] = 0.0
            cur[k + c] = 0.0
            s_cur = s_new
            opened[c] = True
            n_opened += 1
            for dcol in (c, k + c):
                if d_act == 0:
                    break
                nrm = 0.0
                for r in range(d_act):
                    nrm += bt[r, dcol] ** 2
                if nrm > 1e-24:
                    _householder_drop(bt, d_act, dcol)
                    if targeted:
                        _downdate(pm, bt[d_act - 1])
                    d_act -= 1
            path[:] = 0.0
            path_norm = 0.0
            if th < best_th:
                best[:] = cur
                best_th = th
                improved += 1
                cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial)
    return best, best_th, accepted, improved, n_opened


def null_space_qr(aug: np.ndarray) -> np.ndarray:
    """Orthonormal null-space basis (as rows) of a dense matrix by pivoted QR
    of its transpose; diagonal entries of R below ``max(shape) eps |R_00|``
    count as zero."""
    q, r, _ = scipy.linalg.qr(aug.T, mode="full", pivoting=True)
    diag = np.abs(np.diag(r))
    tol = max(aug.shape) * np.finfo(np.float64).eps * (diag[0] if diag.size else 0.0)
    rank = int(np.sum(diag > tol))
    return np.ascontiguousarray(q[:, rank:].T)


class MonteCarloEstimator(StabilityEstimator):
    """mu_min by random search in the balance null space (an upper bound)."""

    name = "monte_carlo"

    class Params(Params):
        n_moves: int = Field(20000, ge=1, le=100_000_000, description="moves per restart")
        restarts: int = Field(1, ge=1, le=1000,
                              description="restarts from the best forces, step sizes and sharpness reset")
        seed: int = Field(0, ge=0, le=2**32 - 1, description="random seed (fixes the result)")
        step_start: float = Field(0.3, gt=0.0, le=10.0,
                                  description="initial step size of every direction (forces of mean 1)")
        step_min: float = Field(1e-12, gt=0.0, le=1.0, description="floor of the adapted step sizes")
        expand: float = Field(1.5, gt=1.0, le=10.0,
                              description="step factor on acceptance (expand**-0.25 on rejection)")
        surrogate: Literal["lse", "max"] = Field(
            "lse", description="accept on the log-sum-exp of the contact angles, or on their max")
        sharpness_start: float = Field(100.0, gt=0.0, le=1e14,
                                       description="initial log-sum-exp sharpness (per unit force)")
        sharpness_end: float = Field(1e7, gt=0.0, le=1e14, description="final log-sum-exp sharpness (per unit force)")
        path_fraction: float = Field(0.3, ge=0.0, le=1.0, description="share of moves along the evolution path")
        path_memory: float = Field(0.1, gt=0.0, le=1.0,
                                   description="weight of the newest accepted step in the evolution path")
        zero_force: float = Field(1e-9, ge=0.0, le=1e-6,
                                  description="contacts below this fraction of max f_n count as unloaded "
                                              "(zeroed in the certificate, as lp does)")
        unload_below: float = Field(0.1, ge=0.0, le=1.0,
                                    description="unloading moves: a contact whose |f_n| and |f_t| fall below "
                                                "this (forces of mean 1) is tried at exactly zero; 0 disables")
        target_gap_start: float = Field(0.3, gt=0.0, lt=1.0,
                                        description="the surrogate's cone angle is (1 - gap) x the best angle "
                                                    "so far; gap at the start of each restart")
        target_gap_end: float = Field(1e-6, gt=0.0, lt=1.0, description="gap at the end of each restart")
        targeted_fraction: float = Field(
            0.5, ge=0.0, le=1.0,
            description="share of moves along P e (P the null-space projector, e one force component of "
                        "the contact with the largest cone violation): the balanced change closest to "
                        "changing that force alone; 0 gives the plain random basis moves")
        targeted_phase: Literal["feasibility", "always"] = Field(
            "feasibility", description="targeted moves only until a state with all f_n > 0 is found "
                                       "(they make N = 1024 feasible; afterwards they measured no better), "
                                       "or throughout")
        max_unknowns: int = Field(20000, ge=2, le=10**6,
                                  description="refuse larger problems (dense null space and, for targeted "
                                              "moves, the projector: up to ~32 n^2 bytes)")

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        t0 = time.perf_counter()
        p = self.params
        prob = balance_problem(network, frictional=True)
        k = prob.k
        if 2 * k > p.max_unknowns:
            raise ValueError(f"monte_carlo: {2 * k} unknowns exceed max_unknowns = {p.max_unknowns} "
                             "(the null-space basis is dense)")
        a = prob.dense
        norm = np.concatenate([np.ones(k), np.zeros(k)])[None, :]
        aug = np.vstack([a, norm])
        rhs = np.zeros(aug.shape[0])
        rhs[-1] = float(k)
        target = norm[0].copy()
        f0 = target + scipy.linalg.lstsq(aug, rhs - aug @ target)[0]  # minimum-norm correction
        n_all = len(network.pairs)
        if np.max(np.abs(aug @ f0 - rhs)) > 1e-8 * k:
            return self.result(math.inf, np.zeros(n_all), np.zeros(n_all), "infeasible",
                               time.perf_counter() - t0, math.nan,
                               {"reason": "no balanced forces with sum f_n > 0 exist"})
        bt = null_space_qr(aug)
        # the projector (n x n) only when targeted moves can happen: always, or while
        # the start has an f_n <= 0 (the feasibility phase)
        need_p = p.targeted_fraction > 0.0 and (p.targeted_phase == "always" or float(np.min(f0[:k])) <= 0.0)
        pm = bt.T @ bt if need_p else np.zeros((0, 0))
        t_basis = time.perf_counter() - t0
        best, best_th, accepted, improved, n_opened = mc_search(
            f0, bt, p.n_moves, p.restarts, p.seed, p.step_start, p.step_min, p.expand,
            p.sharpness_start, p.sharpness_end, p.surrogate == "lse", p.path_fraction, p.path_memory,
            p.zero_force, p.unload_below, p.target_gap_start, p.target_gap_end, pm, p.targeted_fraction,
            p.targeted_phase == "always")
        best = repair_certificate(prob, best, p.zero_force)
        fn, ft = prob.split(best)
        total = float(np.sum(fn))
        fn, ft = fn / total, ft / total
        cert = check_certificate(network, fn, ft)
        found = cert.max_fn > 0.0 and cert.min_fn >= 0.0 and math.isfinite(cert.max_ratio)
        mu = cert.max_ratio if found else math.inf
        info = {"accepted": int(accepted), "improved": int(improved), "unloaded_moves": int(n_opened), "null_dim": int(bt.shape[0]),
                "moves": p.n_moves * p.restarts, "found_positive": bool(found),
                "basis_seconds": t_basis}
        return self.result(mu, fn, ft, "approximate", time.perf_counter() - t0, cert.residual, info)


@hookimpl
def families_plugins():
    return [MonteCarloEstimator]
