"""Exports read back with the readers users use: ASE (extended XYZ), gsd.hoomd
(GSD, HOOMD schema), json; contact forces stored with every packing."""
from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from framework.cli import main
from framework.experiments import load, run_experiment
from framework.physics.packing import backbone_mask, find_contacts
from framework.store import Store, decode_array, decode_dict

ase_io = pytest.importorskip("ase.io")
gsd_hoomd = pytest.importorskip("gsd.hoomd")

FRICTIONLESS = """
name: fl
kind: jamming_ensemble
seed: 3
n: 6
trials: 12
trials_per_unit: 6
"""
# mu = 0 is served by the frictionless law (no angles): frames of one file differ
FRICTIONAL = """
name: cs{suffix}
kind: jamming_ensemble
seed: 5
n: 8
mu: [0.0, 0.1]
trials: 3
trials_per_unit: 3
contact_law: {{name: cundall_strack, params: {{kt_ratio: 1.0}}}}
"""
PIPELINE = """
name: pipe
kind: pipeline
stages:
  - {name: pipe_fl, kind: jamming_ensemble, seed: 9, n: 6, trials: 4}
"""


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    url = f"sqlite:///{root / 'e.db'}"
    store = Store(url)
    for k, text in enumerate([FRICTIONLESS, FRICTIONAL.format(suffix=""),
                              FRICTIONAL.format(suffix="_off") + "store_contact_forces: false\n", PIPELINE]):
        path = root / f"e{k}.yaml"
        path.write_text(textwrap.dedent(text))
        run_experiment(load(path), store, progress=False)
    return url, store, root


def rows_of(store, name):
    return store.packings(store.find_experiment(name).id)


def export(url, *args):
    return main(["--db", url, "export", *args])


# -- contact forces --------------------------------------------------------------------
def test_contact_forces_are_stored_by_default_and_can_be_turned_off(db):
    _, store, _ = db
    for name in ("fl", "cs"):
        for r in rows_of(store, name):
            cf = decode_dict(r.contact_forces)
            pairs, shifts, _, _ = find_contacts(decode_array(r.positions), decode_array(r.diameters),
                                                decode_array(r.box))
            np.testing.assert_array_equal(cf["pairs"], pairs)
            np.testing.assert_array_equal(cf["shifts"], shifts)
            assert (cf["f_n"] > 0).all() and cf["sliding"].dtype == bool
    off = rows_of(store, "cs_off")
    assert all(r.contact_forces is None for r in off)
    assert all("sliding_fraction" in r.meta for r in off if r.mu > 0)   # the summary is kept


def test_storing_forces_leaves_the_packings_bit_for_bit(db):
    """Determinism: the same config with and without stored forces makes the same packings."""
    _, store, _ = db
    on, off = rows_of(store, "cs"), rows_of(store, "cs_off")
    assert len(on) == len(off) == 6
    for a, b in zip(sorted(on, key=lambda r: (r.mu, r.trial)), sorted(off, key=lambda r: (r.mu, r.trial))):
        for col in ("positions", "box", "angles", "history", "contacts", "spectrum"):
            assert getattr(a, col) == getattr(b, col), col
        assert (a.phi, a.energy, a.saddle_order, a.family) == (b.phi, b.energy, b.saddle_order, b.family)


