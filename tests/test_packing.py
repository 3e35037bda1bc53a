"""Geometry of the periodic cell: contacts, rattlers, counts and invariants."""
import numpy as np
import pytest

from framework.physics.packing import (ContactNetwork, Packing, backbone_mask, bidisperse_diameters, box_for_fraction,
                               distance_matrix, find_contacts, group_distinct, minimum_image, observe,
                               q2_invariant, spectrum)


def brute_force_contacts(pos, diam, box):
    """Every image in a 5x5 block, no cleverness: the reference."""
    out = set()
    n = len(pos)
    for i in range(n):
        for j in range(i + 1, n):
            base = minimum_image(pos[j] - pos[i], box)
            for a in range(-2, 3):
                for b in range(-2, 3):
                    d = np.hypot(*(base + np.array([a, b]) * box))
                    if d < 0.5 * (diam[i] + diam[j]):
                        out.add((i, j, a, b))
    return out


@pytest.mark.parametrize("n, phi", [(4, 0.86), (6, 0.9), (30, 0.85)])
def test_contacts_match_brute_force_including_second_images(n, phi, rng):
    # N = 4 at phi = 0.86 has a cell side (2.3) below 2 s_max (2.8): one pair
    # can touch through two images, which must be two contacts
    diam = bidisperse_diameters(n)
    box = box_for_fraction(diam, phi)
    for _ in range(20):
        pos = rng.random((n, 2)) * box
        pairs, shifts, branch, dist = find_contacts(pos, diam, box)
        got = {(int(i), int(j), int(a), int(b)) for (i, j), (a, b) in zip(pairs, shifts)}
        assert got == brute_force_contacts(pos, diam, box)
        np.testing.assert_allclose(np.hypot(branch[:, 0], branch[:, 1]), dist, rtol=1e-14)


def test_two_image_contact_exists_in_small_cell():
    diam = np.array([1.4, 1.4])
    box = np.array([2.5, 10.0])
    pos = np.array([[0.0, 0.0], [1.25, 0.0]])  # touches through +x and -x images
    pairs, shifts, _, dist = find_contacts(pos, diam, box)
    assert sorted(map(tuple, shifts.tolist())) == [(-1, 0), (0, 0)]
    np.testing.assert_allclose(dist, 1.25)


def test_rattlers_removed_iteratively():
    # disk 3 has two contacts (0, 4); disk 4 then has only disk 3 and 2 ... chain collapses
    pairs = np.array([[0, 1], [0, 2], [1, 2], [0, 3], [1, 3], [2, 3], [3, 4], [4, 5]])
    alive = backbone_mask(6, pairs, 3)
    # 0,1,2,3 form a complete graph (3 contacts each); 4 has 2, 5 has 1 -> removed
    assert alive.tolist() == [True, True, True, True, False, False]
    alive2 = backbone_mask(6, pairs, 2)
    # frictional threshold: 5 has one contact and goes; then 4 has one and goes
    assert alive2.tolist() == [True, True, True, True, False, False]
    chain = np.array([[0, 1], [1, 2], [2, 3]])
    assert not backbone_mask(4, chain, 2).any()  # a chain unravels completely


def test_counts_of_network():
    pos = np.zeros((4, 2))
    pk = Packing(pos, np.ones(4), np.array([10.0, 10.0]))
    net = ContactNetwork(pk.positions, pk.diameters, pk.box, np.array([[0, 1], [0, 2], [1, 2], [0, 3], [1, 3], [2, 3]]),
                         np.zeros((6, 2), int), np.ones((6, 2)), np.ones(6), np.ones(4, bool), 3)
    assert (net.n_prime, net.n_contacts, net.isostatic_contacts, net.saddle_order) == (4, 6, 7, 1)
    assert net.z == pytest.approx(3.0)


def _random_packing(rng, n=10):
    diam = bidisperse_diameters(n)
    box = box_for_fraction(diam, 0.8)
    return rng.random((n, 2)) * box, box


