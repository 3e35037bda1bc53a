"""Cundall–Strack between spheres (plugins/contact_laws/cundall_strack_3d.py)
and the 3D rotational minimizers, against physics.

Tolerances are stated where they are used; none depends on wall-clock time.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from plugins.contact_laws import cundall_strack_3d as cs3
from plugins.contact_laws.cundall_strack import CundallStrack
from plugins.contact_laws.frictionless import Frictionless
from plugins.minimizers import damped_md_3d, fire_3d
from plugins.minimizers.damped_md import DampedMD
from plugins.minimizers.damped_md_3d import md_steps_3d
from plugins.minimizers.fire import Fire
from tests.spheres import Scene, contacts_nd, cube_for_fraction, find_contacts_takes_3d, sphere_diameters

# the truncation is exact in the kernel's arithmetic up to the few ulps of
# one scaling u <- u (mu k_n delta) / (k_t |u|): 1e-12 relative is far above them
COULOMB_RTOL = 1e-12


@pytest.fixture(autouse=True)
def contacts_3d(monkeypatch):
    """The laws' Python references call find_contacts; until the d-general one
    of framework/physics lands, they get the reference search of tests/spheres.py."""
    if not find_contacts_takes_3d():
        monkeypatch.setattr(cs3, "find_contacts", contacts_nd)


def dense_state(n=32, phi=0.75, seed=3, v_rms=0.02):
    """Random positions relaxed frictionlessly at phi (over-jammed: every sphere
    touches), random velocities with no net momentum."""
    d = sphere_diameters(n)
    box = cube_for_fraction(d, phi)
    rng = np.random.default_rng(seed)
    r = Fire({"max_steps": 20000}).relax(Frictionless(), Scene(rng.random((n, 3)) * box, d, box))
    vel = rng.normal(0.0, v_rms, (n, 3))
    return r.positions, vel - vel.mean(0), d, box


class Dynamics:
    """Undamped / damped velocity Verlet of a 3D CS system (md_steps_3d)."""

    def __init__(self, law, pos, vel, d, box, omega=None):
        self.law, self.d, self.box = law, d, box
        self.n = len(d)
        self.fk, self.lp = law.force_kernel(self.n, box, d)
        self.state = law.new_state(self.n, dim=3)
        self.pos, self.vel = pos.copy(), vel.copy()
        self.theta = np.zeros((self.n, 3))
        self.omega = np.zeros((self.n, 3)) if omega is None else omega.copy()
        self.F, self.T = np.zeros((self.n, 3)), np.zeros((self.n, 3))
        self.V = self.fk(self.pos, self.vel, self.omega, np.zeros((self.n, 3)), np.zeros((self.n, 3)), d, box,
                         self.lp, self.state, self.F, self.T)

    def run(self, steps, dt, gamma=0.0):
        self.V = md_steps_3d(self.fk, self.pos, self.vel, self.theta, self.omega, self.d, self.box, self.lp,
                             self.state, self.F, self.T, dt, gamma, gamma, steps, self.law.inertia_factor(3))

    def energy(self):
        inertia = self.law.inertia_factor(3) * self.d ** 2 / 4
        return self.V + 0.5 * np.sum(self.vel ** 2) + 0.5 * np.sum(inertia[:, None] * self.omega ** 2)

    def contacts(self):
        h = self.law.history_of(self.state, self.pos, self.box)
        return {tuple(x) for x in np.concatenate([h["pairs"], h["shifts"]], axis=1)}

    def scene(self):
        return Scene(self.pos, self.d, self.box, self.theta,
                     self.law.history_of(self.state, self.pos, self.box))


def live_contacts(dyn):
    """(slot, delta, s) of every neighbour-list entry holding a spring."""
    hist_j, hist_n, hist_u, nl_i, nl_j, nl_n, nl_slot, ref, info = dyn.state
    m = info[0]
    e = np.flatnonzero(nl_slot[:m] >= 0)
    i, j = nl_i[e], nl_j[e]
    r = dyn.pos[j] - dyn.pos[i] + nl_n[e] * dyn.box
    s = 0.5 * (dyn.d[i] + dyn.d[j])
    return nl_slot[e], s - np.linalg.norm(r, axis=1), s, r


def pair(d=(1.0, 1.4), r=1.19, normal=(1.0, 0.0, 0.0), mu=math.inf, **params):
    """Two spheres in contact at the middle of a big box (no periodic effects)."""
    law = CundallStrack({"mu": mu, **params})
    d = np.array(d)
    box = np.full(3, 20.0)
    nrm = np.array(normal) / np.linalg.norm(normal)
    c = np.full(3, 10.0)
    pos = np.array([c - 0.5 * r * nrm, c + 0.5 * r * nrm])
    fk, lp = law.force_kernel(2, box, d)
    return law, d, box, pos, fk, lp, law.new_state(2, dim=3)


def zeros2():
    return np.zeros((2, 3)), np.zeros((2, 3))


# -- the plugin in 3D ---------------------------------------------------------
def test_law_dispatches_on_the_dimension_and_states_its_inertia():
    law = CundallStrack({"mu": 0.3})
    d = sphere_diameters(8)
    assert law.force_kernel(8, np.full(3, 5.0), d)[0] is cs3.cs_forces_3d
    assert law.force_kernel(8, np.full(2, 5.0), d)[0].__name__ == "cs_forces"
    st = law.new_state(8, dim=3)
    assert st[1].shape == (8 * cs3.SLOTS_3D, 3) and st[2].shape == (8 * cs3.SLOTS_3D, 3)
    assert law.new_state(8, box=np.full(3, 5.0))[2].shape == (8 * cs3.SLOTS_3D, 3)
    assert law.new_state(8)[2].shape == (8 * 16,)                        # disks by default
    assert law.inertia_factor(2) == 0.5 and law.inertia_factor(3) == 0.4  # disk, solid sphere
    relax, mp = Fire().kernel(law, dim=3)
    assert relax is fire_3d.fire_relax_rot_3d and mp[fire_3d.INERTIA] == 0.4
    relax, mp = DampedMD().kernel(law, dim=3)
    assert relax is damped_md_3d.damped_relax_rot_3d and mp[damped_md_3d.INERTIA] == 0.4
    assert Fire().kernel(Frictionless(), dim=3)[0] is fire_3d.fire_relax_3d
    with pytest.raises(ValueError):
        Fire().kernel(law, dim=4)


def test_minimizers_take_the_laws_inertia():
    """A law with another moment of inertia: the 3D minimizers integrate with it;
    the 2D ones, which integrate uniform disks, refuse it."""
    class Hollow(CundallStrack):
        def inertia_factor(self, dim):
            return 2.0 / 3.0

    law = Hollow({"mu": 0.3})
    assert Fire().kernel(law, dim=3)[1][fire_3d.INERTIA] == 2.0 / 3.0
    assert DampedMD().kernel(law, dim=3)[1][damped_md_3d.INERTIA] == 2.0 / 3.0
    for m in (Fire(), DampedMD()):
        with pytest.raises(TypeError, match="inertia|I ="):
            m.kernel(law)


# -- the kernel against physics ----------------------------------------------
def test_mu_zero_gives_the_frictionless_forces():
    """After sliding dynamics (history would be non-zero), mu = 0 gives the
    frictionless 3D forces to round-off (1e-13 of the largest force: two
    formulas for the same spring, summed in other orders) and zero torques;
    a tiny mu = 1e-6 moves each force by at most mu times the sum of its
    sphere's normal forces."""
    pos, vel, d, box = dense_state()
    f_fl = np.empty_like(pos)
    for mu in (0.0, 1e-6):
        dyn = Dynamics(CundallStrack({"mu": mu}), pos, vel, d, box)
        dyn.run(200, 0.02)
        Frictionless().force_kernel(len(d), box, d)[0](dyn.pos, d, box, np.zeros(0), f_fl)
        if mu == 0.0:
            np.testing.assert_allclose(dyn.F, f_fl, rtol=0, atol=1e-13 * np.abs(f_fl).max())
            assert np.all(dyn.T == 0.0)
        else:
            pairs, _, _, dist = contacts_nd(dyn.pos, d, box)
            s = 0.5 * (d[pairs[:, 0]] + d[pairs[:, 1]])
            load = np.zeros(len(d))
            np.add.at(load, pairs[:, 0], (1 - dist / s) / s)
            np.add.at(load, pairs[:, 1], (1 - dist / s) / s)
            assert np.all(np.linalg.norm(dyn.F - f_fl, axis=1) <= mu * load * (1 + 1e-9) + 1e-15)
            assert np.abs(dyn.T).max() > 0


