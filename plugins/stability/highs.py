"""The HiGHS binding that the LP estimators and the spring network's margins
share: which Python binding to use, a silent instance, and one cold solve of
a small LP given by its compressed columns.

``scipy.optimize.linprog`` calls the same library, but its input checks and
conversions cost ~1.5 ms per call, several times HiGHS's own time on the
N = 6 spring-network problems (18 rows); :func:`solve_lp` passes the model
straight to a fresh instance.
"""
from __future__ import annotations

import numpy as np


def highs_core():
    """The HiGHS Python binding, ``(module, instance class)``: ``highspy`` if
    installed, else the copy scipy ships."""
    try:
        # the raw binding: ``highspy.Highs()`` prints the "Running HiGHS" banner to
        # stdout in its constructor, before output_flag can be set; ``_core._Highs``
        # does not (output_flag is switched off on every instance all the same)
        from highspy import _core
        return _core, _core._Highs
    except ImportError:
        from scipy.optimize._highspy import _core
        return _core, _core._Highs


def warm_backend_available() -> bool:
    try:
        highs_core()
        return True
    except ImportError:
        return False


def silent_highs(highs_cls, lp, tol: float | None):
    """A HiGHS instance holding ``lp``, printing nothing, with primal and dual
    feasibility tolerances ``tol`` (HiGHS's defaults, 1e-7, when None)."""
    h = highs_cls()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("log_to_console", False)
    if tol is not None:
        h.setOptionValue("primal_feasibility_tolerance", tol)
        h.setOptionValue("dual_feasibility_tolerance", tol)
    h.passModel(lp)
    return h


def solve_lp(cost, start, index, value, col_lower, col_upper, row_lower, row_upper,
             tol: float | None = None) -> tuple[str, np.ndarray | None, float]:
    """Minimise ``cost . x`` subject to ``row_lower <= A x <= row_upper`` and
    ``col_lower <= x <= col_upper`` (``+-inf`` for no bound), with ``A`` given
    by its CSC arrays ``(start, index, value)``.

    Returns ``(status, x, objective)``: status "optimal", "infeasible" or
    "unbounded" (x None for the last two), or HiGHS's own model status
    string for anything else."""
    mod, highs_cls = highs_core()
    cost = np.asarray(cost, dtype=np.float64)
    row_lower = np.asarray(row_lower, dtype=np.float64)
    n_col, n_row = cost.size, row_lower.size
    lp = mod.HighsLp()
    lp.num_col_, lp.num_row_ = n_col, n_row
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = n_col, n_row
    lp.a_matrix_.format_ = mod.MatrixFormat.kColwise
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = start, index, value
    lp.col_cost_ = cost
    lp.col_lower_ = np.asarray(col_lower, dtype=np.float64)
    lp.col_upper_ = np.asarray(col_upper, dtype=np.float64)
    lp.row_lower_ = row_lower
    lp.row_upper_ = np.asarray(row_upper, dtype=np.float64)
    h = silent_highs(highs_cls, lp, tol)
    h.run()
    status, st = h.getModelStatus(), mod.HighsModelStatus
    if status == st.kOptimal:
        return "optimal", np.asarray(h.getSolution().col_value), float(h.getInfo().objective_function_value)
    if status == st.kInfeasible:
        return "infeasible", None, float("nan")
    if status in (st.kUnbounded, st.kUnboundedOrInfeasible):
        return "unbounded", None, float("nan")
    return h.modelStatusToString(status), None, float("nan")
