"""Stored packings in formats other tools read.

* **JSON** (``families export ... --format json``): one object per packing,
  a JSON list for a family or a whole experiment, with its dimension ``d``.
  Contacts are objects with named fields ``i, j, shift, backbone, f_n, f_t,
  sliding`` (``shift`` d integers; ``f_t`` a number in 2D, a lab-frame
  3-vector in 3D); per particle the rattler flag, contact count and (when
  forces are known) the net force.
* **Extended XYZ** (``--format xyz``): one frame per packing, read by
  ``ase.io.read(path, index=":", format="extxyz")`` and by OVITO.
* **GSD** (``--format gsd``, the ``gsd`` package): HOOMD schema, one frame
  per packing, read by ``gsd.hoomd.open`` and by OVITO.

Conventions shared by every format:

* The dimension d (2 or 3) is the packing's (its positions' width); every
  format writes a 3D packing as a periodic box of three sides with spheres
  at (x, y, z), and a 2D one as before (below).
* Disk types number the distinct diameters of a packing from the smallest:
  type 0 is the small disk, type 1 the large one.  XYZ species are the
  placeholders ``H, He, Li, ...`` for types 0, 1, 2, ... (valid element symbols
  for ASE, as ASE's own LAMMPS reader numbers types; no chemistry is meant:
  the disk size is the ``radius`` column).  GSD type names are ``d<diameter>``.
* Contacts are every overlapping pair (``framework.physics.packing.find_contacts``);
  rattlers are the particles that :func:`framework.physics.packing.backbone_mask`
  removes (iteratively, fewer than ``min_contacts_in(d)`` of the law that
  served the packing's mu: d + 1 frictionless, 2 Cundall-Strack; d + 1
  without a law);
  a contact is ``backbone`` when neither disk is a rattler.  The per-disk
  contact count counts every contact (a rattler's too).
* Forces (f_n >= 0 repulsive; f_t along t = (-n_y, n_x) in 2D, a lab-frame
  vector in the tangent plane in 3D, n from i to j, force on j; ``sliding``
  as the contact law decides it) are the stored
  ``contact_forces`` of the packing; for a packing stored without them they
  are recomputed from the experiment's contact law at the packing's mu and
  marked ``forces_source = "recomputed"``.  Net force on a particle: the sum
  of f_n n + f_t t (2D) or f_n n + f_t (3D) over its contacts as j, minus it
  over its contacts as i (zero up to the relaxation's tolerance).
* GSD positions are single precision (the HOOMD schema), centred in
  [-L/2, L/2); the stored double-precision coordinates (in [0, L)) and box are
  kept bit for bit in ``log/particles/families/position`` and
  ``log/families/box``.  The box is the HOOMD 2D box [Lx, Ly, 0, 0, 0, 0]
  with ``configuration/dimensions = 2``, or the 3D box [Lx, Ly, Lz, 0, 0, 0]
  with ``dimensions = 3``; ``configuration/step`` is the packing id;
  contacts are bonds (type ``contact``) with their image shift (d integers),
  backbone flag, f_n, f_t ((k,) in 2D, (k, 3) in 3D) and sliding under
  ``log/bonds/families/``; per packing numbers under ``log/families/`` and
  the experiment's parameters as JSON text (uint8) in
  ``log/families/meta_json``.  Orientations: a disk's angle is the
  quaternion of a rotation about z, a sphere's rotation vector (axis times
  angle) the quaternion (cos(a/2), sin(a/2) axis); the exact values are
  kept in ``log/particles/families/angle`` (N,) in 2D and
  ``log/particles/families/rotation_vector`` (N, 3) in 3D.  A particle of a
  law without rotations has the identity orientation; unknown forces are
  NaN.  One GSD file holds packings of one dimension (a reader fills a
  missing chunk from frame 0, so mixed files would read wrong).
* Extended XYZ of a 3D packing: ``Lattice`` the box, ``pbc="T T T"``,
  ``pos`` the stored coordinates, orientations as a ``rotvec:R:3`` column.
* XYZ and JSON carry every float with 17 significant digits (exact round trip).
"""
from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from typing import IO, Iterable, Iterator

