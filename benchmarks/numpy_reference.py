"""Plain-numpy implementations of the frictionless force, FIRE and the
jamming protocol: the same algorithms as the numba plugins, line for line,
vectorised over pairs with numpy.  The baseline of the speed benchmarks."""
from __future__ import annotations

import numpy as np


class PairForces:
    """All-pairs frictionless forces, vectorised (minimum image)."""

    def __init__(self, diam):
        n = len(diam)
        self.i, self.j = np.triu_indices(n, 1)
        self.s = 0.5 * (diam[self.i] + diam[self.j])
        self.n = n

    def __call__(self, pos, box):
        dr = pos[self.j] - pos[self.i]
        dr -= box * np.rint(dr / box)
        r = np.sqrt(np.einsum("ij,ij->i", dr, dr))
        hit = r < self.s
        r, s, dr = r[hit], self.s[hit], dr[hit]
        delta = 1.0 - r / s
        f = (delta / (s * r))[:, None] * dr
        F = np.zeros((self.n, 2))
        np.add.at(F, self.j[hit], f)
        np.subtract.at(F, self.i[hit], f)
        return 0.5 * np.dot(delta, delta), F


def fire(forces, pos, box, floor, dt0=0.05, dt_max=0.5, dt_min=1e-3, n_min=5, f_inc=1.1, f_dec=0.5,
         alpha0=0.1, f_alpha=0.99, ftol=1e-5, ftol_abs=1e-14, max_steps=1_000_000):
    n = len(pos)
    v = np.zeros_like(pos)
    e, F = forces(pos, box)
    dt, alpha, n_pos = dt0, alpha0, 0
    for step in range(max_steps + 1):
        power = np.sum(F * v)
        vv, ff = np.sum(v * v), np.sum(F * F)
        fmax = np.abs(F).max()
        if e / n < floor:
            return e, step, 1
        if fmax < max(ftol * np.sqrt(2 * e / n), ftol_abs):
            return e, step, 0
        if step == max_steps:
            break
        if power > 0:
            n_pos += 1
            if n_pos > n_min:
                dt, alpha = min(dt * f_inc, dt_max), alpha * f_alpha
            keep, mix = 1 - alpha, (alpha * np.sqrt(vv / ff) if ff > 0 else 0.0)
        else:
            n_pos, dt, alpha = 0, max(dt * f_dec, dt_min), alpha0
            pos -= 0.5 * dt * v
            keep = mix = 0.0
        v = keep * v + (mix + dt) * F
        pos += dt * v
        e, F = forces(pos, box)
    return e, max_steps, 2


def jam(pos, diam, box, v_low=1e-16, v_high=2e-16, dphi=1e-3, dphi_min=1e-15, max_cycles=100_000):
    """Compression/decompression to jamming onset; returns (status, e, cycles, steps)."""
    forces = PairForces(diam)
    n = len(pos)
    phi = np.pi * np.sum(diam ** 2) / 4 / np.prod(box)
    direction, total = 1.0, 0
    for cycle in range(max_cycles):
        e, steps, code = fire(forces, pos, box, v_low)
        total += steps
        if code == 2:
            return 3, e, cycle + 1, total
        v = e / n
        if code == 0 and v_low < v < v_high:
            return 0, e, cycle + 1, total
        want = 1.0 if v <= v_low else -1.0
        if want != direction:
            dphi, direction = dphi * 0.5, want
        if dphi < dphi_min:
            return 1, e, cycle + 1, total
        new = phi + direction * dphi
        scale = np.sqrt(phi / new)
        box *= scale
        pos *= scale
        phi = new
    return 2, e, max_cycles, total
