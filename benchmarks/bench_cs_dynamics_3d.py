"""Cundall–Strack dynamics of spheres: particle-steps per second, ours beside
LAMMPS GRANULAR in 3D, and the agreement of the two trajectories.

System (docs/benchmarks.md, docs/friction.md 'Spheres'): N bidisperse
spheres (d = 1 and 1.4, 50/50, mass 1) at phi = 0.68 in a cubic periodic
cell (over-jammed: random close packing of this mixture is near 0.65),
k_n = 1 / s^2 per pair, k_t = (2/7) k_n, mu = 0.1, no damping, dt = 0.05 in
units of sqrt(m / k_n), velocity Verlet with a solid sphere's moment of
inertia (2/5) m r^2.  Start state, the same on both sides: random positions
relaxed frictionlessly by FIRE (3D) at phi, random velocities of rms
``--v-rms`` per component with no net momentum, no spin.  Ours: a Verlet list
with skin 0.3 rebuilt when a sphere has moved skin / 2, from all pairs or
(N >= 256) from linked cells, both timed.  LAMMPS: ``atom_style sphere``,
``dimension 3``, ``newton on``, masses set to 1, plain ``fix nve/sphere``,
``pair_style granular`` with ``hooke k_n 0`` and ``tangential
linear_history k_t 0 mu`` per pair type, ``neighbor SKIN bin`` with
``neigh_modify delay 0 every 1 check yes``, at its best skin: each of
``--lammps-skins`` is timed once over a tenth of the steps and the fastest
is used for the timed runs.

One core each (OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 are set below before
numba / LAMMPS load); numba compilation excluded by a warm-up; the median of
``--repeats`` (>= 3) runs; the two sides alternate in one process so the
drift of the machine cancels in the ratio.  LAMMPS is optional: without it
only our numbers are printed.

    .venv/bin/python benchmarks/bench_cs_dynamics_3d.py [--n 128 1024] [--steps 20000] [--repeats 3]
        [--v-rms 0.01] [--check-steps 300] [--lammps-skins 0.1 0.2 0.3 0.4]

Agreement (before timing): both sides run ``--check-steps`` steps from the
same state; printed are the largest position difference and the largest
angular-velocity difference relative to the largest angular velocity.  The
models differ by design in O(overlap) terms: LAMMPS takes the relative
tangential velocity with the full radii as lever arms and the half-step
normal, we take the lever arms to the middle of the overlap (a_i + a_j = r,
exact angular momentum) and the current normal; LAMMPS carries the spring
onto the new tangent plane only when |u_t . n| k_t > 1e-10 mu F_n.  With
overlaps ~ 1e-2 the spring increments differ by ~ 1e-2 relative, so the
angular velocities, which the tangential forces alone drive, agree to a few
1e-2 of their size (measured at N = 128 after 300 steps: 4.8e-2) and
positions, driven mostly by the normal forces that are the same on both
sides, far closer (3e-4, against overlaps of 1e-2).  That the lever arms
are the difference was checked by a copy of our kernel with the full radii
in the slip (an experiment, not shipped): it agrees with LAMMPS to 2.7e-3 in
omega and 8e-5 in position at 300 steps, and stays at 5e-3 at 1000 steps
where ours has drifted to 0.17; what is left is LAMMPS' half-step normal.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_cs_dynamics import load_lammps  # noqa: E402  (libmpi from the venv, then lammps)
from plugins.contact_laws.cundall_strack import CundallStrack  # noqa: E402
from plugins.contact_laws.frictionless import Frictionless  # noqa: E402
from plugins.minimizers.damped_md_3d import md_steps_3d  # noqa: E402
from plugins.minimizers.fire import Fire  # noqa: E402

PHI, MU, KT, DT, SKIN = 0.68, 0.1, 2.0 / 7.0, 0.05, 0.3


def start_state(n: int, v_rms: float, seed: int = 7):
    d = np.ones(n)
    d[n // 2:] = 1.4
    box = np.full(3, (np.pi * np.sum(d ** 3) / 6.0 / PHI) ** (1.0 / 3.0))
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * box
    law = Frictionless()
    relax, mp = Fire({"max_steps": 20000}).kernel(law, dim=3)
    fk, lp = law.force_kernel(n, box, d)
    relax(fk, pos, d, box, lp, mp, 0.0)
    vel = rng.normal(0.0, v_rms, (n, 3))
    return np.mod(pos, box), vel - vel.mean(axis=0), d, box


def ours(n, pos, vel, d, box, steps, neighbor):
    law = CundallStrack({"mu": MU, "kt_ratio": KT, "skin": SKIN, "neighbor": neighbor})
    fk, lp = law.force_kernel(n, box, d)
    state = law.new_state(n, dim=3)
    x, v = pos.copy(), vel.copy()
    th, w = np.zeros((n, 3)), np.zeros((n, 3))
    F, T = np.zeros((n, 3)), np.zeros((n, 3))
    fk(x, v, w, np.zeros((n, 3)), np.zeros((n, 3)), d, box, lp, state, F, T)
    t = time.perf_counter()
    md_steps_3d(fk, x, v, th, w, d, box, lp, state, F, T, DT, 0.0, 0.0, steps, law.inertia_factor(3))
    return time.perf_counter() - t, int(state[-1][2]), x, w


def lammps_run(lammps, n, pos, vel, d, box, steps, skin):
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    L = float(box[0])
    for c in ("units lj", "dimension 3", "atom_style sphere", "atom_modify map array",
              "boundary p p p", "newton on", "comm_modify vel yes",
              f"region cell block 0 {L!r} 0 {L!r} 0 {L!r}", "create_box 2 cell"):
        lmp.command(c)
    types = [1 if di == 1.0 else 2 for di in d]
    lmp.create_atoms(n, list(range(1, n + 1)), types, pos.ravel().tolist(), vel.ravel().tolist())
    lmp.command("set type 1 diameter 1.0")
    lmp.command(f"set type 2 diameter {float(d.max())!r}")
    lmp.command("set type * mass 1.0")
    lmp.command("pair_style granular")
    dl = float(d.max())
    for a, b, s in ((1, 1, 1.0), (1, 2, 0.5 * (1.0 + dl)), (2, 2, dl)):
        kn = float(1.0 / s ** 2)
        lmp.command(f"pair_coeff {a} {b} hooke {kn!r} 0.0 tangential linear_history {KT * kn!r} 0.0 {MU!r}")
    for c in (f"neighbor {skin} bin", "neigh_modify delay 0 every 1 check yes",
              "fix integrate all nve/sphere", f"timestep {DT}", "thermo 0", "run 0"):
        lmp.command(c)
    t = time.perf_counter()
    lmp.command(f"run {steps} pre no post no")
    sec = time.perf_counter() - t
    x = np.array(lmp.gather_atoms("x", 1, 3), dtype=np.float64).reshape(n, 3)
    w = np.array(lmp.gather_atoms("omega", 1, 3), dtype=np.float64).reshape(n, 3)
    lmp.close()
    return sec, x, w


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[128, 1024])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--v-rms", type=float, default=0.01, help="rms initial velocity component")
    ap.add_argument("--check-steps", type=int, default=300,
                    help="steps of the same-trajectory check (ours against LAMMPS)")
    ap.add_argument("--lammps-skins", type=float, nargs="+", default=[0.1, 0.2, 0.3, 0.4],
                    help="LAMMPS neighbour skins tried; the fastest is timed")
    args = ap.parse_args(argv)
    lammps = load_lammps()
    if lammps is None:
        print("LAMMPS not installed (pip install lammps mpich): only our numbers are shown")
    print(f"Cundall-Strack dynamics of spheres, phi={PHI}, mu={MU}, k_t/k_n={KT:.4f}, dt={DT}, "
          f"{args.steps} steps, median of {args.repeats}, our skin {SKIN}")
    print(f"{'N':>6} {'neighbor':>9} {'ours p-steps/s':>15} {'LAMMPS p-steps/s':>17} {'LAMMPS skin':>12}"
          f" {'ratio':>7} {'rebuilds':>9} {'max|dx| check':>14} {'max|dw|/max|w|':>15}")
    for n in args.n:
        pos, vel, d, box = start_state(n, args.v_rms)
        variants = ["all_pairs", "cells"] if n >= 256 else ["all_pairs"]
        for nb in variants:
            ours(n, pos, vel, d, box, 200, nb)  # compile / warm up
        dx_max = dw_rel = float("nan")
        best_skin = float("nan")
        if lammps is not None:  # same model, same trajectory (until chaos separates them)
            _, _, x_o, w_o = ours(n, pos, vel, d, box, args.check_steps, "all_pairs")
            _, x_l, w_l = lammps_run(lammps, n, pos, vel, d, box, args.check_steps, SKIN)
            dx = x_o - x_l
            dx_max = float(np.abs(dx - box * np.round(dx / box)).max())
            dw_rel = float(np.abs(w_o - w_l).max() / np.abs(w_l).max())
            trial = max(args.steps // 10, 100)
            sweep = {s: lammps_run(lammps, n, pos, vel, d, box, trial, s)[0] for s in args.lammps_skins}
            best_skin = min(sweep, key=sweep.get)
        t_ours = {nb: [] for nb in variants}
        t_lmp, builds = [], {}
        for _ in range(args.repeats):
            for nb in variants:
                sec, builds[nb], _, _ = ours(n, pos, vel, d, box, args.steps, nb)
                t_ours[nb].append(sec)
            if lammps is not None:
                t_lmp.append(lammps_run(lammps, n, pos, vel, d, box, args.steps, best_skin)[0])
        lmp_rate = n * args.steps / statistics.median(t_lmp) if t_lmp else float("nan")
        for nb in variants:
            rate = n * args.steps / statistics.median(t_ours[nb])
            print(f"{n:>6} {nb:>9} {rate:>15.3e} {lmp_rate:>17.3e} {best_skin:>12} {rate / lmp_rate:>7.2f}"
                  f" {builds[nb]:>9} {dx_max:>14.2e} {dw_rel:>15.2e}", flush=True)


if __name__ == "__main__":
    main()
