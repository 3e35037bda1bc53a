"""Linked cells for the 3D pair searches of the contact laws (numba).

A cubic grid of ``ncx x ncy x ncz`` cells over the periodic box (cell c =
(cx ncy + cy) ncz + cz); ``head[c]`` is the first sphere of cell c and
``nxt[i]`` the next sphere of i's cell (-1 ends a chain), as
:func:`plugins.contact_laws.cells.bin_disks` does in 2D.  Each unordered pair
of spheres in the same or neighbouring cells is visited once through the
3D "half shell": the rest of i's own chain and the chains of the 13 forward
cells :data:`HALF_SHELL`, the offsets (ox, oy, oz) in {-1, 0, 1}^3 whose
first non-zero entry is +1 (26 neighbours, one of each opposite pair).  With
at least 3 cells per side no cell is its own neighbour and no two offsets
name the same cell, so no pair is visited twice.

As in 2D the walk itself is written out in each kernel's loop (a function
for it cost a factor of 3 in the 2D frictionless kernel, see
:mod:`plugins.contact_laws.cells`); the offsets are a module constant, which
numba freezes into the compiled code.
"""
from __future__ import annotations

import numpy as np
from numba import njit

HALF_SHELL = np.array([(ox, oy, oz) for ox in (-1, 0, 1) for oy in (-1, 0, 1) for oz in (-1, 0, 1)
                       if (ox, oy, oz) > (0, 0, 0)], dtype=np.int64)
assert HALF_SHELL.shape == (13, 3)


@njit(cache=True)
def bin_spheres(pos, box, ncx, ncy, ncz):
    """``(head, nxt)`` of the spheres at ``pos`` (any periodic image: the
    integer cell index is wrapped)."""
    n = pos.shape[0]
    lx, ly, lz = box[0], box[1], box[2]
    head = np.full(ncx * ncy * ncz, -1, dtype=np.int64)
    nxt = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx = int(np.floor(pos[i, 0] / lx * ncx)) % ncx
        cy = int(np.floor(pos[i, 1] / ly * ncy)) % ncy
        cz = int(np.floor(pos[i, 2] / lz * ncz)) % ncz
        c = (cx * ncy + cy) * ncz + cz
        nxt[i] = head[c]
        head[c] = i
    return head, nxt
