"""Power-series model of the saddle-order distribution P_m(mu) (paper Eqs. 2-3).

The saddle order m = N_c^0 - N_c is counted on s particles of a periodic
cell in dimension d (the ``d`` keyword of every method, default 2, taken
from the ensemble by the experiment kinds): N_c^0 = 2s - 1 and
m = 0..m_max = floor((s - 1)/2) for disks, N_c^0 = 3s - 2 and
m_max = s - 2 for spheres (:func:`framework.physics.histograms.counted_range`,
derived in docs/dimension.md).  Parameter ``counting`` chooses s:

* ``"all"`` (the paper as written): s = N for every packing, so
  N_c^0 = 2N - 1 and m_max = N/2 - 1 in 2D (3N - 2 and N - 2 in 3D);
* ``"backbone"``: s = N', the packing's own number of non-rattlers, which is
  where the measured m = N_c^0(N') - N_c lives; each packing's m is
  conditioned on its N' (P(m | mu, N')).

The model is

    P_m(mu) = a_m mu^m / sum_k a_k mu^k,
    a_m     = c_m(s) binom(N_c^0(s), m) delta^(-m),

(N_b = binom(N_c^0, m) is the paper's estimate of the number of m-th order
branches stemming from each m = 0 packing, m of its N_c^0 contacts broken:
binom(2s - 1, m) in 2D, binom(3s - 2, m) in 3D by the same count),

with two choices of c_m (parameter ``c_m``):

* ``"unity"``:       c_m = 1;
* ``"exponential"``: c_m = exp[-m (m - (m_max + 1)) / (m_max + 1)]   (Eq. 3).

Note on Eq. 3: for 0 < m < m_max + 1 its exponent is positive, largest at
m = (m_max + 1)/2, and c_0 = 1.  Written out, log c_m = m - m^2/(m_max + 1):
the linear part is exactly a rescaling delta -> delta / e (the model depends on
delta only through mu / delta), so at a *fitted* delta Eq. 3 acts as the
Gaussian factor exp(-m^2/(m_max + 1)), which suppresses large m relative to the
binomial form, i.e. an excess of small m, as the paper says.  Eq. 3 is
implemented as written.

Numerics: everything is computed in log space (``gammaln`` for the binomials,
``logsumexp`` for the normalisation), so N = 2048 with mu = 1e-12 or 1e12 is
finite and normalised.  mu = 0 gives P_0 = 1 and mu = inf gives P_m_max = 1
exactly (both handled as limits, not evaluated).

Fitting (:meth:`PowerSeries.fit`) is maximum likelihood on saddle-order
histograms; see its docstring and ``docs/probability.md``.
"""
from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator
from scipy.optimize import brentq
from scipy.special import gammaln, logsumexp
from scipy.stats import chi2 as chi2_distribution

from framework.physics.histograms import check_mu, check_n_prime, counted_range, max_saddle_orders, saddle_range
from framework.interfaces import FitResult, Params, ProbabilityModel
from framework.plugins import hookimpl

#: Minimum expected count of a cell of the Pearson chi-square (see ``fit``).
CHI2_MIN_EXPECTED = 5.0


# --------------------------------------------------------------------------
# Pure functions (usable without a plugin instance)
# --------------------------------------------------------------------------
def log_c_m(c_m: str, m_max: int) -> np.ndarray:
    """log c_m for m = 0..m_max: zeros for ``"unity"``, Eq. 3 for ``"exponential"``."""
    m = np.arange(m_max + 1, dtype=float)
    if c_m == "unity":
        return np.zeros_like(m)
    if c_m == "exponential":
        return -m * (m - (m_max + 1)) / (m_max + 1)
    raise ValueError(f"unknown c_m {c_m!r}; expected 'unity' or 'exponential'")


