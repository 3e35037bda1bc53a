"""mu*: the crossover friction where <z(mu)> is halfway between its limits
(framework/physics/crossover.py), and the ``crossover`` experiment kind."""
from __future__ import annotations

import math

import numpy as np
import pytest

from framework.physics.crossover import crossing, monotone_fit, mu_star

GRID = np.logspace(-6, 4, 41)          # 0.25 decades apart


def sigmoid(mu, mu0, z_lo=4.0, z_hi=3.0, width=1.0):
    """z_hi + (z_lo - z_hi) / (1 + (mu / mu0)^width): exactly halfway at mu0,
    symmetric in log mu about it."""
    return z_hi + (z_lo - z_hi) / (1.0 + (mu / mu0) ** width)


def sample(mu0, packings, sigma, seed, grid=GRID):
    """``packings`` noisy contact numbers per mu (Gaussian, std ``sigma``)."""
    rng = np.random.default_rng(seed)
    mu = np.repeat(grid, packings)
    return mu, sigmoid(mu, mu0) + rng.normal(0.0, sigma, mu.size)


@pytest.mark.parametrize("mu0", [1e-2, 3.7e-2, 0.123])
def test_a_noise_free_curve_gives_its_known_crossing(mu0):
    """Tolerance: the limits are measured at the grid ends, 4 and 6 decades
    from mu0, where the sigmoid is within 1e-4 of its plateaus (moving the
    halfway value by < 1e-4 of the step); linear interpolation of the
    sigmoid across one 0.25-decade cell around its centre errs by < 2e-3 in
    log10 mu (cubic term of tanh).  So |log10 mu* - log10 mu0| < 3e-3."""
    mu, z = sample(mu0, 1, 0.0, 0)
    c = mu_star(mu, z, resamples=0)
    assert abs(math.log10(c.mu_star) - math.log10(mu0)) < 3e-3
    assert c.z_low == pytest.approx(4.0, abs=1e-4) and c.z_high == pytest.approx(3.0, abs=1e-4)
    assert c.mu_low == GRID[0] and c.mu_high == GRID[-1]


def test_mu_zero_gives_the_low_limit_and_is_left_off_the_log_axis():
    mu, z = sample(1e-2, 1, 0.0, 0)
    mu = np.concatenate([[0.0], mu])
    z = np.concatenate([[4.5], z])          # a distinct frictionless value: halfway moves to 3.75
    c = mu_star(mu, z, resamples=0)
    assert c.mu_low == 0.0 and c.z_low == 4.5
    # sigmoid = 3.75 at (mu / mu0) = 1/3
    assert abs(math.log10(c.mu_star) - math.log10(1e-2 / 3.0)) < 3e-3


def test_noise_is_made_monotone_before_the_crossing():
    """A non-monotone noisy curve crosses halfway once after the
    pool-adjacent-violators fit, and the pooled values are weighted means."""
    y = np.array([4.0, 3.9, 3.95, 3.4, 3.6, 3.1, 3.0])
    w = np.array([1, 1, 1, 2, 1, 1, 1], dtype=float)
    fit = monotone_fit(y, w, decreasing=True)
    assert np.all(np.diff(fit) <= 0)
    np.testing.assert_allclose(fit[1:3], [3.925, 3.925])
    np.testing.assert_allclose(fit[3:5], [(2 * 3.4 + 3.6) / 3] * 2)
    mu = np.logspace(-3, 3, 7)
    assert np.isfinite(crossing(mu, y, w, 4.0, 3.0))


def test_a_curve_that_never_reaches_halfway_has_no_crossing():
    mu = np.array([0.0, 1e-3, 1e-2, 1e-1])
    z = np.array([4.0, 3.2, 3.1, 3.0])        # the positive grid starts below halfway (3.5)
    assert math.isnan(mu_star(mu, z, resamples=0).mu_star)


def test_noisy_samples_recover_the_crossing_within_their_bootstrap_error():
    """200 packings per mu with the per-packing scatter of N = 30 disks
    (std 0.15 in z): mu* within 3 bootstrap standard deviations (a 0.3%
    chance to fail for a Gaussian estimate; the seed is fixed)."""
    mu, z = sample(2e-2, 200, 0.15, 7)
    c = mu_star(mu, z, resamples=400, seed=1)
    assert abs(math.log10(c.mu_star) - math.log10(2e-2)) < 3 * c.log10_error
    assert c.undefined == 0 and c.packings == mu.size


def test_bootstrap_error_shrinks_like_one_over_root_packings():
    """16 times the packings: the error falls by 4.  Averaged over 4 samples
    each; the bootstrap std from B = 400 resamples fluctuates by
    1/sqrt(2B) = 3.5%, the error of a sample's error itself by ~1/sqrt(2 *
    points near the crossing) ~ 15% per sample, 8% over 4: the ratio is
    held to 4 within 25%."""
    def mean_error(packings):
        return np.mean([mu_star(*sample(2e-2, packings, 0.15, seed), resamples=400, seed=seed).log10_error
                        for seed in range(4)])

    ratio = mean_error(25) / mean_error(400)
    assert 3.0 < ratio < 5.0


