"""Spheres in a periodic box: the physics of framework/physics in d = 3.

Physics against physics: crystals whose contacts, packing fraction and
forces are known in closed form (simple cubic, FCC), a zigzag chain whose
friction requirement is tan(theta), counting identities checked against the
rank of the balance matrix, and invariances of q2.  Every tolerance says
where it comes from; "exact" means the arithmetic has no rounding to
accumulate (a sum x + (-x), a permutation of the same numbers).
"""
from __future__ import annotations

import numpy as np
import pytest

from framework.interfaces import ContactLaw
from framework.physics.balance import (BalanceError, balance_problem, check_certificate, friction_ratio,
                                       repair_certificate, tangent_basis)
from framework.physics.histograms import counted_range
from framework.physics.packing import (ContactNetwork, Packing, backbone_mask, box_for_fraction,
                                       distance_matrix, find_contacts, frictional_isostatic_contacts,
                                       image_shifts, isostatic_contacts, max_saddle_order, minimum_image,
                                       observe, packing_fraction, q2_invariant, rattler_threshold, spectrum)
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless

from conftest import run_doc_examples
from packing_factory import fcc_packing as fcc
from packing_factory import harmonic_contact_forces, harmonic_gradient, jammed_onset_packing

EPS = np.finfo(np.float64).eps


# --------------------------------------------------------------------------
# configurations with known answers
# --------------------------------------------------------------------------
def zigzag(n: int = 6, theta: float = 0.3, r: float = 0.999) -> Packing:
    """A closed zigzag chain of n unit spheres along x, alternately at y = +-h,
    neighbours at distance r < 1 whose normals make angle theta with x; it
    closes through the periodic boundary in x.  Each sphere has exactly two
    contacts."""
    dx, h = r * np.cos(theta), 0.5 * r * np.sin(theta)
    pos = np.array([[k * dx, 1.5 + (h if k % 2 else -h), 1.5] for k in range(n)])
    return Packing(pos, np.ones(n), np.array([n * dx, 3.0, 3.0]))


