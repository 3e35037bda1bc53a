"""Experiment configuration: pydantic v2 models loaded from YAML, clear errors.

Every experiment file has ``name``, ``kind`` and ``seed``; the rest is the
kind's own model (see :mod:`framework.experiments`).  A plugin block is either
a bare name (``minimizer: fire``) or ``{name: ..., params: {...}}``; its
``params`` are validated by that plugin's own ``Params`` model.

Any problem raises :class:`ConfigError`, whose message names the file, the
field path, the bad value and what would be accepted; nothing is written
before a config validates.  What is refused, beyond each field's own bounds:

* a file that is not UTF-8 text, malformed YAML, a key given twice in one
  mapping (YAML would keep the last silently), anything but a mapping at the
  top, and YAML aliases that expand to more than ``MAX_YAML_NODES`` values;
* a boolean where a number is expected (``trials: true``) and anything but an
  integer where an integer is expected (``trials: 4.0``, ``trials: "4"``):
  counts are strict, floats take integers and the YAML spellings of numbers;
* a non-finite number (``.inf``, ``.nan``) in any float field or plugin
  parameter, unless the field says it takes inf (``json_schema_extra=INF_OK``,
  as ``mu``: inf means no sliding); NaN is never accepted;
* counts past the limits below, each derived from memory (the comment at each
  limit says how; the fields' descriptions repeat the limit).

``-0.0`` is read as ``0.0`` everywhere, so ``mu: -0.0`` and ``mu: 0`` give
the same config, unit keys and hash.

Non-finite numbers in a config's JSON form (:meth:`ExperimentConfig.model_dump`
with ``mode="json"``, :func:`canonical_json`, the stored ``experiments.config``)
are the strings ``"Infinity"``, ``"-Infinity"`` and ``"NaN"``: JSON has no such
numbers (PostgreSQL refuses the bare tokens), the store writes them the same
way, and a float field reads the strings back, so a stored config parses to
the same config and hash.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, ClassVar

import yaml
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_serializer,
                      field_validator, model_serializer, model_validator)

from framework.jsonfloat import json_restore, json_safe
from framework.plugins import Registry, UnknownPlugin, default_registry

# -- limits -------------------------------------------------------------------------
# Budget: one work unit runs in one worker process within WORKER_MEMORY; a
# run's finalize holds all of its packing rows within RUN_MEMORY (a 16 GB
# machine running a pool of a few workers).
WORKER_MEMORY = 2 ** 30
RUN_MEMORY = 4 * 2 ** 30
# observe() builds the dense N' x N' distance matrix of the non-rattlers and its
# spectrum (the key that groups distinct packings): 48 N^2 bytes measured with
# tracemalloc, ~56 N^2 with LAPACK's workspace; 56 * 4096^2 = 0.94 GB.
N_MAX = 4096
# a stored packing as finalize holds it: ORM row and JSON meta ~2 KB, plus
# positions, diameters, spectrum, angles (8-16 N bytes each), contacts (~3N
# rows of four int64) and history/forces: 256 N bytes is a safe upper bound
PACKING_ROW_BYTES = (2048, 256)
TRIALS_MAX = 10_000_000          # per (N, mu); the unit list itself stays under ~2 GB
PER_UNIT_MAX = 100_000           # trials or packings in one unit (one transaction)
LIST_MAX = 1000                  # values in a grid (mu, n, m), estimators, stages, settings
# work-unit seeds are 63-bit (numpy SeedSequence output >> 1, or master seed +
# unit index, the store's signed 64-bit column): a master seed below 2^62 leaves
# room for 2^62 units on top of it
SEED_MAX = 2 ** 62 - 1
NAME_MAX = 200                   # figures are FIGURE_DIR/NAME_FIGURE.png: file names stay under 255 bytes
MAX_YAML_NODES = 1_000_000

# json_schema_extra of a float field that accepts inf (and -inf if its bounds allow)
INF_OK = {"allow_inf": True}


def packing_row_bytes(n: int) -> int:
    return PACKING_ROW_BYTES[0] + PACKING_ROW_BYTES[1] * n


class ConfigError(ValueError):
    """Invalid experiment configuration (the CLI exits with code 2).

    ``source`` names the file (or "<config>" for a problem found against the
    database, before the caller has said which file: see :meth:`in_file`);
    ``experiment`` is the experiment's name when known."""

    def __init__(self, source: str, problems: list[str], experiment: str | None = None):
        self.source, self.problems, self.experiment = source, problems, experiment
        super().__init__(f"{source}: invalid experiment configuration\n" + "\n".join(f"  {p}" for p in problems))

    def in_file(self, path: str, stage: str | None = None) -> "ConfigError":
        """The same problems, attributed to ``path`` (and a pipeline's ``stage``)."""
        where = f"{path} (stage {stage!r})" if stage else str(path)
        return ConfigError(where, self.problems, self.experiment)


