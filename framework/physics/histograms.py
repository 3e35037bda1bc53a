"""Saddle orders of a packing ensemble, their histograms over mu, and backbone sizes.

Counting in a periodic cell of dimension d (``d`` keyword, default 2; derived
in docs/dimension.md): a saddle order counted on s particles has
N_c^0 = d s - (d - 1) and runs over m = 0..m_max(s), with
m_max = floor((s - 1)/2) in 2D (for even s this is s/2 - 1, the paper's
N/2 - 1) and s - 2 in 3D (:func:`counted_range`, :func:`max_saddle_orders`).
A histogram of N-particle packings has m_max(N) + 1 columns: N/2 in 2D,
N - 1 in 3D.  A model counts either on all N particles (s = N, the paper as
written) or on the N' non-rattlers of each packing (s = N'), which is where
the measured m = N_c^0(N') - N_c lives.

Also here: the range of mu, the input side of :meth:`ProbabilityModel.fit`
(histograms per (mu, N')), and the distributions of the backbone size N'
a prediction at another N needs (:class:`BackboneSizes`).  Pure functions,
no database, no model.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import binom

from framework.physics.packing import check_dimension, isostatic_contacts, max_saddle_order


def _as_int(value, what: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            return int(value)
        raise ValueError(f"{what} must be an integer, got {value!r}")
    return int(value)


def counted_range(size, d: int = 2) -> tuple[int, int]:
    """``(N_c^0, m_max)`` for a count on ``size`` = s >= 2 particles in dimension
    ``d``: ``(2s - 1, floor((s - 1)/2))`` in 2D, ``(3s - 2, s - 2)`` in 3D
    (:func:`framework.physics.packing.isostatic_contacts` and
    :func:`~framework.physics.packing.max_saddle_order`; derived in
    docs/dimension.md)."""
    s = _as_int(size, "the number of particles counted")
    if s < 2:
        raise ValueError(f"a saddle order needs at least 2 particles counted, got {s}")
    return isostatic_contacts(s, d), max_saddle_order(s, d)


def saddle_range(n, d: int = 2) -> tuple[int, int]:
    """``(N_c^0, m_max)`` of a system of ``n`` particles: ``(2N - 1, N/2 - 1)``
    for disks (d = 2), ``(3N - 2, N - 2)`` for spheres (d = 3).

    Raises ``ValueError`` unless ``n`` is an even integer >= 4 (2D: the
    paper's N/2 - 1 is then m_max) or an integer >= 3 (3D: m_max >= 1).
    """
    d = check_dimension(d)
    smallest, rule = (4, "an even integer >= 4") if d == 2 else (3, "an integer >= 3")
    try:
        n = _as_int(n, "N")
    except ValueError:
        raise ValueError(f"N must be {rule}, got {n!r}") from None
    if n < smallest or (d == 2 and n % 2):
        raise ValueError(f"N must be {rule} in {d}D (m_max = {'N/2 - 1' if d == 2 else 'N - 2'} >= 1), got N = {n}")
    return counted_range(n, d)


def max_saddle_orders(sizes, d: int = 2) -> np.ndarray:
    """m_max(s) of every entry of ``sizes`` (int64 array, vectorised
    :func:`framework.physics.packing.max_saddle_order` without free spins):
    floor((s - 1)/2) in 2D, s - 2 in 3D."""
    d = check_dimension(d)
    values, where = np.unique(np.asarray(sizes, dtype=np.int64), return_inverse=True)
    return np.array([max_saddle_order(int(s), d) for s in values], dtype=np.int64)[where.reshape(-1)]


def check_mu(mu) -> np.ndarray:
    """``mu`` as a 1-D float array (a scalar becomes length 1).

    Raises ``ValueError`` for NaN, negative values or more than one dimension;
    ``+inf`` (no sliding) is allowed.
    """
    arr = np.atleast_1d(np.asarray(mu, dtype=float))
    if arr.ndim != 1:
        raise ValueError(f"mu must be a scalar or a 1-D array, got shape {arr.shape}")
    if np.isnan(arr).any():
        raise ValueError("mu contains NaN")
    if (arr < 0).any():
        raise ValueError(f"mu must be >= 0 (friction coefficients), got {arr[arr < 0][:5].tolist()}")
    return arr


def check_n_prime(n_prime, rows: int, n, d: int = 2) -> np.ndarray:
    """Backbone sizes N' of ``rows`` rows as int64 (``None``: N' = N, no rattlers).

    A scalar is broadcast.  Raises ``ValueError`` unless 2 <= N' <= N.
    """
    _, _ = saddle_range(n, d)
    n = int(n)
    if n_prime is None:
        return np.full(rows, n, dtype=np.int64)
    arr = np.asarray(n_prime)
    if arr.ndim == 0:
        arr = np.full(rows, arr)
    if arr.shape != (rows,):
        raise ValueError(f"n_prime must be a scalar or have one entry per row ({rows}), got shape {arr.shape}")
    as_float = arr.astype(float)
    if not np.isfinite(as_float).all() or (as_float != np.round(as_float)).any():
        raise ValueError("backbone sizes N' must be integers")
    arr = as_float.astype(np.int64)
    if arr.size and (arr.min() < 2 or arr.max() > n):
        raise ValueError(f"backbone sizes N' must lie in 2..N = {n}, got {np.unique(arr[(arr < 2) | (arr > n)]).tolist()}")
    return arr


def _check_samples(mu, m, n_prime=None):
    mu = check_mu(mu)
    m_arr = np.asarray(m)
    if m_arr.ndim != 1 or m_arr.size != mu.size:
        raise ValueError(f"mu and m must be 1-D arrays of one length, got shapes {np.shape(mu)} and {m_arr.shape}")
    if m_arr.size and not np.issubdtype(m_arr.dtype, np.integer):
        as_float = m_arr.astype(float)
        if not np.isfinite(as_float).all() or (as_float != np.round(as_float)).any():
            raise ValueError("saddle orders m must be integers")
        m_arr = as_float
    return mu, m_arr.astype(np.int64)


def outside_counting(m, sizes, d: int = 2) -> np.ndarray:
    """Mask of saddle orders outside 0..m_max(s) of their counted sizes ``sizes``
    in dimension ``d``: hyperstatic packings (m < 0) and degenerate ones
    (m > m_max; in 3D a backbone with free spins can reach them)."""
    m = np.asarray(m, dtype=np.int64)
    return (m < 0) | (m > max_saddle_orders(sizes, d))


def saddle_order_histograms(mu, m, n, d: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Count packings per (mu, m).

    ``mu[k]`` and ``m[k]`` are the friction coefficient and the saddle order
    of packing k of an ensemble of ``n``-particle packings in dimension ``d``.
    Returns ``(mu_values, counts)``: the sorted distinct mu (exact equality,
    since an ensemble is run at the mu values its configuration lists) and an
    int64 matrix of shape ``(len(mu_values), m_max + 1)`` with
    ``counts[i, j]`` = number of packings with mu = mu_values[i] and m = j,
    m_max = m_max(n) (:func:`saddle_range`: n/2 - 1 in 2D, n - 2 in 3D).

    Raises ``ValueError`` if the arrays differ in length or are not 1-D, if an
    m is not an integer, if m < 0 (hyperstatic) or m > m_max, or if a mu is
    negative or NaN (``inf`` is allowed).  Empty input gives empty results.
    """
    mu_rows, _, counts = backbone_histograms(mu, None, m, n, d)
    return mu_rows, counts


