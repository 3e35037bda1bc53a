"""Spring-network enumeration (issue 5): constraints, solvers, volumes, kind.

Tolerances (each stated where it is used):

* lambda = 1 reproduces the parent to 1e-6 in positions and box (the
  parent's contacts overlap by ~1e-8 at the V/N ~ 1e-16 window);
* direct points satisfy |r/s - lambda| <= 1e-10 (Newton stops at 1e-12),
  springs points <= 1e-6 (overlaps ~1e-8 at the window); no other backbone
  pair overlaps (min r/s - 1 > 0);
* the two solvers agree to 1e-6 in (positions, L) at the springs' lambdas,
  and on the end of a branch to 5e-3 in lambda (the springs' contacts
  unload gradually near a tension end);
* V(mu) of one line changes by < 1e-3 (relative) between ds = 5e-3 and
  2.5e-3 and the changes shrink on refinement (second order);
* Cundall-Strack m = 1 packings of N = 6 (mu = 0.02, 0.2) lie within 0.05
  (sorted distance-matrix spectrum, max abs, small diameters) and 1e-3 in
  phi of the spring-network m = 1 lines: fraction >= 0.5 required, 0.63
  measured (slow; skipped without the plugin).
"""
from __future__ import annotations

import importlib.util
import json
import math
import textwrap

import numpy as np
import pytest

from framework.interfaces import EnumerationTask
from framework.physics.packing import bidisperse_diameters, find_contacts, minimum_image, observe
from framework.physics.volumes import line_volume, mu_angle, sheet_triangles, sheet_volume, small_mu_slope
from plugins.contact_laws.frictionless import Frictionless
from plugins.enumerators.continuation import Tracer
from plugins.enumerators.jamming import Jamming
from plugins.enumerators.spring_constraints import ConstraintSystem, ParentError
from plugins.enumerators.spring_network import SpringNetwork, broken_sets
from plugins.minimizers.fire import Fire


@pytest.fixture(scope="module")
def parents():
    """Distinct-ish N = 6 m = 0 frictionless packings (no rattlers)."""
    task = EnumerationTask(n=6, diameters=bidisperse_diameters(6), law=Frictionless(), minimizer=Fire(),
                           seed=11, count=40)
    out = []
    for p in Jamming().generate(task):
        net, obs = observe(p, 3)
        if p.meta["status"] == "jammed" and obs.saddle_order == 0 and obs.n_prime == 6:
            if all(abs(p.phi - q.phi) > 1e-6 for q in out):
                out.append(p)
    assert len(out) >= 3
    return out


def _periodic_distance(a, b, box):
    return float(np.max(np.abs(minimum_image(a - b, box))))


# -- constraints and the parent -----------------------------------------------
def _numpy_residual(sysm, u, lam):
    """The array expressions the compiled residual replaced (commit f52db10)."""
    X, _ = sysm.split(u)
    r = sysm.bars(u)
    g = np.hypot(r[:, 0], r[:, 1]) / sysm.s - sysm.lambdas_full(lam)
    return np.concatenate([g, X.mean(axis=0) - sysm.x0.mean(axis=0)])


def _numpy_jacobian(sysm, u):
    r = sysm.bars(u)
    d = np.hypot(r[:, 0], r[:, 1])
    nrm = r / (d * sysm.s)[:, None]
    k, n = sysm.k, sysm.n_prime
    J = np.zeros((k + 2, 2 * n + 1))
    rows = np.arange(k)
    for comp in (0, 1):
        J[rows, 2 * sysm.pairs[:, 1] + comp] += nrm[:, comp]
        J[rows, 2 * sysm.pairs[:, 0] + comp] -= nrm[:, comp]
    J[rows, -1] = np.sum(nrm * sysm.images, axis=1)
    J[k, 0:2 * n:2] = 1.0 / n
    J[k + 1, 1:2 * n:2] = 1.0 / n
    return J


