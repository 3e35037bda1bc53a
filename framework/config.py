"""Experiment configuration: pydantic v2 models loaded from YAML, clear errors.

Every experiment file has ``name``, ``kind`` and ``seed``; the rest is the
kind's own model (see :mod:`framework.experiments`).  A plugin block is either
a bare name (``minimizer: fire``) or ``{name: ..., params: {...}}``; its
``params`` are validated by that plugin's own ``Params`` model.

Any problem raises :class:`ConfigError`, whose message names the file, the
field path, the bad value and what would be accepted.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any, ClassVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, model_validator

from framework.plugins import Registry, UnknownPlugin, default_registry


class ConfigError(ValueError):
    """Invalid experiment configuration (the CLI exits with code 2)."""

    def __init__(self, source: str, problems: list[str]):
        self.source, self.problems = source, problems
        super().__init__(f"{source}: invalid experiment configuration\n" + "\n".join(f"  {p}" for p in problems))


class PluginRef(BaseModel):
    """A plugin chosen by name, with its parameters (validated by the plugin)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str
    params: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data):
        if isinstance(data, str):
            return {"name": data}
        return data

    def create(self, kind: str, registry: Registry | None = None):
        return (registry or default_registry()).create(kind, self.name, self.params)


def _accepted(model: type[BaseModel]) -> str:
    return ", ".join(model.model_fields)


def _describe_errors(err: ValidationError, model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        path = f"{prefix}{loc}" if loc else prefix.rstrip(".") or "(top level)"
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
        shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {got!r})"
        out.append(f"{path}: {msg}{shown}")
    return out


def _submodel(model: type[BaseModel], loc) -> type[BaseModel] | None:
    cur = model
    for part in loc:
        if not (isinstance(cur, type) and issubclass(cur, BaseModel)):
            return None
        f = cur.model_fields.get(str(part))
        if f is None:
            return None
        ann = f.annotation
        cur = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def validate_plugin(kind: str, ref: PluginRef, registry: Registry) -> PluginRef:
    """Check that ``ref`` names a ``kind`` plugin and that its params validate;
    return the ref with the params completed by their defaults."""
    try:
        cls = registry.get(kind, ref.name)
    except UnknownPlugin as exc:
        raise ValueError(f"unknown {kind} plugin {ref.name!r}; available: {', '.join(exc.available)}") from None
    try:
        params = cls.Params.model_validate(ref.params)
    except ValidationError as exc:
        raise ValueError("; ".join(_describe_errors(exc, cls.Params, prefix="params."))) from None
    return PluginRef(name=ref.name, params=params.model_dump(mode="json"))


class ExperimentConfig(BaseModel):
    """Fields shared by every experiment kind."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    # field name -> plugin kind, for fields holding a PluginRef (or a list of them)
    plugin_fields: ClassVar[dict[str, str]] = {}

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$",
                      description="experiment name (letters, digits, _ . -)")
    kind: str
    seed: int = Field(0, ge=0, description="master seed; every work unit derives its own")
    description: str = ""
    figures: list[str] = Field(default_factory=list, description="figures to draw after the run")
    figure_dir: str = Field("results", description="folder for figures")

    @model_validator(mode="after")
    def _plugins(self, info: ValidationInfo):
        registry = (info.context or {}).get("registry") or default_registry()
        for field, kind in self.plugin_fields.items():
            value = getattr(self, field)
            if value is None:
                continue
            try:
                if isinstance(value, (list, tuple)):
                    new = [validate_plugin(kind, v, registry) for v in value]
                else:
                    new = validate_plugin(kind, value, registry)
            except ValueError as exc:
                raise ValueError(f"{field}: {exc}") from None
            object.__setattr__(self, field, new)
        return self

    def config_hash(self) -> str:
        return hashlib.sha256(canonical_json(self).encode()).hexdigest()[:16]


def canonical_json(cfg: BaseModel) -> str:
    return json.dumps(cfg.model_dump(mode="json"), sort_keys=True, default=_json_default)


def _json_default(x):
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    raise TypeError(f"not JSON serialisable: {x!r}")


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), [f"cannot read the file: {exc.strerror}"]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(str(path), [f"malformed YAML: {where}{problem}"]) from None
    if not isinstance(data, dict):
        raise ConfigError(str(path), ["the file must hold a mapping with at least 'name' and 'kind'"])
    return data


def parse_config(data: dict, source: str, kinds: dict, registry: Registry | None = None,
                 base_dir: str | Path | None = None) -> ExperimentConfig:
    """Validate ``data`` against the model of its ``kind`` (``kinds``: name -> ExperimentKind);
    ``base_dir`` resolves relative paths inside the config (pipeline stages)."""
    kind = data.get("kind")
    if kind not in kinds:
        raise ConfigError(source, [f"kind: unknown experiment kind {kind!r}; available: {', '.join(sorted(kinds))}"])
    model = kinds[kind].Config
    try:
        cfg = model.model_validate(data, context={"registry": registry or default_registry(),
                                                  "base_dir": str(base_dir) if base_dir else None})
    except ValidationError as exc:
        raise ConfigError(source, _describe_errors(exc, model)) from None
    unknown = [f for f in cfg.figures if f not in kinds[kind].plots]
    if unknown:
        raise ConfigError(source, [f"figures: unknown figure {unknown[0]!r} for kind {kind!r}; "
                                   f"available: {', '.join(kinds[kind].plots) or '(none)'}"])
    return cfg


def load_config(path: str | Path, kinds: dict, registry: Registry | None = None) -> ExperimentConfig:
    return parse_config(read_yaml(path), str(path), kinds, registry, base_dir=Path(path).parent)
