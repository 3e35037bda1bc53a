"""Force and torque balance of a contact network's backbone.

Conventions
-----------
* Only the backbone enters: disks with ``network.alive`` (non-rattlers) and
  contacts with ``network.backbone`` (both disks alive).  ``contacts`` are
  indices into ``network.pairs``; ``disks`` are indices into the disks.
* Contact c joins disks i < j with the unit normal ``n = r_ij / |r_ij|`` from
  i to j (``r_ij`` is the branch vector of :class:`ContactNetwork`, image
  shift included) and the tangent ``t = (-n_y, n_x)`` (n rotated by +90 deg).
* Unknowns, per contact, are ``f_n`` and ``f_t``; the force *on j* is
  ``f_n n + f_t t`` and the force on i is its opposite, so ``f_n > 0`` is
  repulsive.  The column order is ``[f_n (k) | f_t (k)]``.
* Torque (z component) about each disk's centre.  The contact point lies at
  ``+(d_i/2) n`` from i and at ``-(d_j/2) n`` from j, so with the 2D cross
  product ``a x b = a_x b_y - a_y b_x`` and ``n x t = 1``::

      tau_j = (-(d_j/2) n) x ( f_n n + f_t t) = -(d_j/2) f_t
      tau_i = (+(d_i/2) n) x (-f_n n - f_t t) = -(d_i/2) f_t

  both disks of a pair receive ``-(d/2) f_t`` with their own diameter d.  The
  lever arm is the radius (not the overlap-corrected distance to the
  contact point): the difference is of the order of the overlap, 1e-8 at
  jamming onset, and the torque rows of a disk are all scaled by its own
  radius, so feasibility does not depend on this choice.
* Row order: ``[F_x of every backbone disk | F_y | torque]``; a frictionless
  problem (``frictional=False``) has only the two force blocks and only the
  ``f_n`` columns.
* In a periodic cell the force rows of all disks sum to zero identically
  (every contact is an action-reaction pair), so the rank is at most
  ``rows - 2``.

The matrix is stored as a :class:`scipy.sparse.csr_matrix` (4 non-zeros per
contact column in the force rows, 2 in the torque rows), so N = 1024 costs
kilobytes.  :meth:`BalanceProblem.rank` and :meth:`BalanceProblem.null_space`
use a dense SVD and are meant for analysis and for the Monte Carlo
estimator's null-space basis; their rank tolerance is stated there.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.csgraph
import scipy.sparse.linalg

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
    graph = scipy.sparse.coo_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(disks.size,) * 2)
    n_comp, _ = scipy.sparse.csgraph.connected_components(graph, directed=False)
    if n_comp > 1:
        raise BalanceError(
            f"the backbone is disconnected: {n_comp} clusters among {disks.size} non-rattlers; "
            "mu_min with a single force normalisation is only defined for a connected backbone")


@dataclass(frozen=True)
class BalanceProblem:
    """The linear map from contact forces to net force/torque on each disk.

    ``matrix @ np.concatenate([f_n, f_t])`` gives ``[F_x | F_y | tau]`` of the
    backbone disks (``[F_x | F_y]`` and only ``f_n`` when not frictional).
    """

    contacts: np.ndarray   # (k,) indices into network.pairs
    disks: np.ndarray      # (n',) indices of non-rattlers, the row blocks' order
    normals: np.ndarray    # (k, 2) unit normals i -> j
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
        """Orthonormal basis (columns) of the self-stress space ``A f = 0``."""
        return null_space_basis(self.dense)

    def split(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Backbone vector ``[f_n | f_t]`` -> full-length ``(f_n, f_t)`` ordered
        like ``network.pairs`` (zero on contacts off the backbone)."""
        f = np.asarray(f, dtype=np.float64)
        fn = np.zeros(self.n_contacts_total)
        ft = np.zeros(self.n_contacts_total)
        fn[self.contacts] = f[:self.k]
        if self.frictional:
            ft[self.contacts] = f[self.k:]
        return fn, ft

    def gather(self, f_n: np.ndarray, f_t: np.ndarray | None = None) -> np.ndarray:
        """Full-length ``(f_n, f_t)`` -> backbone vector ``[f_n | f_t]``."""
        fn = np.asarray(f_n, dtype=np.float64)[self.contacts]
        if not self.frictional:
            return fn
        ft = np.zeros(self.k) if f_t is None else np.asarray(f_t, dtype=np.float64)[self.contacts]
        return np.concatenate([fn, ft])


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
    tng = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
    cols = np.arange(k)

    rows, cs, vals = [], [], []

    def put(r, c, v):
        rows.append(r), cs.append(c), vals.append(v)

    # normal force columns: +n on j, -n on i
    for comp in (0, 1):
        put(comp * nd + pj, cols, nrm[:, comp])
        put(comp * nd + pi, cols, -nrm[:, comp])
    n_rows = 2 * nd
    n_cols = k
    if frictional:
        for comp in (0, 1):
            put(comp * nd + pj, k + cols, tng[:, comp])
            put(comp * nd + pi, k + cols, -tng[:, comp])
        d = np.asarray(network.diameters, dtype=np.float64)
        put(2 * nd + pi, k + cols, -0.5 * d[network.pairs[contacts, 0]])
        put(2 * nd + pj, k + cols, -0.5 * d[network.pairs[contacts, 1]])
        n_rows, n_cols = 3 * nd, 2 * k
    mat = scipy.sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cs))), shape=(n_rows, n_cols))
    return BalanceProblem(contacts, disks, nrm, mat, frictional, len(network.pairs))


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


