"""Cundall-Strack packings against the exact mu_min: their own forces are a certificate."""
import numpy as np
import pytest

from framework.physics.balance import check_certificate
from framework.interfaces import EnumerationTask
from framework.physics.packing import ContactNetwork, bidisperse_diameters
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.enumerators.jamming import Jamming
from plugins.minimizers.fire import Fire
from plugins.stability.lp import LPEstimator


def frictional_packings(n, mu, count, seed):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=CundallStrack({"mu": mu}),
                           minimizer=Fire(), seed=seed, count=count)
    return [p for p in Jamming().generate(task) if p.meta["status"] == "jammed"]


@pytest.mark.parametrize("mu", [0.05, 0.5])
def test_packings_made_at_mu_need_at_most_mu(mu):
    lp = LPEstimator()
    packings = frictional_packings(16, mu, 6, seed=int(mu * 100))
    assert len(packings) >= 5
    for p in packings:
        net = ContactNetwork.from_packing(p, 2)
        cf = p.contact_forces
        # the stored contact forces are ordered like find_contacts, as are the network's pairs
        assert np.array_equal(cf["pairs"], net.pairs) and np.array_equal(cf["shifts"], net.shifts)
        cert = check_certificate(net, cf["f_n"], cf["f_t"])
        # the packing's own forces: balanced to the minimizer's tolerance (1e-5 of the
        # typical force; the law's lever arm (d - delta)/2 differs from the matrix's
        # d/2 by ~1e-8 relative) and inside the Coulomb cone (within the law's
        # truncation round-off)
        assert cert.residual < 1e-4
        assert cert.min_fn >= 0 and cert.max_ratio <= mu * (1 + 1e-9)
        res = lp.mu_min(net)
        # and hence the optimum is at most mu; the lp certificate is checked, not trusted
        assert res.mu_min <= mu * (1 + 1e-6)
        again = check_certificate(net, res.f_n, res.f_t)
        assert again.residual < 1e-7 and again.min_fn >= -1e-12
        assert again.max_ratio <= res.mu_min * (1 + 1e-6) + 1e-9
