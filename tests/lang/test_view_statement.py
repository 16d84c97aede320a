"""The `view` statement: fit, evals and shaded, and its errors."""

import pytest

from fsurf.errors import FsurfError
from fsurf.lang.parse import parse
from fsurf.lang.statements import Setting


@pytest.mark.parametrize("word", ["fit", "evals", "shaded"])
def test_view_is_a_setting(word):
    (statement,) = parse(f"view {word}")[0]
    assert statement == Setting("view", word, 1, 1)


@pytest.mark.parametrize(
    "text, message",
    [("view fitt", "unknown view 'fitt' — did you mean 'fit'?"), ("view", "view shaded | evals | fit")],
)
def test_view_errors(text, message):
    with pytest.raises(FsurfError, match=message):
        parse(text)


def test_view_is_a_keyword_only_at_the_start_of_a_statement():
    (equation,) = parse("views := 2; x^2 + y^2 + z^2 = views")[0][1:]
    assert "views" in equation.text
