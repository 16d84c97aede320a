"""typed lines → renders shown in the terminal: the interactive fsurf shell.

Two layers. `Session` executes one input at a time — statements of the
script language or a `:command` — keeps the definitions, the scene and the
last render, and prints to a `Screen`; it knows nothing of prompt_toolkit,
so tests drive it directly. `run` is the thin prompt_toolkit front end
around it: highlighting (fsurf.highlight), completion, history across
sessions, auto-suggestion, multi-line input, a bottom toolbar.

An input either happens whole or not at all: the parser never changes the
Env it is given and a Scene is immutable, so a statement that fails (or a
render that fails) leaves everything as it was. Ctrl-C during a render
stops it between ray chunks and keeps what was typed; only the picture is
stale. Renders run in the foreground, so KeyboardInterrupt arrives where it
should; progress comes from `render_scene`'s callback. Parameters are
runtime arguments of the compiled kernel, so `a := 0.2`, a new camera or a
new size re-renders without compiling anything.

Images are drawn with the kitty or iTerm2 graphics protocols where the
environment says the terminal has one, else as ▀ half-blocks in 24-bit
colour (`image.terminal_preview`). OpenImageIO's own "term" writer was
tried and not used: in 3.2 its 24-bit mode prints the text `\\u2580` instead
of the glyph, its iTerm2 mode sends an empty image when stdout is not the
terminal it measures, it writes to C's stdout behind Python's back, and it
knows no kitty protocol.
"""

from __future__ import annotations

import base64
import dataclasses
import difflib
import os
import re
import shlex
import sys
import time
from pathlib import Path

from fsurf import __version__
from fsurf.errors import FsurfError
from fsurf.parse import (
    ANIMATE_WORDS,
    BUILTIN_FUNCTIONS,
    CAMERA_SWEEPS,
    CONSTANTS,
    EASES,
    FOURIER,
    KEYWORDS,
    METHODS,
    SETTINGS_KEYS,
    Animate,
    Definition,
    Env,
    Equation,
    Save,
    Setting,
    parse,
)
from fsurf.scene import Scene
from fsurf.symbols import COORDINATES

IMAGE_MODES = ("auto", "kitty", "iterm", "blocks", "off")
PREVIEW_DIVISOR = 4  # the quick preview is 1/4 of the size each way
PREVIEW_MIN_PIXELS = 160 * 160  # smaller renders are quick enough to skip the preview
IMAGE_HEIGHT = 2 / 3  # at most this much of the terminal's height, so the input that made it stays in view
RESERVED_ROWS = 5  # and at least these rows left for the prompt, a status line and the toolbar
KITTY_CHUNK = 4096  # base64 bytes per kitty escape sequence (the protocol's limit)
KITTY_FIRST_ID = 7411  # kitty image ids: one per image, so a preview can be deleted alone
DISPLAY_BACKGROUND = 0.02  # linear grey behind graphics-protocol images (alpha 0 elsewhere)
PROMPT = "fsurf> "
CONTINUATION = "   ... "
EXAMPLE = "sin(x) sin(y) sin(z) = -0.1"


# ---- the terminal ------------------------------------------------------------


def detect_images(environ=None) -> str:
    """The terminal's image protocol from the environment: 'kitty', 'iterm' or 'blocks'.

    $FSURF_IMAGES overrides (any of IMAGE_MODES). Inside tmux or screen the
    graphics protocols do not pass through, so those get half-blocks.
    """
    env = os.environ if environ is None else environ
    chosen = env.get("FSURF_IMAGES", "auto").strip().lower()
    if chosen in IMAGE_MODES and chosen != "auto":
        return chosen
    term, program = env.get("TERM", ""), env.get("TERM_PROGRAM", "")
    if env.get("TMUX") or term.startswith(("screen", "tmux")):
        return "blocks"
    if term == "xterm-kitty" or env.get("KITTY_WINDOW_ID") or program == "ghostty":
        return "kitty"
    if program in ("iTerm.app", "WezTerm") or env.get("LC_TERMINAL") == "iTerm2":
        return "iterm"
    return "blocks"