def log_coefficients(size, c_m: str, log_delta: float, d: int = 2) -> np.ndarray:
    """log a_m = log c_m + log binom(N_c^0(s), m) - m log(delta), m = 0..m_max(s),
    for a count on ``size`` = s particles in dimension ``d``."""
    nc0, m_max = counted_range(size, d)
    m = np.arange(m_max + 1, dtype=float)
    log_binom = gammaln(nc0 + 1.0) - gammaln(m + 1.0) - gammaln(nc0 - m + 1.0)
    return log_c_m(c_m, m_max) + log_binom - m * log_delta


def log_power_series(mu, log_a: np.ndarray) -> np.ndarray:
    """log P_m(mu) = log a_m + m log mu - logsumexp_k(log a_k + k log mu).

    ``log_a`` are the (finite) log coefficients for m = 0..m_max, in any
    normalisation.  Returns an array of shape ``(len(mu), m_max + 1)``.  Rows
    with mu = 0 are exactly (0, -inf, ..., -inf) and rows with mu = inf exactly
    (-inf, ..., -inf, 0): the limits P_0 = 1 and P_m_max = 1.
    """
    mu = check_mu(mu)
    log_a = np.asarray(log_a, dtype=float)
    if log_a.ndim != 1 or log_a.size < 1 or not np.isfinite(log_a).all():
        raise ValueError("log_a must be a non-empty 1-D array of finite numbers")
    m = np.arange(log_a.size, dtype=float)
    out = np.full((mu.size, log_a.size), -np.inf)
    inner = (mu > 0) & np.isfinite(mu)
    if inner.any():
        lw = log_a[None, :] + m[None, :] * np.log(mu[inner])[:, None]
        out[inner] = lw - logsumexp(lw, axis=1, keepdims=True)
    out[mu == 0, 0] = 0.0
    out[np.isinf(mu), -1] = 0.0
    return out


def log_probability_rows(mu, sizes, c_m: str, log_delta: float, width: int, d: int = 2) -> np.ndarray:
    """log P(m | mu[i], s[i]) for rows counted on ``sizes[i]`` particles in
    dimension ``d``, padded with ``-inf`` to ``width`` columns (m above
    m_max(s) has probability zero)."""
    mu = check_mu(mu)
    sizes = np.asarray(sizes, dtype=np.int64)
    out = np.full((mu.size, width), -np.inf)
    for s in np.unique(sizes):
        sel = sizes == s
        log_a = log_coefficients(int(s), c_m, log_delta, d)
        if log_a.size > width:
            raise ValueError(f"a count on {int(s)} particles has m_max = {log_a.size - 1} > {width - 1}")
        out[np.ix_(sel, np.arange(log_a.size))] = log_power_series(mu[sel], log_a)
    return out


# --------------------------------------------------------------------------
# The plugin
# --------------------------------------------------------------------------
class PowerSeriesParams(Params):
    """Knobs of :class:`PowerSeries`.

    * ``c_m``: ``"unity"`` (c_m = 1) or ``"exponential"`` (Eq. 3).
    * ``counting``: ``"all"`` (N_c^0 = 2N - 1, m_max = N/2 - 1 in 2D: the
      paper as written) or ``"backbone"`` (N_c^0 = 2N' - 1,
      m_max = floor((N' - 1)/2) and c_m with that m_max, per packing; in 3D
      3N' - 2 and N' - 2).
    * ``delta``: the length scale delta > 0 of a_m (the value used by
      :meth:`PowerSeries.probabilities`; the starting point, or the fixed
      value, for :meth:`PowerSeries.fit`).
    * ``fit_params``: which parameters :meth:`PowerSeries.fit` frees.  The
      model has one continuous parameter, so this is ``["delta"]`` (default)
      or ``[]`` (evaluate the likelihood and chi-square at the given delta,
      e.g. the paper's c_m = 1, delta = 1 curve of Fig. 4a).
    """

    c_m: Literal["unity", "exponential"] = "exponential"
    counting: Literal["all", "backbone"] = "all"
    delta: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    fit_params: tuple[Literal["delta"], ...] = ("delta",)

    @field_validator("fit_params")
    @classmethod
    def _no_duplicates(cls, v):
        if len(set(v)) != len(v):
            raise ValueError(f"fit_params lists a parameter twice: {list(v)}")
        return v


