"""The README is tested: every command, script and REPL session it shows runs, at small sizes.

- Each ```sh block's fsurf commands run in order in one folder (a copy of
  examples/), through `fsurf.ui.cli.main` as typed, with sizes cut down so
  the whole README runs in a minute or two: `--size` becomes 32x32 (64x64 with
  `--tiles`, in 32-pixel tiles), a render with no size gets --size 32x32, the
  scripts' size statements become 32x32, and animations get 3 frames. A
  command may only fail where it needs what a test machine lacks: a Dask
  cluster at tcp://sched:8786 (tests/app/test_batch.py runs a real one), the
  package installer, or pytest itself.
- Each ```fsurf block is a script in examples/ (named in its own comment):
  the README shows the file as it is.
- The REPL block runs line by line in a Session.
- The error example prints exactly what the README says it prints.
- Every script the README names exists.
"""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest

from fsurf.ui import cli

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")
SMALL = "32x32"
FRAMES = "3"
NEEDS_A_CLUSTER = "tcp://sched:8786"


def blocks(language: str) -> list[str]:
    """The README's fenced blocks tagged `language` ("" for untagged ones), each as its text."""
    found, current, tag = [], None, None
    for line in README.splitlines(keepends=True):
        if current is None and line.startswith("```"):
            current, tag = [], line[3:].strip()
        elif current is not None and line.rstrip() == "```":
            if tag == language:
                found.append("".join(current))
            current = None
        elif current is not None:
            current.append(line)
    return found


def commands(block: str) -> list[list[str]]:
    """The fsurf commands of a ```sh block, as argv lists (comments dropped, `&&` chains split)."""
    out = []
    for line in block.splitlines():
        for part in line.split("&&"):
            words = shlex.split(part, comments=True)
            if words and words[0] in ("fsurf", ".venv/bin/fsurf"):
                out.append(words[1:])
    return out


def small(argv: list[str]) -> list[str]:
    """The command at test sizes."""
    argv = list(argv)
    tiled = "--tiles" in argv
    for i, word in enumerate(argv[:-1]):
        if word == "--size":
            argv[i + 1] = "64x64" if tiled else SMALL
        elif word == "--tiles":
            argv[i + 1] = "32"
        elif word == "--frames":
            argv[i + 1] = FRAMES
        elif word == "--resolution":
            argv[i + 1] = "16"
        elif word == "--workers":
            argv[i + 1] = "1"  # worker processes are tested in tests/app; here they would only cost start-ups
    if argv and argv[0] == "render" and "--size" not in argv and "--help" not in argv:
        argv += ["--size", SMALL]
    if argv and argv[0] == "animate" and "--frames" not in argv:
        argv += ["--frames", FRAMES]
    return argv


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A folder holding a copy of examples/ with every size statement cut down, where the commands run."""
    here = tmp_path_factory.mktemp("readme")
    shutil.copytree(ROOT / "examples", here / "examples")
    for script in (here / "examples").glob("*.fsurf"):
        script.write_text(re.sub(r"^size .*$", f"size {SMALL}", script.read_text(), flags=re.M))
    return here


SH_BLOCKS = blocks("sh")


@pytest.mark.parametrize("index", range(len(SH_BLOCKS)))
def test_every_command_runs(index, folder, monkeypatch, capsys):
    monkeypatch.chdir(folder)
    for argv in commands(SH_BLOCKS[index]):
        if NEEDS_A_CLUSTER in argv or argv[:1] in (["view"], ["serve"]):
            continue  # a cluster is not here; fsurf view and serve run until stopped (tests/ui: test_view, test_serve)
        try:
            status = cli.main(small(argv))
        except SystemExit as done:  # --help exits through argparse
            status = done.code
        output = capsys.readouterr()
        assert status == 0, f"fsurf {shlex.join(argv)} exited {status}: {output.err}"


def test_the_commands_are_found():
    """Every line of a sh block that runs fsurf is one of the commands tested."""
    lines = [line for block in SH_BLOCKS for line in block.splitlines() if re.search(r"(^|&& )(\S+/)?fsurf ", line)]
    assert len(lines) == sum(len(commands(block)) for block in SH_BLOCKS) > 15


def test_the_error_example_prints_what_the_readme_shows(folder, monkeypatch, capsys):
    (example,) = [b for b in blocks("") if b.startswith("$ fsurf") and not b.startswith("$ fsurf view")]
    command, *shown = example.strip("\n").splitlines()
    monkeypatch.chdir(folder)
    assert cli.main(shlex.split(command[2:])[1:]) == 2
    assert capsys.readouterr().err.rstrip("\n").splitlines() == shown


@pytest.mark.parametrize("script", blocks("fsurf"), ids=lambda b: re.search(r"examples/\S+", b)[0])
def test_every_script_shown_is_the_file_in_examples(script):
    name = re.search(r"examples/(\S+\.fsurf)", script)[1]
    assert (ROOT / "examples" / name).read_text(encoding="utf-8") == script


def test_every_script_named_exists():
    for name in set(re.findall(r"\b((?:examples|gallery)/[\w.-]+\.fsurf)\b", README)):
        assert (ROOT / name).is_file(), name
    assert not re.search(r"(?<![/\w])(scene|spin)\.fsurf", README), "name scripts by their path in examples/"


def test_the_repl_session_runs(folder, monkeypatch):
    import io

    from fsurf.ui.session import Session
    from fsurf.ui.terminal import Screen

    monkeypatch.chdir(folder)
    (session,) = [b for b in blocks("") if b.startswith("fsurf> ")]
    out = io.StringIO()
    s = Session(Screen(out, images="off"))
    for line in session.splitlines():
        typed = line.removeprefix("fsurf> ").split("  #")[0].strip()
        typed = re.sub(r"^size \S+", f"size {SMALL}", typed)
        typed = re.sub(r"^:ray \d+ \d+", ":ray 16 16", typed)
        assert s.execute(typed) and s.last_error is None, f"{typed}: {out.getvalue()}"
    assert Path("torus.exr").exists()


def test_the_python_examples_run(folder, monkeypatch):
    """The ```python blocks, in order and in one namespace (as a reader types them), at test sizes."""
    code = blocks("python")
    assert len(code) >= 2  # render, then mesh
    monkeypatch.chdir(folder)
    namespace: dict = {}
    for block in code:
        small_code = re.sub(r"\b(width|height)=\d+", r"\1=32", block)
        small_code = re.sub(r"\bresolution=\d+", "resolution=16", small_code)
        assert small_code != block  # each example names its size, which is cut down here
        exec(compile(small_code, "README.md", "exec"), namespace)
    assert Path("eggcrate.exr").exists() and Path("sphere.ply").exists()