def test_compiled_residual_and_jacobian_are_the_numpy_ones_bit_for_bit(parents):
    """Same operations in the same order: equal to the last bit (and the
    sign of zeros), at the parents and at random states around them, so
    that the branches traced are those of the numpy code."""
    rng = np.random.default_rng(3)
    sn = SpringNetwork()
    for parent in parents:
        base = sn.system(parent)
        for broken in ((), (0,), (1, 4)):
            sysm = base.with_broken(broken)
            for scale in (0.0, 1e-9, 1e-3, 0.1):
                u = sysm.u0() + scale * rng.standard_normal(sysm.u0().shape)
                lam = 1.0 + 0.3 * rng.random(sysm.m)
                for new, ref in ((sysm.residual(u, lam), _numpy_residual(sysm, u, lam)),
                                 (sysm.jacobian(u), _numpy_jacobian(sysm, u))):
                    assert new.shape == ref.shape and new.dtype == ref.dtype
                    assert np.array_equal(new.view(np.int64), ref.view(np.int64))


def test_lambda_one_reproduces_parent(parents):
    sn = SpringNetwork()
    for parent in parents:
        base = sn.system(parent)
        assert base.k == 2 * base.n_prime - 1
        br = sn.trace(base.with_broken((0,)))
        first = br.nodes[0]
        assert first.lam[0] == 1.0
        pos, box = br.system.positions_full(first.u)
        assert abs(box[0] - parent.box[0]) < 1e-6
        assert _periodic_distance(pos, parent.positions, box) < 1e-6
        # the kept network at lambda = 1 is the parent's contact list minus the broken one
        pairs, *_ = find_contacts(parent.positions, parent.diameters, parent.box)
        net = br.system.kept_network(first.u)
        assert len(net.pairs) == len(pairs) - 1
        assert np.allclose(net.distances, 0.5 * parent.diameters[net.pairs].sum(axis=1), atol=1e-12)


def test_not_m0_parent_is_refused(parents):
    p = parents[0]
    with pytest.raises(ParentError, match="square cell"):
        ConstraintSystem.from_parent(p.with_(box=np.array([p.box[0], 1.01 * p.box[1]])))
    with pytest.raises(ParentError, match="not an m = 0"):
        ConstraintSystem.from_parent(p.with_(box=p.box * 1.01, positions=p.positions * 1.01))


def test_direct_points_satisfy_constraints_and_no_other_overlap(parents):
    sn = SpringNetwork({"ds": 1e-2})
    base = sn.system(parents[0])
    ends = set()
    for broken in broken_sets(base.k, 1):
        br = sn.trace(base.with_broken(broken))
        ends.add(br.end_reason)
        assert len(br.points) >= 2
        lam = np.array([nd.lam[0] for nd in br.points])
        assert lam[0] == 1.0 and np.all(lam[1:] > 1.0)
        for nd in br.points:
            assert br.system.constraint_error(nd.u, nd.lam) <= 1e-10
            assert np.min(br.system.gaps(nd.u)) > 0.0
        # the stored packing: at most the kept pairs (at r = s up to round-off) are found by r < s
        pos, box = br.system.positions_full(br.points[-1].u)
        pairs, *_ = find_contacts(pos, parents[0].diameters, box)
        assert len(pairs) <= base.k - 1   # only kept pairs can be (round-off) below s
    assert ends <= {"contact", "tension", "singular", "lambda_max"}


def test_branch_counts_against_binomial(parents):
    sn = SpringNetwork()
    for parent in parents:
        base = sn.system(parent)
        for m in (1, 2):
            sets = broken_sets(base.k, m)
            assert len(sets) == math.comb(base.k, m)
        # genuine m = 2 branches: no disk is left with a single kept contact, and no
        # kept contact joins two disks left with two contacts each (a floppy pair)
        deg = np.bincount(base.pairs.ravel(), minlength=base.n_prime)
        expected = {"rattler": 0, "floppy_pair": 0, None: 0}
        for a, b in broken_sets(base.k, 2):
            left = deg - np.bincount(base.pairs[[a, b]].ravel(), minlength=base.n_prime)
            kept = [tuple(base.pairs[c]) for c in range(base.k) if c not in (a, b)]
            if (left < 2).any():
                expected["rattler"] += 1
            elif any(left[i] == 2 and left[j] == 2 for i, j in kept):
                expected["floppy_pair"] += 1
            else:
                expected[None] += 1
        found = {"rattler": 0, "floppy_pair": 0, None: 0}
        for s in broken_sets(base.k, 2):
            found[base.with_broken(s).not_genuine_reason] += 1
        assert found == expected
        assert sum(base.with_broken(s).genuine for s in broken_sets(base.k, 2)) == expected[None]
        assert all(base.with_broken(s).genuine for s in broken_sets(base.k, 1))


