"""Cundall–Strack dynamics: particle-steps per second, ours beside LAMMPS GRANULAR.

System (docs/benchmarks.md): N bidisperse disks (d = 1 and 1.4, mass 1) at
phi = 0.85 in a square periodic cell, k_n = 1 / s^2 per pair, k_t = (2/7) k_n,
mu = 0.1, no damping, dt = 0.05, 20,000 velocity-Verlet steps.  The start
state is the same on both sides: random positions relaxed frictionlessly by
FIRE at phi = 0.85 (an over-jammed, touching state), random velocities of
rms 0.01 per component, no spin.  Both use a Verlet list with skin 0.3
rebuilt when a disk has moved by skin / 2 (LAMMPS: ``neighbor 0.3 bin``,
``neigh_modify delay 0 every 1 check yes``).

One core each (OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 are set below before
numba/LAMMPS load); numba compilation is excluded by a warm-up run; the
median of ``--repeats`` (>= 3) timed runs; both sides alternate in the same
process so drift of the machine cancels in the ratio.  LAMMPS is optional:
without it only our numbers are printed.

    .venv/bin/python benchmarks/bench_cs_dynamics.py [--n 30 128 1024] [--steps 20000] [--repeats 3]
        [--v-rms 0.01] [--check-steps 200]

Before timing, both sides run ``--check-steps`` steps from the same state and
the largest difference of positions is printed: the two implementations of
the model agree up to their documented differences (LAMMPS uses the full
radius as lever arm and a rotated tangential vector; we use r/2-corrected
arms and the co-rotating scalar), which are O(overlap) ~ 1e-2 relative.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import ctypes
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.physics.packing import Packing, bidisperse_diameters, box_for_fraction  # noqa: E402
from plugins.contact_laws.cundall_strack import CundallStrack  # noqa: E402
from plugins.contact_laws.frictionless import Frictionless  # noqa: E402
from plugins.minimizers.damped_md import md_steps  # noqa: E402
from plugins.minimizers.fire import Fire  # noqa: E402

PHI, MU, KT, DT, SKIN = 0.85, 0.1, 2.0 / 7.0, 0.05, 0.3


def start_state(n: int, v_rms: float, seed: int = 7):
    d = bidisperse_diameters(n)
    box = box_for_fraction(d, PHI)
    rng = np.random.default_rng(seed)
    p = Packing(rng.random((n, 2)) * box, d, box)
    r = Fire({"max_steps": 20000}).relax(Frictionless(), p)
    pos = np.mod(r.positions, box)
    vel = rng.normal(0.0, v_rms, (n, 2))
    vel -= vel.mean(axis=0)
    return pos, vel, d, box


def ours(n, pos, vel, d, box, steps, neighbor):
    law = CundallStrack({"mu": MU, "kt_ratio": KT, "skin": SKIN, "neighbor": neighbor})
    fk, lp = law.force_kernel(n, box, d)
    state = law.new_state(n)
    x, v = pos.copy(), vel.copy()
    th, w = np.zeros(n), np.zeros(n)
    F, T = np.zeros((n, 2)), np.zeros(n)
    fk(x, v, w, np.zeros((n, 2)), np.zeros(n), d, box, lp, state, F, T)
    t = time.perf_counter()
    md_steps(fk, x, v, th, w, d, box, lp, state, F, T, DT, 0.0, 0.0, steps)
    return time.perf_counter() - t, int(state[-1][2]), x


def load_lammps():
    lib = Path(sys.prefix) / "lib" / "libmpi.so.12"
    try:
        if lib.exists():
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
        from lammps import lammps
    except (ImportError, OSError):
        return None
    return lammps


def lammps_run(lammps, n, pos, vel, d, box, steps):
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    L = float(box[0])
    for c in ("units lj", "dimension 2", "atom_style sphere", "atom_modify map array",
              "boundary p p p", "newton on", "comm_modify vel yes",
              f"region cell block 0 {L!r} 0 {L!r} -0.5 0.5", "create_box 2 cell"):
        lmp.command(c)
    types = [1 if di == 1.0 else 2 for di in d]
    x = np.column_stack([pos, np.zeros(n)]).ravel().tolist()
    v = np.column_stack([vel, np.zeros(n)]).ravel().tolist()
    lmp.create_atoms(n, list(range(1, n + 1)), types, x, v)
    lmp.command("set type 1 diameter 1.0")
    lmp.command(f"set type 2 diameter {float(d.max())!r}")
    lmp.command("set type * mass 1.0")
    lmp.command("pair_style granular")
    dl = float(d.max())
    for a, b, s in ((1, 1, 1.0), (1, 2, 0.5 * (1.0 + dl)), (2, 2, dl)):
        kn = float(1.0 / s ** 2)
        lmp.command(f"pair_coeff {a} {b} hooke {kn!r} 0.0 tangential linear_history {KT * kn!r} 0.0 {MU!r}")
    for c in (f"neighbor {SKIN} bin", "neigh_modify delay 0 every 1 check yes",
              "fix integrate all nve/sphere disc", "fix plane all enforce2d",
              f"timestep {DT}", "thermo 0", "run 0"):
        lmp.command(c)
    t = time.perf_counter()
    lmp.command(f"run {steps} pre no post no")
    sec = time.perf_counter() - t
    x = np.array(lmp.gather_atoms("x", 1, 3), dtype=np.float64).reshape(n, 3)[:, :2]
    lmp.close()
    return sec, x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[30, 128, 1024])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--v-rms", type=float, default=0.01, help="rms initial velocity component")
    ap.add_argument("--check-steps", type=int, default=200,
                    help="steps of the same-trajectory check (largest position difference, ours vs LAMMPS)")
    args = ap.parse_args(argv)
    lammps = load_lammps()
    if lammps is None:
        print("LAMMPS not installed (pip install lammps mpich): only our numbers are shown")
    print(f"Cundall-Strack dynamics, phi={PHI}, mu={MU}, k_t/k_n={KT:.4f}, dt={DT}, {args.steps} steps, "
          f"median of {args.repeats}")
    print(f"{'N':>6} {'neighbor':>9} {'ours p-steps/s':>15} {'LAMMPS p-steps/s':>17} {'ratio':>7} {'rebuilds':>9}"
          f" {'max|dx| after check':>20}")
    for n in args.n:
        pos, vel, d, box = start_state(n, args.v_rms)
        diff = float("nan")
        if lammps is not None:  # same model, same trajectory (until chaos separates them)
            x_ours = ours(n, pos, vel, d, box, args.check_steps, "all_pairs")[2]
            x_lmp = lammps_run(lammps, n, pos, vel, d, box, args.check_steps)[1]
            dx = x_ours - x_lmp
            diff = float(np.abs(dx - box * np.round(dx / box)).max())
        variants = ["all_pairs", "cells"] if n >= 256 else ["all_pairs"]
        for nb in variants:
            ours(n, pos, vel, d, box, 200, nb)  # compile / warm up
        t_ours = {nb: [] for nb in variants}
        t_lmp, builds = [], {}
        for _ in range(args.repeats):
            for nb in variants:
                sec, builds[nb], _ = ours(n, pos, vel, d, box, args.steps, nb)
                t_ours[nb].append(sec)
            if lammps is not None:
                t_lmp.append(lammps_run(lammps, n, pos, vel, d, box, args.steps)[0])
        lmp_rate = n * args.steps / statistics.median(t_lmp) if t_lmp else float("nan")
        for nb in variants:
            rate = n * args.steps / statistics.median(t_ours[nb])
            print(f"{n:>6} {nb:>9} {rate:>15.3e} {lmp_rate:>17.3e} {rate / lmp_rate:>7.2f} {builds[nb]:>9}"
                  f" {diff:>20.2e}")


if __name__ == "__main__":
    main()