class PowerSeries(ProbabilityModel):
    """P_m(mu) = a_m mu^m / sum_k a_k mu^k, a_m = c_m binom(N_c^0(s), m) delta^-m.

    ``c_m`` (``unity`` | ``exponential``) selects the paper's two variants and
    ``counting`` (``all`` | ``backbone``) the number s of particles m is counted
    on, so one YAML line swaps each.  See the module docstring.
    """

    name = "power_series"
    Params = PowerSeriesParams

    @property
    def counts_backbone(self) -> bool:
        return self.params.counting == "backbone"

    # ---------------------------------------------------------------- model
    def log_coefficients(self, size, log_delta: float | None = None, d: int = 2) -> np.ndarray:
        """log a_m, m = 0..m_max(s), for a count on ``size`` particles in
        dimension ``d``, at ``log_delta`` (default: the parameter)."""
        if log_delta is None:
            log_delta = math.log(self.params.delta)
        return log_coefficients(size, self.params.c_m, log_delta, d)

    def log_probabilities(self, mu, n, n_prime=None, *, log_delta: float | None = None, d: int = 2) -> np.ndarray:
        """log P(m | mu, N, N'), shape ``(len(mu), m_max(N) + 1)`` (``-inf`` where P = 0)."""
        _, m_max = saddle_range(n, d)
        mu = check_mu(mu)
        sizes = self.counted_sizes(n, check_n_prime(n_prime, mu.size, n, d))
        if log_delta is None:
            log_delta = math.log(self.params.delta)
        return log_probability_rows(mu, sizes, self.params.c_m, log_delta, m_max + 1, d)

    def probabilities(self, mu, n, n_prime=None, d: int = 2) -> np.ndarray:
        """P(m | mu, N, N'), shape ``(len(mu), m_max(N) + 1)``; rows sum to one.

        The exponentiated log-probabilities are divided by their row sum, which
        removes the ~|log weight| * eps normalisation drift of large N and
        extreme mu (the limit rows at mu = 0 and inf stay exact).
        """
        p = np.exp(self.log_probabilities(mu, n, n_prime, d=d))
        return p / p.sum(axis=1, keepdims=True)

    def with_fit(self, result: FitResult) -> "PowerSeries":
        """A copy of this model with the fitted parameters of ``result``."""
        merged = {**self.params.model_dump(), **result.params}
        return type(self)(self.Params.model_validate(merged))

    # ------------------------------------------------------------------ fit
    def fit(self, mu, counts, n, n_prime=None, d: int = 2) -> FitResult:
        """Maximum-likelihood fit of the free parameters to saddle-order histograms.

        Row i of ``counts[i, m]`` counts the packings of saddle order m observed
        at friction ``mu[i]`` with backbone size ``n_prime[i]`` (``None``: N' = N;
        rows need not have distinct mu; rows without packings are ignored;
        columns beyond the row's m_max are accepted only if empty, and fewer
        columns mean zero counts at the missing m).  With ``counting: all`` the
        model does not depend on N', so rows split by N' give the same fit as
        rows merged per mu.

        Likelihood (independent multinomial rows, each conditioned on its N')::

            log L(delta) = sum_i sum_m counts[i, m] log P(m | mu_i, N'_i; delta)

        reported without the parameter-free constant
        sum_i log(n_i! / prod_m counts[i, m]!), which is in
        ``info["log_likelihood_constant"]``.

        The free parameter is t = log(delta).  Since d log P_m / dt =
        -(m - <m>_i) in every row, the score is sum_i n_i (<m>_i(t) - mbar_i)
        and d^2 log L / dt^2 = -sum_i n_i Var_i(m) < 0: log L is strictly
        concave in t, and the MLE is the unique root of the score (Brent's
        method).  It exists iff, over the rows with 0 < mu < inf, the observed
        sum of m lies strictly between 0 and sum_i n_i m_max(s_i); otherwise
        ``ValueError``.  Rows at mu = 0 or inf carry no information on delta.

        Uncertainty: the Fisher information in t, I = sum_i n_i Var_i(m) at the
        MLE (observed = expected here, since the second derivative does not
        depend on the counts); sigma_t = I^(-1/2) is
        ``info["log_delta_error"]`` and the reported error of delta is
        delta * sigma_t.

        Goodness of fit, per distinct mu (rows of one mu merged, the expected
        counts E = sum_i n_i P(m | mu, N'_i) summed likewise): Pearson
        X^2 = sum (O - E)^2 / E with cells of E < 5 pooled: the tails below
        the first and above the last m with E >= 5 go into those end cells, and
        an interior cell with E < 5 (possible for a mixture over N', which need
        not be log-concave) is merged into the next.  Every cell used has
        E >= 5 and a mu's cells still sum to its packings.  A mu with no cell
        of E >= 5 is left out.  dof = sum over mu used of (cells - 1), minus
        the number of free parameters.

        ``info["per_mu"]`` lists, per distinct mu: packings, observed and
        expected counts per m, observed and model <m>, the chi-square
        contribution and its cells, and delta solved at that mu alone (the
        root of that mu's score) with its Fisher error, or ``None`` with the
        reason when that mu alone does not determine it.  ``info`` also
        records the model as configured (``info["model"]``, whose delta is the
        starting value), N, the counting, the packing and row counts, and the
        chi-square bookkeeping; all values are JSON-ready.

        Raises ``ValueError`` for negative or non-integer counts, counts beyond
        a row's m_max, shape mismatches, observations the model gives
        probability zero (m > 0 at mu = 0, m < m_max at mu = inf), no packings
        at all, or a free delta without a finite MLE.
        """
        _, m_max_n = saddle_range(n, d)
        mu = check_mu(mu)
        n_prime = check_n_prime(n_prime, mu.size, n, d)
        row_max = max_saddle_orders(self.counted_sizes(n, n_prime), d)
        counts = _check_counts(counts, mu.size, m_max_n, row_max, d)
        n_row = counts.sum(axis=1)
        keep = n_row > 0
        mu, n_prime, row_max, counts, n_row = mu[keep], n_prime[keep], row_max[keep], counts[keep], n_row[keep]
        if mu.size == 0:
            raise ValueError("no packings in counts: nothing to fit")
        m = np.arange(m_max_n + 1, dtype=float)
        zero_mu = mu == 0
        inf_mu = np.isinf(mu)
        if counts[zero_mu][:, 1:].any():
            raise ValueError("packings with m > 0 at mu = 0: the model gives them probability zero")
        if inf_mu.any() and (counts[inf_mu] * (m[None, :] < row_max[inf_mu][:, None])).any():
            raise ValueError("packings with m < m_max at mu = inf: the model gives them probability zero")

        free = list(self.params.fit_params)
        log_delta = math.log(self.params.delta)
        inner = ~(zero_mu | inf_mu)
        info: dict = {}
        if "delta" in free:
            log_delta = self._solve_log_delta(mu[inner], counts[inner], n_row[inner], n, n_prime[inner],
                                              row_max[inner], log_delta, d)

        logp = self.log_probabilities(mu, n, n_prime, log_delta=log_delta, d=d)
        p = np.exp(logp)
        mean = p @ m
        var = np.clip(p @ (m * m) - mean * mean, 0.0, None)
        fisher = float(np.sum(n_row * var))
        log_like = float(np.sum(counts[counts > 0] * logp[counts > 0]))
        constant = float(np.sum(gammaln(n_row + 1.0)) - np.sum(gammaln(counts + 1.0)))
        expected = n_row[:, None] * p
        per_mu = []
        x2, dof_cells, cells, rows = 0.0, 0, 0, 0
        for x in np.unique(mu):
            sel = mu == x
            o, e = counts[sel].sum(axis=0), expected[sel].sum(axis=0)
            pooled = _pearson_pooled_row(o, e)
            if pooled is not None:
                x2 += pooled[0]
                dof_cells += pooled[1] - 1
                cells += pooled[1]
                rows += 1
            entry = {"mu": float(x), "packings": int(o.sum()), "observed": o.astype(int).tolist(),
                     "expected": e.tolist(), "mean_m_observed": float(o @ m / o.sum()),
                     "mean_m_model": float(e @ m / o.sum()),
                     "chi2": pooled[0] if pooled else None, "chi2_cells": pooled[1] if pooled else 0}
            entry.update(self._delta_at_one_mu(mu[sel], counts[sel], n_row[sel], n, n_prime[sel], row_max[sel],
                                               log_delta, d))
            per_mu.append(entry)
        dof = dof_cells - len(free)

        params: dict[str, float] = {}
        errors: dict[str, float] = {}
        delta = math.exp(log_delta)
        if "delta" in free:
            sigma_t = 1.0 / math.sqrt(fisher)
            params["delta"] = delta
            errors["delta"] = delta * sigma_t
            info["log_delta_error"] = sigma_t
        info.update(
            model=self.describe(),
            n=int(n),
            d=int(d),
            counting=self.params.counting,
            n_c0=(("2N' - 1" if d == 2 else "3N' - 2") if self.counts_backbone else counted_range(n, d)[0]),
            m_max=(("floor((N' - 1)/2)" if d == 2 else "N' - 2") if self.counts_backbone else m_max_n),
            n_prime_values=np.unique(n_prime).tolist(),
            delta=delta,
            log_delta=log_delta,
            fisher_information_log_delta=fisher,
            n_packings=int(n_row.sum()),
            n_rows=int(mu.size),
            log_likelihood_constant=constant,
            likelihood=("sum_i sum_m counts[i,m] log P(m | mu_i, N'_i) (multinomial rows per (mu, N'), "
                        "constant omitted)"),
            chi2_rule=(f"Pearson per mu (rows of one mu merged); tails with E < {CHI2_MIN_EXPECTED:g} pooled into "
                       "the first/last cell with E >= 5, interior cells with E < 5 merged into the next; "
                       "dof = sum_mu (cells - 1) - free parameters"),
            chi2_cells=cells,
            chi2_rows=rows,
            chi2_p_value=float(chi2_distribution.sf(x2, dof)) if dof > 0 else None,
            free_params=free,
            per_mu=per_mu,
        )
        return FitResult(params=params, errors=errors, log_likelihood=log_like, chi2=x2, dof=int(dof), info=info)

    def _delta_at_one_mu(self, mu, counts, n_row, n, n_prime, row_max, start: float, d: int) -> dict:
        """delta solved from one mu's rows alone, with its Fisher error (a diagnostic)."""
        if not (0 < mu[0] < math.inf):
            return {"delta": None, "delta_error": None, "delta_note": "mu = 0 or inf carries no information"}
        try:
            t = self._solve_log_delta(mu, counts, n_row, n, n_prime, row_max, start, d)
        except ValueError as exc:
            return {"delta": None, "delta_error": None, "delta_note": str(exc)}
        p = np.exp(self.log_probabilities(mu, n, n_prime, log_delta=t, d=d))
        m = np.arange(p.shape[1], dtype=float)
        var = np.clip(p @ (m * m) - (p @ m) ** 2, 0.0, None)
        sigma_t = 1.0 / math.sqrt(float(np.sum(n_row * var)))
        return {"delta": math.exp(t), "delta_error": math.exp(t) * sigma_t, "delta_note": ""}

    def _solve_log_delta(self, mu, counts, n_row, n, n_prime, row_max, start: float, d: int) -> float:
        """Root in t = log(delta) of the score sum_i n_i (<m>_i(t) - mbar_i)."""
        if mu.size == 0:
            raise ValueError("delta is free but there are no packings at 0 < mu < inf: delta is not determined")
        m = np.arange(counts.shape[1], dtype=float)
        observed = float(np.sum(counts @ m))
        most = float(np.sum(n_row * row_max))
        if observed == 0.0:
            raise ValueError("every packing at 0 < mu < inf has m = 0: the likelihood grows without bound "
                             "as delta -> inf, so there is no finite maximum-likelihood delta")
        if observed == most:
            raise ValueError("every packing at 0 < mu < inf has m = m_max: the likelihood grows "
                             "without bound as delta -> 0, so there is no finite maximum-likelihood delta")

        def score(t: float) -> float:
            p = np.exp(self.log_probabilities(mu, n, n_prime, log_delta=t, d=d))
            return float(np.sum(n_row * (p @ m))) - observed

        # The score decreases strictly in t; expand a bracket around the start.
        lo = hi = start
        s_lo = s_hi = score(start)
        if s_lo == 0.0:
            return start
        step = 1.0
        while s_lo < 0.0:
            hi, s_hi = lo, s_lo
            lo = start - step
            s_lo = score(lo)
            step *= 2.0
        while s_hi > 0.0:
            lo, s_lo = hi, s_hi
            hi = start + step
            s_hi = score(hi)
            step *= 2.0
        if s_lo == 0.0:
            return lo
        if s_hi == 0.0:
            return hi
        return float(brentq(score, lo, hi, xtol=1e-13, rtol=4 * np.finfo(float).eps, maxiter=500))


