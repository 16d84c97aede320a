"""Text as people paste it: mathematics in Unicode read as typed where it means one thing, the rest answered
with the ASCII to type; byte-order marks and Unicode spaces are spaces; script files are UTF-8 or a clear error.
"""

import re
from pathlib import Path

import pytest
import sympy

from fsurf.errors import FsurfError
from fsurf.lang.parse import parse
from fsurf.lang.scripts import decode_script, read_script
from fsurf.symbols import X, Y, Z

ROOT = Path(__file__).resolve().parents[2]

ACCEPTED = {
    "x² + y² + z² = 1": X**2 + Y**2 + Z**2 - 1,
    "x³ − y = 0": X**3 - Y,
    "2x²y³ = 1": 2 * X**2 * Y**3 - 1,
    "x⁻¹ = y": 1 / X - Y,
    "x¹² = 1": X**12 - 1,
    "(x + 1)² = y": (X + 1) ** 2 - Y,
    "x × y = 1": X * Y - 1,
    "x · y ⋅ z = 1": X * Y * Z - 1,
    "x ÷ 2 = y": X / 2 - Y,
    "2π x = y": 2 * sympy.pi * X - Y,
    "sin(πx) = y": sympy.sin(sympy.pi * X) - Y,
    "−x = y": -X - Y,
    "\ufeffx = 1": X - 1,  # a byte-order mark, as an editor saves it
    "x\u00a0+\u2009y\u202f= 1": X + Y - 1,  # no-break, thin and narrow no-break spaces from a web page
}


@pytest.mark.parametrize("text", ACCEPTED)
def test_pasted_mathematics_is_read_as_typed(text):
    (equation,), _ = parse(text)
    assert equation.expr == ACCEPTED[text]


def test_a_unicode_minus_works_in_an_ease_too():
    statements, _ = parse("a := 1; x = a; animate a from 0 to 1 ease in−out, frames 2")
    assert statements[-1].sweeps[0].ease == "in-out"


ANSWERED = {
    "sqrt(x) = √y": ("'√': √ is written sqrt(...)", 11),
    "x – y = 1": ("'–': a dash: type - for minus", 3),
    "x — y = 1": ("type - for minus", 3),
    "x ∗ y = 1": ("type * to multiply", 3),
    "x ≤ 1": ("there are no inequalities", 3),
    "α x = y": ("write alpha", 1),
    "x₂ = y": ("subscript two", 2),
    "x = ½": ("type 1/2", 5),
    "x\u200b + y = 1": ("invisible character U+200B (zero width space)", 2),
    "x\x0b + y = 1": ("invisible character U+000B", 2),
    "save “out.png”": ("type plain quotes", 6),
}


@pytest.mark.parametrize("text", ANSWERED)
def test_other_pasted_characters_say_what_to_type(text):
    message, column = ANSWERED[text]
    with pytest.raises(FsurfError) as err:
        parse(text)
    assert message in err.value.message, err.value.message
    assert err.value.column == column
    shown = str(err.value).split("\n")
    assert len(shown) == 3 and all(c.isprintable() for c in shown[1])  # an invisible character is shown as '?'


def test_the_readme_examples_parse_as_written():
    """The README writes sqrt(1 − x² − y²) = z and the like in its prose: each parses."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    spans = [s for s in re.findall(r"`([^`\n]+)`", readme) if re.search(r"[²³−×·π]", s) and "=" in s]
    assert "sqrt(1 − x² − y²) = z" in spans and len(spans) >= 3
    for span in spans:
        parse(span)


def test_error_lines_are_the_lines_the_parser_counts():
    """A form feed or vertical tab is not a line break in fsurf, so the caret stays under the fault."""
    with pytest.raises(FsurfError) as err:
        parse("x\f+ y = 1\nsinn(z) = 1")
    assert err.value.line == 2 and str(err.value).split("\n")[1] == "  sinn(z) = 1"


# ---- script files ------------------------------------------------------------------------


def test_a_script_with_a_byte_order_mark_reads_as_utf8(tmp_path):
    path = tmp_path / "bom.fsurf"
    path.write_bytes(b"\xef\xbb\xbfsize 8x8\nx^2 + y^2 + z^2 = 1  # \xc2\xb0 UTF-8\n")
    text = read_script(path)
    assert text.startswith("size 8x8")
    statements, _ = parse(text)
    assert len(statements) == 2


def test_a_latin1_script_is_one_sentence_with_where(tmp_path):
    path = tmp_path / "latin1.fsurf"
    path.write_bytes("size 8x8\nx = 1  # 90° turn\n".encode("latin-1"))
    with pytest.raises(FsurfError) as err:
        read_script(path)
    message = str(err.value)
    assert "is not UTF-8 text: byte 0xb0 ('°' in Windows-1252 or Latin-1) at line 2, column 12" in message
    assert "save the file as UTF-8" in message and "\n" not in message


@pytest.mark.parametrize(
    "data, what",
    [
        (b"\x93NUMPY\x01\x00v\x00{'descr': '<f8'}", "a NumPy .npy data file"),
        (b"PK\x03\x04rest", "a zip archive"),
        (b"\x89PNG\r\n\x1a\n", "a PNG image"),
        ("x = 1\n".encode("utf-16"), "UTF-16 text: save it as UTF-8"),
        (b"x = 1\x00\x00\x01", "binary data"),
    ],
    ids=["npy", "npz", "png", "utf-16", "binary"],
)
def test_a_file_that_is_not_a_script_says_what_it_is(data, what):
    with pytest.raises(FsurfError) as err:
        decode_script(data, "data.bin")
    assert f"'data.bin' is not a script: it is {what}" in str(err.value) or what in str(err.value)


def test_a_missing_script_or_a_folder(tmp_path):
    with pytest.raises(FsurfError, match="no such file"):
        read_script(tmp_path / "nope.fsurf")
    with pytest.raises(FsurfError, match="it is a folder"):
        read_script(tmp_path)