class FieldProblems(ValueError):
    """Problems found by a validator, each with its field path relative to
    where the validator runs; :func:`describe_errors` prefixes the location."""

    def __init__(self, problems: list[tuple[str, str]]):
        self.problems = problems
        super().__init__("; ".join(f"{p}: {m}" if p else m for p, m in problems))


def show(value, limit: int = 60) -> str:
    """A value as a message shows it: repr, long strings cut."""
    text = repr(value)
    if len(text) > limit:
        size = f"{len(value)} characters" if isinstance(value, str) else "cut"
        return f"{text[:limit]}... ({size})"
    return text


# -- JSON form: framework.jsonfloat (json_safe, json_restore) ---------------------------
def _positive_zero(x):
    if isinstance(x, float) and x == 0:
        return 0.0
    if isinstance(x, dict):
        return {k: _positive_zero(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_positive_zero(v) for v in x]
    return x


# -- strict types and finite values ------------------------------------------------------
def _union_args(ann):
    origin = typing.get_origin(ann)
    if origin is typing.Union or origin is types.UnionType:
        return [a for a in typing.get_args(ann) if a is not type(None)]
    return None


def _type_problems(ann, value, path: str) -> list[tuple[str, str]]:
    """Booleans where numbers are expected, non-integers where integers are."""
    if value is None:
        return []
    if typing.get_origin(ann) is typing.Annotated:
        return _type_problems(typing.get_args(ann)[0], value, path)
    opts = _union_args(ann)
    if opts is not None:
        return _type_problems(opts[0], value, path) if len(opts) == 1 else []
    origin = typing.get_origin(ann)
    if origin in (list, tuple, set):
        args = typing.get_args(ann)
        item = args[0] if args else Any
        if isinstance(value, list):
            return [p for k, v in enumerate(value) for p in _type_problems(item, v, f"{path}.{k}")]
        return _type_problems(item, value, path)       # a scalar given for a one-value list
    if ann is int and (isinstance(value, bool) or not isinstance(value, int)):
        return [(path, f"expected an integer (got {show(value)})")]
    if ann is float and isinstance(value, bool):
        return [(path, f"expected a number, not a boolean (got {value!r})")]
    return []


def type_problems(model: type[BaseModel], data, prefix: str = "") -> list[tuple[str, str]]:
    """Strict-type problems of the raw ``data`` of ``model`` (its own fields;
    nested models check theirs when they validate)."""
    if not isinstance(data, dict):
        return []
    out = []
    for key, value in data.items():
        f = model.model_fields.get(key) if isinstance(key, str) else None
        if f is not None:
            out += _type_problems(f.annotation, value, f"{prefix}{key}")
    return out


def _allows_inf(field) -> bool:
    extra = field.json_schema_extra
    return isinstance(extra, dict) and bool(extra.get("allow_inf"))


def nonfinite_problems(model: BaseModel, prefix: str = "") -> list[tuple[str, str]]:
    """Non-finite floats in a validated model's own fields (not in nested models,
    which check their own): NaN always, inf unless the field allows it."""
    out = []
    for name, field in type(model).model_fields.items():
        value = getattr(model, name)
        values = value if isinstance(value, (list, tuple)) else [value]
        for k, v in enumerate(values):
            if isinstance(v, float) and not math.isfinite(v):
                path = f"{prefix}{name}" + (f".{k}" if isinstance(value, (list, tuple)) else "")
                if math.isnan(v):
                    out.append((path, "must be a number (got nan)"))
                elif not _allows_inf(field):
                    out.append((path, f"must be finite (got {v!r})"))
    return out


class ConfigModel(BaseModel):
    """Base of every config model: unknown keys refused, frozen, strict counts,
    finite floats (unless INF_OK), and a JSON form without bare non-finite tokens."""

    model_config = ConfigDict(extra="forbid", frozen=True, ser_json_inf_nan="constants")

    @model_validator(mode="before")
    @classmethod
    def _strict_types(cls, data):
        problems = type_problems(cls, data)
        if problems:
            raise FieldProblems(problems)
        return data

    @model_validator(mode="after")
    def _finite(self):
        problems = nonfinite_problems(self)
        if problems:
            raise FieldProblems(problems)
        return self

    @model_serializer(mode="wrap")
    def _json_form(self, handler, info):
        data = handler(self)
        return json_safe(data) if info.mode == "json" else data


class PluginRef(ConfigModel):
    """A plugin chosen by name, with its parameters (validated by the plugin)."""

    name: str
    params: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data):
        if isinstance(data, str):
            return {"name": data}
        return data

    @field_serializer("params", when_used="json")
    def _params_json(self, params):
        return json_safe(params)

    def create(self, kind: str, registry: Registry | None = None):
        return (registry or default_registry()).create(kind, self.name, self.params)