# -- JSON ---------------------------------------------------------------------------------
def test_json_of_a_packing_has_named_contacts_forces_and_rattlers(db, capsys):
    url, store, _ = db
    row = [r for r in rows_of(store, "cs") if r.mu == 0.1][-1]   # a frictional one, whatever order units ran in
    assert export(url, "cs", "--packing", str(row.id)) == 0
    doc = json.loads(capsys.readouterr().out)
    pos, d, box = np.array(doc["positions"]), np.array(doc["diameters"]), np.array(doc["box"])
    np.testing.assert_array_equal(pos, decode_array(row.positions))      # bit for bit through JSON
    np.testing.assert_array_equal(d, decode_array(row.diameters))
    np.testing.assert_array_equal(box, decode_array(row.box))
    assert doc["packing_id"] == row.id and doc["mu"] == row.mu and doc["experiment"] == "cs"
    assert doc["experiment_parameters"]["contact_law"]["params"]["kt_ratio"] == 1.0
    assert doc["forces_source"] == "stored"
    stored = decode_dict(row.contact_forces)
    assert [c["f_n"] for c in doc["contacts"]] == stored["f_n"].tolist()
    assert [c["f_t"] for c in doc["contacts"]] == stored["f_t"].tolist()
    assert [c["sliding"] for c in doc["contacts"]] == stored["sliding"].tolist()
    for c in doc["contacts"]:
        assert set(c) == {"i", "j", "shift", "backbone", "f_n", "f_t", "sliding"}
        dr = pos[c["j"]] - pos[c["i"]]
        dr = dr - box * np.round(dr / box) + np.array(c["shift"]) * box
        assert np.hypot(*dr) < 0.5 * (d[c["i"]] + d[c["j"]])
    pairs = np.array([[c["i"], c["j"]] for c in doc["contacts"]]).reshape(-1, 2)
    assert doc["min_contacts"] == 2           # Cundall-Strack at mu > 0: two contacts can hold a disk
    alive = backbone_mask(row.n, pairs, doc["min_contacts"])
    assert doc["rattler"] == (~alive).tolist() and sum(alive) == row.n_prime
    assert doc["contacts_per_particle"] == np.bincount(pairs.ravel(), minlength=row.n).tolist()
    assert len(doc["angles"]) == row.n
    # at mechanical equilibrium the net force is at the relaxation's tolerance
    assert np.abs(np.array(doc["net_force"])).max() < 1e-3 * max(c["f_n"] for c in doc["contacts"])


def test_json_of_a_family_is_a_list_of_its_packings(db, capsys):
    url, store, _ = db
    rows = [r for r in rows_of(store, "fl") if r.family == 0]
    assert export(url, "fl", "--family", "0") == 0
    docs = json.loads(capsys.readouterr().out)
    assert isinstance(docs, list) and [d["packing_id"] for d in docs] == [r.id for r in rows]
    assert export(url, "fl", "--all", "--distinct") == 0
    distinct = json.loads(capsys.readouterr().out)
    assert sorted(d["family"] for d in distinct) == sorted({r.family for r in rows_of(store, "fl")})


def test_forces_of_a_packing_stored_without_them_are_recomputed(db, capsys):
    url, store, _ = db
    on = {(r.mu, r.trial): r for r in rows_of(store, "cs")}
    row = [r for r in rows_of(store, "cs_off") if r.mu > 0][0]
    assert export(url, "cs_off", "--packing", str(row.id)) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["forces_source"] == "recomputed"
    stored = decode_dict(on[(row.mu, row.trial)].contact_forces)
    np.testing.assert_array_equal([c["f_n"] for c in doc["contacts"]], stored["f_n"])
    np.testing.assert_array_equal([c["f_t"] for c in doc["contacts"]], stored["f_t"])


