"""The 2D contact search of :func:`framework.physics.packing.find_contacts`
as a numba loop, kept apart so that importing the packing module does not
import numba (0.57 -> 0.84 s for ``import framework.cli`` when it did)."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def contacts_2d(pos, diam, box, shifts):
    """:func:`framework.physics.packing.find_contacts` in 2D as one loop over pairs (i < j) and images
    (in the order of ``shifts``, which is lexicographic): the same arithmetic
    as the numpy form (minimum image by ``dr - L round(dr / L)``, the shift
    added as ``dr + shift L``, ``hypot``), so the same doubles, already in
    (i, j, shift) order.  The numpy form cost ~80 us on 6 disks, a
    fifteenth of an N = 6 jamming trial (its pressure).  Two passes: count,
    then fill."""
    n = pos.shape[0]
    lx, ly = box[0], box[1]
    out = 0
    for rep in range(2):
        if rep == 1:
            pairs = np.empty((out, 2), dtype=np.int64)
            sh_out = np.empty((out, 2), dtype=np.int64)
            branch = np.empty((out, 2))
            dist = np.empty(out)
            out = 0
        for i in range(n):
            for j in range(i + 1, n):
                dx = pos[j, 0] - pos[i, 0]
                dy = pos[j, 1] - pos[i, 1]
                dx = dx - lx * np.round(dx / lx)
                dy = dy - ly * np.round(dy / ly)
                s = 0.5 * (diam[i] + diam[j])
                for q in range(shifts.shape[0]):
                    bx = dx + shifts[q, 0] * lx
                    by = dy + shifts[q, 1] * ly
                    r = np.hypot(bx, by)
                    if r < s:
                        if rep == 1:
                            pairs[out, 0], pairs[out, 1] = i, j
                            sh_out[out, 0], sh_out[out, 1] = shifts[q, 0], shifts[q, 1]
                            branch[out, 0], branch[out, 1] = bx, by
                            dist[out] = r
                        out += 1
    return pairs, sh_out, branch, dist
