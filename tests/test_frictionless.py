"""The frictionless force kernels against physics: gradient, Newton III, agreement."""
import numpy as np
import pytest

from framework.physics.packing import Packing, bidisperse_diameters, box_for_fraction
from plugins.contact_laws.frictionless import Frictionless, forces_all_pairs, forces_cells

KERNELS = [forces_all_pairs, forces_cells]


def config(rng, n, phi):
    diam = bidisperse_diameters(n)
    box = box_for_fraction(diam, phi)
    return rng.random((n, 2)) * box, diam, box


def energy(kernel, pos, diam, box):
    return kernel(pos, diam, box, np.zeros(0), np.empty_like(pos))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("n, phi", [(4, 0.88), (6, 0.9), (64, 0.85)])
def test_force_is_minus_gradient(kernel, n, phi, rng):
    pos, diam, box = config(rng, n, phi)
    F = np.empty_like(pos)
    kernel(pos, diam, box, np.zeros(0), F)
    h = 1e-6
    num = np.empty_like(pos)
    for i in range(n):
        for k in range(2):
            p, m = pos.copy(), pos.copy()
            p[i, k] += h
            m[i, k] -= h
            num[i, k] = -(energy(kernel, p, diam, box) - energy(kernel, m, diam, box)) / (2 * h)
    # central differences: truncation O(h^2 V''') ~ 1e-12 plus round-off
    # eps V / h ~ 1e-16 * 10 / 1e-6 = 1e-9; 1e-7 absolute is safe and still
    # 1e5 times below the typical force (~1e-2 here)
    np.testing.assert_allclose(F, num, atol=1e-7)
    assert np.abs(F).max() > 1e-3  # the configuration does overlap


@pytest.mark.parametrize("kernel", KERNELS)
def test_newtons_third_law(kernel, rng):
    pos, diam, box = config(rng, 200, 0.9)
    F = np.empty_like(pos)
    kernel(pos, diam, box, np.zeros(0), F)
    # pair forces cancel exactly up to summation round-off: 1e-13 of the largest
    np.testing.assert_allclose(F.sum(axis=0), 0.0, atol=1e-13 * np.abs(F).max() * len(pos))


@pytest.mark.parametrize("n, phi", [(4, 0.88), (30, 0.85), (300, 0.86), (1024, 0.84)])
def test_cells_agree_with_all_pairs(n, phi, rng):
    pos, diam, box = config(rng, n, phi)
    pos[:3] -= box  # positions outside the primary cell are allowed
    Fa, Fc = np.empty_like(pos), np.empty_like(pos)
    ea = forces_all_pairs(pos, diam, box, np.zeros(0), Fa)
    ec = forces_cells(pos, diam, box, np.zeros(0), Fc)
    # same pair terms summed in another order
    assert ec == pytest.approx(ea, rel=1e-12)
    np.testing.assert_allclose(Fc, Fa, atol=1e-13)


def test_kernel_energy_matches_python_reference(rng):
    pos, diam, box = config(rng, 6, 0.92)
    law = Frictionless()
    pk = Packing(pos, diam, box)
    assert energy(forces_all_pairs, pos, diam, box) == pytest.approx(law.energy(pk), rel=1e-12)
    cf = law.contact_forces(pk)
    assert np.all(cf["f_n"] > 0) and np.all(cf["f_t"] == 0)


def test_law_picks_cells_only_where_they_fit():
    law = Frictionless()
    diam = bidisperse_diameters(1024)
    assert law.force_kernel(1024, box_for_fraction(diam, 0.9), diam)[0] is forces_cells
    d6 = bidisperse_diameters(6)
    assert law.force_kernel(6, box_for_fraction(d6, 0.9), d6)[0] is forces_all_pairs
    forced = Frictionless({"neighbor": "cells"})
    # a 6-disk cell has fewer than 3 cells per side: all pairs, whatever is asked
    assert forced.force_kernel(6, box_for_fraction(d6, 0.9), d6)[0] is forces_all_pairs


@pytest.mark.parametrize("n, phi", [(6, 0.9), (64, 0.88)])
def test_virial_pressure_is_minus_the_energy_derivative_in_area(n, phi, rng):
    """P = (1/2A) sum f_n r (what packings store) equals -dV/dA under affine
    compression of positions and box, the thermodynamic definition at T = 0."""
    pos, diam, box = config(rng, n, phi)
    law = Frictionless()
    p_virial = law.pressure(Packing(pos, diam, box))

    def v(scale):
        return law.energy(Packing(pos * scale, diam, box * scale))

    h = 1e-6
    area = np.prod(box)
    # A(s) = s^2 A: dV/dA = (dV/ds) / (2 A) at s = 1; central difference,
    # truncation ~h^2, round-off ~1e-16 V / h: 1e-7 relative is safe
    dv_ds = (v(1 + h) - v(1 - h)) / (2 * h)
    assert p_virial == pytest.approx(-dv_ds / (2 * area), rel=1e-7)
    assert p_virial > 0
