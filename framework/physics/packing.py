"""Packings, contact networks and their invariants in a periodic cell.

Conventions (see docs/architecture.md):

* ``positions`` has shape (N, 2), ``diameters`` (N,), ``box`` (2,) = (Lx, Ly).
* A contact is a pair ``i < j`` with an image ``shift`` (two integers): the
  branch vector is ``r_ij = minimum_image(x_j - x_i) + shift * box``.  In a
  cell with side >= 2 max(s_ij) only ``shift = (0, 0)`` can touch; smaller
  cells (N = 4) may hold the same pair in contact through two images, and
  those are two contacts.
* Contacts are pairs with ``r_ij < s_ij = (d_i + d_j) / 2`` in the stored
  (relaxed) state, exactly as in the paper.
* Rattlers are removed iteratively: a disk with fewer than ``min_contacts``
  contacts among the remaining disks is removed, until none is left.
* Isostatic count N_c^0 = 2 N' - 1, saddle order m = N_c^0 - N_c,
  z = 2 N_c / N'.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

SHIFTS = np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)], dtype=np.int64)


def bidisperse_diameters(n: int, ratio: float = 1.4) -> np.ndarray:
    """50/50 bidisperse diameters: the first N/2 disks have diameter 1, the rest ``ratio``."""
    if n < 2 or n % 2:
        raise ValueError(f"a 50/50 bidisperse mixture needs an even N >= 2, got N = {n}")
    d = np.ones(n, dtype=np.float64)
    d[n // 2:] = ratio
    return d


def packing_fraction(diameters: np.ndarray, box: np.ndarray) -> float:
    return float(np.pi * np.sum(np.asarray(diameters) ** 2) / 4.0 / np.prod(box))


def box_for_fraction(diameters: np.ndarray, phi: float) -> np.ndarray:
    """Square box side at which the disks fill fraction ``phi``."""
    side = np.sqrt(np.pi * np.sum(np.asarray(diameters) ** 2) / 4.0 / phi)
    return np.array([side, side], dtype=np.float64)


def minimum_image(dr: np.ndarray, box: np.ndarray) -> np.ndarray:
    box = np.asarray(box, dtype=np.float64)
    return dr - box * np.round(dr / box)


def wrap(positions: np.ndarray, box: np.ndarray) -> np.ndarray:
    return np.mod(positions, box)


@dataclass(frozen=True)
class Packing:
    """A relaxed configuration and what the relaxation reported."""

    positions: np.ndarray
    diameters: np.ndarray
    box: np.ndarray
    energy: float = float("nan")
    pressure: float = float("nan")
    mu: float = 0.0
    angles: np.ndarray | None = None
    # tangential history of a frictional law: pairs (k, 2), shifts (k, 2), u_t (k,)
    history: dict | None = None
    # per-contact forces, stored only when asked for: pairs, shifts, f_n, f_t, sliding
    contact_forces: dict | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "positions", np.ascontiguousarray(self.positions, dtype=np.float64))
        object.__setattr__(self, "diameters", np.ascontiguousarray(self.diameters, dtype=np.float64))
        object.__setattr__(self, "box", np.ascontiguousarray(np.broadcast_to(self.box, (2,)), dtype=np.float64))
        if self.positions.ndim != 2 or self.positions.shape[1] != 2:
            raise ValueError(f"positions must have shape (N, 2), got {self.positions.shape}")
        if self.diameters.shape != (self.positions.shape[0],):
            raise ValueError("diameters must have one entry per disk")

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    @property
    def phi(self) -> float:
        return packing_fraction(self.diameters, self.box)

    def with_(self, **changes) -> "Packing":
        return replace(self, **changes)


def find_contacts(positions: np.ndarray, diameters: np.ndarray, box: np.ndarray):
    """All overlapping pairs (r_ij < s_ij), over every periodic image.

    Returns ``pairs`` (k, 2), ``shifts`` (k, 2), ``branch`` vectors (k, 2)
    from i to j, and ``distances`` (k,), sorted by (i, j, shift).
    """
    positions = np.asarray(positions, dtype=np.float64)
    diameters = np.asarray(diameters, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    n = positions.shape[0]
    if np.min(box) <= np.max(diameters):
        raise ValueError("the cell is smaller than a disk: a disk would touch its own image")
    i, j = np.triu_indices(n, k=1)
    dr = minimum_image(positions[j] - positions[i], box)
    s = 0.5 * (diameters[i] + diameters[j])
    if np.min(box) >= 2.0 * np.max(s):
        shifts_used = SHIFTS[4:5]  # only the minimum image can touch
    else:
        shifts_used = SHIFTS
    out_p, out_s, out_b, out_d = [], [], [], []
    for sh in shifts_used:
        b = dr + sh * box
        d = np.hypot(b[:, 0], b[:, 1])
        hit = d < s
        if np.any(hit):
            out_p.append(np.stack([i[hit], j[hit]], axis=1))
            out_s.append(np.broadcast_to(sh, (int(hit.sum()), 2)))
            out_b.append(b[hit])
            out_d.append(d[hit])
    if not out_p:
        z2 = np.zeros((0, 2), dtype=np.int64)
        return z2, z2.copy(), np.zeros((0, 2)), np.zeros(0)
    pairs = np.concatenate(out_p).astype(np.int64)
    shifts = np.concatenate(out_s).astype(np.int64)
    branch = np.concatenate(out_b)
    dist = np.concatenate(out_d)
    order = np.lexsort((shifts[:, 1], shifts[:, 0], pairs[:, 1], pairs[:, 0]))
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
    """Contacts of a packing and its force-bearing backbone."""

    positions: np.ndarray
    diameters: np.ndarray
    box: np.ndarray
    pairs: np.ndarray        # all contacts (k, 2)
    shifts: np.ndarray       # (k, 2)
    branch: np.ndarray       # (k, 2) vectors from i to j
    distances: np.ndarray    # (k,)
    alive: np.ndarray        # (N,) bool, non-rattlers
    min_contacts: int

    @classmethod
    def from_packing(cls, packing: Packing, min_contacts: int = 3) -> "ContactNetwork":
        pairs, shifts, branch, dist = find_contacts(packing.positions, packing.diameters, packing.box)
        alive = backbone_mask(packing.n, pairs, min_contacts)
        return cls(packing.positions, packing.diameters, packing.box, pairs, shifts, branch,
                   dist, alive, min_contacts)

    @cached_property
    def backbone(self) -> np.ndarray:
        """Boolean mask over contacts: both disks are non-rattlers."""
        if len(self.pairs) == 0:
            return np.zeros(0, dtype=bool)
        return self.alive[self.pairs[:, 0]] & self.alive[self.pairs[:, 1]]

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    @property
    def n_prime(self) -> int:
        """N': disks left after iterative rattler removal."""
        return int(self.alive.sum())

    @property
    def n_contacts(self) -> int:
        """N_c: contacts among non-rattlers."""
        return int(self.backbone.sum())

    @property
    def isostatic_contacts(self) -> int:
        """N_c^0 = 2 N' - 1 (periodic cell, d = 2); 0 for an empty backbone."""
        return 2 * self.n_prime - 1 if self.n_prime else 0

    @property
    def saddle_order(self) -> int:
        return self.isostatic_contacts - self.n_contacts

    @property
    def z(self) -> float:
        return 2.0 * self.n_contacts / self.n_prime if self.n_prime else 0.0

    @property
    def normals(self) -> np.ndarray:
        """Unit vectors from i to j of every contact."""
        return self.branch / self.distances[:, None]

    @property
    def gaps(self) -> np.ndarray:
        """Relative overlaps 1 - r_ij / s_ij of every contact (positive)."""
        s = 0.5 * (self.diameters[self.pairs[:, 0]] + self.diameters[self.pairs[:, 1]])
        return 1.0 - self.distances / s


def distance_matrix(positions: np.ndarray, box: np.ndarray, index: np.ndarray | None = None) -> np.ndarray:
    """Minimum-image distance matrix of the disks in ``index`` (all by default)."""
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
