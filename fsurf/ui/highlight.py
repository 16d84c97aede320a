"""fsurf text → Pygments tokens: syntax colours for the REPL (and anything Pygments serves).

Kept beside the grammar (`grammar/fsurf.lark`) and built from the language's
own tables (fsurf.lang.words: `BUILTIN_FUNCTIONS`, `KEYWORDS`, `CONSTANTS`,
`METHODS`, `VIEWS`, `SETTINGS_KEYS`), so a function or keyword added to the language is coloured
without touching this file. Like the grammar, it treats a keyword as a
keyword only at the start of a statement (`size 64` is a setting, `sizes`
and `x = size` are names; `in` is one only after a definition's `:=`), and a
line that starts with ':' as a REPL command.
A highlighter never fails: text the grammar would reject is still coloured.
"""

from __future__ import annotations

from pygments.lexer import RegexLexer, bygroups, include, words
from pygments.token import Comment, Keyword, Name, Number, Operator, Punctuation, String, Text, Whitespace

from fsurf.lang.words import (
    ANIMATE_WORDS,
    BUILTIN_FUNCTIONS,
    CAMERA_SWEEPS,
    CONSTANTS,
    COORDINATES,
    EASES,
    FOURIER,
    KEYWORDS,
    METHODS,
    ORBIT_KEYS,
    RANGE_WORD,
    SETTINGS_KEYS,
    VIEWS,
)

_SETTING_WORDS = tuple(k for k in KEYWORDS if k != "none")  # `none` only follows `bounds`
_START = r"(^|;)([ \t]*)"  # the start of a statement
_NAME = r"[A-Za-z_][A-Za-z0-9_]*"


class FsurfLexer(RegexLexer):
    """Pygments lexer for fsurf scripts and REPL input."""

    name = "fsurf"
    aliases = ["fsurf"]
    filenames = ["*.fsurf"]

    tokens = {
        "root": [
            (r"#.*?$", Comment.Single),
            (r"^([ \t]*)(:[A-Za-z_]*)(.*?)$", bygroups(Whitespace, Keyword.Pseudo, String)),  # :command args
            (r"\\[ \t]*$", String.Escape),  # a trailing backslash continues the line
            (r'"[^"\n]*"?|\'[^\'\n]*\'?', String),
            # settings whose value is not an expression
            (_START + r"(size)([ \t]+)([^;#\n]*)", bygroups(Punctuation, Whitespace, Keyword, Whitespace, Number)),
            (_START + r"(save)([ \t]+)([^;#\n\"']+)", bygroups(Punctuation, Whitespace, Keyword, Whitespace, String)),
            (
                words(METHODS, prefix=_START + r"(method)([ \t]+)", suffix=r"\b"),
                bygroups(Punctuation, Whitespace, Keyword, Whitespace, Name.Constant),
            ),
            (
                words(VIEWS, prefix=_START + r"(view)([ \t]+)", suffix=r"\b"),
                bygroups(Punctuation, Whitespace, Keyword, Whitespace, Name.Constant),
            ),
            (_START + r"(bounds)([ \t]+)(none)\b", bygroups(Punctuation, Whitespace, Keyword, Whitespace, Keyword)),
            (_START + r"(animate)\b", bygroups(Punctuation, Whitespace, Keyword), "animate"),
            (words(_SETTING_WORDS, prefix=_START, suffix=r"\b"), bygroups(Punctuation, Whitespace, Keyword)),
            # definitions: the name before ':='
            (_NAME + r"(?=[ \t]*\([^()]*\)[ \t]*:=)", Name.Function),
            (_NAME + r"(?=[ \t]*:=)", Name.Variable),
            # numbers before names, so the e of 1e-3 is not the constant e
            (r"(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?", Number),
            (words((*BUILTIN_FUNCTIONS, FOURIER), suffix=r"\b"), Name.Builtin),
            (words(CONSTANTS, suffix=r"\b"), Name.Constant),
            (words(COORDINATES, suffix=r"\b"), Name.Variable.Magic),
            (words(SETTINGS_KEYS + ORBIT_KEYS, suffix=r"(?=[ \t]*=(?!=))"), Name.Attribute),
            (_NAME, Name),
            (r":=", Operator, "definition"),
            (r"\*\*|[-+*/^=]", Operator),
            (r"[(),:;]", Punctuation),
            (r"\s+", Whitespace),
            (r".", Text),  # anything else: shown as typed, never an error
        ],
        # after a definition's ':=' (to the statement's end): `in` starts a parameter's range
        "definition": [
            (r"(?=[;\n])", Punctuation, "#pop"),
            (r":=", Operator),
            (words((RANGE_WORD,), suffix=r"\b"), Keyword),
            include("root"),
        ],
        # inside an animate statement (to its end): its own words are keywords too
        "animate": [
            (r"(?=[;\n])", Punctuation, "#pop"),
            (words(EASES, prefix=r"(ease)([ \t]+)", suffix=r"\b"), bygroups(Keyword, Whitespace, Keyword)),
            (words(ANIMATE_WORDS, suffix=r"\b"), Keyword),
            (words(CAMERA_SWEEPS, suffix=r"\b"), Name.Attribute),
            include("root"),
        ],
    }