def test_q2_invariant_under_translation_rotation_reflection_relabelling(rng):
    pos, box = _random_packing(rng)
    q = q2_invariant(distance_matrix(pos, box))
    spec = spectrum(distance_matrix(pos, box))
    L = box[0]
    moved = np.mod(pos + rng.random(2) * box, box)                # translation (with wrap)
    rotated = np.mod(np.stack([pos[:, 1], -pos[:, 0]], 1), L)     # 90 degrees: a symmetry of the square cell
    mirrored = np.mod(np.stack([-pos[:, 0], pos[:, 1]], 1), L)    # reflection
    perm = rng.permutation(len(pos))
    for other in (moved, rotated, mirrored, pos[perm]):
        dm = distance_matrix(other, box)
        # sums of ~100 distances of O(1): round-off ~1e-13 relative
        assert q2_invariant(dm) == pytest.approx(q, rel=1e-12)
        np.testing.assert_allclose(spectrum(dm), spec, atol=1e-10)
    # and it is not a constant: moving one disk changes it
    pos2 = pos.copy()
    pos2[0] += 0.3
    assert abs(q2_invariant(distance_matrix(pos2, box)) - q) > 1e-3


def test_q2_matches_definition(rng):
    pos, box = _random_packing(rng, 6)
    d = distance_matrix(pos, box)
    assert q2_invariant(d) == pytest.approx((np.trace(d) ** 2 - np.trace(d @ d)) / 2)
    assert q2_invariant(d) == pytest.approx(-np.sum(np.triu(d, 1) ** 2))  # tr D = 0


def test_group_distinct_merges_within_tolerance_only():
    s = [np.array([1.0, 2.0]), np.array([1.0, 2.0 + 1e-7]), np.array([1.0, 2.1]), np.array([1.0, 2.0])]
    labels = group_distinct(np.array([0.8, 0.8 + 1e-8, 0.8, 0.81]), s, np.array([6, 6, 6, 6]))
    assert labels.tolist() == [0, 0, 1, 2]
    labels = group_distinct(np.array([0.8, 0.8]), s[:2], np.array([6, 5]))
    assert labels.tolist() == [0, 1]  # a rattler more is another packing


def test_bidisperse_rejects_odd_n():
    with pytest.raises(ValueError, match="even"):
        bidisperse_diameters(7)


def test_observe_uses_backbone_only(rng):
    diam = bidisperse_diameters(6)
    box = box_for_fraction(diam, 0.3)
    pos = rng.random((6, 2)) * box
    net, obs = observe(Packing(pos, diam, box), 3)
    assert obs.n_prime == net.n_prime
    assert obs.spectrum.shape == (obs.n_prime,)


def _square_with_rattlers():
    """K4 of unit disks (corners of a 0.5 square: every pair overlaps), disk 4
    overlapping exactly disks 0 and 1, disk 5 touching nothing, in a cell
    too large for images: by hand, the frictionless backbone is the K4 (disk 4
    has 2 < 3 contacts), the frictional one adds disk 4 (2 >= 2)."""
    pos = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5], [0.5, 0.5], [0.25, -0.8], [5.0, 5.0]]) + 2.0
    return Packing(pos, np.ones(6), np.array([10.0, 10.0]))


def test_isostatic_count_and_m_by_hand_with_rattlers():
    p = _square_with_rattlers()
    net, obs = observe(p, 3)                 # frictionless: N' = 4, N_c = 6, N_c^0 = 2 N' - 1 = 7
    assert (net.n_prime, net.n_contacts, net.isostatic_contacts, net.saddle_order) == (4, 6, 7, 1)
    assert net.z == pytest.approx(3.0) and obs.spectrum.shape == (4,)
    net, obs = observe(p, 2)                 # frictional: N' = 5, N_c = 8, N_c^0 = 9 (not 2N - 1 = 11)
    assert (net.n_prime, net.n_contacts, net.isostatic_contacts, net.saddle_order) == (5, 8, 9, 1)
    assert net.z == pytest.approx(16 / 5)


