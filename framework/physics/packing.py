"""Packings, contact networks and their invariants in a periodic cell, in d = 2 or 3.

Dimension is a property of the scene, read from the arrays, never a switch:
``positions`` (N, d), ``box`` (d,) with d = 2 (disks in a rectangle) or
d = 3 (spheres in a box); every function below takes its d from them.  The
counting behind the numbers here is derived in docs/dimension.md.

Conventions (see docs/architecture.md):

* ``positions`` has shape (N, d), ``diameters`` (N,), ``box`` (d,) =
  (Lx, Ly[, Lz]).
* Orientations (``Packing.angles``): in 2D one angle per disk, (N,), in
  radians about z.  In 3D a rotation vector per sphere, (N, 3): axis times
  angle (radians), the rotation taking the sphere's reference frame to its
  present one (``scipy.spatial.transform.Rotation.from_rotvec`` reads it; a
  minimizer composes increments as rotations, ``R(a) R(b)``, not by adding
  vectors).  A law without rotations stores ``None``.  Spheres and disks are
  isotropic, so the orientation enters no observable: it is kept for
  restarting a relaxation and for viewers.
* A contact is a pair ``i < j`` with an image ``shift`` (d integers in
  {-1, 0, 1}): the branch vector is ``r_ij = minimum_image(x_j - x_i) +
  shift * box``.  In a cell with every side >= 2 max(s_ij) only the zero
  shift can touch; smaller cells (N = 4) may hold the same pair in contact
  through two images, and those are two contacts.  All 3^d shifts are tried
  then (:func:`image_shifts`).
* Contacts are pairs with ``r_ij < s_ij = (d_i + d_j) / 2`` in the stored
  (relaxed) state, exactly as in the paper.
* Tangential history of a frictional law (``Packing.history``): ``pairs``
  (k, 2), ``shifts`` (k, d) and ``u_t``, the accumulated tangential
  displacement of j's contact point relative to i's: in 2D a scalar per
  contact, (k,), along t = (-n_y, n_x); in 3D a vector per contact, (k, 3),
  in the lab frame, lying in the contact's tangent plane (normal to
  n = r_ij / |r_ij|).  Per-contact
  forces (``Packing.contact_forces``) follow the same rule: ``f_t`` (k,)
  along t in 2D, (k, 3) lab-frame vector in the tangent plane in 3D, the
  force on j; ``f_n`` (k,) >= 0 repulsive in both.
* Rattlers are removed iteratively: a particle with fewer than
  ``min_contacts`` contacts among the remaining ones is removed, until none
  is left.  The thresholds (:func:`rattler_threshold`): d + 1 frictionless
  (normal forces pass through the centre, and hold a particle in every
  direction only if its normals positively span R^d, which takes d + 1 of
  them), 2 frictional in both dimensions (one
  contact force cannot vanish inside its cone unless it is zero; two
  opposite forces along the chord of the two contact points balance force
  and torque, and lie inside both cones once mu exceeds the chord's angle to
  the normals).  In 3D a sphere with two contacts still spins freely about
  that chord (:attr:`ContactNetwork.free_spins`): it is balanced, not rigid.
* Isostatic count, periodic cell: N_c^0 = d N' - (d - 1) (2N' - 1 in 2D,
  3N' - 2 in 3D): d N' force equations, of which the d sums over all
  particles vanish identically (the global translations are zero modes), so
  their rank is at most d N' - d, and a non-zero self-stress needs one
  unknown more.  Saddle order m = N_c^0 - N_c, z = 2 N_c / N'.
* Frictional isostatic count (the large-mu limit), periodic cell: d unknowns
  per contact (1 normal, d - 1 tangential), d + d(d - 1)/2 equations per
  particle (force and torque), rank at most (d(d + 1)/2) N' - d - s (s: free
  spins, 0 in 2D), so N_c^f = ceil(((d(d + 1)/2) N' - d + 1 - s) / d):
  ceil((3N' - 1)/2) in 2D, ceil((6N' - 2 - s)/3) in 3D.  With z = 2 N_c / N'
  that is z -> d + 1 with the periodic correction -2 (d - 1) / (d N'):
  3 - 1/N' in 2D, 4 - 4/(3 N') in 3D, before rounding up.  m_max = N_c^0 -
  N_c^f = floor((N' - 1)/2) in 2D and N' - 2 in 3D (s = 0).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

DIMENSIONS = (2, 3)


def image_shifts(d: int) -> np.ndarray:
    """The 3^d periodic image shifts in {-1, 0, 1}^d, (3^d, d) int64, in
    lexicographic order (the zero shift is row (3^d - 1) / 2)."""
    check_dimension(d)
    return np.array(list(itertools.product((-1, 0, 1), repeat=d)), dtype=np.int64)


def check_dimension(d) -> int:
    """``d`` as an int, or ``ValueError`` unless it is 2 or 3."""
    if int(d) != d or int(d) not in DIMENSIONS:
        raise ValueError(f"the dimension must be 2 or 3, got d = {d!r}")
    return int(d)


SHIFTS = image_shifts(2)   # the nine 2D shifts, kept for 2D callers


def bidisperse_diameters(n: int, ratio: float = 1.4) -> np.ndarray:
    """50/50 bidisperse diameters: the first N/2 particles have diameter 1, the rest ``ratio``."""
    if n < 2 or n % 2:
        raise ValueError(f"a 50/50 bidisperse mixture needs an even N >= 2, got N = {n}")
    d = np.ones(n, dtype=np.float64)
    d[n // 2:] = ratio
    return d


def packing_fraction(diameters: np.ndarray, box: np.ndarray) -> float:
    """Covered fraction of the cell: pi/4 sum d_i^2 / (Lx Ly) in 2D,
    pi/6 sum d_i^3 / (Lx Ly Lz) in 3D (d from the length of ``box``)."""
    box = np.asarray(box)
    d = check_dimension(box.size)
    if d == 2:
        return float(np.pi * np.sum(np.asarray(diameters) ** 2) / 4.0 / np.prod(box))
    return float(np.pi * np.sum(np.asarray(diameters) ** 3) / 6.0 / np.prod(box))


def box_for_fraction(diameters: np.ndarray, phi: float, d: int = 2) -> np.ndarray:
    """Square (2D) or cubic (3D) cell side at which the particles fill fraction ``phi``."""
    if check_dimension(d) == 2:
        side = np.sqrt(np.pi * np.sum(np.asarray(diameters) ** 2) / 4.0 / phi)
        return np.array([side, side], dtype=np.float64)
    side = np.cbrt(np.pi * np.sum(np.asarray(diameters) ** 3) / 6.0 / phi)
    return np.array([side, side, side], dtype=np.float64)


def rattler_threshold(d: int, frictional: bool) -> int:
    """Contacts a particle needs to bear force: d + 1 frictionless, 2 frictional
    (the reasons are in the module docstring and docs/dimension.md)."""
    d = check_dimension(d)
    return 2 if frictional else d + 1


def isostatic_contacts(n_prime: int, d: int = 2) -> int:
    """N_c^0 = d N' - (d - 1) of a periodic cell; 0 for an empty backbone."""
    d = check_dimension(d)
    return d * int(n_prime) - (d - 1) if n_prime else 0


