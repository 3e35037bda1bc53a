"""Self-made packings and contact networks for the stability tests and benchmarks.

Independent of the project's jamming enumerator on purpose: the harmonic
energy ``V = sum (1/2)(1 - r/s)^2`` is minimised with scipy's L-BFGS over a
periodic neighbour list, and jamming onset is reached by bisection in the
packing fraction (affine rescaling of the last jammed state), which gives
isostatic (m = 0) packings.  For spheres: an FCC crystal and harmonic
contact forces in the stored form.  Nothing is saved to disk.
"""
from __future__ import annotations

import numpy as np
import scipy.optimize
import scipy.spatial

from framework.physics.packing import (ContactNetwork, Packing, backbone_mask, bidisperse_diameters,
                               box_for_fraction, find_contacts, minimum_image, row_norms)


# --------------------------------------------------------------------------
# harmonic relaxation
# --------------------------------------------------------------------------
def _neighbour_pairs(pos, diam, box, skin):
    """Pairs (i < j) within ``s_ij + skin`` (minimum image, periodic kd-tree)."""
    tree = scipy.spatial.cKDTree(np.mod(pos, box), boxsize=box)
    cut = float(np.max(diam)) + skin
    p = tree.query_pairs(cut, output_type="ndarray")
    if p.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return np.sort(p, axis=1).astype(np.int64)


def _energy_and_gradient(x, pairs, diam, box):
    pos = x.reshape(-1, len(box))
    i, j = pairs[:, 0], pairs[:, 1]
    dr = minimum_image(pos[j] - pos[i], box)
    r = row_norms(dr)
    s = 0.5 * (diam[i] + diam[j])
    over = r < s
    i, j, dr, r, s = i[over], j[over], dr[over], r[over], s[over]
    delta = 1.0 - r / s
    energy = 0.5 * np.sum(delta ** 2)
    # dV/dr = -(delta / s); gradient wrt x_j is dV/dr * dr/r
    g = (-(delta / s) / r)[:, None] * dr
    grad = np.zeros_like(pos)
    np.add.at(grad, j, g)
    np.add.at(grad, i, -g)
    return energy, grad.ravel()


def relax(pos, diam, box, gtol=1e-14, max_rounds=20):
    """Minimise the harmonic energy at fixed box; returns (positions, V).

    The neighbour list (skin 0.3) is rebuilt until no disk moved more than
    half the skin during a round, so no contact is ever missed.
    """
    pos = np.array(pos, dtype=np.float64)
    skin = 0.3
    energy = np.inf
    for _ in range(max_rounds):
        pairs = _neighbour_pairs(pos, diam, box, skin)
        start = pos.copy()
        res = scipy.optimize.minimize(
            _energy_and_gradient, pos.ravel(), args=(pairs, diam, box), jac=True,
            method="L-BFGS-B", options=dict(maxiter=200000, maxcor=20, gtol=gtol, ftol=0.0))
        pos = res.x.reshape(-1, len(box))
        energy = float(res.fun)
        moved = np.max(row_norms(minimum_image(pos - start, box)))
        if moved < 0.5 * skin:
            break
    return np.mod(pos, box), energy


def prerelax(pos, diam, box, gtol=1e-9, skin=2.0, round_iterations=50, max_rounds=2000):
    """Bring a random start close to its energy minimum with short L-BFGS
    rounds (a wide neighbour list, skin 2, rebuilt every ``round_iterations``
    iterations), until a round stops early having moved no disk by more
    than 0.15.

    :func:`relax` alone, from random positions of many disks, lets disks pass
    through neighbours missing from its stale list during its first long
    round, and can end with an unjammed state of zero listed energy (seen at
    N = 1024, phi = 0.86).  Returns positions; :func:`relax` finishes."""
    pos = np.array(pos, dtype=np.float64)
    for _ in range(max_rounds):
        pairs = _neighbour_pairs(pos, diam, box, skin)
        start = pos.copy()
        res = scipy.optimize.minimize(
            _energy_and_gradient, pos.ravel(), args=(pairs, diam, box), jac=True,
            method="L-BFGS-B", options=dict(maxiter=round_iterations, maxcor=20, gtol=gtol, ftol=0.0))
        pos = res.x.reshape(-1, len(box))
        moved = np.max(row_norms(minimum_image(pos - start, box)))
        if moved < 0.15 and res.nit < round_iterations:
            break
    return np.mod(pos, box)


