"""FIRE for spheres: the 3D relax functions of :mod:`plugins.minimizers.fire`
(``Fire.kernel(law, dim=3)`` hands them out; the 2D ones are untouched).

The algorithm, its parameters and its convergence test are those of the 2D
module: FIRE 2.0 (semi-implicit Euler, half-step back-off on uphill motion,
minimum time step), converged when the largest force component falls below
``max(ftol sqrt(2 V / N), ftol_abs)``.  Positions are (N, 3).

Rotations (:func:`fire_relax_rot_3d`): angular velocities omega (N, 3) and
torques T (N, 3); the FIRE vector is the mass-weighted generalised velocity
(v, sqrt(I) omega) with generalised force (F, T / sqrt(I)), so the power is
F.v + T.omega.  I_i = c d_i^2 / 4 with c the law's
:meth:`framework.interfaces.ContactLaw.inertia_factor` (2/5 for solid
spheres), passed as the last entry of the parameter array (:data:`INERTIA`).
``theta`` (N, 3) accumulates the rotation vectors omega dt of every update
(including the back-off), the same increments the law's history advances
with.  Frictional convergence: the largest force component and largest
torque component over the radius, |T_i,k| / (d_i / 2), below the tolerance
*and* the rms generalised speed sqrt(2K/N) below it too (a creeping state
is not static), as in 2D.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from plugins.minimizers.fire import _max_abs, fire_params

INERTIA = 11  # entry of the parameter array after the 2D ones: c in I = c m (d/2)^2


@njit(cache=True)
def max_force_torque_3d(F, T, diam):
    """Largest force component and torque component over the radius."""
    m = _max_abs(F)
    for i in range(T.shape[0]):
        r = 0.5 * diam[i]
        for k in range(3):
            v = abs(T[i, k]) / r
            if v > m:
                m = v
    return m


@njit(cache=True)
def speed2_3d(v, w, inertia):
    """sum_i |v_i|^2 + I_i |omega_i|^2, twice the kinetic energy (mass 1)."""
    k2 = 0.0
    for i in range(v.shape[0]):
        for k in range(3):
            k2 += v[i, k] * v[i, k] + inertia[i] * w[i, k] * w[i, k]
    return k2


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def fire_relax_3d(force_kernel, pos, diam, box, lp, mp, floor):
    """Relax ``pos`` (N, 3) in place; returns (energy, max_force, steps, status),
    status 0 converged, 1 V/N below ``floor``, 2 step limit."""
    n = pos.shape[0]
    dt0, dt_max, dt_min, n_min, f_inc, f_dec, alpha0, f_alpha, ftol, ftol_abs, max_steps = fire_params(mp)
    F = np.empty_like(pos)
    v = np.zeros_like(pos)
    e = force_kernel(pos, diam, box, lp, F)
    dt = dt0
    alpha = alpha0
    n_pos = 0
    for step in range(max_steps + 1):
        power = 0.0
        vv = 0.0
        ff = 0.0
        fmax = 0.0
        for i in range(n):
            fx, fy, fz = F[i, 0], F[i, 1], F[i, 2]
            power += fx * v[i, 0] + fy * v[i, 1] + fz * v[i, 2]
            vv += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
            ff += fx * fx + fy * fy + fz * fz
            fmax = max(fmax, abs(fx), abs(fy), abs(fz))
        if e / n < floor:
            return e, fmax, step, 1
        tol = max(ftol * np.sqrt(2.0 * e / n), ftol_abs)
        if fmax < tol:
            return e, fmax, step, 0
        if step == max_steps:
            break
        if power > 0.0:
            n_pos += 1
            if n_pos > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
            keep = 1.0 - alpha
            mix = alpha * np.sqrt(vv / ff) if ff > 0.0 else 0.0
        else:
            # uphill: step back half a step (FIRE 2.0), stop, restart slowly
            n_pos = 0
            dt = max(dt * f_dec, dt_min)
            alpha = alpha0
            for i in range(n):
                for k in range(3):
                    pos[i, k] -= 0.5 * dt * v[i, k]
            keep = 0.0
            mix = 0.0
        for i in range(n):
            for k in range(3):
                vk = keep * v[i, k] + mix * F[i, k] + dt * F[i, k]
                v[i, k] = vk
                pos[i, k] += dt * vk
        e = force_kernel(pos, diam, box, lp, F)
    return e, _max_abs(F), max_steps, 2


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def fire_relax_rot_3d(force_kernel, pos, theta, diam, box, lp, state, mp, floor):
    """FIRE with rotations (omega (N, 3)) and a history-carrying law.

    Relaxes ``pos`` and ``theta`` (both (N, 3)) in place; returns (energy,
    max_force, steps, status) with status 0 converged, 1 below floor, 2 step
    limit, 3 the law's state overflowed.
    """
    n = pos.shape[0]
    dt0, dt_max, dt_min, n_min, f_inc, f_dec, alpha0, f_alpha, ftol, ftol_abs, max_steps = fire_params(mp)
    c = mp[INERTIA]
    inertia = np.empty(n)
    for i in range(n):
        inertia[i] = c * diam[i] * diam[i] / 4.0
    F = np.zeros_like(pos)
    T = np.zeros_like(pos)
    v = np.zeros_like(pos)
    w = np.zeros_like(pos)
    dpos = np.zeros_like(pos)
    dth = np.zeros_like(pos)
    info = state[-1]
    e = force_kernel(pos, v, w, dpos, dth, diam, box, lp, state, F, T)
    dt = dt0
    alpha = alpha0
    n_pos = 0
    for step in range(max_steps + 1):
        fmax = max_force_torque_3d(F, T, diam)
        if info[1] != 0:
            return e, fmax, step, 3
        if e / n < floor:
            return e, fmax, step, 1
        tol = max(ftol * np.sqrt(2.0 * e / n), ftol_abs)
        if fmax < tol and speed2_3d(v, w, inertia) < n * tol * tol:
            return e, fmax, step, 0
        if step == max_steps:
            break
        power = 0.0
        for i in range(n):
            for k in range(3):
                power += F[i, k] * v[i, k] + T[i, k] * w[i, k]
        if power > 0.0:
            n_pos += 1
            if n_pos > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            # uphill: step back half a step (FIRE 2.0), stop, restart slowly
            n_pos = 0
            dt = max(dt * f_dec, dt_min)
            alpha = alpha0
            for i in range(n):
                for k in range(3):
                    pos[i, k] -= 0.5 * dt * v[i, k]
                    dpos[i, k] -= 0.5 * dt * v[i, k]
                    v[i, k] = 0.0
                    theta[i, k] -= 0.5 * dt * w[i, k]
                    dth[i, k] -= 0.5 * dt * w[i, k]
                    w[i, k] = 0.0
        # semi-implicit Euler, then FIRE mixing over (v, sqrt(I) omega)
        vv = 0.0
        ff = 0.0
        for i in range(n):
            for k in range(3):
                v[i, k] += dt * F[i, k]
                w[i, k] += dt * T[i, k] / inertia[i]
                vv += v[i, k] * v[i, k] + inertia[i] * w[i, k] * w[i, k]
                ff += F[i, k] * F[i, k] + T[i, k] * T[i, k] / inertia[i]
        mix = alpha * np.sqrt(vv / ff) if ff > 0.0 else 0.0
        for i in range(n):
            for k in range(3):
                v[i, k] = (1.0 - alpha) * v[i, k] + mix * F[i, k]
                pos[i, k] += dt * v[i, k]
                dpos[i, k] += dt * v[i, k]
                w[i, k] = (1.0 - alpha) * w[i, k] + mix * T[i, k] / inertia[i]
                theta[i, k] += dt * w[i, k]
                dth[i, k] += dt * w[i, k]
        e = force_kernel(pos, v, w, dpos, dth, diam, box, lp, state, F, T)
        dpos[:, :] = 0.0
        dth[:, :] = 0.0
    return e, max_force_torque_3d(F, T, diam), max_steps, 3 if info[1] != 0 else 2
