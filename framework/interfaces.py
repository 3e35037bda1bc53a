"""The five plugin contracts of frictional-families and their result types.

A plugin is a class with a ``kind`` (one of :data:`KINDS`), a ``name`` (the
string a YAML file uses), a pydantic ``Params`` model (its knobs, with
defaults and bounds) and the methods of its interface.  The framework only
ever talks to plugins through these classes; it knows no model by name.

Numerical hot paths are numba functions that a plugin *hands out* (for
example :meth:`ContactLaw.force_kernel`); Python dispatch happens once per
relaxation or per packing, never per step or per pair.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Iterator, Mapping, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict

from framework.physics.packing import (ContactNetwork, Packing, check_dimension, isostatic_contacts, max_saddle_order,
                                       rattler_threshold)

KINDS = ("contact_law", "minimizer", "enumerator", "stability", "probability")


class Params(BaseModel):
    """Base of every plugin's parameter model: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Plugin(ABC):
    """Common base: validated parameters and identity."""

    kind: ClassVar[str]
    name: ClassVar[str]
    Params: ClassVar[type[Params]] = Params

    def __init__(self, params: Params | Mapping[str, Any] | None = None):
        if isinstance(params, self.Params):
            self.params = params
        else:
            self.params = self.Params.model_validate(dict(params or {}))

    def describe(self) -> dict[str, Any]:
        """Name and parameters, JSON-ready (stored beside every result)."""
        return {"name": self.name, "params": self.params.model_dump(mode="json")}

    def __repr__(self) -> str:  # pragma: no cover - cosmetic
        return f"{type(self).__name__}({self.params!r})"


