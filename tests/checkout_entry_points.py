"""The entry points this checkout declares, for a test run in an environment
installed from another checkout.

The registry finds plugins through the installed distribution's entry
points (``families.plugins``), which ``pip install -e .`` wrote from the
pyproject.toml of the checkout it was run in.  A checkout that adds a
plugin module (a branch) tested with such an environment would not see its
own plugin.  :func:`ensure` compares the declared entry points with the
installed ones; when the checkout declares some that are not installed, it
writes a metadata-only ``.dist-info`` with the checkout's entry points into
a temporary folder and puts that folder first on ``sys.path`` (the first
distribution of a name found on the path is the one ``importlib.metadata``
uses), then clears the cached default registry.  After ``pip install -e .``
(``make test`` on a fresh clone) the two agree and nothing is done.

``python tests/checkout_entry_points.py DIR`` writes the overlay into DIR,
for ``PYTHONPATH=DIR families run ...`` from this checkout.
"""
from __future__ import annotations

import sys
import tempfile
import tomllib
from importlib.metadata import entry_points
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GROUP = "families.plugins"


def declared() -> dict[str, dict[str, str]]:
    """Entry-point groups of this checkout's pyproject.toml: group -> name -> value."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    groups = {"console_scripts": dict(project.get("scripts", {}))}
    groups.update({g: dict(v) for g, v in project.get("entry-points", {}).items()})
    return groups


def write_overlay(folder: Path) -> Path:
    """A metadata-only dist-info of this checkout in ``folder``; returns ``folder``."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    info = Path(folder) / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n")
    lines = []
    for group, eps in declared().items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in sorted(eps.items())]
        lines.append("")
    (info / "entry_points.txt").write_text("\n".join(lines))
    return Path(folder)


def ensure() -> bool:
    """Make the checkout's declared plugin entry points visible; True if an overlay was needed."""
    installed = {ep.name: ep.value for ep in entry_points(group=GROUP)}
    wanted = declared().get(GROUP, {})
    if all(installed.get(k) == v for k, v in wanted.items()):
        return False
    folder = write_overlay(Path(tempfile.mkdtemp(prefix="families-entry-points-")))
    sys.path.insert(0, str(folder))
    from framework.plugins import default_registry

    default_registry.cache_clear()
    return True


if __name__ == "__main__":
    print(write_overlay(Path(sys.argv[1])))
