"""Kernel loops specialised per (minimizer, law) pair and cached across
processes (framework/jit.py): the same packings as the uncached path, bit
for bit, and nothing compiled in a fresh process with a warm cache.  Also
the other speed work of issue 15 (docs/performance.md): the default
protocol still gives the packings of the code before it, and the opt-in
``compress_floor`` the same families."""
from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
from numba import njit

from framework import jit
from framework.interfaces import EnumerationTask
from framework.physics.packing import bidisperse_diameters, box_for_fraction, group_distinct, observe
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless, forces_all_pairs
from plugins.enumerators.jamming import Jamming, initial_state, jam
from plugins.minimizers.damped_md import DampedMD
from plugins.minimizers.fire import Fire

ROOT = Path(__file__).resolve().parents[1]

CASES = {  # name: (n, count, seed, law, minimizer)
    "frictionless_fire_n6": (6, 40, 2026, lambda: Frictionless(), lambda: Fire()),
    "frictionless_fire_n30": (30, 2, 3, lambda: Frictionless(), lambda: Fire()),
    "frictionless_damped_n6": (6, 5, 1, lambda: Frictionless(), lambda: DampedMD()),
    "cs_fire_n6_mu0.1": (6, 5, 4, lambda: CundallStrack({"mu": 0.1}), lambda: Fire()),
    "cs_damped_n6_mu1": (6, 3, 5, lambda: CundallStrack({"mu": 1.0}), lambda: DampedMD()),
    "cs_fire_n30_mu0.5": (30, 1, 6, lambda: CundallStrack({"mu": 0.5}), lambda: Fire()),
}

# digest() of each case computed with the code of commit 5ffb67c (before any
# of the caching and speed work of issue 15), on x86-64 with numba 0.68.1
HEAD_5FFB67C = {
    "frictionless_fire_n6": "f852174c3f948b248cdb0f0943d0f5599d64aa6c763b93586d01b82e661420e2",
    "frictionless_fire_n30": "20d4708dea87e3d38af165610ce762eb03f9578f52d6c110043eb7ec3d6059c8",
    "frictionless_damped_n6": "f92f962ebfd06e017d2c37c6e95afef8cc190c86e6eb3448bd9ad3c702737663",
    "cs_fire_n6_mu0.1": "a0b6af870ad7af66d8aea10ccacbd57cee8bb36f3acb02b767f1a3905ac64295",
    "cs_damped_n6_mu1": "a1bb3d22af6eab3dbc3be72971ae5531a5a093a9826ae83e73d22682241452ef",
    "cs_fire_n30_mu0.5": "dd2f2602bbfe293790b1f62523acb1db875e468342839b451d1d7412c9f9d693",
}


def packings(name):
    n, count, seed, law, minimizer = CASES[name]
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=law(), minimizer=minimizer(),
                           seed=seed, count=count)
    return list(Jamming().generate(task))


def digest(ps) -> str:
    """Positions, box, energy, angles and the protocol counters, as bytes."""
    h = hashlib.sha256()
    for p in ps:
        for a in (p.positions, p.box, np.float64(p.energy)) + (() if p.angles is None else (p.angles,)):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(json.dumps([p.meta["status"], p.meta["cycles"], p.meta["minimizer_steps"]]).encode())
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(CASES))
def test_cached_path_gives_the_packings_of_the_uncached_path_bit_for_bit(name, monkeypatch):
    cached = packings(name)
    monkeypatch.setenv("FAMILIES_JIT_CACHE", "0")  # jam(relax, kernel, ...) called from Python
    uncached = packings(name)
    assert digest(cached) == digest(uncached)
    assert [p.pressure for p in cached] == [p.pressure for p in uncached]


@pytest.mark.skipif(numba.__version__ != "0.68.1" or platform.machine() != "x86_64",
                    reason="reference digests recorded on x86-64 with numba 0.68.1")
@pytest.mark.parametrize("name", sorted(CASES))
def test_packings_are_those_of_the_code_before_issue_15(name):
    assert digest(packings(name)) == HEAD_5FFB67C[name]


def test_compress_floor_below_v_low_is_the_default_protocol():
    task = EnumerationTask(6, bidisperse_diameters(6), Frictionless(), Fire(), seed=9, count=10)
    assert digest(Jamming({"compress_floor": 1e-17}).generate(task)) == digest(Jamming().generate(task))


def test_compress_floor_ends_almost_every_seed_in_the_family_of_the_default_protocol():
    """1e-7 changes the path before the first decompression only: every
    trial still jams in the window, and on the same seeds the packings are
    the same families (5000 trials: 99.8% of seeds, docs/performance.md;
    here 200, and at most 2% may differ)."""
    task = EnumerationTask(6, bidisperse_diameters(6), Frictionless(), Fire(), seed=2026, count=200)
    default, floored = list(Jamming().generate(task)), list(Jamming({"compress_floor": 1e-7}).generate(task))
    assert all(p.meta["status"] == "jammed" and 1e-16 < p.energy / 6 < 2e-16 for p in floored)
    assert sum(p.meta["minimizer_steps"] for p in floored) < 0.85 * sum(p.meta["minimizer_steps"] for p in default)
    obs = [observe(p, 3)[1] for p in default + floored]
    labels = group_distinct(np.array([o.phi for o in obs]), [o.spectrum for o in obs],
                            np.array([o.n_prime for o in obs]))
    assert np.mean(labels[:200] == labels[200:]) >= 0.98


def test_bind_gives_a_cached_dispatcher_for_the_shipped_kernels():
    d = bidisperse_diameters(6)
    fk, _ = Frictionless().force_kernel(6, box_for_fraction(d, 0.95), d)
    relax, _ = Fire().kernel(Frictionless())
    run = jit.bind(jam, relax, fk)
    assert jit.is_cached(run) and run is jit.bind(jam, relax, fk)
    source = Path(run.py_func.__code__.co_filename)
    assert source.parent == jit.cache_dir() and source.exists()