# --------------------------------------------------------------------------
# ContactLaw
# --------------------------------------------------------------------------
class ContactLaw(Plugin):
    """Pair interaction between disks.

    Contract:

    * ``needs_rotation`` / ``has_history`` tell a minimizer which degrees of
      freedom and state arrays to allocate; a law that declares neither is
      conservative and its :meth:`force_kernel` computes forces as minus the
      gradient of :meth:`energy`.
    * ``min_contacts`` is the number of contacts a disk needs to be part of the
      force-bearing backbone in 2D (3 frictionless, 2 frictional); rattlers
      are removed iteratively with this threshold.  :meth:`min_contacts_in`
      gives it in dimension d (``min_contacts_in(2) == min_contacts``; in 3D
      by default 4 for a law without rotations, 2 for one with them, the
      thresholds of :func:`framework.physics.packing.rattler_threshold`):
      callers that know the scene's d ask the method, 2D callers may keep
      reading the attribute.
    * :meth:`force_kernel` returns ``(kernel, law_params)``: a numba function
      ``kernel(pos, diam, box, law_params, forces_out) -> energy`` for
      conservative laws (all pairs or cell lists, chosen by the law from N and
      the box), and a float64 array of the law's parameters.
    * A law with ``needs_rotation`` (and ``has_history``) hands out instead::

          kernel(pos, vel, omega, dpos, dtheta, diam, box, law_params, state,
                 forces_out, torques_out) -> energy

      ``dpos`` (N, 2) and ``dtheta`` (N,) are the displacements and rotations
      since the previous call (the caller zeroes them after each call; the
      law advances its tangential history with them), ``vel``/``omega`` are
      the current velocities (for velocity-dependent parts such as a
      dashpot; zero in a static state), ``state`` is the opaque tuple of
      arrays made by :meth:`new_state` (history and any neighbour list),
      which the kernel updates in place.  The energy includes every stored
      (e.g. tangential spring) energy.  :meth:`new_state` and
      :meth:`history_of` convert between that tuple and the stored history
      ``{pairs, shifts, u_t}`` (``find_contacts`` convention; shapes in d in
      :mod:`framework.physics.packing`: ``shifts`` (k, d), ``u_t`` (k,) in
      2D, (k, 3) lab-frame tangent-plane vectors in 3D, which
      :class:`Packing` checks).
    * Dimension is a property of the scene: ``len(box)`` is d = 2 or 3 and
      positions, velocities, displacements and forces are (N, d).  In 3D the
      rotational arrays ``omega``, ``dtheta`` (rotation vectors omega dt) and
      ``torques_out`` are (N, 3) instead of (N,), and the stored history has
      ``shifts`` (k, 3) and ``u_t`` (k, 3) (lab-frame tangent vectors).
      :meth:`new_state` learns d from ``box`` (or ``dim`` without one).
    * :meth:`inertia_factor` is the c of the moment of inertia
      I = c m (d_i / 2)^2 (m = 1) that the minimizers integrate rotations
      with: 1/2 (uniform disk) in 2D, 2/5 (solid sphere) in 3D by default.
    """

    kind = "contact_law"
    needs_rotation: ClassVar[bool] = False
    has_history: ClassVar[bool] = False
    min_contacts: ClassVar[int] = 3

    @classmethod
    def min_contacts_in(cls, d: int = 2) -> int:
        """The rattler threshold of this law in dimension ``d`` (2 or 3).

        2D: the law's ``min_contacts``.  Otherwise the threshold of
        :func:`framework.physics.packing.rattler_threshold` for a frictional
        law (one with ``needs_rotation``: tangential forces, so two contacts
        can balance a particle) or a frictionless one (d + 1).  A law whose
        threshold differs overrides this method."""
        if check_dimension(d) == 2:
            return cls.min_contacts
        return rattler_threshold(d, frictional=cls.needs_rotation)

    @abstractmethod
    def force_kernel(self, n: int, box: np.ndarray, diameters: np.ndarray):
        """Return ``(numba_kernel, law_params)`` suited to this scene."""

    @abstractmethod
    def energy(self, packing: Packing) -> float:
        """Total interaction energy of a stored packing (Python reference)."""

    @abstractmethod
    def contact_forces(self, packing: Packing) -> dict:
        """Per-contact forces of a stored packing: ``pairs`` (k, 2), ``shifts``
        (k, d), ``distances`` (k,), ``f_n`` (k,) (>= 0, repulsive), ``f_t``
        (force on j: in 2D (k,) along t = (-n_y, n_x), in 3D (k, 3) lab-frame
        vectors in the tangent plane) and ``sliding`` (k,) bool."""

    def pressure(self, packing: Packing) -> float:
        """Virial pressure P = (1 / (d V)) sum_c f_n,c r_c, V the cell's area
        (2D) or volume (3D) (the tangential part of each contact force is
        normal to r and does not contribute)."""
        cf = self.contact_forces(packing)
        return float(np.sum(cf["f_n"] * cf["distances"]) / (len(packing.box) * np.prod(packing.box)))

    def inertia_factor(self, dim: int) -> float:
        """c in I = c m (d/2)^2 (m = 1) for particles of dimension ``dim``:
        1/2, a uniform disk, in 2D; 2/5, a solid sphere, in 3D."""
        if dim not in (2, 3):
            raise ValueError(f"particles are disks (2) or spheres (3), not dimension {dim}")
        return 0.5 if dim == 2 else 0.4

    def new_state(self, n: int, history: dict | None = None, positions=None, box=None,
                  dim: int | None = None) -> tuple:
        """Kernel state of a law with history, optionally filled from a stored
        ``history`` (which refers to ``positions`` and ``box``); the dimension
        is ``len(box)``, or ``dim`` (default 2) when no box is given."""
        raise NotImplementedError(f"contact law {self.name!r} keeps no history")

    def history_of(self, state: tuple, positions, box) -> dict:
        """The stored form ``{pairs, shifts, u_t}`` of a kernel state."""
        raise NotImplementedError(f"contact law {self.name!r} keeps no history")

    def uses(self) -> "ContactLaw":
        """The law that actually serves this scene (``mu = 0`` may be served
        by a frictionless law).  Default: itself."""
        return self


# --------------------------------------------------------------------------
# Minimizer
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class RelaxResult:
    """Outcome of one relaxation; ``converged`` is never faked."""

    positions: np.ndarray
    energy: float
    max_force: float
    steps: int
    status: str  # "converged" | "below_floor" | "max_steps" | "capacity_exceeded"
    angles: np.ndarray | None = None   # laws with rotations: (N,) in 2D, rotation vectors (N, 3) in 3D
    history: dict | None = None        # laws with history: {pairs, shifts, u_t}

    @property
    def converged(self) -> bool:
        return self.status in ("converged", "below_floor")


