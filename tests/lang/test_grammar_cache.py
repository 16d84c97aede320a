"""lark's tables come from the cache folder: written once, read back by the next process, rebuilt when damaged."""

import lark
import pytest

from fsurf.lang import grammar, parse


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    parse._parser.cache_clear()
    yield tmp_path
    parse._parser.cache_clear()


def cached_files(folder):
    return sorted((folder / "grammar").glob("*.lark"))


class NoBuilding(lark.Lark):
    """lark's parser, which may only be loaded from its tables, not built from the grammar."""

    def __init__(self, *args, **kwargs):
        raise AssertionError("the tables were built, not read from the cache")


def test_the_tables_are_written_once_and_read_back(fresh, monkeypatch):
    first = parse.parse("x^2 + (y\n )^2 = 1")[0]
    (written,) = cached_files(fresh)
    parse._parser.cache_clear()
    monkeypatch.setattr(grammar, "Lark", NoBuilding)  # a new process: only reading is allowed (fsurf.lang.grammar)
    assert parse.parse("x^2 + (y\n )^2 = 1")[0] == first  # the postlexer came back too: ( ... ) spans lines
    assert cached_files(fresh) == [written]


def test_reading_the_tables_imports_no_sympy(fresh):
    """The tables and their postlexer load without sympy: what a cached render needs (fsurf.lang.meaning)."""
    import subprocess
    import sys

    code = "import sys; from fsurf.lang.grammar import _parser; _parser().parse('x = 1'); print('sympy' in sys.modules)"
    for _ in range(2):  # built and written, then read
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        assert done.stdout.strip() == "False"
    assert len(cached_files(fresh)) == 1


def test_a_damaged_file_is_rebuilt(fresh):
    parse.parse("sin(x) = 1")  # a call: the grammar reads it (plain polynomials skip it)
    (written,) = cached_files(fresh)
    written.write_bytes(b"not a pickle")
    parse._parser.cache_clear()
    assert parse.parse("sin(x) = y")[0][0].text == "sin(x) = y"
    assert written.read_bytes() != b"not a pickle"


def test_an_unwritable_cache_folder_only_costs_the_build(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder would be")
    monkeypatch.setenv("FSURF_CACHE_DIR", str(blocked))
    parse._parser.cache_clear()
    try:
        assert parse.parse("sin(x) = y")[0][0].text == "sin(x) = y"  # the grammar, built here
    finally:
        parse._parser.cache_clear()
