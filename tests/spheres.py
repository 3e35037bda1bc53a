"""Helpers for the 3D dynamics tests: sphere scenes and, until
:func:`framework.physics.packing.find_contacts` takes d = 3 (being
generalised on another branch), a d-general reference contact search.

:class:`Scene` carries what :meth:`framework.interfaces.Minimizer.relax`
and the laws' Python references read from a packing (positions (N, 3),
diameters, box (3,), angles, history), so the 3D tests do not depend on
:class:`framework.physics.packing.Packing` taking three dimensions yet.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from framework.physics import packing as physics_packing


def sphere_diameters(n: int) -> np.ndarray:
    """50/50 bidisperse spheres, diameters 1 and 1.4."""
    d = np.ones(n)
    d[n // 2:] = 1.4
    return d


def cube_for_fraction(d: np.ndarray, phi: float) -> np.ndarray:
    side = (np.pi * np.sum(d ** 3) / 6.0 / phi) ** (1.0 / 3.0)
    return np.full(3, side)


def contacts_nd(positions, diameters, box):
    """Every overlapping pair (r < s) over the 3^d images next to the minimum
    image: pairs (k, 2), shifts (k, d), branch (k, d), distances (k,), in the
    find_contacts convention r = minimum_image(x_j - x_i) + shift * box,
    sorted by (i, j, shift)."""
    positions = np.asarray(positions, float)
    box = np.asarray(box, float)
    n, dim = positions.shape
    i, j = np.triu_indices(n, k=1)
    dr = positions[j] - positions[i]
    dr -= box * np.round(dr / box)
    s = 0.5 * (diameters[i] + diameters[j])
    rows = []
    for sh in itertools.product((-1, 0, 1), repeat=dim):
        b = dr + np.array(sh) * box
        dist = np.sqrt(np.sum(b * b, axis=1))
        for k in np.flatnonzero(dist < s):
            rows.append((i[k], j[k], sh, b[k], dist[k]))
    rows.sort(key=lambda t: (t[0], t[1], t[2]))
    pairs = np.array([(a, c) for a, c, *_ in rows], dtype=np.int64).reshape(-1, 2)
    shifts = np.array([t[2] for t in rows], dtype=np.int64).reshape(-1, dim)
    branch = np.array([t[3] for t in rows]).reshape(-1, dim)
    dist = np.array([t[4] for t in rows])
    return pairs, shifts, branch, dist


def find_contacts_takes_3d() -> bool:
    """Whether framework.physics.packing.find_contacts serves spheres already."""
    try:
        out = physics_packing.find_contacts(np.array([[0.0, 0, 0], [0.9, 0, 0]]), np.ones(2), np.full(3, 5.0))
    except Exception:  # noqa: BLE001 - the 2D function fails on (N, 3) in its own ways
        return False
    return out[1].shape == (1, 3)


@dataclass
class Scene:
    """Positions, diameters and box of N spheres, with optional angles and history."""

    positions: np.ndarray
    diameters: np.ndarray
    box: np.ndarray
    angles: np.ndarray | None = None
    history: dict | None = None

    @property
    def n(self) -> int:
        return self.positions.shape[0]
