"""Damped molecular dynamics: velocity Verlet with viscous damping on
translation and rotation (mass 1, moment of inertia d^2 / 8).

Equations of motion: dv/dt = F - gamma v, domega/dt = T / I - gamma_rot omega,
integrated by the damped velocity Verlet scheme

    v(t + dt/2)  = v(t) + (dt/2) (F(t) - gamma v(t))
    x(t + dt)    = x(t) + dt v(t + dt/2)
    v(t + dt)    = (v(t + dt/2) + (dt/2) F(t + dt)) / (1 + gamma dt / 2)

(and the same for theta, omega), which is the plain velocity Verlet of
LAMMPS' ``fix nve/sphere`` when gamma = gamma_rot = 0.  The law's kernel
receives the half-step velocities (for a contact dashpot) and the
displacement of each step (for the tangential history).

Convergence, as for FIRE (see :mod:`plugins.minimizers.fire`): the largest
force component (and |T_i| / (d_i / 2) for laws with rotations) below
``max(ftol sqrt(2 V / N), ftol_abs)`` and the rms (generalised) speed
sqrt(2K/N) below the same tolerance.  Frictionless laws get a
translation-only integrator with the frictionless kernel contract: no
angular velocities or history are allocated for them.

Defaults: dt = 0.1 (velocity Verlet is stable for omega dt < 2; the stiffest
contact modes have omega ~ 3.5 with k_t / k_n = 2/7, ~5 with k_t / k_n = 1);
gamma = 0.3, a compromise between the fast contact modes (critically damped
at gamma ~ 2 omega) and the soft modes near jamming (underdamped either way).

Spheres: ``DampedMD.kernel(law, dim=3)`` hands out the 3D integrators of
:mod:`plugins.minimizers.damped_md_3d` (angular velocities (N, 3), the law's
moment of inertia); the functions here serve disks only.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from pydantic import Field

from framework.interfaces import ContactLaw, Minimizer, Params
from framework.plugins import hookimpl
from plugins.minimizers.fire import _max_abs, _max_force_torque

DT, GAMMA, GAMMA_ROT, FTOL, FTOL_ABS, MAX_STEPS = range(6)


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def md_steps(force_kernel, pos, vel, theta, omega, diam, box, lp, state, F, T, dt, gamma, gamma_rot,
             n_steps):
    """``n_steps`` damped velocity-Verlet steps of a law with rotations.

    ``F``/``T`` must hold the forces of the current state on entry and hold
    those of the final state on exit; returns the final energy."""
    n = pos.shape[0]
    inv_i = np.empty(n)
    for i in range(n):
        inv_i[i] = 8.0 / (diam[i] * diam[i])
    dpos = np.zeros_like(pos)
    dth = np.zeros(n)
    h = 0.5 * dt
    ct = 1.0 / (1.0 + h * gamma)
    cr = 1.0 / (1.0 + h * gamma_rot)
    e = 0.0
    for _ in range(n_steps):
        for i in range(n):
            for k in range(2):
                vel[i, k] += h * (F[i, k] - gamma * vel[i, k])
                dpos[i, k] = dt * vel[i, k]
                pos[i, k] += dpos[i, k]
            omega[i] += h * (T[i] * inv_i[i] - gamma_rot * omega[i])
            dth[i] = dt * omega[i]
            theta[i] += dth[i]
        e = force_kernel(pos, vel, omega, dpos, dth, diam, box, lp, state, F, T)
        for i in range(n):
            for k in range(2):
                vel[i, k] = (vel[i, k] + h * F[i, k]) * ct
            omega[i] = (omega[i] + h * T[i] * inv_i[i]) * cr
    return e


@njit(cache=True)
def _tolerance(e, n, ftol, ftol_abs):
    tol = ftol * np.sqrt(2.0 * e / n)
    return tol if tol > ftol_abs else ftol_abs


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def damped_relax_rot(force_kernel, pos, theta, diam, box, lp, state, mp, floor):
    """Relax a law with rotations and history; (energy, max_force, steps, status)."""
    n = pos.shape[0]
    dt = mp[DT]
    gamma = mp[GAMMA]
    gamma_rot = mp[GAMMA_ROT]
    max_steps = int(mp[MAX_STEPS])
    F = np.zeros_like(pos)
    T = np.zeros(n)
    vel = np.zeros_like(pos)
    omega = np.zeros(n)
    info = state[-1]
    e = force_kernel(pos, vel, omega, np.zeros_like(pos), np.zeros(n), diam, box, lp, state, F, T)
    for step in range(max_steps + 1):
        fmax = _max_force_torque(F, T, diam)
        if info[1] != 0:
            return e, fmax, step, 3
        if e / n < floor:
            return e, fmax, step, 1
        tol = _tolerance(e, n, mp[FTOL], mp[FTOL_ABS])
        if fmax < tol:
            kin2 = 0.0
            for i in range(n):
                kin2 += vel[i, 0] ** 2 + vel[i, 1] ** 2 + diam[i] * diam[i] / 8.0 * omega[i] ** 2
            if kin2 < n * tol * tol:
                return e, fmax, step, 0
        if step == max_steps:
            break
        e = md_steps(force_kernel, pos, vel, theta, omega, diam, box, lp, state, F, T, dt, gamma,
                     gamma_rot, 1)
    return e, _max_force_torque(F, T, diam), max_steps, 3 if info[1] != 0 else 2


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def damped_relax(force_kernel, pos, diam, box, lp, mp, floor):
    """Relax a conservative law (translations only); frictionless contract."""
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
                kin2 += vel[i, 0] ** 2 + vel[i, 1] ** 2
            if kin2 < n * tol * tol:
                return e, fmax, step, 0
        if step == max_steps:
            break
        for i in range(n):
            for k in range(2):
                vel[i, k] += h * (F[i, k] - gamma * vel[i, k])
                pos[i, k] += dt * vel[i, k]
        e = force_kernel(pos, diam, box, lp, F)
        for i in range(n):
            for k in range(2):
                vel[i, k] = (vel[i, k] + h * F[i, k]) * ct
    return e, _max_abs(F), max_steps, 2


class DampedMDParams(Params):
    dt: float = Field(0.1, gt=0.0, le=0.5, description="time step in units of sqrt(m / k_n)")
    gamma: float = Field(0.3, ge=0.0, description="viscous damping rate of translations")
    gamma_rot: float = Field(0.3, ge=0.0, description="viscous damping rate of rotations")
    ftol: float = Field(1e-5, gt=0, lt=1, description="force tolerance relative to sqrt(2V/N)")
    ftol_abs: float = Field(1e-14, gt=0, description="absolute force tolerance floor")
    max_steps: int = Field(2_000_000, ge=1)


class DampedMD(Minimizer):
    """Velocity Verlet with viscous damping, with rotations when the law needs them."""

    name = "damped_md"
    Params = DampedMDParams

    def kernel(self, law: ContactLaw, dim: int = 2):
        self.require_support(law)
        self.require_dimension(law, dim)
        p = self.params
        mp = np.array([p.dt, p.gamma, p.gamma_rot, p.ftol, p.ftol_abs, p.max_steps], dtype=np.float64)
        if dim == 3:  # spheres: plugins/minimizers/damped_md_3d.py
            from plugins.minimizers import damped_md_3d
            if law.needs_rotation:
                return damped_md_3d.damped_relax_rot_3d, np.append(mp, law.inertia_factor(3))
            return damped_md_3d.damped_relax_3d, mp
        return (damped_relax_rot if law.needs_rotation else damped_relax), mp


@hookimpl
def families_plugins():
    return [DampedMD]