def test_two_solvers_agree_on_a_branch(parents):
    direct = SpringNetwork({"ds": 5e-3})
    springs = SpringNetwork({"solver": "springs", "dlambda": 0.02})
    base = direct.system(parents[0])
    for broken in [(0,), (base.k - 1,)]:
        bd = direct.trace(base.with_broken(broken))
        bs = springs.trace(base.with_broken(broken), Fire(), Frictionless())
        assert len(bs.nodes) >= 2
        tr = Tracer(bd.system, direct.params)
        lam_d = np.array([nd.lam[0] for nd in bd.nodes])
        for nd in bs.nodes:
            assert bs.system.constraint_error(nd.u, nd.lam) <= 1e-6
            k = int(np.argmin(np.abs(lam_d - nd.lam[0])))
            u, ok = tr.newton(bd.nodes[k].u, nd.lam)
            assert ok and np.max(np.abs(u - nd.u)) <= 1e-6
        if bd.end_reason in ("contact", "tension") and max(lam_d) == bd.nodes[-1].lam[0]:
            assert abs(bs.nodes[-1].lam[0] - bd.nodes[-1].lam[0]) <= 5e-3


def test_springs_with_frictional_tension_is_refused():
    with pytest.raises(ValueError, match="tension 'spring'"):
        SpringNetwork({"solver": "springs", "tension": "frictional"})


def test_sheet_points_satisfy_constraints(parents):
    sn = SpringNetwork({"dlambda": 0.05})
    base = sn.system(parents[0])
    br = sn.trace(base.with_broken((0, 1)))
    assert br.nodes[0].grid == (0, 0) and len(br.points) >= 1
    for nd in br.points:
        assert np.all(nd.lam >= 1.0)
        assert br.system.constraint_error(nd.u, nd.lam) <= 1e-10
        assert np.min(br.system.gaps(nd.u)) > 0.0
        assert nd.jac_config > 0.0


# -- volumes --------------------------------------------------------------------
def test_line_volume_exact_for_linear_data():
    s = np.linspace(0.0, 2.0, 5)
    mu_min = 0.5 * s            # linear along the line, J = 3
    mu = np.array([0.0, 0.25, 0.5, 1.0, 5.0])
    V = line_volume(s, 3.0 * np.ones(5), np.ones(5), mu_min, mu)
    # mu_min <= mu on s <= tan-linear interpolation; exact for phi linear only
    # to first order, so compare through the angle
    phi = mu_angle(mu_min)
    s_cut = np.interp(np.arctan(mu), phi, s, right=2.0)
    assert np.allclose(V, 3.0 * s_cut, atol=1e-12)
    # an end halfway through the last segment (margin 1 -> -1)
    e = np.array([1.0, 1.0, 1.0, 1.0, -1.0])
    assert np.isclose(line_volume(s, np.ones(5), e, np.zeros(5), [1.0])[0], 1.75)
    assert line_volume(s, np.ones(5), np.ones(5), np.full(5, np.inf), [1e9])[0] == 0.0


def test_sheet_volume_exact_for_linear_data():
    h = 0.1
    grid = {}
    for a in range(11):
        for b in range(6):
            x = h * a
            # mu_min whose angle is linear in x: atan(mu_min) = x;  margin 0.8 - x
            grid[(a, b)] = (0.8 - x, math.tan(x), 2.0)
    tris = sheet_triangles(grid, h)
    assert tris.shape == (2 * 10 * 5, 3, 5)
    mu = np.tan(np.array([0.0, 0.3, 0.8, 1.2]))
    V = sheet_volume(tris, mu)
    width = np.minimum(np.arctan(mu), 0.8)
    assert np.allclose(V, 2.0 * width * 0.5, atol=1e-12)
    assert np.allclose(sheet_volume(tris, mu, use_element=False), width * 0.5, atol=1e-12)