import numpy as np

from framework.physics.packing import ContactNetwork, Packing

FORMATS = ("json", "xyz", "gsd")
SPECIES = ("H", "He", "Li", "Be", "B", "C", "N", "O", "F", "Ne")
CONTACT_CONVENTION = ("r_ij = minimum_image(x_j - x_i) + shift * box; f_n >= 0 repulsive; "
                      "f_t along t = (-n_y, n_x) with n = r_ij / |r_ij|, the force on j")
CONTACT_CONVENTION_3D = ("r_ij = minimum_image(x_j - x_i) + shift * box; f_n >= 0 repulsive; "
                         "f_t the lab-frame tangential force on j, normal to n = r_ij / |r_ij|")


def contact_convention(d: int) -> str:
    return CONTACT_CONVENTION if d == 2 else CONTACT_CONVENTION_3D


@dataclass(frozen=True)
class Record:
    """One stored packing with what every format writes about it."""

    packing: Packing
    row: object                     # framework.store.PackingRow
    network: ContactNetwork
    forces: dict | None             # f_n, f_t, sliding aligned with network.pairs
    forces_source: str | None       # "stored", "recomputed" or None
    experiment: object | None       # framework.store.Experiment

    @property
    def rattler(self) -> np.ndarray:
        return ~self.network.alive

    @property
    def contact_counts(self) -> np.ndarray:
        return np.bincount(self.network.pairs.ravel(), minlength=self.packing.n).astype(np.int64)

    @property
    def types(self) -> tuple[np.ndarray, np.ndarray]:
        """(distinct diameters ascending, type id of each disk)."""
        sizes, typeid = np.unique(self.packing.diameters, return_inverse=True)
        return sizes, typeid.reshape(-1).astype(np.int64)

    def net_force(self) -> np.ndarray | None:
        if self.forces is None:
            return None
        net = self.network
        normal = net.normals
        if self.packing.d == 2:
            tangent = np.stack([-normal[:, 1], normal[:, 0]], axis=1)
            on_j = self.forces["f_n"][:, None] * normal + self.forces["f_t"][:, None] * tangent
        else:
            on_j = self.forces["f_n"][:, None] * normal + self.forces["f_t"]
        out = np.zeros((self.packing.n, self.packing.d))
        np.add.at(out, net.pairs[:, 1], on_j)
        np.add.at(out, net.pairs[:, 0], -on_j)
        return out


# -- records from the store --------------------------------------------------
def _law_class(experiment):
    """The contact-law class and params named by an experiment's config, or (None, {})."""
    from framework.plugins import UnknownPlugin, default_registry

    ref = (getattr(experiment, "config", None) or {}).get("contact_law")
    name = ref.get("name") if isinstance(ref, dict) else ref
    if not name:
        return None, {}
    try:
        cls = default_registry().get("contact_law", name)
    except UnknownPlugin:
        return None, {}
    return cls, dict(ref.get("params") or {}) if isinstance(ref, dict) else {}


def _served_law(law_cls, params: dict, mu: float):
    """The law that served a packing at ``mu`` (mu = 0 may be served frictionless)."""
    if law_cls is None:
        return None
    params = dict(params)
    if "mu" in law_cls.Params.model_fields:
        params["mu"] = mu
    return law_cls(params).uses()


def _aligned(cf: dict, net: ContactNetwork) -> dict:
    """Forces of ``cf`` in the order of ``net``'s contacts (matched by pair and shift)."""
    d = net.d
    keys = np.concatenate([np.asarray(cf["pairs"]).reshape(-1, 2), np.asarray(cf["shifts"]).reshape(-1, d)], axis=1)
    index = {tuple(int(v) for v in k): n for n, k in enumerate(keys)}
    f_n = np.zeros(len(net.pairs))
    f_t = np.zeros(len(net.pairs)) if d == 2 else np.zeros((len(net.pairs), 3))
    sliding = np.zeros(len(net.pairs), dtype=bool)
    for c, (p, s) in enumerate(zip(net.pairs, net.shifts)):
        k = index.get((int(p[0]), int(p[1])) + tuple(int(v) for v in s))
        if k is not None:
            f_n[c], f_t[c], sliding[c] = cf["f_n"][k], cf["f_t"][k], bool(cf["sliding"][k])
    return {"f_n": f_n, "f_t": f_t, "sliding": sliding}


