"""Compression protocols beyond the quasi-static one: compression at a
finite rate (``compression_rate``) and thermalised compression
(``thermal_compression``), enumerator plugins beside ``jamming``.

What they model.  The quasi-static protocol (:mod:`plugins.enumerators.jamming`,
Gao et al. 2006) compresses in steps and minimises the energy after every
step: the system is always at rest in a local energy minimum, so the path to
jamming has no time scale.  Real preparations compress at a finite rate
(pouring, tapping, a piston), and a packing then jams while its particles
still move: the rate selects which of the many jammed states is reached.
The simulations the paper cites for mu* ~ 1e-2 (disks) and ~ 1e-1
(spheres) are "fast compression algorithms" of this kind.  Both plugins
share one protocol per trial:

1. random positions (uniform in the cell) at ``phi_start``, relaxed at
   fixed cell by the task's minimizer (as the first relaxation of the
   quasi-static protocol: the random overlaps removed, V/N < ``v_low``),
   then at rest (``compression_rate``) or with Maxwell-Boltzmann velocities
   at ``temperature`` (``thermal_compression``);
2. Newtonian dynamics (velocity Verlet; with rotations and the tangential
   history for frictional laws, through the law's own kernel contract) while
   the cell is compressed affinely at the constant rate dphi/dt = ``rate``
   (:mod:`plugins.enumerators.compression_dynamics`: affine, i.e. the whole
   periodic cell and every position are rescaled each time step, no walls;
   velocities are peculiar velocities).  ``damping`` is a viscous
   background friction gamma on every degree of freedom
   (v -> exp(-gamma dt) v each step); ``thermal_compression`` adds the
   matching Langevin noise (a thermostat at ``temperature`` with friction
   ``damping``); a contact dashpot of the law, if any, acts as well;
3. the jamming test: after every ``probe_dphi`` of compression, if the
   state stores any elastic energy (V/N > ``v_low``), a copy is quenched
   (velocities dropped, T -> 0 at once) and relaxed at fixed cell by the
   task's minimizer.  The packing has jammed when the quenched copy is
   jammed: the relaxation converged with V/N >= ``v_low`` (or stopped at
   its step limit above ``v_high``, as the quasi-static search also
   decompresses such states).  Otherwise the dynamics goes on from the
   original, unquenched state (the probe does not disturb the path).  A
   trial that reaches ``phi_max`` first ends as ``phi_max_reached``;
4. the final quasi-static approach of today's protocol, from the quenched
   jammed copy (positions, angles, tangential springs): the search of
   :func:`plugins.enumerators.jamming.jam_frictional` (frictional laws) or
   :func:`plugins.enumerators.jamming.jam_floor` (frictionless), called
   from here, with the task's minimizer, the same V/N window (``v_low``,
   ``v_high``), ``dphi`` as its first step, ``dphi_min``, ``max_cycles``
   and ``compress_floor``.  Packings of every protocol are therefore
   compared at the same distance from onset: the rate changes the path,
   not the definition of the end state.

Why a quench test and not a threshold on the dynamic state: under affine
compression with background friction the flowing, unjammed system carries
stress (the particles are dragged with the cell and pushed into each other
faster than they rearrange).  Measured at N = 30, mu = 0.01 and 1,
gamma = 0.3: the dynamic state holds V/N >= 1e-6 with K < 0.1 V for 10 time
units 0.02 to 0.07 in phi below the onset its quench reaches, at rates 1e-3
and 1e-4; its quench unjams it.  A jammed packing is one that stays jammed
at rest, which is what the probe asks.  The overshoot past the dynamic
onset is at most max(``probe_dphi``, ``rate`` dt) (a probe after every
step once rate dt >= probe_dphi), so the first step of the final search
``dphi`` keeps the quasi-static protocol's 1e-3.

As ``rate`` -> 0 at fixed ``damping`` the dynamics stays near rest, and the
packings approach those of the quasi-static protocol
(tests/test_protocols.py checks <phi_J> and <z> at N = 12).

Seeds: a trial's ``numpy.random.Generator`` comes from the task seed through
``SeedSequence(seed).spawn(count)`` (as for ``jamming``); it draws the
initial positions (the same ones ``jamming`` draws from the same seed) and
then, inside numba, the initial velocities and every noise number of the
thermostat, so a trial is bit-reproducible serially and in any worker.

Hot loops: the dynamics between probes, each probe's relaxation and the
final search are numba functions bound to the law's force kernel (and the
minimizer's relax) through :func:`framework.jit.bind`; Python runs once per
probe (every ``probe_dphi`` / (``rate`` dt) time steps), never per step.
Packings carry in ``meta``: ``protocol``, ``status`` (``jammed`` or why
not), ``dynamic_steps``, ``probes``, ``phi_stop`` (phi of the probe that
found the packing jammed), ``v_stop``/``k_stop`` (V/N and K/N of the
dynamic state there), ``cycles`` and ``minimizer_steps`` (probes, start and
search), and the ``window``.
"""
from __future__ import annotations

