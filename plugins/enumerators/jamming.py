"""Jamming onset by successive compression and decompression (Gao,
Blawzdziewicz & O'Hern 2006).

Protocol, per trial:

1. random positions (uniform in the cell) at packing fraction ``phi_start``;
2. relax at fixed box; let v = V/N after relaxation;
3. v < ``v_low``: compress by ``dphi``; v > ``v_high``: decompress; the step
   ``dphi`` is halved at every change of direction;
4. stop when v_low < v < v_high after a *converged* relaxation (jammed), or
   fail when dphi < ``dphi_min`` or after ``max_cycles`` relaxations.

Compression is affine: positions and box scale together.  The whole loop
is one numba function that calls the minimizer's numba kernel, so Python
runs once per trial.  :func:`jam` and :func:`jam_frictional` take the relax
and force kernels as arguments; trials run them through
:func:`framework.jit.bind`, which specialises them per (minimizer, law)
kernel pair and caches the result across processes (docs/performance.md).

Frictional laws (``needs_rotation``; :func:`jam_frictional`, docs/friction.md):
the same decisions on V/N, where V includes the tangential spring energy.
Angles and the law's history state are carried from one relaxation to the
next, so contacts that stay closed through a compression or decompression
step keep their tangential springs (an affine step moves every contact
purely along its normal, so it adds no tangential displacement); contacts
that open in the step lose theirs at the next force evaluation.  A state
with V/N below v_low, or one that the minimizer stopped as below the floor,
is compressed; above v_high decompressed; a *converged* state inside the
window is jammed.  Frictional packings carry ``angles``, ``history``
(pairs, shifts, u_t) and ``contact_forces``.
"""
from __future__ import annotations

from typing import Iterator

import numpy as np
from numba import njit
from pydantic import Field, model_validator

from framework.interfaces import EnumerationTask, Enumerator, Params
from framework.jit import bind
from framework.physics.packing import Packing, box_for_fraction, wrap
from framework.plugins import hookimpl

JAMMED, STEP_TOO_SMALL, TOO_MANY_CYCLES, NOT_CONVERGED, OVERFLOW = range(5)
STATUS = ("jammed", "dphi_below_min", "max_cycles", "minimizer_not_converged", "capacity_exceeded")
REGROW = 8  # frictional laws: consecutive same-direction steps before dphi grows again (JammingParams.regrow)


@njit(cache=True)
def disk_fraction(diam, box):
    """Packing fraction of disks (``len(box) == 2``) or spheres (3) of
    diameters ``diam`` in the cell ``box``."""
    if box.shape[0] == 3:
        vol = 0.0
        for i in range(diam.shape[0]):
            vol += np.pi * diam[i] * diam[i] * diam[i] / 6.0
        return vol / (box[0] * box[1] * box[2])
    area = 0.0
    for i in range(diam.shape[0]):
        area += 0.25 * np.pi * diam[i] * diam[i]
    return area / (box[0] * box[1])


@njit(cache=True)
def next_step(v, v_low, direction, dphi, dphi0, same, regrow, factor=2.0):
    """The Gao et al. decision after a relaxation that did not land in the
    window: compress (+1) if V/N <= v_low, else decompress (-1); halve dphi
    at each change of direction.  With ``regrow`` > 0, dphi grows again by
    ``factor`` (never above dphi0) after ``regrow`` steps in one direction;
    ``same`` counts them.  Returns (direction, dphi, same)."""
    want = 1.0 if v <= v_low else -1.0
    if want != direction:
        return want, 0.5 * dphi, 0
    if regrow > 0:
        same += 1
        if same >= regrow:
            return direction, min(factor * dphi, dphi0), 0
    return direction, dphi, same


@njit(cache=True)
def rescale(pos, box, phi, new_phi):
    """Affine compression (new_phi > phi) or decompression of positions and box
    (lengths scale as (phi / new_phi)^(1/d)); returns new_phi."""
    d = box.shape[0]
    scale = np.sqrt(phi / new_phi) if d == 2 else np.cbrt(phi / new_phi)
    for k in range(d):
        box[k] *= scale
    for i in range(pos.shape[0]):
        for k in range(d):
            pos[i, k] *= scale
    return new_phi