def records(rows: Iterable, experiment=None, recompute_forces: bool = True) -> Iterator[Record]:
    """A :class:`Record` per stored packing row (``experiment``: their
    experiments row, for its contact law and parameters).  Rattlers use the
    threshold of the law that served each packing's mu in the packing's
    dimension (``min_contacts_in(d)``), as when it was stored; without a law
    the frictionless d + 1."""
    from framework.store import row_packing

    law_cls, law_params = _law_class(experiment)
    laws = {}
    for row in rows:
        packing = row_packing(row)
        if packing.mu not in laws:
            laws[packing.mu] = _served_law(law_cls, law_params, packing.mu)
        law = laws[packing.mu]
        net = ContactNetwork.from_packing(packing, None if law is None else law.min_contacts_in(packing.d))
        cf, source = packing.contact_forces, "stored"
        if cf is None and recompute_forces and law is not None:
            cf, source = law.contact_forces(packing), "recomputed"
        forces = _aligned(cf, net) if cf is not None else None
        yield Record(packing, row, net, forces, source if forces is not None else None, experiment)


def select_rows(store, experiment, packing: int | None = None, family: int | None = None, n: int | None = None,
                mu: float | None = None, distinct: bool = False) -> list:
    """Packing rows of ``experiment`` by id: one (``packing``), a family label
    (``family``; labels count within each (N, mu)), or all; ``n`` and ``mu``
    narrow the choice, ``distinct`` keeps the first row of each (N, mu, family)
    (packings without a label, those not jammed, are left out)."""
    where = {}
    if n is not None:
        where["n"] = n
    if mu is not None:
        where["mu"] = float(mu)
    if family is not None:
        where["family"] = family
    rows = store.packings(experiment.id, ids=None if packing is None else [packing], **where)
    if distinct:
        seen, kept = set(), []
        for r in rows:
            key = (r.n, r.mu, r.family)
            if r.family is not None and key not in seen:
                seen.add(key)
                kept.append(r)
        rows = kept
    return rows


# -- common fields -------------------------------------------------------------
def _finite(x):
    """JSON-safe float: NaN -> None, +-inf -> "Infinity"/"-Infinity" (the store's spelling)."""
    if x is None:
        return None
    x = float(x)
    if math.isnan(x):
        return None
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return x


def scalars(rec: Record) -> dict:
    """Per-packing numbers every format writes (header keys of XYZ, log/ of GSD)."""
    r, p = rec.row, rec.packing
    return {"packing_id": int(r.id), "trial": int(r.trial), "status": r.status, "d": int(p.d), "n": int(r.n),
            "mu": float(p.mu), "phi": float(r.phi), "energy": float(p.energy), "pressure": float(p.pressure),
            "n_prime": int(r.n_prime), "n_contacts": int(r.n_contacts), "saddle_order": int(r.saddle_order),
            "z": float(r.z), "q2": float(r.q2), "family": -1 if r.family is None else int(r.family)}


def experiment_parameters(experiment) -> dict:
    """The experiment's name, kind, hash and the scalar entries of its config,
    flattened with ``_`` (``contact_law_kt_ratio``) and prefixed ``config_``;
    lists (the N and mu grids) are left out: each packing carries its own n and mu."""
    if experiment is None:
        return {}
    out = {"experiment": experiment.name, "kind": experiment.kind, "config_hash": experiment.config_hash,
           "code_version": experiment.code_version}

    def walk(prefix, value):
        if isinstance(value, dict):
            for k, v in value.items():
                if k == "params" and prefix:
                    walk(prefix, v)
                elif k == "name" and prefix:
                    out[prefix] = v
                else:
                    walk(f"{prefix}_{k}" if prefix else f"config_{k}", v)
        elif isinstance(value, (int, float, bool)) or (isinstance(value, str) and value):
            if prefix not in ("config_name", "config_kind"):
                out[prefix] = value

    walk("", experiment.config or {})
    return out


