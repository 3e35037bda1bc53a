"""Frictional packings at jamming onset (Cundall–Strack + jamming enumerator)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from framework.interfaces import EnumerationTask
from framework.physics.packing import bidisperse_diameters, observe
from framework.store import packing_row, row_packing
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless
from plugins.enumerators.jamming import Jamming
from plugins.minimizers.damped_md import DampedMD
from plugins.minimizers.fire import Fire
from test_cundall_strack import net_force_torque, within_coulomb


def packings(n, mu, count, seed=1, minimizer=None, **law):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu, **law}),
                           minimizer=minimizer or Fire(), seed=seed, count=count)
    return list(Jamming().generate(task))


def check_packing(p, law):
    """Jammed, V/N (normal + tangential springs) in the window, force and
    torque balance to the minimizer's tolerance ftol sqrt(2V/N) = 1e-5 * ~1.4e-8,
    Coulomb bound on every stored contact."""
    n = p.n
    assert p.meta["status"] == "jammed"
    lo, hi = p.meta["window"]
    assert lo < p.energy / n < hi
    assert law.energy(p) == pytest.approx(p.energy, rel=1e-6)   # recomputed from wrapped positions
    cf = p.contact_forces
    assert set(cf) == {"pairs", "shifts", "distances", "f_n", "f_t", "sliding"}
    assert within_coulomb(cf, law.params.mu)
    residual = np.abs(net_force_torque(p, cf)).max()
    assert residual <= 1.0001e-5 * math.sqrt(2 * p.energy / n) + 1e-15
    assert p.angles.shape == (n,) and set(p.history) == {"pairs", "shifts", "u_t"}
    return cf


def test_mu_zero_gives_the_frictionless_packings():
    ours = packings(10, 0.0, 3, seed=4)
    task = EnumerationTask(n=10, diameters=bidisperse_diameters(10), law=Frictionless(), minimizer=Fire(),
                           seed=4, count=3)
    ref = list(Jamming().generate(task))
    for a, b in zip(ours, ref):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.box, b.box)
        assert a.mu == 0.0 and a.angles is None and a.history is None


@pytest.mark.parametrize("kt_ratio", [2.0 / 7.0, 1.0])
def test_frictional_packings_are_jammed_and_balanced(kt_ratio):
    law = CundallStrack({"mu": 0.1, "kt_ratio": kt_ratio})
    ps = packings(30, 0.1, 4, kt_ratio=kt_ratio)
    sliding = 0
    for p in ps:
        cf = check_packing(p, law)
        sliding += int(cf["sliding"].sum())
        # sliding flags agree with the definition
        np.testing.assert_array_equal(cf["sliding"], np.abs(cf["f_t"]) >= 0.1 * cf["f_n"] * (1 - 1e-4))
        assert p.pressure > 0 and p.mu == 0.1
    if kt_ratio < 1.0:
        assert sliding > 0   # the default law leaves sliding contacts at mu = 0.1


def frictional_packings(n, mu, count, seed, enumerator):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}),
                           minimizer=Fire(), seed=seed, count=count)
    return list(enumerator.generate(task))


def test_frictional_compress_floor_at_or_below_v_low_is_the_default_protocol():
    # a floor at v_low stops every relaxation where the protocol stops it anyway
    ref = frictional_packings(12, 0.1, 3, 5, Jamming())
    for floor in (1e-16, 1e-17):
        for a, b in zip(frictional_packings(12, 0.1, 3, 5, Jamming({"compress_floor": floor})), ref):
            np.testing.assert_array_equal(a.positions, b.positions)
            np.testing.assert_array_equal(a.angles, b.angles)
            np.testing.assert_array_equal(a.history["u_t"], b.history["u_t"])
            assert a.meta["minimizer_steps"] == b.meta["minimizer_steps"]


@pytest.mark.parametrize("mu", [1e-3, 1.0])
def test_frictional_compress_floor_takes_fewer_steps_and_accepts_only_jammed_balanced_states(mu):
    law = CundallStrack({"mu": mu})
    ref = frictional_packings(30, mu, 4, 9, Jamming())
    fast = frictional_packings(30, mu, 4, 9, Jamming({"compress_floor": 1e-9}))
    for p in fast:
        check_packing(p, law)      # the accepted state is converged and in the window, as without the floor
    # the compression phase stops each relaxation at V/N < 1e-9 instead of 1e-16
    assert sum(p.meta["minimizer_steps"] for p in fast) < sum(p.meta["minimizer_steps"] for p in ref)


def _trial(n, mu, seed, index, params):
    """Trial ``index`` of a task with ``seed`` (the generator's seed sequence), alone."""
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}),
                           minimizer=Fire(), seed=seed, count=index + 1)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(index + 1)[index])
    return Jamming(params).jam_one(task, rng)


