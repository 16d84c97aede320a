"""Text → statements without sympy when the same meaning was parsed before: the meaning cache.

A text's statements, less their sympy expressions, are kept in the cache
folder under a key made from what the text means: lark's tree in a normal
form (rule names, tokens' types and values; no positions, whitespace or
comments), the definitions the text starts from, the data files its
fourier() terms read (resolved path, size and time) and the sources of
fsurf that give a text its meaning. A text met before is read back from its
record: settings, saves, meshes, animations and parameter values as they
were, positions and equation text from the tree. An expression (an
equation's F, a definition's value, the Env's named expressions) is built
only when something reads it, by parsing the text in full then
(fsurf.lang.parse, with sympy): a cached render never asks.

Each equation also gets a `meaning`: a key of its tree and of the
definitions it can see (a parameter by its name alone: its value is read at
render time) and, for one with fourier() terms, of its data files, which
names its render plan (fsurf.render). A text met for the
first time is parsed in full and its record written, atomically; a damaged
or mismatched record is parsed afresh, never trusted.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import re
from pathlib import Path

from lark import Token, Tree, UnexpectedInput

from fsurf.atomic import atomic_write
from fsurf.errors import FsurfError
from fsurf.jitcache import cache_file
from fsurf.lang.grammar import _grammar_path, _parser
from fsurf.lang.statements import Animate, Definition, Env, Equation, Mesh, Save, Setting, Sweep
from fsurf.version import __version__

FORMAT = 1  # of the records: a new format never reads an old record
# what gives a text its meaning: fsurf's parser, its words, the statements and the symbols they are built of
MEANING_SOURCES = ("lang/parse.py", "lang/words.py", "lang/statements.py", "lang/meaning.py", "symbols.py")
# plain polynomial text longer than this skips the cache: fsurf.lang.plain reads it without lark
# (10,000 terms: 0.3 s), where lark's tree alone, needed for a key, takes seconds
LONG_PLAIN = 4000
# so does a shorter plain polynomial of numbers with more monomials than fsurf.lang.plain.TABLE_TERMS: its kernels
# read a table (fsurf.kernels.monomials), so it gets no render plan, and its key would cost lark's tree for nothing
# (0.2-0.4 s of a 200-term polynomial's first image). Only a text that could be one is offered to the scanner
# (which needs sympy, and a text with a plan renders without it): written with numbers, x, y, z and operators
# alone, longer than PLAIN_TABLE_CHARS (the least such a text can have) and with a sign between every two terms.
PLAIN_TABLE_CHARS = 80
TABLE_TERMS = 24  # fsurf.lang.plain.TABLE_TERMS (tests/lang/test_long_input.py checks they agree)
_NUMERIC_POLYNOMIAL = re.compile(r"[0-9xyzeE.+\-*/^=\s]+")
_STATEMENTS = frozenset({"equation", "definition", "save", "mesh", "animate"})  # the tree's others are settings


def parse(text: str, env: Env | None = None, source: str = "<input>"):
    """fsurf.lang.parse.parse's (statements, new Env), from the meaning cache when the text was parsed before.

    The statements and Env are the parser's, and equal to them; only their
    sympy parts wait until they are read. Errors are the parser's (a text
    that fails is never recorded).
    """
    env = Env() if env is None else env
    if len(text) > LONG_PLAIN or _may_be_a_table(text):
        from fsurf.lang import plain  # (sympy: it builds the equation)

        scanned = plain.equation(text, env)
        if scanned is not None and (len(text) > LONG_PLAIN or plain.is_table(scanned[0])):
            return _full(text, env, source)  # a long plain polynomial: its scanner beats lark's tree (no plan)
    start = env_key(env)
    try:
        tree = _parser().parse(text)
    except UnexpectedInput:
        return _full(text, env, source)  # the parser says what is wrong
    files = data_files(tree)
    key = None if start is None else text_key(tree, start, files)
    if key is None:  # definitions with no key (built elsewhere), or a data file that is not there
        return _full(text, env, source, tree)
    parsed = _Parsed(text, env, source, tree, files)
    record = _read(key)
    if record is not None:
        try:
            return _replay(record, parsed, key)
        except (KeyError, TypeError, ValueError, IndexError):
            pass  # a record that does not fit this tree: parse afresh
    statements, new_env = parsed.get()
    record = _record_of(statements, new_env)
    _write(key, record)
    return _replay(record, parsed, key)


def _may_be_a_table(text: str) -> bool:
    """Whether `text` may be a plain polynomial of numbers with a table's worth of monomials (cheap, no sympy)."""
    return (
        len(text) > PLAIN_TABLE_CHARS
        and text.count("+") + text.count("-") >= TABLE_TERMS
        and _NUMERIC_POLYNOMIAL.fullmatch(text) is not None
    )