@njit(cache=True)
def doubled_springs(pos, diam, box, lp, F):
    """A third-party kernel (importable by name): springs twice as stiff."""
    e = forces_all_pairs(pos, diam, box, lp, F)
    F *= 2.0
    return 2.0 * e


def third_party_trial(kernel, bound: bool):
    d = bidisperse_diameters(6)
    pos, box = initial_state(6, d, 0.6, np.random.default_rng(11))
    relax, mp = Fire().kernel(Frictionless())
    args = (pos, d, box, np.zeros(0), mp, 1e-16, 2e-16, 1e-3, 1e-15, 100_000)
    out = jit.bind(jam, relax, kernel)(*args) if bound else jam(relax, kernel, *args)
    return out, pos.tobytes(), box.tobytes()


def test_a_third_party_kernel_is_bound_and_gives_the_uncached_result():
    assert jit.is_cached(jit.bind(jam, Fire().kernel(Frictionless())[0], doubled_springs))
    bound = third_party_trial(doubled_springs, True)
    assert bound == third_party_trial(doubled_springs, False)
    assert bound[0][0] == 0  # jammed


def test_a_kernel_that_cannot_be_imported_falls_back_to_the_uncached_path():
    @njit
    def local_springs(pos, diam, box, lp, F):
        return forces_all_pairs(pos, diam, box, lp, F)

    relax = Fire().kernel(Frictionless())[0]
    assert not jit.is_cached(jit.bind(jam, relax, local_springs))
    assert third_party_trial(local_springs, True) == third_party_trial(forces_all_pairs, False)


@njit
def _keeps_the_kernel(kernel, pos):
    k = kernel  # a use other than a call: left to the uncached path
    return k(pos)


def test_a_template_that_uses_a_bound_function_other_than_by_calling_it_is_not_rewritten():
    assert not jit.is_cached(jit.bind(_keeps_the_kernel, forces_all_pairs))


FRESH = textwrap.dedent("""
    import json
    from framework.interfaces import EnumerationTask
    from framework.physics.packing import bidisperse_diameters
    from plugins.contact_laws.cundall_strack import CundallStrack
    from plugins.contact_laws.frictionless import Frictionless
    from plugins.enumerators.jamming import Jamming, jam, jam_frictional
    from plugins.minimizers.fire import Fire, fire_relax, fire_relax_rot
    from framework import jit

    out = {}
    for law in (Frictionless(), CundallStrack({"mu": 0.1})):
        task = EnumerationTask(6, bidisperse_diameters(6), law, Fire(), seed=1, count=2)
        assert all(p.meta["status"] == "jammed" for p in Jamming().generate(task))
    bound = [f for f in jit._BOUND.values() if jit.is_cached(f)]
    out["templates_compiled"] = sum(len(f.signatures) for f in (jam, jam_frictional, fire_relax, fire_relax_rot))
    out["bound"] = len(bound)
    out["misses"] = sum(sum(f.stats.cache_misses.values()) for f in bound)
    out["hits"] = sum(sum(f.stats.cache_hits.values()) for f in bound)
    print(json.dumps(out))
""")


def run_fresh(env):
    res = subprocess.run([sys.executable, "-c", FRESH], cwd=ROOT, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.splitlines()[-1])


def test_a_fresh_process_with_a_warm_cache_compiles_no_kernel_loop():
    """The first process fills the cache (or finds it filled); the second
    loads jam/jam_frictional specialised for FIRE and both laws from it and
    never compiles a template (the numba dispatchers' own counters)."""
    env = dict(os.environ)
    env.pop("FAMILIES_JIT_CACHE", None)
    run_fresh(env)
    warm = run_fresh(env)
    assert warm["templates_compiled"] == 0
    assert warm["misses"] == 0
    assert warm["hits"] >= 2  # jam and jam_frictional; what they call is inside their libraries


@pytest.mark.slow
def test_processes_racing_on_an_empty_cache_agree(tmp_path):
    """Two processes generate the same modules at once into an empty folder;
    a third then finds everything cached."""
    env = dict(os.environ, FAMILIES_JIT_DIR=str(tmp_path / "jit"), NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    env.pop("FAMILIES_JIT_CACHE", None)
    procs = [subprocess.Popen([sys.executable, "-c", FRESH], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:
        _, err = p.communicate()
        assert p.returncode == 0, err
    assert not list((tmp_path / "jit").glob("*.tmp"))
    warm = run_fresh(env)
    assert warm["templates_compiled"] == 0 and warm["misses"] == 0


def test_threads_binding_the_same_loop_at_once_get_one_dispatcher(monkeypatch):
    """bind from several threads of one process (a pipeline's stages side by
    side on an executor of threads): without the lock one thread could take
    the generated module from sys.modules before it had run (seen as
    AttributeError: module ... has no attribute 'jam_floor')."""
    import threading

    relax = Fire().kernel(Frictionless())[0]
    key = (jam, relax, doubled_springs)
    first = jit.bind(*key)
    for _ in range(5):
        monkeypatch.delitem(jit._BOUND, key)
        name = first.py_func.__module__
        monkeypatch.delitem(sys.modules, name)        # the next bind runs _load again
        barrier, out, errors = threading.Barrier(8), [], []

        def race():
            barrier.wait()
            try:
                out.append(jit.bind(*key))
            except BaseException as exc:      # reported below
                errors.append(exc)

        threads = [threading.Thread(target=race) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert errors == [] and len(out) == 8 and all(f is out[0] for f in out) and jit.is_cached(out[0])
        first = out[0]
