"""Force and torque balance of a contact network's backbone, in d = 2 or 3.

Conventions
-----------
* Only the backbone enters: particles with ``network.alive`` (non-rattlers)
  and contacts with ``network.backbone`` (both particles alive).
  ``contacts`` are indices into ``network.pairs``; ``disks`` are indices into
  the particles.  d is the network's (the width of its positions).
* Contact c joins particles i < j with the unit normal ``n = r_ij / |r_ij|``
  from i to j (``r_ij`` is the branch vector of :class:`ContactNetwork`,
  image shift included) and an orthonormal tangent basis:

  - 2D: ``t = (-n_y, n_x)`` (n rotated by +90 deg);
  - 3D: ``t1, t2`` from n by the branch-free construction of Duff et al.,
    "Building an orthonormal basis, revisited", JCGT 6(1) 2017
    (:func:`tangent_basis`): with ``s = copysign(1, n_z)``,
    ``a = -1 / (s + n_z)``, ``b = n_x n_y a``::

        t1 = (1 + s n_x^2 a, s b, -s n_x),   t2 = (b, s + n_y^2 a, -n_y)

    a function of n alone (deterministic, the same for the same contact),
    accurate to round-off for every n (no division by a small number: the
    denominator is at least 1), and right-handed: ``n x t1 = t2``,
    ``n x t2 = -t1``.

* Unknowns, per contact, are ``f_n`` and the d - 1 tangential components;
  the force *on j* is ``f_n n + f_t t`` (2D) or ``f_n n + f_1 t1 + f_2 t2``
  (3D) and the force on i is its opposite, so ``f_n > 0`` is repulsive.  The
  column order is ``[f_n (k) | f_t (k)]`` in 2D and
  ``[f_n (k) | f_1 (k) | f_2 (k)]`` in 3D.
* Torque about each particle's centre (the z component in 2D, a 3-vector in
  3D).  The contact point lies at ``+(d_i/2) n`` from i and at ``-(d_j/2) n``
  from j, so with ``F_t`` the tangential force on j::

      tau_j = (-(d_j/2) n) x ( f_n n + F_t) = -(d_j/2) n x F_t
      tau_i = (+(d_i/2) n) x (-f_n n - F_t) = -(d_i/2) n x F_t

  both particles of a pair receive ``-(d/2) n x F_t`` with their own
  diameter d: ``-(d/2) f_t`` in 2D (``n x t = 1``) and
  ``-(d/2) (f_1 t2 - f_2 t1)`` in 3D.  The lever arm is the radius (not the
  overlap-corrected distance to the contact point): the difference is of
  the order of the overlap, 1e-8 at jamming onset, and the torque rows of a
  particle are all scaled by its own radius, so feasibility does not depend
  on this choice.
* Row order: the d force blocks then the torque blocks, one row per backbone
  particle in each: ``[F_x | F_y | tau]`` in 2D,
  ``[F_x | F_y | F_z | tau_x | tau_y | tau_z]`` in 3D.  A frictionless problem
  (``frictional=False``) has only the d force blocks and only the ``f_n``
  columns.
* In a periodic cell the force rows of all particles sum to zero identically,
  component by component (every contact is an action-reaction pair: each
  column's force entries sum to zero, Newton III), so the rank is at most
  ``rows - d``: the d global translations are zero modes.  There is no
  rotational zero mode (a periodic cell is not invariant under rotation).
  In 3D a backbone sphere with exactly two contacts adds one more identity
  among its rows (its torque about the chord of its contact points), see
  :attr:`ContactNetwork.free_spins`.
* Full-length tangential forces (:meth:`BalanceProblem.split`,
  :func:`check_certificate`, ``MuMinResult.f_t``) are ``(k,)`` along t in 2D
  and lab-frame vectors ``(k, 3)`` in the tangent plane in 3D
  (``f_1 t1 + f_2 t2``), the convention of ``Packing.contact_forces``; the
  basis components appear only inside the balance vector.  The Coulomb
  condition is ``|f_t| <= mu f_n`` with the Euclidean norm: in 3D a
  second-order cone.

The matrix is stored as a :class:`scipy.sparse.csr_matrix` (2d non-zeros per
contact column in the force rows, 2 (2D) or 6 (3D) in the torque rows), so
N = 1024 costs kilobytes.  :meth:`BalanceProblem.rank` and
:meth:`BalanceProblem.null_space` use a dense SVD and are meant for analysis
and for the Monte Carlo estimator's null-space basis; their rank tolerance
is stated there.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
from numba import njit

from framework.physics.packing import ContactNetwork


class BalanceError(ValueError):
    """A contact network whose balance problem is not well posed."""


def _backbone_indices(network: ContactNetwork) -> tuple[np.ndarray, np.ndarray]:
    """(backbone contact indices, non-rattler disk indices), validated."""
    contacts = np.flatnonzero(network.backbone)
    if contacts.size == 0:
        raise BalanceError(
            f"the contact network has an empty backbone ({len(network.pairs)} contacts, "
            f"{network.n_prime} non-rattlers with min_contacts={network.min_contacts}): "
            "there are no forces to balance (are the overlaps missing?)")
    dist = np.asarray(network.distances, dtype=np.float64)[contacts]
    bad = contacts[~(dist > 0.0) | ~np.isfinite(dist)]
    if bad.size:
        raise BalanceError(
            f"{bad.size} backbone contact(s) have zero or non-finite length (first: contact "
            f"{int(bad[0])}, disks {tuple(int(v) for v in network.pairs[bad[0]])}): "
            "their normal is undefined (two disks at the same position?)")
    disks = np.flatnonzero(network.alive)
    return contacts, disks


def _check_connected(network: ContactNetwork, contacts: np.ndarray, disks: np.ndarray) -> None:
    """Raise if the backbone splits into several clusters.

    With one normalisation for the whole network a disconnected backbone
    would let one cluster carry all the force while another stays unloaded,
    which is not a statement about the packing; ask for each cluster
    separately instead.
    """
    local = np.full(network.n, -1, dtype=np.int64)
    local[disks] = np.arange(disks.size)
    p = local[network.pairs[contacts]]
    n_comp = _n_clusters(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), disks.size)
    if n_comp > 1:
        raise BalanceError(
            f"the backbone is disconnected: {n_comp} clusters among {disks.size} non-rattlers; "
            "mu_min with a single force normalisation is only defined for a connected backbone")


@njit(cache=True)
def _n_clusters(a, b, n):
    """Connected components of the graph on ``n`` nodes with edges
    ``(a[e], b[e])`` (union-find with path halving; an isolated node is a
    component), the counts of scipy's ``csgraph.connected_components``
    without its sparse-matrix set-up, which was a visible share of an
    N = 6 mu_min."""
    parent = np.arange(n)
    count = n
    for e in range(a.shape[0]):
        x, y = a[e], b[e]
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        while parent[y] != y:
            parent[y] = parent[parent[y]]
            y = parent[y]
        if x != y:
            parent[x] = y
            count -= 1
    return count


def tangent_basis(normals: np.ndarray) -> np.ndarray:
    """Orthonormal tangents of unit normals (k, d): shape (k, d - 1, d).

    2D: ``t = (-n_y, n_x)``.  3D: ``t1, t2`` of Duff et al. (2017), see the
    module docstring; ``(n, t1, t2)`` is right-handed."""
    n = np.asarray(normals, dtype=np.float64)
    if n.shape[1] == 2:
        return np.stack([-n[:, 1], n[:, 0]], axis=1)[:, None, :]
    nx, ny, nz = n[:, 0], n[:, 1], n[:, 2]
    sign = np.copysign(1.0, nz)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t1 = np.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx], axis=1)
    t2 = np.stack([b, sign + ny * ny * a, -ny], axis=1)
    return np.stack([t1, t2], axis=1)


def _cross_normal(normals: np.ndarray, tangents: np.ndarray) -> np.ndarray:
    """``n x t_a`` for each tangent, (k, d - 1, torque components): in 2D
    (k, 1, 1) ones (the z component of n x t), in 3D (k, 2, 3): t2 and -t1."""
    if normals.shape[1] == 2:
        return np.ones((len(normals), 1, 1))
    return np.stack([tangents[:, 1], -tangents[:, 0]], axis=1)


@dataclass(frozen=True)
class BalanceProblem:
    """The linear map from contact forces to net force/torque on each particle.

    ``matrix @ np.concatenate([f_n, f_t])`` gives ``[F_x | F_y | tau]`` of the
    backbone disks in 2D, ``matrix @ np.concatenate([f_n, f_1, f_2])`` gives
    ``[F_x | F_y | F_z | tau_x | tau_y | tau_z]`` in 3D (only the force
    blocks and only ``f_n`` when not frictional).
    """

    contacts: np.ndarray   # (k,) indices into network.pairs
    disks: np.ndarray      # (n',) indices of non-rattlers, the row blocks' order
    normals: np.ndarray    # (k, d) unit normals i -> j
    matrix: scipy.sparse.csr_matrix
    frictional: bool
    n_contacts_total: int  # len(network.pairs), for full-length force arrays

    @property
    def k(self) -> int:
        return int(self.contacts.size)

    @property
    def n_disks(self) -> int:
        return int(self.disks.size)

    @property
    def n_unknowns(self) -> int:
        return self.matrix.shape[1]

    @property
    def d(self) -> int:
        """The dimension, 2 or 3."""
        return int(self.normals.shape[1])

    @property
    def n_tangential(self) -> int:
        """Tangential components per contact among the unknowns: d - 1, 0 if not frictional."""
        return self.d - 1 if self.frictional else 0

    @cached_property
    def tangents(self) -> np.ndarray:
        """(k, d - 1, d) orthonormal tangent basis of each contact (:func:`tangent_basis`)."""
        return tangent_basis(self.normals)

    @cached_property
    def dense(self) -> np.ndarray:
        return self.matrix.toarray()

    @cached_property
    def singular_values(self) -> np.ndarray:
        return scipy.linalg.svdvals(self.dense)

    def rank_tolerance(self) -> float:
        """``max(rows, cols) * eps * sigma_max`` (the LAPACK / numpy default):
        singular values below it are round-off of an exactly singular map.
        Entries are O(1) (unit normals, radii 0.5-0.7), so this is ~1e-13."""
        s = self.singular_values
        return float(max(self.matrix.shape) * np.finfo(np.float64).eps * (s[0] if s.size else 0.0))

    def rank(self) -> int:
        """Numerical rank (dense SVD, tolerance :meth:`rank_tolerance`)."""
        return int(np.sum(self.singular_values > self.rank_tolerance()))

    def null_space(self) -> np.ndarray:
        """Orthonormal basis (columns) of the self-stress space ``A f = 0``
        (one dense SVD per problem, kept; read-only)."""
        return self._null_space

    @cached_property
    def _null_space(self) -> np.ndarray:
        basis = null_space_basis(self.dense)
        basis.flags.writeable = False
        return basis

    def coordinates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The matrix as a coordinate list ``(rows, columns, values)`` (int64,
        int64, float64) in CSR order: the start of a larger LP built around
        the balance rows and compressed by :func:`compressed_arrays`."""
        a = self.matrix
        rows = np.repeat(np.arange(a.shape[0], dtype=np.int64), np.diff(a.indptr))
        return rows, a.indices.astype(np.int64), a.data

    def split(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Backbone vector ``[f_n | f_t...]`` -> full-length ``(f_n, f_t)``
        ordered like ``network.pairs`` (zero on contacts off the backbone):
        ``f_t`` (K,) along t in 2D, (K, 3) lab-frame vectors in 3D."""
        f = np.asarray(f, dtype=np.float64)
        fn = np.zeros(self.n_contacts_total)
        fn[self.contacts] = f[:self.k]
        if self.d == 2:
            ft = np.zeros(self.n_contacts_total)
            if self.frictional:
                ft[self.contacts] = f[self.k:]
            return fn, ft
        ft = np.zeros((self.n_contacts_total, 3))
        if self.frictional:
            comps = f[self.k:].reshape(2, self.k)
            ft[self.contacts] = comps[0][:, None] * self.tangents[:, 0] + comps[1][:, None] * self.tangents[:, 1]
        return fn, ft

    def gather(self, f_n: np.ndarray, f_t: np.ndarray | None = None) -> np.ndarray:
        """Full-length ``(f_n, f_t)`` -> backbone vector ``[f_n | f_t...]``.

        In 3D ``f_t`` is (K, 3) lab vectors and enters as its components
        ``f_t . t1, f_t . t2``: a part along n is not tangential and is
        dropped here (:func:`check_certificate` reports it)."""
        fn = np.asarray(f_n, dtype=np.float64)[self.contacts]
        if not self.frictional:
            return fn
        if self.d == 2:
            ft = np.zeros(self.k) if f_t is None else np.asarray(f_t, dtype=np.float64)[self.contacts]
            return np.concatenate([fn, ft])
        if f_t is None:
            return np.concatenate([fn, np.zeros(2 * self.k)])
        ft = np.asarray(f_t, dtype=np.float64).reshape(-1, 3)[self.contacts]
        comps = np.einsum("kc,kac->ak", ft, self.tangents)
        return np.concatenate([fn, comps.ravel()])


def null_space_basis(a: np.ndarray) -> np.ndarray:
    """Orthonormal null-space basis of a dense matrix by SVD; singular values
    below ``max(shape) * eps * sigma_max`` count as zero."""
    a = np.asarray(a, dtype=np.float64)
    if a.shape[0] == 0:
        return np.eye(a.shape[1])
    u, s, vt = scipy.linalg.svd(a, full_matrices=True)
    tol = max(a.shape) * np.finfo(np.float64).eps * (s[0] if s.size else 0.0)
    r = int(np.sum(s > tol))
    return np.ascontiguousarray(vt[r:].T)


def balance_problem(network: ContactNetwork, frictional: bool = True,
                    require_connected: bool = True) -> BalanceProblem:
    """Build the balance matrix of ``network``'s backbone.

    Raises :class:`BalanceError` for an empty backbone, a contact of zero
    length, or (when ``require_connected``) a backbone in several clusters.
    """
    contacts, disks = _backbone_indices(network)
    if require_connected:
        _check_connected(network, contacts, disks)
    k, nd = contacts.size, disks.size
    local = np.full(network.n, -1, dtype=np.int64)
    local[disks] = np.arange(nd)
    pi = local[network.pairs[contacts, 0]]
    pj = local[network.pairs[contacts, 1]]
    nrm = np.asarray(network.branch, dtype=np.float64)[contacts] / \
        np.asarray(network.distances, dtype=np.float64)[contacts, None]
    dim = nrm.shape[1]
    tng = tangent_basis(nrm)
    cols = np.arange(k)

    rows, cs, vals = [], [], []

    def put(r, c, v):
        rows.append(r), cs.append(c), vals.append(v)

    # normal force columns: +n on j, -n on i
    for comp in range(dim):
        put(comp * nd + pj, cols, nrm[:, comp])
        put(comp * nd + pi, cols, -nrm[:, comp])
    n_rows = dim * nd
    n_cols = k
    if frictional:
        n_t, n_tau = dim - 1, dim * (dim - 1) // 2
        for a in range(n_t):
            for comp in range(dim):
                put(comp * nd + pj, (1 + a) * k + cols, tng[:, a, comp])
                put(comp * nd + pi, (1 + a) * k + cols, -tng[:, a, comp])
        d = np.asarray(network.diameters, dtype=np.float64)
        ri = 0.5 * d[network.pairs[contacts, 0]]
        rj = 0.5 * d[network.pairs[contacts, 1]]
        lever = _cross_normal(nrm, tng)   # n x t_a: (k, 1, 1) ones in 2D, (k, 2, 3) in 3D
        for a in range(n_t):
            for comp in range(n_tau):
                put((dim + comp) * nd + pi, (1 + a) * k + cols, -ri * lever[:, a, comp])
                put((dim + comp) * nd + pj, (1 + a) * k + cols, -rj * lever[:, a, comp])
        n_rows, n_cols = (dim + n_tau) * nd, dim * k
    data, indices, indptr = compressed_arrays(np.concatenate(rows).astype(np.int64), np.concatenate(cs).astype(np.int64),
                                        np.concatenate(vals).astype(np.float64), n_rows)
    mat = scipy.sparse.csr_matrix((data, indices, indptr), shape=(n_rows, n_cols))
    mat.has_sorted_indices = True
    mat.has_canonical_format = True
    return BalanceProblem(contacts, disks, nrm, mat, frictional, len(network.pairs))


@njit(cache=True)
def compressed_arrays(rows, cols, vals, n_rows):
    """Canonical CSR arrays (data, indices, indptr) of a coordinate list:
    column indices sorted within each row, duplicates summed, explicit
    zeros kept; what ``scipy.sparse.csr_matrix((vals, (rows, cols)))``
    makes, without its Python-level set-up (0.1 ms of an N = 6
    ``balance_problem``, called two or three times per mu_min).  With rows
    and columns swapped (``n_rows`` the number of columns) they are the CSC
    arrays of the same matrix."""
    indptr = np.zeros(n_rows + 1, dtype=np.int64)
    for r in rows:
        indptr[r + 1] += 1
    for r in range(n_rows):
        indptr[r + 1] += indptr[r]
    fill = indptr[:-1].copy()
    idx = np.empty(rows.shape[0], dtype=np.int64)
    dat = np.empty(rows.shape[0], dtype=np.float64)
    for e in range(rows.shape[0]):
        q = fill[rows[e]]
        idx[q] = cols[e]
        dat[q] = vals[e]
        fill[rows[e]] += 1
    out_ptr = np.zeros(n_rows + 1, dtype=np.int64)
    n = 0
    for r in range(n_rows):
        a, b = indptr[r], indptr[r + 1]
        # insertion sort of the row by column (rows hold a few entries per contact)
        for q in range(a + 1, b):
            c, v = idx[q], dat[q]
            w = q - 1
            while w >= a and idx[w] > c:
                idx[w + 1], dat[w + 1] = idx[w], dat[w]
                w -= 1
            idx[w + 1], dat[w + 1] = c, v
        for q in range(a, b):
            if n > out_ptr[r] and idx[n - 1] == idx[q]:
                dat[n - 1] += dat[q]
            else:
                idx[n], dat[n] = idx[q], dat[q]
                n += 1
        out_ptr[r + 1] = n
    return dat[:n].copy(), idx[:n].astype(np.int32), out_ptr.astype(np.int32)


# --------------------------------------------------------------------------
# certificates
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Certificate:
    """What a set of contact forces proves about a network.

    ``residual``: max |net force or torque| over backbone disks, plus any
    force on a contact off the backbone, relative to ``max f_n``.
    ``min_fn``: smallest normal force relative to ``max f_n`` (negative means
    an attractive force).  ``max_ratio``: max |f_t| / f_n over loaded
    contacts (``inf`` if a contact has tangential but no normal force).
    """

    residual: float
    min_fn: float
    max_ratio: float
    max_fn: float
    n_unloaded: int

    def proves(self, mu: float, residual_tol: float = 1e-8, fn_tol: float = 1e-12) -> bool:
        """Whether these forces show the network is stable at friction ``mu``."""
        return (self.max_fn > 0.0 and self.residual <= residual_tol
                and self.min_fn >= -fn_tol and self.max_ratio <= mu)


def tangential_magnitude(f_t: np.ndarray) -> np.ndarray:
    """|f_t| per contact: the absolute value of a scalar (k,) tangential force
    (2D), the Euclidean norm of a vector (k, c) one (3D: lab vectors, c = 3,
    or basis components, c = 2)."""
    ft = np.asarray(f_t, dtype=np.float64)
    if ft.ndim == 1:
        return np.abs(ft)
    return np.sqrt(np.einsum("kc,kc->k", ft, ft))


def unloaded_mask(f_n: np.ndarray, f_t: np.ndarray, zero_tol: float) -> np.ndarray:
    """Contacts whose |f_n| and |f_t| are both below ``zero_tol * max f_n``:
    they carry no force and impose no friction requirement.  ``f_t`` is (k,)
    or (k, c) (see :func:`tangential_magnitude`)."""
    fn = np.asarray(f_n, dtype=np.float64)
    scale = max(float(np.max(fn, initial=0.0)), 0.0)
    return (np.abs(fn) <= zero_tol * scale) & (tangential_magnitude(f_t) <= zero_tol * scale)


def friction_ratio(f_n: np.ndarray, f_t: np.ndarray, zero_tol: float = 0.0) -> float:
    """max |f_t| / f_n over loaded contacts (see :func:`unloaded_mask`);
    ``inf`` if a loaded contact has f_n <= 0; 0 if no contact is loaded.
    |f_t| is the Euclidean norm of a vector f_t (k, c): the Coulomb cone
    |f_t| <= mu f_n of spheres is a second-order cone, not a box."""
    fn = np.asarray(f_n, dtype=np.float64)
    loaded = ~unloaded_mask(fn, f_t, zero_tol)
    if not loaded.any():
        return 0.0
    fn, ft = fn[loaded], tangential_magnitude(f_t)[loaded]
    if np.any(fn <= 0.0):
        return float("inf")
    return float(np.max(ft / fn))


def check_certificate(network: ContactNetwork, f_n: np.ndarray, f_t: np.ndarray,
                      zero_tol: float = 0.0, problem: BalanceProblem | None = None) -> Certificate:
    """Recompute, from the forces alone, what they prove (nothing is trusted).

    ``f_n``/``f_t`` are full-length (ordered like ``network.pairs``): ``f_t``
    (K,) along t in 2D, (K, 3) lab-frame vectors in 3D.  The balance matrix
    is built from the network's geometry by :func:`balance_problem`, or is
    ``problem``, the frictional balance problem of this network that the
    caller built with that same function (an estimator that solved on it:
    the same matrix, not built twice).  In 3D a part of ``f_t`` along the
    contact normal is not a tangential force; its size counts toward the
    residual (the matrix sees only the tangent-plane components).
    """
    d = network.d
    fn = np.asarray(f_n, dtype=np.float64).reshape(-1)
    ft = np.asarray(f_t, dtype=np.float64)
    ft = ft.reshape(-1) if d == 2 else ft
    want = (len(network.pairs),) if d == 2 else (len(network.pairs), 3)
    if fn.shape != (len(network.pairs),) or ft.shape != want:
        raise ValueError(f"forces must have one entry per contact ({len(network.pairs)}): f_n (K,), "
                         f"f_t {want} in {d}D; got f_n {fn.shape}, f_t {ft.shape}")
    if problem is None:
        prob = balance_problem(network, frictional=True, require_connected=False)
    elif not problem.frictional or problem.n_contacts_total != len(network.pairs):
        raise ValueError("problem: the frictional balance problem of this network is needed "
                         f"(got frictional={problem.frictional} over {problem.n_contacts_total} contacts, "
                         f"the network has {len(network.pairs)})")
    else:
        prob = problem
    fmax = float(np.max(fn[prob.contacts], initial=0.0))
    if not fmax > 0.0:
        return Certificate(float("inf"), float("-inf"), float("inf"), fmax, 0)
    net = prob.matrix @ prob.gather(fn, ft)
    off = np.ones(len(fn), dtype=bool)
    off[prob.contacts] = False
    off_force = max(float(np.max(np.abs(fn[off]), initial=0.0)), float(np.max(np.abs(ft[off]), initial=0.0)))
    worst = max(float(np.max(np.abs(net), initial=0.0)), off_force)
    bfn, bft = fn[prob.contacts], ft[prob.contacts]
    if d == 3:
        worst = max(worst, float(np.max(np.abs(np.einsum("kc,kc->k", bft, prob.normals)), initial=0.0)))
    return Certificate(residual=worst / fmax,
                       min_fn=float(np.min(bfn)) / fmax,
                       max_ratio=friction_ratio(bfn, bft, zero_tol),
                       max_fn=fmax,
                       n_unloaded=int(unloaded_mask(bfn, bft, zero_tol).sum()))


def repair_certificate(prob: BalanceProblem, f: np.ndarray, zero_force: float,
                       drop_negative_below: float = 1e-6, rounds: int = 4,
                       tangential: bool = True) -> np.ndarray:
    """Exactly balancing forces near an approximate solution ``f = [f_n | f_t...]``
    (backbone order, ``prob`` frictional), for estimators whose forces carry
    solver or search noise.

    Contacts with ``|f_n| <= zero_force * max f_n`` and ``|f_t| <=
    drop_negative_below * max f_n`` are unloaded (all components set to 0;
    |f_t| is the Euclidean norm of the d - 1 tangential components), and the
    balance residual is removed by the least-norm correction over the loaded
    contacts (sparse LSQR to machine precision; the correction is of the
    order of the residual).  A contact the correction leaves with ``f_n < 0``
    and a force below ``drop_negative_below * max f_n`` is unloaded too and
    the correction redone, at most ``rounds`` times.  Larger negative normal
    forces are kept as they are, for :func:`check_certificate` to report (the
    forces then prove nothing).  ``tangential=False``: f_t is set to 0 and
    only the f_n columns are corrected (a frictionless certificate).
    """
    k, n_t = prob.k, prob.d - 1
    fn = f[:k].copy()
    ft = f[k:].copy().reshape(n_t, k)      # one row per tangential component
    if not tangential:
        ft[:] = 0.0
    scale = float(np.max(fn, initial=0.0))
    if not scale > 0.0:
        return np.concatenate([fn, ft.ravel()])

    def magnitude(components):
        return np.abs(components[0]) if n_t == 1 else np.hypot(components[0], components[1])

    off = (np.abs(fn) <= zero_force * scale) & (magnitude(ft) <= drop_negative_below * scale)
    a = prob.matrix.tocsc()
    for _ in range(rounds):
        fn[off] = 0.0
        ft[:, off] = 0.0
        on = np.flatnonzero(~off)
        cols = np.concatenate([on] + [(1 + c) * k + on for c in range(n_t)]) if tangential else on
        sub = a[:, cols]
        x = np.concatenate([fn[on]] + [ft[c, on] for c in range(n_t)]) if tangential else fn[on]
        r = sub @ x
        if np.any(r != 0.0):
            x = x + scipy.sparse.linalg.lsqr(sub, -r, atol=1e-16, btol=1e-16, conlim=1e12,
                                             iter_lim=20 * sub.shape[1])[0]
        fn[on] = x[:on.size]
        if tangential:
            for c in range(n_t):
                ft[c, on] = x[(1 + c) * on.size:(2 + c) * on.size]
        drop = (fn < 0.0) & (np.maximum(-fn, magnitude(ft)) <= drop_negative_below * scale) & ~off
        if not drop.any():
            break
        off |= drop
    return np.concatenate([fn, ft.ravel()])