@njit(cache=False)  # takes kernel arguments; cached through framework.jit.bind
def jam(relax, force_kernel, pos, diam, box, lp, mp, v_low, v_high, dphi0, dphi_min, max_cycles):
    """Compress/decompress ``pos`` and ``box`` (in place) to jamming onset.

    Returns (status, energy, cycles, total_minimizer_steps).
    """
    return jam_floor(relax, force_kernel, pos, diam, box, lp, mp, v_low, v_high, dphi0, dphi_min, max_cycles,
                     v_low)


@njit(cache=False)  # takes kernel arguments; cached through framework.jit.bind
def jam_floor(relax, force_kernel, pos, diam, box, lp, mp, v_low, v_high, dphi0, dphi_min, max_cycles,
              compress_floor):
    """:func:`jam` whose relaxations stop at V/N < ``compress_floor`` until
    the first decompression, at V/N < ``v_low`` after it (the protocol's
    ``compress_floor``; ``compress_floor = v_low`` is :func:`jam`).

    Before the first decompression every state that is not over-jammed is
    compressed, so a relaxation need only tell an unjammed state (V/N
    falling through ``compress_floor``) from an over-jammed one.  A state
    that would have converged with V/N between ``v_low`` and
    ``compress_floor`` (jammed, barely over) is compressed once more and is
    then over-jammed: the search turns one step later."""
    n = pos.shape[0]
    phi = disk_fraction(diam, box)
    dphi = dphi0
    direction = 1.0
    same = 0
    total = 0
    e = 0.0
    floor = max(compress_floor, v_low)
    for cycle in range(max_cycles):
        e, fmax, steps, code = relax(force_kernel, pos, diam, box, lp, mp, floor)
        total += steps
        if code == 2:
            return NOT_CONVERGED, e, cycle + 1, total
        v = e / n
        if code == 0 and v_low < v < v_high:
            return JAMMED, e, cycle + 1, total
        # below the floor: compress (with floor = v_low, v < v_low already)
        direction, dphi, same = next_step(v if code != 1 else 0.0, v_low, direction, dphi, dphi0, 0, 0)
        if direction < 0.0:
            floor = v_low
        if dphi < dphi_min:
            return STEP_TOO_SMALL, e, cycle + 1, total
        phi = rescale(pos, box, phi, phi + direction * dphi)
    return TOO_MANY_CYCLES, e, max_cycles, total