def test_sheet_element_interpolation_holds_a_fold_singularity():
    """The sheet quadrature takes J^-2 linear on a triangle (near a fold of
    the sheet in lambda J ~ 1/sqrt(d), so J^-2 ~ d is linear).  Checked
    against a 200 x 200 midpoint subdivision of the triangle (error ~1e-4 of
    the mean for these values): a vertex with J = 1e7 must not lend its
    value to the triangle; constant J is exact; smooth J agrees with the
    linear mean to second order in the variation."""
    from framework.physics.volumes import _mean_element

    def reference(j):
        w = 1.0 / np.asarray(j, float) ** 2
        n = 200
        a, b = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
        # map the unit square onto the triangle (Duffy), with its Jacobian 1 - a
        x, y = a, b * (1.0 - a)
        ww = w[0] * (1 - x - y) + w[1] * x + w[2] * y
        return float(np.sum(ww ** -0.5 * (1.0 - a)) / np.sum(1.0 - a))

    for j in [(1e7, 1.0, 1.2), (1.0, 2.0, 3.0), (0.3, 40.0, 2.0)]:
        assert _mean_element(*j) == pytest.approx(reference(j), rel=1e-3)
    assert _mean_element(2.0, 2.0, 2.0) == 2.0
    smooth = (1.0, 1.01, 0.995)
    assert abs(_mean_element(*smooth) - np.mean(smooth)) < 1e-4


def test_slope_fit_recovers_power():
    mu = np.logspace(-4, 0, 41)
    fit = small_mu_slope(mu, 7.0 * mu ** 2, 2, 1e-3, 1e-2)
    assert abs(fit["slope"] - 1.0) < 1e-10 and fit["points"] == 11


def test_line_volume_converges_with_ds(parents):
    """V(mu) of one m = 1 line at ds = 2e-2, 1e-2, 5e-3, 2.5e-3 (mu_min by
    the frictional LP when present, else by the spring self-stress proxy)."""
    base = SpringNetwork().system(parents[0])
    mu_grid = np.array([0.02, 0.05, 0.1, 0.3, 1.0, np.inf])
    estimator = _estimator()
    values = []
    for ds in (2e-2, 1e-2, 5e-3, 2.5e-3):
        br = SpringNetwork({"ds": ds}).trace(base.with_broken((0,)))
        mus = [estimator(br.system, nd.u) for nd in br.nodes]
        values.append(line_volume([nd.coords[0] for nd in br.nodes], [nd.jac_config for nd in br.nodes],
                                  [nd.margin for nd in br.nodes], mus, mu_grid))
    values = np.array(values)
    diffs = np.max(np.abs(np.diff(values, axis=0)), axis=1)
    assert values[-1, -1] > 0
    assert diffs[-1] <= 1e-3 * values[-1, -1]
    assert diffs[-1] < diffs[0]


def test_sheet_volume_converges_with_dlambda(parents):
    base = SpringNetwork().system(parents[0])
    totals = []
    for h in (0.08, 0.04, 0.02):
        br = SpringNetwork({"dlambda": h}).trace(base.with_broken((0, base.k - 1)))
        grid = {nd.grid: (nd.margin, 0.0, nd.jac_config) for nd in br.nodes}
        totals.append(sheet_volume(sheet_triangles(grid, h), [1.0])[0])
    assert totals[-1] > 0
    assert abs(totals[2] - totals[1]) < abs(totals[1] - totals[0]) + 1e-12
    assert abs(totals[2] - totals[1]) <= 0.05 * totals[2]


# -- zeros of mu_min ------------------------------------------------------------------
@pytest.fixture(scope="module")
def lp_estimator():
    return pytest.importorskip("plugins.stability.lp").LPEstimator()


def _lines_with_zero(parents, kind="one_signed"):
    sn = SpringNetwork({"ds": 5e-3})
    for parent in parents:
        base = sn.system(parent)
        for b in range(base.k):
            br = sn.trace(base.with_broken((b,)))
            if any(ev["kind"] == kind for ev in br.info["events"]):
                yield br