def _check_counts(counts, n_rows: int, m_max: int, row_max: np.ndarray, d: int = 2) -> np.ndarray:
    """Validate a histogram matrix; return it as float with m_max + 1 columns.

    ``row_max[i]`` is the largest saddle order row i can hold."""
    c = np.asarray(counts)
    if c.ndim != 2 or c.shape[0] != n_rows:
        raise ValueError(f"counts must have shape (len(mu), m_max + 1) = ({n_rows}, {m_max + 1}), got {c.shape}")
    c = c.astype(float)
    if not np.isfinite(c).all() or (c < 0).any() or (c != np.round(c)).any():
        raise ValueError("counts must be non-negative integers")
    if c.shape[1] > m_max + 1:
        extra = np.nonzero(c[:, m_max + 1:].sum(axis=0))[0]
        if extra.size:
            raise ValueError(f"counts at m = {(extra + m_max + 1).tolist()} exceed m_max = {m_max}")
        c = c[:, : m_max + 1]
    elif c.shape[1] < m_max + 1:
        c = np.pad(c, ((0, 0), (0, m_max + 1 - c.shape[1])))
    beyond = c * (np.arange(m_max + 1)[None, :] > np.asarray(row_max)[:, None])
    if beyond.any():
        bad = np.unique(np.nonzero(beyond)[1])
        raise ValueError(f"counts at m = {bad.tolist()} exceed the m_max of their rows' counted size "
                         f"(m_max = {'floor((s - 1)/2)' if d == 2 else 's - 2'} in {d}D)")
    return c