def _full(text, env, source, tree=None, folder=None):
    from fsurf.lang.parse import parse as full_parse

    return full_parse(text, env, source, tree=tree, folder=folder)


# --- keys -------------------------------------------------------------------------------------


@functools.cache
def sources_digest() -> str:
    """A hash of what gives text its meaning: fsurf's version, the grammar and the parser's sources (once a process)."""
    here = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(f"{__version__} {FORMAT}".encode())
    digest.update(_grammar_path().read_bytes())
    for name in MEANING_SOURCES:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:20]


def _hash(*parts: str) -> str:
    digest = hashlib.sha256()
    for part in parts:
        digest.update(f"{len(part)}:".encode())
        digest.update(part.encode())
    return digest.hexdigest()[:32]


def normal_form(tree) -> str:
    """A tree as text: rule names and tokens' types and values, nothing of where they stood. No recursion."""
    parts, stack = [], [tree]
    while stack:
        node = stack.pop()
        if node is None:
            parts.append(")")
        elif isinstance(node, Token):
            parts.append(f" {node.type}{len(node.value)}:{node.value}")
        else:
            parts.append(f"({node.data}")
            stack.append(None)
            stack.extend(reversed(node.children))
    return "".join(parts)


def fourier_files(text: str, source: str = "<input>") -> list[tuple[str, int, int]]:
    """The data files a text's fourier() terms name, as written, with their line and column; nothing is read.

    `parse` opens each file as it reaches it; a caller that must vet the names
    first (fsurf view serves one folder only) asks here, without sympy. Syntax
    errors raise as `parse` raises them.
    """
    try:
        tree = _parser().parse(text)
    except UnexpectedInput:
        from fsurf.lang.parse import parse as full  # it says what is wrong, caret and all

        full(text, source=source)
        raise  # (the full parser found no error: not expected)
    files = []
    for node in tree.iter_subtrees_topdown():
        if node.data == "fourier":
            token = next(c for c in node.children if isinstance(c, Token) and c.type in ("STRING", "PATH"))
            files.append((str(token)[1:-1] if token.type == "STRING" else str(token), token.line, token.column))
    return files


def data_files(tree) -> list | None:
    """Each fourier() term's file as (resolved path, size, modification time), in order; None when one is missing."""
    files = []
    for node in tree.iter_subtrees_topdown():
        if node.data == "fourier":
            token = next(c for c in node.children if isinstance(c, Token) and c.type in ("STRING", "PATH"))
            path = str(token)[1:-1] if token.type == "STRING" else str(token)
            resolved = os.path.abspath(os.path.expanduser(path))
            try:
                status = os.stat(resolved)
            except OSError:
                return None
            files.append([resolved, status.st_size, status.st_mtime_ns])
    return files


def text_key(tree, start: str, files: list | None) -> str | None:
    """The key of a text's record: its tree, the definitions it starts from (`start`, env_key), its data files
    (`data_files` of the tree; None, for a file that is not there: no key)."""
    if files is None:
        return None
    return _hash("text", sources_digest(), start, normal_form(tree), json.dumps(files))


def env_key(env: Env) -> str | None:
    """What an Env means to a text parsed after it: its parameters' values and ranges, and where its named
    expressions and functions came from (None for those built by the parser outside this cache, as the REPL's)."""
    if isinstance(env, _LazyEnv):
        origin = env.origin
    elif env.expressions or env.functions:
        return None
    else:
        origin = ""
    parameters = sorted((name, repr(float(value))) for name, value in env.parameters.items())
    ranges = sorted((name, repr(tuple(map(float, span)))) for name, span in env.ranges.items())
    return _hash("env", origin, json.dumps(parameters), json.dumps(ranges))


def _kernel_key(env: Env) -> str:
    """What an Env means to an equation's code: the names of its parameters (their values are read at render
    time) and where its named expressions and functions came from. Only for envs env_key has a key for."""
    origin = env.kernel_origin if isinstance(env, _LazyEnv) else ""
    return _hash("kernel env", origin, json.dumps(sorted(env.parameters)))


# --- records ----------------------------------------------------------------------------------


def _path(key: str) -> Path:
    return cache_file("meaning", key, ".json")


def _read(key: str) -> dict | None:
    try:
        record = json.loads(_path(key).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        return None
    return record


def _write(key: str, record: dict) -> None:
    path = _path(key)
    with contextlib.suppress(OSError, FsurfError):  # a read-only cache folder costs the next process a parse
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(record), sync=False)


