"""V_m(mu) from the grids of spring-network branches (pure functions).

A branch is sampled at nodes carrying a measure element J (configuration
space: |du/ds| of a line or the Gram element sqrt det(T^T T) of a sheet;
parameter space: |dlambda/ds| or 1), a margin e (positive inside the
branch, zero at its end) and mu_min.  Between nodes every quantity is
interpolated linearly: on the segments of a line (coordinate s) and on the
two triangles of each square cell of a sheet (coordinates lambda - 1, the
diagonal from (a, b) to (a + 1, b + 1)).  mu_min enters through its angle
phi = atan(mu_min) in [0, pi/2] (so mu_min = inf is phi = pi/2, never
counted at finite mu), and

    V(mu) = integral of J over { e >= 0 and phi <= atan(mu) },

computed exactly for the piecewise-linear interpolants (intervals of a
segment; Sutherland-Hodgman clipping of a triangle by two half-planes).
On a sheet the element is interpolated as J^-2 linear (:func:`_mean_element`),
which holds the 1/sqrt(distance) divergence of J at a fold in lambda.
This is second-order accurate in the grid spacing where mu_min and J are
smooth, and V(inf) is the trapezoidal measure of the branch clipped at its
ends.  Summing over branches and parents is done by the caller.

Nothing here depends on the dimension of the packing: the grids live in
the m-dimensional space of the branch's parameters, and the dimension d
enters only through the element J the caller computes (the tangent
vectors du/ds of the position map have d N components, for disks or
spheres alike).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def mu_angle(mu_min) -> np.ndarray:
    """atan(mu_min), with inf and NaN (no estimate) mapped to pi/2."""
    mu = np.asarray(mu_min, dtype=np.float64)
    phi = np.arctan(np.where(np.isfinite(mu), mu, np.inf))
    return np.where(np.isnan(mu), 0.5 * math.pi, phi)


def _interval(v0, v1):
    """Where the linear function v0 + (v1 - v0) t >= 0 on [0, 1]: (lo, hi),
    empty when lo >= hi.  Broadcasts."""
    v0, v1 = np.broadcast_arrays(np.asarray(v0, float), np.asarray(v1, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(v0 != v1, v0 / (v0 - v1), 0.0)
    lo = np.where(v0 >= 0, 0.0, np.where(v1 >= 0, t, 1.0))
    hi = np.where(v0 >= 0, np.where(v1 >= 0, 1.0, t), np.where(v1 >= 0, 1.0, 0.0))
    return lo, hi


def line_volume(s, element, margin, mu_min, mu) -> np.ndarray:
    """V(mu) of one line sampled at arclength ``s`` (K,), for every mu."""
    s, J, e = (np.asarray(a, dtype=np.float64) for a in (s, element, margin))
    mu = np.atleast_1d(np.asarray(mu, dtype=np.float64))
    if s.size < 2:
        return np.zeros(mu.size)
    phi = mu_angle(mu_min)
    ds = np.diff(s)[:, None]
    elo, ehi = _interval(e[:-1], e[1:])                             # (K-1,)
    pm = np.arctan(mu)[None, :]
    plo, phi_hi = _interval(pm - phi[:-1, None], pm - phi[1:, None])   # (K-1, M)
    lo = np.maximum(elo[:, None], plo)
    hi = np.minimum(ehi[:, None], phi_hi)
    width = np.clip(hi - lo, 0.0, None)
    Jmid = J[:-1, None] + (J[1:] - J[:-1])[:, None] * 0.5 * (lo + hi)
    return np.sum(ds * width * Jmid, axis=0)


def sheet_triangles(grid: dict, h: float, skip=()) -> np.ndarray:
    """Triangles (T, 3, 5) of a sheet: vertex rows (x, y, e, phi, J) from
    ``grid[(a, b)] = (margin, mu_min, element)`` with x, y = h a, h b; a
    cell counts only when all four corners are present.  Cells ``(a, b)`` in
    ``skip`` are left out (they are covered by :func:`fan_triangles`)."""
    tris = []
    skip = set(map(tuple, skip))
    for (a, b) in grid:
        if (a, b) in skip:
            continue
        corners = [(a, b), (a + 1, b), (a + 1, b + 1), (a, b + 1)]
        if not all(c in grid for c in corners):
            continue
        v = []
        for c in corners:
            e, mu_min, J = grid[c]
            v.append((h * c[0], h * c[1], e, float(mu_angle(mu_min)), J))
        tris.append((v[0], v[1], v[2]))
        tris.append((v[0], v[2], v[3]))
    return np.array(tris, dtype=np.float64).reshape(-1, 3, 5)


def vertex_row(x: float, y: float, margin: float, mu_min: float, element: float) -> tuple:
    """One vertex (x, y, e, phi, J) of a sheet triangle."""
    return (x, y, margin, float(mu_angle(mu_min)), element)


def fan_triangles(centre: int, rays) -> np.ndarray:
    """Vertex indices (T, 3) of the triangles of a fan around a zero of mu_min.

    ``centre`` is the index of the centre vertex; ``rays`` lists, in order of
    angle around it (the last ray is followed by the first), the vertex
    indices of each ray from the innermost node outwards.  The inner
    triangles join the centre to consecutive rays' first nodes; between rings
    k and k + 1 each quadrilateral is split in two.  A ray cut short (a node
    that did not solve) ends the quadrilaterals on either side of it at its
    length.  For a mu_min that is linear in the distance from the centre
    along every ray, the inner triangles hold it exactly, so V(mu) ~ c mu^2
    is resolved however small mu.  Rows: ``vertices[fan_triangles(...)]``.
    """
    tris = []
    n = len(rays)
    for j in range(n):
        r0, r1 = rays[j], rays[(j + 1) % n]
        if len(r0) == 0 or len(r1) == 0:
            continue
        tris.append((centre, r0[0], r1[0]))
        for k in range(min(len(r0), len(r1)) - 1):
            tris.append((r0[k], r1[k], r1[k + 1]))
            tris.append((r0[k], r1[k + 1], r0[k + 1]))
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def triangle_shares(tris: np.ndarray) -> np.ndarray:
    """A third of each triangle's integral of J (column 4), per vertex
    (T, 3): the weight a vertex carries in the piecewise-linear integral."""
    if tris.shape[0] == 0:
        return np.zeros((0, 3))
    a, b, c = tris[:, 0, :2], tris[:, 1, :2], tris[:, 2, :2]
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))
    return np.repeat((area * tris[:, :, 4].mean(axis=1) / 3.0)[:, None], 3, axis=1)


@njit(cache=True)
def _clip(poly, n, col, thr, keep_below, out):
    """Clip polygon ``poly[:n]`` to attr[col] >= thr (or <= thr with
    ``keep_below``); attributes are interpolated along cut edges."""
    m = 0
    for k in range(n):
        a = poly[k]
        b = poly[(k + 1) % n]
        va = a[col] - thr
        vb = b[col] - thr
        if keep_below:
            va, vb = -va, -vb
        if va >= 0.0:
            out[m, :] = a
            m += 1
        if (va >= 0.0) != (vb >= 0.0):
            t = va / (va - vb)
            out[m, :] = a + t * (b - a)
            m += 1
    return m


@njit(cache=True)
def _g(w):
    """Second antiderivative of w^(-1/2): g(w) = (4/3) w^(3/2)."""
    return (4.0 / 3.0) * w * math.sqrt(w)


@njit(cache=True)
def _dd1(x, y):
    """g[x, y] (first divided difference), x <= y; g'((x + y)/2) when close."""
    if y - x > 1e-4 * y:
        return (_g(y) - _g(x)) / (y - x)
    return 2.0 * math.sqrt(0.5 * (x + y))