@njit(cache=False)  # takes kernel arguments; cached through framework.jit.bind
def jam_frictional(relax, force_kernel, pos, theta, diam, box, lp, state, mp, v_low, v_high, dphi0,
                   dphi_min, max_cycles, compress_floor, regrow, regrow_factor):
    """:func:`jam` for laws with rotations and history: ``theta`` and the
    law's ``state`` are carried through every relaxation.

    One addition to the protocol: after ``regrow`` consecutive steps in the
    same direction the step grows again by ``regrow_factor`` (never above
    ``dphi0``).  A frictional state just below jamming creeps: each small
    compression lifts V/N just above v_low and sliding dissipates it again,
    so with the step left at its last halved value (1e-7 and below) the
    search would advance by 1e-7 per relaxation for 1e5 relaxations.

    The factor 2 (the default, as before) keeps every step on the dyadic
    lattice dphi0 2^-k, and that can trap a creeping state in a limit cycle
    (measured: N = 30, mu = 1.47, 66,031 relaxations, ~100 s for one
    packing; docs/performance.md, 'The regrowth lattice'): from a state
    drained below v_low, compressions by delta/4 and delta/2 are absorbed
    by sliding, delta lands at V/N = 2.56e-16 just above the window, the
    half-step back unjams it again, and the window's band of steps,
    [0.63, 0.88] delta (the window spans a factor 2 in V/N, sqrt 2 in
    overlap), lies between two rungs of the ladder forever.  With a factor
    that is no power of 2 (2.5: the sizes 5^a 2^-b never repeat) no step
    size recurs, so no such cycle can close.  Creeping walks that are not
    cycles remain (a transient jam that the half step back collapses, over
    and over; the same page).

    Second addition: a relaxation that reaches the minimizer's step limit
    with V/N still above v_high is decompressed like a converged one.  The
    relaxation dissipates energy, so its final V/N would only be lower; such
    states are slow collapses along an almost-flat direction (measured at
    N = 128, mu = 10: V/N falling by 7% per 1e5 FIRE steps, no contact
    sliding) and the next steps of the search settle the question.  Only
    the accepted state must be converged, and it always is: an unconverged
    state at or below v_high still ends the trial as not converged.

    ``compress_floor`` as in :func:`jam_floor`: until the first
    decompression a relaxation stops once V/N < ``compress_floor`` and the
    state is compressed (``compress_floor = v_low`` is the protocol above).
    The state carried into the next compression then keeps overlaps of
    relative size up to sqrt(2 compress_floor) and their tangential springs,
    which the next relaxation goes on relaxing."""
    n = pos.shape[0]
    phi = disk_fraction(diam, box)
    dphi = dphi0
    direction = 1.0
    total = 0
    e = 0.0
    same = 0
    floor = max(compress_floor, v_low)
    for cycle in range(max_cycles):
        e, fmax, steps, code = relax(force_kernel, pos, theta, diam, box, lp, state, mp, floor)
        total += steps
        v = e / n
        if code == 2 and v <= v_high:
            return NOT_CONVERGED, e, cycle + 1, total
        if code == 3:
            return OVERFLOW, e, cycle + 1, total
        if code == 0 and v_low < v < v_high:
            return JAMMED, e, cycle + 1, total
        # below the floor: compress (with floor = v_low, v < v_low already)
        direction, dphi, same = next_step(v if code != 1 else 0.0, v_low, direction, dphi, dphi0, same, regrow,
                                          regrow_factor)
        if direction < 0.0:
            floor = v_low
        if dphi < dphi_min:
            return STEP_TOO_SMALL, e, cycle + 1, total
        phi = rescale(pos, box, phi, phi + direction * dphi)
    return TOO_MANY_CYCLES, e, max_cycles, total


class JammingParams(Params):
    phi_start: float = Field(0.6, gt=0.0, lt=0.9, description="packing fraction of the random initial state")
    dphi: float = Field(1e-3, gt=0.0, le=0.1, description="initial compression step in phi")
    v_low: float = Field(1e-16, gt=0.0, description="lower edge of the V/N window")
    v_high: float = Field(2e-16, gt=0.0, description="upper edge of the V/N window")
    dphi_min: float = Field(1e-15, gt=0.0, description="give up when the step falls below this")
    max_cycles: int = Field(100_000, ge=1, description="largest number of relaxations per trial")
    compress_floor: float | None = Field(
        None, gt=0.0, description="until the first decompression a relaxation stops once V/N < "
        "compress_floor, the state being compressed anyway (jamming.jam_floor, jamming.jam_frictional); None: "
        "v_low, the protocol of Gao et al. (below v_low it changes nothing). Frictionless, N = 6: 1e-7 takes "
        "22% fewer FIRE steps, N_s and the family frequencies stay the same and 99.8% of seeds end in the same "
        "family. The packings are not the same bit for bit; docs/performance.md has the comparisons")
    regrow: int = Field(REGROW, ge=0, le=1000, description="frictional laws: consecutive relaxations in one "
                        "direction after which the step grows again by regrow_factor (jamming.jam_frictional); 0: "
                        "never (the step only halves, as in Gao et al.)")
    regrow_factor: float = Field(
        2.0, gt=1.0, le=4.0, description="frictional laws: the factor by which the step grows again. 2 (the "
        "default, the protocol of earlier stored results) keeps every step on the lattice dphi 2^-k, which can trap "
        "a creeping state in a limit cycle of thousands of relaxations; a factor that is no power of 2 leaves the "
        "lattice (2.5: docs/performance.md, 'The regrowth lattice'; the paper's Cundall-Strack ensembles use it). "
        "Frictionless laws never regrow")

    @property
    def floor(self) -> float:
        """The floor of the relaxations before the first decompression:
        ``max(compress_floor, v_low)``, v_low without a compress_floor."""
        return self.v_low if self.compress_floor is None else max(self.compress_floor, self.v_low)

    def search_args(self, frictional: bool) -> tuple:
        """The protocol's arguments after the state: (v_low, v_high, dphi,
        dphi_min, max_cycles, compress_floor) for :func:`jam_floor`, and
        (regrow, regrow_factor) after them for :func:`jam_frictional`."""
        args = (self.v_low, self.v_high, self.dphi, self.dphi_min, self.max_cycles, self.floor)
        return args + (self.regrow, self.regrow_factor) if frictional else args

    @model_validator(mode="after")
    def _window(self):
        if not self.v_low < self.v_high:
            raise ValueError(f"v_low ({self.v_low}) must be below v_high ({self.v_high})")
        return self


