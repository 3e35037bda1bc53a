"""Bidisperse spheres at jamming onset: the jamming enumerator and the
ensemble kind in d = 3 (issue 16).

The enumerator's protocol is the same as for disks (compress/decompress
to 1e-16 < V/N < 2e-16, FIRE with rotations for Cundall–Strack); only the
scene changes: a cubic cell, positions (N, 3), angular velocities (N, 3).
The checks are the physics of the end state, independent of the kernels:

* frictionless spheres at onset are isostatic, N_c = 3 N' - 2 (docs/dimension.md);
* with friction every stored contact obeys |f_t| <= mu f_n with the
  Euclidean norm of the tangential vector, and no network has fewer
  contacts than the frictional count N_c^f;
* force and torque balance on every non-rattler from the stored contact
  forces to FIRE's tolerance ftol sqrt(2V/N) (ftol = 1e-5, V/N ~ 1.5e-16:
  ~1.7e-13), with 1e-15 of round-off on top;
* the same seed gives the same packings bit for bit.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from framework.config import ConfigError
from framework.experiments import load, run_experiment
from framework.interfaces import EnumerationTask
from framework.physics.packing import ContactNetwork, bidisperse_diameters
from framework.store import Store
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless
from plugins.enumerators.jamming import Jamming
from plugins.minimizers.fire import Fire
from test_cundall_strack_3d import net_force_torque   # force and torque / radius per sphere, from stored forces

N = 16
PARAMS = {"phi_start": 0.45}      # below random loose packing of frictional spheres (~0.55)


def spheres(law, count=3, seed=2):
    task = EnumerationTask(n=N, diameters=bidisperse_diameters(N), law=law, minimizer=Fire(), seed=seed,
                           count=count, d=3)
    return list(Jamming(PARAMS).generate(task))


def test_frictionless_spheres_are_isostatic_and_balanced():
    law = Frictionless()
    for p in spheres(law):
        assert p.d == 3 and p.meta["status"] == "jammed"
        assert 1e-16 < p.energy / p.n < 2e-16
        net = ContactNetwork.from_packing(p, law.min_contacts_in(3))
        assert net.n_contacts == 3 * net.n_prime - 2 and net.saddle_order == 0
        cf = law.contact_forces(p)
        assert cf["f_t"].shape == (len(cf["f_n"]), 3)
        residual = np.abs(net_force_torque(p, cf)[net.alive, :3]).max()
        assert residual <= 1.0001e-5 * math.sqrt(2 * p.energy / p.n) + 1e-15


@pytest.mark.parametrize("mu", [0.1, 10.0])
def test_frictional_spheres_obey_coulomb_and_balance(mu):
    law = CundallStrack({"mu": mu})
    for p in spheres(law):
        assert p.meta["status"] == "jammed" and p.angles is None    # Σ ω dt is not an orientation
        cf = p.contact_forces
        ft = np.linalg.norm(cf["f_t"], axis=1)
        assert np.all(ft <= mu * cf["f_n"] * (1 + 1e-12) + 1e-14)
        # tangential forces lie in the tangent plane
        pos, box = p.positions, p.box
        dr = pos[cf["pairs"][:, 1]] - pos[cf["pairs"][:, 0]]
        r = dr - box * np.round(dr / box) + cf["shifts"] * box
        n = r / cf["distances"][:, None]
        assert np.abs(np.einsum("kd,kd->k", n, cf["f_t"])).max() <= 1e-12 * max(cf["f_n"].max(), 1e-300)
        net = ContactNetwork.from_packing(p, law.min_contacts_in(3))
        assert net.n_contacts >= net.frictional_isostatic_contacts
        residual = np.abs(net_force_torque(p, cf)[net.alive]).max()
        assert residual <= 1.0001e-5 * math.sqrt(2 * p.energy / p.n) + 1e-15


def test_same_seed_same_spheres_bit_for_bit():
    a, b = spheres(CundallStrack({"mu": 0.1}), 2, 5), spheres(CundallStrack({"mu": 0.1}), 2, 5)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.positions, y.positions)
        np.testing.assert_array_equal(x.history["u_t"], y.history["u_t"])


def test_a_sphere_ensemble_runs_from_yaml_and_counts_in_3d(db_url, write_yaml):
    cfg = load(write_yaml(f"""
        name: spheres
        kind: jamming_ensemble
        d: 3
        seed: 1
        n: {N}
        mu: [0.0, 1.0]
        trials: 2
        contact_law: cundall_strack
        enumerator: {{name: jamming, params: {{phi_start: 0.45}}}}
        """))
    store = Store(db_url)
    exp = run_experiment(cfg, store, progress=False)
    obs = {(o.observable, o.parameters): o.value for o in store.observables(exp.id)}
    assert obs[("isostatic_fraction", '{"mu": 0.0, "n": 16}')] == 1.0     # N_c = 3N' - 2, not 2N' - 1
    assert all(r.n_contacts == 3 * r.n_prime - 2 for r in store.packings(exp.id) if r.mu == 0.0)


def test_the_dimension_is_two_or_three_and_leaves_2d_hashes_alone(write_yaml):
    base = "name: e\nkind: jamming_ensemble\nn: 6\ntrials: 2\n"
    two, explicit = load(write_yaml(base, "a.yaml")), load(write_yaml(base + "d: 2\n", "b.yaml"))
    three = load(write_yaml(base + "d: 3\n", "c.yaml"))
    assert two.config_hash() == explicit.config_hash() != three.config_hash()
    # the hash of a 2D config is what it was before the field existed
    import hashlib
    import json

    from framework.jsonfloat import json_restore
    old = json.dumps(json_restore(two.model_dump(mode="json", exclude={"d"})), sort_keys=True)
    assert two.config_hash() == hashlib.sha256(old.encode()).hexdigest()[:16]
    with pytest.raises(ConfigError, match=r"\bd\b"):
        load(write_yaml(base + "d: 4\n", "d.yaml"))


def test_finite_rate_compression_of_spheres_ends_jammed_coulomb_and_balanced():
    from plugins.enumerators.protocols import CompressionRate

    law = CundallStrack({"mu": 0.1})
    task = EnumerationTask(n=N, diameters=bidisperse_diameters(N), law=law, minimizer=Fire(), seed=3, count=2, d=3)
    for p in CompressionRate({"phi_start": 0.45, "rate": 1e-2}).generate(task):
        assert p.d == 3 and p.meta["status"] == "jammed" and 1e-16 < p.energy / p.n < 2e-16
        cf = p.contact_forces
        assert np.all(np.linalg.norm(cf["f_t"], axis=1) <= 0.1 * cf["f_n"] * (1 + 1e-12) + 1e-14)
        net = ContactNetwork.from_packing(p, law.min_contacts_in(3))
        assert np.abs(net_force_torque(p, cf)[net.alive]).max() <= 1.0001e-5 * math.sqrt(2 * p.energy / p.n) + 1e-15


def test_the_power_series_fits_and_predicts_a_sphere_ensemble_with_the_3d_counting(db_url, write_yaml):
    store = Store(db_url)
    run_experiment(load(write_yaml(f"""
        name: spheres_for_fit
        kind: jamming_ensemble
        d: 3
        n: {N}
        mu: [0.001, 0.1, 10.0]
        trials: 2
        contact_law: cundall_strack
        enumerator: {{name: jamming, params: {{phi_start: 0.45}}}}
        """, "s.yaml")), store, progress=False)
    exp = run_experiment(load(write_yaml(f"""
        name: fit_spheres
        kind: probability_fit
        ensemble: {{experiment: spheres_for_fit, n: {N}}}
        model: {{name: power_series, params: {{c_m: unity, counting: backbone}}}}
        """, "f.yaml")), store, progress=False)
    from framework.kinds.probability import stored_fit

    fit = stored_fit(store, "fit_spheres")
    assert fit.info["d"] == 3 and fit.info["n_c0"] == "3N' - 2" and fit.info["m_max"] == "N' - 2"
    used = fit.info["packings_used"]
    packings = [r for r in store.packings(store.find_experiment("spheres_for_fit").id) if r.status == "jammed"]
    # every packing inside 0..N' - 2 is used (3D m_max, not the disks' (N' - 1)/2)
    assert used == sum(0 <= r.saddle_order <= r.n_prime - 2 for r in packings)
    assert any(r.saddle_order > (r.n_prime - 1) // 2 for r in packings if r.mu == 10.0)  # beyond the 2D range
    pred = run_experiment(load(write_yaml(f"""
        name: predict_spheres
        kind: z_prediction
        fits: [fit_spheres]
        ensembles: [{{experiment: spheres_for_fit, n: {N}}}]
        backbone_inputs: [measured]
        """, "p.yaml")), store, progress=False)
    z_pred = {o.parameters: o.value for o in store.observables(pred.id) if o.observable == "z_predicted"}
    assert len(z_pred) == 3 and all(3.9 < v < 6.0 for v in z_pred.values())   # between z = 4 and 2(3N' - 2)/N'
    # a 3D fit does not predict disks
    run_experiment(load(write_yaml("name: disks\nkind: jamming_ensemble\nn: 6\nmu: [0.1]\ntrials: 1\n"
                                   "contact_law: cundall_strack\n", "d.yaml")), store, progress=False)
    with pytest.raises(ConfigError, match="2D packings but fit.*3D"):
        run_experiment(load(write_yaml("name: wrong\nkind: z_prediction\nfits: [fit_spheres]\n"
                                       "ensembles: [{experiment: disks, n: 6}]\n", "w.yaml")), store,
                       progress=False)
    assert store.find_experiment("wrong") is None                                # nothing half-written
    # mu* needs only <z(mu)>, which means the same in 3D: the crossover kind reads spheres
    cross = load(write_yaml("name: cross\nkind: crossover\nensembles: [spheres_for_fit]\nresamples: 20\n", "c.yaml"))
    exp = run_experiment(cross, store, progress=False)
    assert any(o.observable == "mu_star" for o in store.observables(exp.id))
