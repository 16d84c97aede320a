"""The meaning cache (fsurf.lang.meaning): a text parsed before comes back without sympy, equal to the parser's."""

import json
import subprocess
import sys

import pytest

from fsurf.lang import meaning
from fsurf.lang import parse as full
from fsurf.lang.grammar import _parser
from fsurf.lang.statements import Env

SCRIPT = """a := 0.3 in 0:1   # a parameter with a range
r := sqrt(x^2 + y^2)
g(u) := u^2
(r - 2)^2 + g(z) = a
size 64x48
bounds -3:3, -3:3, -2:2
eye a, 2, 3
front gold
background "#202020"
orbit theta=30, phi=20
set tol=1e-9, polynomial=0
method robust
view evals
aa 2
save "o.png"
mesh o.stl resolution 4
animate a from 0 to 1 ease, theta from 0 to 90, frames 3
"""


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    return tmp_path


def records(folder):
    return sorted((folder / "meaning").glob("*.json"))


def key_of(text: str, env: Env | None = None) -> str:
    tree = _parser().parse(text)
    return meaning.text_key(tree, meaning.env_key(env or Env()), meaning.data_files(tree))


def test_statements_and_env_equal_the_parsers_written_and_read_back(fresh):
    expected, expected_env = full.parse(SCRIPT)
    first, first_env = meaning.parse(SCRIPT)  # parsed in full, the record written
    (record,) = records(fresh)
    again, again_env = meaning.parse(SCRIPT)  # read back from the record
    assert first == expected and again == expected
    assert first_env == expected_env and again_env == expected_env
    assert [type(s) for s in again] == [type(s) for s in first]
    assert again[3].parameters == expected[3].parameters == ("a",)
    assert records(fresh) == [record]


def test_positions_and_text_are_the_texts_own(fresh):
    meaning.parse("sin(x) = y")
    spaced = "\n\n  sin( x )   =  y   # a comment"
    assert key_of(spaced) == key_of("sin(x) = y")  # the same meaning: the same record
    (equation,), _ = meaning.parse(spaced)
    assert (equation.text, equation.line, equation.column) == ("sin( x )   =  y", 3, 3)
    assert len(records(fresh)) == 1


def test_a_fresh_process_reads_a_record_without_sympy(fresh):
    code = (
        "import sys; from fsurf.lang import meaning\n"
        f"statements, env = meaning.parse({SCRIPT!r})\n"
        "print('sympy' in sys.modules, statements[3].text, statements[3].parameters, env.parameters)\n"
        "statements[3].expr\n"
        "print('sympy' in sys.modules)\n"
    )
    run = lambda: subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout  # noqa: E731
    run()  # writes the record
    assert run().split("\n")[:2] == ["False (r - 2)^2 + g(z) = a ('a',) {'a': 0.3}", "True"]


def test_the_key_follows_definitions_values_and_the_definitions_it_starts_from():
    eggcrate = "s sin(y) sin(z) = -0.1"
    assert key_of(f"s := sin(x)\n{eggcrate}") != key_of(f"s := cos(x)\n{eggcrate}")
    assert key_of("a := 0.3\nx = a") != key_of("a := 0.4\nx = a")
    assert key_of("x = a", Env({"a": 0.3})) != key_of("x = a", Env({"a": 0.4}))
    assert key_of("x = a", Env({"a": 0.3})) != key_of("x = a", Env({"a": 0.3}, ranges={"a": (0, 1)}))


def test_an_equations_meaning_holds_its_definitions_but_not_parameter_values(fresh):
    def equation_meaning(text):
        return [s for s in meaning.parse(text)[0] if hasattr(s, "meaning")][0].meaning

    eggcrate = "s sin(y) sin(z) = a"
    sine = equation_meaning(f"a := 0.1\ns := sin(x)\n{eggcrate}")
    assert equation_meaning(f"a := 0.1\ns := cos(x)\n{eggcrate}") != sine  # another F: another plan
    assert equation_meaning(f"a := 0.2\ns := sin(x)\n{eggcrate}\nsize 32x32") == sine  # a value is read at render
    assert equation_meaning(f"a := x\ns := sin(x)\n{eggcrate}") != sine  # `a` is an expression now


def test_a_changed_data_file_changes_the_key(tmp_path):
    data = tmp_path / "a.npy"
    data.write_bytes(b"0" * 10)
    text = f'fourier("{data}") = 0'
    before = key_of(text)
    data.write_bytes(b"0" * 11)
    assert key_of(text) != before
    data.unlink()
    assert key_of(text) is None  # a missing file: parsed in full, which says so


def test_a_relative_data_file_leads_where_it_led_when_the_text_was_read(fresh, tmp_path, monkeypatch):
    import numpy as np

    (tmp_path / "scene" / "data").mkdir(parents=True)
    np.save(tmp_path / "scene" / "data" / "a.npy", np.arange(64.0).reshape(4, 4, 4))
    text = 'fourier("data/a.npy", box=-1:1) = 20'
    monkeypatch.chdir(tmp_path / "scene")
    expected = full.parse(text)[0][0].expr
    meaning.parse(text)  # parsed in full, the record written
    (equation,), _ = meaning.parse(text)  # from the record: F waits for sympy
    monkeypatch.chdir(tmp_path)  # elsewhere when F is first read (a Dask worker reading a shipped scene)
    assert equation.expr == expected


def test_a_damaged_or_mismatched_record_is_parsed_afresh(fresh):
    expected = full.parse(SCRIPT)[0]
    meaning.parse(SCRIPT)
    (record,) = records(fresh)
    record.write_text("{not json")
    assert meaning.parse(SCRIPT)[0] == expected
    facts = json.loads(record.read_text())  # rewritten whole
    facts["statements"] = facts["statements"][:-1]  # one statement short: does not fit the tree
    record.write_text(json.dumps(facts))
    assert meaning.parse(SCRIPT)[0] == expected
    facts["statements"][4]["name"] = "bounds"  # size read as bounds: refused
    record.write_text(json.dumps(facts))
    assert meaning.parse(SCRIPT)[0] == expected


def test_text_after_a_cached_env_sees_its_definitions(fresh):
    first = "r := sqrt(x^2 + y^2)\nb := 2"
    for _ in range(2):  # written, then read back: the env's expressions wait for sympy
        _, env = meaning.parse(first)
        statements, after = meaning.parse("r = b\neye b, 1, 1", env, source="--eye")
        expected, expected_env = full.parse("r = b\neye b, 1, 1", full.parse(first)[1], source="--eye")
        assert statements == expected and after == expected_env
    assert env.with_parameter("c", 1.0).names() == ["b", "c", "r"]


def test_definitions_the_cache_did_not_make_are_parsed_in_full(fresh):
    _, env = full.parse("r := sqrt(x^2 + y^2)")
    assert meaning.parse("r = 1", env)[0] == full.parse("r = 1", env)[0]
    assert records(fresh) == []


def test_errors_are_the_parsers(fresh):
    for text in ("x +", "sin(x = 1", "q = 1"):
        with pytest.raises(full.FsurfError) as ours:
            meaning.parse(text)
        with pytest.raises(full.FsurfError) as theirs:
            full.parse(text)
        assert str(ours.value) == str(theirs.value)
    assert records(fresh) == []
