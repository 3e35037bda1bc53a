"""The 2D dynamics are bit-identical to main's before the 3D work.

tests/data/relax_2d_main.npz holds FIRE and damped-MD relaxations (frictional
and frictionless) and 500 undamped MD steps of a fixed N = 30 start state,
made by tests/data/relax_2d_main.py with main's code at 5eb7ac9; the same
script runs here with today's code.  np.array_equal: no tolerance, the 2D
kernels must not have changed by one bit.
"""
import importlib.util
from pathlib import Path

import numpy as np

DATA = Path(__file__).parent / "data"


def test_2d_relaxations_and_md_are_bit_identical_to_main():
    spec = importlib.util.spec_from_file_location("relax_2d_main", DATA / "relax_2d_main.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ref = np.load(DATA / "relax_2d_main.npz")
    now = module.run()
    assert sorted(now) == sorted(ref.files)
    for key in ref.files:
        assert np.array_equal(now[key], ref[key]), key
