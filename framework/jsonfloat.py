"""JSON for numbers JSON cannot hold.

JSON has no inf or NaN, and PostgreSQL refuses the non-standard tokens
``Infinity`` and ``NaN`` that Python's json writes. Everything this project
writes as JSON (stored configs, summaries, info columns, ``--format json``)
spells a non-finite float as the string "Infinity", "-Infinity" or "NaN"
(the tokens' own spelling, so a reader recognises them) and -0.0 as 0.0;
:func:`json_restore` turns those three strings back into floats.
"""
from __future__ import annotations

import json
import math

import numpy as np

NONFINITE_STRINGS = {"Infinity": math.inf, "-Infinity": -math.inf, "NaN": math.nan}


def json_safe(x):
    """``x`` with every non-finite float as "Infinity", "-Infinity" or "NaN" and
    -0.0 as 0.0 (dicts, lists, tuples and numpy scalars walked)."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float):
        if not math.isfinite(x):
            return "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")
        return 0.0 if x == 0 else x
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    return x


def json_restore(x):
    """Inverse of :func:`json_safe`: the three strings back to floats."""
    if isinstance(x, str):
        return NONFINITE_STRINGS.get(x, x)
    if isinstance(x, dict):
        return {k: json_restore(v) for k, v in x.items()}
    if isinstance(x, list):
        return [json_restore(v) for v in x]
    return x


def json_dumps(obj, **kwargs) -> str:
    """Strict JSON text of ``obj`` (see :func:`json_safe`)."""
    return json.dumps(json_safe(obj), allow_nan=False, **kwargs)


def json_loads(s: str):
    """Inverse of :func:`json_dumps`."""
    return json_restore(json.loads(s))
