"""FIRE energy minimisation (Bitzek et al. 2006, with the FIRE 2.0 corrections
of Guenole et al. 2020: semi-implicit Euler, half-step back-off on uphill
motion, a minimum time step).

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
def _max_abs(a):
    m = 0.0
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            v = abs(a[i, k])
            if v > m:
                m = v
    return m


@njit(cache=True)
def fire_relax(force_kernel, pos, diam, box, lp, mp, floor):
    """Relax ``pos`` in place; returns (energy, max_force, steps, status).

    status 0: converged; 1: V/N below ``floor`` (state is unjammed here);
    2: step limit reached (not converged).
    """
    n = pos.shape[0]
    dt0 = mp[DT0]
    dt_max = mp[DT_MAX]
    dt_min = mp[DT_MIN]
    n_min = int(mp[N_MIN])
    f_inc = mp[F_INC]
    f_dec = mp[F_DEC]
    alpha0 = mp[ALPHA0]
    f_alpha = mp[F_ALPHA]
    ftol = mp[FTOL]
    ftol_abs = mp[FTOL_ABS]
    max_steps = int(mp[MAX_STEPS])

    F = np.empty_like(pos)
    v = np.zeros_like(pos)
    e = force_kernel(pos, diam, box, lp, F)
    dt = dt0
    alpha = alpha0
    n_pos = 0
    for step in range(max_steps + 1):
        fmax = _max_abs(F)
        if e / n < floor:
            return e, fmax, step, 1
        tol = ftol * np.sqrt(2.0 * e / n)
        if tol < ftol_abs:
            tol = ftol_abs
        if fmax < tol:
            return e, fmax, step, 0
        if step == max_steps:
            break
        power = 0.0
        for i in range(n):
            power += F[i, 0] * v[i, 0] + F[i, 1] * v[i, 1]
        if power > 0.0:
            n_pos += 1
            if n_pos > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            n_pos = 0
            dt = max(dt * f_dec, dt_min)
            alpha = alpha0
            for i in range(n):
                pos[i, 0] -= 0.5 * dt * v[i, 0]
                pos[i, 1] -= 0.5 * dt * v[i, 1]
                v[i, 0] = 0.0
                v[i, 1] = 0.0
        # semi-implicit Euler with FIRE mixing
        vv = 0.0
        ff = 0.0
        for i in range(n):
            v[i, 0] += dt * F[i, 0]
            v[i, 1] += dt * F[i, 1]
            vv += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1]
            ff += F[i, 0] * F[i, 0] + F[i, 1] * F[i, 1]
        if ff > 0.0:
            mix = alpha * np.sqrt(vv / ff)
            for i in range(n):
                v[i, 0] = (1.0 - alpha) * v[i, 0] + mix * F[i, 0]
                v[i, 1] = (1.0 - alpha) * v[i, 1] + mix * F[i, 1]
        for i in range(n):
            pos[i, 0] += dt * v[i, 0]
            pos[i, 1] += dt * v[i, 1]
        e = force_kernel(pos, diam, box, lp, F)
    return e, _max_abs(F), max_steps, 2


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
    """FIRE for conservative (frictionless) laws; translations only."""

    name = "fire"
    Params = FireParams

    def supports(self, law: ContactLaw) -> bool:
        return not (law.needs_rotation or law.has_history)

    def kernel(self, law: ContactLaw):
        if not self.supports(law):
            raise TypeError(f"minimizer {self.name!r} cannot serve contact law {law.name!r} "
                            "(it needs rotations or tangential history)")
        p = self.params
        mp = np.array([p.dt0, p.dt_max, p.dt_min, p.n_min, p.f_inc, p.f_dec, p.alpha0,
                       p.f_alpha, p.ftol, p.ftol_abs, p.max_steps], dtype=np.float64)
        return fire_relax, mp


@hookimpl
def families_plugins():
    return [Fire]
