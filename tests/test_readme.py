"""Every `families ...` command of the README's fenced ```sh blocks, run as a
user runs it after `make quickstart`: against the quick start's database
(`experiments/quickstart.yaml`; reduced here, the whole file with
`-m slow`), with the README's own arguments. A command fails the test when
it exits non-zero or gives an empty result (no output, a table or CSV with
no rows, an empty JSON list, a file it names but did not write). The
README's ```python blocks run against the same database."""
from __future__ import annotations

import contextlib
import io
import json
import re
import shlex
from pathlib import Path

import pytest

from framework.cli import main
from reduced_configs import EXPERIMENTS, REPO, quickstart_database, write_reduced

README = REPO / "README.md"


def fenced(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README.read_text(), re.S | re.M)


def readme_commands() -> list[str]:
    """The `families` command lines of the README's sh blocks (comments dropped,
    backslash continuations joined, `.venv/bin/families` as `families`)."""
    out = []
    for block in fenced("sh"):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] in ("families", ".venv/bin/families"):
                out.append(shlex.join(["families", *words[1:]]))
    return out


COMMANDS = readme_commands()


def test_the_readme_has_its_commands():
    """The parsing above finds what the README shows (a guard against a
    fence or prefix this test would silently skip)."""
    names = {shlex.split(c)[1] for c in COMMANDS}
    assert {"run", "experiments", "query", "compare", "plot", "export"} <= names
    assert len(COMMANDS) >= 12


@pytest.fixture(scope="module", params=["reduced", pytest.param("full", marks=pytest.mark.slow)])
def quickstart(request, tmp_path_factory):
    """(database URL, whether it is the full quick start)."""
    full = request.param == "full"
    return quickstart_database(tmp_path_factory, full=full), full


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:         # argparse refusing the command line
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def data_rows(text: str, fmt: str) -> int:
    """Rows of data in an output of `families` (headers and rules not counted)."""
    if fmt == "json":
        data = json.loads(text)
        return len(data) if isinstance(data, (list, dict)) else 1
    lines = text.splitlines()
    if fmt == "csv":
        return max(len([ln for ln in lines if ln.strip()]) - 1, 0)
    # a table: a header, a rule of dashes, then its rows up to a blank line or the end
    rules = [k for k, ln in enumerate(lines) if ln.strip() and set(ln.replace(" ", "")) == {"-"}]
    if not rules:
        return len([ln for ln in lines if ln.strip()])
    rows = 0
    for k in rules:
        for ln in lines[k + 1:]:
            if not ln.strip():
                break
            rows += 1
    return rows


@pytest.mark.parametrize("command", COMMANDS)
def test_readme_command(command, quickstart, tmp_path, monkeypatch):
    url, full = quickstart
    monkeypatch.chdir(tmp_path)                 # files the command writes land here
    monkeypatch.setenv("FAMILIES_DB", url)      # the README's default database, families.db
    words = shlex.split(command)[1:]
    redirect = None
    if ">" in words:
        k = words.index(">")
        words, redirect = words[:k], words[k + 1]
    argv = []
    for w in words:                             # shipped files: the repo's, or their reduced copies
        if w.startswith("experiments/") and w.endswith(".yaml"):
            w = str(EXPERIMENTS / Path(w).name) if full else str(write_reduced(EXPERIMENTS / Path(w).name, tmp_path))
        argv.append(w)
    if argv[0] == "run":
        argv.append("--no-progress")
    code, out, err = run_cli(argv)
    assert code == 0, f"{command!r} exited {code}: {err.strip()[-600:]}"
    if redirect:
        Path(redirect).write_text(out)
    fmt = argv[argv.index("--format") + 1] if "--format" in argv else "table"
    written = [argv[argv.index("-o") + 1]] if "-o" in argv else []
    if argv[0] == "plot":
        written = [out.strip().splitlines()[-1]] if out.strip() else []
    for path in written:
        assert Path(path).is_file() and Path(path).stat().st_size > 0, f"{command!r} wrote no {path}"
    if argv[0] in ("plot", "export") and written:
        return
    assert out.strip(), f"{command!r} printed nothing"
    if fmt in ("table", "csv", "json") and argv[0] in ("query", "compare", "experiments"):
        assert data_rows(out, fmt) > 0, f"{command!r} gave an empty result:\n{out[:600]}"


def test_readme_python(quickstart, tmp_path, monkeypatch):
    url, _ = quickstart
    monkeypatch.chdir(tmp_path)
    blocks = fenced("python")
    assert blocks, "the README shows Python use"
    namespace: dict = {}
    for k, block in enumerate(blocks):
        exec(compile(block.replace('"sqlite:///families.db"', repr(url)), f"README python block {k + 1}", "exec"),
             namespace)
