"""Frictionless linear repulsive springs: V = (eps/2) (1 - r/s)^2 for r < s.

The force on j from i is (1 - r/s)/s along the unit vector from i to j
(eps = 1), i.e. a linear spring of stiffness 1/s^2 in the overlap s - r.

Two numba kernels with one signature, ``kernel(pos, diam, box, lp, F) -> V``:

* :func:`forces_all_pairs` loops over all pairs (best for small N);
* :func:`forces_cells` uses a linked-cell list rebuilt on each call (O(N)).

Both handle a cell smaller than twice the largest contact distance (N = 4,
or N = 6 at high packing fraction), where one pair can touch through two
periodic images: after the minimum image, the other image along an axis is
considered whenever it is closer than s.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from framework.interfaces import ContactLaw, Params
from framework.packing import Packing, find_contacts
from framework.plugins import hookimpl
from plugins.contact_laws.cells import bin_disks


@njit(cache=True, inline="always")
def _pair(i, j, dx, dy, s, F):
    """Add the force of one overlapping image (dx, dy from i to j); return V."""
    r2 = dx * dx + dy * dy
    if r2 >= s * s:
        return 0.0
    r = np.sqrt(r2)
    delta = 1.0 - r / s
    f = delta / (s * r)  # |F| / r
    F[i, 0] -= f * dx
    F[i, 1] -= f * dy
    F[j, 0] += f * dx
    F[j, 1] += f * dy
    return 0.5 * delta * delta


@njit(cache=True, inline="always")
def _pair_images(i, j, dx, dy, s, lx, ly, F):
    """Minimum image plus, in small cells, the second image along each axis."""
    e = _pair(i, j, dx, dy, s, F)
    ox = dx - lx if dx > 0 else dx + lx
    oy = dy - ly if dy > 0 else dy + ly
    near_x = abs(ox) < s
    near_y = abs(oy) < s
    if near_x:
        e += _pair(i, j, ox, dy, s, F)
    if near_y:
        e += _pair(i, j, dx, oy, s, F)
    if near_x and near_y:
        e += _pair(i, j, ox, oy, s, F)
    return e


@njit(cache=True)
def _max(a):
    m = a[0]
    for x in a:
        if x > m:
            m = x
    return m


@njit(cache=True)
def forces_all_pairs(pos, diam, box, lp, F):
    n = pos.shape[0]
    lx = box[0]
    ly = box[1]
    F[:, :] = 0.0
    e = 0.0
    # second images can touch only in a cell narrower than 2 max(s); the
    # check costs ~5x per pair, so it runs only where it is needed
    small = min(lx, ly) < 2.0 * _max(diam)
    for i in range(n - 1):
        xi = pos[i, 0]
        yi = pos[i, 1]
        di = diam[i]
        for j in range(i + 1, n):
            dx = pos[j, 0] - xi
            dy = pos[j, 1] - yi
            dx -= lx * np.rint(dx / lx)
            dy -= ly * np.rint(dy / ly)
            s = 0.5 * (di + diam[j])
            if small:
                e += _pair_images(i, j, dx, dy, s, lx, ly, F)
            elif dx * dx + dy * dy < s * s:
                e += _pair(i, j, dx, dy, s, F)
    return e


@njit(cache=True)
def forces_cells(pos, diam, box, lp, F):
    """Linked cells of side >= max diameter; needs >= 3 cells per side."""
    n = pos.shape[0]
    lx = box[0]
    ly = box[1]
    dmax = 0.0
    for i in range(n):
        if diam[i] > dmax:
            dmax = diam[i]
    ncx = int(lx / dmax)
    ncy = int(ly / dmax)
    if ncx < 3 or ncy < 3:
        return forces_all_pairs(pos, diam, box, lp, F)
    head, nxt = bin_disks(pos, box, ncx, ncy)
    F[:, :] = 0.0
    e = 0.0
    for cx in range(ncx):
        for cy in range(ncy):
            i = head[cx * ncy + cy]
            while i >= 0:
                xi = pos[i, 0]
                yi = pos[i, 1]
                di = diam[i]
                for k in range(5):  # the half shell: see plugins/contact_laws/cells.py
                    if k == 0:
                        j = nxt[i]
                    else:
                        ox = 1 if k < 4 else 0
                        oy = k - 2 if k < 4 else 1
                        j = head[((cx + ox) % ncx) * ncy + (cy + oy) % ncy]
                    while j >= 0:
                        dx = pos[j, 0] - xi
                        dy = pos[j, 1] - yi
                        dx -= lx * np.rint(dx / lx)
                        dy -= ly * np.rint(dy / ly)
                        s = 0.5 * (di + diam[j])
                        if i < j:
                            e += _pair(i, j, dx, dy, s, F)
                        else:
                            e += _pair(j, i, -dx, -dy, s, F)
                        j = nxt[j]
                i = nxt[i]
    return e


class FrictionlessParams(Params):
    neighbor: Literal["auto", "all_pairs", "cells"] = Field(
        "auto", description="pair search: all pairs, linked cells, or chosen from N")
    cells_from_n: int = Field(
        64, ge=4, description="with neighbor=auto, use linked cells from this N on "
        "(measured crossover, benchmarks/bench_jamming.py)")


class Frictionless(ContactLaw):
    """Linear repulsive springs, no friction: no rotations, no history."""

    name = "frictionless"
    Params = FrictionlessParams
    needs_rotation = False
    has_history = False
    min_contacts = 3

    def force_kernel(self, n, box, diameters):
        p = self.params
        # linked cells only pay with >= 3 cells per side of size max(d)
        cells_ok = float(np.min(box)) >= 3.0 * float(np.max(diameters))
        use_cells = p.neighbor == "cells" or (p.neighbor == "auto" and n >= p.cells_from_n)
        kernel = forces_cells if (use_cells and cells_ok) else forces_all_pairs
        return kernel, np.zeros(0, dtype=np.float64)

    # -- Python references (analysis, tests, storage) ---------------------
    def contact_forces(self, packing: Packing) -> dict:
        """Per-contact normal forces f_n = (1 - r/s)/s (f_t = 0)."""
        pairs, shifts, branch, dist = find_contacts(packing.positions, packing.diameters, packing.box)
        s = 0.5 * (packing.diameters[pairs[:, 0]] + packing.diameters[pairs[:, 1]])
        f_n = (1.0 - dist / s) / s
        return {"pairs": pairs, "shifts": shifts, "f_n": f_n, "f_t": np.zeros_like(f_n),
                "sliding": np.zeros(len(f_n), dtype=bool), "distances": dist}

    def energy(self, packing: Packing) -> float:
        cf = self.contact_forces(packing)
        s = 0.5 * (packing.diameters[cf["pairs"][:, 0]] + packing.diameters[cf["pairs"][:, 1]])
        return float(np.sum(0.5 * (1.0 - cf["distances"] / s) ** 2))


@hookimpl
def families_plugins():
    return [Frictionless]
