"""FIRE energy minimisation (Bitzek et al. 2006: mixing v -> (1 - a) v + a |v| F^
after each step, dt and a adapted by the sign of the power F.v), with the
FIRE 2.0 corrections of Guenole et al. 2020 (semi-implicit Euler, half-step
back-off on uphill motion, a minimum time step).

Units: mass 1, eps = 1, lengths in small-disk diameters; the stiffest
spring (1/s^2 with s = 1) has period 2 pi, so dt0 = 0.05 is well inside the
stable range and dt_max = 0.5 keeps the semi-implicit Euler stable with
about six contacts per disk.

Convergence: the largest force component falls below
``max(ftol * sqrt(2 V / N), ftol_abs)``.  The relative part scales with the
typical contact force (V = sum delta^2 / 2 gives |f| ~ sqrt(2 V / N)), so a
state near the jamming window (V/N ~ 1e-16, |f| ~ 1e-8) is converged to
ftol = 1e-5 of its contact forces, and a strongly compressed one is not
over-relaxed.  ``ftol_abs`` (default 1e-14) sits above the float64
round-off of a force sum in a cell of side ~50 (about 1e-14), so
convergence is reachable for N up to ~1000.

Rotations (laws with ``needs_rotation``, :func:`fire_relax_rot`): the FIRE
vector is the mass-weighted generalised velocity (v, sqrt(I) omega) with
generalised force (F, T / sqrt(I)), I = d^2 / 8, so the power is
F.v + T omega and the mixing acts on translations and rotations together.
The tangential history advances with the displacements of every update,
including the half-step back-off.  Frictional convergence: the largest of
the force components and |T_i| / (d_i / 2) is below the tolerance above
*and* the rms generalised speed sqrt(2K/N) is below the same tolerance
(mass 1 and k_n = 1 make speed and force commensurate), so a state that
is still creeping (slowly sliding contacts) is not taken as static.

Spheres: ``Fire.kernel(law, dim=3)`` hands out the 3D functions of
:mod:`plugins.minimizers.fire_3d` (angular velocities (N, 3), the law's
moment of inertia); the functions here serve disks only.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from pydantic import Field

from framework.interfaces import ContactLaw, Minimizer, Params
from framework.plugins import hookimpl

# indices into the float64 parameter array handed to the kernel
DT0, DT_MAX, DT_MIN, N_MIN, F_INC, F_DEC, ALPHA0, F_ALPHA, FTOL, FTOL_ABS, MAX_STEPS = range(11)


@njit(cache=True)
def fire_params(mp):
    """The FIRE parameter array (``Fire.kernel``) as named values."""
    return (mp[DT0], mp[DT_MAX], mp[DT_MIN], int(mp[N_MIN]), mp[F_INC], mp[F_DEC], mp[ALPHA0],
            mp[F_ALPHA], mp[FTOL], mp[FTOL_ABS], int(mp[MAX_STEPS]))


@njit(cache=True)
def _max_abs(a):
    m = 0.0
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            v = abs(a[i, k])
            if v > m:
                m = v
    return m


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def fire_relax(force_kernel, pos, diam, box, lp, mp, floor):
    """Relax ``pos`` in place; returns (energy, max_force, steps, status).

    status 0: converged; 1: V/N below ``floor`` (state is unjammed here);
    2: step limit reached (not converged).

    Two passes over the particles per step: one for the statistics (power
    F.v, |v|, |F|, max |F_i|), one fusing the FIRE mixing with the
    semi-implicit Euler update.
    """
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
            fx = F[i, 0]
            fy = F[i, 1]
            power += fx * v[i, 0] + fy * v[i, 1]
            vv += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
            ff += fx * fx + fy * fy
            fmax = max(fmax, abs(fx), abs(fy))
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
                pos[i, 0] -= 0.5 * dt * v[i, 0]
                pos[i, 1] -= 0.5 * dt * v[i, 1]
            keep = 0.0
            mix = 0.0
        for i in range(n):
            vx = keep * v[i, 0] + mix * F[i, 0] + dt * F[i, 0]
            vy = keep * v[i, 1] + mix * F[i, 1] + dt * F[i, 1]
            v[i, 0] = vx
            v[i, 1] = vy
            pos[i, 0] += dt * vx
            pos[i, 1] += dt * vy
        e = force_kernel(pos, diam, box, lp, F)
    return e, _max_abs(F), max_steps, 2


@njit(cache=True)
def _max_force_torque(F, T, diam):
    """Largest force component and |torque| / radius."""
    m = _max_abs(F)
    for i in range(T.shape[0]):
        v = abs(T[i]) / (0.5 * diam[i])
        if v > m:
            m = v
    return m


@njit(cache=False)  # takes a kernel argument: see docs/friction.md, 'Compilation'
def fire_relax_rot(force_kernel, pos, theta, diam, box, lp, state, mp, floor):
    """FIRE with rotational degrees of freedom and a history-carrying law.

    Relaxes ``pos`` and ``theta`` in place; returns (energy, max_force,
    steps, status) with status 0 converged, 1 below floor, 2 step limit,
    3 the law's state overflowed.
    """
    n = pos.shape[0]
    dt0, dt_max, dt_min, n_min, f_inc, f_dec, alpha0, f_alpha, ftol, ftol_abs, max_steps = fire_params(mp)

    inertia = np.empty(n)
    for i in range(n):
        inertia[i] = diam[i] * diam[i] / 8.0
    F = np.zeros_like(pos)
    T = np.zeros(n)
    v = np.zeros_like(pos)
    w = np.zeros(n)
    dpos = np.zeros_like(pos)
    dth = np.zeros(n)
    info = state[-1]
    e = force_kernel(pos, v, w, dpos, dth, diam, box, lp, state, F, T)
    dt = dt0
    alpha = alpha0
    n_pos = 0
    for step in range(max_steps + 1):
        fmax = _max_force_torque(F, T, diam)
        if info[1] != 0:
            return e, fmax, step, 3
        if e / n < floor:
            return e, fmax, step, 1
        tol = max(ftol * np.sqrt(2.0 * e / n), ftol_abs)
        if fmax < tol:
            kin2 = 0.0
            for i in range(n):
                kin2 += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + inertia[i] * w[i] * w[i]
            if kin2 < n * tol * tol:
                return e, fmax, step, 0
        if step == max_steps:
            break
        power = 0.0
        for i in range(n):
            power += F[i, 0] * v[i, 0] + F[i, 1] * v[i, 1] + T[i] * w[i]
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
                for k in range(2):
                    pos[i, k] -= 0.5 * dt * v[i, k]
                    dpos[i, k] -= 0.5 * dt * v[i, k]
                    v[i, k] = 0.0
                theta[i] -= 0.5 * dt * w[i]
                dth[i] -= 0.5 * dt * w[i]
                w[i] = 0.0
        # semi-implicit Euler, then FIRE mixing over (v, sqrt(I) omega)
        vv = 0.0
        ff = 0.0
        for i in range(n):
            v[i, 0] += dt * F[i, 0]
            v[i, 1] += dt * F[i, 1]
            w[i] += dt * T[i] / inertia[i]
            vv += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + inertia[i] * w[i] * w[i]
            ff += F[i, 0] * F[i, 0] + F[i, 1] * F[i, 1] + T[i] * T[i] / inertia[i]
        mix = alpha * np.sqrt(vv / ff) if ff > 0.0 else 0.0
        for i in range(n):
            for k in range(2):
                v[i, k] = (1.0 - alpha) * v[i, k] + mix * F[i, k]
                pos[i, k] += dt * v[i, k]
                dpos[i, k] += dt * v[i, k]
            w[i] = (1.0 - alpha) * w[i] + mix * T[i] / inertia[i]
            theta[i] += dt * w[i]
            dth[i] += dt * w[i]
        e = force_kernel(pos, v, w, dpos, dth, diam, box, lp, state, F, T)
        dpos[:, :] = 0.0
        dth[:] = 0.0
    return e, _max_force_torque(F, T, diam), max_steps, 3 if info[1] != 0 else 2


class FireParams(Params):
    dt0: float = Field(0.05, gt=0, le=1.0, description="initial time step")
    dt_max: float = Field(0.5, gt=0, le=2.0, description="largest time step")
    dt_min: float = Field(1e-3, gt=0, description="smallest time step")
    n_min: int = Field(5, ge=0, description="uphill-free steps before dt grows")
    f_inc: float = Field(1.1, gt=1.0, le=2.0)
    f_dec: float = Field(0.5, gt=0.0, lt=1.0)
    alpha0: float = Field(0.1, gt=0.0, lt=1.0)
    f_alpha: float = Field(0.99, gt=0.0, lt=1.0)
    ftol: float = Field(1e-5, gt=0, lt=1, description="force tolerance relative to sqrt(2V/N)")
    ftol_abs: float = Field(1e-14, gt=0, description="absolute force tolerance floor")
    max_steps: int = Field(1_000_000, ge=1)


class Fire(Minimizer):
    """FIRE: translations only for conservative laws; translations, rotations
    and tangential history for laws that need them."""

    name = "fire"
    Params = FireParams

    def kernel(self, law: ContactLaw, dim: int = 2):
        self.require_support(law)
        self.require_dimension(law, dim)
        p = self.params
        mp = np.array([p.dt0, p.dt_max, p.dt_min, p.n_min, p.f_inc, p.f_dec, p.alpha0,
                       p.f_alpha, p.ftol, p.ftol_abs, p.max_steps], dtype=np.float64)
        if dim == 3:  # spheres: plugins/minimizers/fire_3d.py
            from plugins.minimizers import fire_3d
            if law.needs_rotation:
                return fire_3d.fire_relax_rot_3d, np.append(mp, law.inertia_factor(3))
            return fire_3d.fire_relax_3d, mp
        return (fire_relax_rot if law.needs_rotation else fire_relax), mp


@hookimpl
def families_plugins():
    return [Fire]
