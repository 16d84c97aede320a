"""Bad input: one clear message, exit status 2, no traceback, nothing written.

Driven through `fsurf.cli.main` in-process (the subprocess path is covered by
tests/test_cli.py), so each case costs milliseconds.
"""

import errno
import importlib
import io
import os
import subprocess
import sys

import pytest

from fsurf.app import script as script_module
from fsurf.kernels import surface as kernel
from fsurf.ui import cli

render_module = importlib.import_module("fsurf.render")  # `fsurf.render` the attribute is the function

CASES = {
    # syntax
    "unclosed parenthesis": (["render", "sin(x + y = 1"], "line 1"),
    "dangling operator": (["render", "x^2 + = 1"], "missing operand"),
    "stray character": (["render", "x $ y = 1"], "unexpected character"),
    "two equals signs": (["render", "x = y = z"], "line 1"),
    "empty input": (["render", ""], "no equation"),
    # names
    "unknown function": (["render", "sinn(x) = y"], "did you mean 'sin'"),
    "unknown name": (["render", "foo + x = 1"], "unknown name 'foo'"),
    "glued names": (["render", "xyz = 1"], "write x*y"),
    "wrong argument count": (["render", "atan2(x) = y"], "atan2 takes 2 arguments"),
    "recursive definition": (["render", "f(u) := f(u) + 1; f(x) = y"], "unknown function 'f'"),
    "redefining a built-in": (["render", "sin := 2; x = 1"], "built-in"),
    "no coordinates": (["render", "2 + 2 = 4"], "no x, y or z"),
    "a constant equation": (["render", "a := 1; a = 2"], "no x, y or z"),
    # settings
    "zero size": (["render", "x = 0", "--size", "0x0"], "image size"),
    "negative size": (["render", "x = 0", "--size", "-5x5"], "image size"),
    "huge size": (["render", "x = 0", "--size", "1e9x1e9"], "image size"),
    "empty bounds": (["render", "x = 0", "--bounds", "5:5"], "min < max"),
    "reversed bounds": (["render", "x = 0", "--bounds", "3:-3"], "min < max"),
    "eye at look-at": (["render", "x = 0", "--eye", "1,2,3", "--look-at", "1,2,3"], "look"),
    "fov 0": (["render", "x = 0", "--fov", "0"], "between 0 and 180"),
    "fov 180": (["render", "x = 0", "--fov", "180"], "between 0 and 180"),
    "unknown method": (["render", "x = 0", "--method", "newtn"], "did you mean 'newton'"),
    "unknown setting": (["render", "x = 0", "--set", "tolerance=1"], "unknown setting 'tolerance'"),
    # output
    "missing folder": (["render", "x = 0", "--size", "4x4", "-o", "nope/out.png"], "does not exist"),
    "unknown format": (["render", "x = 0", "--size", "4x4", "-o", "out.gif2"], "unknown image format"),
    # issue 18: complex values, said plainly where they are written
    "a complex cube root": (["render", "(-8)^(1/3) = x"], "(-8)^(1/3) is not real; use cbrt(-8)"),
    "sqrt of -1": (["render", "sqrt(-1) x = y"], "sqrt(-1) is not real"),
    "log of -1": (["render", "x + log(-1) = 0"], "line 1, column 5: log(-1) is not real"),
    "a negative base": (["render", "(-1)^x = y"], "(-1)^x is not real for most values"),
    # issue 18: long and deep
    "nested 200 deep": (["render", "sin(" * 200 + "x" + ")" * 200 + " = y"], "deeper than 100 levels"),
    "nested 100000 deep": (["render", "(" * 100_000 + "x" + ")" * 100_000], "deeper than 100 levels"),
    # issue 18: pasted characters and overflowing numbers
    "a square root sign": (["render", "√(x) = y"], "√ is written sqrt(...)"),
    "a dash for minus": (["render", "x – y = 1"], "type - for minus"),
    "bounds beyond a double": (["render", "x = 0", "--bounds", "-1.7e308:1.7e308"], "more than a double holds"),
    "a number beyond a double": (["render", "x = 0", "--bounds", "-1e400:1"], "too large for a double"),
    "an exponent beyond reason": (["render", "x = 1e99999"], "out of range"),
    # issue 18: output checked before any work
    "bmp": (["render", "x^2 + y^2 + z^2 = 1", "--size", "2048x2048", "--aa", "3", "-o", "x.bmp"], "'.bmp'"),
    "missing folder, big render": (["render", "x = 0", "--size", "2048x2048", "-o", "missing_dir/x.png"], "not exist"),
    "a folder as the output": (["render", "x = 0", "-o", "."], "no file extension"),
    "a folder named like an image": (["render", "x = 0", "-o", "folder.png"], "it is a folder"),
    "samples to a bmp": (["sample", "x", "--grid", "4", "-o", "x.bmp"], ".npz"),
    "a grid too large": (["sample", "x", "--grid", "100000", "-o", "x.npz"], "of memory"),
}


