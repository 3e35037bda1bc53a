"""The paper's way of solving the constraints: stiff springs in the energy
and the successive compression/decompression protocol.

Energy of the constrained system (docs/spring_network.md):

* every pair of disks, rattlers included, repels with the frictionless law
  V = (1/2)(1 - r/s)^2 for r < s; a *kept* contact is exactly this one-sided
  spring at rest length s, so it holds when compressed and opens when the
  network would need it in tension;
* each *broken* pair (i, j, image n) is a two-sided spring at rest length
  lambda s, V = (k_b / 2)(1 - r / (lambda s))^2 with r = |x_j - x_i + n L|
  (its own repulsion is removed), k_b = ``spring_stiffness``.

With these springs the energy vanishes in a large cell (the broken pairs
at their rest lengths, nothing overlapping), so :func:`plugins.enumerators.
jamming.jam` brings the system to the onset of rigidity exactly as for a
plain packing: V/N in (v_low, v_high) after a converged FIRE relaxation.
Positions are never wrapped (the image vector n of a broken pair refers to
the unwrapped positions); jam scales them affinely with the cell.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from framework.jit import bind
from plugins.contact_laws.frictionless import forces_all_pairs
from plugins.enumerators.jamming import JAMMED, STATUS, jam
from plugins.enumerators.spring_constraints import ConstraintSystem

HEADER = 2   # lp = [k_b, n_broken, (i, j, n_x, n_y, rest) * n_broken]
PER = 5


@njit(cache=True)
def spring_network_forces(pos, diam, box, lp, F):
    """Frictionless repulsion of all pairs plus the broken-pair springs;
    kernel signature ``(pos, diam, box, lp, F) -> energy``."""
    e = forces_all_pairs(pos, diam, box, lp, F)
    kb = lp[0]
    nb = int(lp[1])
    for t in range(nb):
        b = HEADER + PER * t
        i = int(lp[b])
        j = int(lp[b + 1])
        dx = pos[j, 0] - pos[i, 0] + lp[b + 2] * box[0]
        dy = pos[j, 1] - pos[i, 1] + lp[b + 3] * box[1]
        rest = lp[b + 4]
        r = np.sqrt(dx * dx + dy * dy)
        s = 0.5 * (diam[i] + diam[j])
        if r < s:
            # this image was counted as a repulsive contact: take it out
            delta = 1.0 - r / s
            f = delta / (s * r)
            F[i, 0] += f * dx
            F[i, 1] += f * dy
            F[j, 0] -= f * dx
            F[j, 1] -= f * dy
            e -= 0.5 * delta * delta
        strain = 1.0 - r / rest
        f = kb * strain / (rest * r)
        F[i, 0] -= f * dx
        F[i, 1] -= f * dy
        F[j, 0] += f * dx
        F[j, 1] += f * dy
        e += 0.5 * kb * strain * strain
    return e


def spring_params(system: ConstraintSystem, lam, stiffness: float) -> np.ndarray:
    """The kernel's parameter array for broken lambdas ``lam``."""
    lp = [stiffness, float(system.m)]
    for a, c in enumerate(system.broken):
        i, j = system.disks[system.pairs[c]]
        lp += [float(i), float(j), float(system.images[c, 0]), float(system.images[c, 1]),
               float(np.asarray(lam)[a] * system.s[c])]
    return np.array(lp, dtype=np.float64)


class SpringJammer:
    """Solve one branch point by compression/decompression with springs."""

    def __init__(self, system: ConstraintSystem, relax, min_params, stiffness: float,
                 v_low: float, v_high: float, dphi: float, dphi_min: float, max_cycles: int):
        self.system = system
        self.relax, self.mp = relax, min_params
        # the protocol loop specialised for this relax and the spring kernel, cached across
        # processes (framework/jit.py; called directly, jam compiles again in every process)
        self.jam = bind(jam, relax, spring_network_forces)
        self.stiffness = stiffness
        self.window = (v_low, v_high)
        self.dphi, self.dphi_min, self.max_cycles = dphi, dphi_min, max_cycles

    def full_state(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unwrapped positions of all N disks (rattlers carried affinely) and box."""
        sysm = self.system
        X, L = sysm.split(u)
        pos = sysm.parent.positions * (L / sysm.L0)
        pos[sysm.disks] = X
        return np.ascontiguousarray(pos), np.array([L, L])

    def solve(self, lam, u_start: np.ndarray):
        """Jam from ``u_start`` at broken lambdas ``lam``.

        Returns ``(u, info)``; ``u`` is None when the protocol failed or the
        result is not the branch's contact network (``info["failure"]``:
        ``jam:<status>``, ``tension`` (a kept contact opened), ``contact``
        (another pair overlaps)).  ``u`` is in the direct solver's gauge
        (backbone centre of mass at the parent's).
        """
        sysm = self.system
        pos, box = self.full_state(u_start)
        lp = spring_params(sysm, lam, self.stiffness)
        status, e, cycles, steps = self.jam(pos, sysm.parent.diameters, box, lp, self.mp, self.window[0],
                                            self.window[1], self.dphi, self.dphi_min, self.max_cycles)
        info = {"energy": float(e), "cycles": int(cycles), "minimizer_steps": int(steps)}
        if status != JAMMED:
            return None, {**info, "failure": f"jam:{STATUS[status]}"}
        X = pos[sysm.disks]
        X = X - X.mean(axis=0) + sysm.x0.mean(axis=0)
        u = np.concatenate([X.ravel(), [box[0]]])
        r = sysm.bars(u)
        d = np.hypot(r[:, 0], r[:, 1])
        if np.min(sysm.gaps(u)) <= 0.0:
            return None, {**info, "failure": "contact"}
        if np.any(d[sysm.kept] >= sysm.s[sysm.kept]):
            return None, {**info, "failure": "tension"}
        return u, info
