"""Frictionless linear repulsive springs between spheres in a periodic box:
the 3D kernels of :mod:`plugins.contact_laws.frictionless`.

The pair is the 2D one, V = (1/2) (1 - r/s)^2 for r < s, s = (d_i + d_j)/2,
force (1 - r/s)/s on j along the unit vector from i to j; positions have
shape (N, 3) and the box is (Lx, Ly, Lz).  The kernels keep the frictionless
contract ``kernel(pos, diam, box, lp, F) -> V`` and
:meth:`plugins.contact_laws.frictionless.Frictionless.force_kernel` hands
them out when ``len(box) == 3``:

* :func:`forces_all_pairs_3d` loops over all pairs (small N);
* :func:`forces_cells_3d` uses linked cells of side >= max(d), rebuilt on
  each call, with the 13-cell half shell of :mod:`plugins.contact_laws.cells_3d`
  (needs >= 3 cells per side; otherwise it falls back to all pairs).

A cell narrower than twice the largest contact distance (N = 4 spheres at
phi ~ 0.64 has a side of ~1.8) lets one pair touch through several images:
all pairs then tries the minimum image and its 26 neighbours.  More cannot
touch: with L > max(d) >= s (find_contacts refuses a smaller cell) an image
offset of two boxes is at least 1.5 L away.  The minimum image uses the
same branch-free rounding as 2D (:func:`plugins.contact_laws.frictionless._minimum_image`).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from plugins.contact_laws.cells_3d import HALF_SHELL, bin_spheres
from plugins.contact_laws.frictionless import _minimum_image, _spring


@njit(cache=True, inline="always")
def _pair3(i, j, dx, dy, dz, s, F):
    """Add the force of one overlapping image (dx, dy, dz from i to j); return V."""
    r2 = dx * dx + dy * dy + dz * dz
    if r2 >= s * s:
        return 0.0
    f, v = _spring(r2, s)
    F[i, 0] -= f * dx
    F[i, 1] -= f * dy
    F[i, 2] -= f * dz
    F[j, 0] += f * dx
    F[j, 1] += f * dy
    F[j, 2] += f * dz
    return v


@njit(cache=True)
def forces_all_pairs_3d(pos, diam, box, lp, F):
    n = pos.shape[0]
    lx, ly, lz = box[0], box[1], box[2]
    dmax = 0.0
    for i in range(n):
        F[i, 0] = 0.0
        F[i, 1] = 0.0
        F[i, 2] = 0.0
        dmax = max(dmax, diam[i])
    e = 0.0
    small = min(lx, min(ly, lz)) < 2.0 * dmax
    for i in range(n - 1):
        xi, yi, zi, di = pos[i, 0], pos[i, 1], pos[i, 2], diam[i]
        fxi, fyi, fzi = 0.0, 0.0, 0.0
        for j in range(i + 1, n):
            dx = _minimum_image(pos[j, 0] - xi, lx)
            dy = _minimum_image(pos[j, 1] - yi, ly)
            dz = _minimum_image(pos[j, 2] - zi, lz)
            s = 0.5 * (di + diam[j])
            if small:
                F[i, 0] += fxi
                F[i, 1] += fyi
                F[i, 2] += fzi
                fxi, fyi, fzi = 0.0, 0.0, 0.0
                for ax in range(-1, 2):
                    for ay in range(-1, 2):
                        for az in range(-1, 2):
                            e += _pair3(i, j, dx + ax * lx, dy + ay * ly, dz + az * lz, s, F)
            else:
                r2 = dx * dx + dy * dy + dz * dz
                if r2 < s * s:
                    f, v = _spring(r2, s)
                    fxi -= f * dx
                    fyi -= f * dy
                    fzi -= f * dz
                    F[j, 0] += f * dx
                    F[j, 1] += f * dy
                    F[j, 2] += f * dz
                    e += v
        F[i, 0] += fxi
        F[i, 1] += fyi
        F[i, 2] += fzi
    return e


@njit(cache=True)
def forces_cells_3d(pos, diam, box, lp, F):
    """Linked cells of side >= max diameter; needs >= 3 cells per side."""
    n = pos.shape[0]
    lx, ly, lz = box[0], box[1], box[2]
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, diam[i])
    ncx, ncy, ncz = int(lx / dmax), int(ly / dmax), int(lz / dmax)
    if ncx < 3 or ncy < 3 or ncz < 3:
        return forces_all_pairs_3d(pos, diam, box, lp, F)
    head, nxt = bin_spheres(pos, box, ncx, ncy, ncz)
    F[:, :] = 0.0
    e = 0.0
    for cx in range(ncx):
        for cy in range(ncy):
            for cz in range(ncz):
                i = head[(cx * ncy + cy) * ncz + cz]
                while i >= 0:
                    xi, yi, zi, di = pos[i, 0], pos[i, 1], pos[i, 2], diam[i]
                    for k in range(14):  # own chain, then the 13-cell half shell
                        if k == 0:
                            j = nxt[i]
                        else:
                            c = (((cx + HALF_SHELL[k - 1, 0]) % ncx) * ncy
                                 + (cy + HALF_SHELL[k - 1, 1]) % ncy) * ncz + (cz + HALF_SHELL[k - 1, 2]) % ncz
                            j = head[c]
                        while j >= 0:
                            dx = _minimum_image(pos[j, 0] - xi, lx)
                            dy = _minimum_image(pos[j, 1] - yi, ly)
                            dz = _minimum_image(pos[j, 2] - zi, lz)
                            s = 0.5 * (di + diam[j])
                            if i < j:
                                e += _pair3(i, j, dx, dy, dz, s, F)
                            else:
                                e += _pair3(j, i, -dx, -dy, -dz, s, F)
                            j = nxt[j]
                    i = nxt[i]
    return e