def test_m1_zero_of_mu_min_is_a_node_and_volume_is_linear(parents, lp_estimator):
    """At a sign change of dL/ds the kept contacts have a frictionless
    self-stress; one-signed, it makes mu_min = 0 there.  The node is found by
    Brent's method to 1e-14 in s, so |dL/ds| there is ~1e-14 (asserted 1e-10),
    and the LP then certifies mu_min = 0 exactly (its frictionless phase
    accepts G(0) <= 1e-10: asserted mu_min <= 1e-10).  With that node and its
    refinement nodes the branch's V_1(mu) is linear down to mu = 1e-6: slope
    1 to 1e-3 on [1e-6, 1e-4] (mu_min ~ |s - s*| there; a piecewise-linear
    interpolant through the zero is exact to first order)."""
    from framework.kinds.spring_network import classify_zeros

    br = next(_lines_with_zero(parents), None)
    assert br is not None, "no m = 1 branch of the fixture parents crosses a one-signed zero"
    (i,) = [i for i, nd in enumerate(br.nodes) if nd.info.get("event") == "one_signed"][:1]
    node = br.nodes[i]
    assert abs(node.info["tangent"][-2]) <= 1e-10
    mus = np.array([lp_estimator.mu_min(br.system.kept_network(nd.u)).mu_min for nd in br.nodes])
    assert mus[i] <= 1e-10
    classify_zeros(br, mus)
    assert br.info["events"][0]["zero"] == "linear"
    mu = np.logspace(-6, -4, 9)
    V = line_volume([nd.coords[0] for nd in br.nodes], [nd.jac_config for nd in br.nodes],
                    [nd.margin for nd in br.nodes], mus, mu)
    fit = small_mu_slope(mu, V, 1, 1e-6, 1e-4)
    assert fit["points"] == 9 and abs(fit["slope"] - 1.0) <= 1e-3
    # without the event node the same branch has no volume this low
    plain = SpringNetwork({"ds": 5e-3, "events": False}).trace(br.system)
    mus_plain = [lp_estimator.mu_min(br.system.kept_network(nd.u)).mu_min for nd in plain.nodes]
    assert min(mus_plain) > 1e-6
    assert line_volume([nd.coords[0] for nd in plain.nodes], [nd.jac_config for nd in plain.nodes],
                       [nd.margin for nd in plain.nodes], mus_plain, [1e-6])[0] == 0.0


def test_m2_linear_zero_gives_volume_c_mu_squared(parents, lp_estimator):
    """Around a non-degenerate critical point of L with a one-signed kept
    self-stress, mu_min = h(theta) r to first order, so V_2(mu) = c mu^2 with
    c = J / 2 * integral dtheta / h(theta)^2 (J the Gram element there).  c is
    computed independently from 128 rays at r = 1e-6 (each point solved by
    Newton, mu_min by the LP); the fan's 36-ray triangulation (32 + 4 corner
    directions) must match it to 2% (linear interpolation of mu_min between
    rays: error O(dtheta^2)) at mu = 1e-7 and 1e-6."""
    from framework.kinds.spring_network import _sheet_triangles, classify_zeros
    from plugins.enumerators.continuation import SheetTracer

    sn = SpringNetwork({"dlambda": 0.04})
    found = None
    for parent in parents:
        base = sn.system(parent)
        for pair in broken_sets(base.k, 2):
            system = base.with_broken(pair)
            if not system.genuine:
                continue
            tracer = SheetTracer(system, sn.params)
            br = tracer.trace()
            crit = [c for c in br.info["critical_points"] if c.get("fan_nodes")]
            if not crit:
                continue
            mus = np.array([lp_estimator.mu_min(system.kept_network(nd.u)).mu_min for nd in br.nodes])
            classify_zeros(br, mus)
            # well inside the sheet (a zero on its edge has part of its disc outside)
            lin = [f for f, c in enumerate(br.info["critical_points"])
                   if c.get("zero") == "linear" and c["margin"] > 1e-3]
            if lin:
                found = (tracer, br, mus, lin[0])
                break
        if found:
            break
    assert found is not None, "no genuine m = 2 sheet of the fixture parents has a linear zero"
    tracer, br, mus, f = found
    crit = br.info["critical_points"][f]
    (i,) = [i for i, nd in enumerate(br.nodes) if nd.info.get("fan") == (f, -1, -1)]
    centre = br.nodes[i]
    assert mus[i] <= 1e-10
    r, angles = 1e-6, np.linspace(0.0, 2.0 * np.pi, 128, endpoint=False)
    inv_h2 = []
    for t in angles:
        lam = centre.lam + r * np.array([np.cos(t), np.sin(t)])
        u, ok = tracer.newton(centre.u + tracer.sys.dudlambda(centre.u) @ (lam - centre.lam), lam)
        assert ok and tracer.margin_value(tracer.margins(u, lam, False)) > 0.0
        inv_h2.append((r / lp_estimator.mu_min(br.system.kept_network(u)).mu_min) ** 2)
    c = 0.5 * centre.jac_config * np.mean(inv_h2) * 2.0 * np.pi
    tris, _ = _sheet_triangles(br, mus, True)
    mu = np.array([1e-7, 1e-6])
    V = sheet_volume(tris, mu)
    assert crit["kind"] == "one_signed" and not crit["degenerate"]
    assert np.allclose(V / mu ** 2, c, rtol=0.02), (V / mu ** 2, c)