def test_newton_third_law_forces_and_torques():
    """A cluster of 27 spheres in the middle of a big box (no contact crosses
    the boundary), moving and spinning so the springs are loaded: total force
    and total angular momentum change sum_i (T_i + x_i x F_i) vanish to
    round-off, 1e-13 of max|F| (or |T|) times N times the box size."""
    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = 14.0 + 0.95 * g + rng.normal(0, 0.03, g.shape)
    d = np.where(rng.random(27) < 0.5, 1.0, 1.4)
    box = np.full(3, 40.0)
    law = CundallStrack({"mu": 0.5, "damping": 0.1})
    dyn = Dynamics(law, pos, rng.normal(0, 0.02, (27, 3)), d, box, omega=rng.normal(0, 0.05, (27, 3)))
    dyn.run(20, 0.02)
    F, T = dyn.F, dyn.T
    assert np.abs(T).max() > 1e-4 and len(dyn.contacts()) >= 40
    scale = 1e-13 * max(np.abs(F).max(), np.abs(T).max()) * 27 * 40.0
    np.testing.assert_allclose(F.sum(0), 0.0, atol=scale)
    np.testing.assert_allclose(T.sum(0) + np.cross(dyn.pos, F).sum(0), 0.0, atol=scale)


def test_energy_conserved_for_sticking_contacts():
    """mu = inf, no damping, contacts never open: E = K + K_rot + V (normal and
    tangential springs) is conserved up to velocity Verlet's O(dt^2)
    oscillation: below 5e-4 of the kinetic energy at dt = 0.02 (2.1e-4 measured), and halving dt
    cuts the worst deviation by about 4 (3 to 5: the carry of u_t onto the
    new tangent plane is not exactly conservative, but its error is O(dt^2) too)."""
    pos, vel, d, box = dense_state(phi=0.8, v_rms=0.001)
    k0 = 0.5 * np.sum(vel ** 2)
    worst = {}
    for dt in (0.02, 0.01):
        dyn = Dynamics(CundallStrack({"mu": math.inf}), pos, vel, d, box)
        contacts0 = dyn.contacts()
        e0 = dyn.energy()
        w = 0.0
        for _ in range(40):
            dyn.run(int(round(2.0 / dt)), dt)
            w = max(w, abs(dyn.energy() - e0))
            assert dyn.contacts() == contacts0
        assert np.abs(dyn.state[2]).max() > 0.2 * 0.001   # springs loaded (|u_t| ~ v t)
        assert np.abs(dyn.omega).max() > 1e-4             # and the spheres spin
        worst[dt] = w
    assert worst[0.02] < 5e-4 * k0
    assert 3.0 < worst[0.02] / worst[0.01] < 5.0


