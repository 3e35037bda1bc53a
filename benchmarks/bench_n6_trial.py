"""Seconds per N = 6 frictionless trial: the code before issue 15 (the
baseline, loaded from git) against the current code, in one process, on
the same seeds; where a trial's time goes (``--profile``); and the
protocol option ``compress_floor`` against the default protocol
(``--compress-floor``).

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_n6_trial.py \\
        [--trials 500] [--repeats 5] [--base 5ffb67c] [--contacts-base 81e9fec] [--profile] \\
        [--compress-floor 1e-7 [--dist-trials 5000]]

The baseline is ``plugins/enumerators/jamming.py``, ``plugins/minimizers/fire.py``
and ``plugins/contact_laws/frictionless.py`` as they were at ``--base``
(``git show``), imported as separate modules, with the law's
``find_contacts`` (its pressure) from ``framework/physics/packing.py`` at
``--contacts-base`` (81e9fec, the numpy form). Everything else (framework,
numpy) is shared. Both sides run ``Jamming().generate`` over the same task
(the protocol of experiments/n6_frictionless.yaml: FIRE, V/N window 1e-16 to
2e-16, dphi 1e-3 from phi 0.6). The script checks that the packings are the
same bit for bit (positions, box, energy, cycles, FIRE steps) before it
times anything.

``--compress-floor F``: the current code with ``compress_floor = F``
against the baseline (timed as above), and the distributions of the default
protocol against it over ``--dist-trials`` trials of the same seeds: N_s,
every family's count with the difference in units of its statistical error,
a chi-square test of the two count vectors, and per seed whether both end in
the same family, at the same phi_J, with the same positions bit for bit.
Families are grouped over both runs together with the tolerances of
experiments/n6_frictionless.yaml.

Timing: CPU seconds (``time.process_time``). The ``--trials`` trials run
in chunks of 50 (chunk i seeded with ``--seed`` + i); each chunk runs
``--repeats`` times, old and new alternately, and its minimum counts. The
machine is shared: short runs and the minimum find the moments least
disturbed by other work, and CPU time leaves out the time other processes
hold the core. Compilation is paid before timing. Rows: a whole trial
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
from framework.physics.packing import bidisperse_diameters, box_for_fraction  # noqa: E402

BASE = "5ffb67c"  # the last commit before the caching and speed work of issue 15
CONTACTS_BASE = "81e9fec"  # the last commit with find_contacts in numpy (the pressure of a trial)
FILES = {"jamming": "plugins/enumerators/jamming.py", "fire": "plugins/minimizers/fire.py",
         "frictionless": "plugins/contact_laws/frictionless.py"}
BLOCK = 50  # trials per timed chunk: short runs, so that the minimum finds quiet moments
PROTOCOL = dict(v_low=1e-16, v_high=2e-16, dphi0=1e-3, dphi_min=1e-15, max_cycles=100_000)


def _load(rev: str, path: str, folder: str, name: str):
    src = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    file = Path(folder) / f"_n6_base_{name}.py"
    file.write_text(src)
    spec = importlib.util.spec_from_file_location(file.stem, file)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[file.stem] = mod
    spec.loader.exec_module(mod)
    return mod


def load_base(rev: str, folder: str, contacts_rev: str | None = CONTACTS_BASE) -> dict:
    """The baseline modules of ``rev``, imported under private names; the
    baseline's law computes its contacts (the pressure of every trial) with
    ``find_contacts`` of ``framework/physics/packing.py`` at ``contacts_rev``
    (the numpy form before it became a numba loop; None: the current one)."""
    import framework.physics.packing
    # the baseline predates framework/physics/: its `framework.packing` is today's module
    sys.modules.setdefault("framework.packing", framework.physics.packing)
    mods = {name: _load(rev, path, folder, name) for name, path in FILES.items()}
    if contacts_rev is not None:
        mods["frictionless"].find_contacts = _load(contacts_rev, "framework/physics/packing.py", folder,
                                                   "packing").find_contacts
    return mods


def current() -> dict:
    import plugins.contact_laws.frictionless as frictionless
    import plugins.enumerators.jamming as jamming
    import plugins.minimizers.fire as fire

    return {"jamming": jamming, "fire": fire, "frictionless": frictionless}


def task(m: dict, seed: int, trials: int) -> EnumerationTask:
    return EnumerationTask(6, bidisperse_diameters(6), m["frictionless"].Frictionless(), m["fire"].Fire(),
                           seed=seed, count=trials)


def trials(m: dict, seed: int, count: int, params: dict | None = None) -> list:
    return list(m["jamming"].Jamming(params or {}).generate(task(m, seed, count)))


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


def timed(fns: dict, chunks: list, repeats: int) -> dict:
    """CPU seconds of each ``fns[k](chunk)`` summed over the chunks, each
    chunk's time the minimum of ``repeats`` runs, the functions alternating."""
    total = dict.fromkeys(fns, 0.0)
    for c in chunks:
        for f in fns.values():
            f(c)  # compile / load and warm up outside the timing
        best = dict.fromkeys(fns, float("inf"))
        for _ in range(repeats):
            for k, f in fns.items():
                best[k] = min(best[k], cpu(lambda: f(c)))
        for k in fns:
            total[k] += best[k]
    return total