def _accepted(model: type[BaseModel]) -> str:
    return ", ".join(model.model_fields)


_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[\w]+)*$")


def split_problem(line: str) -> tuple[str, str]:
    """("field.path", "message") of a problem line "field.path: message" ("" when it has no path)."""
    head, sep, rest = line.partition(": ")
    return (head, rest) if sep and _PATH.match(head) else ("", line)


def join_path(prefix: str, path: str) -> str:
    if not prefix:
        return path
    if not path:
        return prefix
    return f"{prefix}.{path}"


def describe_errors(err: ValidationError, model: type[BaseModel], prefix: str = "") -> list[str]:
    """One line per problem: ``field.path: what is wrong (got value); what is accepted``."""
    out = []
    for e in err.errors():
        loc = join_path(prefix.rstrip("."), ".".join(str(p) for p in e["loc"]))
        cause = (e.get("ctx") or {}).get("error")
        if isinstance(cause, FieldProblems):
            out += [f"{join_path(loc, p)}: {m}" if join_path(loc, p) else m for p, m in cause.problems]
            continue
        path = loc or "(top level)"
        if e["type"] == "extra_forbidden":
            sub = _submodel(model, e["loc"][:-1])
            accepted = _accepted(sub) if sub is not None else "see the docs"
            out.append(f"{path}: unknown key; accepted keys here: {accepted}")
            continue
        if e["type"] == "missing":
            out.append(f"{path}: required field is missing")
            continue
        msg = e["msg"].removeprefix("Value error, ")
        got = e.get("input")
        shown = ""
        if not (isinstance(got, (dict, list)) or got is None or "(got " in msg or f"got {got!r}" in msg
                or f"got {got}" in msg):
            shown = f" (got {show(got)})"
        out.append(f"{path}: {msg}{shown}")
    return out


_describe_errors = describe_errors


def _submodel(model: type[BaseModel], loc) -> type[BaseModel] | None:
    cur = model
    for part in loc:
        if not (isinstance(cur, type) and issubclass(cur, BaseModel)):
            return None
        if isinstance(part, int):
            continue
        f = cur.model_fields.get(str(part))
        if f is None:
            return None
        ann = f.annotation
        opts = _union_args(ann)
        if opts is not None and len(opts) == 1:
            ann = opts[0]
        if typing.get_origin(ann) in (list, tuple):
            ann = (typing.get_args(ann) or (None,))[0]
        cur = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def plugin_problems(kind: str, ref: PluginRef, registry: Registry) -> tuple[PluginRef, list[tuple[str, str]]]:
    """Check that ``ref`` names a ``kind`` plugin and that its params validate
    (strict types, finite unless INF_OK); the ref with the params completed by
    their defaults, and the problems (paths relative to the plugin block)."""
    try:
        cls = registry.get(kind, ref.name)
    except UnknownPlugin as exc:
        return ref, [("", f"unknown {kind} plugin {ref.name!r}; available: {', '.join(exc.available)}")]
    problems = type_problems(cls.Params, ref.params, "params.")
    if problems:
        return ref, problems
    try:
        params = cls.Params.model_validate(_positive_zero(ref.params))
    except ValidationError as exc:
        return ref, [split_problem(line) for line in describe_errors(exc, cls.Params, prefix="params.")]
    problems = nonfinite_problems(params, "params.")
    return PluginRef(name=ref.name, params=params.model_dump(mode="json")), problems


