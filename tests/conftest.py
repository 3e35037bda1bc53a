"""Shared fixtures: temporary databases and small experiment files."""
from __future__ import annotations

import re
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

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