def test_coulomb_bound_at_every_step_of_a_sliding_run():
    """mu = 0.1, fast motion: after every step every stored spring obeys
    k_t |u_t| <= mu k_n delta, lies in its tangent plane (|u_t . n| <= 1e-12
    |u_t|: the increment is tangent to the same n), and many contacts sit at
    the bound (the test is tested where it binds)."""
    pos, vel, d, box = dense_state(v_rms=0.05)
    law = CundallStrack({"mu": 0.1})
    dyn = Dynamics(law, pos, vel, d, box)
    at_bound = 0
    for _ in range(300):
        dyn.run(1, 0.02)
        slot, delta, s, r = live_contacts(dyn)
        u = dyn.state[2][slot]
        um = np.linalg.norm(u, axis=1)
        limit = 0.1 * delta / law.params.kt_ratio       # mu k_n delta / k_t
        assert np.all(um <= limit * (1 + COULOMB_RTOL))
        assert np.all(np.abs(np.sum(u * r, axis=1)) / np.linalg.norm(r, axis=1) <= 1e-12 * um + 1e-300)
        at_bound += int(np.sum(um >= limit * (1 - 1e-9)))
    assert at_bound > 300


def test_applied_force_obeys_the_bound_with_a_dashpot():
    """A pair sheared with a dashpot: the applied tangential force (from F
    split along n) obeys |f_t| <= mu f_n, with the velocity term included."""
    law, d, box, pos, fk, lp, state = pair(mu=0.2, damping=0.5)
    F, T = np.zeros((2, 3)), np.zeros((2, 3))
    vel = np.array([[0.0, 0.0, 0.0], [0.0, 0.05, 0.03]])
    w = np.zeros((2, 3))
    clipped = 0
    for _ in range(50):
        dpos = 0.01 * vel
        pos = pos + dpos
        fk(pos, vel, w, dpos, np.zeros((2, 3)), d, box, lp, state, F, T)
        n = (pos[1] - pos[0]) / np.linalg.norm(pos[1] - pos[0])
        fn = F[1] @ n
        ft = np.linalg.norm(F[1] - fn * n)
        assert ft <= 0.2 * fn * (1 + COULOMB_RTOL)
        clipped += ft >= 0.2 * fn * (1 - 1e-9)
    assert clipped > 10


