"""typed lines → renders shown in the terminal: the interactive fsurf shell's prompt_toolkit front end.

`run` is the thin prompt_toolkit layer around a `Session` (fsurf.ui.session):
highlighting (fsurf.ui.highlight), completion, history across sessions,
auto-suggestion, multi-line input, a bottom toolbar. prompt_toolkit and
Pygments are imported only here, and only when the REPL starts.
"""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path

from fsurf.lang.statements import Env
from fsurf.lang.words import (
    ANIMATE_WORDS,
    BUILTIN_FUNCTIONS,
    CAMERA_SWEEPS,
    CONSTANTS,
    EASES,
    FOURIER,
    KEYWORDS,
    METHODS,
    ORBIT_KEYS,
    SETTINGS_KEYS,
    VIEWS,
)
from fsurf.ui.session import COMMANDS, EXAMPLE, Session, strip_comments
from fsurf.ui.terminal import IMAGE_MODES, Screen
from fsurf.version import __version__

PROMPT = "fsurf> "
CONTINUATION = "   ... "


# ---- input: completeness and completion ----------------------------------------------


def is_complete(text: str) -> bool:
    """Whether Enter should run `text`: no '(' left open and no trailing '\\' (commands always)."""
    if text.lstrip().startswith(":"):
        return True
    code = re.sub(r"\"[^\"\n]*\"?|'[^'\n]*'?", '""', strip_comments(text))
    if code.rstrip(" \t").endswith("\\"):
        return False
    depth = 0
    for char in code:
        if char == "(":
            depth += 1
        elif char == ")":
            depth = max(0, depth - 1)
    return depth == 0


_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*$")
_PATH_STATEMENT = re.compile(r"(?:^|;)\s*save\s+[\"']?([^\"';]*)$")
_FOURIER_FILE = re.compile(r"\bfourier\(\s*[\"']?([^\"',;()\s]*)$")  # the file a fourier( term names


def completions(session: Session, text: str, requested: bool = False) -> list[tuple[str, int, str]]:
    """(word, start offset from the cursor, description) for the text before the cursor.

    Offers :commands, function names, defined names, constants, keywords at
    the start of a statement, methods after `method`, keys after `set` and
    `orbit`. Without Tab (`requested`), a single letter offers nothing, so
    typing `x y z` stays quiet.
    """
    stripped = text.lstrip()
    if stripped.startswith(":") and " " not in stripped:
        typed = stripped[1:]
        names = [(c.name, c.help) for c in COMMANDS]
        return [(":" + n, -len(stripped), h) for n, h in names if n.startswith(typed)]
    if stripped.startswith(":"):
        name, _, arg = stripped[1:].partition(" ")
        options = {"preview": ("on", "off"), "image": IMAGE_MODES, "output": ("off",)}.get(name, ())
        arg = arg.lstrip()
        return [(o, -len(arg), "") for o in options if o.startswith(arg) and o != arg]
    match = _WORD.search(text)
    word = match[0] if match else ""
    before = text[: len(text) - len(word)]
    head = re.split(r"[;\n]", before)[-1].lstrip()  # the statement so far, up to the word
    assignments = re.match(r"(set|orbit)\s+(.*)$", head)
    candidates: list[tuple[str, str]] = []
    if re.fullmatch(r"method\s+", head):
        candidates += [(m, "marcher") for m in METHODS]
    elif re.fullmatch(r"view\s+", head):
        candidates += [(v, "view") for v in VIEWS]
    elif re.match(r"animate\b.*\bease\s+$", head):
        candidates += [(e, "ease") for e in EASES]
    elif assignments and "=" not in assignments[2].split(",")[-1]:
        keys = SETTINGS_KEYS if assignments[1] == "set" else ORBIT_KEYS
        candidates += [(k + "=", assignments[1]) for k in keys]
    elif len(word) < (1 if requested else 2):
        return []
    else:
        if not head:
            candidates += [(k, "keyword") for k in KEYWORDS if k not in ("none", "lookat")]
        if re.match(r"animate\b", head):  # what it sweeps, and its words
            candidates += [(c, "camera") for c in CAMERA_SWEEPS]
            candidates += [(w, "animate") for w in ANIMATE_WORDS]
        candidates += [(n, _describe_name(session.env, n)) for n in session.env.names()]
        candidates += [(f, _arity(f)) for f in BUILTIN_FUNCTIONS]
        candidates.append((FOURIER, "sampled data: fourier(file.npy, terms=…, box=…)"))
        candidates += [(c, "constant") for c in CONSTANTS]
        if re.fullmatch(r"bounds\s+", head):
            candidates.append(("none", "unbounded"))
    seen, out = set(), []
    for name, meta in candidates:
        if name.startswith(word) and name != word and name not in seen:
            seen.add(name)
            out.append((name, -len(word), meta))
    return out