def backbone_histograms(mu, n_prime, m, n, d: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Count packings per (mu, N', m): the input of :meth:`ProbabilityModel.fit`.

    Returns ``(mu_rows, n_prime_rows, counts)``: one row per distinct
    (mu, N') pair, sorted by mu then N', and int64 ``counts`` of shape
    ``(rows, m_max(N) + 1)`` (m = 0..m_max(N), the widest range of any
    counting: N/2 columns in 2D, N - 1 in 3D).  ``n_prime=None`` means
    N' = N for every packing.  Raises ``ValueError`` like
    :func:`saddle_order_histograms` (m outside 0..m_max(N); whether m also
    fits the m_max of a row's N' is the model's question).
    """
    _, m_max = saddle_range(n, d)
    mu, m_arr = _check_samples(mu, m)
    sizes = check_n_prime(n_prime, mu.size, n, d)
    bad = (m_arr < 0) | (m_arr > m_max)
    if bad.any():
        values = np.unique(m_arr[bad])
        raise ValueError(
            f"{int(bad.sum())} packing(s) have saddle order outside 0..m_max = {m_max} "
            f"for N = {n} in {d}D: m = {values[:10].tolist()}"
            + (" (m < 0: hyperstatic packings are not covered by the model)" if (values < 0).any() else "")
        )
    keys = np.stack([mu, sizes.astype(float)], axis=1) if mu.size else np.zeros((0, 2))
    rows, row = np.unique(keys, axis=0, return_inverse=True)
    counts = np.zeros((rows.shape[0], m_max + 1), dtype=np.int64)
    np.add.at(counts, (row.reshape(-1), m_arr), 1)
    return rows[:, 0].copy(), rows[:, 1].astype(np.int64), counts


# --------------------------------------------------------------------------
# backbone sizes N'
# --------------------------------------------------------------------------
BACKBONE_FORMS = ("binomial", "measured")


@dataclass(frozen=True)
class BackboneSizes:
    """The distribution of the backbone size N' of N-disk packings at each mu.

    ``pmf[i, k]`` = P(N' = k | mu[i]), shape ``(len(mu), N + 1)``; rows sum to
    one.  ``source`` (JSON-ready) says where it came from: ``input`` is
    ``"measured"`` (the target ensemble's own N') or ``"rattler_fraction"``
    (a rattler fraction r(mu) measured elsewhere, with its ``form``).
    """

    mu: np.ndarray
    n: int
    pmf: np.ndarray
    source: dict = field(default_factory=dict)

    def mean(self) -> np.ndarray:
        return self.pmf @ np.arange(self.n + 1, dtype=float)


def backbone_summary(mu, n_prime, n, d: int = 2) -> dict:
    """Per distinct mu: packings, mean and variance of N', the rattler
    fraction r = 1 - <N'>/N with its standard error, and the dispersion
    index D = Var(N') / (N r (1 - r)) (D = 1 for independent rattlers).
    JSON-ready lists, sorted by mu."""
    mu = check_mu(mu)
    sizes = check_n_prime(n_prime, mu.size, n, d).astype(float)
    values = np.unique(mu)
    out = {"n": int(n), "mu": [], "packings": [], "mean_n_prime": [], "var_n_prime": [],
           "rattler_fraction": [], "rattler_fraction_error": [], "dispersion_index": []}
    for x in values:
        s = sizes[mu == x]
        mean = float(s.mean())
        var = float(s.var(ddof=1)) if s.size > 1 else 0.0
        r = 1.0 - mean / n
        out["mu"].append(float(x))
        out["packings"].append(int(s.size))
        out["mean_n_prime"].append(mean)
        out["var_n_prime"].append(var)
        out["rattler_fraction"].append(r)
        out["rattler_fraction_error"].append(float(np.sqrt(var / s.size)) / n if s.size > 1 else 0.0)
        out["dispersion_index"].append(var / (n * r * (1 - r)) if 0 < r < 1 else float("nan"))
    return out


def measured_backbone(mu, n_prime, n, label: str = "", d: int = 2) -> BackboneSizes:
    """The empirical N' distribution at each distinct mu of an ensemble."""
    mu = check_mu(mu)
    sizes = check_n_prime(n_prime, mu.size, n, d)
    values = np.unique(mu)
    pmf = np.zeros((values.size, int(n) + 1))
    for i, x in enumerate(values):
        pmf[i] = np.bincount(sizes[mu == x], minlength=int(n) + 1) / np.sum(mu == x)
    return BackboneSizes(values, int(n), pmf, {"input": "measured", "ensemble": label})


def interpolate_in_log_mu(mu_nodes, values, mu) -> np.ndarray:
    """``values`` given at ``mu_nodes`` (> 0), linearly interpolated in log mu at
    ``mu`` and held constant beyond the end nodes (mu = 0 takes the first
    node's value, mu = inf the last's)."""
    nodes = np.asarray(mu_nodes, dtype=float)
    vals = np.asarray(values, dtype=float)
    ok = np.isfinite(nodes) & (nodes > 0)
    nodes, vals = nodes[ok], vals[ok]
    order = np.argsort(nodes)
    nodes, vals = nodes[order], vals[order]
    mu = check_mu(mu)
    x = np.log(np.clip(mu, nodes[0], nodes[-1]))
    return np.interp(x, np.log(nodes), vals)


def rattler_fraction_backbone(summary: dict, mu, n, form: str = "binomial", label: str = "") -> BackboneSizes:
    """N' at ``n`` disks from the rattler fraction r(mu) of a measured ensemble.

    ``summary`` is a :func:`backbone_summary` (of the ensemble the model was
    fitted to); r is interpolated in log mu (:func:`interpolate_in_log_mu`).
    ``form="binomial"``: N' ~ Binomial(N, 1 - r), the disks being exchangeable
    and rattling independently.  The sizes N' < 2 (no saddle order defined;
    probability < 1e-15 for the ensembles here) are cut and the row
    renormalised.
    """
    if form not in ("binomial",):
        raise ValueError(f"unknown backbone form {form!r}; expected 'binomial'")
    n = int(n)
    mu = check_mu(mu)
    r = interpolate_in_log_mu(summary["mu"], summary["rattler_fraction"], mu)
    k = np.arange(n + 1)
    pmf = binom.pmf(k[None, :], n, (1.0 - r)[:, None])
    pmf[:, :2] = 0.0
    pmf /= pmf.sum(axis=1, keepdims=True)
    return BackboneSizes(mu, n, pmf, {"input": "rattler_fraction", "form": form, "measured_at_n":
                                      int(summary["n"]), "ensemble": label})
