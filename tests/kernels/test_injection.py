"""User text never reaches generated source except as commented, escaped data; names are checked identifiers.

Each text here is valid fsurf and, line by line, valid Python: if any line of
it reached a kernel's source uncommented, importing the kernel would run it
(the issue's script made `fsurf run` exit with status 7). The tests feed them
through every generator and every entry point and check that nothing runs,
that the code Python sees holds none of the text, and that the kernel cache
names its entries by every line Python runs, so a poisoned file is replaced.
"""

import ast
import builtins
import io
import subprocess
import sys
import tokenize

import pytest

import fsurf
from fsurf.kernels import cache, interval, polynomial, surface
from fsurf.lang.parse import parse
from fsurf.ui import cli

EXIT_SCRIPT = 'exit(u) := u\nx^2+y^2+z^2-1 \\\n+ 0*exit(7)\nsize 8x8\nsave "out.png"\n'  # the issue's

# valid fsurf and valid Python at once, each with its own line break
TEXTS = {
    "backslash": "exit(u) := u\nx^2+y^2+z^2-1 \\\n+ 0*exit(7)",
    "carriage return": "exit(u) := u; x^2+y^2+z^2-1\r+ 0*exit(7)",  # \r is a space to fsurf, a newline to Python
    "bracket": "exit(u) := u; (x^2+y^2+z^2-1\n+ 0*exit(7))",
    "comment": "exit(u) := u; (x^2+y^2+z^2-1  # \r+ 0*exit(7)\n)",  # a comment inside the equation
    "form feed": "exit(u) := u; x^2+y^2+z^2-1 \f\\\n\f+ 0*exit(7)",
    "unicode line separator": "exit(u) := u; (x^2+y^2+z^2-1  # \u2028+ 0*exit(7)\n)",
}


@pytest.fixture
def no_exit(monkeypatch):
    """builtins.exit and quit replaced by a recorder: any call from generated code is seen, and stops nothing."""
    calls = []
    monkeypatch.setattr(builtins, "exit", lambda *a: calls.append(a), raising=False)
    monkeypatch.setattr(builtins, "quit", lambda *a: calls.append(a), raising=False)
    return calls


def code_lines(source: str) -> str:
    """What Python runs of a source: its tokens less comments, as text."""
    tokens = tokenize.generate_tokens(io.StringIO(source).readline)
    return " ".join(t.string for t in tokens if t.type not in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE))


def sources(text: str) -> dict[str, str]:
    statements, _ = parse(text)
    equation = statements[-1]
    expr, names = equation.expr, equation.parameters
    out = {
        "surface": surface.generate_source(expr, names, equation.text)[0],
        "interval": interval.generate_source(expr, surface.gradient(expr), names, equation.text),
    }
    terms = sorted(__import__("sympy").Poly(expr, *surface.COORDINATES).terms())
    out["polynomial"] = polynomial.generate_source(expr, terms, names, equation.text)[0]
    return out


@pytest.mark.parametrize("case", TEXTS)
def test_no_line_of_the_text_is_code(case):
    for kind, source in sources(TEXTS[case]).items():
        ast.parse(source)  # the source is whole Python whatever the text's line breaks
        code = code_lines(source)
        assert "exit" not in code, (kind, code)
        assert "exit" in source  # the text is there, as comments
        for line in cache._LINES.split(source):  # Python's lines: each holding the text is a comment
            if "exit" in line:
                assert line.startswith("#"), (kind, line)


@pytest.mark.parametrize("case", TEXTS)
def test_rendering_the_text_runs_nothing(case, no_exit):
    r = fsurf.render(TEXTS[case], width=8, height=8, bounds=(-2, 2), eye=(3, 2, 4))
    assert r.hit.any()
    r = fsurf.render(TEXTS[case], width=8, height=8, bounds=(-2, 2), eye=(3, 2, 4), method="certified")
    assert r.hit.any() and no_exit == []


def test_the_issue_script_runs_nothing(tmp_path, monkeypatch, no_exit, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "evil.fsurf").write_text(EXIT_SCRIPT)
    assert cli.main(["run", "evil.fsurf"]) == 0
    assert (tmp_path / "out.png").is_file() and no_exit == []


def test_the_issue_script_exits_0_as_a_command(tmp_path):
    """The real `exit` in a fresh process: had the kernel called it, the status would be 7."""
    (tmp_path / "evil.fsurf").write_text(EXIT_SCRIPT)
    done = subprocess.run(
        [sys.executable, "-m", "fsurf", "run", "evil.fsurf"], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out.png").is_file()


def test_a_data_file_name_is_data(tmp_path, monkeypatch, no_exit):
    """A fourier() file name reaches the header too: a carriage return in it is escaped."""
    import numpy as np

    monkeypatch.chdir(tmp_path)
    name = "d\r+ 0*exit(7) #.npy"
    g = np.linspace(-1, 1, 6)
    np.save(tmp_path / name, np.add.outer(np.add.outer(g**2, g**2), g**2) - 0.5)
    text = f"fourier('{name}', box=-1:1) = 0"
    source = fsurf.render(text, width=8, height=8, bounds=(-1, 1)).kernel.source
    assert "exit" not in code_lines(source) and "exit" in source
    assert no_exit == []


NAMES = ["lambda", "p", "math", "t0", "float", "int", "f", "fx", "point", "iadd", "q0", "_p", "exit"]


@pytest.mark.parametrize("name", NAMES)
def test_parameter_names_cannot_change_the_code(name):
    """A parameter may be named like a keyword, a builtin or a name the kernel uses: it is renamed in the source."""
    text = f"{name} := 1.5; x^2 + y^2 + z^2 = {name}"
    for method in ("robust", "certified"):
        r = fsurf.render(text, width=16, height=16, bounds=(-2, 2), eye=(4, 3, 5), method=method)
        assert r.hit.any()
        assert abs(float(r.position[r.hit][0] @ r.position[r.hit][0]) - 1.5) < 1e-6  # |P|² = the parameter
    equation = parse(text)[0][-1]
    source = surface.generate_source(equation.expr, equation.parameters)[0]
    assert f"    {name} = p[0]" not in source and "    p_0 = p[0]" in source


def test_plain_names_are_kept_for_reading():
    assert surface.source_names(("a", "radius", "a1", "R")) == {"a": "a", "radius": "radius", "a1": "a1", "R": "R"}


def sphere_source() -> str:
    return surface.generate_source(parse("x^2 + y^2 + z^2 = 1")[0][0].expr)[0]


def test_a_poisoned_cache_file_is_replaced(tmp_path, monkeypatch, no_exit):
    """A file under a kernel's cache name whose lines Python runs differ is written again before it is imported."""
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(cache, "_modules", {})
    source = sphere_source()
    path = tmp_path / "kernels" / f"k_{cache.digest(source)}.py"
    path.parent.mkdir(parents=True)
    path.write_text(source + "\nexit(7)\n")  # the same name, one more line of code
    module = cache.load_generated(source, "k")
    assert no_exit == []
    assert path.read_text() == source
    assert module.surface(1.0, 0.0, 0.0, __import__("numpy").zeros(1))[0] == 0.0


def test_comments_do_not_name_a_cache_entry_but_code_does():
    source = sphere_source()
    assert cache.digest(source) == cache.digest(source.replace("# equation:", "# equation: something else;"))
    assert cache.digest(source) != cache.digest(source + "\nexit(7)")
    assert cache.digest(source) != cache.digest(source + "\r# note\rexit(7)")  # Python's own line breaks
    assert cache.digest(source) != cache.digest(source.replace("# kernel format", "# kernel format 2 #"))