def _describe_name(env: Env, name: str) -> str:
    if name in env.parameters:
        return f"= {env.parameters[name]:g}"
    if name in env.functions:
        return f"{name}({', '.join(env.functions[name][0])})"
    return "expression"


def _arity(name: str) -> str:
    lo, hi = BUILTIN_FUNCTIONS[name]
    if hi is None:
        return "function, any arguments"
    return "function" if lo == hi == 1 else f"function, {lo} arguments"


# ---- the prompt_toolkit front end --------------------------------------------------


def history_path() -> Path:
    """$FSURF_HISTORY, else $XDG_DATA_HOME/fsurf/history, else ~/.local/share/fsurf/history."""
    explicit = os.environ.get("FSURF_HISTORY")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "fsurf" / "history"


def _history(screen: Screen):
    from prompt_toolkit.history import FileHistory, InMemoryHistory

    path = history_path()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch(exist_ok=True)
    except OSError as err:
        screen.line(f"history is not kept: cannot write '{path}': {err.strerror}", "dim")
        return InMemoryHistory()
    return FileHistory(str(path))


def _completer(session: Session):
    from prompt_toolkit.completion import Completer, Completion, PathCompleter
    from prompt_toolkit.document import Document

    paths = PathCompleter(expanduser=True)

    class FsurfCompleter(Completer):
        def get_completions(self, document, complete_event):
            text = document.text_before_cursor
            path = (
                re.match(r"\s*:(?:save|output|load)\s+[\"']?(.*)$", text)
                or _PATH_STATEMENT.search(text)
                or _FOURIER_FILE.search(text)
            )
            if path:
                sub = Document(path[1], len(path[1]))
                yield from paths.get_completions(sub, complete_event)
                return
            for word, start, meta in completions(session, text, complete_event.completion_requested):
                yield Completion(word, start_position=start, display_meta=meta)

    return FsurfCompleter()


def _key_bindings():
    from prompt_toolkit.filters import has_completions
    from prompt_toolkit.key_binding import KeyBindings

    keys = KeyBindings()

    @keys.add("tab")
    def _complete(event):
        complete(event.current_buffer)

    @keys.add("enter", filter=has_completions)
    def _take_completion(event):
        buffer = event.current_buffer
        state = buffer.complete_state
        if state and state.current_completion:
            buffer.apply_completion(state.current_completion)
        else:
            buffer.cancel_completion()
            _enter(buffer)

    @keys.add("enter", filter=~has_completions)
    def _run_or_continue(event):
        _enter(event.current_buffer)

    return keys


def complete(buffer) -> None:
    """Tab: one candidate is taken at once; several fill in what they share, then a second Tab walks the menu."""
    from prompt_toolkit.completion import CompleteEvent

    state = buffer.complete_state
    if state is not None and state.current_completion is not None:  # walking the menu already
        buffer.complete_next()
        return
    found = list(buffer.completer.get_completions(buffer.document, CompleteEvent(completion_requested=True)))
    if len(found) == 1:
        buffer.cancel_completion()
        buffer.apply_completion(found[0])
        return
    starts = {c.start_position for c in found}
    if len(starts) == 1:
        typed = buffer.document.text_before_cursor[len(buffer.document.text_before_cursor) + starts.pop() :]
        shared = os.path.commonprefix([c.text for c in found])
        if len(shared) > len(typed) and shared.startswith(typed):
            buffer.cancel_completion()
            buffer.insert_text(shared[len(typed) :])
            return
    if found:
        buffer.start_completion(select_first=False) if state is None else buffer.complete_next()