def _pearson_pooled_row(o: np.ndarray, e: np.ndarray) -> tuple[float, int] | None:
    """Pearson X^2 of one mu with cells pooled to E >= 5 (see :meth:`PowerSeries.fit`).

    Returns ``(X^2, cells)``, or ``None`` when no cell has E >= 5."""
    big = np.nonzero(e >= CHI2_MIN_EXPECTED)[0]
    if big.size == 0:
        return None
    lo, hi = big[0], big[-1]
    eo, oo = list(e[lo: hi + 1]), list(o[lo: hi + 1])
    eo[0] += e[:lo].sum()
    oo[0] += o[:lo].sum()
    eo[-1] += e[hi + 1:].sum()
    oo[-1] += o[hi + 1:].sum()
    pe, po = [], []
    acc_e = acc_o = 0.0
    for ee, ob in zip(eo, oo):       # interior cells with E < 5 join the next cell
        acc_e += ee
        acc_o += ob
        if acc_e >= CHI2_MIN_EXPECTED:
            pe.append(acc_e)
            po.append(acc_o)
            acc_e = acc_o = 0.0
    pe[-1] += acc_e                  # cannot happen (the last cell has E >= 5); kept exact
    po[-1] += acc_o
    pe, po = np.array(pe), np.array(po)
    return float(np.sum((po - pe) ** 2 / pe)), int(pe.size)


@hookimpl
def families_plugins():
    return [PowerSeries]
