"""The crossover friction mu*: where <z(mu)> is halfway between its low- and
high-friction limits, with a bootstrap error.  Pure functions, no database.

Definition (the paper's closing question, made exact):

* the curve: <z>(mu_k), the mean contact number (non-rattlers) of the
  packings at each friction coefficient mu_k of the grid;
* the low-mu limit z_0: <z> at the smallest mu of the grid, which is mu = 0
  (the frictionless, isostatic limit itself) when the grid has it, else the
  smallest positive mu; a grid meant for mu* should start where <z> has
  reached its frictionless plateau (for N = 30 disks mu = 1e-4 is on it:
  <z> within 0.02 of 2 (2N' - 1) / N');
* the high-mu limit z_inf: <z> at the largest mu of the grid (mu = 10 for
  the shipped grids, where <z> is within its error of the large-mu
  plateau near d + 1; mu = inf is not used because a grid that has it
  also has finite large mu on the plateau, and log mu needs finite mu).
  Neither limit is extrapolated: each is a measured mean, with its error;
* halfway: z_half = (z_0 + z_inf) / 2;
* the crossing: the curve over the positive mu of the grid is made
  monotone (pool-adjacent-violators, weights = packings per mu, in the
  direction from z_0 to z_inf), so noise cannot make it cross z_half more
  than once; then log mu* is interpolated linearly in log mu between the
  two grid points whose (monotone) <z> bracket z_half.  If z_half lies on a
  flat (pooled) stretch, mu* is its geometric centre.  mu* is NaN when the
  curve does not reach z_half inside the positive grid (for example z_0 at
  mu = 0 and the whole positive grid already below halfway).

Bootstrap error: ``resamples`` times, the packings at every mu are drawn
with replacement (as many as there are), the curve, both limits and the
crossing are recomputed; the error of mu* is the standard deviation of the
finite replicates, and the same for log10 mu*.  The generator is
``numpy.random.default_rng(seed)``, so the error is reproducible.  The
replicates that do not cross are counted (``undefined``), not hidden.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Crossover:
    """mu* of one curve and its bootstrap statistics."""

    mu_star: float
    error: float              # bootstrap std of mu*
    log10_error: float        # bootstrap std of log10 mu*
    z_low: float              # the low-mu limit z_0 (at mu_low)
    z_high: float             # the high-mu limit z_inf (at mu_high)
    mu_low: float
    mu_high: float
    packings: int
    resamples: int
    undefined: int            # bootstrap replicates without a crossing

    @property
    def z_half(self) -> float:
        return 0.5 * (self.z_low + self.z_high)


def monotone_fit(y: np.ndarray, w: np.ndarray, decreasing: bool) -> np.ndarray:
    """Weighted least-squares monotone sequence closest to ``y``
    (pool-adjacent-violators)."""
    sign = -1.0 if decreasing else 1.0
    vals, wts, sizes = [], [], []
    for yi, wi in zip(sign * np.asarray(y, dtype=float), np.asarray(w, dtype=float)):
        vals.append(yi)
        wts.append(wi)
        sizes.append(1)
        while len(vals) > 1 and vals[-2] > vals[-1]:
            v, wt, s = vals.pop(), wts.pop(), sizes.pop()
            total = wts[-1] + wt
            vals[-1] = (vals[-1] * wts[-1] + v * wt) / total
            wts[-1] = total
            sizes[-1] += s
    return sign * np.repeat(vals, sizes)


def crossing(mu: np.ndarray, z: np.ndarray, w: np.ndarray, z_low: float, z_high: float) -> float:
    """mu where the monotone fit of ``z(mu)`` (mu > 0, sorted) reaches halfway
    between ``z_low`` and ``z_high`` (module docstring); NaN if it does not."""
    if z_low == z_high or len(mu) < 2:
        return float("nan")
    decreasing = z_high < z_low
    y = monotone_fit(z, w, decreasing)
    half = 0.5 * (z_low + z_high)
    # u increases from the low side to the high side; find the first u >= 0
    u = (half - y) if decreasing else (y - half)
    x = np.log(mu)
    above = np.flatnonzero(u >= 0.0)
    if above.size == 0 or u[0] > 0.0:
        return float("nan")
    k = int(above[0])
    if u[k] == 0.0:          # on the value: the centre of the stretch at exactly z_half
        last = k
        while last + 1 < len(u) and u[last + 1] == 0.0:
            last += 1
        return float(np.exp(0.5 * (x[k] + x[last])))
    return float(np.exp(x[k - 1] + (x[k] - x[k - 1]) * (-u[k - 1]) / (u[k] - u[k - 1])))


def _curve(mu_values, samples):
    """Means per mu, the limits and the positive-mu part of the curve."""
    means = np.array([s.mean() for s in samples])
    weights = np.array([s.size for s in samples], dtype=float)
    positive = mu_values > 0
    return means[0], means[-1], mu_values[positive], means[positive], weights[positive]


def mu_star(mu, z, resamples: int = 1000, seed: int = 0) -> Crossover:
    """mu* of the packings with friction coefficients ``mu`` and contact
    numbers ``z`` (one entry per packing), with its bootstrap error.

    Needs at least two positive, finite mu with packings; mu = 0 may be
    present (it then gives the low-mu limit).  ``resamples`` = 0 gives no
    error (NaN)."""
    mu = np.asarray(mu, dtype=float)
    z = np.asarray(z, dtype=float)
    if mu.shape != z.shape or mu.ndim != 1:
        raise ValueError(f"mu and z must be 1-D arrays of one length, got shapes {mu.shape} and {z.shape}")
    if np.isnan(mu).any() or (mu < 0).any() or np.isinf(mu).any():
        raise ValueError("mu must be finite and >= 0 (mu = inf has no place on a log mu axis)")
    grid = np.unique(mu)
    if np.sum(grid > 0) < 2:
        raise ValueError(f"mu* needs packings at two or more positive mu, got the grid {grid.tolist()}")
    samples = [z[mu == m] for m in grid]
    z_low, z_high, x, y, w = _curve(grid, samples)
    value = crossing(x, y, w, z_low, z_high)
    reps = np.full(resamples, np.nan)
    rng = np.random.default_rng(seed)
    for b in range(resamples):
        drawn = [s[rng.integers(0, s.size, s.size)] for s in samples]
        lo, hi, xb, yb, wb = _curve(grid, drawn)
        reps[b] = crossing(xb, yb, wb, lo, hi)
    finite = reps[np.isfinite(reps)]
    err = float(finite.std(ddof=1)) if finite.size > 1 else float("nan")
    lerr = float(np.log10(finite).std(ddof=1)) if finite.size > 1 else float("nan")
    return Crossover(value, err, lerr, float(z_low), float(z_high), float(grid[0]), float(grid[-1]),
                     int(z.size), int(resamples), int(resamples - finite.size))
