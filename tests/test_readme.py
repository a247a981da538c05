"""The README's Python example runs as written, and what it tells a newcomer holds.

Run as a script, this file prints the README's Python example (every code block under "Using it
from Python") for ``.ci/run``, which runs it with the venv's Python from the repository root,
where a user follows the README."""

import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def section(title: str) -> str:
    """The README's text under the heading ``## title`` up to the next ``## `` heading."""
    text = README.read_text().split(f"\n## {title}\n", 1)[1]
    return text.split("\n## ", 1)[0]


def python_blocks(title: str = "Using it from Python") -> list[str]:
    """The ```python code blocks of a README section, in order."""
    return re.findall(r"```python\n(.*?)```", section(title), flags=re.S)


def test_readme_opens_with_the_two_commands():
    commands = re.findall(r"^\s+(make \w+)\s*$", README.read_text(), flags=re.M)
    assert commands[:2] == ["make demo", "make test"]


def test_readme_python_example_runs(capsys):
    blocks = python_blocks()
    assert len(blocks) >= 2             # the bare kernels, then the study's initial conditions
    namespace = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    state = namespace["state"]
    assert state.t > 0 and state.steps == 20
    assert len(namespace["labels"]) == state.n
    # the rest (relaxed spheres: about a minute) runs in .ci/run, from the repository root


def test_readme_says_how_to_reach_the_venvs_commands():
    text = README.read_text()
    assert "source .venv/bin/activate" in text and ".venv/bin/pyexp" in text
    assert "PORTABLE=1" in text and "-march=native" in text


def test_readme_atlas_figures_are_redrawn_from_the_shipped_files(tmp_path, monkeypatch):
    # the README's recipe for its own figures needs only what the repository ships
    blocks = python_blocks("The atlas (`analysis/atlas/`)")
    assert blocks
    monkeypatch.chdir(ROOT)
    code = blocks[0].replace('"map.png"', repr(str(tmp_path / "map.png"))).replace(
        '"compare.png"', repr(str(tmp_path / "compare.png")))
    exec(compile(code, "README.md", "exec"), {})
    for name in ("map.png", "compare.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_demo_hint_names_a_command_that_exists(monkeypatch, tmp_path):
    # `make demo` runs .venv/bin/pyexp without activating the venv: the hint it prints must not
    # be a bare `pyexp` that the user's shell does not know
    from pyexp import cli

    monkeypatch.delenv("VIRTUAL_ENV", raising=False)
    for folder in (ROOT, tmp_path):
        monkeypatch.chdir(folder)
        command = cli._pyexp_command()
        if command == "pyexp":          # a system-wide install: on PATH as it is
            assert sys.prefix == sys.base_prefix
            continue
        executable = Path(command.split()[0])
        assert executable.is_file() and os.access(executable, os.X_OK), command
    if sys.prefix != sys.base_prefix:   # an activated venv: the bare name is right
        monkeypatch.setenv("VIRTUAL_ENV", sys.prefix)
        assert cli._pyexp_command() == "pyexp"


def test_verify_help_lists_every_problem(capsys):
    import pytest

    from pyexp import cli, verification

    with pytest.raises(SystemExit) as exit_:
        cli.main(["verify", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    listed = re.findall(r"^  (\w+) +[* ] ", out, flags=re.M)
    assert listed == list(verification.PROBLEMS)


def test_readme_verification_heading_matches_the_commands():
    heading = next(line for line in README.read_text().splitlines()
                   if line.startswith("## Verification"))
    assert "pyexp demo" not in heading          # the demo runs a collision, no verification


def test_readme_layout_names_every_module():
    """Every Fortran module and every Python module and subpackage is named in the README's
    Layout table, so that a newcomer finds it there."""
    layout = section("Layout")
    words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", layout))
    fortran = {p.stem for p in (ROOT / "fortran").glob("*.f90")}
    python = {p.stem for p in (ROOT / "pyexp").glob("*.py") if not p.stem.startswith("_")}
    packages = {p.parent.name for p in (ROOT / "pyexp").glob("*/__init__.py")}
    missing = sorted((fortran | python | packages) - words)
    assert missing == [], f"README Layout misses: {', '.join(missing)}"


if __name__ == "__main__":
    sys.stdout.write("\n".join(python_blocks()))
