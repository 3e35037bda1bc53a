"""Shared fixtures: temporary databases and small experiment files."""
from __future__ import annotations

import os
import re
import textwrap
import warnings
from pathlib import Path


def _openblas_kernels() -> None:
    """Pin OpenBLAS's kernels to the SkylakeX ones on a CPU that has AVX-512.

    OpenBLAS (in numpy's and scipy's wheels) picks its kernels by CPU model
    at load time, and kernels differ in the last bits of LAPACK results
    (eigenvalues, least squares).  The frozen references of
    tests/test_physics_2d_unchanged.py and test_monte_carlo_3d.py, and the
    measured Monte Carlo bounds of test_monte_carlo.py (whose search follows
    those bits), were recorded on Intel CPUs with the SkylakeX kernels; on
    an AMD EPYC with AVX-512 whose environment sets OPENBLAS_CORETYPE=Haswell
    (and with Zen, OpenBLAS's own choice there) 13 such tests failed on
    last-bit differences.  Set before numpy is imported, over any value in
    the environment, and inherited by the worker processes the tests start.
    A CPU without AVX-512 cannot run these kernels and keeps its own: there
    the frozen comparisons can fail on the last bits (not solved here)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return
    if " avx512f" in flags and " avx512dq" in flags:
        os.environ["OPENBLAS_CORETYPE"] = "SkylakeX"



_openblas_kernels()

import numpy as np  # noqa: E402
import pytest  # noqa: E402

# entry points of plugins being developed elsewhere may be missing in a
# checkout; the registry reports them, the tests need not see the warning
warnings.filterwarnings("ignore", message="families plugin entry point", category=RuntimeWarning)


def run_doc_examples(page: str) -> None:
    """Run every python block of ``docs/<page>`` in order, each in a fresh namespace."""
    doc = Path(__file__).resolve().parents[1] / "docs" / page
    blocks = re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S)
    assert blocks, f"docs/{page} has no python example"
    for code in blocks:
        exec(compile(code, str(doc), "exec"), {})


@pytest.fixture
def db_url(tmp_path):
    return f"sqlite:///{tmp_path / 'test.db'}"


@pytest.fixture
def write_yaml(tmp_path):
    def write(text: str, name: str = "exp.yaml"):
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return path
    return write


SMALL = """
name: small
kind: jamming_ensemble
seed: 3
n: 6
trials: 24
trials_per_unit: 6
"""


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
