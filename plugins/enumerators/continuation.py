"""Tracing a branch: pseudo-arclength continuation of m = 1 lines, flood
fill of m = 2 sheets on a (lambda_1, lambda_2) grid, for either solver.

Result: a :class:`BranchTrace` of :class:`Node` s.  Every node carries the
state u (backbone positions and box, see :mod:`spring_constraints`), the
broken lambdas, its coordinates on the branch (arclength s for a line,
lambda - 1 for a sheet), the measure elements (the configuration-space
Jacobian and the parameter-space one), its margin (min of the gap and
tension margins; positive inside) and whether it is *inside* (a stored
branch point) or a converged neighbour just outside the sheet (kept only
so that :mod:`framework.physics.volumes` can clip the sheet's edge).

Configuration-space metric (docs/spring_network.md): Euclidean in the
backbone positions in units of the small diameter, centre-of-mass
translation removed (the gauge keeps the centre of mass fixed, so every
tangent has zero mean displacement), plus dL^2 of the cell side when
``metric_box``.  Line element |du/ds|, sheet element sqrt(det(T^T T)) with
T = du/dlambda (Gram determinant).  Parameter space: |dlambda/ds| for a
line, 1 (dlambda_1 dlambda_2) for a sheet.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from plugins.enumerators.spring_constraints import ConstraintSystem

#: index of the cell side L in the continuation vector y = (X, L, lambda)
L_INDEX = -2


class _CorrectorFailed(Exception):
    """The pseudo-arclength corrector did not converge during event location."""


@dataclass
class Node:
    u: np.ndarray
    lam: np.ndarray
    coords: list            # line: [s]; sheet: [lambda_1 - 1, lambda_2 - 1]
    jac_config: float       # configuration-space measure element
    jac_param: float        # parameter-space measure element
    margin: float
    inside: bool = True
    grid: tuple | None = None   # sheet: integer grid index (a, b)
    info: dict = field(default_factory=dict)


@dataclass
class BranchTrace:
    system: ConstraintSystem
    solver: str
    nodes: list
    end_reason: str
    info: dict = field(default_factory=dict)

    @property
    def points(self) -> list:
        return [nd for nd in self.nodes if nd.inside]


class Tracer:
    """Shared machinery: margins, Newton at fixed lambda, measure elements."""

    def __init__(self, system: ConstraintSystem, params, jammer=None):
        self.sys = system
        self.p = params
        self.jammer = jammer   # SpringJammer for solver "springs"
        self.box_weight = 1.0 if params.metric_box else 0.0
        self.n_solves = 0
        # sheets (a lambda grid) cannot pass a fold: see SheetTracer.trace
        self.fold_sign = None

    # -- margins ------------------------------------------------------------
    def margins(self, u: np.ndarray, lam, include_lambda: bool) -> dict:
        """All margins (positive inside) of state u."""
        out = {"gap": float(np.min(self.sys.gaps(u), initial=np.inf))}
        if include_lambda:
            out["recontact"] = float(np.min(np.asarray(lam) - 1.0))
        mode = self.p.tension
        if mode in ("spring", "either"):
            out["tension"], out["f_min"], out["pressure"] = self.sys.spring_margin(u)
        if mode == "frictional" or (mode == "either" and out["tension"] <= 0.0):
            # "either": the spring network's domain, continued past its tension
            # edges wherever the kept contacts are still frictionally stable (the
            # frictional LP is solved only where the spring margin has run out)
            out["frictional"] = self.sys.frictional_margin(u)
            out["tension"] = max(out.get("tension", -np.inf), out["frictional"])
        if self.fold_sign is not None:
            out["fold"] = self.fold_sign * self.sys.fold_indicator(u)
        return out

    #: the margins whose minimum decides inside / outside
    MARGINS = ("gap", "recontact", "tension", "fold")

    @classmethod
    def margin_value(cls, mg: dict) -> float:
        return min(v for k, v in mg.items() if k in cls.MARGINS)

    @classmethod
    def reason(cls, mg: dict) -> str:
        """Which end a state beyond the branch has reached."""
        worst = min(cls.MARGINS, key=lambda k: mg.get(k, np.inf))
        if worst == "fold":
            return "singular"
        if worst in ("gap", "recontact"):
            return "contact"
        if "pressure" in mg and "frictional" not in mg and mg["pressure"] < abs(mg["f_min"]):
            return "singular"
        return "tension"

    # -- measure elements ---------------------------------------------------
    def metric_norm(self, du: np.ndarray) -> float:
        """|du| in the configuration metric (du has zero mean displacement)."""
        dx = du[:-1]
        return float(np.sqrt(dx @ dx + self.box_weight * du[-1] ** 2))

    def gram_element(self, T: np.ndarray) -> float:
        """sqrt det(T^T G T) for T = du/dlambda (columns)."""
        G = T.copy()
        G[-1] *= np.sqrt(self.box_weight)
        return float(np.sqrt(max(np.linalg.det(G.T @ G), 0.0)))

    # -- Newton at fixed lambda ----------------------------------------------
    def newton(self, u: np.ndarray, lam):
        """Solve g(u, lam) = 0 from ``u``; returns (u, converged)."""
        p = self.p
        u = np.array(u, dtype=np.float64, copy=True)
        for _ in range(p.newton_max_iter):
            self.n_solves += 1
            g = self.sys.residual(u, lam)
            if not np.all(np.isfinite(g)):
                return u, False
            if np.max(np.abs(g)) < p.newton_tol:
                return u, True
            try:
                u -= np.linalg.solve(self.sys.jacobian(u), g)
            except np.linalg.LinAlgError:
                return u, False
        g = self.sys.residual(u, lam)
        return u, bool(np.all(np.isfinite(g)) and np.max(np.abs(g)) < p.newton_tol)

    def solve_at(self, lam, u_guess: np.ndarray, u_prev: np.ndarray | None = None, lam_prev=None):
        """One branch point at fixed lambda with the configured solver."""
        if self.jammer is not None:
            u, info = self.jammer.solve(lam, u_guess)
            self.n_solves += 1
            return u, info
        if u_prev is not None:
            # tangent predictor from the neighbour
            try:
                u_guess = u_prev + self.sys.dudlambda(u_prev) @ (np.asarray(lam) - np.asarray(lam_prev))
            except np.linalg.LinAlgError:
                pass
        u, ok = self.newton(u_guess, lam)
        return (u if ok else None), ({} if ok else {"failure": "newton"})

    def parent_state(self) -> np.ndarray:
        """lambda = 1: the parent, polished onto the constraints (its
        contacts overlap by ~1e-8 at the jamming window)."""
        u, ok = self.newton(self.sys.u0(), np.ones(self.sys.m))
        if not ok:
            raise RuntimeError("Newton did not converge at lambda = 1 (singular parent network?)")
        return u


# --------------------------------------------------------------------------
# m = 1: lines
# --------------------------------------------------------------------------
class LineTracer(Tracer):
    """Pseudo-arclength continuation (direct) or a lambda grid (springs)."""

    def trace(self) -> BranchTrace:
        if self.jammer is None:
            return self._arclength()
        return self._lambda_grid()

    # direct -----------------------------------------------------------------
    def _augmented(self, y):
        u, lam = y[:-1], y[-1:]
        J = np.hstack([self.sys.jacobian(u), self.sys.jacobian_lambda()])
        return J, self.sys.residual(u, lam)

    def _tangent(self, y, t_prev):
        J, _ = self._augmented(y)
        A = np.vstack([J, t_prev[None, :]])
        rhs = np.zeros(A.shape[0])
        rhs[-1] = 1.0
        t = np.linalg.solve(A, rhs)
        return t / np.linalg.norm(t)

    def _corrector(self, y_pred, t):
        p = self.p
        y = y_pred.copy()
        for _ in range(p.newton_max_iter):
            self.n_solves += 1
            J, g = self._augmented(y)
            if not np.all(np.isfinite(g)):
                return None
            if np.max(np.abs(g)) < p.newton_tol and abs(t @ (y - y_pred)) < p.newton_tol:
                return y
            A = np.vstack([J, t[None, :]])
            rhs = np.concatenate([g, [t @ (y - y_pred)]])
            try:
                y = y - np.linalg.solve(A, rhs)
            except np.linalg.LinAlgError:
                return None
        J, g = self._augmented(y)
        return y if np.max(np.abs(g)) < p.newton_tol else None

    def _node(self, y, t, s):
        u, lam = y[:-1], y[-1:]
        mg = self.margins(u, lam, include_lambda=s > 0)
        return Node(u, lam.copy(), [float(s)], self.metric_norm(t[:-1]), float(abs(t[-1])),
                    self.margin_value(mg) if s > 0 else max(self.margin_value(mg), 0.0),
                    info={"tangent": t})

    def _arclength(self) -> BranchTrace:
        p = self.p
        u0 = self.parent_state()
        y = np.concatenate([u0, [1.0]])
        t0 = np.concatenate([self.sys.dudlambda(u0)[:, 0], [1.0]])
        t = t0 / np.linalg.norm(t0)
        nodes = [self._node(y, t, 0.0)]
        events = []
        s, reason = 0.0, "max_points"
        while len(nodes) < p.max_points:
            h, y_new = p.ds, None
            while h >= p.ds * 1e-6:
                y_new = self._corrector(y + h * t, t)
                if y_new is not None and np.linalg.norm(y_new - y) < 2.0 * h:
                    break
                y_new, h = None, 0.5 * h
            if y_new is None:
                reason = "singular"
                break
            if y_new[-1] > p.lambda_max:
                reason = "lambda_max"
                break
            t_new = self._tangent(y_new, t)
            nd = self._node(y_new, t_new, s + h)
            if nd.margin > 0.0:
                if p.events and t[L_INDEX] * t_new[L_INDEX] <= 0.0 and t[L_INDEX] != 0.0:
                    found = self._l_extremum(y, t, s, h, len(events))
                    if found is not None:
                        nodes.extend(found[0])
                        events.append(found[1])
                y, t, s = y_new, t_new, s + h
                nodes.append(nd)
                continue
            # an end lies within (0, h]: bisect the step length
            mg_out = self.margins(y_new[:-1], y_new[-1:], True)
            reason = self.reason(mg_out)
            lo, hi, best = 0.0, h, None
            while hi - lo > p.event_tol:
                mid = 0.5 * (lo + hi)
                ym = self._corrector(y + mid * t, t)
                if ym is None:
                    hi = mid
                    continue
                tm = self._tangent(ym, t)
                ndm = self._node(ym, tm, s + mid)
                if ndm.margin > 0.0:
                    lo, best = mid, ndm
                else:
                    hi = mid
            if best is not None:
                if p.events and t[L_INDEX] * best.info["tangent"][L_INDEX] < 0.0:
                    found = self._l_extremum(y, t, s, lo, len(events))
                    if found is not None:
                        nodes.extend(found[0])
                        events.append(found[1])
                nodes.append(best)
            break
        return BranchTrace(self.sys, "direct", nodes, reason, {"solves": self.n_solves, "events": events})

    # events: extrema of L along the line ------------------------------------
    def _on_step(self, y, t, s, x):
        """The corrected node a step x along the tangent t from y (or None)."""
        yx = self._corrector(y + x * t, t)
        if yx is None:
            return None
        return self._node(yx, self._tangent(yx, t), s + x)

    def _l_extremum(self, y, t, s, h, index: int):
        """Locate the zero of dL/ds inside the step (0, h] from node (y, t, s).

        At that point the kept contacts, at fixed L, have a frictionless
        self-stress (the tangent then moves positions only, so the square
        rigidity matrix of the kept bars at fixed L is singular): a one-signed
        self-stress is a frictionless jammed state, mu_min = 0 exactly there
        and linear in |s - s*| on both sides; a mixed one leaves mu_min > 0.
        The zero is found by Brent's method on the L component of the
        corrected tangent (to 1e-14 in s, or ``event_tol`` if that is
        tighter), and nodes at s* +- ds 2^-k (k = 1..``event_refine``) are
        added inside the step so that the piecewise-linear mu_min of
        :mod:`framework.physics.volumes` follows the V around the zero.  Each of these
        nodes carries ``info["near_event"] = (index, s - s*)``.  Returns
        (nodes in order of s, event record) or None when the corrector fails.
        """
        p = self.p
        cache = {}

        def lcomp(x):
            nd = self._on_step(y, t, s, x)
            if nd is None:
                raise _CorrectorFailed
            cache[x] = nd
            return float(nd.info["tangent"][L_INDEX])

        try:
            f0 = float(t[L_INDEX])
            fh = lcomp(h)
            if f0 * fh > 0.0:
                return None
            xs = scipy.optimize.brentq(lambda x: f0 if x == 0.0 else lcomp(x), 0.0, h,
                                       xtol=min(p.event_tol, 1e-14), rtol=4 * np.finfo(float).eps,
                                       maxiter=200)
        except (_CorrectorFailed, ValueError, RuntimeError):
            return None
        star = cache.get(xs) or self._on_step(y, t, s, xs)
        if star is None:
            return None
        kind, stress = self.sys.kept_self_stress_sign(star.u)
        star.info["event"] = kind
        record = {"s": float(s + xs), "lambda": float(star.lam[0]), "kind": kind,
                  "stress_min_over_max": stress, "L": float(star.u[-1])}
        xs_all = {xs}
        for k in range(1, p.event_refine + 1):
            d = p.ds * 0.5 ** k
            for x in (xs - d, xs + d):
                if 0.0 < x < h and all(abs(x - z) > 1e-3 * d for z in xs_all):
                    xs_all.add(x)
        out = []
        for x in sorted(xs_all):
            nd = star if x == xs else self._on_step(y, t, s, x)
            if nd is not None and nd.margin > 0.0:
                nd.info["near_event"] = (index, float(x - xs))
                out.append(nd)
        return out, record

    # springs ----------------------------------------------------------------
    def _lambda_grid(self) -> BranchTrace:
        """lambda = 1, 1 + dlambda, ... with jam at each; the end is
        bisected in lambda.  Measure elements by finite differences."""
        p = self.p
        u = self.parent_state()
        us, lams = [u], [1.0]
        reason = "max_points"
        while len(us) < p.max_points:
            lam = lams[-1] + p.dlambda
            if lam > p.lambda_max:
                reason = "lambda_max"
                break
            u_new, info = self.solve_at(np.array([lam]), us[-1])
            if u_new is not None and self.margin_value(self.margins(u_new, [lam], True)) > 0:
                us.append(u_new)
                lams.append(lam)
                continue
            reason = _failure_reason(info, self, u_new, lam)
            lo, hi = lams[-1], lam
            best = None
            while hi - lo > p.event_tol:
                mid = 0.5 * (lo + hi)
                um, _ = self.solve_at(np.array([mid]), us[-1])
                if um is not None and self.margin_value(self.margins(um, [mid], True)) > 0:
                    lo, best = mid, um
                else:
                    hi = mid
            if best is not None:
                us.append(best)
                lams.append(lo)
            break
        lam_arr = np.array(lams)
        U = np.array(us)
        nodes = []
        for k in range(len(us)):
            a, b = max(k - 1, 0), min(k + 1, len(us) - 1)
            du = (U[b] - U[a]) / (lam_arr[b] - lam_arr[a]) if b > a else np.zeros_like(U[k])
            mg = self.margins(U[k], [lam_arr[k]], include_lambda=k > 0)
            nodes.append(Node(U[k], np.array([lam_arr[k]]), [float(lam_arr[k] - 1.0)],
                              self.metric_norm(du), 1.0, max(self.margin_value(mg), 0.0) if k == 0
                              else self.margin_value(mg)))
        return BranchTrace(self.sys, "springs", nodes, reason, {"solves": self.n_solves})


def _failure_reason(info: dict, tracer: Tracer, u, lam) -> str:
    if u is not None:
        return tracer.reason(tracer.margins(u, [lam], True))
    f = info.get("failure", "singular")
    return {"newton": "singular"}.get(f, f)


# --------------------------------------------------------------------------
# m = 2: sheets
# --------------------------------------------------------------------------
class SheetTracer(Tracer):
    """Flood fill of the (lambda_1, lambda_2) grid with spacing dlambda from
    the parent at (1, 1).  A node is *inside* when its margin (gap and
    tension; the lambda >= 1 edges are the grid's own boundary) is positive;
    inside nodes are expanded to their four neighbours, outside nodes are
    kept for edge clipping and not expanded; nodes whose solve fails are
    missing, and cells touching them do not count."""

    def trace(self) -> BranchTrace:
        p = self.p
        h = p.dlambda
        u0 = self.parent_state()
        if p.tension != "spring":
            # A fold of the sheet in lambda (the constraint Jacobian at fixed lambda
            # turns singular) is an edge of the grid: past it a Newton solve can only
            # land on the sheet's far side.  The spring margin already vanishes at a
            # fold (P = 0); the frictional one does not, so the sign of det J
            # relative to the parent's is a margin of its own in the other modes.
            # (Nodes just inside a fold, where J ~ 1/sqrt(d), are the quadrature's
            # business: framework.physics.volumes interpolates J^-2.)
            self.fold_sign = float(np.sign(self.sys.fold_indicator(u0))) or 1.0
        start = self._make(u0, np.ones(2), (0, 0))
        start.margin = max(start.margin, 0.0)
        start.inside = True
        grid = {(0, 0): start}
        queue = deque([(0, 0)])
        reasons: dict[str, int] = {}
        while queue:
            a, b = queue.popleft()
            nb = grid[(a, b)]
            for da, db in ((1, 0), (0, 1), (-1, 0), (0, -1)):
                key = (a + da, b + db)
                if key[0] < 0 or key[1] < 0 or key in grid or key in reasons:
                    continue
                lam = 1.0 + h * np.array(key, dtype=np.float64)
                if lam.max() > p.lambda_max:
                    reasons["lambda_max"] = reasons.get("lambda_max", 0) + 1
                    continue
                if len(grid) >= p.max_points:
                    reasons["max_points"] = reasons.get("max_points", 0) + 1
                    continue
                u, info = self.solve_at(lam, nb.u, nb.u, nb.lam)
                if u is None:
                    r = _failure_reason(info, self, None, lam)
                    reasons[r] = reasons.get(r, 0) + 1
                    continue
                nd = self._make(u, lam, key)
                grid[key] = nd
                if nd.inside:
                    queue.append(key)
                else:
                    r = self.reason(nd.info["margins"])
                    reasons[r] = reasons.get(r, 0) + 1
        nodes = list(grid.values())
        info = {"solves": 0, "edge_reasons": reasons, "dlambda": h}
        if self.jammer is not None:
            self._finite_difference_elements(grid, h)
        elif p.fans:
            critical = self._critical_points(grid, h)
            fanned = set()
            for c, crit in enumerate(critical):
                u_star = crit.pop("_u")
                if crit["kind"] == "one_signed" and not crit["degenerate"]:
                    if tuple(crit["cell"]) in fanned:
                        crit["fan_nodes"] = 0   # a second zero in one cell: the first fan covers it
                        continue
                    fanned.add(tuple(crit["cell"]))
                    crit["fan_nodes"] = self._fan(crit, u_star, c, h, nodes)
            info["critical_points"] = critical
        info["solves"] = self.n_solves
        end = max(reasons, key=reasons.get) if reasons else "closed"
        return BranchTrace(self.sys, "direct" if self.jammer is None else "springs", nodes, end, info)

    # -- zeros of mu_min: critical points of L on the sheet ------------------
    def _grad_l(self, u) -> np.ndarray:
        """dL/dlambda (2,) at state u (the L row of du/dlambda)."""
        return self.sys.dudlambda(u)[-1].copy()

    def _solve_near(self, lam, u_from, lam_from):
        u, _ = self.solve_at(np.asarray(lam, dtype=np.float64), u_from, u_from, lam_from)
        return u

    def _critical_points(self, grid: dict, h: float) -> list[dict]:
        """Critical points of L(lambda_1, lambda_2) on the sheet.

        There the whole tangent plane keeps L fixed, so the kept bars at fixed
        cell have a two-dimensional motion space and a frictionless
        self-stress: a one-signed one makes mu_min = 0 exactly at the point,
        growing like the distance from it (V_2 ~ mu^2 around it).  Candidates
        are the grid cells over whose corners both components of grad L change
        sign; each is polished by Newton on grad L = 0 (Hessian by central
        differences, step 1e-5 in lambda: truncation ~1e-10 relative) to
        |step| < 1e-13.  A point is degenerate when |det H| < 1e-6 |H|^2 (a
        curve of zeros: the sheet is floppy there).
        """
        out = []
        cells = set()
        for (a, b) in grid:
            corners = [grid.get(c) for c in ((a, b), (a + 1, b), (a + 1, b + 1), (a, b + 1))]
            if any(c is None for c in corners):
                continue
            g = np.array([c.info["grad_L"] for c in corners])
            if (g[:, 0].min() <= 0.0 <= g[:, 0].max()) and (g[:, 1].min() <= 0.0 <= g[:, 1].max()):
                cells.add((a, b))
        for (a, b) in sorted(cells):
            start = grid[(a, b)]
            lam = 1.0 + h * np.array([a + 0.5, b + 0.5])
            found = self._newton_critical(lam, start.u, start.lam, h)
            if found is None:
                continue
            lam, u, H = found
            x = (lam - 1.0) / h
            if np.any(lam < 1.0) or any(np.max(np.abs(lam - c["lambda"])) < 1e-8 for c in out):
                continue
            kind, ratio = self.sys.kept_self_stress_sign(u)
            det = float(np.linalg.det(H))
            mg = self.margins(u, lam, include_lambda=False)
            out.append({"lambda": lam.tolist(), "cell": [int(np.floor(x[0])), int(np.floor(x[1]))],
                        "kind": kind, "stress_min_over_max": ratio, "det_hessian": det,
                        "degenerate": bool(abs(det) < 1e-6 * float(np.sum(H * H))),
                        "margin": float(self.margin_value(mg)), "L": float(u[-1]), "_u": u})
        return out

    def _newton_critical(self, lam, u, lam_u, h, eps: float = 1e-5, max_iter: int = 30):
        lam = np.array(lam, dtype=np.float64)
        u = self._solve_near(lam, u, lam_u)
        if u is None:
            return None
        H = np.eye(2)
        for _ in range(max_iter):
            g = self._grad_l(u)
            H = np.empty((2, 2))
            for i in range(2):
                e = np.zeros(2)
                e[i] = eps
                up, um = self._solve_near(lam + e, u, lam), self._solve_near(lam - e, u, lam)
                if up is None or um is None:
                    return None
                H[:, i] = (self._grad_l(up) - self._grad_l(um)) / (2.0 * eps)
            try:
                step = -np.linalg.solve(H, g)
            except np.linalg.LinAlgError:
                return None
            norm = float(np.max(np.abs(step)))
            if norm > h:
                step *= h / norm
            u_new = self._solve_near(lam + step, u, lam)
            if u_new is None:
                return None
            lam, u = lam + step, u_new
            if norm < 1e-13:
                return lam, u, H
        return (lam, u, H) if float(np.max(np.abs(step))) < 1e-10 else None

    def _fan(self, crit: dict, u_star: np.ndarray, index: int, h: float, nodes: list) -> int:
        """Nodes on rays from a one-signed critical point across its grid cell.

        The cell's square is covered by a fan: ``fan_rays`` equally spaced
        directions plus the four corner directions, each ray sampled at
        R 2^-k (k = 0..``fan_rings`` - 1) up to its distance R to the square's
        boundary.  mu_min vanishes at the centre and grows linearly with the
        distance, so the triangles (centre, ray j, ray j + 1) of the inner
        ring carry V_2 ~ c mu^2 exactly for the piecewise-linear mu_min, and
        the rings follow its curvature out to the cell edge.  Nodes get
        ``info["fan"] = (index, ray, ring)`` (the centre ray = ring = -1) and
        are appended to ``nodes``; returns how many were solved.
        """
        p = self.p
        a, b = crit["cell"]
        lam_c = np.asarray(crit["lambda"])
        centre_x = lam_c - 1.0
        lo, hi = h * np.array([a, b], dtype=float), h * np.array([a + 1, b + 1], dtype=float)
        corners = [np.array([lo[0], lo[1]]), np.array([hi[0], lo[1]]), np.array([hi[0], hi[1]]),
                   np.array([lo[0], hi[1]])]
        angles = [2.0 * np.pi * j / p.fan_rays for j in range(p.fan_rays)]
        angles += [float(np.arctan2(*(c - centre_x)[::-1]) % (2.0 * np.pi)) for c in corners]
        angles = sorted(angles)
        merged = [angles[0]]
        for t in angles[1:]:
            if t - merged[-1] > 1e-9:
                merged.append(t)
        if 2.0 * np.pi - merged[-1] + merged[0] <= 1e-9:
            merged.pop()
        centre = self._make(u_star, lam_c, None)
        centre.info["fan"] = (index, -1, -1)
        nodes.append(centre)
        solved = 0
        for j, t in enumerate(merged):
            d = np.array([np.cos(t), np.sin(t)])
            reach = np.inf
            for axis in range(2):
                if d[axis] > 1e-15:
                    reach = min(reach, (hi[axis] - centre_x[axis]) / d[axis])
                elif d[axis] < -1e-15:
                    reach = min(reach, (lo[axis] - centre_x[axis]) / d[axis])
            u_prev, lam_prev = centre.u, lam_c
            for k in reversed(range(p.fan_rings)):
                lam = lam_c + reach * 0.5 ** k * d
                u = self._solve_near(lam, u_prev, lam_prev)
                if u is None:
                    break
                nd = self._make(u, lam, None)
                nd.info["fan"] = (index, j, p.fan_rings - 1 - k)
                nodes.append(nd)
                solved += 1
                u_prev, lam_prev = u, lam
        crit["rays"] = [float(t) for t in merged]
        return solved

    def _make(self, u, lam, key) -> Node:
        mg = self.margins(u, lam, include_lambda=False)
        value = self.margin_value(mg)
        info = {"margins": mg}
        if self.jammer is None:
            T = self.sys.dudlambda(u)
            jc = self.gram_element(T)
            info["grad_L"] = T[-1].copy()   # dL/dlambda: the critical points of L are zeros of mu_min
        else:
            jc = np.nan  # filled by finite differences once the grid is known
        return Node(u, np.array(lam, dtype=np.float64), [float(lam[0] - 1.0), float(lam[1] - 1.0)],
                    jc, 1.0, value, value > 0.0, key, info)

    def _finite_difference_elements(self, grid: dict, h: float) -> None:
        """Springs solver: T = du/dlambda by (central where possible)
        differences over converged neighbours."""
        for (a, b), nd in grid.items():
            cols = []
            for e in ((1, 0), (0, 1)):
                fwd, bwd = grid.get((a + e[0], b + e[1])), grid.get((a - e[0], b - e[1]))
                if fwd is not None and bwd is not None:
                    cols.append((fwd.u - bwd.u) / (2 * h))
                elif fwd is not None:
                    cols.append((fwd.u - nd.u) / h)
                elif bwd is not None:
                    cols.append((nd.u - bwd.u) / h)
                else:
                    cols.append(None)
            nd.jac_config = self.gram_element(np.stack(cols, axis=1)) if all(c is not None for c in cols) else 0.0