def random_packing(n, phi, seed, d=2):
    """Relaxed random bidisperse packing at fixed ``phi`` (overcompressed
    above phi_J ~ 0.84 in 2D, ~0.65 in 3D, so jammed with more contacts
    than isostatic), of disks (``d = 2``) or spheres (``d = 3``).  Above
    N = 128 the start is pre-relaxed (:func:`prerelax`); N <= 128 keeps the
    original path, so the test networks do not change."""
    rng = np.random.default_rng(seed)
    diam = bidisperse_diameters(n)
    box = box_for_fraction(diam, phi, d)
    start = rng.uniform(0.0, 1.0, (n, d)) * box
    if n > 128:
        start = prerelax(start, diam, box)
    pos, energy = relax(start, diam, box)
    return Packing(pos, diam, box, energy=energy)


def jammed_onset_packing(n, seed, phi_start=None, v_window=(1e-13, 4e-13), max_steps=80, d=2):
    """Isostatic packing at jamming onset: bisection in phi until the relaxed
    energy per particle lies in ``v_window`` (overlaps ~ 1e-6).  Each trial
    rescales the last state with V/N above the window.  Disks (``d = 2``,
    starting at phi = 0.86) or spheres (``d = 3``, starting at 0.70)."""
    if phi_start is None:
        phi_start = 0.86 if d == 2 else 0.70
    hi = random_packing(n, phi_start, seed, d)
    phi_hi, phi_lo = phi_start, None
    diam = hi.diameters
    lo_v, hi_v = v_window
    for _ in range(max_steps):
        phi = 0.5 * (phi_hi + phi_lo) if phi_lo is not None else phi_hi - 0.01
        box = box_for_fraction(diam, phi, d)
        pos, energy = relax(hi.positions * (box / hi.box), diam, box)
        v = energy / n
        if lo_v <= v <= hi_v:
            return Packing(pos, diam, box, energy=energy)
        if v > hi_v:
            hi, phi_hi = Packing(pos, diam, box, energy=energy), phi
        else:
            phi_lo = phi
    raise RuntimeError(f"jamming onset not reached for N={n}, seed={seed}")


def fcc_packing(cells: int, squeeze: float = 1e-3, sigma: float = 1.0) -> Packing:
    """FCC crystal of equal spheres (3D), ``cells`` conventional cells per
    side, nearest neighbours at sigma (1 - squeeze): every sphere overlaps
    its 12 neighbours (second neighbours at sqrt(2) sigma do not touch)."""
    a = np.sqrt(2.0) * sigma * (1.0 - squeeze)
    basis = np.array([[0, 0, 0], [0, .5, .5], [.5, 0, .5], [.5, .5, 0]])
    cs = np.array([(i, j, k) for i in range(cells) for j in range(cells) for k in range(cells)])
    pos = ((cs[:, None, :] + basis[None]) * a).reshape(-1, 3)
    return Packing(pos, np.full(len(pos), sigma), np.full(3, cells * a))


def harmonic_gradient(packing: Packing) -> np.ndarray:
    """(N, d) gradient of the harmonic energy of ``packing`` with respect to
    the positions (what :func:`relax` minimises)."""
    pairs = _neighbour_pairs(packing.positions, packing.diameters, packing.box, 0.0)
    _, grad = _energy_and_gradient(packing.positions.ravel(), pairs, packing.diameters, packing.box)
    return grad.reshape(packing.n, packing.d)


def harmonic_contact_forces(packing: Packing, seed: int | None = None) -> dict:
    """Per-contact forces in the stored form: f_n of the harmonic law
    (1 - r/s)/s, and (``seed`` given) random tangential forces of size up to
    f_n / 2 in each contact's tangent plane ((k,) in 2D, (k, 3) in 3D)."""
    pairs, shifts, branch, dist = find_contacts(packing.positions, packing.diameters, packing.box)
    s = 0.5 * (packing.diameters[pairs[:, 0]] + packing.diameters[pairs[:, 1]])
    f_n = (1.0 - dist / s) / s
    k, d = len(pairs), packing.d
    rng = np.random.default_rng(seed)
    if d == 2:
        f_t = np.zeros(k) if seed is None else rng.uniform(-0.5, 0.5, k) * f_n
    else:
        n = branch / dist[:, None]
        v = rng.normal(size=(k, 3)) if seed is not None else np.zeros((k, 3))
        v -= np.einsum("kc,kc->k", v, n)[:, None] * n
        f_t = 0.5 * f_n[:, None] * v / np.maximum(np.linalg.norm(v, axis=1), 1.0)[:, None]
    return {"pairs": pairs, "shifts": shifts, "distances": dist, "f_n": f_n, "f_t": f_t,
            "sliding": np.zeros(k, dtype=bool)}


