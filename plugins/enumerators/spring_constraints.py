"""The constraint system of a spring-network branch (docs/spring_network.md).

From an m = 0 frictionless parent packing, the non-rattler backbone (N'
disks, K = N_c^0 = 2N' - 1 contacts) becomes a bar network.  Contact c
joins backbone disks i < j through a fixed integer image vector n_c::

    r_c(X, L) = X_j - X_i + n_c L,        g_c = |r_c| / s_c - lambda_c

with lambda_c = 1 for kept contacts and lambda_c > 1 for the m broken
ones.  The unknowns are u = (X (N' x 2, flattened x0, y0, x1, ...), L): the
backbone positions, *unwrapped* (never folded back into the cell, so n_c
stays valid as disks move), and the side L of the square cell; changing L
at fixed X changes only the images, which makes that direction translation
invariant.  The translation gauge is fixed by two extra equations, the
backbone centre of mass stays at the parent's.  That is K + 2 = 2N' + 1
equations for 2N' + 1 unknowns: for given lambdas the solution is locally
unique and the branch is m-dimensional.

Rattlers of the parent are not in the system: they are carried along
affinely with the cell (x_r L / L_0) in the stored packings, their
positions are arbitrary, and they are excluded from every overlap check,
from q2 and from the balance problems.

Margins (positive inside a branch, zero at its end):

* ``gap``: min r/s - 1 over every non-constraint backbone pair and image,
  and lambda_k - 1 of the broken pairs (a broken pair that closes again);
* ``spring`` (tension mode "spring"): the self-stress f of the bar network
  (kept contacts and broken pairs as bars; unit vector, unique up to sign
  when the network is generic), oriented to positive pressure
  P = sum_c f_c |r_c| / sum_c |r_c|; margin = min over kept f_c times |P|.
  It vanishes where a kept contact unloads (beyond: it would need tension,
  and the paper's spring network opens it) and where P = 0, which is where
  the constraint Jacobian d g / d u is singular (a fold of the branch in
  lambda);
* ``frictional`` (tension mode "frictional"): the largest t with f_n >= t
  at every kept contact over balancing frictional forces with
  sum f_n = 1 (any f_t): t < 0 means every frictional force solution needs
  a negative normal force somewhere (mu_min = inf at every mu).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
from numba import njit

from framework.physics.balance import BalanceError, balance_problem, compressed_arrays
from framework.physics.packing import (ContactNetwork, Packing, backbone_mask, distance_matrix, find_contacts,
                               minimum_image, q2_invariant, spectrum, wrap)
from plugins.stability.highs import solve_lp

OFFSETS = np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)], dtype=np.int64)


@njit(cache=True)
def _residual(u, pairs, images, s, lam_full, x0_mean):
    """``[|r_c| / s_c - lambda_c (K) | mean X - mean X_0 (2)]`` at state u.

    One compiled loop instead of numpy's array expressions (a Newton
    iteration of an N = 6 sheet node evaluates this and the Jacobian; at
    18 x 13 the numpy calls' overhead was most of it), the same floating
    point operations in the same order: ``(X_j - X_i) + n_c L``, hypot,
    the centre of mass summed disk by disk (numpy's reduction along axis 0)
    and divided by N'."""
    n = (u.shape[0] - 1) // 2
    L = u[u.shape[0] - 1]
    k = pairs.shape[0]
    g = np.empty(k + 2)
    for c in range(k):
        i, j = pairs[c, 0], pairs[c, 1]
        rx = u[2 * j] - u[2 * i] + images[c, 0] * L
        ry = u[2 * j + 1] - u[2 * i + 1] + images[c, 1] * L
        g[c] = np.hypot(rx, ry) / s[c] - lam_full[c]
    sx, sy = u[0], u[1]
    for a in range(1, n):
        sx += u[2 * a]
        sy += u[2 * a + 1]
    g[k] = sx / n - x0_mean[0]
    g[k + 1] = sy / n - x0_mean[1]
    return g


@njit(cache=True)
def _jacobian(u, pairs, images, s):
    """d(residual)/du: row c holds +-r_c / (|r_c| s_c) in the columns of
    disks j and i and ``n_c . r_c / (|r_c| s_c)`` in the L column; the two
    gauge rows 1/N' on every x (y) column.  The L entry is summed as
    numpy's reduction of two terms does, ``a + (0 + b)``, so that even the
    sign of a zero is numpy's."""
    n = (u.shape[0] - 1) // 2
    L = u[u.shape[0] - 1]
    k = pairs.shape[0]
    J = np.zeros((k + 2, 2 * n + 1))
    for c in range(k):
        i, j = pairs[c, 0], pairs[c, 1]
        rx = u[2 * j] - u[2 * i] + images[c, 0] * L
        ry = u[2 * j + 1] - u[2 * i + 1] + images[c, 1] * L
        ds = np.hypot(rx, ry) * s[c]
        nx, ny = rx / ds, ry / ds
        J[c, 2 * j] += nx
        J[c, 2 * i] -= nx
        J[c, 2 * j + 1] += ny
        J[c, 2 * i + 1] -= ny
        J[c, 2 * n] = nx * images[c, 0] + (0.0 + ny * images[c, 1])
    for a in range(n):
        J[k, 2 * a] = 1.0 / n
        J[k + 1, 2 * a + 1] = 1.0 / n
    return J


class ParentError(ValueError):
    """The parent is not an m = 0 frictionless packing in a square cell."""


@dataclass(frozen=True)
class ConstraintSystem:
    """Bar network of one parent with a chosen set of broken contacts."""

    parent: Packing
    disks: np.ndarray      # (N',) global indices of the parent's non-rattlers
    pairs: np.ndarray      # (K, 2) local indices into ``disks``, i < j
    images: np.ndarray     # (K, 2) integer image vectors n_c
    s: np.ndarray          # (K,) contact distances (d_i + d_j) / 2
    broken: tuple          # indices into the K constraints
    x0: np.ndarray         # (N', 2) parent backbone positions
    L0: float

    # -- construction ----------------------------------------------------
    @classmethod
    def from_parent(cls, parent: Packing, broken=()) -> "ConstraintSystem":
        box = parent.box
        if abs(box[0] - box[1]) > 1e-12 * box[0]:
            raise ParentError(f"the spring network needs a square cell, got box {tuple(box)}")
        pairs, shifts, branch, dist = find_contacts(parent.positions, parent.diameters, box)
        alive = backbone_mask(parent.n, pairs, 3)
        live = alive[pairs[:, 0]] & alive[pairs[:, 1]]
        pairs, branch = pairs[live], branch[live]
        disks = np.flatnonzero(alive)
        n_prime = disks.size
        if n_prime == 0 or len(pairs) != 2 * n_prime - 1:
            raise ParentError(f"parent is not an m = 0 packing: N' = {n_prime}, N_c = {len(pairs)}, "
                              f"N_c^0 = {2 * n_prime - 1}")
        local = np.full(parent.n, -1, dtype=np.int64)
        local[disks] = np.arange(n_prime)
        x = parent.positions
        L = float(box[0])
        images = np.rint((branch - (x[pairs[:, 1]] - x[pairs[:, 0]])) / L).astype(np.int64)
        s = 0.5 * (parent.diameters[pairs[:, 0]] + parent.diameters[pairs[:, 1]])
        broken = tuple(sorted(int(b) for b in broken))
        if any(not 0 <= b < len(pairs) for b in broken) or len(set(broken)) != len(broken):
            raise ValueError(f"broken contacts {broken} must be distinct indices below {len(pairs)}")
        return cls(parent, disks, local[pairs], images, s, broken, x[disks].copy(), L)

    @property
    def n_prime(self) -> int:
        return int(self.disks.size)

    @property
    def k(self) -> int:
        return int(self.pairs.shape[0])

    @property
    def m(self) -> int:
        return len(self.broken)

    @property
    def n_unknowns(self) -> int:
        return 2 * self.n_prime + 1

    @cached_property
    def kept(self) -> np.ndarray:
        mask = np.ones(self.k, dtype=bool)
        mask[list(self.broken)] = False
        return mask

    def with_broken(self, broken) -> "ConstraintSystem":
        b = tuple(sorted(int(x) for x in broken))
        return ConstraintSystem(self.parent, self.disks, self.pairs, self.images, self.s, b, self.x0, self.L0)

    def broken_global(self) -> list[list[int]]:
        """Broken contacts as [i, j, n_x, n_y] with global disk indices."""
        return [[int(self.disks[self.pairs[c, 0]]), int(self.disks[self.pairs[c, 1]]),
                 int(self.images[c, 0]), int(self.images[c, 1])] for c in self.broken]

    @cached_property
    def frictional_alive(self) -> np.ndarray:
        """(N',) non-rattlers of the kept network with the frictional
        threshold (>= 2 contacts), iterative removal."""
        return backbone_mask(self.n_prime, self.pairs[self.kept], 2)

    @cached_property
    def floppy_pairs(self) -> list[tuple[int, int]]:
        """Kept contacts (local disk pairs) joining two backbone disks that
        both keep exactly two contacts.

        Each such disk is a two-force member (its two contact forces must lie
        on the chord through its contact points), so the shared contact can
        carry force only where the two chords line up: off that curve the
        pair unloads and both disks rattle frictionally, mu_min = 0 on curves
        of the sheet and V_2 ~ mu, a lower-order family, not a genuine sheet."""
        kept = self.pairs[self.kept]
        deg = np.bincount(kept.ravel(), minlength=self.n_prime)
        return [(int(i), int(j)) for i, j in kept if deg[i] == 2 and deg[j] == 2]

    @property
    def not_genuine_reason(self) -> str | None:
        """Why the branch is a lower-order family, or None for a genuine one:
        ``rattler`` (a disk left with a single kept contact) or
        ``floppy_pair`` (:attr:`floppy_pairs`)."""
        if not self.frictional_alive.all():
            return "rattler"
        if self.floppy_pairs:
            return "floppy_pair"
        return None

    @property
    def genuine(self) -> bool:
        """False when the broken contacts leave a disk with a single kept
        contact (it becomes a rattler) or two adjacent disks with two kept
        contacts each (a floppy pair): a lower-order family either way."""
        return self.not_genuine_reason is None

    # -- state vector ----------------------------------------------------
    def u0(self) -> np.ndarray:
        return np.concatenate([self.x0.ravel(), [self.L0]])

    @staticmethod
    def split(u: np.ndarray) -> tuple[np.ndarray, float]:
        return u[:-1].reshape(-1, 2), float(u[-1])

    def lambdas_full(self, lam) -> np.ndarray:
        full = np.ones(self.k)
        full[list(self.broken)] = np.asarray(lam, dtype=np.float64)
        return full

    def bars(self, u: np.ndarray) -> np.ndarray:
        """(K, 2) bar vectors r_c."""
        X, L = self.split(u)
        return X[self.pairs[:, 1]] - X[self.pairs[:, 0]] + self.images * L

    @cached_property
    def _x0_mean(self) -> np.ndarray:
        return self.x0.mean(axis=0)

    def residual(self, u: np.ndarray, lam) -> np.ndarray:
        """g (K) followed by the two gauge equations (:func:`_residual`)."""
        return _residual(np.ascontiguousarray(u, dtype=np.float64), self.pairs, self.images, self.s,
                         self.lambdas_full(lam), self._x0_mean)

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        """d(residual)/du, (2N' + 1) x (2N' + 1) (:func:`_jacobian`)."""
        return _jacobian(np.ascontiguousarray(u, dtype=np.float64), self.pairs, self.images, self.s)

    def jacobian_lambda(self) -> np.ndarray:
        """d(residual)/d(lambda_broken), (2N' + 1) x m."""
        J = np.zeros((self.k + 2, self.m))
        for a, c in enumerate(self.broken):
            J[c, a] = -1.0
        return J

    def fold_indicator(self, u: np.ndarray) -> float:
        """det J / prod |rows of J| (Hadamard ratio) of the constraint
        Jacobian at fixed lambda: in [-1, 1], zero exactly at a fold of the
        branch in lambda, changing sign across it."""
        J = self.jacobian(u)
        return float(np.linalg.det(J) / np.prod(np.linalg.norm(J, axis=1)))

    def dudlambda(self, u: np.ndarray) -> np.ndarray:
        """Tangent of the branch at fixed gauge: du/dlambda, (2N' + 1) x m."""
        return -np.linalg.solve(self.jacobian(u), self.jacobian_lambda())

    # -- checks ----------------------------------------------------------
    @cached_property
    def _pair_list(self):
        i, j = np.triu_indices(self.n_prime, k=1)
        index = {(int(a), int(b)): p for p, (a, b) in enumerate(zip(i, j))}
        pc = np.array([index[(int(a), int(b))] for a, b in self.pairs], dtype=np.int64)
        sp = 0.5 * (self.parent.diameters[self.disks[i]] + self.parent.diameters[self.disks[j]])
        return i, j, pc, sp

    def gaps(self, u: np.ndarray) -> np.ndarray:
        """r/s - 1 of every non-constraint backbone pair image near contact
        (the 9 images around the minimum one)."""
        X, L = self.split(u)
        i, j, pc, sp = self._pair_list
        base = X[j] - X[i]
        m0 = -np.rint(base / L).astype(np.int64)
        cand = m0[:, None, :] + OFFSETS[None, :, :]               # (P, 9, 2)
        vec = base[:, None, :] + cand * L
        gap = np.hypot(vec[..., 0], vec[..., 1]) / sp[:, None] - 1.0
        for c in range(self.k):
            same = np.all(cand[pc[c]] == self.images[c], axis=1)
            gap[pc[c], same] = np.inf
        return gap.ravel()

    def constraint_error(self, u: np.ndarray, lam) -> float:
        """max |r_c / s_c - lambda_c| over the K constraints."""
        return float(np.max(np.abs(self.residual(u, lam)[:self.k])))

    # -- force balance ---------------------------------------------------
    def _network(self, u: np.ndarray, which: np.ndarray, alive_local: np.ndarray,
                 min_contacts: int) -> ContactNetwork:
        """ContactNetwork of the constraints in ``which`` at state u, over
        the backbone disks only (local indexing of a packing of the backbone)."""
        X, L = self.split(u)
        r = self.bars(u)[which]
        pairs = self.pairs[which]
        box = np.array([L, L])
        shifts = np.rint((r - minimum_image(X[pairs[:, 1]] - X[pairs[:, 0]], box)) / L).astype(np.int64)
        d = self.parent.diameters[self.disks]
        return ContactNetwork(X, d, box, pairs, shifts, r, np.hypot(r[:, 0], r[:, 1]),
                              alive_local, min_contacts)

    def self_stress(self, u: np.ndarray) -> tuple[np.ndarray, float]:
        """(f, P): unit self-stress of the bar network oriented to P >= 0,
        and its pressure P = sum f_c |r_c| / sum |r_c|."""
        net = self._network(u, np.ones(self.k, dtype=bool), np.ones(self.n_prime, dtype=bool), 1)
        prob = balance_problem(net, frictional=False, require_connected=False)
        _, sv, vt = scipy.linalg.svd(prob.dense, full_matrices=True)
        f = vt[-1]
        P = float(np.dot(f, net.distances) / np.sum(net.distances))
        if P < 0:
            f, P = -f, -P
        return f, P

    def kept_self_stress(self, u: np.ndarray) -> np.ndarray:
        """The frictionless self-stress of the kept contacts at fixed cell
        (normal forces balancing every backbone disk): the right singular
        vector of the smallest singular value, unit length, oriented to
        sum f >= 0.  Generically the kept bars have none (that value is then
        not small); at a zero of dL/ds or a critical point of L they do."""
        net = self._network(u, self.kept, np.ones(self.n_prime, dtype=bool), 1)
        prob = balance_problem(net, frictional=False, require_connected=False)
        f = scipy.linalg.svd(prob.dense, full_matrices=True)[2][-1]
        return -f if f.sum() < 0 else f

    def kept_self_stress_sign(self, u: np.ndarray, tol: float = 1e-8) -> tuple[str, float]:
        """("one_signed" | "mixed", min f / max |f|) of :meth:`kept_self_stress`.

        One-signed (every kept force compressive, to ``tol`` of the largest:
        forces below that count as unloaded) means frictionless balance with
        f_n >= 0, mu_min = 0 exactly; mixed means some kept contact would
        pull, mu_min > 0."""
        f = self.kept_self_stress(u)
        ratio = float(f.min() / np.abs(f).max())
        return ("one_signed" if ratio >= -tol else "mixed"), ratio

    def spring_margin(self, u: np.ndarray) -> tuple[float, float, float]:
        """(margin, min kept force, pressure); see the module docstring."""
        f, P = self.self_stress(u)
        fmin = float(np.min(f[self.kept]))
        return fmin * P, fmin, P

    def frictional_margin(self, u: np.ndarray) -> float:
        """max t: balancing frictional forces of the kept network with
        f_n >= t at every kept backbone contact and sum f_n = 1."""
        alive = self.frictional_alive
        net = self._network(u, self.kept, alive, 2)
        try:
            prob = balance_problem(net, frictional=True, require_connected=False)
        except BalanceError:
            return -1.0
        k, r = prob.k, prob.matrix.shape[0]
        a_row, a_col, a_val = prob.coordinates()
        # variables [f_n (k) | f_t (k) | t], maximise t; rows [A f = 0 | sum f_n = 1 | t - f_n <= 0]
        # (HiGHS's default tolerances, as scipy's linprog used them)
        i = np.arange(k, dtype=np.int64)
        rows = np.concatenate([a_row, np.full(k, r), r + 1 + i, r + 1 + i])
        cols = np.concatenate([a_col, i, i, np.full(k, 2 * k)])
        vals = np.concatenate([a_val, np.ones(k), np.full(k, -1.0), np.ones(k)])
        value, index, start = compressed_arrays(cols, rows, vals, 2 * k + 1)
        cost = np.zeros(2 * k + 1)
        cost[-1] = -1.0
        inf = np.inf
        status, x, _ = solve_lp(cost, start, index, value,
                                np.concatenate([np.full(2 * k, -inf), [-1.0]]),
                                np.concatenate([np.full(2 * k, inf), [1.0]]),
                                np.concatenate([np.zeros(r), [1.0], np.full(k, -inf)]),
                                np.concatenate([np.zeros(r), [1.0], np.zeros(k)]))
        return float(x[-1]) if status == "optimal" else -1.0

    # -- output ----------------------------------------------------------
    def positions_full(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (N, 2) wrapped into the cell, box): backbone from u,
        rattlers carried affinely from the parent."""
        X, L = self.split(u)
        pos = self.parent.positions * (L / self.L0)
        pos[self.disks] = X
        box = np.array([L, L])
        return wrap(pos, box), box

    def kept_network(self, u: np.ndarray) -> ContactNetwork:
        """The frictional contact network of a branch point, in global
        indexing: the kept contacts (exactly at r = s, so not detectable by
        r < s), alive = non-rattlers of the kept network (min_contacts = 2,
        parent rattlers dead)."""
        pos, box = self.positions_full(u)
        r = self.bars(u)[self.kept]
        pairs = self.disks[self.pairs[self.kept]]
        shifts = np.rint((r - minimum_image(pos[pairs[:, 1]] - pos[pairs[:, 0]], box)) / box[0]).astype(np.int64)
        alive = np.zeros(self.parent.n, dtype=bool)
        alive[self.disks[self.frictional_alive]] = True
        return ContactNetwork(pos, self.parent.diameters, box, pairs, shifts, r,
                              np.hypot(r[:, 0], r[:, 1]), alive, 2)

    def invariants(self, u: np.ndarray, alive: np.ndarray) -> tuple[float, np.ndarray]:
        """(q2, sorted distance-matrix spectrum) over the alive disks."""
        pos, box = self.positions_full(u)
        dm = distance_matrix(pos, box, np.flatnonzero(alive))
        return q2_invariant(dm), spectrum(dm)