@njit(cache=True)
def _mean_element(j1, j2, j3):
    """Mean of the measure element over a triangle from its vertex values.

    The element is interpolated as J = w^(-1/2) with w = J^-2 linear, not J
    linear: near a fold of a sheet in lambda, J ~ 1/sqrt(d) (d the distance
    to the fold) while J^-2 ~ d is linear, so a node close to a fold no
    longer lends its near-infinite J to a whole triangle (a cell of 2e5 was
    seen with linear J).  Where J is smooth the two agree to second order.
    Exact for linear w: the mean of f(w) over a triangle is 2 f[w1, w2, w3]
    integrated twice, i.e. 2 g[w1, w2, w3] with g'' = f.  A vertex with
    J <= 0 (no element) falls back to the linear mean."""
    if not (j1 > 0.0 and j2 > 0.0 and j3 > 0.0):
        return (j1 + j2 + j3) / 3.0
    w1, w2, w3 = 1.0 / (j1 * j1), 1.0 / (j2 * j2), 1.0 / (j3 * j3)
    if w1 > w2:
        w1, w2 = w2, w1
    if w2 > w3:
        w2, w3 = w3, w2
    if w1 > w2:
        w1, w2 = w2, w1
    if w3 - w1 > 1e-4 * w3:
        return 2.0 * (_dd1(w2, w3) - _dd1(w1, w2)) / (w3 - w1)
    return 1.0 / math.sqrt(w2)   # 2 * g''(w) / 2


