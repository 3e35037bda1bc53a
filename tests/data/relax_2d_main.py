"""Writes tests/data/relax_2d_main.npz: 2D relaxations made with main's code
before the 3D dynamics (commit 5eb7ac9), which tests/test_dynamics_2d_unchanged.py
compares with today's code bit for bit.

    git -C /work/main archive 5eb7ac9 | tar -x -C /tmp/mainsrc
    cd /tmp/mainsrc && python /path/to/tests/data/relax_2d_main.py /path/to/tests/data/relax_2d_main.npz
"""
import sys

import numpy as np

from framework.physics.packing import Packing, bidisperse_diameters, box_for_fraction
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless
from plugins.minimizers.damped_md import DampedMD, md_steps
from plugins.minimizers.fire import Fire


def cases():
    """(name, minimizer, law) of every relaxation stored."""
    return [("fire_cs", Fire(), CundallStrack({"mu": 0.1})),
            ("damped_cs", DampedMD({"max_steps": 3000}), CundallStrack({"mu": 0.1, "damping": 0.05})),
            ("fire_fl", Fire(), Frictionless()),
            ("damped_fl", DampedMD({"max_steps": 3000}), Frictionless())]


def start(n=30, phi=0.86, seed=11):
    d = bidisperse_diameters(n)
    box = box_for_fraction(d, phi)
    rng = np.random.default_rng(seed)
    return rng.random((n, 2)) * box, d, box, rng.normal(0.0, 0.01, (n, 2))


def run():
    pos, d, box, vel = start()
    out = {"pos": pos, "d": d, "box": box, "vel": vel}
    for name, minimizer, law in cases():
        r = minimizer.relax(law, Packing(pos, d, box))
        out[f"{name}_pos"] = r.positions
        out[f"{name}_energy"] = np.array(r.energy)
        out[f"{name}_steps"] = np.array(r.steps)
        if r.angles is not None:
            out[f"{name}_angles"] = r.angles
            for k, v in r.history.items():
                out[f"{name}_h_{k}"] = v
    law = CundallStrack({"mu": 0.1})   # undamped MD from the FIRE-relaxed frictional state
    n = len(d)
    x, v = out["fire_cs_pos"].copy(), vel.copy()
    th, w = np.zeros(n), np.zeros(n)
    F, T = np.zeros((n, 2)), np.zeros(n)
    fk, lp = law.force_kernel(n, box, d)
    state = law.new_state(n)
    fk(x, v, w, np.zeros((n, 2)), np.zeros(n), d, box, lp, state, F, T)
    out["md_energy"] = np.array(md_steps(fk, x, v, th, w, d, box, lp, state, F, T, 0.05, 0.0, 0.0, 500))
    out.update(md_pos=x, md_vel=v, md_theta=th, md_omega=w)
    return out


if __name__ == "__main__":
    np.savez(sys.argv[1], **run())