@dataclasses.dataclass
class Placement:
    """Where an image was drawn: how many rows up it starts, in which box of cells."""

    rows: int
    box: tuple[int, int] | None = None  # (columns, rows) for the graphics protocols
    image_id: int | None = None  # kitty's id for the image


class Screen:
    """Where a Session prints: text, errors, progress and images.

    `live` means a real terminal: colours, a progress line redrawn in place,
    and previews replaced by their full render. Otherwise (a pipe, a test's
    StringIO) output is plain text, one line after another.
    """

    def __init__(self, out=None, *, images: str = "blocks", live: bool = False, colour: bool | None = None):
        self.out = sys.stdout if out is None else out
        self.images = images
        self.live = live
        self.colour = live if colour is None else colour
        self._progress_shown = False
        self._progress_last = -1
        self._next_id = KITTY_FIRST_ID

    @classmethod
    def for_terminal(cls, out=None) -> Screen:
        out = sys.stdout if out is None else out
        live = _isatty(out) and os.environ.get("TERM") != "dumb"
        colour = live and not os.environ.get("NO_COLOR")
        return cls(out, images=detect_images() if live else "off", live=live, colour=colour)

    # text

    def write(self, text: str) -> None:
        self.out.write(text)
        self.out.flush()

    def line(self, text: str = "", style: str | None = None) -> None:
        self.write(self.styled(text, style) + "\n")

    def styled(self, text: str, style: str | None) -> str:
        codes = {"dim": "2", "error": "1;31", "bold": "1", "ok": "32", "head": "1;36"}
        if not (self.colour and style):
            return text
        return f"\x1b[{codes[style]}m{text}\x1b[0m"

    def error(self, err: FsurfError) -> None:
        text = _error_text(err)
        head, _, rest = text.partition(": ")
        first, *more = (self.styled(head + ":", "error") + " " + rest).split("\n")
        if more:  # the offending line, then the caret
            more[-1] = self.styled(more[-1], "error")
        self.line("\n".join([first, *more]))

    # progress

    def progress(self, label: str):
        """A callback for render_scene's `progress`, drawing `label` and a bar (live only)."""
        if not self.live:
            return None
        self._progress_last = -1
        self._draw_progress(label, 0.0)

        def report(fraction: float) -> None:
            self._draw_progress(label, fraction)

        return report

    def _draw_progress(self, label: str, fraction: float) -> None:
        percent = int(100 * min(max(fraction, 0.0), 1.0))
        if percent == self._progress_last:
            return
        self._progress_last = percent
        width = 24
        filled = round(width * percent / 100)
        bar = "█" * filled + "·" * (width - filled)
        self.write("\r\x1b[2K" + self.styled(f"  {label}  {bar} {percent:3d}%  (Ctrl-C stops)", "dim"))
        self._progress_shown = True

    def end_progress(self) -> None:
        if self._progress_shown:
            self.write("\r\x1b[2K")
            self._progress_shown = False

    # images

    def size(self) -> tuple[int, int, tuple[float, float] | None]:
        """(columns, rows, cell (width, height) in pixels or None) of the terminal, with fallbacks."""
        fd = _fileno(self.out)
        try:
            columns, rows = os.get_terminal_size(fd) if fd is not None else (80, 24)
        except OSError:
            columns, rows = 80, 24
        return max(columns, 8), max(rows, 8), _cell_pixels(fd)

    def box(self, width: int, height: int) -> tuple[int, int]:
        """The (columns, rows) of cells an image of width×height pixels is drawn in.

        As large as fits above the prompt; with a graphics protocol on a
        terminal that reports its cell size, no larger than the image itself.
        """
        columns, rows, cell = self.size()
        graphics = self.images in ("kitty", "iterm")
        aspect = cell[1] / cell[0] if cell and graphics else 2.0  # cell height / width (▀ halves are square)
        max_cols, max_rows = columns - 1, max(4, min(rows - RESERVED_ROWS, round(rows * IMAGE_HEIGHT)))
        scale = min(max_cols / width, max_rows * aspect / height)  # columns per pixel
        if cell and graphics:
            scale = min(scale, 1 / cell[0])
        return max(1, round(width * scale)), max(1, round(height * scale / aspect))

    def show(self, rgba, size: tuple[int, int] | None = None, replace: Placement | None = None) -> Placement | None:
        """Draw an image below the cursor, or over `replace` (a preview drawn before).

        `size` is the (width, height) the box is computed for, so a preview
        and its full render fill the same cells.
        """
        mode = self.images
        if mode == "off":
            return None
        h, w = rgba.shape[:2]
        columns, rows = self.box(*(size or (w, h)))
        text = ""
        if replace is not None and self.live:
            text += "\r\x1b[2K" + (f"\x1b[{replace.rows}A" if replace.rows else "")
            if replace.image_id is not None:
                text += f"\x1b_Ga=d,d=I,i={replace.image_id},q=2\x1b\\"
            text += "\x1b[J"
        if mode == "blocks":
            from fsurf.image import terminal_preview

            # the preview fits (columns, 2·rows) pixels into cells that are 2:1
            blocks = terminal_preview(rgba, columns, rows)
            self.write(text + blocks + "\n")
            return Placement(blocks.count("\n") + 1)
        png = _display_png(rgba)
        image_id = None
        if mode == "kitty":
            image_id, self._next_id = self._next_id, self._next_id + 1
            draw = _kitty(png, columns, rows, image_id)
        else:
            draw = _iterm(png, columns, rows)
        # reserve the rows first (scrolling if needed), then draw from their top
        text += "\n" * rows + f"\x1b[{rows}A\x1b7" + draw + f"\x1b8\x1b[{rows}B"
        self.write(text)
        return Placement(rows, (columns, rows), image_id)


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _fileno(stream) -> int | None:
    try:
        return stream.fileno()
    except (AttributeError, ValueError, OSError):
        return None