class Minimizer(Plugin):
    """Relaxes a configuration at fixed box.

    Contract: :meth:`kernel` returns ``(relax, min_params)`` where ``relax`` is
    a numba function::

        relax(force_kernel, pos, diam, box, law_params, min_params, floor)
            -> (energy, max_force, steps, status_code)

    that relaxes ``pos`` in place.  It stops with status 0 (converged) when
    the largest force component falls below the tolerance, 1 (below floor)
    when the energy per particle drops below ``floor`` (the caller has
    learned what it needs: the state is unjammed at this density), and
    2 (not converged) at the step limit.  Enumerators compose this function
    inside their own numba loops; :meth:`relax` is the Python entry point.

    For a law with ``needs_rotation`` the relax function is::

        relax(force_kernel, pos, theta, diam, box, law_params, state, min_params, floor)
            -> (energy, max_force, steps, status_code)

    relaxing ``pos`` and ``theta`` (N,) in place and carrying the law's
    ``state`` (history) through; ``max_force`` is the largest of the force
    components and |torque| / radius.  Status 3 means the law's fixed-capacity
    state (history slots, neighbour list) overflowed: the result is invalid.
    A minimizer that cannot serve a law raises ``TypeError`` from
    :meth:`kernel`.

    Spheres: ``kernel(law, dim=3)`` hands out relax functions with the same
    signatures for positions (N, 3) and, with rotations, ``theta`` (N, 3),
    the accumulated rotation vector sum(omega dt) (not an orientation: a
    sphere's orientation does not enter the physics); they integrate the
    rotations with the law's :meth:`ContactLaw.inertia_factor`.
    ``kernel(law)`` is the 2D one, so a minimizer written for disks keeps
    working unchanged.
    """

    kind = "minimizer"
    STATUS = ("converged", "below_floor", "max_steps", "capacity_exceeded")

    def supports(self, law: ContactLaw) -> bool:
        """Whether this minimizer can serve ``law``.  The kernel contracts above
        cover conservative laws and laws with rotations and history; a law
        with history but no rotations has no kernel signature."""
        return law.needs_rotation or not law.has_history

    def require_support(self, law: ContactLaw) -> None:
        """Raise the contract's ``TypeError`` if :meth:`supports` refuses ``law``
        (call it first in :meth:`kernel`)."""
        if not self.supports(law):
            raise TypeError(f"minimizer {self.name!r} cannot serve contact law {law.name!r} "
                            "(history without rotations)")

    def require_dimension(self, law: ContactLaw, dim: int) -> None:
        """Refuse a dimension other than 2 or 3 (``ValueError``) and a 2D law
        with rotations whose disks are not uniform (``TypeError``: the 2D
        rotational kernels integrate I = m d^2 / 8)."""
        if dim not in (2, 3):
            raise ValueError(f"minimizer {self.name!r}: particles are disks (2) or spheres (3), "
                             f"not dimension {dim}")
        if dim == 2 and law.needs_rotation and law.inertia_factor(2) != 0.5:
            raise TypeError(f"minimizer {self.name!r} integrates disk rotations with I = m d^2 / 8; contact law "
                            f"{law.name!r} asks for I = {law.inertia_factor(2)!r} m (d/2)^2")

    @abstractmethod
    def kernel(self, law: ContactLaw, dim: int = 2):
        """Return ``(numba_relax, min_params)`` for ``law`` in ``dim`` dimensions."""

    def relax(self, law: ContactLaw, packing: Packing, floor: float = 0.0) -> RelaxResult:
        """Relax ``packing`` (a copy) with ``law`` at fixed box (d = len(box))."""
        dim = len(packing.box)
        relax, mp = self.kernel(law) if dim == 2 else self.kernel(law, dim=dim)
        pos = np.array(packing.positions, dtype=np.float64, copy=True)
        fk, lp = law.force_kernel(packing.n, packing.box, packing.diameters)
        if not law.needs_rotation:
            e, fmax, steps, code = relax(fk, pos, packing.diameters, packing.box, lp, mp, floor)
            return RelaxResult(pos, float(e), float(fmax), int(steps), self.STATUS[int(code)])
        theta = (np.zeros(packing.n if dim == 2 else (packing.n, dim)) if packing.angles is None
                 else np.array(packing.angles, dtype=np.float64, copy=True))
        state = law.new_state(packing.n, packing.history, packing.positions, packing.box)
        e, fmax, steps, code = relax(fk, pos, theta, packing.diameters, packing.box, lp, state, mp, floor)
        return RelaxResult(pos, float(e), float(fmax), int(steps), self.STATUS[int(code)],
                           angles=theta, history=law.history_of(state, pos, packing.box))


# --------------------------------------------------------------------------
# Enumerator
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class EnumerationTask:
    """One work unit for an enumerator: everything it may use, nothing else."""

    n: int
    diameters: np.ndarray
    law: ContactLaw
    minimizer: Minimizer
    seed: int
    count: int = 1
    parents: Sequence[Packing] = ()
    d: int = 2      # disks (2) or spheres (3): the dimension of the scene


