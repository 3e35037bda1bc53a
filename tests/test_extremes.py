"""Numerical extremes (issue 14): friction from 0 to inf, the smallest and the
largest cells, the V/N window near the limit of double precision, balance
problems without a solution, the ends of spring-network branches, rattlers.

docs/extremes.md explains every expectation and gives the measured values;
each test states its tolerance and the reason for it.  Default run: about
30 s on one core (numba compilation included); the N = 1024 and N = 4096
cases are ``slow`` (about 2 min together).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.spatial

from framework.physics.balance import BalanceError, balance_problem, check_certificate, null_space_basis
from framework.interfaces import EnumerationTask
from framework.physics.packing import (ContactNetwork, Packing, backbone_mask, bidisperse_diameters,
                               box_for_fraction, find_contacts, minimum_image, observe, wrap)
from framework.physics.volumes import line_volume
from packing_factory import isolated_triangle, order_m_network, two_disk_cell, without_contacts
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless, forces_all_pairs, forces_cells
from plugins.enumerators.continuation import LineTracer, Tracer
from plugins.enumerators.jamming import Jamming, jam
from plugins.enumerators.spring_constraints import ConstraintSystem
from plugins.enumerators.spring_network import SpringNetwork
from plugins.minimizers.fire import Fire
from plugins.stability.lp import LPEstimator
from test_cundall_strack import within_coulomb

EPS = np.finfo(np.float64).eps


def jam_all(law, n, count, seed, **params):
    task = EnumerationTask(n=n, diameters=bidisperse_diameters(n), law=law, minimizer=Fire(), seed=seed,
                           count=count)
    return list(Jamming(params).generate(task))


def backbone_key(net: ContactNetwork) -> set:
    """The backbone contacts as a set of (i, j, shift_x, shift_y)."""
    b = net.backbone
    return {tuple(int(v) for v in row) for row in np.concatenate([net.pairs[b], net.shifts[b]], axis=1)}


def k_core_by_random_order(n, pairs, k, rng) -> np.ndarray:
    """Rattler removal one disk at a time, in random order: the k-core of the
    contact multigraph, which is unique whatever the order (an independent
    reference for :func:`framework.physics.packing.backbone_mask`, which removes all
    deficient disks of a round at once)."""
    alive = np.ones(n, dtype=bool)
    while True:
        live = alive[pairs[:, 0]] & alive[pairs[:, 1]]
        counts = np.bincount(pairs[live].ravel(), minlength=n)
        weak = np.flatnonzero(alive & (counts < k))
        if weak.size == 0:
            return alive
        alive[rng.choice(weak)] = False


def max_images(s, box) -> int:
    """The most images of disk j that can touch disk i (distance < s): the
    images are a square lattice of spacing L, so two fit within a disk of
    radius s only if 2s > L, three or four only if s > L / sqrt(2)
    (circumradius of the lattice's unit square), five only if s > L."""
    L = float(np.min(box))
    if 2.0 * s <= L:
        return 1
    if s <= L / math.sqrt(2.0):
        return 2
    return 4 if s <= L else 9


# ===========================================================================
# 1. mu = 0, 1e-12, 1e12, inf (Cundall-Strack, N = 12, the same seeds)
# ===========================================================================
N_MU, SEED_MU, TRIALS_MU = 12, 7, 4
MUS = (0.0, 1e-12, 1e12, math.inf)


@pytest.fixture(scope="module")
def mu_extremes():
    out = {"frictionless": jam_all(Frictionless(), N_MU, TRIALS_MU, SEED_MU)}
    for mu in MUS:
        out[mu] = jam_all(CundallStrack({"mu": mu}), N_MU, TRIALS_MU, SEED_MU)
    for ps in out.values():
        assert all(p.meta["status"] == "jammed" for p in ps)
    return out


def test_mu_zero_is_the_frictionless_law_bit_for_bit(mu_extremes):
    """mu = 0 is served by the frictionless law (CundallStrack.uses), so the
    packings are the frictionless ones exactly: no tolerance."""
    assert isinstance(CundallStrack({"mu": 0.0}).uses(), Frictionless)
    for a, b in zip(mu_extremes[0.0], mu_extremes["frictionless"]):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.box, b.box)
        assert a.angles is None and a.history is None


def test_mu_tiny_gives_the_frictionless_packings(mu_extremes):
    """mu = 1e-12 runs the frictional code (rotations, tangential springs,
    the frictional jamming loop) but its tangential forces are capped at
    1e-12 f_n: every contact slides and the packings are the frictionless
    ones.  Not bit for bit: the FIRE vector has rotations and the kinetic
    criterion, and forces differ by ~1e-12 relative, so the stopping point
    moves along the soft modes.  Expected and tolerances:

    * the same contacts (pairs and images), N' and m: exactly;
    * phi_J to 1e-12 (every decision compares V/N with the window, and V/N
      differs by ~1e-8 relative, far from the window's edges: measured 0);
    * backbone positions, up to a global translation, to 1e-9 (the minimizer
      stops at forces 1e-5 of the contact forces; measured <= 2e-11);
      rattlers (no contacts) are anywhere in their cages;
    * V to 1e-6 relative (stationary at the minimum; measured <= 7e-9) and
      the pressure to 1e-4 (first order in the soft-mode displacements, see
      case 4; measured <= 1e-5);
    * every loaded contact at the Coulomb bound (flagged sliding): any
      tangential displacement above mu f_n / k_t ~ 4e-20 saturates it.
    """
    law = CundallStrack({"mu": 1e-12})
    for a, b in zip(mu_extremes[1e-12], mu_extremes["frictionless"]):
        net_a, obs_a = observe(a, law.min_contacts)
        net_b, obs_b = observe(b, Frictionless.min_contacts)
        np.testing.assert_array_equal(net_a.pairs, net_b.pairs)
        np.testing.assert_array_equal(net_a.shifts, net_b.shifts)
        assert (obs_a.n_prime, obs_a.saddle_order) == (obs_b.n_prime, obs_b.saddle_order)
        assert abs(a.phi - b.phi) <= 1e-12
        d = minimum_image(a.positions - b.positions, b.box)[net_b.alive]
        assert np.abs(d - d.mean(axis=0)).max() <= 1e-9
        assert a.energy == pytest.approx(b.energy, rel=1e-6)
        assert a.pressure == pytest.approx(b.pressure, rel=1e-4)
        cf = a.contact_forces
        assert cf["sliding"][cf["f_n"] > 0].all()