def _cell_pixels(fd: int | None) -> tuple[float, float] | None:
    """A cell's (width, height) in pixels, where the terminal reports its pixel size."""
    if fd is None:
        return None
    try:
        import fcntl
        import struct
        import termios

        rows, cols, xpix, ypix = struct.unpack("HHHH", fcntl.ioctl(fd, termios.TIOCGWINSZ, b"\0" * 8))
    except (ImportError, OSError):
        return None
    if not (rows and cols and xpix and ypix):
        return None
    return xpix / cols, ypix / rows


def _display_png(rgba) -> bytes:
    """The image over a dark grey, as PNG bytes made in memory."""
    import numpy as np

    from fsurf.image import encode

    rgba = np.nan_to_num(np.asarray(rgba, dtype=np.float32))
    alpha = np.clip(rgba[..., 3:4], 0, 1)
    opaque = np.concatenate([rgba[..., :3] + (1 - alpha) * DISPLAY_BACKGROUND, np.ones_like(alpha)], axis=2)
    return encode(opaque, ".png")


def _kitty(png: bytes, columns: int, rows: int, image_id: int) -> str:
    """The kitty graphics protocol: transmit a PNG and place it in columns×rows cells.

    Replies are off (q=2: they would arrive as typed keys), and the cursor
    stays put (C=1); the caller moves it below the image.
    """
    data = base64.standard_b64encode(png).decode("ascii")
    chunks = [data[i : i + KITTY_CHUNK] for i in range(0, len(data), KITTY_CHUNK)] or [""]
    out = []
    for i, chunk in enumerate(chunks):
        more = int(i < len(chunks) - 1)
        keys = f"a=T,f=100,q=2,C=1,i={image_id},c={columns},r={rows},m={more}" if i == 0 else f"m={more}"
        out.append(f"\x1b_G{keys};{chunk}\x1b\\")
    return "".join(out)


def _iterm(png: bytes, columns: int, rows: int) -> str:
    """The iTerm2 inline-image protocol (also WezTerm's): a PNG in columns×rows cells."""
    data = base64.standard_b64encode(png).decode("ascii")
    return f"\x1b]1337;File=inline=1;size={len(png)};width={columns};height={rows};preserveAspectRatio=1:{data}\x07"


