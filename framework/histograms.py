"""Saddle orders of an N-disk system and their histograms over mu.

The range of m (N_c^0 = 2N - 1, m_max = N/2 - 1 in 2D), the validity of a
friction coefficient, and the input side of :meth:`ProbabilityModel.fit`:
pure functions, no database, no model.
"""
from __future__ import annotations

import numpy as np

def saddle_range(n) -> tuple[int, int]:
    """``(N_c^0, m_max) = (2N - 1, N/2 - 1)`` for ``n`` disks in 2D.

    Raises ``ValueError`` unless ``n`` is an even integer >= 4.
    """
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)):
        if isinstance(n, (float, np.floating)) and float(n).is_integer():
            n = int(n)
        else:
            raise ValueError(f"N must be an even integer >= 4, got {n!r}")
    n = int(n)
    if n < 4 or n % 2:
        raise ValueError(f"N must be an even integer >= 4 (m_max = N/2 - 1 >= 1), got N = {n}")
    return 2 * n - 1, n // 2 - 1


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


def saddle_order_histograms(mu, m, n) -> tuple[np.ndarray, np.ndarray]:
    """Count packings per (mu, m).

    ``mu[k]`` and ``m[k]`` are the friction coefficient and the saddle order
    of packing k of an ensemble of ``n``-disk packings.  Returns
    ``(mu_values, counts)``: the sorted distinct mu (exact equality, since an
    ensemble is run at the mu values its configuration lists) and an int64
    matrix of shape ``(len(mu_values), m_max + 1)`` with
    ``counts[i, j]`` = number of packings with mu = mu_values[i] and m = j,
    m_max = n/2 - 1.

    Raises ``ValueError`` if the arrays differ in length or are not 1-D, if an
    m is not an integer, if m < 0 (hyperstatic) or m > m_max, or if a mu is
    negative or NaN (``inf`` is allowed).  Empty input gives empty results.
    """
    _, m_max = saddle_range(n)
    mu = check_mu(mu)
    m_arr = np.asarray(m)
    if m_arr.ndim != 1 or mu.ndim != 1 or m_arr.size != mu.size:
        raise ValueError(f"mu and m must be 1-D arrays of one length, got shapes {np.shape(mu)} and {m_arr.shape}")
    if m_arr.size and not np.issubdtype(m_arr.dtype, np.integer):
        as_float = m_arr.astype(float)
        if not np.isfinite(as_float).all() or (as_float != np.round(as_float)).any():
            raise ValueError("saddle orders m must be integers")
        m_arr = as_float
    m_arr = m_arr.astype(np.int64)
    bad = (m_arr < 0) | (m_arr > m_max)
    if bad.any():
        values = np.unique(m_arr[bad])
        raise ValueError(
            f"{int(bad.sum())} packing(s) have saddle order outside 0..m_max = {m_max} "
            f"for N = {n}: m = {values[:10].tolist()}"
            + (" (m < 0: hyperstatic packings are not covered by the model)" if (values < 0).any() else "")
        )
    mu_values, row = np.unique(mu, return_inverse=True)
    counts = np.zeros((mu_values.size, m_max + 1), dtype=np.int64)
    np.add.at(counts, (row, m_arr), 1)
    return mu_values, counts