def validate_plugin(kind: str, ref: PluginRef, registry: Registry) -> PluginRef:
    """:func:`plugin_problems`, raising ValueError on a problem."""
    new, problems = plugin_problems(kind, ref, registry)
    if problems:
        raise FieldProblems(problems)
    return new


def _check_name(name: str) -> str:
    if not (1 <= len(name) <= NAME_MAX and re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.\-]*", name)):
        raise ValueError(f"must be 1 to {NAME_MAX} characters, letters, digits, _ . -, starting with a letter "
                         f"or digit (it names files: FIGURE_DIR/NAME_FIGURE.png) (got {show(name)}, "
                         f"{len(name)} characters)")
    return name


class ExperimentConfig(ConfigModel):
    """Fields shared by every experiment kind."""

    # field name -> plugin kind, for fields holding a PluginRef (or a list of them)
    plugin_fields: ClassVar[dict[str, str]] = {}

    name: str = Field(description=f"experiment name: 1 to {NAME_MAX} letters, digits, _ . - (starting with a "
                                  "letter or digit); it names the figure files")
    kind: str
    seed: int = Field(0, ge=0, le=SEED_MAX, description="master seed, 0 to 2^62 - 1; every work unit derives "
                                                        "its own 63-bit seed from it")
    description: str = Field("", max_length=100_000)
    figures: list[str] = Field(default_factory=list, max_length=LIST_MAX, description="figures to draw after the run")
    figure_dir: str = Field("results", min_length=1, max_length=1024, description="folder for figures")

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        return _check_name(v)

    @field_validator("figure_dir")
    @classmethod
    def _figure_dir(cls, v):
        if "\0" in v:
            raise ValueError("a folder name cannot hold a NUL character")
        return v

    @model_validator(mode="after")
    def _plugins(self, info: ValidationInfo):
        registry = (info.context or {}).get("registry") or default_registry()
        problems = []
        for field, kind in self.plugin_fields.items():
            value = getattr(self, field)
            if value is None:
                continue
            if isinstance(value, (list, tuple)):
                new = []
                for k, v in enumerate(value):
                    ref, found = plugin_problems(kind, v, registry)
                    new.append(ref)
                    problems += [(join_path(f"{field}.{k}", p), m) for p, m in found]
            else:
                new, found = plugin_problems(kind, value, registry)
                problems += [(join_path(field, p), m) for p, m in found]
            object.__setattr__(self, field, new)
        if problems:
            raise FieldProblems(problems)
        return self

    # top-level fields added after configs were stored whose default is what every
    # earlier config meant: left out of the hash while at their default, so a stored
    # run keeps its hash (and resumes); set to anything else, they count
    hash_omits_default: ClassVar[frozenset[str]] = frozenset()

    def config_hash(self) -> str:
        # over the JSON form with non-finite values as the bare tokens: the hash a
        # config had before the JSON form spelled them as strings
        fields = type(self).model_fields
        omit = {f for f in self.hash_omits_default if getattr(self, f) == fields[f].default}
        text = json.dumps(json_restore(self.model_dump(mode="json", exclude=omit)), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def canonical_json(cfg: BaseModel) -> str:
    """The config as strict JSON (non-finite numbers as strings), keys sorted:
    :func:`parse_config` of its ``json.loads`` gives the same config."""
    return json.dumps(json_safe(cfg.model_dump(mode="json")), sort_keys=True, allow_nan=False)


# -- YAML -----------------------------------------------------------------------------
class DuplicateKey(yaml.constructor.ConstructorError):
    pass


class StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue   # the base class reports unhashable keys
                if key in seen:
                    raise DuplicateKey(None, None, f"key {key!r} given twice (first at line {seen[key] + 1}); "
                                       "YAML would keep the last silently: give each key once",
                                       key_node.start_mark)
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


# YAML 1.2 reads 1e-3 as a number; PyYAML (YAML 1.1) wants a dot (1.0e-3) and
# would hand the string "1e-3" to a raw mapping (a pipeline stage) untouched
StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"),
                                   list("-+0123456789"))