def test_cell_list_gives_the_all_pairs_trajectory():
    """N = 512 at phi = 0.68 (5 cells of side >= max(d) + skin per edge): the
    Verlet list from 3D linked cells holds the same pairs as the one from all
    pairs, so 400 sliding steps give the same trajectory up to the round-off
    of summing contacts in another order: 3e-14 measured, 1e-10 allowed (far
    below the 1e-2 overlaps; chaos amplifies 1e-16 by well under 1e6 in 20
    time units)."""
    pos, vel, d, box = dense_state(n=512, phi=0.68, v_rms=0.05)
    runs = {}
    for nb in ("all_pairs", "cells"):
        law = CundallStrack({"mu": 0.1, "neighbor": nb})
        assert law.force_kernel(512, box, d)[1][cs3.USE_CELLS] == (1.0 if nb == "cells" else 0.0)
        runs[nb] = Dynamics(law, pos, vel, d, box)
        runs[nb].run(400, 0.05)
    assert runs["cells"].state[-1][2] > 1                     # the list was rebuilt while moving
    assert runs["cells"].contacts() == runs["all_pairs"].contacts()
    np.testing.assert_allclose(runs["cells"].pos, runs["all_pairs"].pos, rtol=0, atol=1e-10)
    np.testing.assert_allclose(runs["cells"].omega, runs["all_pairs"].omega, rtol=0, atol=1e-10)


def test_frame_carry_keeps_the_spring_exactly():
    """Rotating a loaded pair without any displacement of its contact points
    (dpos = dtheta = 0, only the normal turns) is the carry alone: |u_t| is
    kept to round-off (1e-14 relative over 1000 steps) and u_t stays in the
    tangent plane."""
    law, d, box, pos, fk, lp, state = pair()
    F, T = np.zeros((2, 3)), np.zeros((2, 3))
    fk(pos, *zeros2(), *zeros2(), d, box, lp, state, F, T)
    fk(pos, *zeros2(), np.array([[0, 0, 0], [0, 0.003, 0.002]]), np.zeros((2, 3)), d, box, lp, state, F, T)
    slot = np.flatnonzero(state[0] >= 0)[0]
    u0 = np.linalg.norm(state[2][slot])
    axis = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    c = pos.mean(0)
    for k in range(1000):
        rot = rotation(axis, 0.002 * (k + 1))
        p = c + (pos - c) @ rot.T
        fk(p, *zeros2(), *zeros2(), d, box, lp, state, F, T)
        n = (p[1] - p[0]) / 1.19
        u = state[2][slot]
        assert abs(u @ n) <= 1e-14 * u0
    assert abs(np.linalg.norm(u) - u0) <= 1e-14 * u0


def test_rigid_rotation_of_a_contact_turns_the_spring_with_it():
    """Orbit and spin at the same rate (a rigid rotation of the pair): the
    contact points do not move relative to each other, so |u_t| changes only
    by the chord-versus-arc residue O(r dalpha^3) per step (bounded by
    K r dalpha^3 in total), and u_t turns with the pair: its angle to the
    rigidly rotated start is at most Theta dalpha / 4 (the carry's O(dalpha^2)
    per step, module docstring); u_t stays in the tangent plane; the force
    is f_n n - k_t u_t."""
    law, d, box, pos, fk, lp, state = pair()
    F, T = np.zeros((2, 3)), np.zeros((2, 3))
    fk(pos, *zeros2(), *zeros2(), d, box, lp, state, F, T)
    fk(pos, *zeros2(), np.array([[0, 0, 0], [0, 0.003, 0.002]]), np.zeros((2, 3)), d, box, lp, state, F, T)
    slot = np.flatnonzero(state[0] >= 0)[0]
    u0 = state[2][slot].copy()
    axis = np.array([0.0, 0.6, 0.8])   # not normal to the spring: its direction error is generic
    c = pos.mean(0)
    steps, theta_total = 2000, 0.5 * np.pi
    da = theta_total / steps
    x = pos.copy()
    for k in range(steps):
        new = c + (pos - c) @ rotation(axis, (k + 1) * da).T
        fk(new, *zeros2(), new - x, np.tile(da * axis, (2, 1)), d, box, lp, state, F, T)
        x = new
    u1 = state[2][slot]
    r = 1.19
    assert abs(np.linalg.norm(u1) - np.linalg.norm(u0)) <= steps * r * da ** 3
    target = rotation(axis, theta_total) @ u0
    angle = np.arccos(np.clip(u1 @ target / (np.linalg.norm(u1) * np.linalg.norm(target)), -1, 1))
    assert angle <= theta_total * da / 4 * 1.01 + 1e-7
    n = (x[1] - x[0]) / r
    assert abs(u1 @ n) <= 1e-13 * np.linalg.norm(u1)
    kn = 1 / 1.2 ** 2
    np.testing.assert_allclose(F[1], kn * (1.2 - r) * n - law.params.kt_ratio * kn * u1, rtol=1e-12)
    # torques from the middle of the overlap: T_i + T_j + r x F_j = 0
    np.testing.assert_allclose(T[0] + T[1] + np.cross(x[1] - x[0], F[1]), 0.0, atol=1e-16)