def unloaded_mask(f_n: np.ndarray, f_t: np.ndarray, zero_tol: float) -> np.ndarray:
    """Contacts whose |f_n| and |f_t| are both below ``zero_tol * max f_n``:
    they carry no force and impose no friction requirement."""
    fn, ft = np.asarray(f_n, dtype=np.float64), np.asarray(f_t, dtype=np.float64)
    scale = max(float(np.max(fn, initial=0.0)), 0.0)
    return (np.abs(fn) <= zero_tol * scale) & (np.abs(ft) <= zero_tol * scale)


def friction_ratio(f_n: np.ndarray, f_t: np.ndarray, zero_tol: float = 0.0) -> float:
    """max |f_t| / f_n over loaded contacts (see :func:`unloaded_mask`);
    ``inf`` if a loaded contact has f_n <= 0; 0 if no contact is loaded."""
    fn, ft = np.asarray(f_n, dtype=np.float64), np.asarray(f_t, dtype=np.float64)
    loaded = ~unloaded_mask(fn, ft, zero_tol)
    if not loaded.any():
        return 0.0
    fn, ft = fn[loaded], np.abs(ft[loaded])
    if np.any(fn <= 0.0):
        return float("inf")
    return float(np.max(ft / fn))


def check_certificate(network: ContactNetwork, f_n: np.ndarray, f_t: np.ndarray,
                      zero_tol: float = 0.0) -> Certificate:
    """Recompute, from the forces alone, what they prove (nothing is trusted).

    ``f_n``/``f_t`` are full-length (ordered like ``network.pairs``).  The
    balance matrix is rebuilt from the network's geometry.
    """
    fn = np.asarray(f_n, dtype=np.float64).reshape(-1)
    ft = np.asarray(f_t, dtype=np.float64).reshape(-1)
    if fn.shape != (len(network.pairs),) or ft.shape != fn.shape:
        raise ValueError(f"forces must have one entry per contact ({len(network.pairs)}), "
                         f"got f_n {fn.shape}, f_t {ft.shape}")
    prob = balance_problem(network, frictional=True, require_connected=False)
    fmax = float(np.max(fn[prob.contacts], initial=0.0))
    if not fmax > 0.0:
        return Certificate(float("inf"), float("-inf"), float("inf"), fmax, 0)
    net = prob.matrix @ prob.gather(fn, ft)
    off = np.ones(len(fn), dtype=bool)
    off[prob.contacts] = False
    off_force = max(float(np.max(np.abs(fn[off]), initial=0.0)), float(np.max(np.abs(ft[off]), initial=0.0)))
    residual = max(float(np.max(np.abs(net), initial=0.0)), off_force) / fmax
    bfn, bft = fn[prob.contacts], ft[prob.contacts]
    return Certificate(residual=residual,
                       min_fn=float(np.min(bfn)) / fmax,
                       max_ratio=friction_ratio(bfn, bft, zero_tol),
                       max_fn=fmax,
                       n_unloaded=int(unloaded_mask(bfn, bft, zero_tol).sum()))


def repair_certificate(prob: BalanceProblem, f: np.ndarray, zero_force: float,
                       drop_negative_below: float = 1e-6, rounds: int = 4,
                       tangential: bool = True) -> np.ndarray:
    """Exactly balancing forces near an approximate solution ``f = [f_n | f_t]``
    (backbone order), for estimators whose forces carry solver or search noise.

    Contacts with ``|f_n| <= zero_force * max f_n`` and ``|f_t| <=
    drop_negative_below * max f_n`` are unloaded (both components set to 0),
    and the balance residual is removed by the least-norm correction over
    the loaded contacts (sparse LSQR to machine precision; the correction is
    of the order of the residual).  A contact the correction leaves with
    ``f_n < 0`` and a force below ``drop_negative_below * max f_n`` is
    unloaded too and the correction redone, at most ``rounds`` times.  Larger
    negative normal forces are kept as they are, for :func:`check_certificate`
    to report (the forces then prove nothing).  ``tangential=False``: f_t is
    set to 0 and only the f_n columns are corrected (a frictionless
    certificate).
    """
    k = prob.k
    fn, ft = f[:k].copy(), f[k:].copy()
    if not tangential:
        ft[:] = 0.0
    scale = float(np.max(fn, initial=0.0))
    if not scale > 0.0:
        return np.concatenate([fn, ft])
    off = (np.abs(fn) <= zero_force * scale) & (np.abs(ft) <= drop_negative_below * scale)
    a = prob.matrix.tocsc()
    for _ in range(rounds):
        fn[off] = 0.0
        ft[off] = 0.0
        on = np.flatnonzero(~off)
        cols = np.concatenate([on, k + on]) if tangential else on
        sub = a[:, cols]
        x = np.concatenate([fn[on], ft[on]]) if tangential else fn[on]
        r = sub @ x
        if np.any(r != 0.0):
            x = x + scipy.sparse.linalg.lsqr(sub, -r, atol=1e-16, btol=1e-16, conlim=1e12,
                                             iter_lim=20 * sub.shape[1])[0]
        fn[on] = x[:on.size]
        if tangential:
            ft[on] = x[on.size:]
        drop = (fn < 0.0) & (np.maximum(-fn, np.abs(ft)) <= drop_negative_below * scale) & ~off
        if not drop.any():
            break
        off |= drop
    return np.concatenate([fn, ft])
