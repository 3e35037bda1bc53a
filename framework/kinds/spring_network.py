"""Experiment kind ``spring_network``: every m = 1 and m = 2 branch of stored
m = 0 packings, mu_min at every branch point, and V_m(mu).

Parents come from a stored ``jamming_ensemble`` experiment, by name
(``parents: {experiment: n6_frictionless, m: 0, one_per_family: true}``):
one packing per distinct family (the lowest packing id), or every packing.

Work units: one per (parent, m) and share of at most ``branches_per_unit``
of its binom(N_c^0, m) branches (m = 2 shares first, the longest work first,
so that both workers stay busy to the end).  ``execute`` traces the unit's
branches with the ``spring_network`` enumerator, computes
mu_min of every node with the chosen StabilityEstimator (on the kept
contacts, built directly: they sit exactly at r = s), and integrates each
branch's V(mu) on the experiment's mu grid (:mod:`framework.physics.volumes`, for
each configured measure).  ``persist`` writes a ``packings`` row, a
``mu_min`` row and a ``branch_points`` row per inside node and one
``branches`` row per branch (its V(mu) curves in ``info``).  ``finalize``
sums the genuine branches into ``volumes`` (per m, mu, measure) and
writes the observables: branches per parent against N_b = binom(N_c^0, m),
genuine branches, and the small-mu slope of log V_m^(1/m) against log mu.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator
from sqlalchemy import select

from framework import plotting_families
from framework.physics.balance import BalanceError
from framework.config import (LIST_MAX, N_MAX, NAME_MAX, TRIALS_MAX, ConfigError, ConfigModel, ExperimentConfig,
                              PluginRef)
from framework.experiments import ExperimentKind, Unit
from framework.physics.packing import Observables, Packing, packing_fraction
from framework.store import (BranchPointRow, BranchRow, MuMinRow, Observable, PackingRow,
                             VolumeRow, encode_array, packing_row, parameters_key, row_packing)
from framework.physics.volumes import (fan_triangles, line_volume, log_mu_grid, sheet_triangles, sheet_volume,
                               small_mu_slope, triangle_shares, vertex_row)

MEASURES = ("configuration", "parameter")


class ParentSelection(ConfigModel):
    """Which stored packings are parents."""

    experiment: str = Field(min_length=1, max_length=NAME_MAX,
                            description="name of a stored jamming_ensemble experiment")
    m: Literal[0] = Field(0, description="saddle order of the parents (branches grow from m = 0)")
    one_per_family: bool = Field(True, description="one parent per distinct family (lowest id), or every packing")
    families: list[int] | None = Field(None, max_length=TRIALS_MAX,
                                       description="only these family labels (default: all)")
    n: int | None = Field(None, ge=4, le=N_MAX, description="only parents with this N (default: all)")


class MuGrid(ConfigModel):
    """Log-spaced mu values at which V_m(mu) is stored."""

    low: float = Field(1e-4, gt=0.0)
    high: float = Field(10.0, gt=0.0)
    points: int = Field(51, ge=2, le=10000)

    @model_validator(mode="after")
    def _order(self):
        if not self.low < self.high:
            raise ValueError(f"low ({self.low}) must be below high ({self.high})")
        return self


class SlopeFit(ConfigModel):
    """mu range of the small-mu fit of log V_m^(1/m) against log mu."""

    mu_low: float = Field(1e-3, gt=0.0)
    mu_high: float = Field(3e-2, gt=0.0)

    @model_validator(mode="after")
    def _order(self):
        if not self.mu_low < self.mu_high:
            raise ValueError(f"mu_low ({self.mu_low}) must be below mu_high ({self.mu_high})")
        return self


class SpringNetworkConfig(ExperimentConfig):
    plugin_fields = {"enumerator": "enumerator", "stability": "stability", "minimizer": "minimizer"}

    kind: Literal["spring_network"]
    parents: ParentSelection
    orders: list[int] = Field([1, 2], max_length=2, description="saddle orders to enumerate (1 and/or 2)")
    enumerator: PluginRef = PluginRef(name="spring_network")
    stability: PluginRef = PluginRef(name="lp")
    minimizer: PluginRef = PluginRef(name="fire")
    mu_grid: MuGrid = MuGrid()
    measures: list[Literal["configuration", "parameter"]] = Field(
        list(MEASURES), description="volumes to integrate: configuration space and/or lambda space")
    slope_fit: list[SlopeFit] = Field(
        [SlopeFit()], max_length=LIST_MAX, description="mu ranges of the small-mu fits of log V_m^(1/m) against log mu (one or a list)")
    prefactor_mu: float = Field(1e-3, gt=0.0, description="mu at which V_m(mu) / mu^m is reported "
                                                         "(observable volume_prefactor; log-log interpolation)")
    branches_per_unit: int = Field(
        16, ge=1, le=TRIALS_MAX, description="branches of one (parent, m) traced in one work unit: smaller "
        "units balance the workers, larger ones store less often (the results do not depend on it)")

    @field_validator("slope_fit", mode="before")
    @classmethod
    def _one_or_many(cls, v):
        return [v] if isinstance(v, (dict, SlopeFit)) else v

    @field_validator("orders")
    @classmethod
    def _orders(cls, v):
        if not v or any(m not in (1, 2) for m in v) or len(set(v)) != len(v):
            raise ValueError(f"orders must be distinct values among 1 and 2 (got {v})")
        return sorted(v)

    @field_validator("measures")
    @classmethod
    def _measures(cls, v):
        if not v or len(set(v)) != len(v):
            raise ValueError(f"measures must be a non-empty list of distinct names among {MEASURES}")
        return v

    @model_validator(mode="after")
    def _is_spring_network(self):
        if self.enumerator.name != "spring_network":
            raise ValueError(f"enumerator: the spring_network kind needs the 'spring_network' enumerator, "
                             f"got {self.enumerator.name!r}")
        return self


def _parent_rows(cfg: SpringNetworkConfig, store) -> list[PackingRow]:
    sel = cfg.parents
    exp = store.find_experiment(sel.experiment)
    if exp is None:
        raise ConfigError(cfg.name, [f"parents.experiment: no stored experiment named {sel.experiment!r}; "
                                     "run it first (families run ...)"])
    rows = [r for r in store.packings(exp.id, saddle_order=sel.m)
            if r.status == "jammed" and (sel.n is None or r.n == sel.n)
            and (sel.families is None or r.family in sel.families)]
    if sel.one_per_family:
        first = {}
        for r in rows:
            if r.family is not None and r.family not in first:
                first[r.family] = r
        rows = [first[f] for f in sorted(first)]
    if not rows:
        raise ConfigError(cfg.name, [f"parents: experiment {sel.experiment!r} has no jammed packings with "
                                     f"m = {sel.m} matching the selection"])
    return rows


class SpringNetworkKind(ExperimentKind):
    name = "spring_network"
    Config = SpringNetworkConfig
    description = "m = 1, 2 branches of m = 0 packings by the spring-network method; V_m(mu)"
    plots = {"fig1b": plotting_families.fig1b_lines, "fig2c": plotting_families.fig2c_contour,
             "fig3": plotting_families.fig3_volumes}

    def check(self, cfg, store):
        _parent_rows(cfg, store)

    def units(self, cfg, store):
        out = []
        rows = _parent_rows(cfg, store)
        for m in sorted(cfg.orders, reverse=True):      # m = 2 sheets cost most: hand them out first
            for row in rows:
                p = row_packing(row)
                # an m = 0 parent has N_c = N_c^0 backbone contacts, the ones the branches break
                total = math.comb(int(row.n_contacts), m)
                step = cfg.branches_per_unit
                for first in range(0, total, step):
                    count = min(step, total - first)
                    key = f"parent={row.id}/m={m}" + ("" if count == total else f"/branches={first}-{first + count}")
                    out.append(Unit(key, int(row.id), {
                        "parent_id": int(row.id), "family": row.family, "m": m, "first": first, "count": count,
                        "n_contacts": int(row.n_contacts), "positions": p.positions.tolist(),
                        "diameters": p.diameters.tolist(), "box": p.box.tolist()}))
        return out

    # -- compute -----------------------------------------------------------
    def execute(self, cfg, unit, registry):
        pl = unit.payload
        parent = Packing(np.array(pl["positions"]), np.array(pl["diameters"]), np.array(pl["box"]))
        enum = cfg.enumerator.create("enumerator", registry)
        estimator = cfg.stability.create("stability", registry)
        minimizer = law = None
        if enum.params.solver == "springs":
            minimizer = cfg.minimizer.create("minimizer", registry)
            law = registry.create("contact_law", "frictionless")
        mu = log_mu_grid(cfg.mu_grid.low, cfg.mu_grid.high, cfg.mu_grid.points)
        k = enum.system(parent).k
        if k != pl["n_contacts"]:
            raise RuntimeError(f"parent {pl['parent_id']}: the unit was planned for {pl['n_contacts']} contacts, "
                               f"the constraint system has {k}")
        branches = []
        for br in enum.trace_parent(parent, pl["m"], minimizer, law, pl["first"], pl["count"]):
            branches.append(self._evaluate(br, estimator, mu, cfg.measures, enum.params))
        return {"parent_id": pl["parent_id"], "family": pl["family"], "m": pl["m"],
                "n_contacts": branches[0]["system"].k if branches else 0, "branches": branches,
                "estimator": estimator.describe(), "enumerator": enum.describe()}

    @staticmethod
    def _mu_min(estimator, system, u, near=None):
        try:
            net = system.kept_network(u)
            return estimator.mu_min(net) if near is None else estimator.mu_min_near(net, near)
        except BalanceError:
            return None

    def _evaluate(self, br, estimator, mu, measures, eparams):
        sysm = br.system
        # node by node in the trace's order (a line's arclength, a sheet's flood fill:
        # mostly neighbours), each started near the last finite, positive mu_min
        results, near = [], None
        for nd in br.nodes:
            res = self._mu_min(estimator, sysm, nd.u, near)
            results.append(res)
            if res is not None and math.isfinite(res.mu_min) and res.mu_min > 0.0:
                near = res.mu_min
        # None: no backbone to balance (inf); a failed estimate is NaN, which the
        # volumes never count (framework.physics.volumes.mu_angle)
        mus = np.array([math.inf if r is None else r.mu_min for r in results])
        isolated = classify_zeros(br, mus)
        # the experiment's mu grid and mu = inf (the branch's whole measure) in one pass
        mu_all = np.append(mu, math.inf)
        volumes, whole = {}, {}
        if sysm.m == 1:
            keep = np.array([i not in isolated for i in range(len(br.nodes))], dtype=bool)
            s = np.array([nd.coords[0] for nd in br.nodes])
            e = np.array([nd.margin for nd in br.nodes])
            for meas in measures:
                J = np.array([nd.jac_config if meas == "configuration" else nd.jac_param for nd in br.nodes])
                V = line_volume(s[keep], J[keep], e[keep], mus[keep], mu_all)
                volumes[meas], whole[meas] = V[:-1], V[-1]
            ds = np.diff(s)
            cell = 0.5 * (np.concatenate([[0.0], ds]) + np.concatenate([ds, [0.0]]))
        else:
            # one mesh per element (configuration J, or 1 in parameter space, which also
            # gives the fan nodes' area shares)
            meshes = {flag: _sheet_triangles(br, mus, flag)
                      for flag in {meas == "configuration" for meas in measures} | {False}}
            for meas in measures:
                V = sheet_volume(meshes[meas == "configuration"][0], mu_all, meas == "configuration")
                volumes[meas], whole[meas] = V[:-1], V[-1]
            fan_area = meshes[False][1]
            h = br.info["dlambda"]
            inside = {nd.grid for nd in br.nodes if nd.inside and nd.grid is not None}
            cell = []
            for i, nd in enumerate(br.nodes):
                if nd.grid is None:
                    cell.append(fan_area.get(i, 0.0))   # fan node: a third of its triangles' area
                    continue
                a, b = nd.grid
                cells = sum(all(c in inside for c in ((a + x, b + y), (a + x - 1, b + y), (a + x, b + y - 1),
                                                      (a + x - 1, b + y - 1)))
                            for x in (0, 1) for y in (0, 1))
                cell.append(0.25 * cells * h * h)
            cell = np.array(cell)
        points = []
        for k, (nd, res) in enumerate(zip(br.nodes, results)):
            if not nd.inside:
                continue
            pos, box = sysm.positions_full(nd.u)
            net = sysm.kept_network(nd.u)
            q2, spec = sysm.invariants(nd.u, net.alive)
            obs = Observables(sysm.parent.n, net.n_prime, net.n_contacts, net.saddle_order, net.z,
                              packing_fraction(sysm.parent.diameters, box), q2, spec)
            packing = Packing(pos, sysm.parent.diameters, box, mu=0.0, meta={
                "status": "branch_point", "solver": br.solver, "lambdas": nd.lam.tolist(),
                "constraint_error": sysm.constraint_error(nd.u, nd.lam),
                "min_gap": float(np.min(sysm.gaps(nd.u), initial=np.inf)), "margin": float(nd.margin)})
            points.append({"packing": packing, "network": net, "obs": obs, "index": k,
                           "lambdas": nd.lam.tolist(), "coords": list(nd.coords), "mu": res,
                           "weight": float(nd.jac_config * cell[k])})
        total = float(whole["configuration"]) if "configuration" in whole else None
        failures = sum(1 for r in results if r is not None and r.status == "failed")
        return {"system": sysm, "trace": br, "volumes": {k: v.tolist() for k, v in volumes.items()},
                "points": points, "measure": total, "failures": failures}

    # -- store -------------------------------------------------------------
    def persist(self, session, experiment, unit_row, result):
        est = result["estimator"]
        for b in result["branches"]:
            sysm, br = b["system"], b["trace"]
            brow = BranchRow(experiment_id=experiment.id, unit_id=unit_row.id,
                             parent_packing_id=result["parent_id"], m=sysm.m, broken=sysm.broken_global(),
                             solver=br.solver, n_points=len(b["points"]), end_reason=br.end_reason,
                             measure=b["measure"], genuine=sysm.genuine,
                             info={"family": result["family"], "broken_index": list(sysm.broken),
                                   "not_genuine": sysm.not_genuine_reason,
                                   "mu_min_failures": b["failures"],
                                   "n_contacts_parent": sysm.k, "n_prime_parent": sysm.n_prime,
                                   "volumes": b["volumes"], "nodes": len(br.nodes),
                                   **{k: v for k, v in br.info.items() if k != "tangent"}})
            session.add(brow)
            prow = [packing_row(p["packing"], p["network"], p["obs"], experiment_id=experiment.id,
                                unit_id=unit_row.id, trial=p["index"]) for p in b["points"]]
            session.add_all(prow)
            session.flush()
            for p, row in zip(b["points"], prow):
                res = p["mu"]
                session.add(BranchPointRow(branch_id=brow.id, packing_id=row.id, index=p["index"],
                                           lambdas=p["lambdas"], arclength=p["coords"],
                                           mu_min=None if res is None or math.isnan(res.mu_min) else float(res.mu_min),
                                           weight=p["weight"]))
                if res is not None and res.status != "failed":   # a failure has no value to store
                    session.add(MuMinRow(experiment_id=experiment.id, unit_id=unit_row.id, packing_id=row.id,
                                         estimator=est["name"], params=est["params"], value=float(res.mu_min),
                                         status=res.status, residual=_residual(res.residual),
                                         seconds=res.seconds,
                                         forces=encode_array(np.stack([res.f_n, res.f_t]))))

    def finalize(self, store, experiment, cfg):
        mu = log_mu_grid(cfg.mu_grid.low, cfg.mu_grid.high, cfg.mu_grid.points)
        with store.sessions() as s:
            rows = list(s.scalars(select(BranchRow).where(BranchRow.experiment_id == experiment.id)))
        # sums in a fixed order (parent, m, broken set), whatever order the workers stored them in
        rows.sort(key=lambda r: (r.parent_packing_id, r.m, tuple(r.broken)))
        summary = {"orders": {}}
        with store.transaction() as s:
            s.query(VolumeRow).filter(VolumeRow.experiment_id == experiment.id).delete()
            s.query(Observable).filter(Observable.experiment_id == experiment.id).delete()

            def obs(name, value, count, error=0.0, **params):
                if not (math.isfinite(value) and math.isfinite(error)):
                    return   # e.g. no slope without two volumes > 0 in the fit range (see the summary)
                s.add(Observable(experiment_id=experiment.id, observable=name, parameters=parameters_key(**params),
                                 value=float(value), error=float(error), count=int(count)))

            for m in cfg.orders:
                mine = [r for r in rows if r.m == m]
                genuine = [r for r in mine if r.genuine]
                per_parent = {}
                for r in mine:
                    d = per_parent.setdefault(r.parent_packing_id, {"family": r.info["family"], "found": 0,
                                                                    "genuine": 0, "N_b": math.comb(r.info["n_contacts_parent"], m),
                                                                    "points": 0, "ends": {}})
                    d["found"] += 1
                    d["genuine"] += int(r.genuine)
                    d["points"] += r.n_points
                    d["ends"][r.end_reason] = d["ends"].get(r.end_reason, 0) + 1
                for pid, d in per_parent.items():
                    obs("branches", d["found"], d["found"], m=m, parent=pid)
                    obs("genuine_branches", d["genuine"], d["found"], m=m, parent=pid)
                    obs("N_b", d["N_b"], d["found"], m=m, parent=pid)
                out = {"parents": {str(k): v for k, v in per_parent.items()}, "branches": len(mine),
                       "genuine": len(genuine), "points": sum(r.n_points for r in mine), "slope": {},
                       "not_genuine": {}, "zeros": {}, "mu_min_failures": 0}
                for r in mine:
                    why = (r.info or {}).get("not_genuine")
                    if why:
                        out["not_genuine"][why] = out["not_genuine"].get(why, 0) + 1
                    out["mu_min_failures"] += int((r.info or {}).get("mu_min_failures", 0))
                    for z in (r.info or {}).get("events", []) + (r.info or {}).get("critical_points", []):
                        key = "/".join([z["kind"]] + ([z["zero"]] if z.get("zero") else []) +
                                       (["degenerate"] if z.get("degenerate") else []) +
                                       ([] if r.genuine else ["not_genuine"]))
                        out["zeros"][key] = out["zeros"].get(key, 0) + 1
                for why, count in out["not_genuine"].items():
                    obs("not_genuine_branches", count, len(mine), m=m, reason=why)
                for key, count in out["zeros"].items():
                    obs("zeros_of_mu_min", count, len(mine), m=m, kind=key)
                obs("mu_min_failures", out["mu_min_failures"], out["points"], m=m)
                for meas in cfg.measures:
                    V = np.zeros(mu.size)
                    for r in genuine:
                        V += np.asarray(r.info["volumes"][meas])
                    V_all = np.zeros(mu.size)
                    for r in mine:
                        V_all += np.asarray(r.info["volumes"][meas])
                    for x, v, va in zip(mu, V, V_all):
                        # genuine branches under the measure's name, every branch (rattler and
                        # floppy-pair families too) under "<measure>_all"
                        s.add(VolumeRow(experiment_id=experiment.id, m=m, mu=float(x), measure=meas,
                                        volume=float(v), n_branches=len(genuine)))
                        s.add(VolumeRow(experiment_id=experiment.id, m=m, mu=float(x), measure=f"{meas}_all",
                                        volume=float(va), n_branches=len(mine)))
                    for rng in cfg.slope_fit:
                        fit = small_mu_slope(mu, V, m, rng.mu_low, rng.mu_high)
                        obs("volume_slope", fit["slope"], fit["points"], fit["error"], m=m, measure=meas,
                            mu_low=fit["mu_low"], mu_high=fit["mu_high"])
                        out["slope"].setdefault(meas, []).append(fit)
                    obs("volume_total", V[-1], len(genuine), m=m, measure=meas, mu=float(mu[-1]))
                    pref = volume_prefactor(mu, V, m, cfg.prefactor_mu)
                    obs("volume_prefactor", pref, len(genuine), m=m, measure=meas, mu=cfg.prefactor_mu)
                    out.setdefault("prefactor", {})[meas] = pref
                    out.setdefault("V", {})[meas] = V.tolist()
                if set(MEASURES) <= set(cfg.measures):
                    # shape difference of the two measures: V normalised at the top of the grid
                    Vc, Vp = np.asarray(out["V"]["configuration"]), np.asarray(out["V"]["parameter"])
                    ok = (Vc > 0) & (Vp > 0)
                    diff = float(np.max(np.abs(np.log(Vc[ok] / Vc[-1]) - np.log(Vp[ok] / Vp[-1])))) if ok.any() else math.nan
                    obs("measure_shape_difference", diff, int(ok.sum()), m=m)
                    out["measure_shape_difference"] = diff
                summary["orders"][str(m)] = out
        summary["mu"] = mu.tolist()
        return summary


def volume_prefactor(mu, V, m: int, at: float) -> float:
    """V_m(mu) / mu^m at ``at``, interpolated linearly in (log mu, log V)
    between the grid values either side (NaN outside the grid or where V = 0)."""
    mu, V = np.asarray(mu, float), np.asarray(V, float)
    ok = V > 0
    if ok.sum() < 2 or not mu[ok].min() <= at <= mu[ok].max():
        return math.nan
    return float(np.exp(np.interp(math.log(at), np.log(mu[ok]), np.log(V[ok]))) / at ** m)


#: A zero of mu_min is *linear* when mu_min at the innermost nodes around it
#: is below this fraction of mu_min at the nodes twice as far (1/2 for
#: mu_min proportional to the distance; ~1 when mu_min stays finite nearby).
LINEAR_ZERO_RATIO = 0.75


def classify_zeros(br, mus) -> set:
    """Mark each zero of mu_min on a branch *linear* or *isolated*; return the
    node indices of the isolated zeros.

    A one-signed kept self-stress makes mu_min = 0 at the point.  Nearby the
    frictional balance problem either still holds forces close to it, and
    mu_min grows like the distance (a linear zero: V_1 ~ mu, V_2 ~ mu^2), or
    it does not, and mu_min jumps to a finite value or to inf (an isolated
    zero: a point of measure zero, measured on the N = 6 sheets where the
    self-stress vanishes on one contact or the frictional null space turns
    away from it).  The test compares mu_min at the innermost nodes around the
    zero with the nodes twice as far (line: s* +- ds 2^-k, the two smallest
    offsets on each side; sheet: rings 0 and 1 of every ray): linear when the
    median ratio is below :data:`LINEAR_ZERO_RATIO` and no innermost node is
    infeasible.  Sets ``"zero"`` in each event / critical point of
    ``br.info``; an isolated zero's node is left out of the integration (a
    line drops it, a fan's inner triangles take their centre from the first
    ring).
    """
    nodes, isolated = br.nodes, set()
    if br.system.m == 1:
        for index, ev in enumerate(br.info.get("events", [])):
            if ev["kind"] != "one_signed":
                continue   # a mixed self-stress: mu_min > 0 there, no zero to classify
            near = {}
            for i, nd in enumerate(nodes):
                if nd.info.get("near_event", (None,))[0] == index:
                    near[nd.info["near_event"][1]] = i
            centre = near.pop(0.0, None)
            ratios, blocked = [], False
            for side in (-1.0, 1.0):
                offs = sorted(abs(d) for d in near if d * side > 0)
                if len(offs) >= 2:
                    m0, m1 = mus[near[side * offs[0]]], mus[near[side * offs[1]]]
                    blocked |= not np.isfinite(m0)
                    if np.isfinite(m1) and m1 > 0:
                        ratios.append(m0 / m1)
            if centre is None or not ratios:
                ev["zero"] = "unresolved"
                continue
            ev["zero"] = "linear" if (not blocked and np.median(ratios) < LINEAR_ZERO_RATIO) else "isolated"
            if ev["zero"] == "isolated" and mus[centre] == 0.0:
                isolated.add(centre)
        return isolated
    fans: dict[int, dict] = {}
    for i, nd in enumerate(nodes):
        fan = nd.info.get("fan")
        if fan is not None:
            fans.setdefault(fan[0], {})[(fan[1], fan[2])] = i
    for f, crit in enumerate(br.info.get("critical_points", [])):
        where = fans.get(f)
        if not where:
            crit["zero"] = "no_fan"
            continue
        ratios, blocked = [], False
        for (j, k), i in where.items():
            if k == 0 and (j, 1) in where:
                m0, m1 = mus[i], mus[where[(j, 1)]]
                blocked |= not np.isfinite(m0)
                if np.isfinite(m1) and m1 > 0:
                    ratios.append(m0 / m1)
        crit["zero"] = ("linear" if ratios and not blocked and np.median(ratios) < LINEAR_ZERO_RATIO
                        else "isolated")
        if crit["zero"] == "isolated":
            isolated.add(where[(-1, -1)])
    return isolated


def _sheet_triangles(br, mus, configuration: bool) -> tuple[np.ndarray, dict]:
    """Triangles (T, 3, 5) of a sheet for :func:`framework.physics.volumes.sheet_volume`
    and the fan nodes' shares of them ({node index: weight}).

    The grid cells, less the cells holding a fan, are split in two triangles
    each (:func:`sheet_triangles`); each fan around a zero of mu_min covers its
    cell by :func:`fan_triangles`.  ``configuration``: J is the
    configuration-space element, else 1 (parameter space)."""
    nodes = br.nodes
    verts = np.array([vertex_row(nd.coords[0], nd.coords[1], nd.margin, mu_k,
                                 nd.jac_config if configuration else 1.0) for nd, mu_k in zip(nodes, mus)],
                     dtype=np.float64).reshape(-1, 5)
    grid, fans = {}, {}
    for i, nd in enumerate(nodes):
        if nd.grid is not None:
            grid[nd.grid] = (nd.margin, mus[i], nd.jac_config if configuration else 1.0)
            continue
        f, j, k = nd.info["fan"]
        fan = fans.setdefault(f, {"centre": None, "rays": {}})
        if j < 0:
            fan["centre"] = i
        else:
            fan["rays"].setdefault(j, {})[k] = i
    crit = br.info.get("critical_points", [])
    parts = [sheet_triangles(grid, br.info["dlambda"], skip=[tuple(crit[f]["cell"]) for f in fans])]
    weights: dict[int, float] = {}
    for f, fan in fans.items():
        idx = fan_triangles(fan["centre"], [[fan["rays"][j][k] for k in sorted(fan["rays"][j])]
                                            for j in sorted(fan["rays"])])
        rows = verts[idx]
        if crit[f].get("zero") == "isolated":
            # mu_min = 0 at the centre only: each inner triangle takes its centre's
            # values (position kept) from the mean of its two first-ring nodes
            inner = idx[:, 0] == fan["centre"]
            rows[inner, 0, 2:] = 0.5 * (rows[inner, 1, 2:] + rows[inner, 2, 2:])
        parts.append(rows)
        for i, w in zip(idx.ravel(), triangle_shares(rows).ravel()):
            weights[int(i)] = weights.get(int(i), 0.0) + float(w)
    return np.concatenate(parts), weights


def _residual(x: float) -> float:
    """A certificate's residual; inf when there is no certificate (mu_min =
    inf: NaN would be stored as NULL in a NOT NULL column)."""
    return float(x) if math.isfinite(x) else math.inf