class Enumerator(Plugin):
    """Yields packings.  ``generate`` must be a pure function of the task:
    the same task (and seed) gives the same packings, bit for bit."""

    kind = "enumerator"

    @abstractmethod
    def generate(self, task: EnumerationTask) -> Iterator[Packing]:
        """Yield the packings of one work unit."""


# --------------------------------------------------------------------------
# StabilityEstimator
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class MuMinResult:
    """mu_min of a contact network with a checkable certificate.

    ``f_n``/``f_t`` are the contact forces that achieve ``mu_min`` (ordered
    like ``network.pairs``); ``residual`` is the largest balance residual of
    that certificate relative to the largest normal force; ``params`` are
    the estimator's parameters (JSON-ready) and ``info`` its own counters.
    """

    mu_min: float
    f_n: np.ndarray
    f_t: np.ndarray
    # "optimal" (an exact method, decided to its rtol), "infeasible" (mu_min = inf, proven),
    # "approximate" (a search's checked certificate: an upper bound), "inexact" (an exact
    # method left frictions undecided: a checked upper bound, info gives the undecided
    # interval), "failed" (no checked certificate), or an estimator's own documented status
    status: str
    seconds: float
    residual: float
    info: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)


class StabilityEstimator(Plugin):
    """Minimum friction coefficient at which some non-zero set of contact
    forces with f_n >= 0 balances every force and torque of a network.
    A network that no forces balance at any mu has ``mu_min = inf``.

    Contract: ``dimensions`` lists the d the estimator solves (default 2D
    only: a 3D network has two tangential unknowns per contact and a
    second-order cone); :meth:`mu_min` of a network of another d raises the
    ``ValueError`` of :meth:`require_dimension` (call it first), which the
    ``stability`` kind records as an invalid result.
    """

    kind = "stability"
    dimensions: ClassVar[tuple[int, ...]] = (2,)

    def require_dimension(self, network: ContactNetwork) -> None:
        """Raise ``ValueError`` unless ``network.d`` is one of ``dimensions``."""
        if network.d not in self.dimensions:
            raise ValueError(f"stability estimator {self.name!r} solves d in {self.dimensions}, "
                             f"not a {network.d}D network")

    def result(self, mu_min: float, f_n: np.ndarray, f_t: np.ndarray, status: str, seconds: float,
               residual: float, info: dict) -> MuMinResult:
        """A :class:`MuMinResult` carrying this estimator's parameters."""
        return MuMinResult(mu_min, f_n, f_t, status, seconds, residual, info,
                           self.params.model_dump(mode="json"))

    @abstractmethod
    def mu_min(self, network: ContactNetwork) -> MuMinResult:
        """Compute mu_min of ``network`` (non-rattler backbone)."""

    def mu_min_near(self, network: ContactNetwork, near: float) -> MuMinResult:
        """mu_min of ``network`` when a value near ``near`` is expected (a
        neighbouring point of a continuous family, such as the previous node
        of a spring-network branch).  What is returned meets the same
        tolerance and carries the same kind of certificate as
        :meth:`mu_min`; an estimator whose search can start from a guess
        overrides this (``lp`` does), the others compute :meth:`mu_min`, as
        this default does."""
        return self.mu_min(network)


# --------------------------------------------------------------------------
# ProbabilityModel
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class FitResult:
    """Fitted free parameters with uncertainties and goodness of fit."""

    params: dict[str, float]
    errors: dict[str, float]
    log_likelihood: float
    chi2: float
    dof: int
    info: dict = field(default_factory=dict)


