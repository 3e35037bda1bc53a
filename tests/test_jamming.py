"""Frictionless jamming onset: the V/N window, isostaticity, balance, the N = 6 count."""
import numpy as np
import pytest

from framework.interfaces import EnumerationTask
from framework.physics.packing import ContactNetwork, bidisperse_diameters, group_distinct, observe
from plugins.contact_laws.frictionless import Frictionless
from plugins.enumerators.jamming import Jamming
from plugins.minimizers.fire import Fire


def jam(n, count, seed=0, **params):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=Frictionless(), minimizer=Fire(),
                           seed=seed, count=count)
    return list(Jamming(params).generate(task))


def net_force_residual(packing):
    """Largest net force on a non-rattler relative to the mean contact force."""
    law = Frictionless()
    net = ContactNetwork.from_packing(packing, 3)
    cf = law.contact_forces(packing)
    F = np.zeros_like(packing.positions)
    n_hat = net.normals
    np.add.at(F, net.pairs[:, 1], cf["f_n"][:, None] * n_hat)
    np.add.at(F, net.pairs[:, 0], -cf["f_n"][:, None] * n_hat)
    return np.abs(F[net.alive]).max() / cf["f_n"][net.backbone].mean()


@pytest.mark.parametrize("n, count", [(4, 20), (6, 40), (30, 4), (128, 1)])
def test_packings_reach_the_window_and_are_isostatic_and_balanced(n, count):
    for p in jam(n, count, seed=n):
        assert p.meta["status"] == "jammed"
        assert 1e-16 < p.energy / n < 2e-16
        net, obs = observe(p, 3)
        if n == 4:
            # a 4-disk cell is smaller than 2 s_max: pairs touch through two
            # images and symmetric, hyperstatic packings (N_c = 8, 9) are common;
            # never fewer contacts than isostatic
            assert obs.n_contacts >= 2 * obs.n_prime - 1
        else:
            # frictionless jammed packings are isostatic: N_c = 2N' - 1 (m = 0)
            assert obs.n_contacts == 2 * obs.n_prime - 1, (obs.n_contacts, obs.n_prime)
        # FIRE stops at max force < 1e-5 sqrt(2V/N); contact forces are ~sqrt(2V/N),
        # so the relative imbalance is below ~1e-4 (a few contacts add up)
        assert net_force_residual(p) < 1e-4
        assert p.pressure > 0


def test_the_six_disk_families():
    """The paper (after Gao et al. 2006) counts N_s = 20 distinct m = 0 packings."""
    packings = jam(6, 2000, seed=2026)
    obs = [observe(p, 3)[1] for p in packings]
    labels = group_distinct(np.array([o.phi for o in obs]), [o.spectrum for o in obs],
                            np.array([o.n_prime for o in obs]))
    assert labels.max() + 1 == 20
    assert all(o.saddle_order == 0 for o in obs)


def test_same_seed_same_packings_bit_for_bit():
    a, b = jam(6, 5, seed=7), jam(6, 5, seed=7)
    for p, q in zip(a, b):
        assert p.positions.tobytes() == q.positions.tobytes()
        assert p.box.tobytes() == q.box.tobytes()
    c = jam(6, 5, seed=8)
    assert any(p.positions.tobytes() != q.positions.tobytes() for p, q in zip(a, c))


def test_window_parameters_are_honoured():
    wide = jam(6, 5, seed=1, v_low=1e-10, v_high=1e-8)
    for p in wide:
        assert 1e-10 < p.energy / 6 < 1e-8
    # a wider window is reached with coarser steps: fewer relaxations
    narrow = jam(6, 5, seed=1)
    assert sum(p.meta["cycles"] for p in wide) < sum(p.meta["cycles"] for p in narrow)


def test_minimizer_failure_is_reported_not_hidden():
    task = EnumerationTask(n=6, diameters=bidisperse_diameters(6), law=Frictionless(),
                           minimizer=Fire({"max_steps": 3}), seed=0)
    p = next(Jamming().generate(task))
    assert p.meta["status"] == "minimizer_not_converged"


def test_fire_relax_converges_on_its_own():
    p = jam(30, 1, seed=3)[0]
    law, fire = Frictionless(), Fire()
    # compress by 1e-4 in phi: the relaxed state sits above the window
    scaled = p.with_(positions=p.positions * 0.99995, box=p.box * 0.99995)
    res = fire.relax(law, scaled)
    assert res.status == "converged"
    assert res.energy / 30 > 2e-16
    assert res.max_force < 1e-5 * np.sqrt(2 * res.energy / 30)
