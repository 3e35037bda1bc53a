"""StabilityEstimator ``monte_carlo``: random search in the null space of
the force/torque balance matrix, the paper's method (after Shaebani, Unger
and Kertesz), in two phases, with a checked certificate as its answer.

State.  Every balanced force set with mean normal force 1 is ``f = f0 + B y``:
``f0`` is the balanced set closest (least squares) to uniform normal forces
without friction, and the rows of ``B^T`` are an orthonormal basis of the null
space of ``[A ; sum f_n]`` (balance plus normalisation).  Every move adds a
multiple of a null-space vector, so balance and the normalisation hold
exactly up to round-off (the final forces are repaired once).

Phase 1, a feasible start (every f_n >= ``feasible_margin`` = 1e-4, forces of
mean 1), before any unloading.  ``f0`` itself when it qualifies; else a
random walk in the null space (:func:`mc_feasible`) that accepts moves not
raising the convex penalty ``sum_c max(0, margin - f_n,c)^2``: basis moves
with adapted steps and, for half of the moves, a randomly relaxed projection
onto ``f_n,c = margin`` of the weakest contact (the balanced change closest to
changing that f_n alone; Agmon-Motzkin with a random relaxation factor).  If
the walk fails within ``feasibility_moves``, the start is one cone LP
``G(phi)`` (:mod:`plugins.stability.cone_lp`) at ``mu = start_mu`` = 1e3:
forces that nearly maximise the smallest f_n.  If that LP's value is 0 (no
state has every f_n > 0: some contacts carry no force in any balanced state),
the start is instead the LP maximising ``sum_c min(f_n,c, 1)``, and the
contacts still at zero there are pinned at zero for the whole search (a
vertex on the cone's edge with zero contacts that every move would make
negative froze the search at mu = start_mu).  The paper's method needs some
balanced start; the Monte Carlo character is kept where it matters, in the
minimisation of max |f_t|/f_n.  The LP is also the proof: HiGHS infeasible, or
``G(pi/2) = -max min f_n > 0``, means no balanced state with every f_n >= 0
exists, and only then is ``mu_min = inf`` (status "infeasible").  A network
that needs more friction than ``start_mu`` (or whose LP forces do not repair)
is handed to the exact lp, status "lp_fallback".

Why phase 1 is separate: unloading moves that ran before a state with all
f_n >= 0 was found could use up a one- or two-dimensional null space (an
unloading removes up to two directions) and leave the search frozen at
negative forces: mu_min = inf for 3 of 40 stored N = 30 packings at
mu = 1.47 that lp proves stable (docs/stability.md).

Phase 2, the search (:func:`mc_search`), from the feasible start.
* Unloading moves: after an accepted move, from ``unload_after`` = 1/4 of
  each restart on, the weakest contact with |f_n| and |f_t| below
  ``unload_below`` = 0.02 (forces of mean 1) is proposed at exactly zero (the
  smallest null-space change that does it); if accepted, the basis is rotated
  (a Householder reflection per column) so that it stays zero.  An unloaded
  contact is a cone apex of the feasible set: from there random moves seldom
  find the narrow descent directions, so unloading a contact the optimum
  loads stalls the search; hence the small threshold and no unloading while
  the surrogate is still loose (both measured in docs/stability.md).  An unloading that would remove the last free direction is scored
  as a candidate (it can become the best state) but never committed, so the
  search never freezes.  Restarts return to the full basis from the best
  forces so far, without redoing its unloadings at once (``restart_free``),
  so a wrong unloading can be undone.
* Acceptance: moves that do not increase (ties accepted) the log-sum-exp of
  the cone violations ``v_c = |f_t| cos phi - f_n sin phi`` (``surrogate =
  "lse"``; ``"max"``: their plain max), at ``phi = (1 - gap) x`` the best
  angle so far (a Dinkelbach target).  ``v`` is continuous where a contact
  unloads.  The sharpness rises from ``sharpness_start`` to ``sharpness_end``
  (per unit force) and the gap falls from ``target_gap_start`` to
  ``target_gap_end``, geometrically over each restart in 256 stages.
* Moves: along one null-space basis vector (O(contacts) per move) with its
  own step size (x ``expand`` on acceptance, x ``expand**-1/4`` on rejection,
  never below ``step_min``), or with probability ``path_fraction`` along the
  evolution path (exponential average of accepted displacements, weight
  ``path_memory``) with its own step size; with ``targeted_phase =
  "always"`` also along ``P e`` for the most violating contact.

The answer.  Every trial's true max angle over loaded contacts (above
``zero_force`` x max f_n) is checked and the best trial kept.  Its round-off
is removed by :func:`framework.physics.balance.repair_certificate` (sparse LSQR with
unloaded contacts held at zero) and the forces are checked by
:func:`framework.physics.balance.check_certificate`: balance residual at most
``CERTIFICATE_RESIDUAL`` = 1e-10 of max f_n (measured ~1e-15), every
f_n >= 0, a finite ratio.  The same is done for the start, and the lower of
the two checked ratios is returned, with those forces: ``mu_min`` is always
the max |f_t|/f_n of the returned forces (an upper bound of the true
mu_min), never above the start's.  When the moves run out, that best checked
certificate is the answer (status "approximate": a search, not a proof).

The hot loops are numba kernels (``cache=True``); a seed fixes every random
number.

Spheres (d = 3).  The unknowns are ``[f_n | f_1 | f_2]`` (k each), the
components in the contact's orthonormal tangent basis ``t1, t2`` of
:func:`framework.physics.balance.tangent_basis`, the column layout of
:func:`~framework.physics.balance.balance_problem` (so ``A``, the null space
and the certificate are the same objects socp and lp_pyramid use).  Every
kernel takes ``nt`` = d - 1 tangential components (default 1: disks, the
2D code path unchanged, bit for bit); with nt = 2 ``|f_t| = hypot(f_1,
f_2)`` (the Euclidean norm: the cone is the true second-order cone, not a
box), the angle is ``atan2(|f_t|, f_n)`` and the violation ``|f_t| cos phi -
f_n sin phi``.  An unloading zeroes all three components of the contact:
the minimum-norm null-space change from the 3 x 3 Gram system of its
columns, solved on its eigenvectors (rank 0-3, :func:`_opening_shift3`), and
the basis loses up to three rows (a Householder reflection per column).
Targeted phase-2 moves pick one of the three components.  The LP start is
:meth:`MonteCarloEstimator._box_cone_lp`, the cone LP with the disk
``|f_t| <= start_mu f_n`` replaced by its inscribed box (one LP, as in 2D;
HiGHS infeasible with the slack free is the same proof of mu_min = inf),
the most-positive LP uses the same box, and after pinning the phase-1 walk is
redone without the pinned contacts (:meth:`MonteCarloEstimator._pinned_walk`).
The exact fallback is socp (status "socp_fallback").  As in 2D the search
is good when the null space is small: on jammed frictional spheres (N = 16
and 32, 3-8 null directions) it is within 1e-3 of socp at the default budget;
with 17-18 directions 6 of 8 packings are within 1 % at 4 x 25000 moves; with
90-180 the median excess is 70-100 % (docs/stability.md, '3D: monte_carlo
against socp').

Null space.  Dense: ``[A ; sum f_n]^T`` by a pivoted QR (rank from the
diagonal of R, tolerance ``max(shape) eps |R_00|``), about 3-5x faster than
the SVD; the same QR gives ``f0`` (:func:`start_and_null_space`).  At
N = 1024 (a 3000 x 4000 matrix) it takes 10-20 s once per packing on one
core (see docs/stability.md).  ``max_unknowns`` refuses
larger problems with a clear error instead of an hour-long factorisation.
"""
from __future__ import annotations

