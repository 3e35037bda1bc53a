"""Stored packings in formats other tools read: JSON and extended XYZ (OVITO)."""
from __future__ import annotations

import json

import numpy as np

from framework.packing import Packing, find_contacts


def to_dict(packing: Packing, row=None) -> dict:
    pairs, shifts, _, _ = find_contacts(packing.positions, packing.diameters, packing.box)
    out = {
        "n": packing.n,
        "box": packing.box.tolist(),
        "positions": packing.positions.tolist(),
        "diameters": packing.diameters.tolist(),
        "contacts": [[int(i), int(j), int(a), int(b)] for (i, j), (a, b) in zip(pairs, shifts)],
        "contact_convention": "i, j, shift_x, shift_y: r_ij = minimum_image(x_j - x_i) + shift * box",
        "energy": packing.energy,
        "pressure": packing.pressure,
        "mu": packing.mu if np.isfinite(packing.mu) else "inf",
        "phi": packing.phi,
    }
    if packing.angles is not None:
        out["angles"] = packing.angles.tolist()
    if row is not None:
        out.update({"packing_id": row.id, "saddle_order": row.saddle_order, "n_prime": row.n_prime,
                    "n_contacts": row.n_contacts, "z": row.z, "q2": row.q2, "family": row.family})
    return out


def to_json(packing: Packing, row=None) -> str:
    return json.dumps(to_dict(packing, row), indent=1) + "\n"


def to_xyz(packing: Packing, row=None) -> str:
    """Extended XYZ: a periodic 3D lattice with a thin z side, radius per disk."""
    lx, ly = packing.box
    props = "species:S:1:pos:R:3:radius:R:1"
    header = (f'Lattice="{lx:.17g} 0 0 0 {ly:.17g} 0 0 0 1" Properties={props} pbc="T T F" '
              f'energy={packing.energy:.17g} phi={packing.phi:.17g}')
    if row is not None:
        header += f" packing_id={row.id} saddle_order={row.saddle_order}"
    lines = [str(packing.n), header]
    small = packing.diameters.min()
    for (x, y), d in zip(packing.positions, packing.diameters):
        lines.append(f"{'S' if d == small else 'L'} {x:.17g} {y:.17g} 0 {0.5 * d:.17g}")
    return "\n".join(lines) + "\n"