import math

import numpy as np
from pydantic import Field, model_validator

from framework.interfaces import EnumerationTask
from framework.jit import bind
from framework.physics.packing import Packing, box_for_fraction, wrap
from framework.plugins import hookimpl
from plugins.enumerators.compression_dynamics import (DT, GAMMA, INTERVAL, MAX_STEPS, OVERFLOW, PHI_STOP_MAX, RATE,
                                                      T_BATH, dynamics, dynamics_rot, moment_of_inertia,
                                                      thermal_start, volume_fraction)
from plugins.enumerators.jamming import STATUS, Jamming, JammingParams, initial_state, jam_floor, jam_frictional

PHI_MAX_REACHED, START_NOT_RELAXED, CAPACITY_EXCEEDED = "phi_max_reached", "start_not_relaxed", "capacity_exceeded"


class CompressionRateParams(JammingParams):
    rate: float = Field(1e-4, gt=0.0, le=0.1, description="compression rate dphi/dt in units of "
                        "sqrt(k_n / m) (affine; phi grows by rate * dt per time step)")
    damping: float = Field(0.3, ge=0.0, le=100.0, description="viscous background friction gamma on "
                           "translations and rotations (v -> exp(-gamma dt) v per step; 0: Newtonian, "
                           "dissipation by contacts only); default damped_md's gamma, between the fast contact "
                           "modes (critical at ~2 omega ~ 7) and the soft modes near jamming")
    dt: float = Field(0.1, gt=0.0, le=0.5, description="time step in sqrt(m / k_n) (velocity Verlet, "
                      "stable for omega dt < 2; contact modes omega <~ 3.5, as for damped_md)")
    probe_dphi: float = Field(1e-3, gt=0.0, le=0.1, description="compression between two jamming probes "
                              "(quench of a copy), at least one time step; the largest overshoot past the dynamic "
                              "onset is max(probe_dphi, rate dt)")
    phi_max: float = Field(0.95, gt=0.0, lt=1.0, description="a trial whose dynamics reaches this phi "
                           "unjammed ends as phi_max_reached (not jammed)")

    @model_validator(mode="after")
    def _phi_range(self):
        if not self.phi_max > self.phi_start:
            raise ValueError(f"phi_max ({self.phi_max}) must be above phi_start ({self.phi_start})")
        return self