class ProbabilityModel(Plugin):
    """P(m | mu) of the saddle order m of N-particle packings, m = 0..m_max(N).

    Contract (every method takes the dimension ``d`` of the scene, 2 for
    disks or 3 for spheres, default 2; the experiment kinds pass the
    ensemble's):

    * A model counts the saddle order on s particles: all N (the paper as
      written, ``counts_backbone = False``) or each packing's own N'
      non-rattlers (``counts_backbone = True``).  Then
      N_c^0(s) = d s - (d - 1) and m_max(s) = floor((s - 1)/2) in 2D,
      s - 2 in 3D (:func:`framework.physics.histograms.counted_range`), and a
      packing's contact number is z = 2 (N_c^0(s) - m) / s.
    * ``probabilities(mu, n, n_prime, d)`` has shape
      ``(len(mu), m_max(N) + 1)`` (N/2 columns in 2D, N - 1 in 3D): row i is
      P(m | mu[i], N, N'[i]) with zeros above m_max(s); rows sum to one.
      ``n_prime`` is a scalar, one entry per mu, or ``None`` (N' = N).
    * ``fit(mu, counts, n, n_prime, d)`` takes histograms with one row per
      (mu, N') (:func:`framework.physics.histograms.backbone_histograms`).
    """

    kind = "probability"

    @property
    def counts_backbone(self) -> bool:
        """True if the saddle order is counted on the N' non-rattlers."""
        return False

    def counted_sizes(self, n: int, n_prime) -> np.ndarray:
        """The number of particles s that m is counted on, per entry of ``n_prime``."""
        n_prime = np.atleast_1d(np.asarray(n_prime, dtype=np.int64))
        return n_prime.copy() if self.counts_backbone else np.full(n_prime.shape, int(n), dtype=np.int64)

    @abstractmethod
    def probabilities(self, mu: np.ndarray, n: int, n_prime=None, d: int = 2) -> np.ndarray:
        """Array of shape (len(mu), m_max(N) + 1), rows summing to one."""

    def mean_m(self, mu: np.ndarray, n: int, n_prime=None, d: int = 2) -> np.ndarray:
        p = self.probabilities(np.atleast_1d(np.asarray(mu, dtype=float)), n, n_prime, d=d)
        return p @ np.arange(p.shape[1], dtype=float)

    def mixed_probabilities(self, mu: np.ndarray, n: int, backbone=None, d: int = 2) -> np.ndarray:
        """P(m | mu, N) = sum_N' P(N' | mu) P(m | mu, N, N'): what an ensemble's
        histogram at mu shows, shape (len(mu), m_max(N) + 1).  ``backbone`` is a
        :class:`framework.physics.histograms.BackboneSizes` at the same N and mu
        (``None``: N' = N); a model counting on all N needs none."""
        mu = np.atleast_1d(np.asarray(mu, dtype=float))
        if not self.counts_backbone or backbone is None:
            return self.probabilities(mu, n, d=d)
        out = np.zeros((mu.size, max_saddle_order(n, d) + 1))
        for s, w, rows in _backbone_terms(backbone, mu, n):
            out[rows] += w[rows, None] * self.probabilities(mu[rows], n, int(s), d=d)
        return out / out.sum(axis=1, keepdims=True)

    def mean_z(self, mu: np.ndarray, n: int, backbone=None, d: int = 2) -> np.ndarray:
        """Predicted mean contact number <z(mu)> of N-particle packings.

        Counting on all N: <z> = 2 (N_c^0(N) - <m>) / N (2N - 1 in 2D,
        3N - 2 in 3D; ``backbone`` is not needed and must be ``None``).
        Counting on N': <z> = sum_N' P(N' | mu) 2 (N_c^0(N') - <m>_N') / N',
        with P(N' | mu) the :class:`framework.physics.histograms.BackboneSizes`
        ``backbone`` (its mu must equal ``mu``); ``None`` means N' = N.
        """
        mu = np.atleast_1d(np.asarray(mu, dtype=float))
        if not self.counts_backbone and backbone is not None:
            raise ValueError("this model counts m on all N particles: a backbone distribution does not enter")
        if backbone is None:
            return 2.0 * (isostatic_contacts(n, d) - self.mean_m(mu, n, d=d)) / n
        out = np.zeros(mu.size)
        for s, w, rows in _backbone_terms(backbone, mu, n):
            out[rows] += w[rows] * 2.0 * (isostatic_contacts(s, d) - self.mean_m(mu[rows], n, int(s), d=d)) / s
        return out / backbone.pmf.sum(axis=1)

    @abstractmethod
    def fit(self, mu: np.ndarray, counts: np.ndarray, n: int, n_prime=None, d: int = 2) -> FitResult:
        """Fit free parameters to histograms ``counts[i, m]`` at ``(mu[i], n_prime[i])``."""

    def with_fit(self, result: FitResult) -> "ProbabilityModel":
        """A copy of this model with the fitted parameters of ``result``."""
        params = self.params.model_dump()
        params.update(result.params)
        return type(self)(params)


def _backbone_terms(backbone, mu: np.ndarray, n: int):
    """(N', P(N' | mu) per mu, rows where it is > 0) for every N' some mu can have."""
    if backbone.n != n or not np.array_equal(np.asarray(backbone.mu, dtype=float), mu):
        raise ValueError("the backbone distribution must be given at the same N and mu as the prediction")
    for s in np.nonzero(backbone.pmf.sum(axis=0) > 0)[0]:
        w = backbone.pmf[:, s]
        yield int(s), w, w > 0