def _record_of(statements, env: Env) -> dict:
    """What the parser made, less its sympy expressions: what `_replay` rebuilds the statements from."""
    from fsurf.fourier.spec import Fourier

    facts = []
    for s in statements:
        if isinstance(s, Equation):
            facts.append({"type": "equation", "parameters": list(s.parameters), "fourier": bool(s.expr.has(Fourier))})
        elif isinstance(s, Definition):
            value = float(s.value) if s.kind == "parameter" else None
            span = None if s.range is None else list(s.range)
            facts.append({"type": "definition", "name": s.name, "kind": s.kind, "value": value, "range": span})
        elif isinstance(s, Setting):
            facts.append({"type": "setting", "name": str(s.name), "value": s.value})
        elif isinstance(s, Save):
            facts.append({"type": "save", "path": s.path})
        elif isinstance(s, Mesh):
            facts.append({"type": "mesh", "path": s.path, "resolution": s.resolution})
        elif isinstance(s, Animate):
            sweeps = [[w.name, w.start, w.end, w.ease] for w in s.sweeps]
            facts.append({"type": "animate", "sweeps": sweeps, "frames": s.frames, "fps": s.fps})
        else:
            raise TypeError(f"not a statement: {s!r}")
    names = {"expressions": sorted(env.expressions), "functions": sorted(env.functions)}
    ranges = {n: list(r) for n, r in env.ranges.items()}
    return {"format": FORMAT, "statements": facts, "env": {"parameters": env.parameters, "ranges": ranges, **names}}


