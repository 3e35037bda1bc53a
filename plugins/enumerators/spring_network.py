"""Enumerator ``spring_network``: the m = 1 and m = 2 families that grow out
of an m = 0 frictionless packing (Shen et al., Figs. 1b, 1c, 2; the
definitions are in docs/spring_network.md).

For a parent with backbone N' disks and K = N_c^0 = 2N' - 1 contacts, the
branches of order m are the binom(K, m) choices of m contacts to break.
On a branch the broken pairs sit at r/s = lambda_k > 1, every kept contact
at r = s, nothing else overlaps; the unknowns are the backbone positions
(modulo translation) and the side L of the square cell, so the branch is
m-dimensional (:mod:`plugins.enumerators.spring_constraints`).

Two solvers behind ``solver``:

* ``direct``: Newton on the constraint equations from the parent at
  lambda = 1; m = 1 lines by pseudo-arclength continuation with step
  ``ds`` (folds in lambda are followed in arc length), m = 2 sheets by a
  flood fill of the (lambda_1, lambda_2) grid of spacing ``dlambda`` with a
  tangent predictor (:mod:`plugins.enumerators.continuation`);
* ``springs`` (the paper's): the constraints as springs in the energy and
  the compression/decompression protocol to onset at every grid point
  (:mod:`plugins.enumerators.spring_jamming`), lambda grid of spacing
  ``dlambda`` for both orders, measure elements by finite differences.

A branch ends where another pair comes into contact (or a broken pair
closes again), where a kept contact would have to carry tension, or where
the constraints become singular; with ``tension: spring`` tension is
judged on the bar network's self-stress (the paper's spring network
opens such a contact), with ``tension: frictional`` on the frictional
balance problem of the kept contacts (no force solution with f_n >= 0 at
any mu).  The end reason is stored with the branch.

:meth:`SpringNetwork.generate` yields every inside grid point of every
branch of the task's parents as a :class:`Packing` (``task.count`` is the
order m); :meth:`SpringNetwork.trace_parent` gives the branch structure,
which the ``spring_network`` experiment kind stores.
"""
from __future__ import annotations

import itertools
from typing import Iterator, Literal

from pydantic import Field, model_validator

from framework.interfaces import EnumerationTask, Enumerator, Minimizer, Params
from framework.physics.packing import Packing
from framework.plugins import hookimpl
from plugins.enumerators.continuation import BranchTrace, LineTracer, SheetTracer
from plugins.enumerators.spring_constraints import ConstraintSystem
from plugins.enumerators.spring_jamming import SpringJammer


class SpringNetworkParams(Params):
    solver: Literal["direct", "springs"] = Field(
        "direct", description="Newton continuation on the constraints, or the paper's springs + compression/decompression")
    ds: float = Field(2e-3, gt=0.0, le=0.1,
                      description="direct m = 1: pseudo-arclength step in (positions, L, lambda), small diameters")
    dlambda: float = Field(5e-3, gt=0.0, le=0.1,
                           description="lambda grid spacing: m = 2 (both solvers) and m = 1 with solver springs")
    lambda_max: float = Field(3.0, gt=1.0, le=10.0, description="a branch is cut at this lambda (end 'lambda_max')")
    max_points: int = Field(20000, ge=2, le=10_000_000, description="most nodes per branch (end 'max_points')")
    tension: Literal["spring", "frictional", "either"] = Field(
        "spring", description="a branch ends where a kept contact would pull: judged on the bar network's "
                              "self-stress (spring, the paper's spring network), on the frictional balance problem "
                              "(frictional: no forces with f_n >= 0 at any mu), or where both say so (either: the "
                              "spring network's domain continued past its tension ends while frictionally stable)")
    metric_box: bool = Field(True, description="configuration metric includes dL^2 of the cell side")
    newton_tol: float = Field(1e-12, gt=0.0, le=1e-6, description="Newton: max |r/s - lambda| at convergence")
    newton_max_iter: int = Field(20, ge=2, le=200)
    event_tol: float = Field(1e-9, gt=0.0, le=1e-2,
                             description="branch ends located by bisection to this step length (ds or lambda units)")
    events: bool = Field(True, description="direct m = 1: insert a node at every zero of dL/ds (where the kept "
                                           "contacts have a frictionless self-stress and mu_min may vanish)")
    event_refine: int = Field(8, ge=2, le=40,
                              description="direct m = 1: nodes at s* +- ds 2^-k, k = 1..event_refine, around each "
                                          "zero of dL/ds, so the piecewise-linear mu_min follows its V shape "
                                          "(at least 2: the two innermost offsets tell a linear zero from an "
                                          "isolated one)")
    fans: bool = Field(True, description="direct m = 2: find the critical points of L on each sheet (zeros of "
                                         "mu_min) and cover their grid cells by fans of rays")
    fan_rays: int = Field(32, ge=4, le=256, description="direct m = 2: equally spaced rays of a fan (plus the "
                                                        "four corner directions of its cell); V_2/mu^2 moves by "
                                                        "4.3% from 16 to 32 rays (docs/spring_network.md)")
    fan_rings: int = Field(6, ge=2, le=40, description="direct m = 2: nodes per ray at R 2^-k, k = 0..fan_rings - 1 "
                                                       "(at least 2: rings 0 and 1 tell a linear zero from an isolated one)")
    spring_stiffness: float = Field(1.0, gt=0.0, le=1e4,
                                    description="springs: stiffness of the broken-pair springs relative to the contacts")
    v_low: float = Field(1e-16, gt=0.0, description="springs: lower edge of the V/N window")
    v_high: float = Field(2e-16, gt=0.0, description="springs: upper edge of the V/N window")
    dphi: float = Field(1e-4, gt=0.0, le=0.1, description="springs: first compression step from the warm start")
    dphi_min: float = Field(1e-15, gt=0.0)
    max_cycles: int = Field(100_000, ge=1)

    @model_validator(mode="after")
    def _consistent(self):
        if not self.v_low < self.v_high:
            raise ValueError(f"v_low ({self.v_low}) must be below v_high ({self.v_high})")
        if self.solver == "springs" and self.tension != "spring":
            raise ValueError("solver 'springs' ends a branch where its one-sided contacts open, i.e. "
                             "tension 'spring'; use solver 'direct' for tension 'frictional'")
        return self