# -- JSON ------------------------------------------------------------------------
def to_dict(rec: Record) -> dict:
    p, net, f = rec.packing, rec.network, rec.forces
    contacts = []
    for c, ((i, j), shifts) in enumerate(zip(net.pairs, net.shifts)):
        entry = {"i": int(i), "j": int(j), "shift": [int(a) for a in shifts], "backbone": bool(net.backbone[c])}
        if f is not None:
            f_t = float(f["f_t"][c]) if p.d == 2 else [float(v) for v in f["f_t"][c]]
            entry.update(f_n=float(f["f_n"][c]), f_t=f_t, sliding=bool(f["sliding"][c]))
        contacts.append(entry)
    out = {k: _finite(v) if isinstance(v, float) else v for k, v in scalars(rec).items()}
    if rec.experiment is not None:
        out["experiment"] = rec.experiment.name
        out["experiment_kind"] = rec.experiment.kind
        out["config_hash"] = rec.experiment.config_hash
        out["experiment_parameters"] = rec.experiment.config
    out.update({
        "box": p.box.tolist(), "positions": p.positions.tolist(), "diameters": p.diameters.tolist(),
        "type_id": rec.types[1].tolist(), "rattler": rec.rattler.tolist(),
        "contacts_per_particle": rec.contact_counts.tolist(), "min_contacts": int(net.min_contacts),
        "contacts": contacts, "contact_convention": contact_convention(p.d), "forces_source": rec.forces_source,
    })
    if p.angles is not None:
        out["angles"] = p.angles.tolist()
    net_force = rec.net_force()
    if net_force is not None:
        out["net_force"] = net_force.tolist()
    return out


def write_json(recs: Iterable[Record], out: IO[str], as_list: bool) -> int:
    """One object (``as_list`` False, exactly one record) or a JSON list."""
    count = 0
    if as_list:
        out.write("[")
    for rec in recs:
        if count and not as_list:
            raise ValueError("a single JSON object holds one packing; use as_list")
        out.write(("," if count else "") + ("\n" if as_list else "") + json.dumps(to_dict(rec), allow_nan=False))
        count += 1
    out.write("\n]\n" if as_list else "\n")
    return count


# -- extended XYZ ------------------------------------------------------------------
def _xyz_value(v) -> str:
    if isinstance(v, bool):
        return "T" if v else "F"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    s = str(v)
    if s == "" or any(ch in s for ch in " =\"'\t,"):
        return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return s


def xyz_frame(rec: Record) -> str:
    """One extended-XYZ frame.  2D: a periodic cell with a thin, non-periodic
    z side (Lz = the largest diameter), disks at z = 0.  3D: the periodic box,
    spheres at their coordinates, orientations as rotation vectors."""
    p = rec.packing
    three = p.d == 3
    lx, ly = (float(v) for v in p.box[:2])
    lz = float(p.box[2]) if three else float(p.diameters.max())
    sizes, typeid = rec.types
    cols = ["species:S:1", "pos:R:3", "radius:R:1", "type_id:I:1", "rattler:L:1", "contacts:I:1"]
    if p.angles is not None:
        cols.append("rotvec:R:3" if three else "angle:R:1")
    net_force = rec.net_force()
    if net_force is not None:
        cols.append("forces:R:3")
    keys = dict(scalars(rec), forces_source=rec.forces_source or "none", **experiment_parameters(rec.experiment))
    header = [f'Lattice="{lx!r} 0 0 0 {ly!r} 0 0 0 {lz!r}"', f"Properties={':'.join(cols)}",
              'pbc="T T T"' if three else 'pbc="T T F"']
    header += [f"{k}={_xyz_value(v)}" for k, v in keys.items()]
    lines = [str(p.n), " ".join(header)]
    rattler, counts = rec.rattler, rec.contact_counts

    def xyz(row) -> list[str]:
        return [repr(float(v)) for v in row] + ([] if three else ["0"])

    for k in range(p.n):
        cells = [SPECIES[typeid[k] % len(SPECIES)], *xyz(p.positions[k]), repr(0.5 * float(p.diameters[k])),
                 str(int(typeid[k])), "T" if rattler[k] else "F", str(int(counts[k]))]
        if p.angles is not None:
            cells += [repr(float(v)) for v in np.atleast_1d(p.angles[k])]
        if net_force is not None:
            cells += xyz(net_force[k])
        lines.append(" ".join(cells))
    return "\n".join(lines) + "\n"