# -- extended XYZ through ASE --------------------------------------------------------------
def test_xyz_round_trip_through_ase(db):
    url, store, root = db
    path = root / "cs.xyz"
    assert export(url, "cs", "--all", "--format", "xyz", "-o", str(path)) == 0
    frames = ase_io.read(path, index=":", format="extxyz")
    rows = rows_of(store, "cs")
    assert len(frames) == len(rows)
    for atoms, row in zip(frames, rows):
        pos, d, box = decode_array(row.positions), decode_array(row.diameters), decode_array(row.box)
        np.testing.assert_array_equal(atoms.positions[:, :2], pos)           # 17 digits: bit for bit
        assert (atoms.positions[:, 2] == 0).all()
        np.testing.assert_array_equal(atoms.cell.lengths()[:2], box)
        assert atoms.cell.lengths()[2] == d.max() and list(atoms.pbc) == [True, True, False]
        np.testing.assert_array_equal(2 * atoms.arrays["radius"], d)
        np.testing.assert_array_equal(atoms.arrays["type_id"], (d > d.min()).astype(int))
        assert atoms.get_chemical_symbols() == ["H" if x == d.min() else "He" for x in d]
        pairs, _, _, _ = find_contacts(pos, d, box)
        np.testing.assert_array_equal(atoms.arrays["contacts"], np.bincount(pairs.ravel(), minlength=row.n))
        alive = backbone_mask(row.n, pairs, 2 if row.mu > 0 else 3)
        np.testing.assert_array_equal(atoms.arrays["rattler"], ~alive)
        assert alive.sum() == row.n_prime
        info = atoms.info
        assert (info["packing_id"], info["saddle_order"], info["n_prime"]) == (row.id, row.saddle_order,
                                                                              row.n_prime)
        assert info["mu"] == row.mu and info["phi"] == row.phi and info["experiment"] == "cs"
        assert info["config_contact_law"] == "cundall_strack" and info["config_contact_law_kt_ratio"] == 1.0
        assert atoms.get_potential_energy() == row.energy and info["pressure"] == row.pressure
        assert atoms.get_forces().shape == (row.n, 3)
        if row.angles is not None:                      # mu = 0 is served without rotations
            np.testing.assert_array_equal(atoms.arrays["angle"], decode_array(row.angles))
        else:
            assert "angle" not in atoms.arrays
    assert {f.info["mu"] for f in frames} == {0.0, 0.1}


# -- GSD through gsd.hoomd -----------------------------------------------------------------
def test_gsd_round_trip_through_gsd_hoomd(db):
    url, store, root = db
    path = root / "cs.gsd"
    assert export(url, "cs", "--all", "--format", "gsd", "-o", str(path)) == 0
    rows = rows_of(store, "cs")
    with gsd_hoomd.open(str(path)) as traj:
        assert len(traj) == len(rows)
        for frame, row in zip(traj, rows):
            pos, d, box = decode_array(row.positions), decode_array(row.diameters), decode_array(row.box)
            assert frame.configuration.dimensions == 2 and frame.configuration.step == row.id
            np.testing.assert_array_equal(frame.configuration.box, np.float32([box[0], box[1], 0, 0, 0, 0]))
            assert frame.particles.N == row.n
            x = frame.particles.position
            assert (x[:, 2] == 0).all()
            half = np.float32(box) / 2
            assert ((x[:, :2] >= -half) & (x[:, :2] < half)).all()
            # single precision, centred: within one float32 step of L of the stored position
            shift = x[:, :2].astype(float) + box / 2 - pos
            shift -= box * np.round(shift / box)
            assert np.abs(shift).max() <= 2.0 ** -23 * box.max()
            np.testing.assert_array_equal(frame.log["particles/families/position"], pos)   # exact copy
            np.testing.assert_array_equal(frame.log["families/box"], box)
            np.testing.assert_array_equal(frame.particles.diameter, d.astype(np.float32))
            assert frame.particles.types == ["d1", "d1.4"]
            np.testing.assert_array_equal(frame.particles.typeid, (d > d.min()).astype(np.uint32))
            pairs, shifts, _, _ = find_contacts(pos, d, box)
            assert frame.bonds.N == len(pairs)
            np.testing.assert_array_equal(frame.bonds.group, pairs)
            np.testing.assert_array_equal(frame.log["bonds/families/shift"], shifts)
            np.testing.assert_array_equal(frame.log["bonds/families/f_n"], decode_dict(row.contact_forces)["f_n"])
            np.testing.assert_array_equal(frame.log["particles/families/rattler"],
                                          ~backbone_mask(row.n, pairs, 2 if row.mu > 0 else 3))
            theta = decode_array(row.angles) if row.angles is not None else np.zeros(row.n)
            q = frame.particles.orientation
            np.testing.assert_allclose(2 * np.arctan2(q[:, 3], q[:, 0]), theta, atol=1e-6)
            assert frame.log["families/saddle_order"][0] == row.saddle_order
            assert frame.log["families/mu"][0] == row.mu
            from framework.export import gsd_meta, gsd_text

            assert gsd_text(frame, "families/status") == row.status
            meta = gsd_meta(frame)          # written once, read from frame 0 by every frame
            assert meta["experiment"] == "cs" and meta["config_contact_law"] == "cundall_strack"