def _error_text(err: FsurfError) -> str:
    """An error for the REPL: one sentence, then the line and a caret under the fault."""
    one_line = err.text is not None and len(err.text.splitlines()) <= 1 and err.source in (None, "<input>")
    if not (one_line and err.line is not None):
        return str(err)
    src = (err.text.splitlines() or [""])[0].expandtabs(1)
    return f"error: {err.message}\n  {src}\n  {' ' * (max(1, err.column or 1) - 1)}^"


# ---- the session --------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Command:
    """A REPL command: `:name ARGS`."""

    name: str
    args: str
    help: str
    method: str


COMMANDS = (
    Command("help", "", "this list", "_help"),
    Command("save", "FILE", "write the current image (.png, .exr with depth and normals, .tif, .jpg)", "_save"),
    Command("output", "FILE|off", "also write every render to FILE; {n} in the name numbers them", "_output"),
    Command("load", "FILE", "run the statements of a .fsurf script here", "_load"),
    Command("show", "", "the session as statements: definitions, equation, scene", "_show"),
    Command("code", "", "the generated kernel source for the current equation", "_code"),
    Command("stats", "", "evaluations per ray and timings of the last render", "_stats"),
    Command("preview", "on|off", "draw a quick 1/4-size preview before each full render", "_preview"),
    Command("image", "MODE", "how images are drawn: " + ", ".join(IMAGE_MODES[:-1]) + " or off", "_image"),
    Command("reset", "", "forget every definition and setting (history stays)", "_reset"),
    Command("quit", "", "leave (also :q, :exit, Ctrl-D)", "_quit"),
)
_ALIASES = {"q": "quit", "exit": "quit", "h": "help", "?": "help"}
_BY_NAME = {c.name: c for c in COMMANDS}