def chunked(seed: int, count: int) -> list:
    """``count`` trials as chunks of BLOCK trials, chunk i seeded with seed + i."""
    return [seed + i for i in range(max(1, count // BLOCK))]


def compare(old: dict, new: dict, seed: int, count: int, repeats: int, params: dict | None = None) -> None:
    chunks = chunked(seed, count)
    a = [p for c in chunks for p in trials(old, c, BLOCK)]
    b = [p for c in chunks for p in trials(new, c, BLOCK, params)]
    same = digest(a) == digest(b)
    print(f"same packings bit for bit (positions, box, energy, pressure, cycles, steps; {len(a)} trials, "
          f"seeds {chunks[0]}..{chunks[-1]}): {same}")
    if not same and not params:
        raise SystemExit("the packings differ: no timing")
    fns = {"old whole": lambda c: trials(old, c, BLOCK), "new whole": lambda c: trials(new, c, BLOCK, params)}
    if not params:
        runners = {(side, c): protocol_runner(m, c, BLOCK) for side, m in (("old", old), ("new", new))
                   for c in chunks}
        fns["old protocol"] = lambda c: runners[("old", c)]()
        fns["new protocol"] = lambda c: runners[("new", c)]()
    t = timed(fns, chunks, repeats)
    n = len(a)
    print(f"\nCPU ms per trial ({len(chunks)} chunks of {BLOCK} trials, each the min of {repeats} runs, "
          f"old and new{' ' + str(params) if params else ''} alternately)")
    print(f"{'':<32} {'old ms':>8} {'new ms':>8} {'old/new':>8}")
    for label, key in (("whole trial (Jamming.generate)", "whole"), ("protocol alone (numba jam)", "protocol")):
        if f"old {key}" in t:
            o, w = t[f"old {key}"] / n * 1e3, t[f"new {key}"] / n * 1e3
            print(f"{label:<32} {o:8.3f} {w:8.3f} {o / w:8.2f}")


def outcomes(m: dict, seed: int, count: int) -> tuple:
    """Relaxations and FIRE steps per trial by outcome (the protocol of jam,
    run from Python one relaxation at a time: the same decisions), and the
    states met along the way."""
    from collections import Counter

    jamming = m["jamming"]
    d = bidisperse_diameters(6)
    law, fire = m["frictionless"].Frictionless(), m["fire"].Fire()
    fk, lp = law.force_kernel(6, box_for_fraction(d, 0.95), d)
    relax, mp = fire.kernel(law)
    relaxations, steps, states = Counter(), Counter(), []
    for ss in np.random.SeedSequence(seed).spawn(count):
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
    return relaxations, steps, states


def profile(old: dict, new: dict, seed: int, count: int, repeats: int) -> None:
    """Where a trial goes: relaxations and FIRE steps by outcome (the same for
    both sides), then, old and new alternately, the force kernel's
    nanoseconds per call, the protocol's per FIRE step and the Python part."""
    from bench_jamming import _repeat as repeat  # kernel(...) called reps times in a numba loop

    relaxations, steps, states = outcomes(new, seed, count)
    assert (relaxations, steps) == outcomes(old, seed, count)[:2]
    total = sum(steps.values())
    print(f"\nprofile of {count} trials (seed {seed}, the same for old and new): "
          f"{sum(relaxations.values()) / count:.1f} relaxations and {total / count:.0f} FIRE steps per trial")
    print(f"{'relaxation outcome':<36} {'per trial':>10} {'steps/trial':>12} {'share':>7} {'steps each':>11}")
    for kind in sorted(relaxations, key=lambda k: -steps[k]):
        print(f"{kind:<36} {relaxations[kind] / count:10.1f} {steps[kind] / count:12.0f} "
              f"{steps[kind] / total:7.1%} {steps[kind] / relaxations[kind]:11.1f}")
    d, F, reps = bidisperse_diameters(6), np.zeros((6, 2)), 2000
    sample = states[:: max(1, len(states) // 200)]
    chunks = chunked(seed, count)
    kreps = max(1, reps // len(chunks))
    fns, calls = {}, len(chunks) * len(sample) * kreps
    for side, m in (("old", old), ("new", new)):
        fk, lp = m["frictionless"].Frictionless().force_kernel(6, box_for_fraction(d, 0.95), d)
        runners = {c: protocol_runner(m, c, BLOCK) for c in chunks}
        fns[f"{side} kernel"] = lambda c, fk=fk, lp=lp: [repeat(fk, p, d, b, lp, F, kreps)
                                                           for p, b in sample]
        fns[f"{side} protocol"] = lambda c, r=runners: r[c]()
        fns[f"{side} whole"] = lambda c, m=m: trials(m, c, BLOCK)
    t = timed(fns, chunks, repeats)
    n = len(chunks) * BLOCK
    steps_per_trial = np.mean([sum(p.meta["minimizer_steps"] for p in trials(new, c, BLOCK)) / BLOCK
                               for c in chunks])
    print(f"\n(timed on {n} trials, seeds {chunks[0]}..{chunks[-1]}: {steps_per_trial:.0f} FIRE steps per trial; "
          f"the kernel on {len(sample)} states met above; min of {repeats} runs per chunk, alternately)")
    print(f"{'':<56} {'old':>8} {'new':>8} {'old/new':>8}")
    rows = {}
    for side in ("old", "new"):
        kernel = t[f"{side} kernel"] / calls
        step = t[f"{side} protocol"] / n / steps_per_trial
        whole = t[f"{side} whole"] / n
        rows[side] = {"force kernel, ns per call": kernel * 1e9, "protocol, ns per FIRE step": step * 1e9,
                      "  of which the force kernel, ns": kernel * 1e9,
                      "  FIRE bookkeeping, relaxation and cycle overhead, ns": (step - kernel) * 1e9,
                      "protocol, ms per trial": step * steps_per_trial * 1e3,
                      "Python (state, Packing, wrap, pressure), ms per trial":
                          (whole - step * steps_per_trial) * 1e3,
                      "whole trial, ms": whole * 1e3}
    for key in rows["old"]:
        o, w = rows["old"][key], rows["new"][key]
        print(f"{key:<56} {o:8.3f} {w:8.3f} {o / w:8.2f}")


def distributions(m: dict, seed: int, count: int, floor: float) -> None:
    """The default protocol against ``compress_floor = floor`` on the same seeds."""
    from scipy.stats import chi2_contingency

    from framework.physics.packing import group_distinct, observe

    runs = {"default": trials(m, seed, count), f"compress_floor {floor:g}": trials(m, seed, count,
                                                                                 {"compress_floor": floor})}
    obs = {k: [observe(p, 3)[1] for p in ps] for k, ps in runs.items()}
    every = [o for k in obs for o in obs[k]]
    labels = group_distinct(np.array([o.phi for o in every]), [o.spectrum for o in every],
                            np.array([o.n_prime for o in every]), phi_tol=1e-6, spectrum_tol=1e-5)
    lab = dict(zip(obs, (labels[:count], labels[count:])))
    names = list(runs)
    print(f"\n{count} trials, seed {seed}: {names[0]} against {names[1]} (families grouped over both)")
    steps = {k: np.mean([p.meta["minimizer_steps"] for p in ps]) for k, ps in runs.items()}
    for k in names:
        jammed = np.mean([p.meta["status"] == "jammed" for p in runs[k]])
        print(f"  {k:<22} N_s = {len(np.unique(lab[k]))}, jammed {jammed:.4f}, "
              f"FIRE steps per trial {steps[k]:.0f}, <phi_J> = {np.mean([o.phi for o in obs[k]]):.6f}")
    print(f"  FIRE steps: {steps[names[1]] / steps[names[0]]:.3f} of the default")
    k = int(labels.max()) + 1
    counts = np.array([np.bincount(lab[n], minlength=k) for n in names])
    print(f"  {'family':>6} {'phi_J':>9} {names[0]:>9} {names[1]:>22} {'diff/sigma':>11}")
    first = {int(x): i for i, x in reversed(list(enumerate(labels)))}
    for f in np.argsort(-counts.sum(axis=0)):
        a, b = counts[:, f]
        sigma = np.sqrt(a + b) if a + b else 1.0  # the difference of two Poisson counts
        print(f"  {f:>6} {every[first[int(f)]].phi:9.6f} {a:>9} {b:>22} {(b - a) / sigma:>11.2f}")
    chi2, pval, dof, _ = chi2_contingency(counts[:, counts.sum(axis=0) > 0])
    print(f"  chi-square of the two count vectors: {chi2:.1f} on {dof} degrees of freedom, p = {pval:.3f}")
    same_family = np.mean(lab[names[0]] == lab[names[1]])
    dphi = np.abs(np.array([o.phi for o in obs[names[0]]]) - np.array([o.phi for o in obs[names[1]]]))
    same_bits = np.mean([p.positions.tobytes() == q.positions.tobytes() for p, q in zip(*runs.values())])
    print(f"  same seed: same family {same_family:.4f}, |d phi_J| < 1e-9 {np.mean(dphi < 1e-9):.4f}, "
          f"same positions bit for bit {same_bits:.4f}")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--base", default=BASE)
    ap.add_argument("--contacts-base", default=CONTACTS_BASE,
                    help="the baseline's find_contacts from framework/physics/packing.py at this revision "
                         "('current': today's)")
    ap.add_argument("--profile", action="store_true", help="where a trial goes, old and new")
    ap.add_argument("--compress-floor", type=float, help="time and check the protocol option compress_floor")
    ap.add_argument("--dist-trials", type=int, default=5000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = load_base(args.base, tmp, None if args.contacts_base == 'current' else args.contacts_base)
        new = current()
        compare(old, new, args.seed, args.trials, args.repeats)
        if args.compress_floor:
            compare(old, new, args.seed, args.trials, args.repeats, {"compress_floor": args.compress_floor})
            distributions(new, args.seed, args.dist_trials, args.compress_floor)
        if args.profile:
            profile(old, new, args.seed, args.trials, args.repeats)
