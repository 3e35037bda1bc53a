"""Cundall–Strack friction between spheres: the 3D kernel, history table and
references of the ``cundall_strack`` law (:mod:`plugins.contact_laws.cundall_strack`
dispatches here when ``len(box) == 3``; positions (N, 3)).

Per contact between spheres i < j (branch r = x_j - x_i + n L through the
periodic image n, three integers; n^ = r / |r|; overlap delta = s - |r|,
s = (d_i + d_j) / 2):

* normal force on j: f_n n^ with f_n = k_n delta - eta v_n clipped at 0,
  k_n = 1 / s^2 (with eta = 0 exactly the frictionless V = (1/2)(1 - r/s)^2),
  v_n = (v_j - v_i) . n^, as in 2D;
* tangential displacement u_t: a VECTOR in the tangent plane of the contact,
  stored in the lab frame.  Each update first carries it onto the new
  tangent plane: its normal component is removed and the rest rescaled to
  the old magnitude, u_t <- |u_t| (u_t - (u_t . n^) n^) / |u_t - (u_t . n^) n^|
  (zero if nothing is left), as LAMMPS' ``tangential linear_history``
  (src/GRANULAR/gran_sub_mod_tangential.cpp) does.  Then it grows by the
  relative tangential displacement of the contact points,
  du_t = P (dx_j - dx_i) - (a_i dtheta_i + a_j dtheta_j) x n^, with P = 1 - n^ n^
  the projection onto the tangent plane, dtheta the rotation vectors of the
  step (omega dt) and the lever arms a_i = (d_i - delta)/2, a_j = (d_j - delta)/2
  to the middle of the overlap (a_i + a_j = |r|, as in 2D);
* Coulomb truncation at every update: if k_t |u_t| > mu k_n delta the spring
  is scaled back onto the Coulomb sphere, u_t <- u_t mu k_n delta / (k_t |u_t|)
  (the contact slides).  With a dashpot the applied tangential force
  f_t = -k_t u_t - eta v_t (v_t the relative tangential velocity of the
  contact points, the same formula as du_t with velocities) is scaled to
  |f_t| <= mu f_n as well, as in 2D;
* u_t = 0 when a contact forms; its history is deleted when the pair separates;
* force f = f_n n^ + f_t on j and -f on i; torques T_i = (a_i n^) x (-f) =
  -a_i n^ x f_t and T_j = (-a_j n^) x f = -a_j n^ x f_t.  Then
  T_i + T_j + r x f = 0 exactly (a_i + a_j = |r|): angular momentum is
  conserved pair by pair.  Moment of inertia of a solid sphere,
  I = (2/5) m (d/2)^2 = m d^2 / 10 with m = 1 (:data:`INERTIA_FACTOR`, which
  :meth:`framework.interfaces.ContactLaw.inertia_factor` hands to the
  minimizers); there is no parameter for it.

Energy: V = sum_c (k_n delta^2 + k_t |u_t|^2) / 2.

Frame rotation: the carry onto the new plane keeps |u_t| exactly (to
round-off) and u_t in the tangent plane; it turns u_t with the contact to
first order in the rotation angle per step, with an O(angle^2) error in
direction (a spring pointing at angle beta from the rotation plane turns by
~ sin(2 beta) angle^2 / 4 per step towards the axis), so a contact that rolls
by a total angle Theta in steps of dalpha is off in direction by at most
~ Theta dalpha / 4: 3e-4 rad for a quarter turn in 2000 steps.

Default k_t / k_n = 2/7 (Silbert et al. 2001).  For a sphere (I = (2/5) m R^2)
a sticking contact against a fixed partner has the tangential frequency
sqrt(k_t (1 + m R^2 / I) / m) = sqrt((2/7)(7/2)) omega_n = omega_n: the
tangential (rolling-sliding) mode is exactly as fast as the normal one
(this is where 2/7 comes from), so the time step chosen for the normal
springs is the right one for the rotations too.  (Disks: sqrt(6/7) omega_n.)
k_t / k_n = 1 gives sqrt(7/2) omega_n ~ 1.9 omega_n: halve the time step.

History storage as in 2D: ``SLOTS_3D`` slots per sphere owned by the lower
index i, keyed by (j, image) with three image integers; a Verlet list of
pairs within s + skin (``NEIGHBORS_3D`` entries per sphere on average),
rebuilt from all pairs (27 images in a cell narrower than 2 (max d + skin))
or from 3D linked cells (:mod:`plugins.contact_laws.cells_3d`) when a
sphere has moved more than skin / 2 or the box has changed; each entry points
at its slot.  Stored form: ``{pairs (k, 2), shifts (k, 3), u_t (k, 3)}``,
u_t lab-frame tangent vectors, in the convention of
:func:`framework.physics.packing.find_contacts` (r = minimum_image(x_j - x_i)
+ shift * box), sorted by (i, j, shift).

Kernel contract (:class:`framework.interfaces.ContactLaw`, ``needs_rotation``)::

    kernel(pos, vel, omega, dpos, drot, diam, box, lp, state, F, T) -> V

with pos, vel, dpos, F of shape (N, 3) and omega, drot (rotation vectors
since the previous call), T of shape (N, 3); ``lp`` is the 2D law's
parameter array (mu, k_t/k_n, eta, skin, use cells).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from framework.physics.packing import find_contacts, minimum_image
from plugins.contact_laws.cells_3d import HALF_SHELL, bin_spheres

SLOTS_3D = 32         # history slots per sphere (contacts with higher-index partners)
NEIGHBORS_3D = 48     # neighbour-list entries per sphere, on average (pairs within s + skin)
INERTIA_FACTOR = 0.4  # I = c m (d/2)^2: the solid sphere
# kernel parameter array and state.info entries: those of the 2D law
MU, KT_RATIO, DAMPING, SKIN, USE_CELLS = range(5)
I_COUNT, I_OVERFLOW, I_BUILDS = range(3)


# --------------------------------------------------------------------------
# neighbour list with history transfer
# --------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _add_entry(i, j, nx, ny, nz, nl_i, nl_j, nl_n, info):
    c = info[I_COUNT]
    if c >= nl_i.shape[0]:
        info[I_OVERFLOW] = 1
        return
    nl_i[c] = i
    nl_j[c] = j
    nl_n[c, 0] = nx
    nl_n[c, 1] = ny
    nl_n[c, 2] = nz
    info[I_COUNT] = c + 1


@njit(cache=True)
def _pairs_all(pos, diam, box, skin, nl_i, nl_j, nl_n, info):
    """Every image of every pair within s + skin (small cells: 27 images)."""
    n = pos.shape[0]
    lx, ly, lz = box[0], box[1], box[2]
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, diam[i])
    few_images = min(lx, min(ly, lz)) >= 2.0 * (dmax + skin)
    for i in range(n - 1):
        for j in range(i + 1, n):
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            dz = pos[j, 2] - pos[i, 2]
            n0x = -np.rint(dx / lx)
            n0y = -np.rint(dy / ly)
            n0z = -np.rint(dz / lz)
            rc = 0.5 * (diam[i] + diam[j]) + skin
            if few_images:
                rx = dx + n0x * lx
                ry = dy + n0y * ly
                rz = dz + n0z * lz
                if rx * rx + ry * ry + rz * rz < rc * rc:
                    _add_entry(i, j, int(n0x), int(n0y), int(n0z), nl_i, nl_j, nl_n, info)
            else:
                for ax in range(-1, 2):
                    for ay in range(-1, 2):
                        for az in range(-1, 2):
                            rx = dx + (n0x + ax) * lx
                            ry = dy + (n0y + ay) * ly
                            rz = dz + (n0z + az) * lz
                            if rx * rx + ry * ry + rz * rz < rc * rc:
                                _add_entry(i, j, int(n0x) + ax, int(n0y) + ay, int(n0z) + az,
                                           nl_i, nl_j, nl_n, info)


@njit(cache=True)
def _pairs_cells(pos, diam, box, skin, nl_i, nl_j, nl_n, info):
    """Pairs within s + skin from linked cells of side >= max(d) + skin
    (>= 3 cells per side: only the minimum image can be in range)."""
    n = pos.shape[0]
    lx, ly, lz = box[0], box[1], box[2]
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, diam[i])
    ncx = int(lx / (dmax + skin))
    ncy = int(ly / (dmax + skin))
    ncz = int(lz / (dmax + skin))
    head, nxt = bin_spheres(pos, box, ncx, ncy, ncz)
    for cx in range(ncx):
        for cy in range(ncy):
            for cz in range(ncz):
                i = head[(cx * ncy + cy) * ncz + cz]
                while i >= 0:
                    for k in range(14):  # own chain, then the half shell (cells_3d.py)
                        if k == 0:
                            j = nxt[i]
                        else:
                            j = head[(((cx + HALF_SHELL[k - 1, 0]) % ncx) * ncy
                                      + (cy + HALF_SHELL[k - 1, 1]) % ncy) * ncz
                                     + (cz + HALF_SHELL[k - 1, 2]) % ncz]
                        while j >= 0:
                            a, b = (i, j) if i < j else (j, i)
                            dx = pos[b, 0] - pos[a, 0]
                            dy = pos[b, 1] - pos[a, 1]
                            dz = pos[b, 2] - pos[a, 2]
                            nx = -np.rint(dx / lx)
                            ny = -np.rint(dy / ly)
                            nz = -np.rint(dz / lz)
                            rx = dx + nx * lx
                            ry = dy + ny * ly
                            rz = dz + nz * lz
                            rc = 0.5 * (diam[a] + diam[b]) + skin
                            if rx * rx + ry * ry + rz * rz < rc * rc:
                                _add_entry(a, b, int(nx), int(ny), int(nz), nl_i, nl_j, nl_n, info)
                            j = nxt[j]
                    i = nxt[i]


@njit(cache=True)
def _needs_rebuild(pos, box, skin, ref, info):
    n = pos.shape[0]
    if info[I_BUILDS] == 0 or ref[n, 0] != box[0] or ref[n, 1] != box[1] or ref[n, 2] != box[2]:
        return True
    lim = 0.25 * skin * skin
    for i in range(n):
        dx = pos[i, 0] - ref[i, 0]
        dy = pos[i, 1] - ref[i, 1]
        dz = pos[i, 2] - ref[i, 2]
        if dx * dx + dy * dy + dz * dz > lim:
            return True
    return False


@njit(cache=True)
def rebuild_3d(pos, diam, box, lp, state):
    """New neighbour list; each entry re-attached to its contact's slot.
    Slots that no entry claims belong to pairs out of range: deleted."""
    hist_j, hist_n, hist_u, nl_i, nl_j, nl_n, nl_slot, ref, info = state
    n = pos.shape[0]
    skin = lp[SKIN]
    info[I_COUNT] = 0
    dmax = 0.0
    for i in range(n):
        dmax = max(dmax, diam[i])
    if lp[USE_CELLS] > 0.0 and min(box[0], min(box[1], box[2])) >= 3.0 * (dmax + skin):
        _pairs_cells(pos, diam, box, skin, nl_i, nl_j, nl_n, info)
    else:
        _pairs_all(pos, diam, box, skin, nl_i, nl_j, nl_n, info)
    claimed = np.zeros(hist_j.shape[0], dtype=np.bool_)
    cap = hist_j.shape[0] // n
    for e in range(info[I_COUNT]):
        i = nl_i[e]
        nl_slot[e] = -1
        for k in range(i * cap, (i + 1) * cap):
            if (hist_j[k] == nl_j[e] and hist_n[k, 0] == nl_n[e, 0] and hist_n[k, 1] == nl_n[e, 1]
                    and hist_n[k, 2] == nl_n[e, 2]):
                nl_slot[e] = k
                claimed[k] = True
                break
    for k in range(hist_j.shape[0]):
        if hist_j[k] >= 0 and not claimed[k]:
            hist_j[k] = -1
            hist_u[k, :] = 0.0
    for i in range(n):
        ref[i, 0] = pos[i, 0]
        ref[i, 1] = pos[i, 1]
        ref[i, 2] = pos[i, 2]
    ref[n, 0] = box[0]
    ref[n, 1] = box[1]
    ref[n, 2] = box[2]
    info[I_BUILDS] += 1


@njit(cache=True)
def _claim_slot(i, j, nl_n, c, cap, hist_j, hist_n, hist_u, info):
    """A free slot of sphere i for the new contact (j, image of entry c); -1 when full."""
    for k in range(i * cap, (i + 1) * cap):
        if hist_j[k] < 0:
            hist_j[k] = j
            hist_n[k, 0] = nl_n[c, 0]
            hist_n[k, 1] = nl_n[c, 1]
            hist_n[k, 2] = nl_n[c, 2]
            hist_u[k, :] = 0.0
            return k
    info[I_OVERFLOW] = 1
    return -1


# --------------------------------------------------------------------------
# the force kernel
# --------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _slip(x, w, i, j, ai, aj, nx, ny, nz):
    """Tangential motion of j's contact point against i's: P (x_j - x_i) -
    (a_i w_i + a_j w_j) x n^, for displacements and rotation vectors (the
    history increment) or velocities and angular velocities (the dashpot)."""
    gx = x[j, 0] - x[i, 0]
    gy = x[j, 1] - x[i, 1]
    gz = x[j, 2] - x[i, 2]
    gn = gx * nx + gy * ny + gz * nz
    wx = ai * w[i, 0] + aj * w[j, 0]
    wy = ai * w[i, 1] + aj * w[j, 1]
    wz = ai * w[i, 2] + aj * w[j, 2]
    return (gx - gn * nx - (wy * nz - wz * ny), gy - gn * ny - (wz * nx - wx * nz),
            gz - gn * nz - (wx * ny - wy * nx))


@njit(cache=True)
def cs_forces_3d(pos, vel, omega, dpos, drot, diam, box, lp, state, F, T):
    """Forces F, torques T (both (N, 3)) and energy V; carries, advances and
    truncates the history."""
    if _needs_rebuild(pos, box, lp[SKIN], state[7], state[8]):
        rebuild_3d(pos, diam, box, lp, state)
    hist_j, hist_n, hist_u, nl_i, nl_j, nl_n, nl_slot, ref, info = state
    n = pos.shape[0]
    cap = hist_j.shape[0] // n
    mu = lp[MU]
    ktr = lp[KT_RATIO]
    eta = lp[DAMPING]
    lx, ly, lz = box[0], box[1], box[2]
    F[:, :] = 0.0
    T[:, :] = 0.0
    e = 0.0
    for c in range(info[I_COUNT]):
        i = nl_i[c]
        j = nl_j[c]
        dx = pos[j, 0] - pos[i, 0] + nl_n[c, 0] * lx
        dy = pos[j, 1] - pos[i, 1] + nl_n[c, 1] * ly
        dz = pos[j, 2] - pos[i, 2] + nl_n[c, 2] * lz
        s = 0.5 * (diam[i] + diam[j])
        r2 = dx * dx + dy * dy + dz * dz
        slot = nl_slot[c]
        if r2 >= s * s:
            if slot >= 0:  # separated: forget the tangential spring
                hist_j[slot] = -1
                hist_u[slot, 0] = 0.0
                hist_u[slot, 1] = 0.0
                hist_u[slot, 2] = 0.0
                nl_slot[c] = -1
            continue
        r = np.sqrt(r2)
        inv_r = 1.0 / r
        nx = dx * inv_r
        ny = dy * inv_r
        nz = dz * inv_r
        kn = 1.0 / (s * s)
        delta = s - r
        e += 0.5 * kn * delta * delta
        fn = kn * delta
        ai = 0.5 * (diam[i] - delta)
        aj = 0.5 * (diam[j] - delta)
        if eta > 0.0:
            fn -= eta * ((vel[j, 0] - vel[i, 0]) * nx + (vel[j, 1] - vel[i, 1]) * ny
                         + (vel[j, 2] - vel[i, 2]) * nz)
            if fn < 0.0:
                fn = 0.0
        if slot < 0:  # a new contact: u_t starts at zero
            slot = _claim_slot(i, j, nl_n, c, cap, hist_j, hist_n, hist_u, info)
            nl_slot[c] = slot
            ux = 0.0
            uy = 0.0
            uz = 0.0
        else:
            ux = hist_u[slot, 0]
            uy = hist_u[slot, 1]
            uz = hist_u[slot, 2]
            # carry onto the new tangent plane, keeping |u_t|
            un = ux * nx + uy * ny + uz * nz
            if un != 0.0:
                m0 = ux * ux + uy * uy + uz * uz
                ux -= un * nx
                uy -= un * ny
                uz -= un * nz
                m1 = ux * ux + uy * uy + uz * uz
                sc = np.sqrt(m0 / m1) if m1 > 0.0 else 0.0
                ux *= sc
                uy *= sc
                uz *= sc
            # relative tangential displacement of the contact points (j against i)
            gx, gy, gz = _slip(dpos, drot, i, j, ai, aj, nx, ny, nz)
            ux += gx
            uy += gy
            uz += gz
        kt = ktr * kn
        fmax = mu * kn * delta  # the spring obeys the static (elastic) bound
        uu = ux * ux + uy * uy + uz * uz
        if kt * kt * uu > fmax * fmax:  # slide: back onto the Coulomb sphere
            sc = fmax / (kt * np.sqrt(uu))
            ux *= sc
            uy *= sc
            uz *= sc
        ftx = -kt * ux
        fty = -kt * uy
        ftz = -kt * uz
        if eta > 0.0:
            gx, gy, gz = _slip(vel, omega, i, j, ai, aj, nx, ny, nz)
            ftx -= eta * gx
            fty -= eta * gy
            ftz -= eta * gz
            fmax = mu * fn   # the applied force obeys the bound with the dashpot
            fm = np.sqrt(ftx * ftx + fty * fty + ftz * ftz)
            if fm > fmax:
                sc = fmax / fm
                ftx *= sc
                fty *= sc
                ftz *= sc
        if slot >= 0:
            hist_u[slot, 0] = ux
            hist_u[slot, 1] = uy
            hist_u[slot, 2] = uz
        e += 0.5 * kt * (ux * ux + uy * uy + uz * uz)
        fx = fn * nx + ftx
        fy = fn * ny + fty
        fz = fn * nz + ftz
        F[i, 0] -= fx
        F[i, 1] -= fy
        F[i, 2] -= fz
        F[j, 0] += fx
        F[j, 1] += fy
        F[j, 2] += fz
        # n x f_t; T_i = -a_i n x f_t, T_j = -a_j n x f_t
        tx = ny * ftz - nz * fty
        ty = nz * ftx - nx * ftz
        tz = nx * fty - ny * ftx
        T[i, 0] -= ai * tx
        T[i, 1] -= ai * ty
        T[i, 2] -= ai * tz
        T[j, 0] -= aj * tx
        T[j, 1] -= aj * ty
        T[j, 2] -= aj * tz
    return e


# --------------------------------------------------------------------------
# state <-> stored history, and the Python references
# --------------------------------------------------------------------------
def new_state_3d(n: int, history: dict | None = None, positions=None, box=None) -> tuple:
    """Empty history table and neighbour list for n spheres; filled from a
    stored ``history`` (which refers to ``positions`` and ``box``) if given."""
    state = (np.full(n * SLOTS_3D, -1, dtype=np.int64), np.zeros((n * SLOTS_3D, 3), dtype=np.int64),
             np.zeros((n * SLOTS_3D, 3)), np.zeros(n * NEIGHBORS_3D, dtype=np.int64),
             np.zeros(n * NEIGHBORS_3D, dtype=np.int64), np.zeros((n * NEIGHBORS_3D, 3), dtype=np.int64),
             np.full(n * NEIGHBORS_3D, -1, dtype=np.int64), np.zeros((n + 1, 3)),
             np.zeros(3, dtype=np.int64))
    if history is not None and len(history["u_t"]):
        pos = np.asarray(positions, dtype=np.float64)
        box = np.asarray(box, dtype=np.float64)
        pairs = np.asarray(history["pairs"], dtype=np.int64).reshape(-1, 2)
        shifts = np.asarray(history["shifts"], dtype=np.int64).reshape(-1, 3)
        u = np.asarray(history["u_t"], dtype=np.float64).reshape(-1, 3)
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        image = np.rint((minimum_image(d, box) + shifts * box - d) / box).astype(np.int64)
        fill = np.zeros(n, dtype=np.int64)
        for (i, j), im, ut in zip(pairs, image, u):
            if fill[i] >= SLOTS_3D:
                raise ValueError(f"sphere {i} has more than {SLOTS_3D} stored contacts")
            k = i * SLOTS_3D + fill[i]
            state[0][k], state[1][k], state[2][k] = j, im, ut
            fill[i] += 1
    return state


def history_of_3d(state: tuple, positions, box) -> dict:
    """The table as ``{pairs (k, 2), shifts (k, 3), u_t (k, 3)}`` (find_contacts
    convention, sorted by (i, j, shift)); ``positions`` are those it refers to."""
    hist_j, hist_n, hist_u = state[0], state[1], state[2]
    k = np.flatnonzero(hist_j >= 0)
    i = k // SLOTS_3D
    j = hist_j[k]
    pos = np.asarray(positions, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    d = pos[j] - pos[i]
    shifts = np.rint((d + hist_n[k] * box - minimum_image(d, box)) / box).astype(np.int64).reshape(-1, 3)
    pairs = np.stack([i, j], axis=1).astype(np.int64).reshape(-1, 2)
    order = np.lexsort((shifts[:, 2], shifts[:, 1], shifts[:, 0], pairs[:, 1], pairs[:, 0]))
    return {"pairs": pairs[order], "shifts": shifts[order], "u_t": hist_u[k][order].reshape(-1, 3).copy()}


def stored_u(history: dict | None, pairs: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """u_t (k, 3) of each contact (pairs, shifts) from a stored history; 0 where it has none."""
    u = np.zeros((len(pairs), 3))
    if history is None or len(history["u_t"]) == 0:
        return u
    keys = np.concatenate([np.asarray(history["pairs"]), np.asarray(history["shifts"])], axis=1)
    index = {tuple(int(x) for x in row): k for k, row in enumerate(keys)}
    hu = np.asarray(history["u_t"], dtype=np.float64).reshape(-1, 3)
    for k, row in enumerate(np.concatenate([pairs, shifts], axis=1)):
        hit = index.get(tuple(int(x) for x in row))
        if hit is not None:
            u[k] = hu[hit]
    return u


def contact_forces_3d(params, packing, sliding_rtol: float) -> dict:
    """Static per-contact forces of a sphere packing: f_n = (1 - r/s)/s and the
    tangential force vector f_t = -k_t u_t (k, 3) from the stored history
    (lab frame, force on j); ``sliding`` when |f_t| >= mu f_n (1 - sliding_rtol)."""
    pairs, shifts, branch, dist = find_contacts(packing.positions, packing.diameters, packing.box)
    s = 0.5 * (packing.diameters[pairs[:, 0]] + packing.diameters[pairs[:, 1]])
    f_n = (1.0 - dist / s) / s
    u = stored_u(packing.history, pairs, shifts)
    f_t = -(params.kt_ratio / s ** 2)[:, None] * u
    mu = params.mu
    mag = np.sqrt(np.sum(f_t * f_t, axis=1))
    sliding = (mag >= mu * f_n * (1.0 - sliding_rtol)) if math.isfinite(mu) else np.zeros(len(f_n), bool)
    return {"pairs": pairs, "shifts": shifts, "distances": dist, "f_n": f_n, "f_t": f_t,
            "sliding": sliding & (f_n > 0)}


def energy_3d(params, packing) -> float:
    """V = sum_c (k_n delta^2 + k_t |u_t|^2) / 2 of a stored sphere packing."""
    cf = contact_forces_3d(params, packing, 0.0)
    s = 0.5 * (packing.diameters[cf["pairs"][:, 0]] + packing.diameters[cf["pairs"][:, 1]])
    kt = params.kt_ratio / s ** 2
    ft2 = np.sum(cf["f_t"] ** 2, axis=1)
    return float(np.sum(0.5 * (1.0 - cf["distances"] / s) ** 2 + 0.5 * ft2 / kt))