class Session:
    """One user's REPL state and how to execute an input; independent of prompt_toolkit.

    `env` holds the definitions, `scene` the surface and settings, `last` the
    last full Render, `output` a path every render is also written to.
    `execute(text)` runs one input and prints to `screen`; it returns False
    when the input asks to quit. `last_error` is the last error shown.
    """

    def __init__(self, screen: Screen | None = None, *, output: str | None = None, preview: bool = True):
        self.screen = screen or Screen()
        self.output = output
        self.preview = preview
        self.env = Env()
        self.scene = Scene()
        self.definitions: dict[str, str] = {}  # name → its statement as typed, for :show
        self.script: list[str] = []  # every input that took effect, in order: what an animation's frames replay
        self.last = None  # the last full Render
        self.last_s: float | None = None  # wall time of the last render, preview included
        self.last_error: FsurfError | None = None
        self._outputs = 0

    # executing

    def execute(self, text: str, source: str = "<input>") -> bool:
        """Run one input (statements or a :command); False means the user asked to quit."""
        stripped = text.strip()
        self.last_error = None
        if not stripped:
            return True
        try:
            if stripped.startswith(":"):
                return self._command(stripped)
            word = stripped.lower()
            if word in ("quit", "exit") and word not in self.env.names():
                return False
            if word in ("help", "?") and word not in self.env.names():
                self._help("")
                return True
            self._run(text, source)
        except FsurfError as err:
            self.screen.end_progress()
            self.last_error = err
            self.screen.error(err)
        except KeyboardInterrupt:
            self.screen.end_progress()
            self.screen.write("\x1b[0m" if self.screen.colour else "")
            self.screen.line("interrupted", "dim")
        except Exception as err:  # a bug, not a user error: one line, the traceback only on request
            self.screen.end_progress()
            if os.environ.get("FSURF_DEBUG"):
                import traceback

                traceback.print_exc(file=self.screen.out)
            detail = f"{type(err).__name__}: {err}".splitlines()[0][:200]
            self.last_error = FsurfError(f"internal error ({detail}); FSURF_DEBUG=1 shows the traceback")
            self.screen.error(self.last_error)
        return True

    def _run(self, text: str, source: str) -> None:
        statements, env = parse(text, self.env, source=source)
        scene = dataclasses.replace(self.scene, env=env)
        definitions = dict(self.definitions)
        last, rendered = self.last, None
        animated = any(isinstance(s, Animate) for s in statements)
        try:
            for statement, typed in zip(statements, _statement_texts(text, statements), strict=True):
                if isinstance(statement, Definition):
                    definitions.pop(statement.name, None)
                    definitions[statement.name] = typed
                elif isinstance(statement, Animate):
                    try:
                        self._animate(text, statement, source)
                    except FsurfError as err:
                        if err.line is None:
                            err.line, err.column = statement.line, statement.column
                        raise err.located(text, source) from None
                elif isinstance(statement, Save):
                    try:
                        last = self._current(scene, last)
                        self._write(last, statement.path)
                    except FsurfError as err:
                        if err.line is None:
                            err.line, err.column = statement.line, statement.column
                        raise err.located(text, source) from None
                else:
                    scene = scene.apply(statement)
            _check_parameters(scene, statements, text, source)
            asked = any(isinstance(s, (Equation, Setting)) for s in statements)
            if animated:  # the frames are its pictures
                pass
            elif scene.equation is not None and _same_picture(last, scene):
                if asked:  # nothing changed, but the user asked to see it
                    self._redraw(last)
            elif scene.equation is not None:
                try:
                    last = rendered = self._render(scene)
                except FsurfError as err:
                    if err.line is None and len(statements) == 1:  # it can only be this statement's doing
                        err.line, err.column = statements[0].line, statements[0].column
                        err.located(text, source)
                    raise
        except KeyboardInterrupt:
            self._commit(env, scene, definitions, self.last)  # keep what was typed; the picture is stale
            self.script.append(text)
            raise
        self._commit(env, scene, definitions, last)
        self.script.append(text)
        if rendered is not None:
            self._auto_save(rendered)  # after the commit: a file that cannot be written loses nothing

    def _commit(self, env, scene, definitions, last) -> None:
        self.env, self.scene, self.definitions, self.last = env, scene, definitions, last

    def _current(self, scene: Scene, last):
        """A render of `scene`: the last one if it shows the same picture, else a new one (not drawn)."""
        if _same_picture(last, scene):
            return last
        return self._render(scene, show=False)

    def _render(self, scene: Scene, *, show: bool = True):
        """Render (a quick preview first on a live screen), draw it, print one status line."""
        from fsurf import kernel
        from fsurf.render import render_scene

        screen = self.screen
        start = time.perf_counter()
        compiled = kernel.compile_count
        w, h = scene.width, scene.height
        placed, compile_s = None, 0.0
        drawing = show and screen.images != "off"
        if drawing and self.preview and screen.live and w * h >= PREVIEW_MIN_PIXELS:
            small = dataclasses.replace(
                scene, width=max(1, round(w / PREVIEW_DIVISOR)), height=max(1, round(h / PREVIEW_DIVISOR)), aa=1
            )
            quick = render_scene(small, progress=screen.progress(f"preview {small.width}x{small.height}"))
            screen.end_progress()
            placed = screen.show(quick.rgba, size=(w, h))
            compile_s = quick.stats["compile_s"]
        result = render_scene(scene, progress=screen.progress(f"rendering {w}x{h}"))
        screen.end_progress()
        compile_s += result.stats["compile_s"]
        if drawing:
            screen.show(result.rgba, size=(w, h), replace=placed)
        self.last_s = time.perf_counter() - start
        if show:
            screen.line(self._summary(result, compile_s if kernel.compile_count > compiled else None), "dim")
        return result

    def _animate(self, text: str, statement: Animate, source: str) -> None:
        """Render an animate statement's frames (in this process), then show the contact sheet."""
        from fsurf import animate, image

        prefix = "".join(t + "\n" for t in self.script)
        statement = dataclasses.replace(statement, end=len(prefix) + statement.end)
        pattern = self.output if self.output and animate.FRAME_NUMBER.search(self.output) else None
        pattern = pattern or animate.default_pattern(source if source != "<input>" else "<repl>")
        plan = animate.make_plan(prefix + text, pattern, animate=statement, source=source)
        bar = self.screen.progress(f"{len(plan.frames)} frames")
        start = time.perf_counter()
        outcome = animate.run(
            plan, workers=1, preview="auto", sheet="auto", progress=bar and (lambda done, total: bar(done / total))
        )
        self.screen.end_progress()
        if self.screen.images != "off":
            shown = outcome.sheet or plan.frames[-1].path
            self.screen.show(image.read(shown).pixels[..., :4])
        for line in outcome.summary().splitlines():
            self.screen.line(line, "ok")
        self.screen.line(f"{time.perf_counter() - start:.2f} s", "dim")

    def _redraw(self, result) -> None:
        if self.screen.images != "off":
            self.screen.show(result.rgba)
        self.screen.line(f"{result.scene.width}x{result.scene.height}, unchanged since the last render", "dim")

    def _summary(self, result, compile_s: float | None) -> str:
        """One line: size, wall time, what compiling cost (if anything was compiled), work per ray."""
        s = result.stats
        parts = [f"{result.scene.width}x{result.scene.height} in {self.last_s:.2f} s"]
        if compile_s is not None:
            parts.append(f"kernel compiled in {compile_s:.2f} s")
        parts.append(f"{s['evals_per_box_ray_mean']:.1f} evaluations per ray")
        parts.append(f"{100 * s['hit_fraction']:.0f}% hit")
        text = " · ".join(parts)
        if s["hit_fraction"] == 0:
            text += " — nothing hit: is the surface inside the bounds, and in view?"
        return text

    def _write(self, result, path: str) -> None:
        result.save(path)
        self.screen.line(f"wrote {path}", "ok")

    def _auto_save(self, result) -> None:
        if not self.output:
            return
        self._outputs += 1
        path = self.output.replace("{n}", str(self._outputs)) if "{n}" in self.output else self.output
        self._write(result, path)

    # commands

    def _command(self, text: str) -> bool:
        match = re.match(r":\s*(\S*)\s*(.*)", text, re.S)
        name, args = match[1], match[2].strip()
        name = _ALIASES.get(name, name)
        if name not in _BY_NAME:
            close = difflib.get_close_matches(name, list(_BY_NAME), n=1)
            hint = f" — did you mean ':{close[0]}'?" if close else " (:help lists them)"
            raise FsurfError(f"unknown command ':{name}'{hint}", text=text, line=1, column=text.index(":") + 1)
        result = getattr(self, _BY_NAME[name].method)(args)
        return result is not False

    def _help(self, args: str):
        p = self.screen
        p.line("Type statements of the fsurf language; an equation renders at once:", "head")
        for example, what in (
            (EXAMPLE, "an equation: the surface lhs − rhs = 0"),
            ("a := 0.3", "a parameter (changing it re-renders, never recompiles)"),
            ("g(u, v) := u^2 + v^2", "a function; r := sqrt(x^2 + y^2) names an expression"),
            ("size 512x512   bounds -5:5", "also: eye 12, 9, 15  look_at  up  fov 40"),
            ("orbit theta=30, phi=-20", "the paper's orbit camera; distance=20"),
            ("method robust   aa 2", "marcher (robust | monotone | newton), supersampling"),
            ('front gold   save "out.png"', "colours: front back background; save renders and writes"),
            ("animate a from 0 to 1, frames 24", "frames (to -o FILE_%04d.png or animation_frames/); also theta"),
        ):
            p.line(f"  {example:<30} {p.styled(what, 'dim')}")
        p.line("Commands:", "head")
        for c in COMMANDS:
            p.line(f"  :{c.name + (' ' + c.args if c.args else ''):<29} {p.styled(c.help, 'dim')}")
        p.line("Keys:", "head")
        p.line(
            "  Tab completes · → takes the grey suggestion · Enter runs (or continues a line with an open '('"
            " or a trailing '\\') · Alt-Enter runs anyway · Ctrl-C stops a render or clears the line · Ctrl-D leaves",
            "dim",
        )

    def _save(self, args: str):
        path = _one_path(args, "a file name, e.g. :save out.png")
        if self.scene.equation is None:
            raise FsurfError("there is nothing to save yet: type an equation first")
        self.last = self._current(self.scene, self.last)
        self._write(self.last, path)

    def _output(self, args: str):
        if args.lower() in ("off", "none"):
            self.output = None
        elif args:
            path = _one_path(args, "a file name, e.g. :output out.png")
            from fsurf.image import _format_of  # the check `write` makes, before any render

            _format_of(path)
            self.output, self._outputs = path, 0
        self.screen.line(f"every render is also written to {self.output}" if self.output else "output off")

    def _load(self, args: str):
        path = _one_path(args, "a script, e.g. :load scene.fsurf")
        try:
            text = Path(path).expanduser().read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            reason = getattr(err, "strerror", None) or "it is not UTF-8 text"
            raise FsurfError(f"cannot read '{path}': {reason}") from None
        self._run(text, source=path)

    def _show(self, args: str):
        for typed in self.definitions.values():
            self.screen.line(typed)
        self.screen.line(self.scene.describe())
        colours = {"front": self.scene.front, "back": self.scene.back, "background": self.scene.background}
        defaults = Scene()
        for name, value in colours.items():
            if value is not None and value != getattr(defaults, name):
                self.screen.line(f"{name} " + ", ".join(f"{v:.4g}" for v in value))
        if self.output:
            self.screen.line(f"# every render is also written to {self.output}", "dim")

    def _code(self, args: str):
        if self.scene.equation is None:
            raise FsurfError("there is no equation yet, so no kernel")
        if self.last is not None and self.last.scene.equation == self.scene.equation:
            self.screen.line(self.last.kernel.source.rstrip())
            return
        from fsurf.cli import render_source

        self.screen.line(render_source(self.scene).rstrip())

    def _stats(self, args: str):
        from fsurf import kernel

        if self.last is None:
            raise FsurfError("nothing has been rendered yet")
        s = self.last.stats
        for key, value in s.items():
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            self.screen.line(f"  {key:<24} {shown}")
        self.screen.line(f"  {'kernels compiled':<24} {kernel.compile_count} in this process")

    def _preview(self, args: str):
        if args.lower() not in ("on", "off", ""):
            raise FsurfError(f"write :preview on or :preview off, not '{args}'")
        if args:
            self.preview = args.lower() == "on"
        self.screen.line(f"preview {'on' if self.preview else 'off'}")

    def _image(self, args: str):
        mode = args.lower()
        if mode and mode not in IMAGE_MODES:
            raise FsurfError(f"images are drawn as one of {', '.join(IMAGE_MODES)}, not '{args}'")
        if mode:
            self.screen.images = detect_images({**os.environ, "FSURF_IMAGES": "auto"}) if mode == "auto" else mode
        self.screen.line(f"images: {self.screen.images}")

    def _reset(self, args: str):
        self._commit(Env(), Scene(), {}, None)
        self.script = []
        self.last_s = None
        self.screen.line("definitions and settings reset")

    def _quit(self, args: str):
        return False

    # what the toolbar shows

    def status(self) -> list[tuple[str, str]]:
        """(label, value) pairs describing the scene, for the bottom toolbar."""
        s = self.scene
        items = [("size", f"{s.width}x{s.height}"), ("bounds", _bounds_text(s.bounds)), ("camera", _camera_text(s))]
        if s.method != "robust":
            items.append(("method", s.method))
        if s.aa > 1:
            items.append(("aa", str(s.aa)))
        if s.equation is not None:
            used = sorted(_parameters_of(s))
            values = [f"{n}={s.env.parameters[n]:g}" for n in used if n in s.env.parameters]
            if values:
                items.append(("params", " ".join(values[:4]) + (" …" if len(values) > 4 else "")))
        items.append(("last", "—" if self.last_s is None else f"{self.last_s:.2f} s"))
        if self.output:
            items.append(("output", self.output))
        return items