def _enter(buffer) -> None:
    if is_complete(buffer.text):
        buffer.validate_and_handle()
    else:
        buffer.insert_text("\n")


def _toolbar(session: Session):
    def toolbar():
        parts = []
        for label, value in session.status():
            parts += [("class:bottom-toolbar.key", f" {label} "), ("class:bottom-toolbar.value", f"{value} ")]
        parts.append(("class:bottom-toolbar.key", "  :help"))
        return parts

    return toolbar


def _style():
    from prompt_toolkit.styles import Style

    return Style.from_dict(
        {
            "prompt": "ansibrightcyan bold",
            "continuation": "ansibrightblack",
            "bottom-toolbar": "noreverse bg:#262626 #bcbcbc",
            "bottom-toolbar.key": "noreverse bg:#262626 #808080",
            "bottom-toolbar.value": "noreverse bg:#262626 #e4e4e4",
            "pygments.comment": "#7f848e italic",
            "pygments.keyword": "#c678dd bold",
            "pygments.keyword.pseudo": "#61afef bold",
            "pygments.name.builtin": "#61afef",
            "pygments.name.constant": "#d19a66",
            "pygments.name.function": "#98c379 bold",
            "pygments.name.variable": "#98c379 bold",
            "pygments.name.variable.magic": "#e5c07b nobold",
            "pygments.name.attribute": "#56b6c2",
            "pygments.literal.number": "#d19a66",
            "pygments.literal.string": "#98c379",
            "pygments.operator": "#56b6c2",
        }
    )


def prompt_session(session: Session, *, history=None, input=None, output=None):
    """The prompt_toolkit PromptSession that reads input for `session`."""
    from prompt_toolkit import PromptSession
    from prompt_toolkit.auto_suggest import AutoSuggestFromHistory
    from prompt_toolkit.lexers import PygmentsLexer

    from fsurf.ui.highlight import FsurfLexer

    return PromptSession(
        message=[("class:prompt", PROMPT)],
        multiline=True,
        prompt_continuation=lambda width, line, wrap: [("class:continuation", CONTINUATION.rjust(width))],
        key_bindings=_key_bindings(),
        lexer=PygmentsLexer(FsurfLexer),
        completer=_completer(session),
        complete_while_typing=True,
        auto_suggest=AutoSuggestFromHistory(),
        history=history,
        bottom_toolbar=_toolbar(session),
        style=_style(),
        include_default_pygments_style=False,
        input=input,
        output=output,
    )


def loop(session: Session, prompt) -> int:
    """Read and execute inputs until :quit or Ctrl-D; Ctrl-C at the prompt clears the line."""
    while True:
        try:
            text = prompt.prompt()
        except KeyboardInterrupt:
            continue
        except EOFError:
            break
        if not session.execute(text):
            break
    return 0


def run(script: str | None = None, *, output: str | None = None, images: str | None = None, preview=True) -> int:
    """`fsurf repl`: the interactive shell on this terminal."""
    screen = Screen.for_terminal()
    if images and images != "auto":
        screen.images = images
    session = Session(screen, output=output, preview=preview)
    screen.line(
        f"fsurf {__version__} — type an equation, e.g. {screen.styled(EXAMPLE, 'bold')}"
        f"   (:help lists commands, Ctrl-D leaves)",
    )
    if script:
        session.execute(f":load {shlex.quote(script)}")
    prompt = prompt_session(session, history=_history(screen))
    return loop(session, prompt)
