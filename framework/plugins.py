"""Plugin discovery: pluggy hookspecs (all of them, documented here) and lookup.

A plugin package exposes modules with hook implementations and lists them in
its ``pyproject.toml`` under the entry-point group ``families.plugins``::

    [project.entry-points."families.plugins"]
    my_law = "my_package.my_law"

and in ``my_package/my_law.py``::

    from framework.plugins import hookimpl

    @hookimpl
    def families_plugins():
        return [MyLaw]           # classes derived from framework.interfaces.*

The built-in plugins of this distribution are registered through exactly
this mechanism.  Lookup is by ``(kind, name)``; an unknown name raises
:class:`UnknownPlugin` with the list of what exists.
"""
from __future__ import annotations

import warnings
from functools import lru_cache
from importlib.metadata import entry_points

import pluggy

from framework.interfaces import KINDS, Plugin

PROJECT = "families"
ENTRY_POINT_GROUP = "families.plugins"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


class HookSpecs:
    """Every hook a plugin module may implement."""

    @hookspec
    def families_plugins(self) -> list[type[Plugin]]:
        """Return plugin classes (ContactLaw, Minimizer, Enumerator,
        StabilityEstimator or ProbabilityModel subclasses) to register."""

    @hookspec
    def families_experiment_kinds(self) -> list:
        """Return :class:`framework.experiments.ExperimentKind` objects:
        new experiment kinds with their config model and runner."""


class UnknownPlugin(LookupError):
    def __init__(self, kind: str, name: str, available: list[str]):
        self.kind, self.name, self.available = kind, name, available
        super().__init__(f"unknown {kind} plugin {name!r}; available: {', '.join(available) or '(none)'}")


class Registry:
    """Plugin classes by (kind, name), gathered through pluggy."""

    def __init__(self, modules: list | None = None, load_entry_points: bool = True):
        self.pm = pluggy.PluginManager(PROJECT)
        self.pm.add_hookspecs(HookSpecs)
        # entry point name -> error, for plugins that failed to import; one
        # broken third-party plugin must not take the others down with it
        self.load_errors: dict[str, str] = {}
        if load_entry_points:
            self._load_entry_points()
        for m in modules or ():
            if not self.pm.is_registered(m):
                self.pm.register(m)
        self._by_kind: dict[str, dict[str, type[Plugin]]] = {k: {} for k in KINDS}
        for group in self.pm.hook.families_plugins():
            for cls in group:
                if cls.kind not in self._by_kind:
                    raise TypeError(f"plugin {cls!r} has unknown kind {cls.kind!r}; kinds are {KINDS}")
                other = self._by_kind[cls.kind].get(cls.name)
                if other is not None and other is not cls:
                    raise TypeError(f"two {cls.kind} plugins are named {cls.name!r}: {other!r} and {cls!r}")
                self._by_kind[cls.kind][cls.name] = cls

    def _load_entry_points(self) -> None:
        for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            try:
                module = ep.load()
            except Exception as exc:  # noqa: BLE001 - reported, not hidden
                self.load_errors[ep.name] = f"{type(exc).__name__}: {exc}"
                warnings.warn(f"families plugin entry point {ep.name!r} ({ep.value}) failed to load: {exc}",
                              RuntimeWarning, stacklevel=3)
                continue
            if not self.pm.is_registered(module):
                self.pm.register(module, name=ep.name)

    def names(self, kind: str) -> list[str]:
        return sorted(self._by_kind[kind])

    def get(self, kind: str, name: str) -> type[Plugin]:
        if kind not in self._by_kind:
            raise UnknownPlugin("(kind)", kind, list(KINDS))
        try:
            return self._by_kind[kind][name]
        except KeyError:
            raise UnknownPlugin(kind, name, self.names(kind)) from None

    def create(self, kind: str, name: str, params: dict | None = None) -> Plugin:
        return self.get(kind, name)(params)

    def experiment_kinds(self) -> list:
        return [k for group in self.pm.hook.families_experiment_kinds() for k in group]

    def all(self) -> dict[str, dict[str, type[Plugin]]]:
        return {k: dict(v) for k, v in self._by_kind.items()}


@lru_cache(maxsize=1)
def default_registry() -> Registry:
    """The process-wide registry of installed plugins (entry points)."""
    return Registry()