@njit(cache=True)
def _poly_integral(poly, n, use_element):
    """Integral of the measure element J (col 4; :func:`_mean_element`) over
    a convex polygon, or its area when not ``use_element``."""
    total = 0.0
    for k in range(1, n - 1):
        a, b, c = poly[0], poly[k], poly[k + 1]
        area = 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]))
        w = _mean_element(a[4], b[4], c[4]) if use_element else 1.0
        total += area * w
    return total


@njit(cache=True)
def _sheet_volume(tris, phi_mu, use_element):
    out = np.zeros(phi_mu.size)
    inside = np.empty((8, 5))
    cut = np.empty((8, 5))
    for t in range(tris.shape[0]):
        n = _clip(tris[t], 3, 2, 0.0, False, inside)
        if n < 3:
            continue
        for k in range(phi_mu.size):
            m = _clip(inside, n, 3, phi_mu[k], True, cut)
            if m >= 3:
                out[k] += _poly_integral(cut, m, use_element)
    return out


def sheet_volume(triangles: np.ndarray, mu, use_element: bool = True) -> np.ndarray:
    """V(mu) of one sheet from :func:`sheet_triangles`; ``use_element``
    False gives the parameter-space area (J = 1)."""
    mu = np.atleast_1d(np.asarray(mu, dtype=np.float64))
    if triangles.shape[0] == 0:
        return np.zeros(mu.size)
    return _sheet_volume(np.ascontiguousarray(triangles), np.arctan(mu), bool(use_element))


def log_mu_grid(mu_low: float, mu_high: float, points: int) -> np.ndarray:
    return np.logspace(np.log10(mu_low), np.log10(mu_high), points)


def small_mu_slope(mu, volume, m: int, mu_low: float, mu_high: float) -> dict:
    """Least-squares slope of log V^(1/m) against log mu over the grid
    points in [mu_low, mu_high] with V > 0; returns slope, its standard
    error, the range actually used and the number of points."""
    mu, V = np.asarray(mu, float), np.asarray(volume, float)
    sel = (mu >= mu_low) & (mu <= mu_high) & (V > 0)
    if sel.sum() < 2:
        return {"slope": math.nan, "error": math.nan, "mu_low": mu_low, "mu_high": mu_high, "points": int(sel.sum())}
    x, y = np.log(mu[sel]), np.log(V[sel]) / m
    A = np.vstack([x, np.ones_like(x)]).T
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    dof = max(x.size - 2, 1)
    resid = y - A @ coef
    err = float(np.sqrt(np.sum(resid ** 2) / dof / np.sum((x - x.mean()) ** 2))) if x.size > 2 else 0.0
    return {"slope": float(coef[0]), "error": err, "mu_low": float(mu[sel].min()),
            "mu_high": float(mu[sel].max()), "points": int(sel.sum())}