def rotation(axis, angle):
    """Rodrigues' rotation matrix about the unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_history_reset_on_separation_and_new_contacts_start_at_zero():
    law, d, box, pos, fk, lp, state = pair(mu=1.0)
    F, T = np.zeros((2, 3)), np.zeros((2, 3))
    fk(pos, *zeros2(), *zeros2(), d, box, lp, state, F, T)
    assert np.all(state[2][state[0] >= 0] == 0.0)           # a new contact: u_t = 0
    fk(pos, *zeros2(), np.array([[0, 0, 0], [0, 0.002, 0]]), np.zeros((2, 3)), d, box, lp, state, F, T)
    assert np.abs(state[2][state[0] >= 0]).max() > 0
    apart = pos + np.array([[-0.02, 0, 0], [0.02, 0, 0]])      # r = 1.23 > s = 1.2
    fk(apart, *zeros2(), apart - pos, np.zeros((2, 3)), d, box, lp, state, F, T)
    assert not np.any(state[0] >= 0) and np.all(F == 0) and np.all(T == 0)
    fk(pos, *zeros2(), pos - apart, np.zeros((2, 3)), d, box, lp, state, F, T)
    assert np.sum(state[0] >= 0) == 1 and np.all(state[2][state[0] >= 0] == 0.0)


def test_history_round_trips_with_periodic_images_in_a_small_cell():
    """N = 4 spheres in a cell of side 1.8 (pairs touch through several
    images): the stored history (find_contacts convention, shifts (k, 3))
    holds one entry per touching image, turns back into the same kernel
    state from wrapped positions, and the law's energy reference matches the
    kernel's energy to 1e-12."""
    d = sphere_diameters(4)
    box = cube_for_fraction(d, 0.7)
    assert box[0] < 2 * 1.4
    rng = np.random.default_rng(4)
    pos = rng.random((4, 3)) * box
    law = CundallStrack({"mu": 0.5})
    dyn = Dynamics(law, pos, rng.normal(0, 0.01, (4, 3)), d, box)
    dyn.run(50, 0.02)
    h = law.history_of(dyn.state, dyn.pos, box)
    pairs, shifts, _, _ = contacts_nd(dyn.pos, d, box)
    assert np.array_equal(h["pairs"], pairs) and np.array_equal(h["shifts"], shifts)
    assert len(np.unique(h["pairs"], axis=0)) < len(h["pairs"])   # one pair, several images
    wrapped = np.mod(dyn.pos, box)
    back = law.history_of(law.new_state(4, h, dyn.pos, box), wrapped, box)
    for k in h:
        np.testing.assert_array_equal(back[k], h[k])
    assert law.energy(dyn.scene()) == pytest.approx(dyn.V, rel=1e-12)
    cf = law.contact_forces(dyn.scene())
    assert cf["f_t"].shape == (len(pairs), 3)