def test_ovito_reads_the_xyz_and_gsd_files(db):
    ovito_io = pytest.importorskip("ovito.io")
    url, store, root = db
    for fmt in ("xyz", "gsd"):
        path = root / f"ov.{fmt}"
        assert export(url, "fl", "--all", "--format", fmt, "-o", str(path)) == 0
        pipeline = ovito_io.import_file(str(path))
        data = pipeline.compute(0)
        row = rows_of(store, "fl")[0]
        assert pipeline.source.num_frames == len(rows_of(store, "fl")) and data.particles.count == row.n
        np.testing.assert_allclose(2 * data.particles["Radius"][...], decode_array(row.diameters))


# -- spheres (3D) -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def spheres(tmp_path_factory):
    """Two stored 3D packings (FCC crystals, 4 and 32 spheres) with rotation
    vectors and vector contact forces, in an experiment that names no law
    (rattlers: the frictionless d + 1 = 4; forces: the stored ones)."""
    from packing_factory import fcc_packing, harmonic_contact_forces
    from test_store import add_packings

    root = tmp_path_factory.mktemp("spheres")
    url = f"sqlite:///{root / 's.db'}"
    store = Store(url)
    rng = np.random.default_rng(11)
    packings = []
    for cells in (1, 2):
        p = fcc_packing(cells)
        p = p.with_(positions=np.mod(p.positions + 1e-3 * rng.normal(size=p.positions.shape), p.box),
                    diameters=np.where(np.arange(p.n) % 2, 1.0, 1.02), angles=rng.normal(size=(p.n, 3)),
                    meta={"status": "jammed"})   # ASE (3.30) misreads an empty status="" header value
        packings.append(p.with_(contact_forces=harmonic_contact_forces(p, seed=cells)))
    add_packings(store, packings, name="spheres", min_contacts=4)
    return url, store, root, packings


def test_3d_xyz_round_trips_through_ase(spheres):
    url, store, root, packings = spheres
    path = root / "s.xyz"
    assert export(url, "spheres", "--all", "--format", "xyz", "-o", str(path)) == 0
    frames = ase_io.read(path, index=":", format="extxyz")
    assert len(frames) == 2
    for atoms, p in zip(frames, packings):
        np.testing.assert_array_equal(atoms.positions, p.positions)            # 17 digits: bit for bit
        np.testing.assert_array_equal(atoms.cell.lengths(), p.box)
        assert list(atoms.pbc) == [True, True, True] and atoms.info["d"] == 3
        np.testing.assert_array_equal(2 * atoms.arrays["radius"], p.diameters)
        np.testing.assert_array_equal(atoms.arrays["rotvec"], p.angles)
        np.testing.assert_array_equal(atoms.arrays["rattler"], ~backbone_mask(p.n, find_contacts(
            p.positions, p.diameters, p.box)[0], 4))
        # net force from the stored vector forces: f_n n + f_t on j, minus on i
        cf = p.contact_forces
        n = find_contacts(p.positions, p.diameters, p.box)[2]
        n = n / np.linalg.norm(n, axis=1)[:, None]
        on_j = cf["f_n"][:, None] * n + cf["f_t"]
        want = np.zeros((p.n, 3))
        np.add.at(want, cf["pairs"][:, 1], on_j)
        np.add.at(want, cf["pairs"][:, 0], -on_j)
        np.testing.assert_allclose(atoms.get_forces(), want, rtol=0, atol=1e-15)   # same sums, other order


