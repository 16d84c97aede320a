"""User errors → one clear sentence, located in the text where there is one.

Every mistake a user can make (bad syntax, an unknown name, an unreadable
file, an impossible setting) raises `FsurfError`. The CLI prints `str(err)`
and exits with status 2; the REPL prints it and carries on. Nothing else in
fsurf is meant to reach a user as a traceback.
"""

from __future__ import annotations


class FsurfError(Exception):
    """A user error: a message, and optionally where in the text it is.

    `line` and `column` are 1-based. When `text` is given as well, `str()`
    shows the offending line with a caret under the column.
    """

    def __init__(
        self,
        message: str,
        *,
        text: str | None = None,
        line: int | None = None,
        column: int | None = None,
        source: str | None = None,
    ):
        super().__init__(message)
        self.message = message
        self.text = text
        self.line = line
        self.column = column
        self.source = source

    def located(self, text: str, source: str | None = None) -> FsurfError:
        """The same error with the text it points into (kept if already set)."""
        if self.text is None:
            self.text = text
        if self.source is None:
            self.source = source
        return self

    def __str__(self) -> str:
        where = ""
        if self.line is not None:
            where = f"line {self.line}, column {self.column}: "
            if self.source and self.source != "<input>":
                where = f"{self.source}: {where}"
        elif self.source and self.source != "<input>":
            where = f"{self.source}: "
        out = f"error: {where}{self.message}"
        if self.text is not None and self.line is not None:
            lines = self.text.split("\n")  # lines as the parser counts them (splitlines also splits at \f, \v, ...)
            if 1 <= self.line <= len(lines):
                src = "".join(c if c.isprintable() else "?" for c in lines[self.line - 1].rstrip("\r").expandtabs(1))
                col = max(1, self.column or 1)
                out += f"\n  {src}\n  {' ' * (col - 1)}^"
        return out
