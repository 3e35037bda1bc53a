"""The linear program ``G(phi)`` of a 2D friction cone of half-angle phi.

For a balance problem (:mod:`framework.physics.balance`, unknowns ``[f_n | f_t]``)::

    G(phi) = min_{f, s} s
      s.t.  A f = 0,  sum f_n = k  (mean normal force 1),  f_n >= 0,
            +f_t,c cos phi - f_n,c sin phi <= s   for every contact c
            -f_t,c cos phi - f_n,c sin phi <= s

``G(phi) <= 0`` exactly when forces exist with ``|f_t| <= tan(phi) f_n``
(contacts with ``f_n = 0`` then carry ``f_t = 0``).  G is non-increasing.
Below the optimum angle it is positive and, by the envelope theorem,
``dG/dphi = -D`` with ``D = sum_c y_c^+ (-f_t sin - f_n cos) + y_c^- (f_t sin - f_n cos)``
built from the row duals ``y`` of the cone rows at the solution; :class:`ConeSolve`
carries ``D`` so that a root finder can take Newton steps from below.

Three backends with the same interface:

* :class:`EdgeConeModel` (used by the lp estimator for large networks) writes the cone by its two edges and
  has no cone rows at all; the angle enters only the matrix columns of the
  edge forces, which are replaced in bulk (see the class).  Far jumps of the
  angle can be solved by HiGHS's interior point method with crossover
  (``solve(phi, ipm=True)``), which leaves a basis for the next warm start.

* :class:`WarmConeModel` keeps one HiGHS instance, changes only the 4k cone
  coefficients between angles and re-solves from the previous basis (a
  handful of dual simplex pivots instead of a cold solve).  It uses the
  ``highspy`` package when installed, else the HiGHS binding that scipy
  ships (``scipy.optimize._highspy._core``, the same library scipy's
  ``linprog`` calls).
* :class:`LinprogConeModel` calls the public ``scipy.optimize.linprog``
  (method "highs") cold for every angle: slower, no private API.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from framework.physics.balance import BalanceProblem, compressed_arrays
from plugins.stability.highs import highs_core, silent_highs, warm_backend_available


class LPSolveError(RuntimeError):
    """HiGHS failed for a reason other than infeasibility."""


@dataclass(frozen=True)
class ConeSolve:
    """One solve of ``G(phi)``: value, forces ``[f_n | f_t]`` and ``D = -dG/dphi``."""

    phi: float
    value: float
    forces: np.ndarray
    descent: float


def _cone_slope(phi: float, fn: np.ndarray, ft: np.ndarray, y_plus: np.ndarray, y_minus: np.ndarray) -> float:
    c, s = math.cos(phi), math.sin(phi)
    return float(np.sum(y_plus * (-ft * s - fn * c)) + np.sum(y_minus * (ft * s - fn * c)))


def _stacked_matrix(prob: BalanceProblem, phi: float) -> sp.csc_matrix:
    """Rows ``[A f = 0 | sum f_n = k | cone +  | cone -]``, columns ``[f_n | f_t | s]``.

    Built as one coordinate list (the cone entries are stored even where
    ``sin(phi) = 0``, so that an angle change only rewrites values) and
    compressed by :func:`framework.physics.balance.compressed_arrays`
    (scipy's block stacking cost ~1.4 ms per network at N = 6, its
    coordinate-list constructor ~0.1 ms)."""
    k = prob.k
    r = prob.matrix.shape[0]
    a_row, a_col, a_val = prob.coordinates()
    c, s = math.cos(phi), math.sin(phi)
    i = np.arange(k, dtype=np.int64)
    plus, minus = r + 1 + i, r + 1 + k + i
    rows = np.concatenate([a_row, np.full(k, r), plus, plus, plus, minus, minus, minus])
    cols = np.concatenate([a_col, i, i, k + i, np.full(k, 2 * k), i, k + i, np.full(k, 2 * k)])
    vals = np.concatenate([a_val, np.ones(k), np.full(k, -s), np.full(k, c), np.full(k, -1.0),
                           np.full(k, -s), np.full(k, -c), np.full(k, -1.0)])
    shape = (r + 1 + 2 * k, 2 * k + 1)
    data, indices, indptr = compressed_arrays(cols, rows, vals, shape[1])
    m = sp.csc_matrix((data, indices, indptr), shape=shape)
    m.has_sorted_indices = True
    m.has_canonical_format = True
    return m


def _frictionless(prob: BalanceProblem, tol: float) -> np.ndarray | None:
    """Normal forces alone (f_t = 0, torque rows void) balancing every disk,
    with mean 1 (the d force blocks of the rows); ``None`` if there are none.
    Returns ``[f_n | 0]`` with the d - 1 tangential blocks of zeros."""
    k = prob.k
    an = prob.matrix.tocsr()[:prob.d * prob.n_disks, :k]
    a_eq = sp.vstack([an, sp.csr_matrix(np.ones((1, k)))]).tocsc()
    b_eq = np.zeros(a_eq.shape[0])
    b_eq[-1] = float(k)
    res = linprog(np.zeros(k), A_eq=a_eq, b_eq=b_eq, bounds=[(0.0, None)] * k, method="highs",
                  options=dict(primal_feasibility_tolerance=tol, dual_feasibility_tolerance=tol, disp=False))
    if res.status == 2:
        return None
    if res.status != 0:
        raise LPSolveError(f"HiGHS failed on the frictionless problem: {res.message}")
    return np.concatenate([res.x, np.zeros((prob.d - 1) * k)])


class LinprogConeModel:
    """``G(phi)`` by a cold ``scipy.optimize.linprog`` solve per angle."""

    name = "linprog"

    def __init__(self, prob: BalanceProblem, tol: float, method: str = "highs"):
        k = prob.k
        self.prob, self.k, self.tol = prob, k, tol
        r = prob.matrix.shape[0]
        self.a_eq = _stacked_matrix(prob, 0.0)[:r + 1]
        self.b_eq = np.zeros(r + 1)
        self.b_eq[-1] = float(k)
        self._r = r
        self.c = np.zeros(2 * k + 1)
        self.c[-1] = 1.0
        self.bounds = [(0.0, None)] * k + [(None, None)] * (k + 1)
        self.method = method
        self.n_solves = 0

    def solve(self, phi: float) -> ConeSolve | None:
        self.n_solves += 1
        k, r = self.k, self._r
        a_ub = _stacked_matrix(self.prob, phi)[r + 1:]
        res = linprog(self.c, A_ub=a_ub, b_ub=np.zeros(2 * k), A_eq=self.a_eq, b_eq=self.b_eq,
                      bounds=self.bounds, method=self.method,
                      options=dict(primal_feasibility_tolerance=self.tol, dual_feasibility_tolerance=self.tol,
                                   disp=False))
        if res.status == 2:
            return None
        if res.status != 0:
            raise LPSolveError(f"HiGHS failed at phi = {phi!r}: {res.message}")
        x = res.x
        y = res.ineqlin.marginals
        d = _cone_slope(phi, x[:k], x[k:2 * k], y[:k], y[k:])
        return ConeSolve(phi, float(res.fun), x[:-1], d)

    def frictionless(self) -> np.ndarray | None:
        self.n_solves += 1
        return _frictionless(self.prob, self.tol)


class _HighsConeModel:
    """What the two HiGHS formulations share: one warm instance, an angle
    setter (``_set_angle``) and a reader of the optimum (``_read``)."""

    #: warm simplex solves that hit ``simplex_iteration_limit`` and were redone by IPM
    n_capped = 0

    def solve(self, phi: float, ipm: bool = False) -> ConeSolve | None:
        """``G(phi)``; ``ipm``: interior point with crossover instead of a warm dual simplex;
        ``None`` when infeasible."""
        self.n_solves += 1
        self._set_angle(phi)
        h, status_enum = self._h, self._mod.HighsModelStatus
        if ipm:
            self.n_ipm += 1
            h.setOptionValue("solver", "ipm")
        h.run()
        if ipm:
            h.setOptionValue("solver", "choose")
        info = h.getInfo()
        self.simplex_iterations += info.simplex_iteration_count
        status = h.getModelStatus()
        if status == status_enum.kIterationLimit and not ipm:
            # a capped warm simplex (only models that set simplex_iteration_limit):
            # start again by interior point with crossover, from no basis
            self.n_capped += 1
            h.clearSolver()
            return self.solve(phi, ipm=True)
        if status == status_enum.kInfeasible:
            return None
        if status != status_enum.kOptimal:
            raise LPSolveError(f"HiGHS failed at phi = {phi!r}: {h.modelStatusToString(status)}")
        sol = h.getSolution()
        return self._read(phi, np.asarray(sol.col_value), np.asarray(sol.row_dual),
                          float(info.objective_function_value))

    def frictionless(self) -> np.ndarray | None:
        self.n_solves += 1
        return _frictionless(self.prob, self.tol)


class WarmConeModel(_HighsConeModel):
    """``G(phi)`` on one HiGHS instance, warm-started from the last basis."""

    name = "highs_warm"

    def __init__(self, prob: BalanceProblem, tol: float, pricing: str = "devex"):
        mod, highs_cls = highs_core()
        k = prob.k
        self.prob, self.k, self.tol = prob, k, tol
        r = prob.matrix.shape[0]
        self._r = r
        m = _stacked_matrix(prob, 0.0)
        n_col, n_row = m.shape[1], m.shape[0]
        lp = mod.HighsLp()
        lp.num_col_, lp.num_row_ = n_col, n_row
        lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = n_col, n_row
        lp.a_matrix_.format_ = mod.MatrixFormat.kColwise
        lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = m.indptr, m.indices, m.data
        cost = np.zeros(n_col)
        cost[-1] = 1.0
        inf = math.inf
        lp.col_cost_ = cost
        lp.col_lower_ = np.concatenate([np.zeros(k), np.full(k + 1, -inf)])
        lp.col_upper_ = np.full(n_col, inf)
        lp.row_lower_ = np.concatenate([np.zeros(r), [float(k)], np.full(2 * k, -inf)])
        lp.row_upper_ = np.concatenate([np.zeros(r), [float(k)], np.zeros(2 * k)])
        h = silent_highs(highs_cls, lp, tol)
        if pricing == "devex":
            # Devex dual pricing, no presolve: each angle changes 4k coefficients, after
            # which HiGHS's default (dual steepest edge) recomputes its edge weights; the
            # warm re-solves are measured 1.1-1.3x faster so (docs/stability.md)
            h.setOptionValue("simplex_dual_edge_weight_strategy", 1)
            h.setOptionValue("presolve", "off")
        self._h, self._mod = h, mod
        # (row +, row -, f_n column, f_t column) of each contact's cone rows, as
        # Python ints: the 4k coefficient changes per angle are a Python loop
        self._cone_entries = [(r + 1 + i, r + 1 + k + i, i, k + i) for i in range(k)]
        self.n_solves = 0
        self.n_ipm = 0
        self.simplex_iterations = 0

    def _set_angle(self, phi: float) -> None:
        c, s = math.cos(phi), math.sin(phi)
        change = self._h.changeCoeff
        for rp, rm, i, it in self._cone_entries:
            change(rp, i, -s)
            change(rm, i, -s)
            change(rp, it, c)
            change(rm, it, -c)

    def _read(self, phi, x, y, objective) -> ConeSolve:
        k, r = self.k, self._r
        d = _cone_slope(phi, x[:k], x[k:2 * k], y[r + 1:r + 1 + k], y[r + 1 + k:])
        return ConeSolve(phi, objective, x[:-1].copy(), d)


class _RewrittenColumnsModel(_HighsConeModel):
    """A model whose angle lives in column values (``_write_angle`` rewrites
    ``_val``): the model is passed again with the previous basis."""

    def _set_angle(self, phi: float) -> None:
        if phi == self._phi:
            return
        h = self._h
        basis = h.getBasis()
        self._write_angle(phi)
        self._lp.a_matrix_.value_ = self._val
        h.passModel(self._lp)
        if basis.valid:
            h.setBasis(basis)
        self._phi = phi

    def _pass(self, mod, highs_cls, n_free: int, n_excess: int, tol: float) -> None:
        """The HiGHS instance of the columns ``_start, _index, _val``: ``n_free``
        edge columns at cost 0, then ``n_excess`` excess columns at cost 1, all
        non-negative; rows ``A f = 0`` (``_r`` of them) and the normalisation
        ``= k``; counters at zero."""
        k, r = self.k, self._r
        n_col, n_row = n_free + n_excess, r + 1
        lp = mod.HighsLp()
        lp.num_col_, lp.num_row_ = n_col, n_row
        lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = n_col, n_row
        lp.a_matrix_.format_ = mod.MatrixFormat.kColwise
        lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = self._start, self._index, self._val
        lp.col_cost_ = np.concatenate([np.zeros(n_free), np.ones(n_excess)])
        lp.col_lower_ = np.zeros(n_col)
        lp.col_upper_ = np.full(n_col, math.inf)
        lp.row_lower_ = np.concatenate([np.zeros(r), [float(k)]])
        lp.row_upper_ = lp.row_lower_.copy()
        self._h, self._mod, self._lp = silent_highs(highs_cls, lp, tol), mod, lp
        self._phi = 0.0
        self.n_solves = 0
        self.n_ipm = 0
        self.simplex_iterations = 0


def _edge_blocks(parts: list, r: int):
    """The column pattern shared by edge columns that combine the columns of
    ``parts`` (CSC blocks of the balance matrix, k columns each) with a 1 in
    the normalisation row ``r``: per column its pattern rows (the union of the
    parts' rows, explicit zeros kept), then row r.  Returns ``(block starts
    (k + 1), row indices, mask of the non-normalisation entries, each part's
    values on the pattern)``."""
    k = parts[0].shape[1]
    pat = sum(abs(m) for m in parts).tocsc()
    pat.sort_indices()
    per = np.diff(pat.indptr)
    rows = pat.indices.astype(np.int64)
    cols = np.repeat(np.arange(k), per)
    values = tuple(np.asarray(m[rows, cols]).ravel() for m in parts)
    blk_start = np.concatenate([[0], np.cumsum(per + 1)])
    norm_pos = blk_start[1:] - 1
    inner = np.ones(blk_start[-1], dtype=bool)
    inner[norm_pos] = False
    blk_index = np.empty(blk_start[-1], dtype=np.int64)
    blk_index[inner] = rows
    blk_index[norm_pos] = r
    return blk_start, blk_index, inner, values


class EdgeConeModel(_RewrittenColumnsModel):
    """An equivalent ``G(phi)`` with the cone written by its edges.

    Per contact, ``f_n = cos(phi) (a + b)`` and ``f_t = sin(phi) (a - b) + p - q``
    with ``a, b, p, q >= 0``: ``a`` and ``b`` are the forces along the two
    edges of the cone of half-angle phi, ``p`` and ``q`` a tangential excess::

        G(phi) = min sum_c (p_c + q_c)
          s.t.  A f = 0,  sum (a + b) = k,  a, b, p, q >= 0.

    Any f with ``f_n >= 0`` can be written so, with ``p + q`` at least
    ``(|f_t| - tan(phi) f_n)_+`` (equality at the optimum), so ``G(phi) = 0``
    exactly when forces exist with ``|f_t| <= tan(phi) f_n``; G is
    non-increasing and positive below phi*.  Its slope is ``-D`` with
    ``D = y^T (dA/dphi) x`` from the row duals ``y`` (envelope theorem,
    checked against finite differences in the tests).

    Against :class:`WarmConeModel`: ``3 N' + 1`` rows instead of
    ``3 N' + 1 + 2k``, no dense column ``s``, and 4k columns.  The angle
    changes the ``a`` and ``b`` columns (6 entries each); they are written
    into the CSC value array and the model is passed again with the previous
    basis (``getBasis`` / ``passModel`` / ``setBasis``), which costs less
    than ``12 k`` ``changeCoeff`` calls from Python.  A model with a valid
    basis is not presolved (HiGHS skips presolve on a warm start).
    """

    name = "highs_edge"

    def __init__(self, prob: BalanceProblem, tol: float):
        mod, highs_cls = highs_core()
        k = prob.k
        self.prob, self.k, self.tol = prob, k, tol
        a = prob.matrix.tocsc()
        r = a.shape[0]
        self._r = r
        an, at = a[:, :k].tocsc(), a[:, k:].tocsc()
        at.sort_indices()
        blk_start, blk_index, inner, (self._vn, self._vt) = _edge_blocks([an, at], r)
        self._inner, self._nb = inner, int(blk_start[-1])
        t_len = np.diff(at.indptr)
        t_start = np.concatenate([[0], np.cumsum(t_len)])
        nb, nt = self._nb, int(at.nnz)
        self._start = np.concatenate([blk_start[:-1], nb + blk_start[:-1], 2 * nb + t_start[:-1],
                                      2 * nb + nt + t_start]).astype(np.int32)
        self._index = np.concatenate([blk_index, blk_index, at.indices, at.indices]).astype(np.int32)
        self._val = np.empty(2 * nb + 2 * nt)
        self._val[2 * nb:2 * nb + nt] = at.data
        self._val[2 * nb + nt:] = -at.data
        self._val[:nb][~inner] = 1.0
        self._val[nb:2 * nb][~inner] = 1.0
        self._write_angle(0.0)
        self._pass(mod, highs_cls, n_free=2 * k, n_excess=2 * k, tol=tol)
        self._an_t, self._at_t = an.T.tocsr(), at.T.tocsr()

    def _write_angle(self, phi: float) -> None:
        c, s = math.cos(phi), math.sin(phi)
        nb, inner = self._nb, self._inner
        self._val[:nb][inner] = c * self._vn + s * self._vt
        self._val[nb:2 * nb][inner] = c * self._vn - s * self._vt

    def _read(self, phi, x, y, objective) -> ConeSolve:
        y = y[:self._r]
        k = self.k
        a, b, p, q = x[:k], x[k:2 * k], x[2 * k:3 * k], x[3 * k:]
        c, s = math.cos(phi), math.sin(phi)
        d = float(-s * ((self._an_t @ y) @ (a + b)) + c * ((self._at_t @ y) @ (a - b)))
        f = np.concatenate([c * (a + b), s * (a - b) + p - q])
        return ConeSolve(phi, objective, f, d)


class PyramidConeModel(_RewrittenColumnsModel):
    """``G(phi)`` of 3D contacts with the Coulomb cone replaced by a K-sided pyramid.

    P_K is the regular K-gon with vertices ``v_j = (cos theta_j, sin theta_j)``,
    ``theta_j = 2 pi j / K``, in the contact's tangent basis (t1, t2) (its
    orientation is that arbitrary basis: a property of the contact alone).  At
    angle phi the pyramid holds the forces ``f_n = cos(phi) sum_j a_j``,
    ``(f_1, f_2) = sin(phi) sum_j a_j v_j`` with ``a_j >= 0``: the cone over
    ``tan(phi) f_n P_K``.  As :class:`EdgeConeModel` (the 2D pair of edges is
    K = 2 with v = +-1), a tangential excess ``e = (p1 - q1, p2 - q2)``,
    ``p, q >= 0``, is added and ``G(phi) = min sum (p + q)`` subject to
    ``A f = 0`` and ``sum_j,c a_j,c = k``, so ``G(phi) = 0`` exactly when
    forces exist with ``f_t in tan(phi) f_n P_K``; G is non-increasing and
    ``-dG/dphi = D = y^T (dA/dphi) x`` from the row duals (envelope theorem).

    The gauge of P_K (the smallest s with ``v in s P_K``) is
    ``max_j (u_j . v) / cos(pi/K)`` over the facet normals
    ``u_j = (cos((2j + 1) pi/K), sin((2j + 1) pi/K))``: the facets lie at
    distance cos(pi/K) from the centre.  :meth:`angle` is the largest
    ``atan(gauge(f_t) / f_n)`` of a set of forces, the angle at which they
    fit the pyramid.

    Columns ``[a (K blocks of k) | p1 | q1 | p2 | q2]``, rows
    ``[A f = 0 | sum a = k]`` (6N' + 1).  The angle changes the K edge blocks
    only; they are rewritten in the CSC value array and the model passed
    again with the previous basis (as :class:`EdgeConeModel`).
    """

    name = "highs_pyramid"

    def __init__(self, prob: BalanceProblem, tol: float, facets: int):
        if prob.d != 3 or not prob.frictional:
            raise ValueError("PyramidConeModel is for frictional 3D balance problems")
        mod, highs_cls = highs_core()
        k = prob.k
        self.prob, self.k, self.tol, self.facets = prob, k, tol, int(facets)
        theta = 2.0 * math.pi * np.arange(self.facets) / self.facets
        self._cos_v, self._sin_v = np.cos(theta), np.sin(theta)
        mid = theta + math.pi / self.facets
        self._u = np.stack([np.cos(mid), np.sin(mid)], axis=1)        # (K, 2) facet normals
        self._inradius = math.cos(math.pi / self.facets)
        a = prob.matrix.tocsc()
        r = a.shape[0]
        self._r = r
        an, a1, a2 = a[:, :k].tocsc(), a[:, k:2 * k].tocsc(), a[:, 2 * k:].tocsc()
        for m in (a1, a2):
            m.sort_indices()
        blk_start, blk_index, inner, (self._vn, self._v1, self._v2) = _edge_blocks([an, a1, a2], r)
        nb, kk = int(blk_start[-1]), self.facets
        self._inner, self._nb = inner, nb
        starts = [j * nb + blk_start[:-1] for j in range(kk)]
        index = [blk_index] * kk
        vals = [np.zeros(nb)] * kk
        off = kk * nb
        for m, sign in ((a1, 1.0), (a1, -1.0), (a2, 1.0), (a2, -1.0)):
            starts.append(off + m.indptr[:-1])
            index.append(m.indices)
            vals.append(sign * m.data)
            off += m.nnz
        starts.append(np.array([off]))
        self._start = np.concatenate(starts).astype(np.int32)
        self._index = np.concatenate(index).astype(np.int32)
        self._val = np.concatenate(vals)
        self._write_angle(0.0)
        self._pass(mod, highs_cls, n_free=kk * k, n_excess=4 * k, tol=tol)
        # a warm dual simplex just below the root ran without end on a N = 64 sphere
        # network at K = 16 (its 13th solve, an angle 3e-9 below the last; normal
        # solves there take 30-3200 iterations, the cap 5000): capped, it is redone by IPM
        self.iteration_cap = max(5000, (kk + 4) * k)
        self._h.setOptionValue("simplex_iteration_limit", self.iteration_cap)
        self.n_capped = 0
        self._an_t, self._a1_t, self._a2_t = an.T.tocsr(), a1.T.tocsr(), a2.T.tocsr()

    def _write_angle(self, phi: float) -> None:
        c, s = math.cos(phi), math.sin(phi)
        nb, inner = self._nb, self._inner
        for j in range(self.facets):
            blk = self._val[j * nb:(j + 1) * nb]
            blk[inner] = c * self._vn + s * (self._cos_v[j] * self._v1 + self._sin_v[j] * self._v2)
            blk[~inner] = 1.0

    def _read(self, phi, x, y, objective) -> ConeSolve:
        y = y[:self._r]
        k, kk = self.k, self.facets
        a = x[:kk * k].reshape(kk, k)
        p1, q1, p2, q2 = x[kk * k:].reshape(4, k)
        c, s = math.cos(phi), math.sin(phi)
        yn, y1, y2 = self._an_t @ y, self._a1_t @ y, self._a2_t @ y
        # dA/dphi of edge column (j, c): -sin A_n,c + cos (cos theta_j A_1,c + sin theta_j A_2,c)
        d = float(np.sum(a * (-s * yn[None, :] + c * (self._cos_v[:, None] * y1[None, :]
                                                        + self._sin_v[:, None] * y2[None, :]))))
        f = np.concatenate([c * a.sum(axis=0), s * (self._cos_v @ a) + p1 - q1, s * (self._sin_v @ a) + p2 - q2])
        return ConeSolve(phi, objective, f, d)

    def gauge(self, comps: np.ndarray) -> np.ndarray:
        """Gauge of P_K of tangential components (k, 2): ``max_j u_j . v / cos(pi/K)``."""
        return np.max(comps @ self._u.T, axis=1) / self._inradius

    def clean(self, f: np.ndarray, zero_force: float) -> np.ndarray:
        """As :func:`plugins.stability.lp.clean_forces` in 3D: contacts whose |f_n| and
        |f_t| are below ``zero_force * max f_n`` are zeroed, f_n round-off
        negatives clipped."""
        k = self.k
        fn, ft = f[:k].copy(), f[k:].reshape(2, k).copy()
        scale = max(float(np.max(fn, initial=0.0)), 0.0)
        off = (np.abs(fn) <= zero_force * scale) & (np.hypot(ft[0], ft[1]) <= zero_force * scale)
        fn[off] = 0.0
        ft[:, off] = 0.0
        return np.concatenate([np.maximum(fn, 0.0), ft.ravel()])

    def angle(self, f: np.ndarray) -> float:
        """Largest pyramid angle ``atan2(gauge(f_t), f_n)`` over loaded contacts
        (unloaded ones are exactly zero after :meth:`clean`)."""
        k = self.k
        fn, comps = f[:k], f[k:].reshape(2, k).T
        loaded = (fn > 0.0) | np.any(comps != 0.0, axis=1)
        if not loaded.any():
            return 0.0
        return float(np.max(np.arctan2(self.gauge(comps[loaded]), fn[loaded])))


def cone_model(prob: BalanceProblem, tol: float, backend: str, pricing: str = "devex"):
    """The model for ``backend`` ("highs_edge", "highs_warm", "linprog" or "auto" =
    highs_warm when a HiGHS binding is importable, else linprog; the estimator
    picks highs_edge itself for large networks).  ``pricing`` ("devex" or
    "steepest_edge", HiGHS's default) applies to highs_warm."""
    if backend == "linprog" or (backend == "auto" and not warm_backend_available()):
        return LinprogConeModel(prob, tol)
    if backend == "highs_edge":
        return EdgeConeModel(prob, tol)
    return WarmConeModel(prob, tol, pricing)