def broken_sets(n_contacts: int, m: int) -> list[tuple[int, ...]]:
    """All N_b = binom(N_c^0, m) choices of contacts to break."""
    return list(itertools.combinations(range(n_contacts), m))


class SpringNetwork(Enumerator):
    """Branches of saddle order m = 1, 2 around m = 0 packings."""

    name = "spring_network"
    Params = SpringNetworkParams

    def system(self, parent: Packing, broken=()) -> ConstraintSystem:
        return ConstraintSystem.from_parent(parent, broken)

    def _jammer(self, system: ConstraintSystem, minimizer: Minimizer | None, law):
        if self.params.solver != "springs":
            return None
        if minimizer is None or law is None:
            raise ValueError("solver 'springs' needs a minimizer and the frictionless contact law")
        if law.needs_rotation:
            raise ValueError(f"solver 'springs' relaxes frictionless disks; contact law {law.name!r} has rotations")
        relax, mp = minimizer.kernel(law)
        p = self.params
        return SpringJammer(system, relax, mp, p.spring_stiffness, p.v_low, p.v_high, p.dphi,
                            p.dphi_min, p.max_cycles)

    def trace(self, system: ConstraintSystem, minimizer: Minimizer | None = None, law=None) -> BranchTrace:
        """One branch (the broken set of ``system``)."""
        if system.m not in (1, 2):
            raise ValueError(f"spring_network traces m = 1 lines and m = 2 sheets, not m = {system.m}")
        tracer_cls = LineTracer if system.m == 1 else SheetTracer
        return tracer_cls(system, self.params, self._jammer(system, minimizer, law)).trace()

    def trace_parent(self, parent: Packing, m: int, minimizer: Minimizer | None = None,
                     law=None, first: int = 0, count: int | None = None) -> Iterator[BranchTrace]:
        """The branches of order m of one parent, in the order of
        :func:`broken_sets`: all of them, or the ``count`` from index
        ``first`` on (one work unit's share; each branch is traced on its own,
        so a share gives the same branches as the whole)."""
        base = self.system(parent)
        sets = broken_sets(base.k, m)
        for broken in sets[first:len(sets) if count is None else first + count]:
            yield self.trace(base.with_broken(broken), minimizer, law)

    def generate(self, task: EnumerationTask) -> Iterator[Packing]:
        m = task.count
        for p_index, parent in enumerate(task.parents):
            for b_index, br in enumerate(self.trace_parent(parent, m, task.minimizer, task.law)):
                for k, node in enumerate(br.points):
                    pos, box = br.system.positions_full(node.u)
                    yield Packing(pos, parent.diameters, box, meta={
                        "parent": p_index, "branch": b_index, "index": k,
                        "broken": br.system.broken_global(), "lambdas": node.lam.tolist(),
                        "genuine": br.system.genuine, "solver": br.solver})


@hookimpl
def families_plugins():
    return [SpringNetwork]