import math
import time
from functools import partial
from typing import Literal

import numba
import numpy as np
import scipy.linalg
from pydantic import Field

from framework.physics.balance import balance_problem, check_certificate, friction_ratio, repair_certificate
from framework.interfaces import MuMinResult, Params, StabilityEstimator
from framework.physics.packing import ContactNetwork
from framework.plugins import hookimpl

N_STAGES = 256
#: a path move needs |path| > PATH_PRECISION x the average |step| it was made of
#: (its direction then carries at most ~eps / PATH_PRECISION of round-off)
PATH_PRECISION = 1e-6
#: the current state is projected back onto the balanced states every
#: max(PROJECT_EVERY, null dimension) moves (O(d n) each: O(n) per move amortised)
PROJECT_EVERY = 1000
#: LP start: G(phi) above -PIN_BELOW counts as 0 (no state with every f_n > 0), and
#: contacts with f_n <= PIN_BELOW in the most-positive LP forces are pinned at zero
PIN_BELOW = 1e-8


@numba.njit(cache=True)
def _tmag(f, k, nt, c):
    """|f_t| of contact c in ``f = [f_n | f_1 (| f_2)]``: ``|f_1|`` for disks
    (nt = 1), the Euclidean norm ``hypot(f_1, f_2)`` of the two tangent-basis
    components for spheres (nt = 2; the basis is orthonormal, so this is the
    norm of the lab-frame tangential force)."""
    if nt == 1:
        return abs(f[k + c])
    return math.hypot(f[k + c], f[2 * k + c])


