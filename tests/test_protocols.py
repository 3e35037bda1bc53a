"""Compression protocols (plugins/enumerators/protocols.py) and their
dynamics (plugins/enumerators/compression_dynamics.py).

Tolerances are stated where they are used; none depends on wall-clock time.
"""
from __future__ import annotations

import math
import multiprocessing

import numpy as np
import pytest
from pydantic import ValidationError

from framework.interfaces import EnumerationTask
from framework.jit import bind
from framework.physics.packing import Packing, bidisperse_diameters, box_for_fraction, observe
from framework.plugins import default_registry
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless
from plugins.enumerators.compression_dynamics import (DT, GAMMA, MAX_STEPS, PHI_STOP_MAX, RATE, T_BATH, INTERVAL,
                                                      dynamics, dynamics_rot, moment_of_inertia, volume_fraction)
from plugins.enumerators.jamming import Jamming
from plugins.enumerators.protocols import CompressionRate, ThermalCompression
from plugins.minimizers.fire import Fire
from test_cundall_strack import dense_state
from test_frictional_jamming import check_packing


def generate(enumerator, n, mu, count, seed=1):
    law = CundallStrack({"mu": mu}) if mu > 0 else Frictionless()
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=law, minimizer=Fire(), seed=seed,
                           count=count)
    return list(enumerator.generate(task))


FAST = {"rate": 1e-2}
THERMAL = {"rate": 1e-2, "temperature": 1e-5}


def dyn_params(dt=0.1, gamma=0.0, temperature=0.0, rate=0.0, steps=1, phi_max=0.99):
    dp = np.zeros(6)
    dp[DT], dp[GAMMA], dp[T_BATH], dp[RATE], dp[PHI_STOP_MAX], dp[MAX_STEPS] = (dt, gamma, temperature, rate,
                                                                                  phi_max, steps)
    return dp


# -- plugins and parameters ----------------------------------------------------
def test_protocols_are_registered_enumerators():
    reg = default_registry()
    assert reg.get("enumerator", "compression_rate") is CompressionRate
    assert reg.get("enumerator", "thermal_compression") is ThermalCompression


@pytest.mark.parametrize("cls, params, field", [
    (CompressionRate, {"rate": 0.0}, "rate"),
    (CompressionRate, {"rate": 1.0}, "rate"),
    (CompressionRate, {"damping": -1.0}, "damping"),
    (CompressionRate, {"temperature": 1e-6}, "temperature"),      # no thermostat in this protocol
    (CompressionRate, {"phi_start": 0.8, "phi_max": 0.7}, "phi_max"),
    (ThermalCompression, {"temperature": 0.0}, "temperature"),
    (ThermalCompression, {"damping": 0.0}, "damping"),            # a thermostat needs friction
])
def test_bad_parameters_name_the_field(cls, params, field):
    with pytest.raises(ValidationError) as exc:
        cls(params)
    assert field in str(exc.value)


# -- the integrator ------------------------------------------------------------
def test_undamped_dynamics_conserves_energy_with_rotations():
    """gamma = 0, T = 0, fixed cell: BAOAB is velocity Verlet.  mu = inf and
    contacts that never open make E = K + K_rot + V conserved; drift below
    2e-4 of the kinetic energy with dt = 0.01, the bound of
    tests/test_cundall_strack.py for damped_md's Verlet (error O(dt^2))."""
    pos, vel, d, box = dense_state(phi=0.95, v_rms=0.001)
    n = len(d)
    law = CundallStrack({"mu": math.inf})
    fk, lp = law.force_kernel(n, box, d)
    run = bind(dynamics_rot, fk)
    state = law.new_state(n)
    theta, omega, T, F = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, 2))
    inertia = moment_of_inertia(d, 2)
    v = fk(pos, vel, omega, np.zeros((n, 2)), np.zeros(n), d, box, lp, state, F, T)
    e0 = v + 0.5 * np.sum(vel ** 2)
    k0 = 0.5 * np.sum(vel ** 2)
    rng = np.random.default_rng(0)
    worst, spun = 0.0, 0.0
    for _ in range(40):
        code, v, kin, steps, phi = run(pos, vel, theta, omega, d, box, lp, state, F, T, inertia,
                                       dyn_params(dt=0.01, steps=100), rng)
        assert code == INTERVAL and steps == 100
        assert kin == pytest.approx(0.5 * np.sum(vel ** 2) + 0.5 * np.sum(inertia * omega ** 2), rel=1e-12)
        worst = max(worst, abs(v + kin - e0))
        spun = max(spun, np.abs(omega).max())
    assert spun > 0.0                                  # rotations take part
    assert worst < 2e-4 * k0