def _tuples(value):
    """JSON's lists back to the tuples the parser made (its settings hold no lists)."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    return value


def _position(at) -> tuple[int, int]:
    token = _edge_token(at, 0)
    return token.line, token.column


def _edge_token(at, end: int) -> Token:
    while not isinstance(at, Token):
        at = at.children[end]
    return at


def _replay(record: dict, parsed: _Parsed, key: str):
    """The statements and Env of `record`, read against the tree (positions, equation text); sympy parts lazy."""
    tree, text = parsed.tree, parsed.text
    facts = record["statements"]
    if len(facts) != len(tree.children):
        raise ValueError("the record has another number of statements")
    kernel_chain = [_kernel_key(parsed.env)]  # what the equations' code depends on, statement by statement
    statements = []
    for index, (node, fact) in enumerate(zip(tree.children, facts, strict=True)):
        kind = fact["type"]
        if kind != (node.data if node.data in _STATEMENTS else "setting"):
            raise ValueError("the record's statement is of another kind")
        line, column = _position(node)
        if kind == "equation":
            start, end = _edge_token(node, 0).start_pos, _edge_token(node, -1).end_pos
            meaning = _equation_meaning(node, fact, kernel_chain, parsed)
            statements.append(
                _LazyEquation.made(parsed, index, text[start:end].strip(), line, column, fact["parameters"], meaning)
            )
        elif kind == "definition":
            name, what = fact["name"], fact["kind"]
            kernel_chain.append(f"parameter {name}" if what == "parameter" else normal_form(node))
            span = None if fact["range"] is None else tuple(map(float, fact["range"]))
            if what == "parameter":
                statements.append(Definition(name, what, float(fact["value"]), line, column, range=span))
            else:
                statements.append(_LazyDefinition.made(parsed, index, name, what, line, column))
        elif kind == "setting":
            if fact["name"] != node.data:
                raise ValueError("the record's setting is another")
            statements.append(Setting(str(node.data), _tuples(fact["value"]), line, column))
        elif kind == "save":
            statements.append(Save(fact["path"], line, column))
        elif kind == "mesh":
            statements.append(Mesh(fact["path"], fact["resolution"], line, column))
        else:
            nodes = [c for c in node.children if isinstance(c, Tree) and c.data == "animate_sweep"]
            sweeps = tuple(
                Sweep(name, float(lo), float(hi), ease, *_position(at))
                for (name, lo, hi, ease), at in zip(fact["sweeps"], nodes, strict=True)
            )
            end = _edge_token(node, -1).end_pos
            statements.append(Animate(sweeps, int(fact["frames"]), float(fact["fps"]), line, column, end))
    facts_env = record["env"]
    parameters = {n: float(v) for n, v in facts_env["parameters"].items()}
    ranges = {n: tuple(map(float, r)) for n, r in facts_env["ranges"].items()}
    if not facts_env["expressions"] and not facts_env["functions"]:
        return statements, Env(parameters, {}, {}, ranges)
    names = (tuple(facts_env["expressions"]), tuple(facts_env["functions"]))
    return statements, _LazyEnv.made(parsed, parameters, ranges, names, key, _hash("kernel chain", *kernel_chain))


DATA_MEANING = "data "  # starts the meaning of an equation that reads data files: its plan depends on the bounds too


def _equation_meaning(node, fact: dict, kernel_chain: list, parsed) -> str | None:
    """The key of an equation's render plan: its tree and the definitions it sees; None where there is none.

    An equation with fourier() terms means its data too: the files this text
    names, as they are now (path, size, time). Terms it reaches through
    definitions from before this text (their files not named here) get no key.
    """
    if not fact["fourier"]:
        return _hash("equation", *kernel_chain, normal_form(node))
    env = parsed.env
    if isinstance(env, _LazyEnv) or env.expressions or env.functions:
        return None
    if not parsed.files:
        return None
    return DATA_MEANING + _hash("equation", *kernel_chain, normal_form(node), json.dumps(parsed.files))


# --- what waits for sympy -----------------------------------------------------------------------


class _Parsed:
    """A text parsed in full (fsurf.lang.parse, with sympy) the first time something asks for an expression.

    Relative data file names lead where they led when the text was read, not to
    the current folder of that later time (a Dask worker reads a shipped scene
    in its own folder, then goes back).
    """

    def __init__(self, text: str, env: Env, source: str, tree, files: list):
        self.text, self.env, self.source, self.tree = text, env, source, tree
        self.files = files  # its data files as the record's key saw them (data_files)
        self.folder = os.getcwd()
        self._result = None

    def get(self):
        if self._result is None:
            self._result = _full(self.text, self.env, self.source, self.tree, self.folder)
        return self._result


def _made(cls, **values):
    made = object.__new__(cls)
    for name, value in values.items():
        object.__setattr__(made, name, value)
    return made


class _LazyEquation(Equation):
    """An Equation whose F is built when first read; its text, position, parameters and meaning are known before."""

    @classmethod
    def made(cls, parsed, index, text, line, column, parameters, meaning):
        known = dict(_parsed=parsed, _index=index, _names=tuple(parameters), meaning=meaning)
        return _made(cls, text=text, line=line, column=column, **known)

    def __getattr__(self, name):  # only for attributes not set: F, until it is built
        if name != "expr":
            raise AttributeError(name)
        expr = self._parsed.get()[0][self._index].expr
        object.__setattr__(self, "expr", expr)
        return expr

    @property
    def parameters(self) -> tuple[str, ...]:
        return self._names

    def __eq__(self, other):
        if not isinstance(other, Equation):
            return NotImplemented
        return (self.expr, self.text, self.line, self.column) == (other.expr, other.text, other.line, other.column)

    __hash__ = Equation.__hash__


class _LazyDefinition(Definition):
    """A named expression's or function's Definition, whose value is built when first read."""

    @classmethod
    def made(cls, parsed, index, name, kind, line, column):
        return _made(cls, name=name, kind=kind, line=line, column=column, range=None, _parsed=parsed, _index=index)

    def __getattr__(self, name):
        if name != "value":
            raise AttributeError(name)
        value = self._parsed.get()[0][self._index].value
        object.__setattr__(self, "value", value)
        return value

    def __eq__(self, other):
        if not isinstance(other, Definition):
            return NotImplemented
        mine = (self.name, self.kind, self.value, self.line, self.column, self.range)
        return mine == (other.name, other.kind, other.value, other.line, other.column, other.range)

    __hash__ = Definition.__hash__


class _LazyEnv(Env):
    """An Env whose named expressions and functions are built when first read; its parameters are plain.

    `origin` is the key of the text that defined them (what env_key says of
    them) and `kernel_origin` what their code depends on. A parameter set on
    it keeps it lazy; anything else builds it first.
    """

    @classmethod
    def made(cls, parsed, parameters, ranges, names, origin, kernel_origin):
        return _made(
            cls, parameters=parameters, ranges=ranges, _names=names, _parsed=parsed, origin=origin,
            kernel_origin=kernel_origin,
        )  # fmt: skip

    def __getattr__(self, name):
        if name not in ("expressions", "functions"):
            raise AttributeError(name)
        built = self._parsed.get()[1]
        object.__setattr__(self, "expressions", built.expressions)
        object.__setattr__(self, "functions", built.functions)
        return getattr(self, name)

    def names(self) -> list[str]:
        return sorted({*self.parameters, *self._names[0], *self._names[1]})

    def _define(self, name, kind, value, range=None):  # noqa: A002
        if kind != "parameter" or name in self._names[0] or name in self._names[1]:
            return Env._define(self, name, kind, value, range)
        parameters = {**self.parameters, name: value}
        ranges = {n: r for n, r in self.ranges.items() if n != name}
        if range is not None:
            ranges[name] = (float(range[0]), float(range[1]))
        return _LazyEnv.made(self._parsed, parameters, ranges, self._names, self.origin, self.kernel_origin)

    def __eq__(self, other):
        if not isinstance(other, Env):
            return NotImplemented
        return (self.parameters, self.expressions, self.functions, self.ranges) == (
            other.parameters, other.expressions, other.functions, other.ranges,
        )  # fmt: skip

    __hash__ = Env.__hash__
