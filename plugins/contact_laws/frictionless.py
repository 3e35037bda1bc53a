"""Frictionless linear repulsive springs: V = (eps/2) (1 - r/s)^2 for r < s.

The force on j from i is (1 - r/s)/s along the unit vector from i to j
(eps = 1), i.e. a linear spring of stiffness 1/s^2 in the overlap s - r.

Two numba kernels with one signature, ``kernel(pos, diam, box, lp, F) -> V``
(disks; spheres, ``len(box) == 3``, get the kernels of
:mod:`plugins.contact_laws.frictionless_3d` with the same signature):

* :func:`forces_all_pairs` loops over all pairs (best for small N);
* :func:`forces_cells` uses a linked-cell list rebuilt on each call (O(N)).

Both handle a cell smaller than twice the largest contact distance (N = 4,
or N = 6 at high packing fraction), where one pair can touch through two
periodic images: after the minimum image, the other image along an axis is
considered whenever it is closer than s.

Speed (docs/performance.md, 'N = 6 frictionless trial'; every change gives
the same doubles as before, the packings are identical bit for bit):

* the minimum image ``dx - lx * rint(dx / lx)`` skips the division and the
  rounding where the rounded quotient is certain (:func:`_minimum_image`);
* :func:`forces_all_pairs` sums disk i's force in registers, in the order
  the sums through ``F`` had;
* reference counts: numba increfs and decrefs the argument arrays of a
  function whose body it cannot prove free of them (here it could not, for
  reasons of its pruning heuristics), six atomic operations per call that
  cost a quarter of an N = 6 force call.  :func:`forces_all_pairs` allocates
  nothing, so it is compiled with ``_nrt=False`` (no reference counting);
  :func:`forces_cells` allocates its cell list and keeps them.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field

from framework.interfaces import ContactLaw, Params
from framework.physics.packing import Packing, find_contacts
from framework.plugins import hookimpl
from plugins.contact_laws.cells import bin_disks


@njit(cache=True, inline="always")
def _spring(r2, s):
    """``(|F| / r, V)`` of one overlapping image at squared distance r2 < s^2."""
    r = np.sqrt(r2)
    delta = 1.0 - r / s
    return delta / (s * r), 0.5 * delta * delta


@njit(cache=True, inline="always")
def _pair(i, j, dx, dy, s, F):
    """Add the force of one overlapping image (dx, dy from i to j); return V."""
    r2 = dx * dx + dy * dy
    if r2 >= s * s:
        return 0.0
    f, v = _spring(r2, s)
    F[i, 0] -= f * dx
    F[i, 1] -= f * dy
    F[j, 0] += f * dx
    F[j, 1] += f * dy
    return v


@njit(cache=True, inline="always")
def _minimum_image(dx, lx):
    """``dx - lx * rint(dx / lx)``, the same double, without the division
    where the rounded quotient is certain (the division and rounding were a
    third of an N = 6 force call, docs/performance.md).

    |dx| < 0.4999 lx: the quotient rounds to +-0 and the result is dx (the
    ``+ 0.0`` makes -0.0 into +0.0 as ``dx - lx * -0.0`` does);
    0.5001 lx < |dx| < 1.4999 lx: it rounds to +-1 and ``lx * 1.0`` is exact.
    The margins of 1e-4 lx are far above the rounding of the products."""
    a = abs(dx)
    if a < 0.4999 * lx:
        return dx + 0.0
    if 0.5001 * lx < a < 1.4999 * lx:
        return dx - lx if dx > 0.0 else dx + lx
    return dx - lx * np.rint(dx / lx)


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


@njit(cache=True, inline="always")
def _max(a):
    m = a[0]
    for x in a:
        if x > m:
            m = x
    return m


@njit(cache=True, _nrt=False)  # no allocation: see "Reference counts" in the module docstring
def forces_all_pairs(pos, diam, box, lp, F):
    n = pos.shape[0]
    lx = box[0]
    ly = box[1]
    for i in range(n):
        F[i, 0] = 0.0
        F[i, 1] = 0.0
    e = 0.0
    # second images can touch only in a cell narrower than 2 max(s); the
    # check costs ~5x per pair, so it runs only where it is needed
    small = min(lx, ly) < 2.0 * _max(diam)
    for i in range(n - 1):
        xi = pos[i, 0]
        yi = pos[i, 1]
        di = diam[i]
        # i's force summed in registers, in the same order as through F
        # (numba cannot tell that F[j] never aliases F[i])
        fxi = F[i, 0]
        fyi = F[i, 1]
        for j in range(i + 1, n):
            dx = _minimum_image(pos[j, 0] - xi, lx)
            dy = _minimum_image(pos[j, 1] - yi, ly)
            s = 0.5 * (di + diam[j])
            if small:
                F[i, 0] = fxi
                F[i, 1] = fyi
                e += _pair_images(i, j, dx, dy, s, lx, ly, F)
                fxi = F[i, 0]
                fyi = F[i, 1]
            else:
                r2 = dx * dx + dy * dy
                if r2 < s * s:
                    f, v = _spring(r2, s)
                    fxi -= f * dx
                    fyi -= f * dy
                    F[j, 0] += f * dx
                    F[j, 1] += f * dy
                    e += v
        F[i, 0] = fxi
        F[i, 1] = fyi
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
                        dx = _minimum_image(pos[j, 0] - xi, lx)
                        dy = _minimum_image(pos[j, 1] - yi, ly)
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
        if len(box) == 3:  # spheres: plugins/contact_laws/frictionless_3d.py
            from plugins.contact_laws.frictionless_3d import forces_all_pairs_3d, forces_cells_3d
            kernel = forces_cells_3d if (use_cells and cells_ok) else forces_all_pairs_3d
            return kernel, np.zeros(0, dtype=np.float64)
        kernel = forces_cells if (use_cells and cells_ok) else forces_all_pairs
        return kernel, np.zeros(0, dtype=np.float64)

    # -- Python references (analysis, tests, storage) ---------------------
    def contact_forces(self, packing: Packing) -> dict:
        """Per-contact normal forces f_n = (1 - r/s)/s (f_t = 0: (k,) for disks,
        (k, 3) for spheres)."""
        pairs, shifts, branch, dist = find_contacts(packing.positions, packing.diameters, packing.box)
        s = 0.5 * (packing.diameters[pairs[:, 0]] + packing.diameters[pairs[:, 1]])
        f_n = (1.0 - dist / s) / s
        f_t = np.zeros_like(f_n) if len(packing.box) == 2 else np.zeros((len(f_n), 3))
        return {"pairs": pairs, "shifts": shifts, "f_n": f_n, "f_t": f_t,
                "sliding": np.zeros(len(f_n), dtype=bool), "distances": dist}

    def energy(self, packing: Packing) -> float:
        cf = self.contact_forces(packing)
        s = 0.5 * (packing.diameters[cf["pairs"][:, 0]] + packing.diameters[cf["pairs"][:, 1]])
        return float(np.sum(0.5 * (1.0 - cf["distances"] / s) ** 2))


@hookimpl
def families_plugins():
    return [Frictionless]