def yaml_load(text: str):
    return yaml.load(text, Loader=StrictLoader)


def _yaml_problem(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
    problem = getattr(exc, "problem", None) or str(exc)
    return f"{'duplicate key' if isinstance(exc, DuplicateKey) else 'malformed YAML'}: {where}{problem}"


def _count_nodes(x, limit: int) -> int:
    """Values in ``x`` with aliases expanded, counting stops past ``limit``."""
    count, stack = 0, [x]
    while stack and count <= limit:
        v = stack.pop()
        count += 1
        if isinstance(v, dict):
            stack.extend(v.values())
            stack.extend(v.keys())
        elif isinstance(v, list):
            stack.extend(v)
    return count


def read_yaml(path: str | Path) -> dict:
    """The mapping in a YAML file, or ConfigError naming the file and the problem."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(str(path), [f"cannot read the file: {exc.strerror or exc}"]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ConfigError(str(path), [f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at line {line} "
                                      f"(offset {exc.start}); save the file as UTF-8"]) from None
    try:
        data = yaml_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), [_yaml_problem(exc)]) from None
    except RecursionError:
        raise ConfigError(str(path), ["malformed YAML: nested too deeply"]) from None
    if not isinstance(data, dict):
        got = "an empty file" if data is None else f"a {type(data).__name__}"
        raise ConfigError(str(path), [f"the file must hold a mapping with at least 'name' and 'kind' (got {got})"])
    if _count_nodes(data, MAX_YAML_NODES) > MAX_YAML_NODES:
        raise ConfigError(str(path), [f"the file expands to more than {MAX_YAML_NODES} values "
                                      "(YAML aliases); write the values out"])
    return data


# -- --set overrides ------------------------------------------------------------------
def _field_default(kinds: dict | None, mapping: dict, key: str):
    """The JSON form of the default of field ``key`` of the experiment config
    ``mapping`` (by its ``kind``), or None."""
    kind = mapping.get("kind")
    if not kinds or not isinstance(kind, str) or kind not in kinds:
        return None
    field = kinds[kind].Config.model_fields.get(key)
    if field is None or field.is_required():
        return None
    value = field.get_default(call_default_factory=True)
    return value.model_dump(mode="json") if isinstance(value, BaseModel) else json_safe(value)


def apply_overrides(data: dict, overrides: list[str], source: str, base_dir: str | Path | None = None,
                    kinds: dict | None = None) -> dict:
    """``data`` with each ``KEY=VALUE`` of ``overrides`` set: KEY a dotted path
    into the mapping (list items by index: ``stages.1.trials``), VALUE read as
    YAML (``40``, ``2e-3``, ``[0.1, 1.0]``, ``cundall_strack``).  A plugin given
    by name alone becomes ``{name: ...}`` when a path goes into it, and a block
    the file leaves out starts from the kind's default (``kinds``), so
    ``enumerator.params.dphi=2e-3`` works on a file that names no enumerator;
    a pipeline stage given as a file is read in (relative to ``base_dir``)."""
    import copy

    data = copy.deepcopy(data)
    for item in overrides:
        key, eq, text = item.partition("=")
        key = key.strip()

        def bad(msg):
            return ConfigError(source, [f"--set {item}: {msg}"])

        if not eq or not key:
            raise bad("expected KEY=VALUE, KEY a dotted path into the file (e.g. trials=40, "
                      "enumerator.params.dphi=2e-3, stages.1.trials=10)")
        try:
            value = yaml_load(text) if text.strip() else None
        except yaml.YAMLError as exc:
            raise bad(f"the value is not YAML: {_yaml_problem(exc).removeprefix('malformed YAML: ')}") from None
        parts = key.split(".")
        if any(not p for p in parts):
            raise bad(f"key {key!r} has an empty part")
        cur = data
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            here = ".".join(parts[:depth]) or "the top level"
            if isinstance(cur, list):
                if not (part.isdigit() and int(part) < len(cur)):
                    raise bad(f"{here} is a list of {len(cur)}; {part!r} is not an index 0..{len(cur) - 1}")
                idx = int(part)
                if last:
                    cur[idx] = value
                    break
                child = cur[idx]
                if isinstance(child, str) and parts[0] == "stages" and depth == 1:
                    child = read_yaml(Path(base_dir or ".") / child)   # a stage file: read it in
                elif isinstance(child, str):
                    child = {"name": child}
                if not isinstance(child, (dict, list)):
                    raise bad(f"{'.'.join(parts[:depth + 1])} is {show(child)}, not a mapping or a list")
                cur[idx] = child
                cur = child
                continue
            if not isinstance(cur, dict):
                raise bad(f"{here} is {show(cur)}, not a mapping")
            if last:
                cur[part] = value
                break
            child = cur.get(part)
            if child is None:
                child = _field_default(kinds, cur, part)
                if not isinstance(child, (dict, list)) and parts[depth + 1].isdigit():
                    raise bad(f"{'.'.join(parts[:depth + 1])} is not a list in the file, so "
                              f"{parts[depth + 1]!r} indexes nothing")
                child = copy.deepcopy(child) if isinstance(child, (dict, list)) else {}
            elif isinstance(child, str):
                child = {"name": child}     # a plugin by name: minimizer.params.x=...
            if not isinstance(child, (dict, list)):
                raise bad(f"{'.'.join(parts[:depth + 1])} is {show(child)}, not a mapping or a list")
            cur[part] = child
            cur = child
    return data


# -- validation ---------------------------------------------------------------------
def parse_config(data: dict, source: str, kinds: dict, registry: Registry | None = None,
                 base_dir: str | Path | None = None) -> ExperimentConfig:
    """Validate ``data`` against the model of its ``kind`` (``kinds``: name -> ExperimentKind);
    ``base_dir`` resolves relative paths inside the config (pipeline stages)."""
    if not isinstance(data, dict):
        raise ConfigError(source, [f"a config is a mapping with at least 'name' and 'kind' (got {show(data)})"])
    kind = data.get("kind")
    available = ", ".join(sorted(kinds))
    if kind is None:
        raise ConfigError(source, [f"kind: required field is missing; available: {available}"])
    if not isinstance(kind, str) or kind not in kinds:
        raise ConfigError(source, [f"kind: unknown experiment kind {show(kind)}; available: {available}"])
    model = kinds[kind].Config
    try:
        cfg = model.model_validate(_positive_zero(data), context={
            "registry": registry or default_registry(), "base_dir": str(base_dir) if base_dir else None})
    except ValidationError as exc:
        raise ConfigError(source, describe_errors(exc, model), data.get("name")) from None
    unknown = [f for f in cfg.figures if f not in kinds[kind].plots]
    if unknown:
        raise ConfigError(source, [f"figures: unknown figure {show(unknown[0])} for kind {kind!r}; "
                                   f"available: {', '.join(kinds[kind].plots) or '(none)'}"], cfg.name)
    return cfg


def load_config(path: str | Path, kinds: dict, registry: Registry | None = None,
                overrides: list[str] | None = None) -> ExperimentConfig:
    """Read, override (``--set KEY=VALUE``, see :func:`apply_overrides`) and validate a YAML file."""
    data = read_yaml(path)
    source = str(path)
    if overrides:
        data = apply_overrides(data, overrides, source, Path(path).parent, kinds)
        source = f"{path} (with --set {', '.join(overrides)})"
    return parse_config(data, source, kinds, registry, base_dir=Path(path).parent)