def random_spheres(n: int, phi: float, seed: int, box_scale: float = 1.0) -> Packing:
    """Bidisperse spheres at random positions (no relaxation): many overlaps,
    a generic contact geometry."""
    rng = np.random.default_rng(seed)
    d = np.where(np.arange(n) < n // 2, 1.0, 1.4)
    box = box_for_fraction(d, phi, d=3) * box_scale
    return Packing(rng.random((n, 3)) * box, d, box)


def rotation_z90() -> np.ndarray:
    """A symmetry of the cube: 90 degrees about z (an exact permutation with a sign)."""
    return np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------
# Packing, packing fraction, contacts
# --------------------------------------------------------------------------
def test_a_3d_packing_takes_its_dimension_from_the_positions():
    p = fcc(1)
    assert p.d == 3 and p.box.shape == (3,)
    assert Packing(p.positions, p.diameters, 2.0).box.tolist() == [2.0, 2.0, 2.0]   # scalar box broadcasts
    Packing(p.positions, p.diameters, p.box, angles=np.zeros((4, 3)),
            history={"pairs": np.array([[0, 1]]), "shifts": np.zeros((1, 3), np.int64), "u_t": np.zeros((1, 3))})
    with pytest.raises(ValueError, match="rotation vector"):
        Packing(p.positions, p.diameters, p.box, angles=np.zeros(4))
    with pytest.raises(ValueError, match="u_t"):
        Packing(p.positions, p.diameters, p.box,
                history={"pairs": np.array([[0, 1]]), "shifts": np.zeros((1, 3), np.int64), "u_t": np.zeros(1)})
    with pytest.raises(ValueError, match="shifts"):
        Packing(p.positions, p.diameters, p.box, contact_forces={"shifts": np.zeros((1, 2), np.int64)})
    with pytest.raises(ValueError, match=r"\(N, 2\) or \(N, 3\)"):
        Packing(np.zeros((4, 4)), np.ones(4), np.ones(4))


def test_packing_fraction_of_a_simple_cubic_crystal_is_pi_over_6():
    """Eight unit spheres on a cubic lattice of spacing 1 in a cube of side 2:
    phi = 8 (pi/6) / 8 = pi/6.  Tolerance: a handful of roundings (sum, three
    products, two divisions), 8 eps relative."""
    pos = np.array([(i, j, k) for i in range(2) for j in range(2) for k in range(2)], dtype=float)
    p = Packing(pos, np.ones(8), np.full(3, 2.0))
    assert p.phi == pytest.approx(np.pi / 6.0, rel=8 * EPS)
    # and the cube box_for_fraction gives back that side
    np.testing.assert_allclose(box_for_fraction(np.ones(8), np.pi / 6.0, d=3), [2.0, 2.0, 2.0], rtol=8 * EPS)
    # 2D is unchanged: the same formula as ever
    assert packing_fraction(np.ones(4), np.array([2.0, 2.0])) == np.pi * 4 / 4.0 / 4.0


def test_fcc_contacts_are_twelve_per_sphere_and_its_packing_fraction_is_known():
    """FCC: z = 12, N_c = 6N, phi = pi / (3 sqrt 2 (1 - squeeze)^3); the
    one-cell crystal (N = 4, side 1.41 < 2 sigma) finds all 12 neighbours as
    images of the other three: each pair touches through 4 images."""
    for cells in (1, 2):
        p = fcc(cells)
        net = ContactNetwork.from_packing(p, rattler_threshold(3, frictional=False))
        assert len(net.pairs) == 6 * p.n and net.n_contacts == 6 * p.n and net.z == 12.0
        assert np.all(np.bincount(net.pairs.ravel(), minlength=p.n) == 12)
        np.testing.assert_allclose(net.distances, np.sqrt(2.0) * (1 - 1e-3) / np.sqrt(2.0), rtol=4 * EPS)
        assert p.phi == pytest.approx(np.pi / (3.0 * np.sqrt(2.0) * (1 - 1e-3) ** 3), rel=16 * EPS)
    small = ContactNetwork.from_packing(fcc(1), 4)
    pairs, counts = np.unique(small.pairs, axis=0, return_counts=True)
    assert len(pairs) == 6 and np.all(counts == 4) and small.shifts.shape == (24, 3)
    assert len(np.unique(np.concatenate([small.pairs, small.shifts], axis=1), axis=0)) == 24


@pytest.mark.parametrize("seed", [0, 1])
def test_3d_contacts_match_brute_force_over_all_27_images(seed):
    """A cell barely larger than the largest sphere (side 1.6 < 2 max s_ij):
    contacts through every image shift, against a loop over all 27."""
    rng = np.random.default_rng(seed)
    d = np.array([1.0, 1.0, 1.4, 1.4, 1.0, 1.4])
    box = np.array([1.6, 1.7, 1.8])
    pos = rng.random((6, 3)) * box
    pairs, shifts, branch, dist = find_contacts(pos, d, box)
    want = set()
    for i in range(6):
        for j in range(i + 1, 6):
            base = minimum_image(pos[j] - pos[i], box)
            for sh in image_shifts(3):
                r = base + sh * box
                if np.sqrt(r @ r) < 0.5 * (d[i] + d[j]):
                    want.add((i, j) + tuple(int(v) for v in sh))
    got = {tuple(int(v) for v in row) for row in np.concatenate([pairs, shifts], axis=1)}
    assert got == want and len(got) > 6
    assert len(image_shifts(3)) == 27 and image_shifts(3)[13].tolist() == [0, 0, 0]
    # branch vectors and distances agree with the shift (exact: the same operations)
    np.testing.assert_array_equal(branch, minimum_image(pos[pairs[:, 1]] - pos[pairs[:, 0]], box) + shifts * box)
    np.testing.assert_allclose(dist, np.linalg.norm(branch, axis=1), rtol=2 * EPS)


# --------------------------------------------------------------------------
# counting
# --------------------------------------------------------------------------
def test_isostatic_counts_in_two_and_three_dimensions():
    for n_prime in range(2, 60):
        assert isostatic_contacts(n_prime, 2) == 2 * n_prime - 1
        assert isostatic_contacts(n_prime, 3) == 3 * n_prime - 2
        assert frictional_isostatic_contacts(n_prime, 2) == -(-(3 * n_prime - 1) // 2)
        assert frictional_isostatic_contacts(n_prime, 3) == 2 * n_prime      # ceil(2N' - 2/3)
        assert max_saddle_order(n_prime, 2) == (n_prime - 1) // 2             # the paper's m_max
        assert max_saddle_order(n_prime, 3) == n_prime - 2
        assert counted_range(n_prime, 3) == (3 * n_prime - 2, n_prime - 2)
        # z of the frictional count -> d + 1 with the periodic correction, before rounding up
        for d in (2, 3):
            exact = ((d * (d + 1) // 2) * n_prime - d + 1) / d
            assert frictional_isostatic_contacts(n_prime, d) == np.ceil(exact - 1e-12)
            assert 2 * exact / n_prime == pytest.approx(d + 1 - 2 * (d - 1) / (d * n_prime), rel=1e-14)
    assert isostatic_contacts(0, 3) == frictional_isostatic_contacts(0, 3) == 0


def test_rattler_thresholds_by_dimension_and_law():
    assert [rattler_threshold(d, False) for d in (2, 3)] == [3, 4]
    assert [rattler_threshold(d, True) for d in (2, 3)] == [2, 2]
    # the law's 2D attribute is unchanged; the method gives the threshold in d
    assert (Frictionless.min_contacts, CundallStrack.min_contacts) == (3, 2)
    assert [Frictionless.min_contacts_in(d) for d in (2, 3)] == [3, 4]
    assert [CundallStrack.min_contacts_in(d) for d in (2, 3)] == [2, 2]

    class Sticky(Frictionless):          # a law with its own 2D threshold keeps it in 2D
        min_contacts = 5
    assert Sticky.min_contacts_in(2) == 5 and Sticky.min_contacts_in(3) == 4
    assert ContactLaw.min_contacts_in(3) == 4
    with pytest.raises(ValueError, match="2 or 3"):
        Frictionless.min_contacts_in(4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rank_of_the_3d_balance_matrix_is_what_counting_says(seed):
    """Generic random geometry (unrelaxed overlapping spheres).  Frictional
    backbone at phi = 0.55: rank = 6N' - 3 - s (the d translations and the s
    free spins, here 2 to 4 of them); frictionless backbone at phi = 1.0,
    dense enough to be rigid: rank = 3N' - 3.  So the self-stresses number
    3 N_c - rank, and N_c^f is the fewest contacts that leave one.  (A
    sparse unrelaxed frictionless network may have floppy modes and a lower
    rank: counting bounds the rank, rigidity attains it.)"""
    net = ContactNetwork.from_packing(random_spheres(24, 0.55, seed), 2)
    prob = balance_problem(net, require_connected=False)
    assert prob.matrix.shape == (6 * net.n_prime, 3 * net.n_contacts)
    assert net.free_spins >= 2
    assert prob.rank() == 6 * net.n_prime - 3 - net.free_spins
    assert net.frictional_isostatic_contacts == -(-(6 * net.n_prime - 2 - net.free_spins) // 3)
    assert net.max_saddle_order == net.isostatic_contacts - net.frictional_isostatic_contacts
    fl = ContactNetwork.from_packing(random_spheres(24, 1.0, seed), 4)
    fprob = balance_problem(fl, frictional=False, require_connected=False)
    assert fprob.matrix.shape == (3 * fl.n_prime, fl.n_contacts) and fl.n_contacts > 3 * fl.n_prime
    assert fprob.rank() == 3 * fl.n_prime - 3


@pytest.fixture(scope="module")
def onset_spheres():
    """Frictionless spheres at jamming onset (tests/packing_factory.py: harmonic
    L-BFGS, bisection in phi to V/N in [1e-13, 4e-13]), N = 16, three seeds;
    about half a second each."""
    return [jammed_onset_packing(16, seed, d=3) for seed in range(3)]


def test_3d_jamming_onset_packings_are_isostatic_with_the_periodic_count(onset_spheres):
    """Physics against counting: frictionless spheres at jamming onset have
    exactly N_c = N_c^0 = 3N' - 2 backbone contacts (m = 0; measured N' = 15,
    14, 16), the balance matrix has rank 3N' - 3 (three translations) and
    a single self-stress, and the harmonic contact forces are that
    self-stress up to the relaxation's remaining gradient: the balance
    matrix applied to them is minus the energy gradient of the harmonic
    potential, particle by particle (the same O(1e-6) terms summed in
    another order: 1e-20 absolute).  L-BFGS stops with |grad V| ~ 1e-11
    against forces ~1e-6, so their certificate residual is ~1e-5 (measured
    <= 1.3e-5, asserted < 1e-4)."""
    for p in onset_spheres:
        net, obs = observe(p, rattler_threshold(3, frictional=False))
        assert p.d == 3 and 0.60 < p.phi < 0.66
        assert obs.n_contacts == net.isostatic_contacts == 3 * obs.n_prime - 2 and obs.saddle_order == 0
        assert len(net.pairs) == net.n_contacts              # the rattlers touch nothing
        prob = balance_problem(net, frictional=False)
        assert prob.rank() == 3 * obs.n_prime - 3 and prob.null_space().shape[1] == 1
        cf = harmonic_contact_forces(p)
        grad = harmonic_gradient(p)[prob.disks]              # (N', 3)
        np.testing.assert_allclose(prob.matrix @ prob.gather(cf["f_n"]), -grad.T.ravel(), rtol=0, atol=1e-20)
        cert = check_certificate(net, cf["f_n"], np.zeros((len(net.pairs), 3)))
        assert cert.residual < 1e-4 and cert.proves(0.0, residual_tol=1e-4)


def test_a_sphere_with_two_contacts_spins_freely_about_its_chord():
    """Zigzag chain: every sphere has two contacts, with arms a1, a2 from its
    centre to the contact points and forces F1, F2 on it.  Its torque about
    the chord u = a2 - a1 holds identically: u . tau - u . (a1 x F) =
    u . (u x F2) = 0, so the row weights (u on its torque rows, -(u x a1) on
    its force rows) are a left null vector of the balance matrix (the rank
    count 6N' - 3 - s of the random networks above).  The chain itself has
    18 unknowns and one self-stress (compression along it).  Tolerance:
    entries O(1), six products summed per column, 1e-14."""
    p = zigzag(6)
    net = ContactNetwork.from_packing(p, 2)
    assert net.n_prime == 6 and net.free_spins == 6
    prob = balance_problem(net)
    assert prob.null_space().shape == (18, 1)
    nd, pairs = prob.n_disks, net.pairs[prob.contacts]
    for local, sphere in enumerate(prob.disks):
        mine = [c for c in range(prob.k) if sphere in pairs[c]]
        arms = [0.5 * prob.normals[c] * (1.0 if pairs[c][0] == sphere else -1.0) for c in mine]
        u = arms[1] - arms[0]
        row = np.zeros(prob.matrix.shape[0])
        row[[(3 + comp) * nd + local for comp in range(3)]] = u
        row[[comp * nd + local for comp in range(3)]] = -np.cross(u, arms[0])
        assert np.max(np.abs(row @ prob.dense)) < 1e-14
    # frictionless spheres need four contacts: the chain is all rattlers then
    assert ContactNetwork.from_packing(p, rattler_threshold(3, frictional=False)).n_prime == 0


# --------------------------------------------------------------------------
# rattlers
# --------------------------------------------------------------------------
def fcc_with_a_guest() -> tuple[Packing, int]:
    """The 32-sphere FCC crystal with a small guest sphere near the
    tetrahedral hole at (1/4, 1/4, 1/4) a, moved towards the face of three of
    its four hosts so that it touches exactly those three."""
    host = fcc(2)
    a = host.box[0] / 2
    site = np.array([0.25, 0.25, 0.25]) * a + 0.06 * a * np.ones(3) / np.sqrt(3.0)
    dist = np.sort(np.linalg.norm(minimum_image(host.positions - site, host.box), axis=1))
    guest = 2.0 * (0.5 * (dist[2] + dist[3])) - 1.0        # contact distance between the 3rd and 4th host
    p = Packing(np.vstack([host.positions, site]), np.append(host.diameters, guest), host.box)
    return p, host.n


def test_a_sphere_with_three_contacts_rattles_without_friction_but_not_with_it():
    """Frictionless spheres need d + 1 = 4 contacts (three normals through the
    centre span only a cone's worth of directions: no positive combination
    of them vanishes unless they are coplanar), frictional ones 2."""
    p, guest = fcc_with_a_guest()
    pairs, _, _, _ = find_contacts(p.positions, p.diameters, p.box)
    assert np.bincount(pairs.ravel(), minlength=p.n)[guest] == 3
    frictionless = ContactNetwork.from_packing(p)            # default: d + 1 = 4 in 3D
    assert frictionless.min_contacts == 4 and not frictionless.alive[guest] and frictionless.n_prime == 32
    assert frictionless.n_contacts == 192                     # the crystal's, the guest's left out
    assert ContactNetwork.from_packing(p, rattler_threshold(3, True)).alive[guest]
    # in 2D's threshold (3) the guest would count: the threshold is the dimension's
    assert ContactNetwork.from_packing(p, 3).alive[guest]


def k_core_one_at_a_time(n, pairs, k, rng) -> np.ndarray:
    """Reference: remove one particle with fewer than k live contacts at a
    time, in random order (the k-core does not depend on the order)."""
    alive = np.ones(n, dtype=bool)
    while True:
        live = pairs[alive[pairs[:, 0]] & alive[pairs[:, 1]]]
        deg = np.bincount(live.ravel(), minlength=n)
        low = np.flatnonzero(alive & (deg < k))
        if low.size == 0:
            return alive
        alive[rng.choice(low)] = False


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_3d_rattler_removal_is_iterative_and_order_free(seed):
    p = random_spheres(40, 0.5, seed)
    pairs, _, _, _ = find_contacts(p.positions, p.diameters, p.box)
    one_pass = np.bincount(pairs.ravel(), minlength=p.n) >= 4
    got = backbone_mask(p.n, pairs, 4)
    np.testing.assert_array_equal(got, k_core_one_at_a_time(p.n, pairs, 4, np.random.default_rng(seed)))
    assert np.any(one_pass & ~got)         # some particle lost its place only after a neighbour left


# --------------------------------------------------------------------------
# q2 and the spectrum
# --------------------------------------------------------------------------
def test_q2_and_spectrum_are_invariant_under_cubic_rotation_translation_and_relabelling():
    """In a cube the lattice of images is mapped onto itself by a 90-degree
    rotation, so minimum-image distances are unchanged.  Tolerance: the
    distances change by the rounding of the wrapped coordinates (~L eps),
    q2 sums N^2 of their squares: 1e-12 relative; eigenvalues 1e-12 of the
    largest."""
    rng = np.random.default_rng(4)
    p = random_spheres(20, 0.3, 4)
    box = p.box
    dm = distance_matrix(p.positions, box)
    q2, spec = q2_invariant(dm), spectrum(dm)
    moved = [np.mod(p.positions @ rotation_z90().T, box),
             np.mod(p.positions + rng.random(3) * box, box),
             p.positions[rng.permutation(p.n)]]
    for pos in moved:
        d2 = distance_matrix(pos, box)
        assert q2_invariant(d2) == pytest.approx(q2, rel=1e-12)
        np.testing.assert_allclose(spectrum(d2), spec, rtol=0, atol=1e-12 * np.max(np.abs(spec)))
    # q2 is a real invariant: another configuration has another value
    assert q2_invariant(distance_matrix(random_spheres(20, 0.3, 5).positions, box)) != pytest.approx(q2, rel=1e-6)


def test_observe_in_3d_counts_on_the_backbone():
    p, guest = fcc_with_a_guest()
    net, obs = observe(p, 4)
    assert (obs.n, obs.n_prime, obs.n_contacts) == (33, 32, 192)
    assert obs.saddle_order == 3 * 32 - 2 - 192 and obs.z == 12.0 and obs.spectrum.shape == (32,)
    assert obs.phi == p.phi


# --------------------------------------------------------------------------
# the balance system
# --------------------------------------------------------------------------
def test_tangent_basis_is_orthonormal_right_handed_and_deterministic():
    """Duff et al. (2017): accurate for every normal, including n = -z and
    normals a hair from it.  Tolerance: a few roundings per component, 4 eps."""
    rng = np.random.default_rng(0)
    n = rng.normal(size=(500, 3))
    n = np.vstack([n, [[0, 0, 1], [0, 0, -1], [1e-9, 0, -1], [0, -1e-12, -1], [1, 0, 0], [1, 0, -0.0], [-0.0, -1.0, -0.0]]])
    n = n / np.linalg.norm(n, axis=1)[:, None]
    t = tangent_basis(n)
    assert t.shape == (len(n), 2, 3)
    frame = np.concatenate([n[:, None, :], t], axis=1)          # rows n, t1, t2
    np.testing.assert_allclose(frame @ frame.transpose(0, 2, 1), np.broadcast_to(np.eye(3), frame.shape),
                               atol=4 * EPS)
    np.testing.assert_allclose(np.cross(n, t[:, 0]), t[:, 1], atol=4 * EPS)
    np.testing.assert_array_equal(tangent_basis(n), t)
    # 2D is t = (-n_y, n_x), as it always was
    np.testing.assert_array_equal(tangent_basis(np.array([[0.6, 0.8]])), [[[-0.8, 0.6]]])


def test_compressed_fcc_with_equal_normal_forces_is_balanced_with_the_counted_rank():
    """Every contact of the FCC crystal carries the same normal force (its
    twelve normals cancel in pairs), no tangential force.  Rank from counting:
    frictionless 3N - 3 of 6N unknowns, frictional 6N - 3 of 18N: the crystal
    is rigid, with only the three translations as zero modes.  Residual:
    sums of twelve unit vectors, 1e-14."""
    p = fcc(2)
    net = ContactNetwork.from_packing(p, 4)
    prob = balance_problem(net)
    fl = balance_problem(net, frictional=False)
    assert prob.matrix.shape == (6 * 32, 3 * 192) and fl.matrix.shape == (3 * 32, 192)
    assert prob.rank() == 6 * 32 - 3 and fl.rank() == 3 * 32 - 3
    fn, ft = np.ones(192), np.zeros((192, 3))
    assert np.max(np.abs(prob.matrix @ prob.gather(fn, ft))) < 1e-14
    assert np.max(np.abs(fl.matrix @ fl.gather(fn))) < 1e-14
    cert = check_certificate(net, fn, ft)
    assert cert.proves(0.0) and cert.residual < 1e-14 and cert.max_ratio == 0.0
    # self-stresses: 192 - 93 frictionless, 576 - 189 with friction
    assert fl.null_space().shape[1] == 192 - 93


def test_newton_third_law_every_column_sums_to_zero_force():
    """Each contact's force enters its two particles as +f and -f: the force
    rows of every column sum to zero exactly (x + (-x) = 0 in floating point).
    Its torques on i and j are -(d/2) n x F_t with each particle's own radius."""
    p = random_spheres(16, 0.6, 3)
    net = ContactNetwork.from_packing(p, 2)
    prob = balance_problem(net, require_connected=False)
    a, nd, k = prob.dense, prob.n_disks, prob.k
    forces = a[:3 * nd].reshape(3, nd, -1).sum(axis=1)
    assert np.all(forces == 0.0)
    torque = a[3 * nd:].reshape(3, nd, -1)
    local = {int(s): c for c, s in enumerate(prob.disks)}
    pairs = net.pairs[prob.contacts]
    d = p.diameters
    t = prob.tangents
    for c in range(k):
        i, j = local[int(pairs[c, 0])], local[int(pairs[c, 1])]
        for comp in range(2):
            want = -np.cross(prob.normals[c], t[c, comp])     # per unit radius
            col = (1 + comp) * k + c
            np.testing.assert_allclose(torque[:, i, col], 0.5 * d[pairs[c, 0]] * want, atol=4 * EPS)
            np.testing.assert_allclose(torque[:, j, col], 0.5 * d[pairs[c, 1]] * want, atol=4 * EPS)
        assert np.all(torque[:, :, c] == 0.0)                 # normal forces pass through the centres


def test_coulomb_check_uses_the_euclidean_norm_of_the_tangential_vector():
    """Zigzag chain under compression P along x: at each contact f_n = P cos
    theta and |f_t| = P sin theta, so the forces balance and need exactly
    mu = tan theta (a cone, not a box: with f_t split over t1 and t2 the
    largest component or the sum of components would say otherwise).
    Tolerances: a few roundings of O(1) numbers, 1e-14."""
    theta = 0.3
    p = zigzag(6, theta)
    net = ContactNetwork.from_packing(p, 2)
    along = np.sign(net.normals[:, 0])[:, None] * np.array([1.0, 0.0, 0.0])    # the push on j, P = 1
    fn = np.einsum("kc,kc->k", along, net.normals)
    ft = along - fn[:, None] * net.normals
    np.testing.assert_allclose(fn, np.cos(theta), rtol=1e-14)
    cert = check_certificate(net, fn, ft)
    assert cert.residual < 1e-14 and cert.max_ratio == pytest.approx(np.tan(theta), rel=1e-14)
    assert cert.proves(np.tan(theta) * (1 + 1e-12)) and not cert.proves(np.tan(theta) * (1 - 1e-12))
    assert friction_ratio(fn, ft) == pytest.approx(np.tan(theta), rel=1e-14)
    comps = np.einsum("kc,kac->ka", ft, tangent_basis(net.normals))
    # the largest component understates |f_t| here: a box check would pass forces the cone refuses
    assert np.all(np.abs(comps).max(axis=1) < 0.99 * np.linalg.norm(ft, axis=1))
    assert friction_ratio(fn, comps) == pytest.approx(np.tan(theta), rel=1e-14)   # basis components: same norm
    # a "tangential" force with a part along n is not one: the residual says so
    bad = ft + 1e-3 * net.normals
    assert check_certificate(net, fn, bad).residual >= 1e-3 * (1 - 1e-12) / np.max(fn)
    # and a wrong shape is refused
    with pytest.raises(ValueError, match=r"\(6, 3\)"):
        check_certificate(net, fn, fn)


def test_split_and_gather_round_trip_in_3d_and_repair_removes_noise():
    """split takes basis components to lab vectors, gather back (1e-15: two
    roundings of O(1) products).  repair_certificate makes noisy balanced
    forces exactly balanced again (LSQR to 1e-16; the correction stays at
    the noise level, 1e-9)."""
    p = fcc(2)
    net = ContactNetwork.from_packing(p, 4)
    prob = balance_problem(net)
    rng = np.random.default_rng(1)
    f = rng.normal(size=prob.n_unknowns)
    fn, ft = prob.split(f)
    assert fn.shape == (192,) and ft.shape == (192, 3)
    np.testing.assert_allclose(np.einsum("kc,kc->k", ft, net.normals), 0.0, atol=1e-15)
    np.testing.assert_allclose(prob.gather(fn, ft), f, rtol=0, atol=1e-15 * np.max(np.abs(f)))
    exact = np.concatenate([np.ones(192), np.zeros(384)])
    noisy = exact + 1e-9 * rng.normal(size=exact.size)
    assert np.max(np.abs(prob.matrix @ noisy)) > 1e-10
    fixed = repair_certificate(prob, noisy, 1e-6)
    assert np.max(np.abs(prob.matrix @ fixed)) < 1e-13
    assert np.max(np.abs(fixed - exact)) < 1e-8
    cert = check_certificate(net, *prob.split(fixed))
    assert cert.residual < 1e-13 and cert.max_ratio < 1e-8


def test_an_empty_3d_backbone_is_a_clear_error():
    with pytest.raises(BalanceError, match="empty backbone"):
        balance_problem(ContactNetwork.from_packing(zigzag(6), 4))


def test_the_example_of_docs_dimension_runs():
    run_doc_examples("dimension.md")


@pytest.mark.parametrize("name", ["lp"])
def test_a_2d_stability_estimator_refuses_a_3d_network_by_name(name):
    from framework.plugins import default_registry

    est = default_registry().get("stability", name)()
    assert est.dimensions == (2,)
    with pytest.raises(ValueError, match=f"{name!r} solves d in \\(2,\\), not a 3D network"):
        est.mu_min(ContactNetwork.from_packing(zigzag(6), 2))