def write_xyz(recs: Iterable[Record], out: IO[str]) -> int:
    count = 0
    for rec in recs:
        out.write(xyz_frame(rec))
        count += 1
    return count


# -- GSD (HOOMD schema) --------------------------------------------------------------
def centred(positions: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Single-precision positions in [-L/2, L/2) as the HOOMD schema wants them."""
    box = np.asarray(box, dtype=np.float64)
    c = positions - 0.5 * box
    c = c - box * np.floor(c / box + 0.5)
    c32 = c.astype(np.float32)
    half = (0.5 * box).astype(np.float32)
    c32 = np.where(c32 >= half, c32 - box.astype(np.float32), c32)
    return np.where(c32 < -half, -half, c32).astype(np.float32)


def quaternions(angles: np.ndarray | None, n: int, d: int) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) of the stored orientations: a
    rotation by the angle about z (2D), by |v| about v / |v| for a rotation
    vector v (3D); the identity where there are none."""
    if angles is None:
        return np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1))
    if d == 2:
        half = 0.5 * np.asarray(angles, dtype=np.float64)
        return np.stack([np.cos(half), np.zeros(n), np.zeros(n), np.sin(half)], axis=1)
    v = np.asarray(angles, dtype=np.float64)
    theta = np.sqrt(np.einsum("kc,kc->k", v, v))
    # sin(theta/2)/theta, with its limit 1/2 at theta = 0
    scale = np.where(theta > 0.0, np.sin(0.5 * theta) / np.where(theta > 0.0, theta, 1.0), 0.5)
    return np.concatenate([np.cos(0.5 * theta)[:, None], scale[:, None] * v], axis=1)


def gsd_frame(rec: Record, meta: bool = True):
    """One HOOMD-schema frame: the box (2D: Lz = 0, dimensions = 2; 3D: Lz,
    dimensions = 3), positions, diameters, type ids, orientations as
    quaternions, contacts as bonds, and under ``log/`` the per-packing
    numbers, the exact coordinates, rattler flags, contact counts, forces
    and the experiment."""
    import gsd.hoomd

    p = rec.packing
    sizes, typeid = rec.types
    f = gsd.hoomd.Frame()
    f.configuration.step = int(rec.row.id)
    f.configuration.dimensions = p.d
    lz = float(p.box[2]) if p.d == 3 else 0.0
    f.configuration.box = [float(p.box[0]), float(p.box[1]), lz, 0.0, 0.0, 0.0]
    f.particles.N = p.n
    xyz = centred(p.positions, p.box)
    if p.d == 2:
        xyz = np.concatenate([xyz, np.zeros((p.n, 1), dtype=np.float32)], axis=1)
    f.particles.position = xyz
    f.particles.diameter = p.diameters.astype(np.float32)
    f.particles.types = [f"d{d:g}" for d in sizes]
    f.particles.typeid = typeid.astype(np.uint32)
    log = {"particles/families/position": p.positions.copy(), "families/box": p.box.copy(),
           "particles/families/rattler": rec.rattler.astype(np.uint8),
           "particles/families/contacts": rec.contact_counts.astype(np.int32)}
    # every frame writes every chunk: a gsd reader fills a chunk missing from a frame
    # with frame 0's, which would be wrong where frames differ (mu = 0 has no angles)
    angles = p.angles if p.angles is not None else np.zeros((p.n,) if p.d == 2 else (p.n, 3))
    f.particles.orientation = quaternions(angles, p.n, p.d).astype(np.float32)
    log["particles/families/angle" if p.d == 2 else "particles/families/rotation_vector"] = \
        np.array(angles, dtype=np.float64)
    net = rec.network
    f.bonds.N = len(net.pairs)
    f.bonds.types = ["contact"]
    f.bonds.typeid = np.zeros(len(net.pairs), dtype=np.uint32)
    f.bonds.group = net.pairs.astype(np.uint32).reshape(-1, 2)
    log["bonds/families/shift"] = net.shifts.astype(np.int32).reshape(-1, p.d)
    log["bonds/families/backbone"] = net.backbone.astype(np.uint8)
    k = len(net.pairs)
    forces = rec.forces or {"f_n": np.full(k, np.nan), "f_t": np.full((k,) if p.d == 2 else (k, 3), np.nan),
                            "sliding": np.zeros(k, bool)}
    log["bonds/families/f_n"] = np.array(forces["f_n"], dtype=np.float64)
    log["bonds/families/f_t"] = np.array(forces["f_t"], dtype=np.float64)
    log["bonds/families/sliding"] = forces["sliding"].astype(np.uint8)
    net_force = rec.net_force()
    log["particles/families/net_force"] = net_force if net_force is not None else np.full((p.n, p.d), np.nan)
    for k, v in scalars(rec).items():
        if k == "status":
            log["families/status"] = _bytes(v)
        else:
            log[f"families/{k}"] = np.array([v], dtype=np.float64 if isinstance(v, float) else np.int64)
    if meta:
        log["families/meta_json"] = _bytes(json.dumps(gsd_meta_of(rec), allow_nan=True))
    f.log = log
    return f