def test_fold_indicator_changes_sign_exactly_where_the_line_folds_in_lambda(parents):
    """A line followed in arc length folds back in lambda where dlambda/ds
    changes sign; there the constraint Jacobian at fixed lambda is singular,
    so its Hadamard ratio det J / prod |rows| (the fold margin of sheets)
    must change sign between the two nodes around each fold, and nowhere
    else along the line (its sign flips only through zero)."""
    sn = SpringNetwork({"ds": 1e-2, "tension": "frictional"})
    folds = 0
    for parent in parents:
        base = sn.system(parent)
        for b in range(base.k):
            br = sn.trace(base.with_broken((b,)))
            dlam = np.array([nd.info["tangent"][-1] for nd in br.nodes])
            fold = np.array([br.system.fold_indicator(nd.u) for nd in br.nodes])
            assert np.all(np.abs(fold) <= 1.0 + 1e-12)
            turn = np.sign(dlam[1:]) != np.sign(dlam[:-1])
            flip = np.sign(fold[1:]) != np.sign(fold[:-1])
            assert np.array_equal(turn, flip)
            folds += int(turn.sum())
        if folds:
            break   # every line of one parent checked, folds among them
    assert folds > 0, "no fixture line folds in lambda: the test checked nothing"


def test_lp_frictionless_certificate_with_round_off_negative_is_cleaned(parents, lp_estimator, monkeypatch):
    """HiGHS may return a frictionless optimum with f_n = -5e-11 on an
    unloaded contact; uncleaned, the checked ratio |f_t|/f_n is infinite and
    mu_min = inf is stored with status 'optimal'.  The estimator must clean
    it (|f_n| below zero_force = 1e-9 of the largest counts as unloaded)."""
    import plugins.stability.cone_lp as cone_lp

    from framework.physics.packing import ContactNetwork

    br = next(_lines_with_zero(parents))
    node = [nd for nd in br.nodes if nd.info.get("event") == "one_signed"][0]
    kept = br.system.kept_network(node.u)
    # the same network with its first contact doubled: the frictionless LP's
    # vertex solution loads one copy and leaves the other at exactly 0
    dup = np.r_[np.arange(len(kept.pairs)), 0]
    net = ContactNetwork(kept.positions, kept.diameters, kept.box, kept.pairs[dup], kept.shifts[dup],
                         kept.branch[dup], kept.distances[dup], kept.alive, kept.min_contacts)
    honest = lp_estimator.mu_min(net)
    assert honest.mu_min == 0.0 and honest.residual <= 1e-9
    original = cone_lp.WarmConeModel.frictionless

    def with_negative(self):
        f = original(self)
        zero = np.flatnonzero(f[:self.k] == 0.0)
        assert zero.size, "the frictionless certificate has no unloaded contact to perturb"
        f[zero[0]] = -5e-11 * float(np.max(f[:self.k]))
        return f

    monkeypatch.setattr(cone_lp.WarmConeModel, "frictionless", with_negative)
    res = lp_estimator.mu_min(net)
    assert res.status == "optimal" and res.mu_min == 0.0 and res.residual <= 1e-9


