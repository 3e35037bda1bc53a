"""Cundall–Strack friction: linear normal spring plus a tangential spring
with history and Coulomb truncation (Cundall & Strack 1979), for disks.

Per contact between disks i < j (branch r = x_j - x_i through one periodic
image, n = r / |r|, t = (-n_y, n_x), overlap delta = s - r, s = (d_i + d_j)/2):

* normal force on j: f_n n with f_n = k_n delta - eta v_n, clipped at 0, where
  k_n = 1 / s^2 (so that with eta = 0 this is exactly the frictionless law
  V_n = (1/2)(1 - r/s)^2) and v_n = (v_j - v_i) . n;
* tangential displacement u_t: a scalar along t, i.e. in the co-rotating
  contact frame, so rotation of the contact is handled exactly.  It grows by
  the relative tangential displacement of the contact points,
  du_t = (dx_j - dx_i) . t - (a_i dtheta_i + a_j dtheta_j), with lever arms
  a_i = d_i / 2 - delta / 2 (contact point at the middle of the overlap, so
  that a_i + a_j = r and angular momentum is conserved exactly);
* Coulomb truncation: if k_t |u_t| > mu k_n delta the spring is set back
  onto the Coulomb circle, u_t = sign(u_t) mu k_n delta / k_t (the contact
  slides); with a dashpot the applied tangential force
  f_t = -k_t u_t - eta v_t is truncated to |f_t| <= mu f_n as well.  Hence
  every stored u_t obeys the static bound k_t |u_t| <= mu k_n delta and
  every applied force obeys |f_t| <= mu f_n (with eta = 0 these are the same
  statement);
* u_t = 0 when a contact forms, and its history is deleted when the pair
  separates;
* force f_t t on j, -f_t t on i; torque -a_i f_t on i and -a_j f_t on j.
  Moment of inertia of a disk: m d^2 / 8 (mass 1).

Spheres (``len(box) == 3``, positions (N, 3)): the same law with a vector
tangential spring carried in the contact's tangent plane, in
:mod:`plugins.contact_laws.cundall_strack_3d`; every method below
dispatches there by the dimension of the scene, and the 2D kernels are
unchanged.

Energy: V = sum_c (k_n delta^2 + k_t u_t^2) / 2 (the tangential springs
count, so the jamming V/N window includes them).

Default k_t / k_n = 2/7 (Silbert et al. 2001; the usual choice in DEM and in
LAMMPS' documentation).  For a disk (I = m R^2 / 2) the sticking tangential
mode then has frequency sqrt(k_t (1 + m R^2 / I) / m) = sqrt(6/7) omega_n,
just below the normal one, so a time step chosen for the normal springs is
also safe for the rotational degrees of freedom.  k_t / k_n = 1 is supported
(tangential modes sqrt(3) faster than normal ones; halve the time step).

History storage (LAMMPS' fix neigh/history, as a fixed-capacity table per
particle): each contact is owned by its lower index i and occupies one of
``SLOTS`` slots of i, keyed by (j, image), where the image (n_x, n_y) is the
integer cell offset with r = x_j - x_i + n L for the positions array in use.
The hot loop runs over a Verlet neighbour list (pairs within s + skin,
rebuilt from all pairs or from linked cells when a disk has moved more than
skin / 2 or the box has changed), and each list entry points at its slot,
so history lookup costs nothing per step.  Stored packings carry the
history in the convention of :func:`framework.physics.packing.find_contacts`
(``r = minimum_image(x_j - x_i) + shift * box``), which does not depend on
how positions are wrapped.

The numba kernel contract (``needs_rotation = True``, see
:class:`framework.interfaces.ContactLaw`)::

    kernel(pos, vel, omega, dpos, dtheta, diam, box, lp, state, F, T) -> V

``dpos``/``dtheta`` are the displacements since the previous call (the
caller zeroes them afterwards), ``vel``/``omega`` enter only the dashpot,
``state`` is the tuple made by :meth:`CundallStrack.new_state`.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field, field_validator

from framework.interfaces import ContactLaw, Params
from framework.physics.packing import Packing, find_contacts, minimum_image
from framework.plugins import hookimpl
from plugins.contact_laws import cundall_strack_3d as cs3
from plugins.contact_laws.cells import bin_disks
from plugins.contact_laws.frictionless import Frictionless

SLOTS = 16            # history slots per disk (contacts with higher-index partners)
NEIGHBORS = 32        # neighbour-list entries per disk (pairs within s + skin)
# kernel parameter array
MU, KT_RATIO, DAMPING, SKIN, USE_CELLS = range(5)
# state.info entries
I_COUNT, I_OVERFLOW, I_BUILDS = range(3)
# A stored contact is sliding (fully mobilised) when |f_t| >= mu f_n (1 - SLIDING_RTOL).
# The minimizer stops when the residual forces are ~1e-5 of the typical contact
# force, so a contact that slid during the last relaxation ends pinned just
# inside its Coulomb limit after the last small elastic recoil (measured at
# N = 30, mu = 0.1: the most mobilised contacts of each packing at
# 0.9998..0.999999 of the limit), not at exactly 1; 1e-4 counts those and
# nothing far from the limit.
SLIDING_RTOL = 1e-4


# --------------------------------------------------------------------------
# neighbour list with history transfer
# --------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _add_entry(i, j, nx, ny, nl_i, nl_j, nl_n, info):
    c = info[I_COUNT]
    if c >= nl_i.shape[0]:
        info[I_OVERFLOW] = 1
        return
    nl_i[c] = i
    nl_j[c] = j
    nl_n[c, 0] = nx
    nl_n[c, 1] = ny
    info[I_COUNT] = c + 1


@njit(cache=True)
def _pairs_all(pos, diam, box, skin, nl_i, nl_j, nl_n, info):
    """Every image of every pair within s + skin (small cells: several images)."""
    n = pos.shape[0]
    lx, ly = box[0], box[1]
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, diam[i])
    few_images = min(lx, ly) >= 2.0 * (dmax + skin)
    for i in range(n - 1):
        for j in range(i + 1, n):
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            n0x = -np.rint(dx / lx)
            n0y = -np.rint(dy / ly)
            rc = 0.5 * (diam[i] + diam[j]) + skin
            if few_images:
                rx = dx + n0x * lx
                ry = dy + n0y * ly
                if rx * rx + ry * ry < rc * rc:
                    _add_entry(i, j, int(n0x), int(n0y), nl_i, nl_j, nl_n, info)
            else:
                for ax in range(-1, 2):
                    for ay in range(-1, 2):
                        rx = dx + (n0x + ax) * lx
                        ry = dy + (n0y + ay) * ly
                        if rx * rx + ry * ry < rc * rc:
                            _add_entry(i, j, int(n0x) + ax, int(n0y) + ay, nl_i, nl_j, nl_n, info)


@njit(cache=True)
def _pairs_cells(pos, diam, box, skin, nl_i, nl_j, nl_n, info):
    """Pairs within s + skin from linked cells of side >= max(d) + skin.

    Needs >= 3 cells per side (then only the minimum image can be in range)."""
    n = pos.shape[0]
    lx, ly = box[0], box[1]
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, diam[i])
    ncx = int(lx / (dmax + skin))
    ncy = int(ly / (dmax + skin))
    head, nxt = bin_disks(pos, box, ncx, ncy)
    for cx in range(ncx):
        for cy in range(ncy):
            i = head[cx * ncy + cy]
            while i >= 0:
                for k in range(5):  # the half shell: see plugins/contact_laws/cells.py
                    if k == 0:
                        j = nxt[i]
                    else:
                        ox = 1 if k < 4 else 0
                        oy = k - 2 if k < 4 else 1
                        j = head[((cx + ox) % ncx) * ncy + (cy + oy) % ncy]
                    while j >= 0:
                        a, b = (i, j) if i < j else (j, i)
                        dx = pos[b, 0] - pos[a, 0]
                        dy = pos[b, 1] - pos[a, 1]
                        nx = -np.rint(dx / lx)
                        ny = -np.rint(dy / ly)
                        rx = dx + nx * lx
                        ry = dy + ny * ly
                        rc = 0.5 * (diam[a] + diam[b]) + skin
                        if rx * rx + ry * ry < rc * rc:
                            _add_entry(a, b, int(nx), int(ny), nl_i, nl_j, nl_n, info)
                        j = nxt[j]
                i = nxt[i]


@njit(cache=True)
def _needs_rebuild(pos, box, skin, ref, info):
    n = pos.shape[0]
    if info[I_BUILDS] == 0 or ref[n, 0] != box[0] or ref[n, 1] != box[1]:
        return True
    lim = 0.25 * skin * skin
    for i in range(n):
        dx = pos[i, 0] - ref[i, 0]
        dy = pos[i, 1] - ref[i, 1]
        if dx * dx + dy * dy > lim:
            return True
    return False


@njit(cache=True)
def rebuild(pos, diam, box, lp, state):
    """New neighbour list; each entry re-attached to its contact's slot.

    Slots that no entry claims belong to pairs out of range: deleted."""
    hist_j, hist_n, hist_u, nl_i, nl_j, nl_n, nl_slot, ref, info = state
    n = pos.shape[0]
    skin = lp[SKIN]
    info[I_COUNT] = 0
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, diam[i])
    if lp[USE_CELLS] > 0.0 and min(box[0], box[1]) >= 3.0 * (dmax + skin):
        _pairs_cells(pos, diam, box, skin, nl_i, nl_j, nl_n, info)
    else:
        _pairs_all(pos, diam, box, skin, nl_i, nl_j, nl_n, info)
    claimed = np.zeros(hist_j.shape[0], dtype=np.bool_)
    cap = hist_j.shape[0] // n
    for e in range(info[I_COUNT]):
        i = nl_i[e]
        nl_slot[e] = -1
        for k in range(i * cap, (i + 1) * cap):
            if hist_j[k] == nl_j[e] and hist_n[k, 0] == nl_n[e, 0] and hist_n[k, 1] == nl_n[e, 1]:
                nl_slot[e] = k
                claimed[k] = True
                break
    for k in range(hist_j.shape[0]):
        if hist_j[k] >= 0 and not claimed[k]:
            hist_j[k] = -1
            hist_u[k] = 0.0
    for i in range(n):
        ref[i, 0] = pos[i, 0]
        ref[i, 1] = pos[i, 1]
    ref[n, 0] = box[0]
    ref[n, 1] = box[1]
    info[I_BUILDS] += 1


@njit(cache=True)
def _claim_slot(i, j, nx, ny, cap, hist_j, hist_n, hist_u, info):
    """A free slot of disk i for the new contact (j, image); -1 when full."""
    for k in range(i * cap, (i + 1) * cap):
        if hist_j[k] < 0:
            hist_j[k] = j
            hist_n[k, 0] = nx
            hist_n[k, 1] = ny
            hist_u[k] = 0.0
            return k
    info[I_OVERFLOW] = 1
    return -1


# --------------------------------------------------------------------------
# the force kernel
# --------------------------------------------------------------------------
@njit(cache=True)
def cs_forces(pos, vel, omega, dpos, dtheta, diam, box, lp, state, F, T):
    """Forces F, torques T and energy V; advances and truncates the history."""
    if _needs_rebuild(pos, box, lp[SKIN], state[7], state[8]):
        rebuild(pos, diam, box, lp, state)
    hist_j, hist_n, hist_u, nl_i, nl_j, nl_n, nl_slot, ref, info = state
    n = pos.shape[0]
    cap = hist_j.shape[0] // n
    mu = lp[MU]
    ktr = lp[KT_RATIO]
    eta = lp[DAMPING]
    lx, ly = box[0], box[1]
    F[:, :] = 0.0
    T[:] = 0.0
    e = 0.0
    for c in range(info[I_COUNT]):
        i = nl_i[c]
        j = nl_j[c]
        dx = pos[j, 0] - pos[i, 0] + nl_n[c, 0] * lx
        dy = pos[j, 1] - pos[i, 1] + nl_n[c, 1] * ly
        s = 0.5 * (diam[i] + diam[j])
        r2 = dx * dx + dy * dy
        slot = nl_slot[c]
        if r2 >= s * s:
            if slot >= 0:  # separated: forget the tangential spring
                hist_j[slot] = -1
                hist_u[slot] = 0.0
                nl_slot[c] = -1
            continue
        r = np.sqrt(r2)
        nx = dx / r
        ny = dy / r
        kn = 1.0 / (s * s)
        delta = s - r
        e += 0.5 * kn * delta * delta
        fn = kn * delta
        ai = 0.5 * (diam[i] - delta)
        aj = 0.5 * (diam[j] - delta)
        if eta > 0.0:
            fn -= eta * ((vel[j, 0] - vel[i, 0]) * nx + (vel[j, 1] - vel[i, 1]) * ny)
            if fn < 0.0:
                fn = 0.0
        if slot < 0:  # a new contact: u_t starts at zero
            slot = _claim_slot(i, j, nl_n[c, 0], nl_n[c, 1], cap, hist_j, hist_n, hist_u, info)
            nl_slot[c] = slot
            u = 0.0
        else:
            u = hist_u[slot] + ((dpos[j, 1] - dpos[i, 1]) * nx - (dpos[j, 0] - dpos[i, 0]) * ny
                                - ai * dtheta[i] - aj * dtheta[j])
        kt = ktr * kn
        fmax = mu * kn * delta  # the spring obeys the static (elastic) bound
        if kt * abs(u) > fmax:  # slide: back onto the Coulomb circle
            u = math.copysign(fmax / kt, u)
        ft = -kt * u
        if eta > 0.0:
            ft -= eta * ((vel[j, 1] - vel[i, 1]) * nx - (vel[j, 0] - vel[i, 0]) * ny
                         - ai * omega[i] - aj * omega[j])
            fmax = mu * fn   # the applied force obeys the bound with the dashpot
            if abs(ft) > fmax:
                ft = math.copysign(fmax, ft)
        if slot >= 0:
            hist_u[slot] = u
        e += 0.5 * kt * u * u
        fx = fn * nx - ft * ny
        fy = fn * ny + ft * nx
        F[i, 0] -= fx
        F[i, 1] -= fy
        F[j, 0] += fx
        F[j, 1] += fy
        T[i] -= ai * ft
        T[j] -= aj * ft
    return e


@njit(cache=True)
def overflowed(state) -> bool:
    """Whether a history table or the neighbour list ran out of room."""
    return state[8][I_OVERFLOW] != 0


# --------------------------------------------------------------------------
# the plugin
# --------------------------------------------------------------------------
class CundallStrackParams(Params):
    mu: float = Field(1.0, description="Coulomb friction coefficient, 0 to inf (inf: never slides); "
                      "jamming_ensemble sets it from its mu grid")
    kt_ratio: float = Field(2.0 / 7.0, gt=0.0, description="k_t / k_n (default 2/7, see module doc)")
    damping: float = Field(0.0, ge=0.0, description="contact dashpot eta on the normal and tangential "
                           "relative velocity (force per velocity, m = k_n = 1 units); acts in dynamics, "
                           "never in a static state")
    skin: float = Field(0.3, gt=0.0, le=2.0, description="Verlet-list skin (small diameters)")
    neighbor: Literal["auto", "all_pairs", "cells"] = Field(
        "auto", description="neighbour-list build: all pairs, linked cells, or chosen from N")
    cells_from_n: int = Field(256, ge=4, description="with neighbor=auto, build from linked cells from this N "
                              "on (benchmarks/bench_cs_dynamics.py)")

    @field_validator("mu", mode="before")
    @classmethod
    def _mu(cls, v):
        mu = float(v)
        if not mu >= 0.0:  # also rejects NaN
            raise ValueError(f"mu must be >= 0 (0 to inf accepted, got {v!r})")
        return mu


class CundallStrack(ContactLaw):
    """Linear normal spring, tangential spring with history, Coulomb friction."""

    name = "cundall_strack"
    Params = CundallStrackParams
    needs_rotation = True
    has_history = True
    min_contacts = 2

    def uses(self) -> ContactLaw:
        """mu = 0: the frictionless law serves (same packings from the same seed)."""
        if self.params.mu == 0.0:
            return Frictionless({"neighbor": self.params.neighbor})
        return self

    # -- kernel and its state ---------------------------------------------
    def force_kernel(self, n, box, diameters):
        p = self.params
        cells_ok = float(np.min(box)) >= 3.0 * (float(np.max(diameters)) + p.skin)
        use_cells = p.neighbor == "cells" or (p.neighbor == "auto" and n >= p.cells_from_n)
        lp = np.array([p.mu, p.kt_ratio, p.damping, p.skin, 1.0 if (use_cells and cells_ok) else 0.0])
        if len(box) == 3:
            return cs3.cs_forces_3d, lp
        return cs_forces, lp

    def new_state(self, n: int, history: dict | None = None, positions=None, box=None,
                  dim: int | None = None) -> tuple:
        """Empty history table and neighbour list for n disks; with ``history``
        (stored convention) and the ``positions``/``box`` it refers to, the
        table is filled from it.  Spheres: ``len(box) == 3`` or, without a
        box, ``dim=3``."""
        if (len(box) if box is not None else (dim or 2)) == 3:
            return cs3.new_state_3d(n, history, positions, box)
        state = (np.full(n * SLOTS, -1, dtype=np.int64), np.zeros((n * SLOTS, 2), dtype=np.int64),
                 np.zeros(n * SLOTS), np.zeros(n * NEIGHBORS, dtype=np.int64),
                 np.zeros(n * NEIGHBORS, dtype=np.int64), np.zeros((n * NEIGHBORS, 2), dtype=np.int64),
                 np.full(n * NEIGHBORS, -1, dtype=np.int64), np.zeros((n + 1, 2)),
                 np.zeros(3, dtype=np.int64))
        if history is not None and len(history["u_t"]):
            pos = np.asarray(positions, dtype=np.float64)
            box = np.asarray(box, dtype=np.float64)
            pairs, shifts, u = history["pairs"], history["shifts"], history["u_t"]
            d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
            branch = minimum_image(d, box) + shifts * box
            image = np.rint((branch - d) / box).astype(np.int64)
            fill = np.zeros(n, dtype=np.int64)
            for (i, j), im, ut in zip(pairs, image, u):
                if fill[i] >= SLOTS:
                    raise ValueError(f"disk {i} has more than {SLOTS} stored contacts")
                k = i * SLOTS + fill[i]
                state[0][k], state[1][k], state[2][k] = j, im, ut
                fill[i] += 1
        return state

    def history_of(self, state: tuple, positions, box) -> dict:
        """The history table as ``{pairs, shifts, u_t}`` (find_contacts convention,
        sorted by (i, j, shift)); ``positions`` are those the table refers to."""
        if state[1].shape[1] == 3:
            return cs3.history_of_3d(state, positions, box)
        hist_j, hist_n, hist_u = state[0], state[1], state[2]
        k = np.flatnonzero(hist_j >= 0)
        i = k // SLOTS
        j = hist_j[k]
        pos = np.asarray(positions, dtype=np.float64)
        box = np.asarray(box, dtype=np.float64)
        d = pos[j] - pos[i]
        branch = d + hist_n[k] * box
        shifts = np.rint((branch - minimum_image(d, box)) / box).astype(np.int64).reshape(-1, 2)
        pairs = np.stack([i, j], axis=1).astype(np.int64).reshape(-1, 2)
        order = np.lexsort((shifts[:, 1], shifts[:, 0], pairs[:, 1], pairs[:, 0]))
        return {"pairs": pairs[order], "shifts": shifts[order], "u_t": hist_u[k][order].copy()}

    # -- Python references (analysis, tests, storage); never change history --
    def contact_forces(self, packing: Packing) -> dict:
        """Static per-contact forces: f_n = (1 - r/s)/s, f_t = -k_t u_t from the
        stored history (0 for a contact without one); ``sliding`` when
        |f_t| >= mu f_n (1 - SLIDING_RTOL), SLIDING_RTOL = 1e-4.  Spheres:
        f_t (k, 3), the lab-frame tangential force on j."""
        if len(packing.box) == 3:
            return cs3.contact_forces_3d(self.params, packing, SLIDING_RTOL)
        pairs, shifts, branch, dist = find_contacts(packing.positions, packing.diameters, packing.box)
        s = 0.5 * (packing.diameters[pairs[:, 0]] + packing.diameters[pairs[:, 1]])
        f_n = (1.0 - dist / s) / s
        u = self._u_for(packing, pairs, shifts)
        f_t = -self.params.kt_ratio / s ** 2 * u
        mu = self.params.mu
        sliding = (np.abs(f_t) >= mu * f_n * (1.0 - SLIDING_RTOL)) if math.isfinite(mu) else np.zeros(len(f_n), bool)
        return {"pairs": pairs, "shifts": shifts, "distances": dist, "f_n": f_n, "f_t": f_t,
                "sliding": sliding & (f_n > 0)}

    def energy(self, packing: Packing) -> float:
        if len(packing.box) == 3:
            return cs3.energy_3d(self.params, packing)
        cf = self.contact_forces(packing)
        s = 0.5 * (packing.diameters[cf["pairs"][:, 0]] + packing.diameters[cf["pairs"][:, 1]])
        kt = self.params.kt_ratio / s ** 2
        u = cf["f_t"] / kt
        return float(np.sum(0.5 * (1.0 - cf["distances"] / s) ** 2 + 0.5 * kt * u * u))

    @staticmethod
    def _u_for(packing: Packing, pairs, shifts) -> np.ndarray:
        u = np.zeros(len(pairs))
        h = packing.history
        if h is None or len(h["u_t"]) == 0:
            return u
        index = {(int(a), int(b), int(c), int(d)): k
                 for k, (a, b, c, d) in enumerate(np.concatenate([h["pairs"], h["shifts"]], axis=1))}
        for k, (a, b, c, d) in enumerate(np.concatenate([pairs, shifts], axis=1)):
            hit = index.get((int(a), int(b), int(c), int(d)))
            if hit is not None:
                u[k] = h["u_t"][hit]
        return u


@hookimpl
def families_plugins():
    return [CundallStrack]