def test_q2_ignores_where_a_rattler_sits():
    p = _square_with_rattlers()
    _, obs = observe(p, 3)
    moved = p.positions.copy()
    moved[5] = [8.0, 3.0]                    # the isolated disk elsewhere, still touching nothing
    _, obs_moved = observe(p.with_(positions=moved), 3)
    assert obs_moved.q2 == obs.q2            # the backbone's distances only, bit for bit
    np.testing.assert_array_equal(obs_moved.spectrum, obs.spectrum)
    # over all disks it would not be: the rattler's distances enter
    assert q2_invariant(distance_matrix(moved, p.box)) != q2_invariant(distance_matrix(p.positions, p.box))


def _numpy_contacts(positions, diameters, box):
    """find_contacts as numpy arrays over all pairs and images, sorted by lexsort
    (the form find_contacts had before its 2D loop; the 3D path still is this)."""
    from framework.physics.packing import image_shifts, row_norms
    n, d = positions.shape
    i, j = np.triu_indices(n, k=1)
    dr = minimum_image(positions[j] - positions[i], box)
    s = 0.5 * (diameters[i] + diameters[j])
    shifts = image_shifts(d)
    if np.min(box) >= 2.0 * np.max(s):
        shifts = shifts[len(shifts) // 2:len(shifts) // 2 + 1]
    out = [[], [], [], []]
    for sh in shifts:
        b = dr + sh * box
        dist = row_norms(b)
        hit = dist < s
        out[0].append(np.stack([i[hit], j[hit]], axis=1))
        out[1].append(np.broadcast_to(sh, (int(hit.sum()), d)))
        out[2].append(b[hit])
        out[3].append(dist[hit])
    pairs, shifts_hit, branch, dist = (np.concatenate(x) for x in out)
    order = np.lexsort(tuple(shifts_hit[:, c] for c in reversed(range(d))) + (pairs[:, 1], pairs[:, 0]))
    return pairs[order].astype(np.int64), shifts_hit[order].astype(np.int64), branch[order], dist[order]


@pytest.mark.parametrize("seed", range(6))
def test_find_contacts_2d_loop_is_the_numpy_form_bit_for_bit(seed):
    # random bidisperse states from dilute to overcompressed, in square and
    # rectangular cells small enough that every image is searched (N = 2-8) and
    # large enough that only the minimum image is, positions also outside the
    # cell: the same pairs, shifts, branch vectors and distances to the last bit
    rng = np.random.default_rng(seed)
    checked = 0
    for t in range(300):
        n = int(rng.integers(2, 9)) if t % 2 else int(rng.integers(2, 60))
        diam = np.where(rng.random(n) < 0.5, 1.0, 1.4)
        length = (np.sum(np.pi * diam ** 2 / 4) / rng.uniform(0.3, 0.95)) ** 0.5
        box = length * (rng.uniform(0.85, 1.15, 2) if t % 3 == 0 else np.ones(2))
        if box.min() <= diam.max():
            continue
        pos = rng.random((n, 2)) * box * (1.6 if t % 5 == 0 else 1.0) - (0.3 * box if t % 7 == 0 else 0.0)
        got, want = find_contacts(pos, diam, box), _numpy_contacts(pos, diam, box)
        for a, b in zip(got, want):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        checked += len(got[0])
    assert checked > 1000


def test_find_contacts_of_one_disk_is_empty():
    pairs, shifts, branch, dist = find_contacts(np.array([[0.5, 0.5]]), np.array([1.0]), np.array([2.0, 2.0]))
    assert pairs.shape == (0, 2) and shifts.shape == (0, 2) and branch.shape == (0, 2) and dist.shape == (0,)


def test_importing_the_packing_module_does_not_import_numba():
    # every CLI command imports framework.physics.packing; numba (0.3 s) is imported
    # only when a numba kernel, such as the 2D contact loop, is first called
    import subprocess
    import sys
    code = "import sys, framework.cli, framework.physics.packing; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