@pytest.fixture
def no_render(monkeypatch):
    """Rendering fails the test: what is checked must be refused before any work."""

    def refuse(*_args, **_kwargs):
        raise AssertionError("rendered before the input was checked")

    for module in (render_module, script_module):
        monkeypatch.setattr(module, "render_scene", refuse)


@pytest.mark.parametrize("case", CASES)
def test_bad_input(case, tmp_path, monkeypatch, capsys, no_render):
    args, message = CASES[case]
    monkeypatch.chdir(tmp_path)
    if "-o" not in args and "--show-code" not in args:
        args = [*args, "-o", "out.png"]
    if "folder.png" in args:
        (tmp_path / "folder.png").mkdir()
    status = cli.main(args)
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("error:") and "Traceback" not in err
    assert message in err, err
    assert [p.name for p in tmp_path.iterdir() if p.name != "folder.png"] == []


def test_an_exploding_derivative_is_refused(monkeypatch, capsys):
    """sympy's differentiation is capped: a huge expression gets a clear message, not a hang."""
    monkeypatch.setattr(kernel, "MAX_OPERATIONS", 50)
    status = cli.main(["render", " + ".join(f"sin({k} x y z)" for k in range(1, 30)) + " = 0", "--show-code"])
    assert status == 2
    assert "too large to compile" in capsys.readouterr().err


def test_a_full_disk_is_a_clear_message_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    from fsurf import image

    def full_disk(_fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    target = tmp_path / "out.png"
    target.write_bytes(b"the old image")
    monkeypatch.setattr(image.os, "fsync", full_disk)
    status = cli.main(["render", "x^2 + y^2 + z^2 = 1", "--size", "4x4", "-o", str(target)])
    err = capsys.readouterr().err
    assert status == 2 and "Traceback" not in err
    assert "space" in err
    assert target.read_bytes() == b"the old image"  # the old file survives
    assert [p.name for p in tmp_path.iterdir()] == ["out.png"]  # no temporary file left


def test_an_option_error_names_the_option(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["render", "x = 0", "--eye", "1,2", "-o", "out.png"]) == 2
    assert capsys.readouterr().err.startswith("error: --eye: ")


# ---- issue 18: the inputs that used to break -------------------------------------------------


def test_a_bad_save_on_line_4_fails_before_line_1_renders(tmp_path, monkeypatch, capsys, no_render):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scene.fsurf").write_text('x^2 + y^2 + z^2 = 1\nsave "first.png"\nsize 64x64\nsave "out.bmp"\n')
    assert cli.main(["run", "scene.fsurf"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: scene.fsurf: line 4, column 1: cannot write 'out.bmp'") and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.fsurf"]


def test_a_save_into_a_missing_folder_fails_before_anything_renders(tmp_path, monkeypatch, capsys, no_render):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scene.fsurf").write_text('x = 0\nsave "a.png"\nsave "nowhere/b.png"\n')
    assert cli.main(["run", "scene.fsurf"]) == 2
    assert "line 3, column 1: cannot write 'nowhere/b.png': folder 'nowhere' does not exist" in capsys.readouterr().err


def test_run_checks_its_default_output_before_rendering(tmp_path, monkeypatch, capsys, no_render):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scene.fsurf").write_text("x = 0\n")
    assert cli.main(["run", "scene.fsurf", "-o", "out.bmp"]) == 2
    assert "cannot write 'out.bmp'" in capsys.readouterr().err


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_a_folder_that_cannot_be_written_fails_before_rendering(tmp_path, monkeypatch, capsys, no_render):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o555)
    assert cli.main(["render", "x = 0", "-o", str(locked / "out.png")]) == 2
    assert "permission denied" in capsys.readouterr().err


def test_the_writability_probe_leaves_nothing(tmp_path):
    from fsurf.atomic import check_writable

    check_writable(tmp_path / "out.png")
    assert list(tmp_path.iterdir()) == []


MULTILINE = "x^2 + (y\n  )^2 + z^2 = 1"


def test_a_multiline_equation_on_the_command_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["render", MULTILINE, "--size", "16x16", "--bounds", "-2:2", "-o", "a.png", "--show-code"]) == 0
    out = capsys.readouterr().out
    assert "# equation:   x^2 + (y\n#               )^2 + z^2 = 1" in out
    assert (tmp_path / "a.png").is_file()


