"""Cundall–Strack contact law, its kernel and the rotational minimizers.

Tolerances are stated where they are used; none depends on wall-clock time.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from framework.interfaces import ContactLaw
from framework.physics.packing import Packing, bidisperse_diameters, box_for_fraction, find_contacts
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless
from plugins.minimizers.damped_md import DampedMD, md_steps
from plugins.minimizers.fire import Fire

# |f_t| <= mu (f_n (1 + 1e-12) + 1e-14): the truncation is exact in the kernel's
# arithmetic; the check recomputes the overlap from stored positions, whose
# round-off (~1e-16 in r) is the absolute part
COULOMB_RTOL, COULOMB_ATOL = 1e-12, 1e-14


def within_coulomb(cf, mu):
    return np.all(np.abs(cf["f_t"]) <= mu * (cf["f_n"] * (1 + COULOMB_RTOL) + COULOMB_ATOL))


def dense_state(n=30, phi=0.9, seed=3, v_rms=0.02):
    """Random positions relaxed frictionlessly at phi (over-jammed: every disk
    touches), random velocities."""
    d = bidisperse_diameters(n)
    box = box_for_fraction(d, phi)
    rng = np.random.default_rng(seed)
    r = Fire({"max_steps": 20000}).relax(Frictionless(), Packing(rng.random((n, 2)) * box, d, box))
    vel = rng.normal(0.0, v_rms, (n, 2))
    return r.positions, vel - vel.mean(0), d, box


class Dynamics:
    """Undamped / damped velocity Verlet of a CS system, step by step."""

    def __init__(self, law, pos, vel, d, box, omega=None):
        self.law, self.d, self.box = law, d, box
        self.n = len(d)
        self.fk, self.lp = law.force_kernel(self.n, box, d)
        self.state = law.new_state(self.n)
        self.pos, self.vel = pos.copy(), vel.copy()
        self.theta = np.zeros(self.n)
        self.omega = np.zeros(self.n) if omega is None else omega.copy()
        self.F, self.T = np.zeros((self.n, 2)), np.zeros(self.n)
        self.V = self.fk(self.pos, self.vel, self.omega, np.zeros((self.n, 2)), np.zeros(self.n), d, box,
                         self.lp, self.state, self.F, self.T)

    def run(self, steps, dt, gamma=0.0):
        self.V = md_steps(self.fk, self.pos, self.vel, self.theta, self.omega, self.d, self.box, self.lp,
                          self.state, self.F, self.T, dt, gamma, gamma, steps)

    def energy(self):
        rot = 0.5 * np.sum(self.d ** 2 / 8.0 * self.omega ** 2)
        return self.V + 0.5 * np.sum(self.vel ** 2) + rot

    def packing(self):
        return Packing(self.pos, self.d, self.box, mu=self.law.params.mu, angles=self.theta,
                       history=self.law.history_of(self.state, self.pos, self.box))


# -- parameters and plugin contract -------------------------------------------
def test_params_bounds_and_inf():
    assert CundallStrack({"mu": "inf"}).params.mu == math.inf
    assert CundallStrack({"mu": float("inf")}).params.mu == math.inf
    for bad in ({"mu": -0.1}, {"mu": float("nan")}, {"mu": 0.1, "kt_ratio": 0.0},
                {"mu": 0.1, "kt_ratio": -1.0}, {"mu": 0.1, "damping": -1.0}, {"mu": 0.1, "stiffness": 1}):
        with pytest.raises(ValidationError):
            CundallStrack(bad)
    law = CundallStrack({"mu": 0.3})
    assert law.needs_rotation and law.has_history and law.min_contacts == 2
    assert law.params.kt_ratio == pytest.approx(2.0 / 7.0)
    assert isinstance(CundallStrack({"mu": 0.0}).uses(), Frictionless)
    tiny = CundallStrack({"mu": 1e-8})
    assert tiny.uses() is tiny            # only mu = 0 exactly is frictionless


def test_minimizer_refuses_a_law_it_cannot_serve():
    class HistoryNoRotation(ContactLaw):
        name = "history_only"
        has_history = True

        def force_kernel(self, n, box, diameters):
            raise AssertionError

        def energy(self, packing):
            return 0.0

        def contact_forces(self, packing):
            return {}

    for m in (Fire(), DampedMD()):
        with pytest.raises(TypeError, match="cannot serve"):
            m.kernel(HistoryNoRotation())


# -- kernel physics -----------------------------------------------------------
def pair_state(law, gap=-0.02, box=10.0):
    d = np.array([1.0, 1.4])
    pos = np.array([[3.0, 5.0], [3.0 + 1.2 + gap, 5.0]])
    return pos, d, np.array([box, box])


def test_normal_force_is_the_frictionless_law():
    pos, vel, d, box = dense_state()
    law = CundallStrack({"mu": 0.5})
    dyn = Dynamics(law, pos, np.zeros_like(vel), d, box)
    F0 = np.zeros_like(pos)
    V0 = Frictionless().force_kernel(len(d), box, d)[0](pos, d, box, np.zeros(0), F0)
    assert dyn.V == pytest.approx(V0, rel=1e-13)      # no tangential history yet
    np.testing.assert_allclose(dyn.F, F0, atol=1e-14)
    assert np.all(dyn.T == 0.0)


def test_newton_third_law_forces_and_torques():
    pos, vel, d, box = dense_state()
    dyn = Dynamics(CundallStrack({"mu": 0.2, "damping": 0.3}), pos, vel, d, box,
                   omega=np.random.default_rng(1).normal(0, 0.05, len(d)))
    dyn.run(200, 0.05)
    assert np.abs(dyn.F.sum(axis=0)).max() < 1e-13          # forces cancel pairwise
    # angular momentum of each pair: T_i + T_j + r x F_j = 0 (lever arms sum to r)
    law = CundallStrack({"mu": 0.2})
    d2 = np.array([1.0, 1.4])
    box2 = np.array([10.0, 10.0])
    p2 = np.array([[3.0, 5.0], [4.17, 5.03]])
    pd = Dynamics(law, p2, np.array([[0.0, 0.01], [0.0, -0.01]]), d2, box2, omega=np.array([0.02, -0.01]))
    pd.run(5, 0.05)
    r = pd.pos[1] - pd.pos[0]
    assert pd.state[2][pd.state[0] >= 0][0] != 0.0          # the tangential spring is loaded
    assert np.abs(pd.F[0] + pd.F[1]).max() < 1e-16
    assert abs(pd.T[0] + pd.T[1] + (r[0] * pd.F[1, 1] - r[1] * pd.F[1, 0])) < 1e-16


def test_coulomb_bound_after_every_step():
    pos, vel, d, box = dense_state(v_rms=0.05)
    for damping in (0.0, 0.5):
        law = CundallStrack({"mu": 0.1, "damping": damping})
        dyn = Dynamics(law, pos, vel, d, box)
        slid = 0
        for _ in range(300):
            dyn.run(1, 0.05)
            cf = law.contact_forces(dyn.packing())
            assert within_coulomb(cf, 0.1)
            slid += int(cf["sliding"].sum())
        assert slid > 100  # the bound was tested where it binds


def test_rotation_of_a_contact_is_exact():
    """Rigid rotation of a touching pair (orbit and spin at the same rate)
    leaves the co-rotating tangential displacement unchanged."""
    law = CundallStrack({"mu": math.inf})
    d = np.array([1.0, 1.4])
    box = np.array([20.0, 20.0])
    c = np.array([10.0, 10.0])
    r = 1.19
    fk, lp = law.force_kernel(2, box, d)
    state = law.new_state(2)
    F, T = np.zeros((2, 2)), np.zeros(2)
    z = np.zeros((2, 2)), np.zeros(2)

    def place(a):
        e = np.array([np.cos(a), np.sin(a)])
        return np.array([c - 0.5 * r * e, c + 0.5 * r * e])

    pos = place(0.0)
    fk(pos, *z, np.zeros((2, 2)), np.zeros(2), d, box, lp, state, F, T)
    fk(pos, *z, np.array([[0.0, 0.0], [0.0, 0.003]]), np.zeros(2), d, box, lp, state, F, T)  # load it
    u0 = state[2][state[0] >= 0][0]
    assert u0 != 0.0
    steps = 4000  # chord vs arc: |du| = r (da - sin da) per step, 1.6e-5 of u0 in total
    da = 0.5 * np.pi / steps
    for k in range(steps):
        new = place((k + 1) * da)
        dpos = new - pos
        pos = new
        fk(pos, *z, dpos, np.full(2, da), d, box, lp, state, F, T)
    u1 = state[2][state[0] >= 0][0]
    assert abs(u1 - u0) < 3e-5 * abs(u0)
    n = (pos[1] - pos[0]) / r
    ft = -law.params.kt_ratio / 1.2 ** 2 * u1
    np.testing.assert_allclose(F[1], (1 - r / 1.2) / 1.2 * n + ft * np.array([-n[1], n[0]]), rtol=1e-12)


def test_energy_conserved_for_sticking_contacts():
    """mu = inf, no damping, contacts never open: E = K + K_rot + V (normal
    and tangential springs) is conserved; drift below 1e-4 of the kinetic
    energy with dt = 0.01 (velocity Verlet, error O(dt^2))."""
    pos, vel, d, box = dense_state(phi=0.95, v_rms=0.001)
    law = CundallStrack({"mu": math.inf})
    dyn = Dynamics(law, pos, vel, d, box)

    def contacts():
        h = law.history_of(dyn.state, dyn.pos, box)
        return {tuple(x) for x in np.concatenate([h["pairs"], h["shifts"]], axis=1)}

    contacts0 = contacts()
    k0 = 0.5 * np.sum(vel ** 2)
    e0 = dyn.energy()
    worst = 0.0
    for _ in range(40):
        dyn.run(100, 0.01)
        worst = max(worst, abs(dyn.energy() - e0))
        assert contacts() == contacts0
    assert np.abs(dyn.state[2]).max() > 0.2 * 0.001   # springs loaded (|u_t| ~ v t)
    assert worst < 2e-4 * k0


def test_sliding_dissipates_energy():
    pos, vel, d, box = dense_state(phi=0.95, v_rms=0.02)
    sticky = Dynamics(CundallStrack({"mu": math.inf}), pos, vel, d, box)
    slippy = Dynamics(CundallStrack({"mu": 0.01}), pos, vel, d, box)
    e0 = slippy.energy()
    k0 = 0.5 * np.sum(vel ** 2)
    slippy.run(4000, 0.01)
    sticky.run(4000, 0.01)
    loss_sliding, loss_sticking = e0 - slippy.energy(), e0 - sticky.energy()
    assert loss_sliding > 0.5 * k0                   # sliding took energy out
    # mu = inf loses only the springs of contacts that open (reset on separation)
    assert loss_sliding > 2.0 * abs(loss_sticking)


def test_history_reset_on_separation_and_new_contacts_start_at_zero():
    law = CundallStrack({"mu": 1.0})
    pos, d, box = pair_state(law)
    fk, lp = law.force_kernel(2, box, d)
    state = law.new_state(2)
    F, T, z2, z1 = np.zeros((2, 2)), np.zeros(2), np.zeros((2, 2)), np.zeros(2)
    fk(pos, z2, z1, z2, z1, d, box, lp, state, F, T)
    shear = np.array([[0.0, 0.0], [0.0, 0.004]])
    pos = pos + shear
    fk(pos, z2, z1, shear, z1, d, box, lp, state, F, T)
    assert np.count_nonzero(state[2]) == 1 and T[0] != 0.0
    sep = np.array([[0.0, 0.0], [0.05, 0.0]])
    pos = pos + sep
    fk(pos, z2, z1, sep, z1, d, box, lp, state, F, T)
    assert np.all(state[0] == -1) and np.all(state[2] == 0.0)
    assert np.all(F == 0.0) and np.all(T == 0.0)
    pos = pos - sep
    fk(pos, z2, z1, -sep, z1, d, box, lp, state, F, T)
    assert np.count_nonzero(state[0] >= 0) == 1 and np.all(state[2] == 0.0) and np.all(T == 0.0)


def test_diagnostics_do_not_change_history():
    pos, vel, d, box = dense_state()
    law = CundallStrack({"mu": 0.1})
    dyn = Dynamics(law, pos, vel, d, box)
    dyn.run(100, 0.05)
    p = dyn.packing()
    before = {k: v.copy() for k, v in p.history.items()}
    law.contact_forces(p), law.energy(p), law.pressure(p)
    for k in before:
        np.testing.assert_array_equal(before[k], p.history[k])
    assert law.energy(p) == pytest.approx(dyn.V, rel=1e-12)


def test_history_keys_follow_periodic_images_in_a_small_cell():
    """N = 4 in a small cell: a pair may touch through two images, each its
    own contact with its own spring; the stored convention matches
    find_contacts and reloads to the same kernel state."""
    d = bidisperse_diameters(4)
    box = box_for_fraction(d, 0.9)
    rng = np.random.default_rng(5)
    law = CundallStrack({"mu": 0.5})
    r = Fire().relax(law, Packing(rng.random((4, 2)) * box, d, box))
    p = Packing(r.positions, d, box, angles=r.angles, history=r.history)
    pairs, shifts, _, _ = find_contacts(np.mod(p.positions, box), d, box)
    got = {tuple(x) for x in np.concatenate([r.history["pairs"], r.history["shifts"]], axis=1)}
    assert got == {tuple(x) for x in np.concatenate([pairs, shifts], axis=1)}
    again = law.history_of(law.new_state(4, r.history, np.mod(r.positions, box), box), np.mod(r.positions, box), box)
    for k in ("pairs", "shifts", "u_t"):
        np.testing.assert_array_equal(again[k], r.history[k])


# -- minimizers ---------------------------------------------------------------
@pytest.mark.parametrize("minimizer", [Fire(), DampedMD()], ids=["fire", "damped_md"])
@pytest.mark.parametrize("kt_ratio", [2.0 / 7.0, 1.0])
def test_relax_reaches_force_and_torque_balance(minimizer, kt_ratio):
    """Minimizer.relax on a compressed frictional state: converged, and the
    stored contact forces balance every disk (force components and
    torque / radius) to the convergence tolerance ftol * sqrt(2V/N), and to
    1e-4 of the mean normal force."""
    n = 16
    d = bidisperse_diameters(n)
    box = box_for_fraction(d, 0.86)
    rng = np.random.default_rng(2)
    law = CundallStrack({"mu": 0.3, "kt_ratio": kt_ratio})
    r = minimizer.relax(law, Packing(rng.random((n, 2)) * box, d, box))
    assert r.status == "converged"
    p = Packing(r.positions, d, box, mu=0.3, angles=r.angles, history=r.history)
    cf = law.contact_forces(p)
    net = net_force_torque(p, cf)
    tol = 1e-5 * np.sqrt(2 * r.energy / n)
    assert np.abs(net).max() <= tol * (1 + 1e-9)
    assert np.abs(net).max() < 1e-4 * cf["f_n"].mean()
    assert within_coulomb(cf, 0.3)
    again = minimizer.relax(law, p)          # history carried: already relaxed
    assert again.status == "converged" and again.steps == 0 and again.energy == pytest.approx(r.energy, rel=1e-12)


def net_force_torque(packing, cf):
    """Net force (x, y) and torque / radius on every disk from stored contact
    forces (independent of the kernel)."""
    pos, d, box = packing.positions, packing.diameters, packing.box
    i, j = cf["pairs"][:, 0], cf["pairs"][:, 1]
    dr = pos[j] - pos[i]
    r = dr - box * np.round(dr / box) + cf["shifts"] * box
    n = r / cf["distances"][:, None]
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    f = cf["f_n"][:, None] * n + cf["f_t"][:, None] * t
    s = 0.5 * (d[i] + d[j])
    delta = s - cf["distances"]
    out = np.zeros((packing.n, 3))
    np.add.at(out[:, :2], j, f)
    np.add.at(out[:, :2], i, -f)
    np.add.at(out[:, 2], i, -(0.5 * (d[i] - delta)) * cf["f_t"])
    np.add.at(out[:, 2], j, -(0.5 * (d[j] - delta)) * cf["f_t"])
    out[:, 2] /= 0.5 * d
    return out