class CompressionRate(Jamming):
    """Compression at a finite rate with Newtonian dynamics, then the
    quasi-static approach to the V/N window (module docstring)."""

    name = "compression_rate"
    Params = CompressionRateParams

    def temperature(self) -> float:
        """The bath temperature of the dynamic stage (0: no thermostat)."""
        return 0.0

    def dynamics_params(self) -> np.ndarray:
        """The dynamic stage's float64 array; MAX_STEPS is one probe interval."""
        p = self.params
        dp = np.zeros(6)
        dp[DT], dp[GAMMA], dp[T_BATH], dp[RATE], dp[PHI_STOP_MAX] = (p.dt, p.damping, self.temperature(), p.rate,
                                                                     p.phi_max)
        dp[MAX_STEPS] = max(1, math.ceil(p.probe_dphi / (p.rate * p.dt)))
        return dp

    def kernels(self, task: EnumerationTask) -> tuple:
        """What every trial of ``task`` shares: the law that serves it, its
        force kernel and parameters, the minimizer's relax, and the bound
        dynamics, relaxation and final search."""
        dim = int(task.d)
        law = task.law.uses()
        relax, mp = task.minimizer.kernel(law) if dim == 2 else task.minimizer.kernel(law, dim=dim)
        # the law chooses its pair search for the densest cell a trial can reach, as jamming does
        fk, lp = law.force_kernel(task.n, box_for_fraction(task.diameters, 0.95, dim), task.diameters)
        rot = law.needs_rotation
        bound = (bind(dynamics_rot if rot else dynamics, fk), bind(relax, fk),
                 bind(jam_frictional if rot else jam_floor, relax, fk))
        return law, fk, lp, mp, bound, float(getattr(law.params, "mu", 0.0)), dim

    def jam_one(self, task: EnumerationTask, rng: np.random.Generator, kernels: tuple | None = None) -> Packing:
        p = self.params
        law, fk, lp, mp, (dyn, relax, search), mu, dim = kernels or self.kernels(task)
        n, diam = task.n, task.diameters
        rot = law.needs_rotation
        pos, box = initial_state(n, diam, p.phi_start, rng, dim)   # jamming's: the same start states
        vel = np.zeros_like(pos)
        r = 1 if dim == 2 else dim            # rotational degrees of freedom per particle
        theta = (np.zeros(n) if r == 1 else np.zeros((n, r))) if rot else np.zeros((n, 0))
        omega, torque = np.zeros_like(theta), np.zeros_like(theta)
        inertia = moment_of_inertia(diam, dim) if rot else np.ones(n)
        state = law.new_state(n, dim=dim) if rot else None
        forces = np.zeros_like(pos)
        meta = {"window": [p.v_low, p.v_high], "protocol": self.name}
        counts = {"dynamic_steps": 0, "probes": 0, "minimizer_steps": 0}

        def relax_here(x, th, st):
            out = relax(x, th, diam, box, lp, st, mp, p.v_low) if rot else relax(x, diam, box, lp, mp, p.v_low)
            counts["minimizer_steps"] += int(out[2])
            return out

        def finish(status, energy, x, th, st, **extra):
            meta.setdefault("phi_stop", float(volume_fraction(diam, box)))
            meta.update(status=status, **counts, **extra)
            if rot:
                # spheres: th is the integrated rotation vector, not an orientation (jamming.py)
                packing = Packing(wrap(x, box), diam, box, energy=float(energy), mu=mu,
                                  angles=th if dim == 2 else None, history=law.history_of(st, x, box), meta=meta)
                packing = packing.with_(contact_forces=law.contact_forces(packing))
            else:
                packing = Packing(wrap(x, box), diam, box, energy=float(energy), mu=mu, meta=meta)
            return packing.with_(pressure=law.pressure(packing))

        e, _, _, code = relax_here(pos, theta, state)
        if code in (2, 3):
            return finish(START_NOT_RELAXED if code == 2 else CAPACITY_EXCEEDED, e, pos, theta, state)
        thermal_start(vel, omega, inertia, self.temperature(), rng)
        if rot:
            fk(pos, vel, omega, np.zeros_like(pos), np.zeros_like(theta), diam, box, lp, state, forces, torque)
        else:
            fk(pos, diam, box, lp, forces)
        dp = self.dynamics_params()
        while True:
            if rot:
                stage, e, kin, steps, _ = dyn(pos, vel, theta, omega, diam, box, lp, state, forces, torque, inertia,
                                              dp, rng)
            else:
                stage, e, kin, steps, _ = dyn(pos, vel, diam, box, lp, forces, dp, rng)
            counts["dynamic_steps"] += int(steps)
            if stage == OVERFLOW:
                return finish(CAPACITY_EXCEEDED, e, pos, theta, state)
            if e / n > p.v_low:
                counts["probes"] += 1
                x, th = pos.copy(), theta.copy()
                st = tuple(a.copy() for a in state) if rot else None
                eq, _, _, code = relax_here(x, th, st)
                if code == 3:
                    return finish(CAPACITY_EXCEEDED, eq, x, th, st)
                if (code == 0 and eq / n >= p.v_low) or (code == 2 and eq / n > p.v_high):
                    pos, theta, state = x, th, st
                    meta.update(phi_stop=float(volume_fraction(diam, box)), v_stop=float(e / n),
                                k_stop=float(kin / n))
                    break
            if stage != INTERVAL:
                return finish(PHI_MAX_REACHED, e, pos, theta, state)
        if rot:
            status, e, cycles, steps = search(pos, theta, diam, box, lp, state, mp, *p.search_args(True))
        else:
            status, e, cycles, steps = search(pos, diam, box, lp, mp, *p.search_args(False))
        counts["minimizer_steps"] += int(steps)
        return finish(STATUS[status], e, pos, theta, state, cycles=int(cycles))


class ThermalCompressionParams(CompressionRateParams):
    temperature: float = Field(1e-6, gt=0.0, le=1e-2, description="bath temperature k_B T in units of k_n s^2 "
                               "(<v_k^2> = T per degree of freedom; thermal overlaps ~ sqrt(T) diameters)")
    damping: float = Field(0.3, gt=0.0, le=100.0, description="Langevin friction gamma of the thermostat "
                           "(translations and rotations; noise sqrt(2 gamma T) per unit time)")


class ThermalCompression(CompressionRate):
    """Compression at a finite rate in a Langevin bath at ``temperature``,
    quenched to T = 0 by the probe that finds it jammed, then the
    quasi-static approach."""

    name = "thermal_compression"
    Params = ThermalCompressionParams

    def temperature(self) -> float:
        return self.params.temperature


@hookimpl
def families_plugins():
    return [CompressionRate, ThermalCompression]
