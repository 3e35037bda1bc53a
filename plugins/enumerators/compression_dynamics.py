"""Newtonian and Langevin dynamics of a cell compressed at a constant rate:
the numba core of :mod:`plugins.enumerators.protocols`.

Units: mass 1 for every particle, k_n = 1 / s^2 (the contact laws), time in
sqrt(m / k_n) (small-small contacts, s = 1), energy in k_n s^2 (the energy
scale of the laws; V/N of the jamming window is ~1e-16 of it).

Integrator, one step of length dt (BAOAB splitting, Leimkuhler & Matthews,
Appl. Math. Res. Express 2013, 34), for translations v and, for laws with
rotations, angular velocities w (moment of inertia I_i per particle)::

    B  v += (dt/2) F,            w += (dt/2) T / I
    A  x += (dt/2) v,            theta += (dt/2) w
    O  v  = c v + sqrt((1 - c^2) T_bath) xi,
       w  = c w + sqrt((1 - c^2) T_bath / I) xi'      c = exp(-gamma dt)
    A  x += (dt/2) v,            theta += (dt/2) w
       (affine compression of the cell, below)
       F, T = kernel(...)        one force evaluation per step
    B  v += (dt/2) F,            w += (dt/2) T / I

xi, xi' are independent standard normal numbers, one per degree of freedom
and step, drawn inside numba from the trial's ``numpy.random.Generator``
(numba draws the same stream numpy would), so a trial is a pure function of
its seed whatever process runs it.  With ``T_bath = 0`` no number is drawn
and O is exact viscous background damping v -> exp(-gamma dt) v (on
rotations too); with ``gamma = 0`` and ``T_bath = 0`` the step is plain
velocity Verlet (B A A B = kick, drift, kick), which conserves
E = K + V to O(dt^2) for conservative and sticking contacts.  O leaves the
Maxwell-Boltzmann distribution at T_bath invariant exactly, so a Langevin
run samples <v_k^2> = T_bath and <I w^2> = T_bath per degree of freedom up to
O(dt^2) (tests/test_protocols.py measures both).  The law's kernel receives
the velocities after O (for a contact dashpot) and the displacements and
rotations of the whole step (for the tangential history).

Compression: affine, at a constant rate of the packing fraction,
phi(t) = phi_start + rate t.  After the drifts of each step the cell side
becomes L(t) = L_0 (phi_start / phi(t))^(1/d) and every position is scaled
by the ratio of new to old side (a homogeneous deformation of the whole
periodic cell, no walls).  Velocities are peculiar velocities (relative to
the affine flow) and are not scaled.  The affine displacement of a pair is
(s - 1) r_ij, parallel to r_ij: it loads the normal springs only and adds
nothing to the tangential history, as in the quasi-static protocol's
:func:`plugins.enumerators.jamming.rescale`.

One call runs ``max_steps`` steps, or fewer when phi reaches ``phi_max``
(status ``PHI_MAX``) or the law's state overflows (``OVERFLOW``); the
protocols call it once per probe interval and decide between calls whether
the packing has jammed (:mod:`plugins.enumerators.protocols`).

Dimension: loops run over ``pos.shape[1]`` and the box's entries; the
rotational arrays of a law (``theta``, ``omega``, torques) are handled as
(N, r) views with r = size / N, so one code serves r = 1 (disks) and r = 3
(spheres, once the 3D kernel contract hands out vector angular velocities).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

INTERVAL, PHI_MAX, OVERFLOW = range(3)
STAGE_STATUS = ("interval_done", "phi_max_reached", "capacity_exceeded")
# the float64 parameter array of the dynamic stage
DT, GAMMA, T_BATH, RATE, PHI_STOP_MAX, MAX_STEPS = range(6)


def moment_of_inertia(diameters: np.ndarray, dim: int) -> np.ndarray:
    """I of a uniform disk (m d^2 / 8) in 2D, of a uniform solid sphere
    (2/5 m r^2 = m d^2 / 10) in 3D; mass 1."""
    d = np.asarray(diameters, dtype=np.float64)
    if dim == 2:
        return d * d / 8.0
    if dim == 3:
        return d * d / 10.0
    raise ValueError(f"moment of inertia for d = 2 or 3 only, got d = {dim}")


@njit(cache=True)
def volume_fraction(diam, box):
    """Volume fraction of balls of diameters ``diam`` in the periodic cell ``box`` (any d)."""
    d = box.shape[0]
    unit = math.pi ** (0.5 * d) / math.gamma(0.5 * d + 1.0)   # volume of the unit d-ball
    vol = 0.0
    for i in range(diam.shape[0]):
        vol += unit * (0.5 * diam[i]) ** d
    cell = 1.0
    for k in range(d):
        cell *= box[k]
    return vol / cell


@njit(cache=True)
def affine_to(pos, box, box0, phi0, phi):
    """Scale the cell to side box0 (phi0 / phi)^(1/d) and the positions with it."""
    d = box.shape[0]
    f = (phi0 / phi) ** (1.0 / d)
    ratio = box0[0] * f / box[0]
    for k in range(d):
        box[k] = box0[k] * f
    for i in range(pos.shape[0]):
        for k in range(pos.shape[1]):
            pos[i, k] *= ratio


@njit(cache=True, inline="always")
def _kick(v, f, h, inv_m):
    """v += h f / m for (N, r) arrays; inv_m per particle."""
    for i in range(v.shape[0]):
        for k in range(v.shape[1]):
            v[i, k] += h * f[i, k] * inv_m[i]


@njit(cache=True, inline="always")
def _drift(x, dx, v, h):
    for i in range(x.shape[0]):
        for k in range(x.shape[1]):
            x[i, k] += h * v[i, k]
            dx[i, k] += h * v[i, k]


@njit(cache=True, inline="always")
def _move(x, v, h):
    for i in range(x.shape[0]):
        for k in range(x.shape[1]):
            x[i, k] += h * v[i, k]


@njit(cache=True, inline="always")
def _bath(v, c, t_bath, inv_m, rng):
    """The O step: v -> c v + sqrt((1 - c^2) T / m) xi (no draw when T = 0)."""
    if t_bath > 0.0:
        s = math.sqrt((1.0 - c * c) * t_bath)
        for i in range(v.shape[0]):
            si = s * math.sqrt(inv_m[i])
            for k in range(v.shape[1]):
                v[i, k] = c * v[i, k] + si * rng.standard_normal()
    elif c != 1.0:
        for i in range(v.shape[0]):
            for k in range(v.shape[1]):
                v[i, k] *= c


@njit(cache=True, inline="always")
def _twice_kinetic(v, inertia):
    s = 0.0
    for i in range(v.shape[0]):
        for k in range(v.shape[1]):
            s += inertia[i] * v[i, k] * v[i, k]
    return s


@njit(cache=True, inline="always")
def _step_params(dp):
    """(dt, dt/2, c = exp(-gamma dt), T_bath, rate, steps) from the parameter array."""
    dt = dp[DT]
    return dt, 0.5 * dt, math.exp(-dp[GAMMA] * dt), dp[T_BATH], dp[RATE], int(dp[MAX_STEPS])


@njit(cache=True, inline="always")
def _compress(pos, box, box0, phi0, dphi):
    """The cell (and positions) at phi0 + dphi, from the side box0 at phi0; returns the new phi."""
    phi = phi0 + dphi
    affine_to(pos, box, box0, phi0, phi)
    return phi


@njit(cache=True)
def thermal_start(vel, omega, inertia, t_bath, rng):
    """Maxwell-Boltzmann velocities at ``t_bath`` (in place; nothing drawn at 0)."""
    n = vel.shape[0]
    ones = np.ones(n)
    w = omega.reshape((n, omega.size // n))
    inv_i = 1.0 / inertia
    _bath(vel, 0.0, t_bath, ones, rng)
    _bath(w, 0.0, t_bath, inv_i, rng)


@njit(cache=False)  # takes a kernel argument; cached through framework.jit.bind
def dynamics_rot(force_kernel, pos, vel, theta, omega, diam, box, lp, state, F, T, inertia, dp, rng):
    """``dp[MAX_STEPS]`` steps of the BAOAB dynamics of a law with rotations
    while the cell is compressed at ``dp[RATE]`` (module docstring).

    ``F``/``T`` hold the forces and torques of the entry state and hold those
    of the exit state on return.  Returns (status, V, K, steps, phi):
    INTERVAL (all steps done), PHI_MAX (phi reached ``dp[PHI_STOP_MAX]``
    first), OVERFLOW (the law's state overflowed).  With ``dp[RATE] = 0``
    the cell is fixed (the tests' energy and temperature runs)."""
    n = pos.shape[0]
    dt, h, c, t_bath, rate, max_steps = _step_params(dp)
    r = omega.size // n
    w = omega.reshape((n, r))
    th = theta.reshape((n, r))
    tq = T.reshape((n, r))
    dpos = np.zeros_like(pos)
    dth = np.zeros_like(theta)
    dthr = dth.reshape((n, r))
    ones = np.ones(n)
    inv_i = 1.0 / inertia
    box0 = box.copy()
    phi0 = volume_fraction(diam, box)
    phi = phi0
    info = state[-1]
    e = 0.0
    kin = 0.5 * (_twice_kinetic(vel, ones) + _twice_kinetic(w, inertia))
    for step in range(max_steps):
        _kick(vel, F, h, ones)
        _kick(w, tq, h, inv_i)
        _drift(pos, dpos, vel, h)
        _drift(th, dthr, w, h)
        _bath(vel, c, t_bath, ones, rng)
        _bath(w, c, t_bath, inv_i, rng)
        _drift(pos, dpos, vel, h)
        _drift(th, dthr, w, h)
        if rate > 0.0:
            phi = _compress(pos, box, box0, phi0, rate * dt * (step + 1))
        e = force_kernel(pos, vel, omega, dpos, dth, diam, box, lp, state, F, T)
        dpos[:, :] = 0.0
        dth[:] = 0.0
        _kick(vel, F, h, ones)
        _kick(w, tq, h, inv_i)
        if info[1] != 0:
            return OVERFLOW, e, kin, step + 1, phi
        kin = 0.5 * (_twice_kinetic(vel, ones) + _twice_kinetic(w, inertia))
        if rate > 0.0 and phi >= dp[PHI_STOP_MAX]:
            return PHI_MAX, e, kin, step + 1, phi
    return INTERVAL, e, kin, max_steps, phi


@njit(cache=False)  # takes a kernel argument; cached through framework.jit.bind
def dynamics(force_kernel, pos, vel, diam, box, lp, F, dp, rng):
    """:func:`dynamics_rot` for a conservative law (translations only, the
    frictionless kernel contract ``kernel(pos, diam, box, lp, F) -> V``)."""
    n = pos.shape[0]
    dt, h, c, t_bath, rate, max_steps = _step_params(dp)
    ones = np.ones(n)
    box0 = box.copy()
    phi0 = volume_fraction(diam, box)
    phi = phi0
    e = 0.0
    kin = 0.5 * _twice_kinetic(vel, ones)
    for step in range(max_steps):
        _kick(vel, F, h, ones)
        _move(pos, vel, h)
        _bath(vel, c, t_bath, ones, rng)
        _move(pos, vel, h)
        if rate > 0.0:
            phi = _compress(pos, box, box0, phi0, rate * dt * (step + 1))
        e = force_kernel(pos, diam, box, lp, F)
        _kick(vel, F, h, ones)
        kin = 0.5 * _twice_kinetic(vel, ones)
        if rate > 0.0 and phi >= dp[PHI_STOP_MAX]:
            return PHI_MAX, e, kin, step + 1, phi
    return INTERVAL, e, kin, max_steps, phi
