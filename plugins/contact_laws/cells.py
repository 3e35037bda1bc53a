"""Linked cells for the pair searches of the contact laws (numba).

A square grid of ``ncx x ncy`` cells over the periodic box; ``head[c]`` is
the first disk of cell c and ``nxt[i]`` the next disk of i's cell (-1 ends a
chain).  Each unordered pair of disks in the same or neighbouring cells is
visited once through the "half shell": the rest of i's own chain and the
chains of 4 forward cells, (+1, -1), (+1, 0), (+1, +1), (0, +1).  With at
least 3 cells per side no cell is its own neighbour, so no pair is visited
twice.

The half-shell lookup itself stays written out in each kernel's loop:
factoring it into a function here made the frictionless cell kernel 3x
slower (measured with benchmarks/bench_jamming.py, N = 128: 1.2e9 against
3.8e8 pair evaluations per second), even with ``inline="always"``.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def bin_disks(pos, box, ncx, ncy):
    """``(head, nxt)`` of the disks at ``pos`` (any periodic image: the
    integer cell index is wrapped, which costs less than wrapping positions)."""
    n = pos.shape[0]
    lx, ly = box[0], box[1]
    head = np.full(ncx * ncy, -1, dtype=np.int64)
    nxt = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx = int(np.floor(pos[i, 0] / lx * ncx)) % ncx
        cy = int(np.floor(pos[i, 1] / ly * ncy)) % ncy
        c = cx * ncy + cy
        nxt[i] = head[c]
        head[c] = i
    return head, nxt