def test_undamped_frictionless_dynamics_conserves_energy():
    """The translation-only integrator: same bound, contacts may open and
    close (the frictionless energy is conservative either way)."""
    pos, vel, d, box = dense_state(phi=0.9, v_rms=0.002)
    law = Frictionless()
    fk, lp = law.force_kernel(len(d), box, d)
    run = bind(dynamics, fk)
    F = np.zeros_like(pos)
    e0 = fk(pos, d, box, lp, F) + 0.5 * np.sum(vel ** 2)
    k0 = 0.5 * np.sum(vel ** 2)
    worst = 0.0
    for _ in range(40):
        _, v, kin, _, _ = run(pos, vel, d, box, lp, F, dyn_params(dt=0.01, steps=100), np.random.default_rng(0))
        worst = max(worst, abs(v + kin - e0))
    assert worst < 2e-4 * k0


def test_the_cell_follows_the_compression_rate():
    """phi(t) = phi_start + rate t, exactly up to round-off (the side is set
    from the starting side each step), and positions scale with the cell:
    disks on a lattice that never touch (spacing 2.7 at phi = 0.1, 2.2 at
    0.15, diameters <= 1.4) keep their fractional coordinates to the
    round-off of 500 multiplications (< 1e-12)."""
    d = bidisperse_diameters(12)
    box = box_for_fraction(d, 0.1)
    pos = np.array([((i + 0.5) / 4, (j + 0.5) / 3) for i in range(4) for j in range(3)]) * box
    law = Frictionless()
    fk, lp = law.force_kernel(12, box, d)
    frac = pos / box
    phi0 = volume_fraction(d, box)
    _, v, _, steps, phi = bind(dynamics, fk)(pos, np.zeros_like(pos), d, box, lp, np.zeros_like(pos),
                                            dyn_params(rate=1e-3, steps=500, gamma=1.0), np.random.default_rng(0))
    assert steps == 500 and v == 0.0
    assert phi == pytest.approx(phi0 + 1e-3 * 0.1 * 500, rel=1e-12)
    assert volume_fraction(d, box) == pytest.approx(phi, rel=1e-12)
    np.testing.assert_allclose(pos / box, frac, rtol=0, atol=1e-12)


def test_volume_fraction_in_two_and_three_dimensions():
    d = np.array([1.0, 1.4])
    assert volume_fraction(d, np.array([3.0, 3.0])) == pytest.approx(math.pi * (1 + 1.96) / 4 / 9)
    assert volume_fraction(d, np.array([3.0, 3.0, 3.0])) == pytest.approx(math.pi * (1 + 1.4 ** 3) / 6 / 27)


def test_the_thermostat_gives_equipartition():
    """Langevin bath at T = 1e-4, gamma = 0.5, dt = 0.05 on 30 frictionless
    disks at phi = 0.5 (contacts take part) and on a dilute frictional gas
    at phi = 0.05 (rotations, few contacts): <v_k^2> = T per translational
    and <I w^2> = T per rotational degree of freedom.  Samples every 10
    steps over t = 4000 after t = 100 of equilibration: the integrated
    autocorrelation time of v^2 is 1 / (2 gamma) = 1, so each degree of
    freedom gives t gamma = 2000 independent samples of variance 2 T^2:
    relative standard error sqrt(2 / (2000 f)) = 0.58% (f = 60 translations),
    0.82% (f = 30 rotations).  Held to 4 standard errors; the O(dt^2)
    bias of BAOAB's kinetic temperature (omega dt <= 0.07) is below 0.1%."""
    t_bath, gamma, dt = 1e-4, 0.5, 0.05
    chunks, every = 8000, 10
    skip = int(100 / (dt * every))
    for phi, law in ((0.5, Frictionless()), (0.05, CundallStrack({"mu": 0.5}))):
        d = bidisperse_diameters(30)
        box = box_for_fraction(d, phi)
        rng = np.random.default_rng(11)
        pos = Fire().relax(Frictionless(), Packing(rng.random((30, 2)) * box, d, box)).positions
        fk, lp = law.force_kernel(30, box, d)
        vel, F = np.zeros_like(pos), np.zeros_like(pos)
        dp = dyn_params(dt=dt, gamma=gamma, temperature=t_bath, steps=every)
        v2, w2 = [], []
        if law.needs_rotation:
            run = bind(dynamics_rot, fk)
            state, theta, omega, T = law.new_state(30), np.zeros(30), np.zeros(30), np.zeros(30)
            inertia = moment_of_inertia(d, 2)
            fk(pos, vel, omega, np.zeros_like(pos), np.zeros(30), d, box, lp, state, F, T)
            for _ in range(chunks):
                run(pos, vel, theta, omega, d, box, lp, state, F, T, inertia, dp, rng)
                v2.append(np.mean(vel ** 2))
                w2.append(np.mean(inertia * omega ** 2))
        else:
            run = bind(dynamics, fk)
            fk(pos, d, box, lp, F)
            for _ in range(chunks):
                run(pos, vel, d, box, lp, F, dp, rng)
                v2.append(np.mean(vel ** 2))
        samples = chunks - skip
        rel = math.sqrt(2.0 / (samples * every * dt * gamma * 60))
        assert abs(np.mean(v2[skip:]) / t_bath - 1.0) < 4 * rel
        if w2:
            rel_w = math.sqrt(2.0 / (samples * every * dt * gamma * 30))
            assert abs(np.mean(w2[skip:]) / t_bath - 1.0) < 4 * rel_w


