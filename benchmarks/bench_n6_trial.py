"""Seconds per N = 6 frictionless trial: the code before issue 15 (the
baseline, loaded from git) against the current code, in one process, on
the same seeds; and where a trial's time goes (``--profile``).

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_n6_trial.py \\
        [--trials 500] [--repeats 5] [--base 5ffb67c] [--profile]

The baseline is ``plugins/enumerators/jamming.py``, ``plugins/minimizers/fire.py``
and ``plugins/contact_laws/frictionless.py`` as they were at ``--base``
(``git show``), imported as separate modules. Everything else (framework,
numpy) is shared. Both sides run ``Jamming().generate`` over the same task
(the protocol of experiments/n6_frictionless.yaml: FIRE, V/N window 1e-16 to
2e-16, dphi 1e-3 from phi 0.6). The script checks that the packings are the
same bit for bit (positions, box, energy, cycles, FIRE steps) before it
times anything.

Timing: CPU seconds (``time.process_time``) of a block of ``--trials``
trials, old and new alternately, ``--repeats`` times; the minimum per side
is reported (the machine is shared: the minimum is the run least disturbed
by other work, and CPU time does not count the time other processes hold the
core). Compilation is paid before timing. Rows: a whole trial
(``Jamming.generate``: random state, the protocol, the stored Packing with
its pressure), and the protocol alone (the numba ``jam`` call on prepared
states).
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from framework.interfaces import EnumerationTask  # noqa: E402
from framework.jit import bind  # noqa: E402
from framework.packing import bidisperse_diameters, box_for_fraction  # noqa: E402

BASE = "5ffb67c"  # the last commit before the caching and speed work of issue 15
FILES = {"jamming": "plugins/enumerators/jamming.py", "fire": "plugins/minimizers/fire.py",
         "frictionless": "plugins/contact_laws/frictionless.py"}
PROTOCOL = dict(v_low=1e-16, v_high=2e-16, dphi0=1e-3, dphi_min=1e-15, max_cycles=100_000)


def load_base(rev: str, folder: str) -> dict:
    """The baseline modules of ``rev``, imported under private names."""
    mods = {}
    for name, path in FILES.items():
        src = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout
        file = Path(folder) / f"_n6_base_{name}.py"
        file.write_text(src)
        spec = importlib.util.spec_from_file_location(file.stem, file)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[file.stem] = mod
        spec.loader.exec_module(mod)
        mods[name] = mod
    return mods


def current() -> dict:
    import plugins.contact_laws.frictionless as frictionless
    import plugins.enumerators.jamming as jamming
    import plugins.minimizers.fire as fire

    return {"jamming": jamming, "fire": fire, "frictionless": frictionless}


def task(m: dict, seed: int, trials: int) -> EnumerationTask:
    return EnumerationTask(6, bidisperse_diameters(6), m["frictionless"].Frictionless(), m["fire"].Fire(),
                           seed=seed, count=trials)


def trials(m: dict, seed: int, count: int) -> list:
    return list(m["jamming"].Jamming().generate(task(m, seed, count)))


def digest(ps) -> str:
    h = hashlib.sha256()
    for p in ps:
        for a in (p.positions, p.box, np.float64(p.energy), np.float64(p.pressure)):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(json.dumps([p.meta["status"], p.meta["cycles"], p.meta["minimizer_steps"]]).encode())
    return h.hexdigest()


def protocol_runner(m: dict, seed: int, count: int):
    """The numba protocol alone on prepared initial states: a function of no
    arguments running every trial's ``jam`` (the current side through its
    cached ``bind``, as ``Jamming`` runs it)."""
    d = bidisperse_diameters(6)
    law, fire = m["frictionless"].Frictionless(), m["fire"].Fire()
    fk, lp = law.force_kernel(6, box_for_fraction(d, 0.95), d)
    relax, mp = fire.kernel(law)
    jam = m["jamming"].jam
    run = bind(jam, relax, fk) if m["jamming"].__name__ == "plugins.enumerators.jamming" else None
    states = [m["jamming"].initial_state(6, d, 0.6, np.random.default_rng(ss))
              for ss in np.random.SeedSequence(seed).spawn(count)]
    p = PROTOCOL

    def go():
        for pos0, box0 in states:
            pos, box = pos0.copy(), box0.copy()
            if run is None:
                jam(relax, fk, pos, d, box, lp, mp, p["v_low"], p["v_high"], p["dphi0"], p["dphi_min"],
                    p["max_cycles"])
            else:
                run(pos, d, box, lp, mp, p["v_low"], p["v_high"], p["dphi0"], p["dphi_min"], p["max_cycles"])
    return go


def cpu(fn) -> float:
    c = time.process_time()
    fn()
    return time.process_time() - c


def compare(old: dict, new: dict, seed: int, count: int, repeats: int) -> None:
    a, b = trials(old, seed, count), trials(new, seed, count)
    same = digest(a) == digest(b)
    print(f"same packings bit for bit (positions, box, energy, pressure, cycles, steps; {count} trials, "
          f"seed {seed}): {same}")
    if not same:
        raise SystemExit("the packings differ: no timing")
    rows = {"whole trial (Jamming.generate)": (lambda: trials(old, seed, count), lambda: trials(new, seed, count)),
            "protocol alone (numba jam)": (protocol_runner(old, seed, count), protocol_runner(new, seed, count))}
    print(f"\nCPU ms per trial, min of {repeats} blocks of {count} trials, old and new alternately")
    print(f"{'':<32} {'old ms':>8} {'new ms':>8} {'old/new':>8}")
    for label, (f_old, f_new) in rows.items():
        f_old(), f_new()  # compile / load outside the timing
        t_old, t_new = [], []
        for _ in range(repeats):
            t_old.append(cpu(f_old))
            t_new.append(cpu(f_new))
        o, n = min(t_old) / count * 1e3, min(t_new) / count * 1e3
        print(f"{label:<32} {o:8.3f} {n:8.3f} {o / n:8.2f}")


def profile(m: dict, seed: int, count: int, repeats: int) -> None:
    """Where a trial goes: relaxations and FIRE steps by outcome, force-kernel
    nanoseconds per call, the FIRE bookkeeping per step, Python per trial."""
    from collections import Counter

    from bench_jamming import _repeat as repeat  # kernel(...) called reps times in a numba loop

    jamming, fire_mod = m["jamming"], m["fire"]
    d = bidisperse_diameters(6)
    law, fire = m["frictionless"].Frictionless(), fire_mod.Fire()
    fk, lp = law.force_kernel(6, box_for_fraction(d, 0.95), d)
    relax, mp = fire.kernel(law)
    seeds = np.random.SeedSequence(seed).spawn(count)
    relaxations, steps, states = Counter(), Counter(), []
    for ss in seeds:  # the protocol of jam, step by step from Python (same decisions)
        pos, box = jamming.initial_state(6, d, 0.6, np.random.default_rng(ss))
        phi, dphi, direction = jamming.disk_fraction(d, box), PROTOCOL["dphi0"], 1.0
        for _ in range(PROTOCOL["max_cycles"]):
            e, fmax, k, code = relax(fk, pos, d, box, lp, mp, PROTOCOL["v_low"])
            v = e / 6
            kind = ("below floor (unjammed)" if code == 1 else "not converged" if code == 2 else
                    "converged, V/N above window" if v >= PROTOCOL["v_high"] else
                    "converged in window (the packing)" if v > PROTOCOL["v_low"] else "converged below window")
            relaxations[kind] += 1
            steps[kind] += k
            states.append((pos.copy(), box.copy()))
            if kind.startswith("converged in"):
                break
            direction, dphi, _ = jamming.next_step(v, PROTOCOL["v_low"], direction, dphi, PROTOCOL["dphi0"], 0, 0)
            phi = jamming.rescale(pos, box, phi, phi + direction * dphi)
    total = sum(steps.values())
    print(f"\nprofile of {count} trials (seed {seed}): {sum(relaxations.values()) / count:.1f} relaxations and "
          f"{total / count:.0f} FIRE steps per trial")
    print(f"{'relaxation outcome':<36} {'per trial':>10} {'steps/trial':>12} {'share':>7} {'steps each':>11}")
    for kind in sorted(relaxations, key=lambda k: -steps[k]):
        print(f"{kind:<36} {relaxations[kind] / count:10.1f} {steps[kind] / count:12.0f} "
              f"{steps[kind] / total:7.1%} {steps[kind] / relaxations[kind]:11.1f}")

    F = np.zeros((6, 2))
    sample = states[:: max(1, len(states) // 200)]
    repeat(fk, sample[0][0], d, sample[0][1], lp, F, 1)
    reps = 2000
    per_call = min(cpu(lambda: [repeat(fk, p, d, b, lp, F, reps) for p, b in sample])
                   for _ in range(repeats)) / (len(sample) * reps)
    go = protocol_runner(m, seed, count)
    go()
    per_trial_jam = min(cpu(go) for _ in range(repeats)) / count
    per_trial_all = min(cpu(lambda: trials(m, seed, count)) for _ in range(repeats)) / count
    per_step = per_trial_jam / (total / count)
    print(f"\nforce kernel: {per_call * 1e9:.0f} ns per call (states met along the protocol)")
    print(f"protocol: {per_step * 1e9:.0f} ns per FIRE step, of which kernel {per_call / per_step:.0%}, "
          f"FIRE bookkeeping and relaxation/cycle overhead {1 - per_call / per_step:.0%}")
    print(f"whole trial {per_trial_all * 1e3:.3f} ms = protocol {per_trial_jam * 1e3:.3f} ms "
          f"({per_trial_jam / per_trial_all:.0%}) + Python {1e3 * (per_trial_all - per_trial_jam):.3f} ms "
          f"({1 - per_trial_jam / per_trial_all:.0%}: random state, Packing, wrap, pressure)")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--base", default=BASE)
    ap.add_argument("--profile", action="store_true", help="where a trial goes, old and new")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old, new = load_base(args.base, tmp), current()
        compare(old, new, args.seed, args.trials, args.repeats)
        if args.profile:
            for label, m in (("old", old), ("new", new)):
                print(f"\n=== {label} ===", end="")
                profile(m, args.seed, min(args.trials, 300), args.repeats)
