"""Every experiment name the shipped files define means one configuration.

Users run several shipped files into one database (the README's table, the
slow shipped-experiment tests): a name defined twice with two configurations
makes the second run stop with "already stored with a different
configuration".  A pipeline that includes another file by path (``- cs_n30.yaml``)
reuses that file's definition, which is allowed.
"""
from __future__ import annotations

import json
from pathlib import Path

import yaml

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _definitions(cfg: dict, source: str, out: dict) -> None:
    out.setdefault(cfg["name"], []).append((source, json.dumps(cfg, sort_keys=True)))
    if cfg.get("kind") == "pipeline":
        for stage in cfg["stages"]:
            if isinstance(stage, dict):          # inline; a path is the other file's own definition
                _definitions(stage, source, out)


def test_no_two_shipped_definitions_share_a_name():
    out: dict[str, list] = {}
    for path in sorted(EXPERIMENTS.glob("*.yaml")):
        _definitions(yaml.safe_load(path.read_text()), path.name, out)
    clashes = {name: sorted({src for src, _ in defs}) for name, defs in out.items()
               if len({body for _, body in defs}) > 1}
    assert not clashes, f"experiment names defined differently in several files: {clashes}"
    assert len(out) > 20        # the scan saw the pipelines' stages, not only the files