def test_a_multiline_equation_in_a_script_the_api_and_the_repl(tmp_path, monkeypatch, capsys):
    import fsurf
    from fsurf.ui import repl
    from fsurf.ui.session import Session
    from fsurf.ui.terminal import Screen

    monkeypatch.chdir(tmp_path)
    (tmp_path / "scene.fsurf").write_text(f"size 16x16\nbounds -2:2\n{MULTILINE}\nx^2 + y^2 + z^2 - 1 \\\n  + 0 = 0\n")
    assert cli.main(["run", "scene.fsurf", "-o", "out.png"]) == 0 and (tmp_path / "out.png").is_file()
    r = fsurf.render(MULTILINE, width=16, height=16, bounds=(-2, 2), eye=(3, 2, 4))
    assert r.hit.any()
    assert not repl.is_complete("x^2 + (y") and repl.is_complete(MULTILINE)  # Enter continues, then runs
    screen = io.StringIO()
    session = Session(Screen(screen, images="off"))
    session.execute("size 16x16")
    session.execute(MULTILINE)
    assert session.last_error is None and session.last is not None, screen.getvalue()


def test_an_equation_that_starts_with_a_minus(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["render", "-x^2-y^2-z^2=-1", "-o", "a.png", "--size", "8x8", "--bounds", "-2:2"]) == 0
    assert (tmp_path / "a.png").is_file()
    assert cli.main(["sample", "-x^2-y^2", "--grid", "4", "--bounds", "-1:1", "-o", "d.npy"]) == 0


def test_a_closed_pipe_is_a_quiet_exit(tmp_path):
    """`fsurf render ... --stats | head -1`: the reader has gone; no traceback, no message."""
    read, write = os.pipe()
    os.close(read)  # the reader left before anything was written
    try:
        done = subprocess.run(
            [sys.executable, "-m", "fsurf", "render", "x^2+y^2+z^2=1", "-o", "a.png", "--size", "8x8", "--stats"],
            cwd=tmp_path,
            stdout=write,
            stderr=subprocess.PIPE,
            timeout=600,
        )
    finally:
        os.close(write)
    assert done.returncode == 2
    assert done.stderr == b""
    assert (tmp_path / "a.png").is_file()


def test_scripts_as_people_save_them(tmp_path, monkeypatch, capsys):
    import numpy as np

    monkeypatch.chdir(tmp_path)
    (tmp_path / "bom.fsurf").write_bytes(b"\xef\xbb\xbfsize 8x8\nx = 0  # \xc2\xb0\nsave 'bom.png'\n")
    assert cli.main(["run", "bom.fsurf"]) == 0 and (tmp_path / "bom.png").is_file()
    (tmp_path / "latin1.fsurf").write_bytes("size 8x8\nx = 0  # 90\xb0\n".encode("latin-1"))
    np.save(tmp_path / "data.npy", np.zeros((4, 4, 4)))
    for script, message in (("latin1.fsurf", "is not UTF-8 text: byte 0xb0"), ("data.npy", "a NumPy .npy data file")):
        for command in ("run", "animate"):
            args = [command, script] + (["-o", "f/frame_%04d.png"] if command == "animate" else [])
            assert cli.main(args) == 2
            err = capsys.readouterr().err
            assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_pasted_mathematics_renders(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["render", "sqrt(1 − x² − y²) = z", "-o", "a.png", "--size", "8x8", "--bounds", "-1:1"]) == 0


def test_a_folder_that_refuses_writes_fails_before_rendering(tmp_path, monkeypatch, capsys, no_render):
    """What a read-only folder does to the probe (as root, permissions never refuse, so the refusal is simulated)."""
    from fsurf import atomic

    real_open = open

    def refusing(path, *args, **kwargs):
        if str(path).endswith(".probe"):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(atomic, "open", refusing, raising=False)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["render", "x = 0", "-o", "out.png"]) == 2
    assert capsys.readouterr().err == "error: cannot write 'out.png': permission denied\n"