def _bytes(text: str) -> np.ndarray:
    return np.frombuffer(text.encode(), dtype=np.uint8).copy()


def gsd_meta_of(rec: Record) -> dict:
    """What ``log/families/meta_json`` holds: the experiment, its parameters,
    where the forces come from and their sign convention."""
    return {"forces_source": rec.forces_source, "contact_convention": contact_convention(rec.packing.d),
            **experiment_parameters(rec.experiment)}


def write_gsd(recs: Iterable[Record], path) -> int:
    """One frame per record.  The metadata chunk is written in frame 0 and again
    only where it changes (a gsd reader takes a chunk missing from a frame
    from frame 0), so that a large experiment does not repeat its config."""
    import gsd.hoomd

    count, first, dims = 0, None, None
    with gsd.hoomd.open(str(path), mode="w") as traj:
        for rec in recs:
            if dims is not None and rec.packing.d != dims:
                raise ValueError(f"one GSD file holds packings of one dimension: packing "
                                 f"{int(rec.row.id)} is {rec.packing.d}D after {dims}D ones")
            dims = rec.packing.d
            meta = gsd_meta_of(rec)
            traj.append(gsd_frame(rec, meta=first is None or meta != first))
            first = meta if first is None else first
            count += 1
    return count


def gsd_text(frame, key: str) -> str:
    """A text chunk of a frame's log (``families/status``, ``families/meta_json``)."""
    return bytes(np.asarray(frame.log[key], dtype=np.uint8)).decode()


def gsd_meta(frame) -> dict:
    """The JSON metadata of a frame (``log/families/meta_json``, from frame 0 where the frame has none)."""
    return json.loads(gsd_text(frame, "families/meta_json"))


# -- one packing, Python use ------------------------------------------------------------
def record_of(store, packing_id: int) -> Record:
    """The :class:`Record` of one stored packing, by id."""
    from framework.store import Experiment, PackingRow

    with store.sessions() as s:
        row = s.get(PackingRow, packing_id)
        if row is None:
            raise LookupError(f"no stored packing with id {packing_id}")
        exp = s.get(Experiment, row.experiment_id)
    return next(records([row], exp))


def to_json(rec: Record) -> str:
    buf = io.StringIO()
    write_json([rec], buf, as_list=False)
    return buf.getvalue()


def to_xyz(rec: Record) -> str:
    return xyz_frame(rec)


__all__ = ["FORMATS", "Record", "records", "select_rows", "to_dict", "to_json", "to_xyz", "xyz_frame",
           "write_json", "write_xyz", "gsd_frame", "write_gsd", "gsd_meta", "gsd_text", "centred", "scalars",
           "experiment_parameters", "record_of", "quaternions", "contact_convention"]