# -- relaxation with rotations ------------------------------------------------
def net_force_torque(scene, cf):
    """Net force and torque / radius (components) on every sphere from the
    stored contact forces, lever arms to the middle of the overlap as in the
    kernel (independent of the kernel's arithmetic)."""
    pos, d, box = scene.positions, scene.diameters, scene.box
    i, j = cf["pairs"][:, 0], cf["pairs"][:, 1]
    dr = pos[j] - pos[i]
    r = dr - box * np.round(dr / box) + cf["shifts"] * box
    n = r / cf["distances"][:, None]
    f = cf["f_n"][:, None] * n + cf["f_t"]
    delta = 0.5 * (d[i] + d[j]) - cf["distances"]
    nxf = np.cross(n, cf["f_t"])
    out = np.zeros((scene.n, 6))
    np.add.at(out[:, :3], j, f)
    np.add.at(out[:, :3], i, -f)
    np.add.at(out[:, 3:], i, -(0.5 * (d[i] - delta))[:, None] * nxf)
    np.add.at(out[:, 3:], j, -(0.5 * (d[j] - delta))[:, None] * nxf)
    out[:, 3:] /= 0.5 * d[:, None]
    return out


@pytest.mark.parametrize("minimizer", [Fire(), DampedMD({"gamma": 0.5, "gamma_rot": 0.5})],
                         ids=["fire", "damped_md"])
def test_relax_reaches_force_and_torque_balance(minimizer):
    """Minimizer.relax of spheres with friction: converged, and the stored
    contact forces balance every sphere (force components and torque
    components / radius) to the tolerance ftol sqrt(2V/N) (the reference
    recomputes the kernel's forces to round-off, 1e-9 of it), within the
    Coulomb cone; relaxing the result again takes no step."""
    n = 16
    d = sphere_diameters(n)
    box = cube_for_fraction(d, 0.7)
    rng = np.random.default_rng(2)
    law = CundallStrack({"mu": 0.3})
    r = minimizer.relax(law, Scene(rng.random((n, 3)) * box, d, box))
    assert r.status == "converged" and r.angles.shape == (n, 3)
    assert r.history["shifts"].shape[1] == 3 and r.history["u_t"].shape[1] == 3
    scene = Scene(r.positions, d, box, r.angles, r.history)
    cf = law.contact_forces(scene)
    net = net_force_torque(scene, cf)
    tol = 1e-5 * np.sqrt(2 * r.energy / n)
    assert np.abs(net).max() <= tol * (1 + 1e-9)
    assert np.abs(cf["f_t"]).max() > 1e-3 * cf["f_n"].mean()   # friction carries load
    assert np.all(np.linalg.norm(cf["f_t"], axis=1) <= 0.3 * cf["f_n"] * (1 + COULOMB_RTOL))
    assert law.energy(scene) == pytest.approx(r.energy, rel=1e-12)
    again = minimizer.relax(law, scene)
    assert again.status == "converged" and again.steps == 0


# -- the same model as LAMMPS GRANULAR ----------------------------------------
def test_agrees_with_lammps_granular_over_300_steps():
    """The benchmark's system (N = 128 spheres at phi = 0.68, mu = 0.1, dt = 0.05)
    run 300 steps by us and by LAMMPS (sphere, nve/sphere, hooke +
    linear_history) from the same state; skipped without LAMMPS.  The models
    differ by design at O(overlap) ~ 1e-2 (lever arms of the slip, LAMMPS'
    half-step normal), measured 2.8e-4 in position and 4.8e-2 of max|omega| in
    angular velocity.  Allowed: 1.5e-3 and 0.15.  A wrong model is far off:
    I = m r^2 / 2 instead of 2/5 gives 4e-3 and 0.61, k_t 22% too stiff 3e-3
    and 0.58, mu = 0.2 gives 2e-2 and 1.7 (measured with the same script)."""
    from benchmarks.bench_cs_dynamics_3d import lammps_run, load_lammps, ours, start_state

    lammps = load_lammps()
    if lammps is None:
        pytest.skip("LAMMPS not installed (pip install lammps mpich): a benchmark dependency")
    n = 128
    pos, vel, d, box = start_state(n, 0.01)
    _, _, x_ours, w_ours = ours(n, pos, vel, d, box, 300, "all_pairs")
    _, x_lmp, w_lmp = lammps_run(lammps, n, pos, vel, d, box, 300, 0.3)
    dx = x_ours - x_lmp
    assert np.abs(dx - box * np.round(dx / box)).max() < 1.5e-3
    assert np.abs(w_ours - w_lmp).max() < 0.15 * np.abs(w_lmp).max()
    assert np.abs(w_lmp).max() > 1e-3   # the spheres do spin: the comparison has content