def _statement_texts(text: str, statements) -> list[str]:
    """Each statement as typed: from its start to the next one's, less separators and comments."""
    starts = [0]
    for line in text.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    offsets = [starts[s.line - 1] + s.column - 1 for s in statements] + [len(text)]
    out = []
    for begin, end in zip(offsets, offsets[1:], strict=False):
        piece = _strip_comments(text[begin:end])
        out.append(re.sub(r"[\s;\\]+$", "", piece))
    return out


def _strip_comments(text: str) -> str:
    """`text` without its # comments (a # inside quotes is kept)."""
    return re.sub(r"(\"[^\"\n]*\"|'[^'\n]*')|#[^\n]*", lambda m: m[1] or "", text)


def _check_parameters(scene: Scene, statements, text: str, source: str) -> None:
    """Refuse to turn a parameter of the equation on screen into an expression or a function."""
    if scene.equation is None:
        return
    for statement in statements:
        if isinstance(statement, Definition) and statement.kind != "parameter":
            if statement.name in _parameters_of(scene) and statement.name not in scene.env.parameters:
                raise FsurfError(
                    f"'{statement.name}' is a parameter of the current equation, so it must stay a number"
                    " (type a new equation first)",
                    text=text,
                    line=statement.line,
                    column=statement.column,
                    source=source,
                )


