"""grammar/fsurf.lark → lark's LALR parser, its tables read from the cache folder: text → tree, without sympy.

The parser (fsurf.lang.parse) and the meaning cache (fsurf.lang.meaning)
both start from this tree; the meaning cache reads a cached statement's
facts off it, so a cached render never imports sympy. lark pickles the
postlexer with the tables, so it lives here, in a module that imports
nothing heavy.
"""

from __future__ import annotations

import contextlib
import functools
import io
from pathlib import Path

from lark import Lark, Token
from lark import __version__ as lark_version
from lark.lark import PostLex

from fsurf.atomic import atomic_write
from fsurf.errors import FsurfError
from fsurf.jitcache import cache_file


class _ParenNewlines(PostLex):
    """Drops newlines inside parentheses, so `(` ... `)` may span lines; keeps `in` a keyword only where it is one.

    `in` starts a parameter's range right after a definition's value
    (`a := 0.3 in 0:1`). The contextual lexer may read it as the keyword
    elsewhere too (LALR merges states), so here an IN that does not follow a
    value inside a definition is the name it is everywhere else.
    """

    always_accept = ("_NL",)  # the contextual lexer must still see them
    _VALUE_ENDS = frozenset({"NAME", "NUMBER", "RPAR", "PI", "SUPERSCRIPT"})

    def process(self, stream):
        depth, defining, previous = 0, False, None
        for token in stream:
            if token.type == "LPAR":
                depth += 1
            elif token.type == "RPAR":
                depth = max(0, depth - 1)
            elif token.type == "_NL" and depth:
                continue
            elif token.type in ("_NL", "SEMICOLON"):
                defining = False
            elif token.value == ":=" and depth == 0:
                defining = True
            elif token.type == "IN" and not (defining and depth == 0 and previous in self._VALUE_ENDS):
                token = Token.new_borrow_pos("NAME", token.value, token)
            previous = token.type
            yield token


def _grammar_path() -> Path:
    here = Path(__file__).resolve().parent
    for path in (here.parent.parent / "grammar" / "fsurf.lark", here.parent / "_grammar" / "fsurf.lark"):
        if path.is_file():
            return path
    raise FileNotFoundError("fsurf.lark not found beside the fsurf package")


@functools.cache
def _parser() -> Lark:
    """lark's LALR parser for the grammar, its tables read from the cache folder when they are there.

    Building the tables costs a new process a few tenths of a second; the
    file is named by the grammar, the options and lark's and Python's versions,
    so any change to them builds and writes it afresh (atomically).
    """
    grammar = _grammar_path().read_text(encoding="utf-8")
    options = dict(parser="lalr", lexer="contextual", maybe_placeholders=False)
    # the postlexer is pickled by its module and name: they are in the key too
    key = f"{grammar}{sorted(options.items())}lark {lark_version} {_ParenNewlines.__module__}"
    path = cache_file("grammar", key, ".lark")
    try:
        with open(path, "rb") as file:
            return Lark.load(file)  # the tables, the options and the postlexer (by its name)
    except Exception:  # missing, damaged or unreadable: build the tables
        pass
    parser = Lark(grammar, postlex=_ParenNewlines(), **options)
    tables = io.BytesIO()
    parser.save(tables)
    with contextlib.suppress(OSError, FsurfError):  # a read-only cache folder costs the next process the build
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, tables.getvalue(), sync=False)
    return parser