def frictional_isostatic_contacts(n_prime: int, d: int = 2, free_spins: int = 0) -> int:
    """N_c^f = ceil(((d(d + 1)/2) N' - d + 1 - s) / d): the fewest contacts
    that carry a self-stress with friction in a periodic cell (``free_spins``
    s: spheres with two contacts, 3D only); 0 for an empty backbone."""
    d = check_dimension(d)
    if not n_prime:
        return 0
    rank = (d * (d + 1) // 2) * int(n_prime) - d - int(free_spins)
    return -(-(rank + 1) // d)


def max_saddle_order(n_prime: int, d: int = 2, free_spins: int = 0) -> int:
    """m_max = N_c^0 - N_c^f: floor((N' - 1)/2) in 2D, N' - 2 in 3D (no free spins)."""
    return isostatic_contacts(n_prime, d) - frictional_isostatic_contacts(n_prime, d, free_spins)


def minimum_image(dr: np.ndarray, box: np.ndarray) -> np.ndarray:
    box = np.asarray(box, dtype=np.float64)
    return dr - box * np.round(dr / box)


def wrap(positions: np.ndarray, box: np.ndarray) -> np.ndarray:
    return np.mod(positions, box)


@dataclass(frozen=True)
class Packing:
    """A relaxed configuration and what the relaxation reported (d = 2 or 3,
    from ``positions``; shapes in the module docstring)."""

    positions: np.ndarray
    diameters: np.ndarray
    box: np.ndarray
    energy: float = float("nan")
    pressure: float = float("nan")
    mu: float = 0.0
    angles: np.ndarray | None = None
    # tangential history of a frictional law: pairs (k, 2), shifts (k, d), u_t (k,) in 2D, (k, 3) in 3D
    history: dict | None = None
    # per-contact forces, stored only when asked for: pairs, shifts, f_n, f_t, sliding (f_t as u_t)
    contact_forces: dict | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        pos = np.ascontiguousarray(self.positions, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] not in DIMENSIONS:
            raise ValueError(f"positions must have shape (N, 2) or (N, 3), got {pos.shape}")
        d = pos.shape[1]
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "diameters", np.ascontiguousarray(self.diameters, dtype=np.float64))
        object.__setattr__(self, "box", np.ascontiguousarray(np.broadcast_to(self.box, (d,)), dtype=np.float64))
        if self.diameters.shape != (pos.shape[0],):
            raise ValueError("diameters must have one entry per particle")
        if self.angles is not None:
            angles = np.asarray(self.angles)
            want = (pos.shape[0],) if d == 2 else (pos.shape[0], 3)
            if angles.shape != want:
                raise ValueError(f"angles must have shape {want} in {d}D (2D: one angle per disk; "
                                 f"3D: a rotation vector per sphere), got {angles.shape}")
        for name, tangential in (("history", "u_t"), ("contact_forces", "f_t")):
            _check_contact_arrays(getattr(self, name), name, tangential, d)

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    @property
    def d(self) -> int:
        """The dimension, 2 or 3 (the width of ``positions``)."""
        return self.positions.shape[1]

    @property
    def phi(self) -> float:
        return packing_fraction(self.diameters, self.box)

    def with_(self, **changes) -> "Packing":
        return replace(self, **changes)


def _check_contact_arrays(arrays: dict | None, name: str, tangential: str, d: int) -> None:
    """Per-contact arrays agree with d: ``shifts`` (k, d), the tangential
    entry (k,) in 2D or (k, 3) in 3D (empty arrays of any shape pass)."""
    if arrays is None:
        return
    for key, want in (("shifts", (d,)), (tangential, () if d == 2 else (3,))):
        a = arrays.get(key)
        if a is None or np.size(a) == 0:
            continue
        if np.shape(a)[1:] != want:
            raise ValueError(f"{name}[{key!r}] must have shape (k{''.join(', ' + str(w) for w in want)}) "
                             f"in {d}D, got {np.shape(a)}")


def row_norms(b: np.ndarray) -> np.ndarray:
    """|b| of each row of a (k, d) array (np.hypot in 2D, as it always was)."""
    if b.shape[1] == 2:
        return np.hypot(b[:, 0], b[:, 1])
    return np.sqrt(np.einsum("kc,kc->k", b, b))


def _no_contacts(d: int) -> tuple:
    """The empty result of :func:`find_contacts` in d dimensions."""
    return (np.zeros((0, 2), dtype=np.int64), np.zeros((0, d), dtype=np.int64), np.zeros((0, d)), np.zeros(0))


def find_contacts(positions: np.ndarray, diameters: np.ndarray, box: np.ndarray):
    """All overlapping pairs (r_ij < s_ij), over every periodic image.

    Returns ``pairs`` (k, 2), ``shifts`` (k, d), ``branch`` vectors (k, d)
    from i to j, and ``distances`` (k,), sorted by (i, j, shift).
    """
    positions = np.asarray(positions, dtype=np.float64)
    diameters = np.asarray(diameters, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    n, d = positions.shape
    if box.shape != (d,):
        raise ValueError(f"box must have shape ({d},) for positions {positions.shape}, got {box.shape}")
    if np.min(box) <= np.max(diameters):
        raise ValueError("the cell is smaller than a particle: it would touch its own image")
    if n < 2:
        return _no_contacts(d)
    shifts_all = image_shifts(d)
    top = np.sort(diameters)[-2:]
    if np.min(box) >= 2.0 * (0.5 * (top[0] + top[1])):   # the largest contact distance s_ij
        centre = len(shifts_all) // 2
        shifts_used = shifts_all[centre:centre + 1]  # only the minimum image can touch
    else:
        shifts_used = shifts_all
    if d == 2:
        # the numba loop lives in its own module, so that importing this one
        # (every command of the CLI does) does not import numba
        from framework.physics.contact_loop import contacts_2d
        return contacts_2d(positions, diameters, box, shifts_used)
    i, j = np.triu_indices(n, k=1)
    dr = minimum_image(positions[j] - positions[i], box)
    s = 0.5 * (diameters[i] + diameters[j])
    out_p, out_s, out_b, out_d = [], [], [], []
    for sh in shifts_used:
        b = dr + sh * box
        dist = row_norms(b)
        hit = dist < s
        if np.any(hit):
            out_p.append(np.stack([i[hit], j[hit]], axis=1))
            out_s.append(np.broadcast_to(sh, (int(hit.sum()), d)))
            out_b.append(b[hit])
            out_d.append(dist[hit])
    if not out_p:
        return _no_contacts(d)
    pairs = np.concatenate(out_p).astype(np.int64)
    shifts = np.concatenate(out_s).astype(np.int64)
    branch = np.concatenate(out_b)
    dist = np.concatenate(out_d)
    order = np.lexsort(tuple(shifts[:, c] for c in reversed(range(d))) + (pairs[:, 1], pairs[:, 0]))
    return pairs[order], shifts[order], branch[order], dist[order]


def backbone_mask(n: int, pairs: np.ndarray, min_contacts: int) -> np.ndarray:
    """Non-rattler mask by iterative removal of disks with < ``min_contacts`` contacts."""
    alive = np.ones(n, dtype=bool)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    while True:
        live = alive[pairs[:, 0]] & alive[pairs[:, 1]]
        counts = np.bincount(pairs[live].ravel(), minlength=n)
        drop = alive & (counts < min_contacts)
        if not drop.any():
            return alive
        alive &= ~drop


@dataclass(frozen=True)
class ContactNetwork:
    """Contacts of a packing and its force-bearing backbone (d = 2 or 3)."""

    positions: np.ndarray    # (N, d)
    diameters: np.ndarray    # (N,)
    box: np.ndarray          # (d,)
    pairs: np.ndarray        # all contacts (k, 2)
    shifts: np.ndarray       # (k, d)
    branch: np.ndarray       # (k, d) vectors from i to j
    distances: np.ndarray    # (k,)
    alive: np.ndarray        # (N,) bool, non-rattlers
    min_contacts: int

    @classmethod
    def from_packing(cls, packing: Packing, min_contacts: int | None = None) -> "ContactNetwork":
        """Contacts of ``packing`` and its backbone with rattler threshold
        ``min_contacts`` (default: the frictionless d + 1, 3 in 2D)."""
        if min_contacts is None:
            min_contacts = rattler_threshold(packing.d, frictional=False)
        pairs, shifts, branch, dist = find_contacts(packing.positions, packing.diameters, packing.box)
        alive = backbone_mask(packing.n, pairs, min_contacts)
        return cls(packing.positions, packing.diameters, packing.box, pairs, shifts, branch,
                   dist, alive, min_contacts)

    @cached_property
    def backbone(self) -> np.ndarray:
        """Boolean mask over contacts: both particles are non-rattlers."""
        if len(self.pairs) == 0:
            return np.zeros(0, dtype=bool)
        return self.alive[self.pairs[:, 0]] & self.alive[self.pairs[:, 1]]

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    @property
    def d(self) -> int:
        """The dimension, 2 or 3."""
        return self.positions.shape[1]

    @property
    def n_prime(self) -> int:
        """N': particles left after iterative rattler removal."""
        return int(self.alive.sum())

    @property
    def n_contacts(self) -> int:
        """N_c: contacts among non-rattlers."""
        return int(self.backbone.sum())

    @property
    def isostatic_contacts(self) -> int:
        """N_c^0 = d N' - (d - 1) (periodic cell: 2N' - 1 in 2D, 3N' - 2 in 3D); 0 for an empty backbone."""
        return isostatic_contacts(self.n_prime, self.d)

    @cached_property
    def backbone_degree(self) -> np.ndarray:
        """(N,) number of backbone contacts of each particle (0 for rattlers)."""
        return np.bincount(self.pairs[self.backbone].ravel(), minlength=self.n).astype(np.int64)

    @property
    def free_spins(self) -> int:
        """Backbone spheres with exactly two contacts, in 3D: each spins freely
        about the chord through its two contact points (one torque equation
        holds identically), so it lowers the rank of the frictional balance
        system by one.  0 in 2D, where a disk's single torque equation
        involves both contacts."""
        if self.d == 2:
            return 0
        return int(np.sum(self.alive & (self.backbone_degree == 2)))

    @property
    def frictional_isostatic_contacts(self) -> int:
        """N_c^f = ceil(((d(d + 1)/2) N' - d + 1 - s) / d) with s = :attr:`free_spins`:
        the fewest contacts that carry a frictional self-stress (z -> d + 1)."""
        return frictional_isostatic_contacts(self.n_prime, self.d, self.free_spins)

    @property
    def max_saddle_order(self) -> int:
        """m_max = N_c^0 - N_c^f of this backbone (with its free spins)."""
        return self.isostatic_contacts - self.frictional_isostatic_contacts

    @property
    def saddle_order(self) -> int:
        return self.isostatic_contacts - self.n_contacts

    @property
    def z(self) -> float:
        return 2.0 * self.n_contacts / self.n_prime if self.n_prime else 0.0

    @property
    def normals(self) -> np.ndarray:
        """Unit vectors (k, d) from i to j of every contact."""
        return self.branch / self.distances[:, None]

    @property
    def gaps(self) -> np.ndarray:
        """Relative overlaps 1 - r_ij / s_ij of every contact (positive)."""
        s = 0.5 * (self.diameters[self.pairs[:, 0]] + self.diameters[self.pairs[:, 1]])
        return 1.0 - self.distances / s


def distance_matrix(positions: np.ndarray, box: np.ndarray, index: np.ndarray | None = None) -> np.ndarray:
    """Minimum-image distance matrix of the particles in ``index`` (all by
    default), in any d: ``positions`` (N, d), ``box`` (d,)."""
    x = np.asarray(positions, dtype=np.float64)
    if index is not None:
        x = x[index]
    dr = minimum_image(x[None, :, :] - x[:, None, :], box)
    return np.sqrt(np.einsum("ijk,ijk->ij", dr, dr))


def q2_invariant(dmat: np.ndarray) -> float:
    """Second invariant (tr^2 D - tr D^2) / 2 of a distance matrix."""
    return float((np.trace(dmat) ** 2 - np.trace(dmat @ dmat)) / 2.0)


def spectrum(dmat: np.ndarray) -> np.ndarray:
    """Sorted eigenvalues of a (symmetric) distance matrix."""
    return np.sort(np.linalg.eigvalsh(dmat))


@dataclass(frozen=True)
class Observables:
    """The per-packing numbers the study stores."""

    n: int
    n_prime: int
    n_contacts: int
    saddle_order: int
    z: float
    phi: float
    q2: float
    spectrum: np.ndarray


def observe(packing: Packing, min_contacts: int) -> tuple[ContactNetwork, Observables]:
    """Contact network and invariants of the non-rattler backbone.

    q2 and the spectrum are taken over non-rattlers only: a rattler has no
    fixed place, so it must not split one packing into many.
    """
    net = ContactNetwork.from_packing(packing, min_contacts)
    idx = np.flatnonzero(net.alive)
    if idx.size:
        dm = distance_matrix(packing.positions, packing.box, idx)
        q2, spec = q2_invariant(dm), spectrum(dm)
    else:
        q2, spec = 0.0, np.zeros(0)
    return net, Observables(packing.n, net.n_prime, net.n_contacts, net.saddle_order,
                            net.z, packing.phi, q2, spec)


def group_distinct(phis: np.ndarray, spectra: list[np.ndarray], n_primes: np.ndarray,
                   phi_tol: float = 1e-6, spectrum_tol: float = 1e-5) -> np.ndarray:
    """Label distinct packings: same N', |d phi_J| <= phi_tol and the sorted
    spectra within ``spectrum_tol`` (max abs difference, in units of the
    small diameter).  Returns one integer label per packing, 0..N_s-1, in
    order of first appearance.
    """
    labels = np.full(len(phis), -1, dtype=np.int64)
    reps: list[int] = []
    for k in range(len(phis)):
        for lab, r in enumerate(reps):
            if (n_primes[r] == n_primes[k] and abs(phis[r] - phis[k]) <= phi_tol
                    and spectra[r].shape == spectra[k].shape
                    and np.max(np.abs(spectra[r] - spectra[k]), initial=0.0) <= spectrum_tol):
                labels[k] = lab
                break
        else:
            labels[k] = len(reps)
            reps.append(k)
    return labels
