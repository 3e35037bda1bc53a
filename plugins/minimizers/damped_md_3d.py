"""Damped molecular dynamics for spheres: the 3D integrators of
:mod:`plugins.minimizers.damped_md` (``DampedMD.kernel(law, dim=3)`` hands
them out; the 2D ones are untouched).

The same damped velocity Verlet scheme as in 2D,

    v(t + dt/2)  = v(t) + (dt/2) (F(t) - gamma v(t))
    x(t + dt)    = x(t) + dt v(t + dt/2)
    v(t + dt)    = (v(t + dt/2) + (dt/2) F(t + dt)) / (1 + gamma dt / 2)

with positions and velocities (N, 3) and, for laws with rotations, angular
velocities omega (N, 3) driven by torques T (N, 3) through I_i = c d_i^2 / 4,
c the law's :meth:`framework.interfaces.ContactLaw.inertia_factor` (2/5,
solid spheres; the last entry :data:`INERTIA` of the parameter array).  With
gamma = gamma_rot = 0 it is LAMMPS' plain ``fix nve/sphere``.  The law's
kernel gets the half-step velocities (dashpot) and each step's displacements
dx = dt v(t + dt/2) and rotation vectors dtheta = dt omega(t + dt/2) (the
history increment); ``theta`` (N, 3) accumulates the latter.  Convergence as
in 2D, with the largest torque component over the radius.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from plugins.minimizers.damped_md import DT, FTOL, FTOL_ABS, GAMMA, GAMMA_ROT, MAX_STEPS, _tolerance
from plugins.minimizers.fire import _max_abs
from plugins.minimizers.fire_3d import max_force_torque_3d, speed2_3d

INERTIA = 6  # entry of the parameter array after the 2D ones: c in I = c m (d/2)^2


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def md_steps_3d(force_kernel, pos, vel, theta, omega, diam, box, lp, state, F, T, dt, gamma, gamma_rot,
                n_steps, inertia_factor):
    """``n_steps`` damped velocity-Verlet steps of a law with rotations, spheres
    of moment of inertia ``inertia_factor`` m (d/2)^2.

    ``F``/``T`` must hold the forces and torques of the current state on
    entry and hold those of the final state on exit; returns the final energy."""
    n = pos.shape[0]
    inv_i = np.empty(n)
    for i in range(n):
        inv_i[i] = 4.0 / (inertia_factor * diam[i] * diam[i])
    dpos = np.zeros_like(pos)
    dth = np.zeros_like(pos)
    h = 0.5 * dt
    ct = 1.0 / (1.0 + h * gamma)
    cr = 1.0 / (1.0 + h * gamma_rot)
    e = 0.0
    for _ in range(n_steps):
        for i in range(n):
            for k in range(3):
                vel[i, k] += h * (F[i, k] - gamma * vel[i, k])
                dpos[i, k] = dt * vel[i, k]
                pos[i, k] += dpos[i, k]
                omega[i, k] += h * (T[i, k] * inv_i[i] - gamma_rot * omega[i, k])
                dth[i, k] = dt * omega[i, k]
                theta[i, k] += dth[i, k]
        e = force_kernel(pos, vel, omega, dpos, dth, diam, box, lp, state, F, T)
        for i in range(n):
            for k in range(3):
                vel[i, k] = (vel[i, k] + h * F[i, k]) * ct
                omega[i, k] = (omega[i, k] + h * T[i, k] * inv_i[i]) * cr
    return e


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def damped_relax_rot_3d(force_kernel, pos, theta, diam, box, lp, state, mp, floor):
    """Relax a law with rotations and history; (energy, max_force, steps, status)."""
    n = pos.shape[0]
    dt = mp[DT]
    gamma = mp[GAMMA]
    gamma_rot = mp[GAMMA_ROT]
    c = mp[INERTIA]
    max_steps = int(mp[MAX_STEPS])
    inertia = c * diam * diam / 4.0
    F = np.zeros_like(pos)
    T = np.zeros_like(pos)
    vel = np.zeros_like(pos)
    omega = np.zeros_like(pos)
    info = state[-1]
    e = force_kernel(pos, vel, omega, np.zeros_like(pos), np.zeros_like(pos), diam, box, lp, state, F, T)
    for step in range(max_steps + 1):
        fmax = max_force_torque_3d(F, T, diam)
        if info[1] != 0:
            return e, fmax, step, 3
        if e / n < floor:
            return e, fmax, step, 1
        tol = _tolerance(e, n, mp[FTOL], mp[FTOL_ABS])
        if fmax < tol and speed2_3d(vel, omega, inertia) < n * tol * tol:
            return e, fmax, step, 0
        if step == max_steps:
            break
        e = md_steps_3d(force_kernel, pos, vel, theta, omega, diam, box, lp, state, F, T, dt, gamma,
                        gamma_rot, 1, c)
    return e, max_force_torque_3d(F, T, diam), max_steps, 3 if info[1] != 0 else 2


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def damped_relax_3d(force_kernel, pos, diam, box, lp, mp, floor):
    """Relax a conservative law (translations only, (N, 3)); frictionless contract."""
    n = pos.shape[0]
    dt = mp[DT]
    gamma = mp[GAMMA]
    max_steps = int(mp[MAX_STEPS])
    h = 0.5 * dt
    ct = 1.0 / (1.0 + h * gamma)
    F = np.zeros_like(pos)
    vel = np.zeros_like(pos)
    e = force_kernel(pos, diam, box, lp, F)
    for step in range(max_steps + 1):
        fmax = _max_abs(F)
        if e / n < floor:
            return e, fmax, step, 1
        tol = _tolerance(e, n, mp[FTOL], mp[FTOL_ABS])
        if fmax < tol:
            kin2 = 0.0
            for i in range(n):
                for k in range(3):
                    kin2 += vel[i, k] ** 2
            if kin2 < n * tol * tol:
                return e, fmax, step, 0
        if step == max_steps:
            break
        for i in range(n):
            for k in range(3):
                vel[i, k] += h * (F[i, k] - gamma * vel[i, k])
                pos[i, k] += dt * vel[i, k]
        e = force_kernel(pos, diam, box, lp, F)
        for i in range(n):
            for k in range(3):
                vel[i, k] = (vel[i, k] + h * F[i, k]) * ct
    return e, _max_abs(F), max_steps, 2