def test_bootstrap_is_reproducible_from_its_seed():
    mu, z = sample(2e-2, 20, 0.15, 3)
    a, b = mu_star(mu, z, resamples=50, seed=9), mu_star(mu, z, resamples=50, seed=9)
    assert a == b
    assert mu_star(mu, z, resamples=50, seed=10).error != a.error


@pytest.mark.parametrize("mu, z, message", [
    ([1e-2, 1e-2], [3.0, 3.1], "two or more positive mu"),
    ([-1.0, 1e-2, 1.0], [4.0, 3.5, 3.0], "finite and >= 0"),
    ([1e-2, 1.0, math.inf], [4.0, 3.5, 3.0], "finite and >= 0"),
    ([1e-2, 1.0], [4.0], "one length"),
])
def test_bad_input_is_refused_with_the_reason(mu, z, message):
    with pytest.raises(ValueError, match=message):
        mu_star(mu, z)


# -- the experiment kind ---------------------------------------------------------
def stored_ensemble(store, name, n, mu0, packings, seed):
    """A stored 'jamming_ensemble' whose contact numbers follow the sigmoid:
    the crossover kind reads only (mu, z) of the jammed packings and N."""
    from framework.store import Experiment, PackingRow, WorkUnit, encode_array

    blob = encode_array(np.zeros(1))
    mu, z = sample(mu0, packings, 0.15, seed, grid=np.logspace(-4, 1, 11))
    with store.transaction() as s:
        e = Experiment(name=name, kind="jamming_ensemble", config={"n": [n]}, config_hash=name,
                       code_version="test", status="done")
        s.add(e)
        s.flush()
        u = WorkUnit(experiment_id=e.id, key="all", seed=seed, status="done", seconds=0.0, host="test")
        s.add(u)
        s.flush()
        for m, zz in zip(mu, z):
            s.add(PackingRow(experiment_id=e.id, unit_id=u.id, trial=0, status="jammed", n=n, n_prime=n,
                             mu=float(m), phi=0.8, energy=1e-16, pressure=1e-8, n_contacts=0, saddle_order=0,
                             z=float(zz), q2=0.0, positions=blob, diameters=blob, box=blob, contacts=blob,
                             spectrum=blob))
        # a packing that did not jam is not read
        s.add(PackingRow(experiment_id=e.id, unit_id=u.id, trial=1, status="max_cycles", n=n, n_prime=n, mu=1e-4,
                         phi=0.8, energy=1.0, pressure=1.0, n_contacts=0, saddle_order=0, z=100.0, q2=0.0,
                         positions=blob, diameters=blob, box=blob, contacts=blob, spectrum=blob))


def test_the_crossover_kind_stores_mu_star_per_ensemble_and_draws_it(db_url, write_yaml, tmp_path):
    import json

    from framework.cli import main
    from framework.store import Observable, Store

    store = Store(db_url)
    stored_ensemble(store, "slow", 30, 1e-2, 100, 1)
    stored_ensemble(store, "fast", 30, 1e-1, 100, 2)
    path = write_yaml(f"""
        name: mu_star
        kind: crossover
        seed: 5
        ensembles: [slow, fast]
        resamples: 200
        figures: [z_mu]
        figure_dir: {tmp_path}/figs
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 0
    with store.sessions() as s:
        rows = {(r.observable, json.loads(r.parameters)["experiment"]): r
                for r in s.query(Observable).all() if json.loads(r.parameters).get("n") == 30}
    for name, mu0 in (("slow", 1e-2), ("fast", 1e-1)):
        log_star = rows[("log10_mu_star", name)]
        # 3 bootstrap errors (0.3% for a Gaussian estimate, seeds fixed)
        assert abs(log_star.value - math.log10(mu0)) < 3 * log_star.error
        assert rows[("mu_star", name)].count == 11 * 100     # the packing that did not jam is left out
        assert rows[("z_low", name)].value == pytest.approx(4.0, abs=0.1)
        assert rows[("bootstrap_undefined", name)].value == 0
    assert (tmp_path / "figs" / "mu_star_z_mu.png").stat().st_size > 10_000


def test_the_crossover_kind_refuses_an_ensemble_that_is_not_stored(db_url, write_yaml, capsys):
    from framework.cli import main

    path = write_yaml("""
        name: mu_star
        kind: crossover
        ensembles: [nowhere]
        """)
    assert main(["--db", db_url, "run", str(path), "--no-progress"]) == 2
    assert "nowhere" in capsys.readouterr().err