def test_lp_falls_back_when_highs_fails_and_reports_failure_as_status(parents, lp_estimator, monkeypatch):
    """A HiGHS 'Unknown' status must not end an experiment: the estimator
    retries with cold scipy solves (dual simplex, then interior point) and,
    when every method fails, returns status 'failed' with mu_min NaN."""
    import plugins.stability.cone_lp as cone_lp

    base = SpringNetwork().system(parents[0])
    br = SpringNetwork({"ds": 2e-2}).trace(base.with_broken((0,)))
    net = br.system.kept_network(br.nodes[len(br.nodes) // 2].u)
    reference = lp_estimator.mu_min(net)

    def fail(self, phi, ipm=False):
        raise cone_lp.LPSolveError("HiGHS failed at phi = 0.0: Unknown")

    monkeypatch.setattr(cone_lp.WarmConeModel, "solve", fail)
    res = lp_estimator.mu_min(net)
    assert res.info["fallback"]["method"] == "highs" and res.status == reference.status
    assert res.mu_min == pytest.approx(reference.mu_min, rel=1e-7, abs=1e-12)
    monkeypatch.setattr(cone_lp.LinprogConeModel, "solve", fail)
    res = lp_estimator.mu_min(net)
    assert res.status == "failed" and math.isnan(res.mu_min) and len(res.info["errors"]) == 3


def _estimator():
    if importlib.util.find_spec("plugins.stability.lp") is not None:
        from plugins.stability.lp import LPEstimator

        lp = LPEstimator()
        return lambda system, u: lp.mu_min(system.kept_network(u)).mu_min
    return lambda system, u: abs(system.self_stress(u)[0][list(system.broken)]).max()


# -- the experiment kind ------------------------------------------------------------
@pytest.fixture
def registry():
    import framework.kinds
    import plugins.enumerators.spring_network as sn_module
    from framework.plugins import Registry, hookimpl

    class Kinds:
        @hookimpl
        def families_experiment_kinds(self):
            from framework.kinds.spring_network import SpringNetworkKind

            return [SpringNetworkKind()]

    modules = [sn_module, Kinds(), framework.kinds]
    if importlib.util.find_spec("plugins.stability.lp") is not None:
        import plugins.stability.lp as lp_module

        modules.append(lp_module)
    return Registry(modules=modules)


def test_kind_stores_branches_points_and_volumes(db_url, registry, monkeypatch, write_yaml):
    import framework.experiments as fe
    from framework.config import ConfigError, load_config
    from framework.store import Store

    if "lp" not in registry.names("stability"):
        pytest.skip("the lp stability estimator is not available")
    monkeypatch.setattr(fe, "default_registry", lambda: registry)
    store = Store(db_url)
    kinds = fe.experiment_kinds(registry)
    bad = write_yaml("""
        name: sn
        kind: spring_network
        parents: {experiment: missing}
        orders: [1]
        """, "bad.yaml")
    with pytest.raises(ConfigError, match="no stored experiment"):
        fe.run_experiment(load_config(bad, kinds, registry), store, progress=False, registry=registry)
    jam = write_yaml("""
        name: jam6
        kind: jamming_ensemble
        seed: 5
        n: 6
        trials: 30
        trials_per_unit: 30
        """, "jam.yaml")
    fe.run_experiment(load_config(jam, kinds, registry), store, progress=False, registry=registry)
    fam = store.packings(store.find_experiment("jam6").id, saddle_order=0)[0].family
    sn_yaml = textwrap.dedent(f"""
        name: sn
        kind: spring_network
        parents: {{experiment: jam6, families: [{fam}]}}
        orders: [1]
        enumerator: {{name: spring_network, params: {{ds: 0.02}}}}
        mu_grid: {{low: 1.0e-3, high: 1.0, points: 7}}
        """)
    cfg = load_config(write_yaml(sn_yaml, "sn.yaml"), kinds, registry)
    exp = fe.run_experiment(cfg, store, progress=False, registry=registry)
    cols, rows = store.sql("select count(*), sum(genuine), sum(n_points) from branches where experiment_id = :e",
                           {"e": exp.id})
    n_br, n_gen, n_pts = rows[0]
    k = exp.summary["orders"]["1"]["parents"]
    (parent,) = k.values()
    assert n_br == parent["N_b"] == parent["found"] and n_gen == n_br
    _, r = store.sql("select count(*) from branch_points bp join branches b on b.id = bp.branch_id "
                     "where b.experiment_id = :e and bp.weight >= 0", {"e": exp.id})
    assert r[0][0] == n_pts == len(store.packings(exp.id))
    _, vol = store.sql("select measure, mu, volume from volumes where experiment_id = :e and m = 1 order by measure, mu",
                       {"e": exp.id})
    # 7 mu values x (configuration, parameter) for the genuine branches, and the same
    # over every branch under "<measure>_all" (all m = 1 branches are genuine here)
    assert len(vol) == 28
    conf = [v for meas, _, v in vol if meas == "configuration"]
    assert all(b >= a for a, b in zip(conf, conf[1:]))     # V_m(mu) is non-decreasing in mu
    assert conf == [v for meas, _, v in vol if meas == "configuration_all"]
    _, zeros = store.sql("select parameters, value from observables where experiment_id = :e "
                         "and observable = 'zeros_of_mu_min'", {"e": exp.id})
    _, branches = store.sql("select info from branches where experiment_id = :e", {"e": exp.id})
    events = sum(len(json.loads(i)["events"] if isinstance(i, str) else i["events"]) for (i,) in branches)
    assert sum(v for _, v in zeros) == events
    row = store.packings(exp.id)[0]
    assert row.saddle_order == 1 and row.n_contacts == 2 * row.n_prime - 2
    # the same branches traced in shares of 4 per work unit: the same rows, the same volumes
    split = load_config(write_yaml(sn_yaml.replace("name: sn", "name: sn_split") + "branches_per_unit: 4\n",
                                   "sn_split.yaml"), kinds, registry)
    exp2 = fe.run_experiment(split, store, progress=False, registry=registry)
    _, units = store.sql("select count(*) from work_units where experiment_id = :e", {"e": exp2.id})
    assert units[0][0] == math.ceil(n_br / 4) > 1
    q = "select broken, n_points, measure from branches where experiment_id = :e order by broken"
    assert store.sql(q, {"e": exp2.id})[1] == store.sql(q, {"e": exp.id})[1]
    q = "select measure, mu, volume from volumes where experiment_id = :e and m = 1 order by measure, mu"
    assert store.sql(q, {"e": exp2.id})[1] == vol


# -- Cundall-Strack packings on the m = 1 lines ----------------------------------------
@pytest.mark.slow
def test_cundall_strack_m1_packings_lie_on_spring_network_lines():
    if importlib.util.find_spec("plugins.contact_laws.cundall_strack") is None:
        pytest.skip("plugins.contact_laws.cundall_strack is not available")
    from plugins.contact_laws.cundall_strack import CundallStrack

    d = bidisperse_diameters(6)
    m0 = []
    task = EnumerationTask(n=6, diameters=d, law=Frictionless(), minimizer=Fire(), seed=2026, count=3000)
    for p in Jamming().generate(task):
        net, obs = observe(p, 3)
        if obs.saddle_order == 0 and all(abs(p.phi - q.phi) > 1e-6 for q, _ in m0):
            m0.append((p, obs))
    # measured: 146/233 = 0.63 with tension "spring" and 0.63 with
    # "frictional" (the longer frictional lines add nothing here).  The rest
    # are m = 1 packings not connected through lambda to a found m = 0 parent
    # (lines between two contact events) or of parents missed in 3000 trials.
    sn = SpringNetwork({"ds": 2e-3})
    lines = []  # (phi, spectrum) of every m = 1 branch point
    for parent, _ in m0:
        for br in sn.trace_parent(parent, 1):
            for nd in br.points:
                alive = br.system.kept_network(nd.u).alive
                q2, spec = br.system.invariants(nd.u, alive)
                lines.append((math.pi * np.sum(d ** 2) / 4 / nd.u[-1] ** 2, spec))
    cs = []
    for mu in (0.02, 0.2):
        task = EnumerationTask(n=6, diameters=d, law=CundallStrack({"mu": mu}), minimizer=Fire(), seed=7, count=300)
        for p in Jamming().generate(task):
            net, obs = observe(p, 2)
            if p.meta["status"] == "jammed" and obs.saddle_order == 1:
                cs.append((p.phi, obs.spectrum))
    if not cs:
        pytest.skip("no Cundall-Strack m = 1 packings were produced")
    near = 0
    for phi, spec in cs:
        best = min((np.max(np.abs(spec - s)) for ph, s in lines if s.shape == spec.shape and abs(ph - phi) < 1e-3),
                   default=np.inf)
        near += best <= 0.05
    fraction = near / len(cs)
    print(f"Cundall-Strack m = 1 packings within 0.05 of a spring-network line: {near}/{len(cs)} = {fraction:.3f}")
    assert fraction >= 0.5