@numba.njit(cache=True)
def _eval(f, direction, s, k, cphi, sphi, beta, use_lse, zero_force, trial, nt=1):
    """Forces ``f + s direction`` (written to ``trial``); ``nt`` tangential
    components per contact (1: disks, 2: spheres, columns ``[f_n | f_1 | f_2]``).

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
        if nt == 2:
            trial[2 * k + c] = f[2 * k + c] + s * direction[2 * k + c]
        if fn > fmax:
            fmax = fn
    thr = zero_force * fmax
    m = -np.inf
    acc = 0.0
    th_max = 0.0 if fmax > 0.0 else math.pi
    for c in range(k):
        fn = trial[c]
        ft = _tmag(trial, k, nt, c)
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
def _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial, nt=1):
    """The surrogate's cone for the best angle so far and the current gap (a
    Dinkelbach target; pi/2 before any state with all f_n > 0): returns
    ``(cos phi, sin phi, surrogate of cur)``."""
    phi = min(best_th, 0.5 * math.pi) * (1.0 - gap)
    cphi, sphi = math.cos(phi), math.sin(phi)
    s_cur, _ = _eval(cur, zero, 0.0, cur.size // (1 + nt), cphi, sphi, beta, use_lse, zero_force, trial, nt)
    return cphi, sphi, s_cur


@numba.njit(cache=True)
def _worst(f, k, cphi, sphi, opened, nt=1):
    """The loaded contact with the largest cone violation ``|f_t| cos phi - f_n sin phi``."""
    worst, v_max = -1, -np.inf
    for c in range(k):
        if opened[c]:
            continue
        v = _tmag(f, k, nt, c) * cphi - f[c] * sphi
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
def _gram(bt, d_act, c, k):
    """Gram entries (g11, g12, g22) of contact c's columns (c, k + c) over the
    first ``d_act`` basis rows."""
    g11 = g12 = g22 = 0.0
    for i in range(d_act):
        a, b = bt[i, c], bt[i, k + c]
        g11 += a * a
        g12 += a * b
        g22 += b * b
    return g11, g12, g22


@numba.njit(cache=True)
def _opening_shift(bt, d_act, f, c, k, shift):
    """Smallest null-space change that makes contact c's forces exactly zero
    (written to ``shift``); False when the contact cannot be unloaded."""
    g11, g12, g22 = _gram(bt, d_act, c, k)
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


#: relative eigenvalue of a contact's 3 x 3 Gram matrix below which a direction
#: counts as absent (the 2D test ``det > 1e-12 g11 g22`` is sin^2 of the angle
#: between the two columns, the same scale); and the absolute floor of its largest
#: eigenvalue, as the 2D column norms' 1e-24
GRAM_RTOL = 1e-12
GRAM_FLOOR = 1e-24


@numba.njit(cache=True)
def _gram3(bt, d_act, c, k):
    """The 3 x 3 Gram matrix of contact c's columns (c, k + c, 2k + c) over
    the first ``d_act`` basis rows."""
    g = np.zeros((3, 3))
    for i in range(d_act):
        for a in range(3):
            ba = bt[i, a * k + c]
            for b in range(3):
                g[a, b] += ba * bt[i, b * k + c]
    return g


@numba.njit(cache=True)
def _opening_shift3(bt, d_act, f, c, k, shift):
    """:func:`_opening_shift` for spheres: the minimum-norm null-space change
    with contact c's three components at exactly zero, ``G z = r`` solved on
    the eigenvectors of G above ``GRAM_RTOL`` of the largest (a rank-deficient
    G is fine when r lies in its range, to 1e-12 of |r|_1, the 2D test)."""
    g = _gram3(bt, d_act, c, k)
    w, v = np.linalg.eigh(g)
    lam = w[2]
    if not lam > GRAM_FLOOR:
        return False
    r = np.empty(3)
    for a in range(3):
        r[a] = f[a * k + c]
    z = np.zeros(3)
    for e in range(3):
        if w[e] > GRAM_RTOL * lam:
            t = (v[0, e] * r[0] + v[1, e] * r[1] + v[2, e] * r[2]) / w[e]
            for a in range(3):
                z[a] += t * v[a, e]
    # the change G z must be the whole of r (else the contact cannot be unloaded)
    scale = abs(r[0]) + abs(r[1]) + abs(r[2])
    for a in range(3):
        gz = g[a, 0] * z[0] + g[a, 1] * z[1] + g[a, 2] * z[2]
        if abs(gz - r[a]) > 1e-12 * scale:
            return False
    shift[:] = 0.0
    for i in range(d_act):
        coef = z[0] * bt[i, c] + z[1] * bt[i, k + c] + z[2] * bt[i, 2 * k + c]
        if coef != 0.0:
            for q in range(bt.shape[1]):
                shift[q] -= coef * bt[i, q]
    for a in range(3):
        shift[a * k + c] = -f[a * k + c]
    return True


@numba.njit(cache=True)
def _penalty(f, direction, s, k, margin, trial):
    """Forces ``f + s direction`` (written to ``trial``); returns (the phase-1
    penalty ``sum_c max(0, margin - f_n,c)^2``, min f_n)."""
    pen = 0.0
    fmin = np.inf
    for c in range(k):
        fn = f[c] + s * direction[c]
        trial[c] = fn
        if fn < margin:
            pen += (margin - fn) ** 2
        if fn < fmin:
            fmin = fn
    for q in range(k, f.size):
        trial[q] = f[q] + s * direction[q]
    return pen, fmin


@numba.njit(cache=True)
def mc_feasible(f0, bt, pn, n_moves, seed, step_start, step_min, expand, targeted_fraction, margin, nt=1):
    """Phase 1: a random walk in the null space from ``f0`` to a state with
    every ``f_n >= margin`` (forces of mean 1), no unloading.

    Moves are accepted when they do not increase the convex penalty
    ``sum_c max(0, margin - f_n,c)^2``.  A basis move is along one
    null-space row of ``bt`` with its own adapted step; a targeted move (share
    ``targeted_fraction``; ``pn`` holds the rows ``P e_c`` of the null-space
    projector for the normal components, a 0 x 0 array disables them) is a
    relaxed projection onto ``f_n,c = margin`` for the contact with the
    smallest f_n, with a uniformly random relaxation factor in (0, 2)
    (Agmon-Motzkin relaxation, randomised).  Returns (forces, min f_n, moves
    used); stops at the first state with min f_n >= margin.  ``nt``: tangential
    components per contact (1 disks, 2 spheres)."""
    np.random.seed(seed)
    d, n = bt.shape
    k = n // (1 + nt)
    cur = f0.copy()
    trial = np.empty(n)
    zero = np.zeros(n)
    pen, fmin = _penalty(cur, zero, 0.0, k, margin, trial)
    if fmin >= margin or d == 0:
        return cur, fmin, 0
    sigma = np.full(d, step_start)
    shrink = expand ** -0.25
    targeted = targeted_fraction > 0.0 and pn.shape[0] == k and pn.shape[1] == n
    for i in range(n_moves):
        col = -1
        j = 0
        if targeted and np.random.random() < targeted_fraction:
            col = 0
            for c in range(1, k):
                if cur[c] < cur[col]:
                    col = c
            if pn[col, col] <= 1e-12:
                col = -1
        if col >= 0:
            direction = pn[col]
            s = (margin - cur[col]) / pn[col, col] * 2.0 * np.random.random()
        else:
            j = np.random.randint(d)
            direction = bt[j]
            s = sigma[j] * np.random.standard_normal()
        p_new, f_new = _penalty(cur, direction, s, k, margin, trial)
        if p_new <= pen:
            cur[:] = trial
            pen, fmin = p_new, f_new
            if col < 0:
                sigma[j] *= expand
            if fmin >= margin:
                return cur, fmin, i + 1
        elif col < 0:
            sigma[j] = max(sigma[j] * shrink, step_min)
    return cur, fmin, n_moves


@numba.njit(cache=True)
def _project(x, f0, bt):
    """``x`` replaced in place by its orthogonal projection onto the affine space
    ``f0 + span(rows of bt)``: removes the round-off a long run of moves leaves
    outside the balanced states (O(d n))."""
    y = bt @ (x - f0)
    x[:] = f0 + bt.T @ y


@numba.njit(cache=True)
def _restrict(bt, d_act, c, k, pm, targeted, nt=1):
    """Rotate the active basis rows so that contact c's two columns vanish on
    the first rows (a Householder reflection per column that has any weight),
    downdate the projector ``pm`` when targeted moves use it; returns the new
    number of active rows.  Spheres (nt = 2): the three columns (c, k + c, 2k + c)."""
    for a in range(1 + nt):
        dcol = a * k + c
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
    return d_act


@numba.njit(cache=True)
def _drops(bt, d_act, c, k, nt=1):
    """How many basis rows an unloading of contact c removes: the rank of
    the columns (c, k + c) of the active rows (0, 1 or 2); spheres (nt = 2):
    of (c, k + c, 2k + c), eigenvalues of their Gram matrix above
    ``GRAM_RTOL`` of the largest (0 to 3)."""
    if nt == 2:
        w = np.linalg.eigvalsh(_gram3(bt, d_act, c, k))
        if not w[2] > GRAM_FLOOR:
            return 0
        return int(np.sum(w > GRAM_RTOL * w[2]))
    g11, g12, g22 = _gram(bt, d_act, c, k)
    if g11 * g22 - g12 * g12 > 1e-12 * max(g11 * g22, 1e-300):
        return 2
    if max(g11, g22) > 1e-24:
        return 1
    return 0


@numba.njit(cache=True)
def mc_search(f0, bt_full, n_moves, restarts, seed, step_start, step_min, expand,
              sharpness_start, sharpness_end, use_lse, path_fraction, path_memory, zero_force,
              open_below, gap_start, gap_end, p_full, targeted_fraction, restart_free, unload_from,
              pinned, nt=1):
    """Phase 2: null-space random search for the smallest max |f_t|/f_n, from
    a feasible ``f0`` (every loaded f_n > 0).

    ``bt_full``: (d, n) null-space basis rows; ``p_full``: the (n, n)
    projector ``bt^T bt`` onto the null space, for targeted moves (a 0 x 0
    array disables them).  An unloading move that would remove the last
    direction of the active basis is scored as a candidate only (its state can
    become the best), never committed, so a restart never freezes.  Returns
    (best forces, best max angle, accepted moves, moves with a new best,
    contacts unloaded).  ``nt``: tangential components per contact (1 disks,
    2 spheres, ``|f_t|`` their Euclidean norm)."""
    np.random.seed(seed)
    d, n = bt_full.shape
    k = n // (1 + nt)
    zero = np.zeros(n)
    trial = np.empty(n)
    shift = np.empty(n)
    cur = f0.copy()
    best = f0.copy()
    _, best_th = _eval(f0, zero, 0.0, k, 0.0, 1.0, 1.0, False, zero_force, trial, nt)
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
    proj_every = max(PROJECT_EVERY, d)
    for rst in range(restarts):
        if rst > 0:
            cur[:] = best
            _project(cur, f0, bt_full)
        bt[:, :] = bt_full
        if targeted:
            pm[:, :] = p_full
            sigma_t[:] = step_start
        d_act = d
        opened[:] = False
        last_try[:] = np.inf
        if rst > 0 and restart_free:
            # a restart gives the contacts unloaded before their freedom back: those at
            # zero are not unloaded again at once (only after their force halves)
            for c in range(k):
                last_try[c] = max(abs(cur[c]), _tmag(cur, k, nt, c))
        # pinned contacts (zero in every balanced state, as far as the LP start can
        # tell) stay unloaded in every restart
        for c in range(k):
            if pinned[c]:
                for a in range(1 + nt):
                    cur[a * k + c] = 0.0
                opened[c] = True
                d_act = _restrict(bt, d_act, c, k, pm, targeted, nt)
        for j in range(d):
            sigma[j] = step_start
        sigma_path = step_start
        path[:] = 0.0
        path_norm = 0.0
        path_mass = 0.0
        beta = sharpness_start
        gap = gap_start
        # the cone is that of the best forces so far (Dinkelbach): any state with all
        # violations < 0 beats them
        cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial, nt)
        for i in range(n_moves):
            if i % stage_len == 0 and i > 0:
                x = (i // stage_len) / max(n_stage - 1, 1)
                beta = sharpness_start * ratio ** x
                gap = gap_start * gap_ratio ** x
                cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial, nt)
            if i % proj_every == 0 and i > 0:
                _project(cur, f0, bt_full)
                cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial, nt)
            if d_act == 0:
                break
            # the path is an average of displacements: when they cancel, its direction
            # is round-off (relative error eps * mass / norm) and leaves the null space
            along_path = path_norm > PATH_PRECISION * path_mass and np.random.random() < path_fraction
            col = -1
            if not along_path and targeted and np.random.random() < targeted_fraction:
                # targeted move: the balanced change closest to changing one force
                # component of the most violating contact, P e_col / |P e_col|
                c_w = _worst(cur, k, cphi, sphi, opened, nt)
                if c_w >= 0:
                    if nt == 1:
                        col = c_w if np.random.random() < 0.5 else k + c_w
                    else:
                        col = c_w + k * min(int(3.0 * np.random.random()), 2)
                    if pm[col, col] <= 1e-12:
                        col = -1
            j = 0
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
            s_new, th = _eval(cur, direction, s, k, cphi, sphi, beta, use_lse, zero_force, trial, nt)
            moved = s_new <= s_cur
            if moved:
                # accepted (ties too); path: exponential average of displacements, taken
                # as s x direction (a null-space vector), not as trial - cur: when a step is
                # small against the forces, that difference is mostly the round-off of
                # cur (eps |f| per component) and would steer the path off the null space
                norm2 = 0.0
                step2 = 0.0
                for q in range(n):
                    step_q = s * direction[q]
                    path[q] = (1.0 - path_memory) * path[q] + path_memory * step_q
                    norm2 += path[q] * path[q]
                    step2 += step_q * step_q
                    cur[q] = trial[q]
                path_norm = math.sqrt(norm2)
                path_mass = (1.0 - path_memory) * path_mass + path_memory * math.sqrt(step2)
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
                cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial, nt)
            if not moved or open_below <= 0.0 or i < unload_from:
                continue
            # unloading move: the weakest contact, if nearly unloaded, is set exactly to
            # zero and the null space restricted to keep it there (accepted like a move)
            c_min = -1
            mag_min = open_below
            for c in range(k):
                if not opened[c]:
                    mag = max(abs(cur[c]), _tmag(cur, k, nt, c))
                    if mag < mag_min and mag < 0.5 * last_try[c]:
                        mag_min, c_min = mag, c
            if c_min < 0:
                continue
            c = c_min
            last_try[c] = mag_min
            if nt == 1:
                if not _opening_shift(bt, d_act, cur, c, k, shift):
                    continue
            elif not _opening_shift3(bt, d_act, cur, c, k, shift):
                continue
            s_new, th = _eval(cur, shift, 1.0, k, cphi, sphi, beta, use_lse, zero_force, trial, nt)
            for a in range(1 + nt):
                trial[a * k + c] = 0.0
            new_best = th < best_th
            if new_best:
                best[:] = trial
                best_th = th
                improved += 1
            if s_new > s_cur or d_act - _drops(bt, d_act, c, k, nt) <= 0:
                # rejected, or it would leave nothing to move: a candidate only
                if new_best:
                    cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial, nt)
                continue
            cur[:] = trial
            s_cur = s_new
            opened[c] = True
            n_opened += 1
            d_act = _restrict(bt, d_act, c, k, pm, targeted, nt)
            path[:] = 0.0
            path_norm = 0.0
            path_mass = 0.0
            if new_best:
                cphi, sphi, s_cur = _retarget(cur, zero, best_th, gap, beta, use_lse, zero_force, trial, nt)
    return best, best_th, accepted, improved, n_opened


def _pivoted_qr(aug: np.ndarray):
    """Pivoted QR of ``aug^T`` and its numerical rank (diagonal entries of R
    below ``max(shape) eps |R_00|`` count as zero)."""
    q, r, piv = scipy.linalg.qr(aug.T, mode="full", pivoting=True)
    diag = np.abs(np.diag(r))
    tol = max(aug.shape) * np.finfo(np.float64).eps * (diag[0] if diag.size else 0.0)
    return q, r, piv, int(np.sum(diag > tol))


def null_space_qr(aug: np.ndarray) -> np.ndarray:
    """Orthonormal null-space basis (as rows) of a dense matrix by pivoted QR
    of its transpose."""
    q, _, _, rank = _pivoted_qr(aug)
    return np.ascontiguousarray(q[:, rank:].T)


def start_and_null_space(aug: np.ndarray, rhs: np.ndarray, target: np.ndarray):
    """``(f0, basis rows)``: ``f0 = target + `` the minimum-norm correction with
    ``aug f0 = rhs`` (from the same QR as the null space: ``aug[piv] = R^T Q^T``,
    so the correction is ``Q_1 z`` with ``R_11^T z = (rhs - aug target)[piv]``),
    and the null space of ``aug``.  At N = 1024 this saves the separate least
    squares solve, 21 s of 34 s.  If ``rhs`` is not in the range of ``aug`` the
    residual ``aug f0 - rhs`` shows it (the caller checks)."""
    q, r, piv, rank = _pivoted_qr(aug)
    b = (rhs - aug @ target)[piv]
    z = scipy.linalg.solve_triangular(r[:rank, :rank], b[:rank], trans="T") if rank else np.zeros(0)
    return target + q[:, :rank] @ z, np.ascontiguousarray(q[:, rank:].T)


class MonteCarloEstimator(StabilityEstimator):
    """mu_min by random search in the balance null space: a checked certificate
    (an upper bound), never inf without a proof of infeasibility."""

    name = "monte_carlo"
    dimensions = (2, 3)

    class Params(Params):
        n_moves: int = Field(5000, ge=1, le=100_000_000, description="moves per restart (phase 2)")
        restarts: int = Field(4, ge=1, le=1000,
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
        sharpness_end: float = Field(1e5, gt=0.0, le=1e14, description="final log-sum-exp sharpness (per unit force)")
        path_fraction: float = Field(0.3, ge=0.0, le=1.0, description="share of moves along the evolution path")
        path_memory: float = Field(0.1, gt=0.0, le=1.0,
                                   description="weight of the newest accepted step in the evolution path")
        zero_force: float = Field(1e-9, ge=0.0, le=1e-6,
                                  description="contacts below this fraction of max f_n count as unloaded "
                                              "(zeroed in the certificate, as lp does)")
        unload_below: float = Field(0.02, ge=0.0, le=1.0,
                                    description="unloading moves: a contact whose |f_n| and |f_t| fall below "
                                                "this (forces of mean 1) is tried at exactly zero; 0 disables")
        unload_after: float = Field(0.25, ge=0.0, le=1.0,
                                    description="no unloading moves in this first fraction of each restart")
        restart_free: bool = Field(True, description="a restart does not redo at once the unloadings of the "
                                                  "best state it starts from (their forces may come back)")
        target_gap_start: float = Field(0.3, gt=0.0, lt=1.0,
                                        description="the surrogate's cone angle is (1 - gap) x the best angle "
                                                    "so far; gap at the start of each restart")
        target_gap_end: float = Field(1e-4, gt=0.0, lt=1.0, description="gap at the end of each restart")
        feasibility_moves: int = Field(
            100_000, ge=0, le=100_000_000,
            description="phase 1: largest number of walk moves towards every f_n >= feasible_margin "
                        "(stops at the first such state); then the LP start")
        feasible_margin: float = Field(1e-4, gt=0.0, le=0.5,
                                       description="phase 1 ends when every f_n is at least this "
                                                   "(forces of mean 1)")
        start_mu: float = Field(1e3, gt=0.0, le=1e8,
                                description="the LP start (when the walk fails) solves the cone LP at this "
                                            "mu; a network that needs more friction goes to lp")
        targeted_fraction: float = Field(
            0.5, ge=0.0, le=1.0,
            description="share of moves along P e (P the null-space projector, e one force component of "
                        "the contact with the smallest f_n in phase 1, the largest cone violation in "
                        "phase 2): the balanced change closest to changing that force alone")
        targeted_phase: Literal["feasibility", "always"] = Field(
            "feasibility", description="targeted moves in phase 1 only, or in the phase-2 search too")
        max_unknowns: int = Field(20000, ge=2, le=10**6,
                                  description="refuse larger problems (dense null space and, for targeted "
                                              "moves, the projector: up to ~32 n^2 bytes)")

    #: largest balance residual (relative to max f_n) of a returned certificate;
    #: the repair leaves ~1e-15, a search's drift without it ~1e-12
    CERTIFICATE_RESIDUAL = 1e-10
    #: HiGHS feasibility tolerance of the LP start (forces of mean 1), as lp's
    LP_TOLERANCE = 1e-10

    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        self.require_dimension(network)
        t0 = time.perf_counter()
        p = self.params
        prob = balance_problem(network, frictional=True)
        k, nt = prob.k, prob.n_tangential     # nt = d - 1 tangential components per contact
        n_all = len(network.pairs)
        if prob.n_unknowns > p.max_unknowns:
            raise ValueError(f"monte_carlo: {prob.n_unknowns} unknowns exceed max_unknowns = {p.max_unknowns} "
                             "(the null-space basis is dense)")
        a = prob.dense
        norm = np.concatenate([np.ones(k), np.zeros(nt * k)])[None, :]
        aug = np.vstack([a, norm])
        rhs = np.zeros(aug.shape[0])
        rhs[-1] = float(k)
        f0, bt = start_and_null_space(aug, rhs, norm[0].copy())
        zeros_t = np.zeros(n_all) if nt == 1 else np.zeros((n_all, 3))
        if np.max(np.abs(aug @ f0 - rhs)) > 1e-8 * k:
            return self.result(math.inf, np.zeros(n_all), zeros_t, "infeasible",
                               time.perf_counter() - t0, math.nan,
                               {"reason": "no balanced forces with sum f_n > 0 exist (least squares)"})
        t_basis = time.perf_counter() - t0
        info = {"null_dim": int(bt.shape[0]), "basis_seconds": t_basis}

        # phase 1: a feasible start (every f_n >= feasible_margin, or the LP's)
        start, how, walk_moves = f0, "least_squares", 0
        pinned = np.zeros(k, dtype=np.bool_)
        if float(np.min(f0[:k])) < p.feasible_margin:
            how = None
            if bt.shape[0] > 0 and p.feasibility_moves > 0:
                pn = (bt[:, :k].T @ bt) if p.targeted_fraction > 0.0 else np.zeros((0, 0))
                f1, fmin, walk_moves = mc_feasible(
                    f0, bt, np.ascontiguousarray(pn), p.feasibility_moves, p.seed, p.step_start,
                    p.step_min, p.expand, p.targeted_fraction, p.feasible_margin, nt)
                del pn
                if fmin >= p.feasible_margin:
                    start, how = f1, "walk"
            if how is None:
                verdict, f_lp, pinned, lp_info = self._lp_start(prob)
                info.update(lp_info)
                if verdict == "infeasible":
                    info.update(start="lp", feasibility_moves_used=int(walk_moves))
                    return self.result(math.inf, np.zeros(n_all), zeros_t, "infeasible",
                                       time.perf_counter() - t0, math.nan, info)
                if verdict == "undecided":
                    return self._lp_fallback(network, t0, dict(info, start="lp",
                                                                fallback_reason=lp_info["lp_start"]))
                start, how = f_lp, "lp"
                if nt == 2 and pinned.any():
                    f_pw, moves_pw = self._pinned_walk(aug, rhs, pinned, k, nt)
                    walk_moves += moves_pw
                    if f_pw is not None:
                        start, how = f_pw, "pinned_walk"
        info.update(start=how, feasibility_moves_used=int(walk_moves))

        # phase 2: the search for the smallest max |f_t|/f_n
        pm = bt.T @ bt if (p.targeted_phase == "always" and p.targeted_fraction > 0.0) else np.zeros((0, 0))
        best, best_th, accepted, improved, n_opened = mc_search(
            start, bt, p.n_moves, p.restarts, p.seed, p.step_start, p.step_min, p.expand,
            p.sharpness_start, p.sharpness_end, p.surrogate == "lse", p.path_fraction, p.path_memory,
            p.zero_force, p.unload_below, p.target_gap_start, p.target_gap_end, pm, p.targeted_fraction,
            p.restart_free, int(p.unload_after * p.n_moves), pinned, nt)
        info.update(accepted=int(accepted), improved=int(improved), unloaded_moves=int(n_opened),
                    moves=p.n_moves * p.restarts)

        # the answer: the best checked certificate among the search's best and the start
        chosen = None
        for label, f in (("search", best), ("start", start)):
            cert, fn, ft = self._certificate(network, prob, f)
            if cert is not None and (chosen is None or cert.max_ratio < chosen[1].max_ratio):
                chosen = (label, cert, fn, ft)
        if chosen is None:
            return self._lp_fallback(network, t0, dict(info, fallback_reason="no checked certificate"))
        label, cert, fn, ft = chosen
        info["certificate"] = label
        return self.result(cert.max_ratio, fn, ft, "approximate", time.perf_counter() - t0, cert.residual, info)

    def _pinned_walk(self, aug, rhs, pinned, k, nt):
        """Spheres: phase 1 redone without the pinned contacts (zero in every
        balanced state, as far as the LP start shows): the least-squares start
        and the walk on the columns of the other contacts, embedded with zeros.
        Returns ``(forces or None, walk moves)``.

        Why: the LP start is a vertex whose tangential forces sit at the corners
        of the start_mu box (ratios ~ start_mu = 1e3 with f_t ~ 1e3 f_n, forces
        of mean 1); on three N = 32 sphere networks with 15-39 null
        directions the default search from there ended 11-110 % above socp,
        from this walk 21-50 % (at 4 x 25000 moves 1-21 % and 1-12 %).  The
        walk's start is the balanced state closest to uniform normal forces
        (small f_t).  2D keeps the LP vertex (its results stay as they were)."""
        p = self.params
        keep = np.flatnonzero(~pinned)
        cols = np.concatenate([a * k + keep for a in range(1 + nt)])
        target = np.concatenate([np.full(keep.size, k / keep.size), np.zeros(nt * keep.size)])
        f0, bt = start_and_null_space(aug[:, cols], rhs, target)
        if np.max(np.abs(aug[:, cols] @ f0 - rhs)) > 1e-8 * k:
            return None, 0
        moves, fmin = 0, float(np.min(f0[:keep.size]))
        if fmin < p.feasible_margin:
            if bt.shape[0] == 0 or p.feasibility_moves == 0:
                return None, 0
            pn = (bt[:, :keep.size].T @ bt) if p.targeted_fraction > 0.0 else np.zeros((0, 0))
            f0, fmin, moves = mc_feasible(f0, bt, np.ascontiguousarray(pn), p.feasibility_moves, p.seed,
                                          p.step_start, p.step_min, p.expand, p.targeted_fraction,
                                          p.feasible_margin, nt)
            if fmin < p.feasible_margin:
                return None, moves
        f = np.zeros((1 + nt) * k)
        f[cols] = f0
        return f, moves

    def _certificate(self, network, prob, f):
        """Repair ``f`` (backbone vector) and check it: ``(certificate, f_n, f_t)``
        with ``sum f_n = 1``, or ``(None, ., .)`` unless it proves stability at
        its own max ratio (balance to :attr:`CERTIFICATE_RESIDUAL`, every
        f_n >= 0, a finite ratio)."""
        g = repair_certificate(prob, f, self.params.zero_force)
        fn, ft = prob.split(g)
        total = float(np.sum(fn))
        if not total > 0.0:
            return None, fn, ft
        fn, ft = fn / total, ft / total
        cert = check_certificate(network, fn, ft)
        ok = (cert.max_fn > 0.0 and cert.min_fn >= 0.0 and cert.residual <= self.CERTIFICATE_RESIDUAL
              and math.isfinite(cert.max_ratio))
        return (cert if ok else None), fn, ft

    def _lp_start(self, prob):
        """The cone LP ``G(phi)`` (:mod:`plugins.stability.cone_lp`) at
        ``phi = atan(start_mu)``: forces with ``|f_t| <= start_mu f_n`` that
        maximise, nearly, the smallest f_n.  Returns ``(verdict, forces, pinned,
        info)``; verdict "feasible" (forces repaired, a checked start),
        "infeasible" (HiGHS finds no balanced forces with f_n >= 0, or
        ``G(pi/2) = -max min f_n > 0``: every balanced state has an f_n < 0;
        a proof to the LP tolerance) or "undecided" (the network needs more
        than ``start_mu``, or the LP forces do not repair into a
        certificate).

        ``G = 0`` means no state has every f_n > 0: some contacts carry no
        force in any balanced state (seen at N = 1024, mu = 0.1, where a
        contact that geometry counts barely touches).  Its vertex solution
        then sits on the cone's edge (ratio start_mu) and every move makes a
        zero contact negative, so the search cannot leave it.  Then the start
        is :meth:`_most_positive` instead, and the contacts still at zero
        there are ``pinned``: held at zero by the search in every restart."""
        from plugins.stability.cone_lp import LinprogConeModel

        tol = self.LP_TOLERANCE
        k = prob.k
        pinned = np.zeros(k, dtype=np.bool_)
        if prob.d == 2:
            solve = LinprogConeModel(prob, tol).solve
            phi_start = math.atan(self.params.start_mu)
        else:
            # spheres: the box |f_1|, |f_2| <= tan(phi) f_n inscribed in the cone of
            # start_mu (its corners at sqrt(2) tan(phi) = start_mu), an LP
            solve = partial(self._box_cone_lp, prob)
            phi_start = math.atan(self.params.start_mu / math.sqrt(2.0))
        sol = solve(phi_start)
        if sol is None:
            return "infeasible", None, pinned, {"lp_start": "no balanced forces with f_n >= 0 (HiGHS: infeasible)"}
        if sol.value > tol:
            top = solve(0.5 * math.pi)
            if top is None or top.value > tol:
                value = math.nan if top is None else top.value
                return "infeasible", None, pinned, {"lp_start": f"every balanced state has an f_n < 0 "
                                                                f"(G(pi/2) = {value:.3g})"}
            return "undecided", None, pinned, {"lp_start": f"needs mu > start_mu = {self.params.start_mu:g} "
                                                           f"(G = {sol.value:.3g})"}
        info = {"lp_start": f"G = {sol.value:.3g} at mu = {self.params.start_mu:g}"}
        f = sol.forces
        if sol.value > -PIN_BELOW:
            g = self._most_positive(prob)
            if g is not None:
                f = g
                pinned = f[:k] <= PIN_BELOW
                for a in range(1 + prob.n_tangential):
                    f[a * k:(a + 1) * k][pinned] = 0.0
                info["pinned"] = int(pinned.sum())
        f = repair_certificate(prob, f, self.params.zero_force)
        fn, ft = prob.split(f)
        if not (np.min(f[:k]) >= 0.0 and math.isfinite(friction_ratio(fn, ft))):
            return "undecided", None, pinned, {"lp_start": "LP forces did not repair into a certificate"}
        return "feasible", f, pinned, info

    def _most_positive(self, prob):
        """Balanced forces with ``|f_t| <= start_mu f_n`` and mean f_n 1 that
        maximise ``sum_c min(f_n,c, 1)`` (one LP, HiGHS): positive on every
        contact that can carry force, as far as one vertex shows; ``None`` if
        HiGHS fails."""
        import scipy.sparse as sp
        from scipy.optimize import linprog

        k, nt = prob.k, prob.n_tangential
        # spheres: the box |f_1|, |f_2| <= (start_mu / sqrt 2) f_n, inscribed in the cone
        mu = self.params.start_mu if nt == 1 else self.params.start_mu / math.sqrt(2.0)
        eye = sp.identity(k, format="csr")
        zero = sp.csr_matrix((k, k))
        # columns [f_n | f_t (nt blocks) | s]: s <= f_n, +-f_t,a <= mu f_n, 0 <= s <= 1
        rows = [sp.hstack([-eye] + [zero] * nt + [eye])]
        for a in range(nt):
            for sign in (1.0, -1.0):
                rows.append(sp.hstack([-mu * eye] + [(eye if sign > 0 else -eye) if b == a else zero
                                                     for b in range(nt)] + [zero]))
        a_ub = sp.vstack(rows).tocsc()
        a_eq = sp.vstack([sp.hstack([prob.matrix, sp.csr_matrix((prob.matrix.shape[0], k))]),
                          sp.hstack([sp.csr_matrix(np.ones((1, k))), sp.csr_matrix((1, (1 + nt) * k))])]).tocsc()
        b_eq = np.zeros(a_eq.shape[0])
        b_eq[-1] = float(k)
        c = np.concatenate([np.zeros((1 + nt) * k), -np.ones(k)])
        bounds = [(0.0, None)] * k + [(None, None)] * (nt * k) + [(0.0, 1.0)] * k
        tol = self.LP_TOLERANCE
        res = linprog(c, A_ub=a_ub, b_ub=np.zeros((1 + 2 * nt) * k), A_eq=a_eq, b_eq=b_eq, bounds=bounds,
                      method="highs",
                      options=dict(primal_feasibility_tolerance=tol, dual_feasibility_tolerance=tol, disp=False))
        if res.status != 0:
            return None
        return np.array(res.x[:(1 + nt) * k])

    def _box_cone_lp(self, prob, phi):
        """Spheres' ``G(phi)`` with the Coulomb disk replaced by the inscribed
        box: ``min s`` over balanced forces with ``sum f_n = k``, ``f_n >= 0``
        and ``+-f_a cos phi - f_n sin phi <= s`` for both tangential components
        a (one LP, HiGHS).  As the 2D cone LP: ``G < 0`` means every f_n > 0
        and ``|f_a| < tan(phi) f_n``, so ``|f_t| < sqrt(2) tan(phi) f_n``;
        ``s`` is free, so HiGHS infeasible means no balanced forces with
        f_n >= 0 at all (a proof of mu_min = inf, as socp's first LP).
        Returns a :class:`ConeSolve` (``descent`` unused, nan) or ``None``."""
        import scipy.sparse as sp
        from scipy.optimize import linprog

        from plugins.stability.cone_lp import ConeSolve, LPSolveError

        k = prob.k
        cs, sn = math.cos(phi), math.sin(phi)
        eye = sp.identity(k, format="csr")
        zero = sp.csr_matrix((k, k))
        col = sp.csr_matrix(-np.ones((k, 1)))
        # columns [f_n | f_1 | f_2 | s]
        a_ub = sp.vstack([sp.hstack([-sn * eye, cs * eye, zero, col]), sp.hstack([-sn * eye, -cs * eye, zero, col]),
                          sp.hstack([-sn * eye, zero, cs * eye, col]), sp.hstack([-sn * eye, zero, -cs * eye, col])
                          ]).tocsc()
        a_eq = sp.vstack([sp.hstack([prob.matrix, sp.csr_matrix((prob.matrix.shape[0], 1))]),
                          sp.hstack([sp.csr_matrix(np.ones((1, k))), sp.csr_matrix((1, 2 * k + 1))])]).tocsc()
        b_eq = np.zeros(a_eq.shape[0])
        b_eq[-1] = float(k)
        c = np.zeros(3 * k + 1)
        c[-1] = 1.0
        bounds = [(0.0, None)] * k + [(None, None)] * (2 * k + 1)
        tol = self.LP_TOLERANCE
        res = linprog(c, A_ub=a_ub, b_ub=np.zeros(4 * k), A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs",
                      options=dict(primal_feasibility_tolerance=tol, dual_feasibility_tolerance=tol, disp=False))
        if res.status == 2:
            return None
        if res.status != 0:
            raise LPSolveError(f"HiGHS failed on the sphere box LP at phi = {phi!r}: {res.message}")
        return ConeSolve(phi, float(res.fun), np.array(res.x[:-1]), math.nan)

    def _lp_fallback(self, network, t0, info):
        """The exact estimator's answer, for a network the search could not
        start on: lp for disks (status "lp_fallback"), socp for spheres
        ("socp_fallback"; socp needs the optional cvxpy)."""
        if network.d == 2:
            from plugins.stability.lp import LPEstimator as Exact
            label = "lp"
        else:
            from plugins.stability.socp import SOCPEstimator as Exact
            label = "socp"
        r = Exact().mu_min(network)
        info = dict(info, **{f"{label}_status": r.status, f"{label}_info": r.info})
        status = f"{label}_fallback" if r.status != "infeasible" else "infeasible"
        return self.result(r.mu_min, r.f_n, r.f_t, status, time.perf_counter() - t0, r.residual, info)


@hookimpl
def families_plugins():
    return [MonteCarloEstimator]