def test_regrowth_by_two_can_cycle_forever_and_by_two_and_a_half_does_not():
    # N = 30, mu = 1.47, trial 107 of seed 777 (found by benchmarks/profile_frictional.py's
    # seeds; docs/performance.md, 'The regrowth lattice'): with the step doubling after 8
    # compressions it creeps in a limit cycle (3.8e-9 x 8, 7.6e-9 x 8, 1.5e-8 lands at
    # V/N = 2.56e-16 > v_high, the half step back drains below v_low, ...) that took
    # 66,031 relaxations; 3,000 are not enough. Growing by 2.5 leaves the dyadic lattice
    # and ends in 621 relaxations (measured) in the window, converged and balanced.
    # The assertion is on relaxation counts, which do not depend on the machine.
    floor = {"compress_floor": 1e-7, "max_cycles": 3000}
    stuck = _trial(30, 1.47, 777, 107, floor)
    assert stuck.meta["status"] == "max_cycles"
    free = _trial(30, 1.47, 777, 107, {**floor, "regrow_factor": 2.5})
    assert free.meta["status"] == "jammed" and free.meta["cycles"] < 1000
    check_packing(free, CundallStrack({"mu": 1.47}))


def test_regrow_factor_two_is_the_default_protocol_bit_for_bit():
    ref = frictional_packings(12, 0.5, 3, 5, Jamming())
    for a, b in zip(frictional_packings(12, 0.5, 3, 5, Jamming({"regrow_factor": 2.0, "regrow": 8})), ref):
        np.testing.assert_array_equal(a.positions, b.positions)
        assert a.meta["minimizer_steps"] == b.meta["minimizer_steps"]


def test_damped_md_makes_a_jammed_frictional_packing():
    law = CundallStrack({"mu": 0.5})
    (p,) = packings(10, 0.5, 1, seed=2, minimizer=DampedMD())
    check_packing(p, law)


@pytest.mark.parametrize("mu", [1e-8, 1e8])
def test_extreme_friction_coefficients(mu):
    law = CundallStrack({"mu": mu})
    for p in packings(10, mu, 2, seed=6):
        check_packing(p, law)


def test_mu_inf_never_slides():
    law = CundallStrack({"mu": math.inf})
    for p in packings(30, math.inf, 3, seed=3):
        cf = check_packing(p, law)
        assert not cf["sliding"].any() and p.mu == math.inf


def test_history_survives_store_and_reload_and_continues():
    law = CundallStrack({"mu": 0.1})
    (p,) = packings(30, 0.1, 1, seed=5)
    net, obs = observe(p, law.min_contacts)
    q = row_packing(packing_row(p, net, obs, experiment_id=1, unit_id=1, trial=0))
    for k in p.history:
        np.testing.assert_array_equal(q.history[k], p.history[k])
        assert q.history[k].dtype == p.history[k].dtype
    for k in p.contact_forces:
        np.testing.assert_array_equal(q.contact_forces[k], p.contact_forces[k])
    np.testing.assert_array_equal(q.angles, p.angles)
    assert q.mu == p.mu
    # the reloaded state is the relaxed one: the minimizer has nothing to do
    r = Fire().relax(law, q)
    assert r.status == "converged" and r.steps == 0
    assert r.energy == pytest.approx(p.energy, rel=1e-6)


def test_mean_z_decreases_with_mu():
    """<z> over non-rattlers: near isostatic 2(2N'-1)/N' at mu -> 0, about 3
    at large mu, decreasing in between (N = 30, 6 packings per mu;
    tolerances wide enough for that sample)."""
    zs, iso = [], []
    for mu in (1e-4, 0.1, 10.0):
        obs = [observe(p, 2)[1] for p in packings(30, mu, 6, seed=8)]
        zs.append(np.mean([o.z for o in obs]))
        iso.append(np.mean([2 * (2 * o.n_prime - 1) / o.n_prime for o in obs]))
    assert abs(zs[0] - iso[0]) < 0.1
    assert zs[0] > zs[1] + 0.1 > zs[2] + 0.2
    assert abs(zs[2] - 3.0) < 0.25
