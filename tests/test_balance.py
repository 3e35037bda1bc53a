"""Tests of framework.physics.balance: the matrix, its conventions and the certificate check."""
import numpy as np
import pytest

from framework.physics.balance import BalanceError, balance_problem, check_certificate
from framework.physics.packing import ContactNetwork, Packing
from packing_factory import isolated_triangle, jammed_onset_packing, network, two_disk_cell


def test_two_disk_null_vector_is_the_chord_force():
    # closed form: the only self-stress is a horizontal force pair, so the null
    # space is one vector with |f_t|/f_n = tan(a); 1e-12 is SVD round-off on O(1) entries
    a = np.radians(30)
    prob = balance_problem(network(two_disk_cell(a), 2))
    assert prob.matrix.shape == (6, 4)
    assert prob.rank() == 3
    v = prob.null_space()[:, 0]
    v = v / np.sign(v[0])
    assert v[0] > 0 and v[1] > 0
    assert np.allclose(np.abs(v[2:]) / v[:2], np.tan(a), atol=1e-12)


def test_torque_sign_convention():
    # a single tangential force f_t on contact c gives -(d/2) f_t on both disks (exact)
    net = network(two_disk_cell(np.radians(20)), 2)
    prob = balance_problem(net)
    out = prob.matrix @ np.array([0.0, 0.0, 1.0, 0.0])
    d = net.diameters
    assert out[4] == pytest.approx(-0.5 * d[0]) and out[5] == pytest.approx(-0.5 * d[1])


def test_frictionless_rows_omit_torque_and_f_t():
    net = network(jammed_onset_packing(30, 0), 3)
    prob = balance_problem(net, frictional=False)
    assert prob.matrix.shape == (2 * net.n_prime, net.n_contacts)
    # periodic cell: the force rows sum to zero, so rank <= rows - 2 (exact count)
    assert prob.rank() <= 2 * net.n_prime - 2


def test_jammed_packing_harmonic_forces_are_a_certificate():
    # the relaxed packing's own harmonic forces f_n = (1 - r/s)/s balance it; the residual
    # is the minimiser's leftover force: positions ~5 carry round-off ~1e-15, so
    # L-BFGS stalls near 1e-11 absolute against contact forces ~1e-6: 1e-4 relative
    p = jammed_onset_packing(30, 0)
    net = network(p, 3)
    s = 0.5 * (net.diameters[net.pairs[:, 0]] + net.diameters[net.pairs[:, 1]])
    fn = np.where(net.backbone, (1 - net.distances / s) / s, 0.0)
    cert = check_certificate(net, fn, np.zeros_like(fn))
    assert cert.residual < 1e-4 and cert.min_fn > 0 and cert.max_ratio == 0.0
    # a wrong certificate is caught: scaling one force breaks balance
    bad = fn.copy()
    bad[np.flatnonzero(net.backbone)[0]] *= 2
    assert check_certificate(net, bad, np.zeros_like(fn)).residual > 1e-2


def test_empty_backbone_is_a_clear_error():
    p = Packing(np.array([[0.0, 0.0], [3.0, 3.0]]), np.array([1.0, 1.0]), np.array([6.0, 6.0]))
    with pytest.raises(BalanceError, match="empty backbone"):
        balance_problem(network(p, 2))


def test_zero_length_contact_is_a_clear_error():
    net = network(two_disk_cell(np.radians(30)), 2)
    bad = ContactNetwork(net.positions, net.diameters, net.box, net.pairs, net.shifts, net.branch * 0,
                         net.distances * 0, net.alive, net.min_contacts)
    with pytest.raises(BalanceError, match="zero or non-finite length"):
        balance_problem(bad)


@pytest.mark.parametrize("seed", range(20))
def test_cluster_count_is_scipys_connected_components(seed):
    # random multigraphs (self-loops, repeated edges, isolated nodes): the union-find
    # counts exactly what scipy's csgraph counts
    import scipy.sparse
    import scipy.sparse.csgraph

    from framework.physics.balance import _n_clusters
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    e = int(rng.integers(0, 2 * n))
    a, b = rng.integers(0, n, e), rng.integers(0, n, e)
    graph = scipy.sparse.coo_matrix((np.ones(e), (a, b)), shape=(n, n))
    assert _n_clusters(a, b, n) == scipy.sparse.csgraph.connected_components(graph, directed=False)[0]


@pytest.mark.parametrize("seed", range(10))
def test_compressed_arrays_are_scipys_canonical_csr(seed):
    # coordinate lists with repeated (row, column) pairs and explicit zeros: the same
    # data, indices and row pointers as scipy's constructor, bit for bit (duplicates
    # summed, explicit zeros kept, columns sorted within each row)
    import scipy.sparse

    from framework.physics.balance import compressed_arrays
    rng = np.random.default_rng(seed)
    n_rows, n_cols = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    e = int(rng.integers(0, 4 * n_rows))
    rows, cols = rng.integers(0, n_rows, e), rng.integers(0, n_cols, e)
    vals = rng.normal(size=e)
    vals[rng.random(e) < 0.2] = 0.0
    ref = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(n_rows, n_cols))
    ref.sum_duplicates()
    data, indices, indptr = compressed_arrays(rows, cols, vals, n_rows)
    assert np.array_equal(indptr, ref.indptr) and np.array_equal(indices, ref.indices)
    assert data.tobytes() == ref.data.tobytes()


def test_disconnected_backbone_is_a_clear_error():
    # two triangles far apart: two clusters
    t = isolated_triangle(cell=20.0)
    pos = np.vstack([t.positions, t.positions + 8.0])
    p = Packing(pos, np.ones(6), np.array([20.0, 20.0]))
    with pytest.raises(BalanceError, match="disconnected"):
        balance_problem(network(p, 2))