def initial_state(n: int, diameters: np.ndarray, phi: float, rng: np.random.Generator, d: int = 2):
    """Uniform random positions in the square (d = 2) or cubic (d = 3) cell
    at packing fraction ``phi``."""
    box = box_for_fraction(diameters, phi, d)
    pos = rng.random((n, d)) * box
    return pos, box


class Jamming(Enumerator):
    """Random initial state, then compression/decompression to onset."""

    name = "jamming"
    Params = JammingParams

    def kernels(self, task: EnumerationTask) -> tuple:
        """What every trial of ``task`` shares: the law that serves it, the
        protocol loop bound to the minimizer's relax and the law's force
        kernel (:func:`framework.jit.bind`), their parameter arrays and mu.
        Worked out once per task, not once per trial (about 25 us of an
        N = 6 trial's ~1 ms)."""
        law = task.law.uses()
        relax, mp = task.minimizer.kernel(law) if task.d == 2 else task.minimizer.kernel(law, dim=task.d)
        fk, lp = law.force_kernel(task.n, box_for_fraction(task.diameters, 0.95, task.d), task.diameters)
        run = bind(jam_frictional if law.needs_rotation else jam_floor, relax, fk)
        return law, run, mp, lp, float(getattr(law.params, "mu", 0.0))

    def jam_one(self, task: EnumerationTask, rng: np.random.Generator, kernels: tuple | None = None) -> Packing:
        p = self.params
        law, run, mp, lp, mu = kernels or self.kernels(task)
        pos, box = initial_state(task.n, task.diameters, p.phi_start, rng, task.d)
        meta = {"window": [p.v_low, p.v_high]}
        if not law.needs_rotation:
            status, e, cycles, steps = run(pos, task.diameters, box, lp, mp, *p.search_args(False))
            packing = Packing(wrap(pos, box), task.diameters, box, energy=float(e), mu=mu, meta=meta)
        else:
            # 2D: the disks' angles; 3D: the integrated rotation vector sum(omega dt),
            # which is not an orientation and is not stored (a sphere's orientation
            # enters no force; docs/dimension.md)
            theta = np.zeros(task.n) if task.d == 2 else np.zeros((task.n, 3))
            state = law.new_state(task.n, dim=task.d)
            status, e, cycles, steps = run(pos, theta, task.diameters, box, lp, state, mp, *p.search_args(True))
            packing = Packing(wrap(pos, box), task.diameters, box, energy=float(e), mu=mu,
                              angles=theta if task.d == 2 else None, history=law.history_of(state, pos, box),
                              meta=meta)
            packing = packing.with_(contact_forces=law.contact_forces(packing))
        meta.update(status=STATUS[status], cycles=int(cycles), minimizer_steps=int(steps))
        return packing.with_(pressure=law.pressure(packing))

    def generate(self, task: EnumerationTask) -> Iterator[Packing]:
        seeds = np.random.SeedSequence(task.seed).spawn(task.count)
        kernels = self.kernels(task)
        for trial, ss in enumerate(seeds):
            packing = self.jam_one(task, np.random.default_rng(ss), kernels)
            packing.meta["trial"] = trial
            yield packing


@hookimpl
def families_plugins():
    return [Jamming]