def test_3d_gsd_round_trips_through_gsd_hoomd(spheres):
    from scipy.spatial.transform import Rotation

    url, store, root, packings = spheres
    path = root / "s.gsd"
    assert export(url, "spheres", "--all", "--format", "gsd", "-o", str(path)) == 0
    with gsd_hoomd.open(str(path)) as traj:
        assert len(traj) == 2
        for frame, p in zip(traj, packings):
            box = p.box
            assert frame.configuration.dimensions == 3
            np.testing.assert_array_equal(frame.configuration.box, np.float32([*box, 0, 0, 0]))
            x = frame.particles.position
            half = np.float32(box) / 2
            assert x.shape == (p.n, 3) and ((x >= -half) & (x < half)).all()
            # single precision, centred: within one float32 step of L of the stored position
            shift = x.astype(float) + box / 2 - p.positions
            shift -= box * np.round(shift / box)
            assert np.abs(shift).max() <= 2.0 ** -23 * box.max()
            np.testing.assert_array_equal(frame.log["particles/families/position"], p.positions)
            np.testing.assert_array_equal(frame.log["families/box"], box)
            np.testing.assert_array_equal(frame.particles.diameter, p.diameters.astype(np.float32))
            np.testing.assert_array_equal(frame.log["particles/families/rotation_vector"], p.angles)
            pairs, shifts, _, _ = find_contacts(p.positions, p.diameters, p.box)
            np.testing.assert_array_equal(frame.bonds.group, pairs)
            np.testing.assert_array_equal(frame.log["bonds/families/shift"], shifts)
            np.testing.assert_array_equal(frame.log["bonds/families/f_t"], p.contact_forces["f_t"])
            # the quaternion is the rotation vector's rotation (float32: 1e-6)
            q = frame.particles.orientation.astype(float)
            got = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
            np.testing.assert_allclose(got, Rotation.from_rotvec(p.angles).as_matrix(), atol=1e-6)
            assert frame.log["families/d"][0] == 3


def test_3d_json_carries_d_vector_shifts_and_forces(spheres, capsys):
    url, store, _, packings = spheres
    assert export(url, "spheres", "--all") == 0
    docs = json.loads(capsys.readouterr().out)
    for doc, p in zip(docs, packings):
        assert doc["d"] == 3 and doc["min_contacts"] == 4
        np.testing.assert_array_equal(np.array(doc["positions"]), p.positions)
        np.testing.assert_array_equal(np.array(doc["angles"]), p.angles)
        assert all(len(c["shift"]) == 3 for c in doc["contacts"])
        np.testing.assert_array_equal(np.array([c["f_t"] for c in doc["contacts"]]), p.contact_forces["f_t"])
        assert "tangential force on j" in doc["contact_convention"]


def test_one_gsd_file_refuses_packings_of_two_dimensions(spheres, db, tmp_path):
    from framework.export import records, write_gsd

    _, s3, _, _ = spheres
    _, s2, _ = db
    mixed = list(records(rows_of(s2, "fl")[:1])) + list(records(rows_of(s3, "spheres")[:1]))
    with pytest.raises(ValueError, match="one dimension"):
        write_gsd(mixed, tmp_path / "mixed.gsd")


# -- the command line's refusals ---------------------------------------------------------------
def test_export_refusals_exit_2_and_create_nothing(db, tmp_path, capsys):
    url, _, _ = db
    assert export(url, "nope", "--all") == 2
    assert "stored: " in capsys.readouterr().err
    assert export(url, "fl", "--all", "--format", "gsd") == 2
    assert "-o" in capsys.readouterr().err
    assert export(url, "fl", "--all", "-o", str(tmp_path / "missing" / "x.json")) == 2
    assert "does not exist" in capsys.readouterr().err
    assert export(url, "fl", "--family", "999") == 2
    assert export(url, "fl", "--packing", "1", "--n", "6") == 2
    missing = tmp_path / "none.db"
    assert export(f"sqlite:///{missing}", "fl", "--all") == 2
    assert not missing.exists()


def test_export_of_a_pipeline_reads_its_stages(db, capsys):
    url, store, _ = db
    assert export(url, "pipe", "--all", "--format", "json") == 0
    out = capsys.readouterr()
    assert "pipe_fl" in out.err
    assert [d["experiment"] for d in json.loads(out.out)] == ["pipe_fl"] * len(rows_of(store, "pipe_fl"))