def _parameters_of(scene: Scene) -> set[str]:
    return {p.name for p in scene.equation.expr.free_symbols if p not in COORDINATES}


def _same_picture(last, scene: Scene) -> bool:
    """Whether `last` rendered exactly what `scene` would (unused definitions aside)."""
    return last is not None and _picture_key(last.scene) == _picture_key(scene)


def _picture_key(scene: Scene) -> Scene:
    if scene.equation is None:
        return scene
    used = _parameters_of(scene)
    return dataclasses.replace(scene, env=Env({k: v for k, v in scene.env.parameters.items() if k in used}))


def _one_path(args: str, usage: str) -> str:
    try:
        parts = shlex.split(args)
    except ValueError:
        parts = []
    if len(parts) != 1:
        raise FsurfError(f"this takes one file name: {usage}" if parts else f"say which file: {usage}")
    return parts[0]


def _bounds_text(bounds) -> str:
    if bounds is None:
        return "none"
    ranges = [f"{lo:g}:{hi:g}" for lo, hi in bounds]
    return ranges[0] if len(set(ranges)) == 1 else " ".join(ranges)


def _camera_text(scene: Scene) -> str:
    cam = scene.camera
    at = ",".join(f"{v:g}" for v in cam.look_at)
    if hasattr(cam, "theta"):
        return f"orbit θ={cam.theta:g} φ={cam.phi:g} d={cam.distance:g} → {at}, fov {cam.fov:g}"
    eye = ",".join(f"{v:g}" for v in cam.eye)
    return f"eye {eye} → {at}, fov {cam.fov:g}"


# ---- input: completeness and completion ----------------------------------------------


def is_complete(text: str) -> bool:
    """Whether Enter should run `text`: no '(' left open and no trailing '\\' (commands always)."""
    if text.lstrip().startswith(":"):
        return True
    code = re.sub(r"\"[^\"\n]*\"?|'[^'\n]*'?", '""', _strip_comments(text))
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
_ORBIT_KEYS = ("theta", "phi", "distance")
_PATH_STATEMENT = re.compile(r"(?:^|;)\s*save\s+[\"']?([^\"';]*)$")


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
    elif re.match(r"animate\b.*\bease\s+$", head):
        candidates += [(e, "ease") for e in EASES]
    elif assignments and "=" not in assignments[2].split(",")[-1]:
        keys = SETTINGS_KEYS if assignments[1] == "set" else _ORBIT_KEYS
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
            path = re.match(r"\s*:(?:save|output|load)\s+[\"']?(.*)$", text) or _PATH_STATEMENT.search(text)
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

    from fsurf.highlight import FsurfLexer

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