# -- the protocols -------------------------------------------------------------
@pytest.mark.parametrize("cls, params", [(CompressionRate, FAST), (ThermalCompression, THERMAL)])
def test_same_seed_same_packings_bit_for_bit(cls, params):
    a, b = generate(cls(params), 12, 0.1, 2, seed=4), generate(cls(params), 12, 0.1, 2, seed=4)
    for p, q in zip(a, b):
        np.testing.assert_array_equal(p.positions, q.positions)
        np.testing.assert_array_equal(p.angles, q.angles)
        np.testing.assert_array_equal(p.history["u_t"], q.history["u_t"])
        assert p.meta == q.meta
    other = generate(cls(params), 12, 0.1, 2, seed=5)
    assert not np.array_equal(other[0].positions, a[0].positions)


def _positions_in_a_worker(args):
    name, params, seed = args
    cls = {"compression_rate": CompressionRate, "thermal_compression": ThermalCompression}[name]
    return [p.positions for p in generate(cls(params), 12, 0.1, 2, seed=seed)]


def test_a_thermal_trial_is_the_same_in_a_fresh_worker_process():
    """The noise comes from the trial's seeded generator, drawn inside numba:
    a spawned process (nothing inherited) gives the same packings."""
    here = _positions_in_a_worker(("thermal_compression", THERMAL, 6))
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        there = pool.map(_positions_in_a_worker, [("thermal_compression", THERMAL, 6)])[0]
    for a, b in zip(here, there):
        np.testing.assert_array_equal(a, b)


def test_temperature_changes_the_path():
    cold = generate(CompressionRate(FAST), 12, 0.1, 2, seed=4)
    hot = generate(ThermalCompression(THERMAL), 12, 0.1, 2, seed=4)
    # the same initial positions and cell; the bath moves them differently
    assert not np.array_equal(cold[0].positions, hot[0].positions)


@pytest.mark.parametrize("cls, params, mu", [(CompressionRate, FAST, 0.1), (CompressionRate, {"rate": 1e-3}, 1.0),
                                             (ThermalCompression, THERMAL, 0.1)])
def test_finite_rate_packings_are_jammed_balanced_and_obey_coulomb(cls, params, mu):
    """The checks of tests/test_frictional_jamming.py: V/N in the window,
    force and torque balance to the minimizer's tolerance, |f_t| <= mu f_n
    at every stored contact; and the protocol's own record."""
    law = CundallStrack({"mu": mu})
    for p in generate(cls(params), 30, mu, 2, seed=3):
        check_packing(p, law)
        assert p.meta["protocol"] == cls.name
        assert p.meta["probes"] >= 1 and p.meta["dynamic_steps"] > 0
        assert 0.6 < p.meta["phi_stop"] < 0.95


def test_frictionless_finite_rate_packings_are_jammed():
    for p in generate(CompressionRate(FAST), 12, 0.0, 2, seed=3):
        assert p.meta["status"] == "jammed" and p.angles is None
        lo, hi = p.meta["window"]
        assert lo < p.energy / p.n < hi


def test_phi_max_reached_is_reported_not_hidden():
    """A cell compressed to phi_max = 0.65 cannot jam (bidisperse disks jam
    near 0.75-0.84): every trial says so."""
    for p in generate(CompressionRate({"rate": 1e-2, "phi_max": 0.65}), 12, 0.1, 2, seed=3):
        assert p.meta["status"] == "phi_max_reached"
        assert p.meta["phi_stop"] == pytest.approx(0.65, abs=1e-3)   # one step of rate dt = 1e-3


def test_slow_compression_approaches_the_quasi_static_distributions():
    """N = 12, mu = 0.1, 40 trials each (the same seeds, so the same initial
    positions): at rate 1e-4 (1e-3 in phi per 3 damping times) <phi_J> and
    <z> agree with the quasi-static protocol's within 3 standard errors of
    the difference (errors added in quadrature, which ignores the positive
    correlation of common starts and so overstates the error)."""
    def moments(packings):
        ok = [p for p in packings if p.meta["status"] == "jammed"]
        assert len(ok) >= 38
        phi = np.array([p.phi for p in ok])
        z = np.array([observe(p, 2)[1].z for p in ok])
        return phi.mean(), phi.std(ddof=1) / math.sqrt(len(ok)), z.mean(), z.std(ddof=1) / math.sqrt(len(ok))

    qs = moments(generate(Jamming(), 12, 0.1, 40, seed=21))
    slow = moments(generate(CompressionRate({"rate": 1e-4}), 12, 0.1, 40, seed=21))
    assert abs(qs[0] - slow[0]) < 3 * math.hypot(qs[1], slow[1])
    assert abs(qs[2] - slow[2]) < 3 * math.hypot(qs[3], slow[3])