def test_mu_huge_is_mu_inf(mu_extremes):
    """mu = 1e12: the Coulomb truncation fires when k_t |u_t| > mu k_n delta,
    and the largest |f_t| / f_n of these packings is O(1-10), eleven orders
    below mu, so it never fires and every operation is the one of mu = inf:
    the packings are equal bit for bit, no contact slides, and the largest
    force ratio stays far from the bound (asserted < 1e3, measured <= 1.7)."""
    for a, b in zip(mu_extremes[1e12], mu_extremes[math.inf]):
        for key in ("positions", "box", "angles"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        for key in ("pairs", "shifts", "u_t"):
            np.testing.assert_array_equal(a.history[key], b.history[key])
        for p in (a, b):
            cf = p.contact_forces
            assert not cf["sliding"].any()
            assert np.max(np.abs(cf["f_t"]) / cf["f_n"]) < 1e3


def test_mu_inf_packings_sit_at_the_frictional_isostatic_count(mu_extremes):
    """The large-mu limit of the counting (docs/dimension.md): with friction a
    self-stress needs 2 N_c > rank, and the rank of the 2D frictional
    balance matrix of a periodic cell is 3N' - 2 (the two translations), so
    a stable packing has N_c >= N_c^f = ceil((3N' - 1)/2), i.e. m <= m_max =
    floor((N' - 1)/2).  Jamming onset at mu = inf stops at the first stable
    state: measured N_c = N_c^f on all four packings (N' = 9, 11, 11, 12
    with 13, 16, 16, 18 contacts).  At odd N' that is below z = 3: the
    periodic correction z_f = 3 - 1/N' is seen in packings, not only in
    arithmetic (the uncorrected ceil(3N'/2) would be 14 and 17)."""
    at_count = below_three = 0
    for p in mu_extremes[math.inf]:
        net, obs = observe(p, CundallStrack.min_contacts)
        prob = balance_problem(net, require_connected=False)
        assert prob.rank() == 3 * net.n_prime - 2
        assert net.n_contacts >= net.frictional_isostatic_contacts == -(-(3 * net.n_prime - 1) // 2)
        assert obs.saddle_order <= net.max_saddle_order == (net.n_prime - 1) // 2
        assert 2 * net.n_contacts - prob.rank() >= 1           # the self-stress that holds it
        at_count += net.n_contacts == net.frictional_isostatic_contacts
        below_three += 2 * net.n_contacts < 3 * net.n_prime
    assert at_count >= 1 and below_three >= 1


@pytest.mark.parametrize("mu", [1e-12, 1e12, math.inf])
def test_coulomb_bound_at_every_stored_packing(mu_extremes, mu):
    """|f_t| <= mu f_n on every stored contact, with the tolerance of
    tests/test_cundall_strack.py (relative 1e-12, absolute 1e-14 in f_n: the
    truncation is exact in the kernel; the check recomputes overlaps of ~1e-8
    from wrapped positions, whose round-off is ~1e-16 in r).  The stored
    forces are exactly what the law computes from the stored state."""
    law = CundallStrack({"mu": mu})
    for p in mu_extremes[mu]:
        assert within_coulomb(p.contact_forces, mu)
        again = law.contact_forces(p)
        for key in again:
            np.testing.assert_array_equal(again[key], p.contact_forces[key])


def test_mu_min_of_the_packings_is_at_most_their_mu(mu_extremes):
    """lp's mu_min of each packing's backbone against the mu it was made at.

    * mu = 0 and 1e-12: the packings are isostatic frictionless packings,
      stable with normal forces alone, so mu_min = 0 exactly (the LP's
      frictionless phase returns a certificate with f_t = 0).
    * mu = 1e12 and inf: mu_min is finite (the packings are stable) and at
      most the largest |f_t| / f_n of the stored forces, which are a
      certificate up to their balance residual (the minimizer stops at 1e-5
      of the contact forces; residual asserted <= 1e-4, measured <= 6e-6): so
      mu_min <= max ratio (1 + 1e-4) (measured: at most 7e-6 above it).
    """
    lp = LPEstimator()
    for mu in (0.0, 1e-12):
        for p in mu_extremes[mu]:
            r = lp.mu_min(observe(p, 2)[0])
            assert r.status == "optimal" and r.mu_min == 0.0 and np.all(r.f_t == 0.0)
    for mu in (1e12, math.inf):
        for p in mu_extremes[mu]:
            net, _ = observe(p, CundallStrack.min_contacts)
            cf = p.contact_forces
            on = net.backbone
            stored = float(np.max(np.abs(cf["f_t"][on]) / cf["f_n"][on]))
            assert check_certificate(net, cf["f_n"], cf["f_t"]).residual <= 1e-4
            r = lp.mu_min(net)
            assert r.status == "optimal" and 0.0 < r.mu_min <= stored * (1.0 + 1e-4)


# ===========================================================================
# 2. N = 4: hyperstatic packings (m < 0) are most of the small-mu ensemble
# ===========================================================================
@pytest.fixture(scope="module")
def n4():
    """60 Cundall-Strack packings at mu = 1e-3 and 40 at mu = 1 (N = 4)."""
    out = {mu: jam_all(CundallStrack({"mu": mu}), 4, count, seed=4) for mu, count in ((1e-3, 60), (1.0, 40))}
    for ps in out.values():
        assert all(p.meta["status"] == "jammed" for p in ps)
    return out


def test_n4_hyperstatic_share_at_small_mu(n4):
    """At mu = 1e-3 the N = 4 packings are the frictionless ones: three
    distinct packings, two of them crystals with pairs touching through two
    images (N_c = 9 and 8 for N' = 4: m = -2, -1) and one isostatic (m = 0);
    measured share of m < 0: 0.86 over 200 trials (binomial error 0.025).
    60 trials: band [0.70, 0.97] (the measured share +- 3.5 sigma of 60
    trials, sigma = 0.045).  The most negative m is -2 (asserted >= -4 by
    the next test's bound; the crystals' 9 contacts are the most any jammed
    N = 4 packing showed)."""
    ms = np.array([observe(p, 2)[1].saddle_order for p in n4[1e-3]])
    assert 0.70 <= np.mean(ms < 0) <= 0.97
    assert ms.min() == -2 and set(ms.tolist()) <= {-2, -1, 0}


@pytest.mark.parametrize("mu", [1e-3, 1.0])
def test_n4_saddle_order_obeys_the_image_count_bound(n4, mu):
    """The bound m >= m_min = 2N' - 1 - sum over backbone pairs of the most
    images that can touch (:func:`max_images`: 1 if 2s <= L, 2 if
    L < 2s <= sqrt(2) L).  At N = 4 (L = 2.37-2.88 at the phi reached):
    small-small pairs touch once, small-large pairs twice only when L < 2.4
    (phi > 0.807), large-large pairs twice; so N' = 4 gives m >= 7 - 11 = -4
    in the dense cells and m >= 0 in the loose ones, and N' = 2 (one pair)
    gives m >= 1.  Exact counting, no tolerance: every pair's contact count
    is at most its image count."""
    for p in n4[mu]:
        net, obs = observe(p, 2)
        alive = np.flatnonzero(net.alive)
        bound = 0
        for a in range(alive.size):
            for b in range(a + 1, alive.size):
                i, j = alive[a], alive[b]
                nu = max_images(0.5 * (p.diameters[i] + p.diameters[j]), p.box)
                bound += nu
                assert int(np.sum((net.pairs[:, 0] == i) & (net.pairs[:, 1] == j))) <= nu
        m_min = net.isostatic_contacts - bound
        assert obs.saddle_order >= m_min
        assert obs.saddle_order >= {4: -4, 3: -1, 2: 1}[obs.n_prime]


def test_n4_hyperstatic_packings_carry_one_self_stress_per_extra_contact(n4):
    """m < 0 is not a counting slip: the frictionless balance matrix of a
    jammed backbone has rank 2N' - 2 (periodic cell: the force rows sum to
    zero), so it has N_c - (2N' - 2) = 1 - m independent self-stresses (SVD
    rank tolerance of framework.physics.balance), and lp finds mu_min = 0 exactly
    (normal forces alone balance every disk)."""
    lp = LPEstimator()
    seen = set()
    for p in n4[1e-3]:
        net, obs = observe(p, 2)
        if obs.saddle_order > 0:
            continue
        prob = balance_problem(net, frictional=False)
        assert prob.rank() == 2 * obs.n_prime - 2
        assert null_space_basis(prob.dense).shape[1] == 1 - obs.saddle_order
        seen.add(obs.saddle_order)
        r = lp.mu_min(net)
        assert r.status == "optimal" and r.mu_min == 0.0
    assert seen == {-2, -1, 0}


def test_n4_friction_stops_before_the_crystals(n4):
    """At mu = 1 the protocol stops at loose states the crystals never reach:
    mostly two-disk chains (N' = 2: one pair touching through two images,
    mu_min = tan of the half-angle between the normals), m = 1 = m_min.
    Measured over 200 trials: no m < 0, 97% m = 1; asserted for 40 trials:
    share of m < 0 <= 0.1 and at least half the packings are chains."""
    obs = [observe(p, 2)[1] for p in n4[1.0]]
    assert np.mean([o.saddle_order < 0 for o in obs]) <= 0.1
    chains = [o for o in obs if o.n_prime == 2]
    assert len(chains) >= len(obs) // 2
    assert all(o.n_contacts == 2 and o.saddle_order == 1 for o in chains)


# ===========================================================================
# 3. N = 1024 and N = 4096 (slow)
# ===========================================================================
def net_force(packing, net, f_n) -> np.ndarray:
    """Net force on every disk from normal contact forces (independent of the kernels)."""
    F = np.zeros_like(packing.positions)
    nrm = net.normals
    np.add.at(F, net.pairs[:, 1], f_n[:, None] * nrm)
    np.add.at(F, net.pairs[:, 0], -f_n[:, None] * nrm)
    return F


def check_backbone(net: ContactNetwork, k: int, seed: int = 0) -> None:
    """Rattler removal is the k-core: a fixed point (every non-rattler has
    >= k contacts among non-rattlers) and the same set as a one-at-a-time
    removal in random order."""
    live = net.backbone
    counts = np.bincount(net.pairs[live].ravel(), minlength=net.n)
    assert np.all(counts[net.alive] >= k)
    np.testing.assert_array_equal(backbone_mask(net.n, net.pairs[live], k), net.alive)
    np.testing.assert_array_equal(k_core_by_random_order(net.n, net.pairs, k, np.random.default_rng(seed)),
                                  net.alive)


@pytest.mark.slow
def test_n1024_frictionless_packing():
    """One N = 1024 jam (about 40 s).  Expected:

    * jammed in the window, V from the Python reference to 1e-6 (overlaps of
      ~1e-8 recomputed from wrapped positions carry ~1e-7 round-off);
    * isostatic: N_c = 2N' - 1 exactly (m = 0), rattler removal is the 3-core;
    * force balance: net force on every non-rattler <= 1e-4 of the mean
      contact force (FIRE stops at 1e-5 sqrt(2V/N), a few contacts add up);
    * Newton III: the kernel adds +f and -f per pair, so the forces on all
      disks sum to zero up to summation round-off (<= 1e-12 of max |F|); the
      cell-list kernel (used from N = 64) and the all-pairs kernel agree to
      1e-12 of the largest contact force (same pairs, other summation order);
    * lp: mu_min = 0 exactly (frictionless certificate).
    """
    law = Frictionless()
    (p,) = jam_all(law, 1024, 1, seed=1)
    assert p.meta["status"] == "jammed" and 1e-16 < p.energy / p.n < 2e-16
    assert law.energy(p) == pytest.approx(p.energy, rel=1e-6)
    net, obs = observe(p, law.min_contacts)
    assert obs.n_contacts == 2 * obs.n_prime - 1 and obs.saddle_order == 0
    check_backbone(net, 3)
    cf = law.contact_forces(p)
    F = net_force(p, net, cf["f_n"])
    assert np.abs(F[net.alive]).max() <= 1e-4 * cf["f_n"][net.backbone].mean()
    kernel, lp = law.force_kernel(p.n, p.box, p.diameters)
    assert kernel is forces_cells
    Fc, Fa = np.zeros_like(p.positions), np.zeros_like(p.positions)
    ec = forces_cells(p.positions, p.diameters, p.box, lp, Fc)
    ea = forces_all_pairs(p.positions, p.diameters, p.box, lp, Fa)
    assert ec == pytest.approx(ea, rel=1e-12) and ec == pytest.approx(p.energy, rel=1e-6)
    f_max = cf["f_n"].max()   # net forces are ~1e-5 of it at a minimum: compare with the contact forces
    assert np.abs(Fc - Fa).max() <= 1e-12 * f_max
    assert np.abs(Fc.sum(axis=0)).max() <= 1e-12 * f_max
    r = LPEstimator().mu_min(net)
    assert r.status == "optimal" and r.mu_min == 0.0


@pytest.mark.slow
def test_n4096_contacts_forces_and_a_dense_relaxation():
    """N = 4096: a frictionless jam to the window took more than 7 CPU
    minutes (stopped; N = 1024 takes 25 s), so this tests what is meaningful
    at that size in about a minute: a relaxation from a dense random state
    (phi = 0.9, about 4e3 FIRE steps) and everything computed from it.

    * forces are minus the gradient, at the random start (large forces): a
      central difference of V along a random unit direction (step 1e-5)
      matches -F.u to 1e-6 relative (truncation ~ step^2 d3V ~ 1e-10 and
      round-off ~ eps V / step ~ 1e-8 of |F|);
    * after relaxation, contact detection: find_contacts (all pairs, numpy)
      gives exactly the pairs an independent periodic k-d tree finds with
      r < s (only minimum images: the cell is 60 diameters wide);
    * energy: cell-list kernel, all-pairs kernel and the Python reference
      agree to 1e-12 relative (same terms, other summation order); forces of
      the two kernels to 1e-12 of the largest contact force;
    * Newton III: the forces on all disks sum to zero to 1e-12 of the
      largest contact force (each pair adds +f and -f);
    * the relaxed state is balanced (every net force, recomputed from the
      contacts, below FIRE's tolerance 1e-5 sqrt(2V/N), plus 1e-12 of the
      largest contact force for summation order) and, 8% above phi_J,
      hyperstatic: N_c > 2N' - 1 (m < 0, z > 4); rattler removal is the
      3-core.
    """
    law = Frictionless()
    n = 4096
    d = bidisperse_diameters(n)
    box = box_for_fraction(d, 0.9)
    start = Packing(np.random.default_rng(0).random((n, 2)) * box, d, box)
    kernel, lp = law.force_kernel(n, box, d)
    assert kernel is forces_cells
    F0, tmp = np.zeros((n, 2)), np.zeros((n, 2))
    forces_cells(start.positions, d, box, lp, F0)
    u = np.random.default_rng(1).normal(size=(n, 2))
    u /= np.linalg.norm(u)
    h = 1e-5
    dv = (forces_cells(start.positions + h * u, d, box, lp, tmp)
          - forces_cells(start.positions - h * u, d, box, lp, tmp)) / (2.0 * h)
    assert dv == pytest.approx(-np.sum(F0 * u), rel=1e-6)

    r = Fire().relax(law, start)
    assert r.status == "converged"
    p = start.with_(positions=wrap(r.positions, box), energy=r.energy)
    pairs, shifts, _, _ = find_contacts(p.positions, d, box)
    assert np.all(shifts == 0)
    tree = scipy.spatial.cKDTree(p.positions, boxsize=box)
    cand = np.sort(tree.query_pairs(float(d.max()), output_type="ndarray"), axis=1)
    rr = np.hypot(*minimum_image(p.positions[cand[:, 1]] - p.positions[cand[:, 0]], box).T)
    hit = cand[rr < 0.5 * (d[cand[:, 0]] + d[cand[:, 1]])]
    assert {tuple(x) for x in hit.tolist()} == {tuple(x) for x in pairs.tolist()}

    cf = law.contact_forces(p)
    f_max = cf["f_n"].max()
    Fc, Fa = np.zeros((n, 2)), np.zeros((n, 2))
    ec = forces_cells(p.positions, d, box, lp, Fc)
    ea = forces_all_pairs(p.positions, d, box, lp, Fa)
    assert ec == pytest.approx(ea, rel=1e-12) and ec == pytest.approx(law.energy(p), rel=1e-12)
    assert np.abs(Fc - Fa).max() <= 1e-12 * f_max
    assert np.abs(Fc.sum(axis=0)).max() <= 1e-12 * f_max

    net = ContactNetwork.from_packing(p, 3)
    check_backbone(net, 3)
    F = net_force(p, net, cf["f_n"])
    assert np.abs(F).max() <= 1e-5 * math.sqrt(2.0 * r.energy / n) + 1e-12 * f_max
    assert net.n_contacts > 2 * net.n_prime - 1 and net.z > 4.0


# ===========================================================================
# 4. The V/N window near the limit of double precision
# ===========================================================================
N_WIN, SEED_WIN, TRIALS_WIN = 30, 5, 8
WIDE = {"v_low": 1e-14, "v_high": 2e-14}


@pytest.fixture(scope="module")
def windows():
    """N = 30 frictionless: the default window (1e-16, 2e-16) and 1e-14 from
    the same seeds, and each 1e-14 packing continued by the same protocol
    into the default window (first step 1e-7 in phi, so it stays in its
    basin): the same packing at two windows."""
    law = Frictionless()
    default = jam_all(law, N_WIN, TRIALS_WIN, SEED_WIN)
    wide = jam_all(law, N_WIN, TRIALS_WIN, SEED_WIN, **WIDE)
    relax, mp = Fire().kernel(law)
    refined = []
    for b in wide:
        pos, box = b.positions.copy(), b.box.copy()
        fk, lp = law.force_kernel(N_WIN, box, b.diameters)
        status, e, _, _ = jam(relax, fk, pos, b.diameters, box, lp, mp, 1e-16, 2e-16, 1e-7, 1e-15, 10_000)
        assert status == 0
        a = Packing(wrap(pos, box), b.diameters, box, energy=e)
        refined.append(a.with_(pressure=law.pressure(a)))
    return default, wide, refined


def test_window_keeps_network_and_phi_j(windows):
    """The same packing at V/N ~ 1e-16 and ~1e-14.  Meaningful, and agreeing:

    * the backbone contact network, N' and m: exactly;
    * phi: the 1e-14 state is compressed further, by c (sqrt(v_wide) -
      sqrt(v)) with c = d phi / d sqrt(V/N) = 1.9-2.6 measured (linear
      response: overlaps, hence phi - phi_J, grow like sqrt(V)); asserted
      0 < d phi <= 5e-7 and 1 <= c <= 5.  Extrapolated with that c, the
      onset lies 2-4e-8 below the default-window phi (asserted <= 1e-7):
      phi_J is known to ~1e-8 at the default window;
    * P / sqrt(V/N), the packing's stiffness at onset: to 1e-3 (measured
      <= 3e-5; nonlinear corrections ~ overlap, plus the minimizer's 1e-5);
    * distances up to the affine scale of the cell: sorted distance-matrix
      spectra, the default one scaled by L_wide / L, to 2e-5 (measured
      <= 5e-6; the unscaled spectra differ by 1e-5, at group_distinct's
      default tolerance, so families are compared within one window), and
      q2 scaled by (L_wide / L)^2 to 1e-6 relative (measured <= 3e-8).
    """
    _, wide, refined = windows
    for a, b in zip(refined, wide):
        na, oa = observe(a, 3)
        nb, ob = observe(b, 3)
        assert backbone_key(na) == backbone_key(nb)
        assert (oa.n_prime, oa.saddle_order) == (ob.n_prime, ob.saddle_order) and oa.saddle_order == 0
        va, vb = a.energy / a.n, b.energy / b.n
        dphi = b.phi - a.phi
        assert 0.0 < dphi <= 5e-7
        c = dphi / (math.sqrt(vb) - math.sqrt(va))
        assert 1.0 <= c <= 5.0
        assert 0.0 < c * math.sqrt(va) <= 1e-7
        assert a.pressure / math.sqrt(va) == pytest.approx(b.pressure / math.sqrt(vb), rel=1e-3)
        scale = b.box[0] / a.box[0]
        assert np.abs(oa.spectrum * scale - ob.spectrum).max() <= 2e-5
        assert oa.q2 * scale ** 2 == pytest.approx(ob.q2, rel=1e-6)


def test_window_from_the_same_seed_usually_finds_the_same_packing(windows):
    """The window is part of the protocol, not only its precision: from the
    same random state the searches agree until a state lands between the
    two windows (V/N in (2e-16, 1e-14)), which one search decompresses and
    the other compresses.  Measured at N = 30: 16 of 20 seeds end in the
    same packing, 4 in another jammed packing (|d phi| ~ 1e-2).  Asserted:
    at least half of the 8 seeds agree (measured 6), and where they do,
    the network is identical, m = 0 and 0 < d phi <= 5e-7 as above."""
    default, wide, _ = windows
    same = 0
    for a, b in zip(default, wide):
        na, oa = observe(a, 3)
        nb, ob = observe(b, 3)
        if backbone_key(na) != backbone_key(nb):
            continue
        same += 1
        assert oa.saddle_order == ob.saddle_order == 0
        assert 0.0 < b.phi - a.phi <= 5e-7
    assert same >= TRIALS_WIN // 2


def test_window_what_is_not_meaningful(windows):
    """Not meaningful at the default window (expectations, not bugs):

    * individual overlaps (~1e-8 of s) carry the round-off of r, ~eps L in
      coordinates of size L: a translation of the whole packing (a symmetry)
      changes each f_n by at most 8 eps L / (s - r) relative (asserted; the
      measured ratio to that bound is <= 0.17), which is 1e-7 for a typical
      contact and up to 2e-5 for the least loaded ones; the contact set does
      not change;
    * the pressure's value: set by where in the window the search stopped
      (P ~ sqrt(V/N): 10x between the two windows) and reproducible only to
      the minimizer's tolerance: re-relaxing with ftol 1e-5 -> 1e-6 moves P
      by up to 1e-4 relative (asserted; measured <= 2e-5) while V moves by
      <= 1e-6 (stationary; measured <= 2e-8) and the backbone stays;
    * rattlers' contacts: a rattler can rest against the backbone with an
      overlap ~1e-14 (a force below the minimizer's tolerance), which
      appears or disappears on re-relaxation; only backbone contacts count.
    """
    default, wide, refined = windows
    law = Frictionless()
    for a, b in zip(refined, wide):
        assert 5.0 <= b.pressure / a.pressure <= 20.0    # sqrt(100) = 10 between the windows
    shift = np.array([0.1234567891, 0.9876543211])
    tight = Fire({"ftol": 1e-6, "ftol_abs": 1e-15})
    for a in default:
        net = observe(a, 3)[0]
        on = net.backbone
        f0 = law.contact_forces(a)
        f1 = law.contact_forces(a.with_(positions=np.mod(a.positions + shift * a.box, a.box)))
        np.testing.assert_array_equal(f0["pairs"], f1["pairs"])
        s = 0.5 * (a.diameters[net.pairs[:, 0]] + a.diameters[net.pairs[:, 1]])
        bound = 8.0 * EPS * a.box[0] / (s - net.distances)
        assert np.all(np.abs(f1["f_n"] / f0["f_n"] - 1.0)[on] <= bound[on])
        r = tight.relax(law, a)
        assert r.converged
        q = a.with_(positions=wrap(r.positions, a.box), energy=r.energy)
        assert backbone_key(observe(q, 3)[0]) == backbone_key(net)
        assert law.pressure(q) == pytest.approx(a.pressure, rel=1e-4)
        assert r.energy == pytest.approx(a.energy, rel=1e-6)


# ===========================================================================
# 5. Balance problems without a (unique, finite) answer
# ===========================================================================
def estimators():
    out = [LPEstimator()]
    try:
        import cvxpy  # noqa: F401
        from plugins.stability.socp import SOCPEstimator
        out.append(SOCPEstimator())
    except ImportError:  # pragma: no cover - the socp extra is optional
        pass
    return out


@pytest.fixture(scope="module")
def onset30(windows):
    """An isostatic N = 30 frictionless packing (the case-4 default window)."""
    p = windows[0][0]
    assert observe(p, 3)[1].saddle_order == 0
    return p


def dangling_pair(net: ContactNetwork):
    """Two adjacent backbone disks A, C reduced to two contacts each (A-B,
    A-C, C-D): each is a two-force member, so the A-C force would have to lie
    on both chords, which it generically cannot: the pair can carry nothing,
    a floppy, rattler-like subgraph that removal with min_contacts = 2 keeps.
    Returns (network with the pair, network without it, contacts of the pair
    in the first)."""
    deg = np.bincount(net.pairs[net.backbone].ravel(), minlength=net.n)
    cands = [(deg[a] + deg[c], k) for k, (a, c) in enumerate(net.pairs) if net.backbone[k]]
    _, k_ac = min(cands)
    A, C = net.pairs[k_ac]

    def incident(x):
        return [k for k in range(len(net.pairs)) if net.backbone[k] and x in net.pairs[k] and k != k_ac]

    def other(k, x):
        return int(net.pairs[k][0] if net.pairs[k][1] == x else net.pairs[k][1])

    ka, kc = incident(A), incident(C)
    keep_a = ka[0]
    keep_c = next(k for k in kc if other(k, C) != other(keep_a, A))
    remove = [k for k in ka if k != keep_a] + [k for k in kc if k != keep_c]
    with_pair = without_contacts(net, remove, 2)
    without_pair = without_contacts(net, remove + [k_ac], 2)
    pair_contacts = [k for k in range(len(with_pair.pairs)) if A in with_pair.pairs[k] or C in with_pair.pairs[k]]
    assert with_pair.alive[A] and with_pair.alive[C] and not without_pair.alive[A] and not without_pair.alive[C]
    return with_pair, without_pair, pair_contacts


@pytest.mark.parametrize("est", estimators(), ids=lambda e: e.name)
def test_floppy_two_force_pair_carries_nothing(onset30, est):
    """A dangling pair of two-force members (:func:`dangling_pair`) makes the
    balance matrix rank deficient (a floppy mode) without a self-stress
    through the pair.  Expected: the estimators load nothing on its three
    contacts (exactly 0: lp's cleaning and socp's repair zero contacts below
    1e-9 / 1e-8 of the largest force) and give the mu_min of the network
    without the pair (lp to 1e-7 relative: two LPs to rtol 1e-8 plus the LP
    tolerance; socp to 1e-6: its bisection decides to the solver's 1e-8;
    measured 1e-13 and 8e-9)."""
    with_pair, without_pair, pair_contacts = dangling_pair(observe(onset30, 3)[0])
    a, b = est.mu_min(with_pair), est.mu_min(without_pair)
    assert a.status == b.status == "optimal"
    assert math.isfinite(a.mu_min) and a.mu_min > 0.0
    assert a.mu_min == pytest.approx(b.mu_min, rel=1e-7 if est.name == "lp" else 1e-6)
    assert np.all(a.f_n[pair_contacts] == 0.0) and np.all(a.f_t[pair_contacts] == 0.0)


@pytest.mark.parametrize("est", estimators(), ids=lambda e: e.name)
def test_no_balancing_forces_give_inf_with_status_infeasible(onset30, est):
    """Networks without non-zero balancing forces of f_n >= 0.  Expected:
    mu_min = inf and status "infeasible", never a finite number.

    * an isolated triangle: one self-stress, tensile (the virial of a cluster
      that does not span the cell forces every f_n to 0);
    * the backbone thinned to m >= 14 (seed 0: N' = 20, N_c = 25, 2N_c <
      3N' - 2): more equations than force unknowns, the frictional balance
      matrix has full column rank (null space of dimension 0 at the SVD rank
      tolerance);
    * thinned to m >= 15 (seed 1: N' = 26, N_c = 36, also 2N_c < 3N' - 2):
      a locally over-constrained region keeps exactly one self-stress, and
      its normal forces have both signs (beyond 1e-6 of the largest), so no
      multiple of it is compressive.
    """
    net = observe(onset30, 3)[0]
    sparse = order_m_network(net, 14, seed=0, min_contacts=2)
    tensile = order_m_network(net, 15, seed=1, min_contacts=2)
    for thin, dim in ((sparse, 0), (tensile, 1)):
        assert 2 * thin.n_contacts < 3 * thin.n_prime - 2
        basis = null_space_basis(balance_problem(thin, frictional=True).dense)
        assert basis.shape[1] == dim
    fn = basis[:tensile.n_contacts, 0]
    assert fn.min() < -1e-6 * np.abs(fn).max() and fn.max() > 1e-6 * np.abs(fn).max()
    for case in (ContactNetwork.from_packing(isolated_triangle(), 2), sparse, tensile):
        r = est.mu_min(case)
        assert r.mu_min == math.inf and r.status == "infeasible"


def _disconnected() -> Packing:
    """Two copies of the spanning two-disk pair of packing_factory.two_disk_cell,
    half a cell apart in y: two backbone clusters with min_contacts = 2."""
    pair = two_disk_cell(np.radians(30.0), height=10.0)
    pos = np.concatenate([pair.positions, np.mod(pair.positions + [0.0, 5.0], pair.box)])
    return Packing(pos, np.tile(pair.diameters, 2), pair.box)


@pytest.mark.parametrize("est", estimators(), ids=lambda e: e.name)
def test_ill_posed_networks_are_refused_with_a_reason(est):
    """An empty backbone, a backbone in two clusters and a contact of zero
    length have no balance problem: the estimators raise BalanceError (a
    ValueError, which the stability kind stores as status "invalid: ...")
    whose message names the problem, never a number."""
    lone = Packing(np.array([[1.0, 1.0], [4.0, 4.0]]), np.array([1.0, 1.4]), np.array([8.0, 8.0]))
    split = _disconnected()
    assert ContactNetwork.from_packing(split, 2).n_prime == 4
    same_place = Packing(np.array([[1.0, 1.0], [1.0, 1.0], [1.99, 1.0]]), np.ones(3), np.array([3.5, 3.5]))
    cases = ((lone, "empty backbone"), (split, "disconnected"), (same_place, "zero or non-finite length"))
    for packing, match in cases:
        with pytest.raises(BalanceError, match=match):
            est.mu_min(ContactNetwork.from_packing(packing, 2))


# ===========================================================================
# 6. and 8. Ends of spring-network lines: a new contact; lambda -> 1
# ===========================================================================
@pytest.fixture(scope="module")
def parents6():
    """Distinct m = 0 N = 6 frictionless packings without rattlers (the
    procedure of tests/test_spring_network.py: seed 11, 40 trials)."""
    out = []
    for p in jam_all(Frictionless(), 6, 40, seed=11):
        obs = observe(p, 3)[1]
        if p.meta["status"] == "jammed" and obs.saddle_order == 0 and obs.n_prime == 6:
            if all(abs(p.phi - q.phi) > 1e-6 for q in out):
                out.append(p)
    assert len(out) >= 3
    return out


#: parent 2, broken contact 6 of the fixture: with tension 'frictional' its
#: line rises to lambda = 1.3287, folds, and comes down to lambda = 1.3275,
#: where another pair touches (found by tracing all 11 lines of 11 parents)
LINE = (2, 6)
LINE_PARAMS = {"ds": 1e-2, "tension": "frictional"}


def test_line_ends_on_a_new_contact(parents6):
    """End reason 'contact' from a new pair: at the last node the smallest
    gap r/s - 1 of the non-constraint pairs is >= 0 and <= 1e-8 (the end is
    bisected to 1e-9 in arclength and the gap changes at O(1) per unit of
    arclength; measured 2.6e-10), the broken pair is still open (lambda - 1
    >= 0.3) and the kept contacts still carry load (frictional margin >=
    1e-3), so 'contact' is the right name; 1e-6 further along the line the
    corrector lands on a state where that pair overlaps (gap < 0)."""
    sn = SpringNetwork(LINE_PARAMS)
    br = sn.trace(sn.system(parents6[LINE[0]]).with_broken((LINE[1],)))
    assert br.end_reason == "contact"
    last = br.nodes[-1]
    mg = Tracer(br.system, sn.params).margins(last.u, last.lam, True)
    assert 0.0 <= mg["gap"] <= 1e-8
    assert mg["recontact"] >= 0.3 and mg["tension"] >= 1e-3
    # the touching pair, found directly: with diameters 2e-8 larger it overlaps
    pos, box = br.system.positions_full(last.u)
    pairs, *_ = find_contacts(pos, parents6[LINE[0]].diameters * (1.0 + 2e-8), box)
    kept = {tuple(int(v) for v in row) for row in br.system.disks[br.system.pairs[br.system.kept]]}
    assert any(tuple(int(v) for v in row) not in kept for row in pairs)
    tr = LineTracer(br.system, sn.params)
    t = last.info["tangent"]
    beyond = tr._corrector(np.concatenate([last.u, last.lam]) + 1e-6 * t, t)
    assert beyond is not None and np.min(br.system.gaps(beyond[:-1])) < 0.0


def test_line_returning_to_lambda_one(parents6, monkeypatch):
    """lambda -> 1: the broken pair closes again.  No line of the fixture
    parents gets there physically (every folded line meets a new contact
    first: all 11 x 11 lines traced with tension 'spring', 'frictional' and
    'either'), so the gap margin is switched off here (ConstraintSystem.gaps
    returns no pair) and LINE continues past its contact, comes back down and
    reaches lambda = 1.  Expected: no crash, end reason 'contact' (the
    'recontact' margin lambda - 1 vanishes), the end bisected to
    lambda - 1 <= 1e-8 (measured 2e-11) with lambda >= 1 at every node,
    every node on the constraints to 1e-10 (Newton stops at 1e-12), and the
    end is another solution of the parent's full contact list, not the
    parent (max displacement > 1e-2): at lambda = 1 the line joins a second
    m = 0 configuration of the same network."""
    sn = SpringNetwork(LINE_PARAMS)
    system = sn.system(parents6[LINE[0]]).with_broken((LINE[1],))
    monkeypatch.setattr(ConstraintSystem, "gaps", lambda self, u: np.array([np.inf]))
    br = sn.trace(system)
    assert br.end_reason == "contact"
    lam = np.array([nd.lam[0] for nd in br.nodes])
    assert lam.max() > 1.3 and np.all(lam >= 1.0)
    assert lam[-1] - 1.0 <= 1e-8
    for nd in br.nodes:
        assert br.system.constraint_error(nd.u, nd.lam) <= 1e-10
    X0, _ = br.system.split(br.nodes[0].u)
    X1, _ = br.system.split(br.nodes[-1].u)
    assert np.abs(X1 - X0).max() > 1e-2
    mg = Tracer(br.system, sn.params).margins(br.nodes[-1].u, br.nodes[-1].lam, True)
    assert mg["tension"] > 1e-3


def test_line_unstable_from_lambda_one_has_one_point(parents6):
    """The other lambda -> 1 edge: a broken contact whose kept network is
    frictionally unstable already at lambda = 1+ (the frictional margin is
    negative at the parent) ends at its first node: end reason 'tension',
    one node (the parent, margin clipped to 0), and a line volume of zero at
    every mu (framework.physics.volumes needs two nodes for a segment)."""
    sn = SpringNetwork(LINE_PARAMS)
    base = sn.system(parents6[1])
    br = sn.trace(base.with_broken((9,)))
    assert br.end_reason == "tension" and len(br.nodes) == 1
    assert br.nodes[0].margin == 0.0 and br.nodes[0].lam[0] == 1.0
    assert Tracer(br.system, sn.params).margins(br.nodes[0].u, [1.0], True)["tension"] < 0.0
    nd = br.nodes[0]
    assert np.all(line_volume([nd.coords[0]], [nd.jac_config], [nd.margin], [0.0], [0.1, 1.0, math.inf]) == 0.0)


# ===========================================================================
# 7. Many rattlers
# ===========================================================================
def ring_with_tail() -> Packing:
    """Four unit disks in a ring that spans the cell along x (each touches
    its two neighbours, 1e-6 overlap) and a tail of three disks stacked on
    ring disk 0: tail disks 1 and 2 have two contacts, the tip one.  With the
    frictional threshold (2) removal takes three rounds (tip, then the
    middle, then the first tail disk) and leaves the ring; with the
    frictionless one (3) nothing is left."""
    s = 1.0 - 1e-6
    box = np.array([4.0 * s, 12.0])
    ring = [[(k + 0.5) * s, 1.0] for k in range(4)]
    tail = [[0.5 * s, 1.0 + k * s] for k in (1, 2, 3)]
    return Packing(np.array(ring + tail), np.ones(7), box)


def test_rattler_removal_is_iterative_and_the_k_core():
    """Expected exactly: frictional threshold 2 -> backbone = the ring (N' = 4,
    N_c = 4 ring contacts, the three tail contacts excluded), z = 2 N_c / N'
    = 2, m = 2N' - 1 - N_c = 3; threshold 3 -> empty backbone (N' = 0, z = 0);
    removal one disk at a time in random order gives the same sets (the
    k-core is unique); the law thresholds are 2 (Cundall-Strack) and 3
    (frictionless), d and d + 1 in 2D."""
    assert (CundallStrack.min_contacts, Frictionless.min_contacts) == (2, 3)
    p = ring_with_tail()
    net, obs = observe(p, CundallStrack.min_contacts)
    assert len(net.pairs) == 7
    np.testing.assert_array_equal(net.alive, [True] * 4 + [False] * 3)
    assert (obs.n_prime, obs.n_contacts, obs.z, obs.saddle_order) == (4, 4, 2.0, 3)
    rounds, alive = 0, np.ones(p.n, dtype=bool)
    while not np.array_equal(alive, net.alive):   # the removal's rounds, by hand
        live = alive[net.pairs[:, 0]] & alive[net.pairs[:, 1]]
        alive &= np.bincount(net.pairs[live].ravel(), minlength=p.n) >= 2
        rounds += 1
    assert rounds == 3
    for seed in range(5):
        np.testing.assert_array_equal(k_core_by_random_order(p.n, net.pairs, 2, np.random.default_rng(seed)),
                                      net.alive)
    net3, obs3 = observe(p, Frictionless.min_contacts)
    assert not net3.alive.any() and (obs3.n_prime, obs3.n_contacts, obs3.z) == (0, 0, 0.0)


def test_half_rattler_packings_count_on_the_backbone(n4, mu_extremes):
    """N = 4 at mu = 1: most packings are a two-disk chain with two rattlers
    (half the disks).  On every packing of cases 1 and 2: rattler removal is
    the k-core with the law's threshold (check_backbone), N_c counts only
    contacts between non-rattlers, z = 2 N_c / N' and m = 2N' - 1 - N_c,
    exactly; a rattler that touches the backbone (a contact with an
    overlap below the minimizer's tolerance) changes neither."""
    halves = 0
    for p in n4[1.0] + n4[1e-3] + mu_extremes[math.inf] + mu_extremes["frictionless"]:
        k = 3 if p.angles is None else 2
        net, obs = observe(p, k)
        check_backbone(net, k)
        both = net.alive[net.pairs[:, 0]] & net.alive[net.pairs[:, 1]]
        assert obs.n_contacts == int(both.sum())
        assert obs.z == 2.0 * obs.n_contacts / obs.n_prime
        assert obs.saddle_order == 2 * obs.n_prime - 1 - obs.n_contacts
        halves += obs.n_prime == p.n // 2
    assert halves >= 20
