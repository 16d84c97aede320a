"""Renders → pictures in a terminal: kitty and iTerm2 graphics, or ▀ half-blocks in 24-bit colour; text and progress.

`Screen` is where a REPL session prints. Images are drawn with the kitty or
iTerm2 graphics protocols where the environment says the terminal has one,
else as ▀ half-blocks (`terminal_preview`). OpenImageIO's own "term" writer
was tried and not used: in 3.2 its 24-bit mode prints the text `\\u2580`
instead of the glyph, its iTerm2 mode sends an empty image when stdout is not
the terminal it measures, it writes to C's stdout behind Python's back, and
it knows no kitty protocol.
"""

from __future__ import annotations

import base64
import dataclasses
import os
import sys

from fsurf.errors import FsurfError

IMAGE_MODES = ("auto", "kitty", "iterm", "blocks", "off")
IMAGE_HEIGHT = 2 / 3  # at most this much of the terminal's height, so the input that made it stays in view
RESERVED_ROWS = 5  # and at least these rows left for the prompt, a status line and the toolbar
KITTY_CHUNK = 4096  # base64 bytes per kitty escape sequence (the protocol's limit)
KITTY_FIRST_ID = 7411  # kitty image ids: one per image, so a preview can be deleted alone
DISPLAY_BACKGROUND = 0.02  # linear grey behind graphics-protocol images (alpha 0 elsewhere)
PREVIEW_CHECKER = 4  # half-block previews: checker square size, in preview pixels
PREVIEW_GREYS = (0.012, 0.025)  # linear greys of the background checker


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


def terminal_preview(rgba, columns: int, rows: int) -> str:
    """Draw an image as text: ▀ characters with 24-bit ANSI colours.

    Each character shows two pixels (foreground on top, background below),
    and a character cell is about twice as tall as wide, so pixels stay
    square. The image is box-filtered (or, when enlarged, repeated) to fit
    within columns × rows characters, composited over a dark checker, and
    sRGB-encoded. Lines end with a colour reset and are joined by newlines.
    """
    import numpy as np

    from fsurf.colour import srgb_encode
    from fsurf.image import resize

    rgba = np.nan_to_num(np.asarray(rgba, dtype=np.float32))
    if rgba.shape[2] == 3:
        rgba = np.concatenate([rgba, np.ones_like(rgba[..., :1])], axis=2)
    h, w = rgba.shape[:2]
    fit = min(columns / w, 2 * rows / h)
    out_w = max(1, min(columns, round(w * fit)))
    out_h = max(2, min(2 * rows, 2 * round(h * fit / 2)))
    small = resize(rgba, out_h, out_w)
    yy, xx = np.mgrid[0:out_h, 0:out_w] // PREVIEW_CHECKER
    grey = np.where((yy + xx) % 2 == 0, *PREVIEW_GREYS)[..., None]
    colour = small[..., :3] + (1 - np.clip(small[..., 3:4], 0, 1)) * grey
    rgb = np.floor(np.clip(srgb_encode(np.clip(colour, 0, 1)), 0, 1) * 255 + 0.5)
    rgb = rgb.astype(int)
    lines = []
    for top, bottom in zip(rgb[0::2], rgb[1::2], strict=True):
        cells = [
            f"\x1b[38;2;{t[0]};{t[1]};{t[2]}m\x1b[48;2;{b[0]};{b[1]};{b[2]}m▀"
            for t, b in zip(top.tolist(), bottom.tolist(), strict=True)
        ]
        lines.append("".join(cells) + "\x1b[0m")
    return "\n".join(lines)


def quiet_stdout() -> None:
    """Point stdout (and stderr, if it is the closed pipe too) at /dev/null, so Python's final flush is silent."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, OSError, ValueError):
            try:
                os.dup2(devnull, stream.fileno())
            except (OSError, ValueError):
                pass
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
