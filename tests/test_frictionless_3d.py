"""The frictionless 3D kernels and their minimizers against physics:
force = -grad V, Newton III, cells against all pairs, the energy against an
independent contact search, and relaxation to force balance."""
import numpy as np
import pytest

from plugins.contact_laws import frictionless
from plugins.contact_laws.frictionless import Frictionless
from plugins.contact_laws.frictionless_3d import forces_all_pairs_3d, forces_cells_3d
from plugins.minimizers.damped_md import DampedMD
from plugins.minimizers.fire import Fire
from tests.spheres import Scene, contacts_nd, cube_for_fraction, find_contacts_takes_3d, sphere_diameters

KERNELS = [forces_all_pairs_3d, forces_cells_3d]


def config(rng, n, phi):
    d = sphere_diameters(n)
    box = cube_for_fraction(d, phi)
    return rng.random((n, 3)) * box, d, box


def energy(kernel, pos, d, box):
    return kernel(pos, d, box, np.zeros(0), np.empty_like(pos))


def reference_energy_and_forces(pos, d, box):
    """V and F from the d-general contact search of tests/spheres.py."""
    pairs, _, branch, dist = contacts_nd(pos, d, box)
    s = 0.5 * (d[pairs[:, 0]] + d[pairs[:, 1]])
    f = ((1 - dist / s) / s / dist)[:, None] * branch
    F = np.zeros_like(pos)
    np.add.at(F, pairs[:, 1], f)
    np.add.at(F, pairs[:, 0], -f)
    return float(np.sum(0.5 * (1 - dist / s) ** 2)), F


# N = 4 at phi = 0.7: a cell of side 1.8 < 2 max(s), pairs touch through several images
@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("n, phi", [(4, 0.7), (8, 0.75), (64, 0.7)])
def test_force_is_minus_gradient(kernel, n, phi, rng):
    pos, d, box = config(rng, n, phi)
    F = np.empty_like(pos)
    kernel(pos, d, box, np.zeros(0), F)
    h = 1e-6
    num = np.empty_like(pos)
    for i in range(n):
        for k in range(3):
            p, m = pos.copy(), pos.copy()
            p[i, k] += h
            m[i, k] -= h
            num[i, k] = -(energy(kernel, p, d, box) - energy(kernel, m, d, box)) / (2 * h)
    # central differences: truncation O(h^2 V''') ~ 1e-12, round-off eps V / h
    # ~ 1e-16 * 10 / 1e-6 = 1e-9; 1e-7 absolute is safe and 1e5 below the forces
    np.testing.assert_allclose(F, num, atol=1e-7)
    assert np.abs(F).max() > 1e-2  # the configuration does overlap


@pytest.mark.parametrize("kernel", KERNELS)
def test_newtons_third_law(kernel, rng):
    pos, d, box = config(rng, 300, 0.7)
    F = np.empty_like(pos)
    kernel(pos, d, box, np.zeros(0), F)
    # pair forces cancel exactly up to summation round-off: 1e-13 of the largest per sphere
    np.testing.assert_allclose(F.sum(axis=0), 0.0, atol=1e-13 * np.abs(F).max() * len(pos))


@pytest.mark.parametrize("n, phi", [(4, 0.7), (64, 0.7), (500, 0.66)])
def test_kernels_agree_with_an_independent_contact_search(n, phi, rng):
    """Both kernels against the 27-image search of tests/spheres.py (for N = 4
    the cell kernel falls back to all pairs): energies and forces agree to
    round-off (1e-12 relative: sums of ~10 terms per sphere in other orders)."""
    pos, d, box = config(rng, n, phi)
    v_ref, f_ref = reference_energy_and_forces(pos, d, box)
    for kernel in KERNELS:
        F = np.empty_like(pos)
        assert kernel(pos, d, box, np.zeros(0), F) == pytest.approx(v_ref, rel=1e-12)
        np.testing.assert_allclose(F, f_ref, rtol=0, atol=1e-12 * np.abs(f_ref).max())


def test_law_hands_out_the_3d_kernels_and_cells_only_where_they_fit():
    law = Frictionless()
    d = sphere_diameters(64)
    assert law.force_kernel(64, cube_for_fraction(d, 0.64), d)[0] is forces_cells_3d   # side 4.6: 3 cells
    assert law.force_kernel(64, np.full(3, 4.0), d)[0] is forces_all_pairs_3d           # 2 cells of 1.4
    assert law.force_kernel(32, cube_for_fraction(d[:32], 0.64), d[:32])[0] is forces_all_pairs_3d
    assert Frictionless({"neighbor": "cells"}).force_kernel(8, np.full(3, 6.0), d[:8])[0] is forces_cells_3d
    assert law.force_kernel(64, np.full(2, 9.0), d)[0].__name__ == "forces_cells"        # disks: the 2D kernel


@pytest.mark.parametrize("minimizer", [Fire(), DampedMD()], ids=["fire", "damped_md"])
def test_relax_reaches_force_balance(minimizer, rng):
    """A random state at phi = 0.7 (over-jammed) relaxes to forces below the
    tolerance ftol * sqrt(2V/N), checked with the independent reference forces."""
    n = 32
    pos, d, box = config(rng, n, 0.7)
    r = minimizer.relax(Frictionless(), Scene(pos, d, box))
    assert r.status == "converged" and r.positions.shape == (n, 3)
    v_ref, f_ref = reference_energy_and_forces(r.positions, d, box)
    assert v_ref == pytest.approx(r.energy, rel=1e-12)
    # the reference recomputes the same forces to round-off (1e-12 of the tolerance's scale)
    assert np.abs(f_ref).max() < 1e-5 * np.sqrt(2 * v_ref / n) * (1 + 1e-6)
    assert v_ref / n > 1e-4  # jammed: the balance is between real contact forces


@pytest.mark.parametrize("n, phi", [(4, 0.7), (64, 0.7)])
def test_virial_pressure_is_minus_the_energy_derivative_in_volume(n, phi, rng, monkeypatch):
    """P = (1/3V) sum f_n r (ContactLaw.pressure with d = 3) equals -dE/dV
    under affine compression of positions and box; the law's Python
    references (find_contacts until the d-general one lands: tests/spheres.py)
    against the kernel's energy."""
    if not find_contacts_takes_3d():
        monkeypatch.setattr(frictionless, "find_contacts", contacts_nd)
    pos, d, box = config(rng, n, phi)
    law = Frictionless()
    scene = Scene(pos, d, box)
    assert law.energy(scene) == pytest.approx(energy(forces_all_pairs_3d, pos, d, box), rel=1e-12)
    p_virial = law.pressure(scene)

    def v(scale):
        return energy(forces_all_pairs_3d, pos * scale, d, box * scale)

    h = 1e-6
    # V(s) = s^3 V: dE/dV = (dE/ds) / (3 V) at s = 1; central difference,
    # truncation ~h^2, round-off ~1e-16 E / h: 1e-7 relative is safe
    dv_ds = (v(1 + h) - v(1 - h)) / (2 * h)
    assert p_virial == pytest.approx(-dv_ds / (3 * np.prod(box)), rel=1e-7)
    assert p_virial > 0