# --------------------------------------------------------------------------
# networks
# --------------------------------------------------------------------------
def network(packing, min_contacts):
    return ContactNetwork.from_packing(packing, min_contacts)


def without_contacts(net: ContactNetwork, remove, min_contacts=None) -> ContactNetwork:
    """The network with contacts ``remove`` (indices into ``net.pairs``)
    deleted and rattlers recomputed with ``min_contacts`` (default: the
    network's own)."""
    keep = np.ones(len(net.pairs), dtype=bool)
    keep[np.asarray(remove, dtype=np.int64)] = False
    mc = net.min_contacts if min_contacts is None else min_contacts
    pairs = net.pairs[keep]
    return ContactNetwork(net.positions, net.diameters, net.box, pairs, net.shifts[keep],
                          net.branch[keep], net.distances[keep],
                          backbone_mask(net.n, pairs, mc), mc)


def order_m_network(net: ContactNetwork, m: int, seed: int, min_contacts: int = 2) -> ContactNetwork:
    """Delete backbone contacts at random (seeded) until the remaining
    network (rattlers recomputed with ``min_contacts``) has saddle order
    >= m; deletions that would empty or disconnect the backbone are skipped."""
    from framework.physics.balance import BalanceError, balance_problem
    rng = np.random.default_rng(seed)
    cur = without_contacts(net, [], min_contacts)
    for c in rng.permutation(len(net.pairs)):
        if cur.saddle_order >= m:
            break
        idx = np.flatnonzero((cur.pairs == net.pairs[c]).all(axis=1) & (cur.shifts == net.shifts[c]).all(axis=1))
        if idx.size == 0 or not cur.backbone[idx[0]]:
            continue
        trial = without_contacts(cur, idx, min_contacts)
        try:
            balance_problem(trial)
        except BalanceError:
            continue
        cur = trial
    return cur


def two_disk_cell(angle, overlap=1e-6, d=(1.0, 1.4), height=6.0):
    """Two disks in a periodic cell touching through two images.

    Disk 1 sits at ``b1 = s (cos a, sin a)`` from disk 0 and also touches the
    image of disk 0 one cell width to the right, at ``b2 = b1 - (L_x, 0) =
    s (-cos a, sin a)`` (``L_x = 2 s cos a``).  Each disk is a two-force
    member: its two contact forces are equal, opposite and along the chord
    through its two contact points, which is horizontal here, so
    ``mu_min = tan(a)`` (generally ``cot(theta / 2)``, theta the angle between
    the two normals).  The cell must be wider than a disk: a < 54 deg for
    the default diameters.
    """
    s = 0.5 * (d[0] + d[1]) * (1.0 - overlap)
    lx = 2.0 * s * np.cos(angle)
    box = np.array([lx, height])
    pos = np.array([[0.25 * lx, 0.5 * height - 0.5 * s * np.sin(angle)], [0.0, 0.0]])
    pos[1] = pos[0] + s * np.array([np.cos(angle), np.sin(angle)])
    return Packing(np.mod(pos, box), np.array(d), box)


def isolated_triangle(d=1.0, overlap=1e-6, cell=10.0):
    """Three mutually touching disks far from the cell's edges: a finite
    cluster, which no repulsive forces balance (its virial sum f_n r = 0
    forces every f_n to zero), so mu_min = inf at any friction."""
    s = d * (1.0 - overlap)
    c = 0.5 * cell
    pos = np.array([[c, c], [c + s, c], [c + 0.5 * s, c + s * np.sqrt(3) / 2]])
    return Packing(pos, np.full(3, d), np.array([cell, cell]))
