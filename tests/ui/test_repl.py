"""fsurf.repl: the Session driven directly, the prompt driven through a pipe, and the real shell under a pty."""

from __future__ import annotations

import base64
import io
import os
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from fsurf import image
from fsurf.kernels import surface as kernel
from fsurf.lang.words import BUILTIN_FUNCTIONS, CONSTANTS
from fsurf.ui import repl, terminal
from fsurf.ui import session as sessions
from fsurf.ui.highlight import FsurfLexer
from fsurf.ui.session import Session
from fsurf.ui.terminal import Screen

SMALL = "size 48x48"
SPHERE = "x^2 + y^2 + z^2 = 9"


def session(**screen_options) -> tuple[Session, io.StringIO]:
    out = io.StringIO()
    return Session(Screen(out, **{"images": "off", **screen_options})), out


def clear(out: io.StringIO) -> None:
    out.seek(0)
    out.truncate()


def run(s: Session, *inputs: str) -> None:
    for text in inputs:
        assert s.execute(text) is True


# ---- Session -------------------------------------------------------------------


def test_equation_renders_and_saves(tmp_path):
    s, out = session()
    run(s, SMALL, SPHERE)
    assert s.last is not None and s.last.rgba.shape == (48, 48, 4)
    assert s.last.stats["hit_fraction"] > 0.05
    assert re.search(r"48x48 in [\d.]+ s", out.getvalue())
    run(s, f":save {tmp_path / 'out.png'}", f'save "{tmp_path / "b.exr"}"')
    assert image.read(tmp_path / "out.png").pixels.shape == (48, 48, 4)
    assert "Z" in image.read(tmp_path / "b.exr").channels
    assert s.last_error is None


def test_definition_used_by_later_equation():
    s, _ = session()
    run(s, SMALL, "g(u, v) := u^2 + v^2", "r := 3", "g(x, y) + z^2 = r^2")
    direct, _ = session()
    run(direct, SMALL, SPHERE)
    assert s.last_error is None
    assert np.array_equal(np.isfinite(s.last.depth), np.isfinite(direct.last.depth))
    assert np.allclose(s.last.rgba, direct.last.rgba, atol=1e-5)


def test_parameter_camera_and_size_changes_rerender_without_compiling():
    s, _ = session()
    run(s, SMALL, "a := 0.5", "(sqrt(x^2 + y^2) - 2.5)^2 + z^2 = a^2")
    first = s.last
    compiles = kernel.compile_count
    run(s, "a := 1.2")
    assert s.last is not first and s.last.hit.sum() > first.hit.sum()
    run(s, "orbit theta=40, phi=10", "size 40x32", "eye 6, 5, 9")
    assert s.last.rgba.shape == (32, 40, 4)
    assert kernel.compile_count == compiles
    shown = s.last
    run(s, "unrelated := 7")  # a definition the surface does not use: nothing to redraw
    assert s.last is shown


def test_errors_leave_the_session_intact(tmp_path):
    s, out = session()
    run(s, SMALL, "a := 0.7", "x^2 + y^2 + z^2 = 4a")
    before = (s.env, s.scene, s.last)
    bad = {
        "sinn(x) = y": "unknown function 'sinn' — did you mean 'sin'?",
        "x^2 + wobble = 1": "unknown name 'wobble'",
        "(x + 1": "is a ')' missing?",
        "a := 1; b := ; size 2": "missing operand after ':='",
        "a := x": "'a' is a parameter of the current equation",
        "eye 0, 0, 0": "looks nowhere",  # the render fails: the camera change is undone
        f":load {tmp_path / 'missing.fsurf'}": "cannot read",
        ":save": "say which file",
        ":frobnicate": "unknown command ':frobnicate'",
    }
    for text, message in bad.items():
        clear(out)
        run(s, text)
        assert s.last_error is not None and message in s.last_error.message, text
        shown = out.getvalue()
        assert shown.startswith("error: ") and "Traceback" not in shown
        assert (s.env, s.scene, s.last) == before, text
    clear(out)
    run(s, "sinn(x) = y")
    assert out.getvalue().splitlines()[1:] == ["  sinn(x) = y", "  ^"]  # the caret under the fault
    run(s, "a := 1.1", "orbit theta=20")
    assert s.last_error is None and s.last is not before[2] and s.env.parameters["a"] == 1.1


def test_ctrl_c_during_a_render_stops_it_and_rolls_the_input_back():
    """A render stopped by Ctrl-C undoes the input that started it (a size 2048x2048 stays out), and says so."""

    class Interrupting(Screen):
        def progress(self, label):
            def stop(fraction):
                raise KeyboardInterrupt

            return stop

    s, _ = session()
    run(s, SMALL, SPHERE)
    shown, before = s.last, (s.env, s.scene, s.definitions)
    out = io.StringIO()
    s.screen = Interrupting(out, images="off")
    run(s, "size 2048x2048")
    assert "interrupted: 'size 2048x2048' is not applied; everything stays as it was" in out.getvalue()
    run(s, "a := 2; orbit theta=70")
    assert s.last is shown and (s.env, s.scene, s.definitions) == before
    s.screen = Screen(out, images="off")
    run(s, "orbit theta=75")
    assert s.last is not shown and s.last.scene.camera.theta == 75 and s.last.rgba.shape == (48, 48, 4)


def test_fit_frames_a_small_surface_and_says_so_first():
    s, out = session()
    run(s, SMALL, "x^2 + y^2 + z^2 + 0.3 sin(4x) sin(4y) sin(4z) = 1")
    assert s.last.stats["hit_fraction"] < 0.02 and "under 2% of the image: :fit frames it" in out.getvalue()
    run(s, ":fit")
    assert s.last_error is None and s.last.stats["hit_fraction"] > 0.3
    direction = s.scene.camera.basis()[3]
    run(s, "orbit theta=120")  # the camera goes on from where :fit put it
    assert s.last.stats["hit_fraction"] > 0.2 and not np.allclose(s.scene.camera.basis()[3], direction)


def test_ray_shows_the_root_finding_of_one_pixel():
    s, out = session(images="blocks")
    run(s, SMALL, SPHERE + "; set polynomial=0")
    clear(out)
    run(s, ":ray 24 24")
    text = out.getvalue()
    assert s.last_error is None and "\x1b[" in text  # the plot, drawn as half-blocks
    assert "pixel (24, 24): robust marching" in text and "refining" in text and "bracket: F changes sign" in text
    hit = float(re.search(r"hit at t = (\S+)", text)[1])
    assert hit == pytest.approx(s.last.depth[24, 24], rel=1e-11)  # printed to 12 digits
    clear(out)
    run(s, ":ray 0 0", ":ray 99 0", ":ray x")
    assert "outside the 48x48 image" in out.getvalue() and "write :ray X Y" in out.getvalue()


def test_ray_on_a_polynomial_says_which_solver_rendered_it():
    s, out = session()
    run(s, SMALL, SPHERE)
    clear(out)
    run(s, ":ray 24 24")
    assert "(the render used the polynomial (degree 2) solver)" in out.getvalue()
    assert "the render's hit: t = " in out.getvalue()


def test_help_lists_every_method_and_command():
    s, out = session()
    run(s, ":help")
    for word in ("robust", "certified", "monotone", "newton", ":fit", ":ray X Y", "view evals"):
        assert word in out.getvalue(), word


def test_show_prints_the_session_as_a_script():
    s, out = session()
    run(s, SMALL, "a := 0.3   # radius", "r := sqrt(x^2 + y^2); torus := (r - 2)^2 + z^2", "torus = a", "a := 0.4")
    clear(out)
    run(s, ":show")
    script = out.getvalue()
    assert script.splitlines()[:4] == ["r := sqrt(x^2 + y^2)", "torus := (r - 2)^2 + z^2", "a := 0.4", "torus = a"]
    again, _ = session()
    run(again, script)
    assert again.last_error is None and np.array_equal(again.last.rgba, s.last.rgba)


def test_code_stats_output_and_status(tmp_path):
    s, out = session()
    run(s, f":output {tmp_path}/frame{{n}}.png", SMALL, SPHERE, "orbit theta=10", ":code", ":stats")
    assert (tmp_path / "frame1.png").exists() and (tmp_path / "frame2.png").exists()
    text = out.getvalue()
    assert "def surface(x, y, z, p):" in text and "evals_per_ray_mean" in text
    status = dict(s.status())
    assert status["size"] == "48x48" and status["bounds"] == "-5:5" and status["camera"].startswith("orbit θ=10")
    assert status["last"].endswith(" s") and status["output"].endswith("frame{n}.png")
    run(s, ":help")
    assert all(f":{c.name}" in out.getvalue() for c in sessions.COMMANDS)
    assert s.execute(":quit") is False and s.execute("quit") is False


def test_live_screen_draws_a_preview_then_the_full_image():
    s, out = session(images="blocks", live=True)
    s.screen.size = lambda: (60, 30, None)
    run(s, "size 200x160", SPHERE)
    text = out.getvalue()
    assert "rendering 200x160" in text and "100%" in text  # the progress line
    up = re.search(r"\x1b\[(\d+)A", text)
    assert up and int(up[1]) == text[: up.start()].count("\n") >= 10  # back to the top of the preview
    preview, full = text[: up.start()], text[up.end() :]
    assert preview.count("▀") == full.count("▀") >= 40 * 20  # the full image drawn over it, cell for cell


@pytest.mark.parametrize("mode, start", [("kitty", "\x1b_G"), ("iterm", "\x1b]1337;File=inline=1")])
def test_graphics_protocols_send_a_png(mode, start):
    out = io.StringIO()
    screen = Screen(out, images=mode)
    screen.size = lambda: (80, 24, (10.0, 20.0))
    rgba = np.zeros((30, 40, 4), np.float32)
    rgba[10:20, 10:30] = (0.5, 0.2, 0.1, 1.0)
    placement = screen.show(rgba)
    text = out.getvalue()
    assert start in text and placement.box == (4, 2)  # 40x30 px in 10x20 px cells, no larger than life
    payload = "".join(re.findall(r"\x1b_G[^;]*;([^\x1b]*)\x1b\\", text)) if mode == "kitty" else text.split(":")[-1]
    assert base64.b64decode(payload.rstrip("\x07").split("\x1b")[0]).startswith(b"\x89PNG\r\n\x1a\n")


def test_detect_images_from_the_environment():
    detect = terminal.detect_images
    assert detect({"TERM": "xterm-kitty"}) == "kitty"
    assert detect({"TERM": "xterm-256color", "KITTY_WINDOW_ID": "3"}) == "kitty"
    assert detect({"TERM_PROGRAM": "iTerm.app"}) == "iterm"
    assert detect({"TERM_PROGRAM": "WezTerm"}) == "iterm"
    assert detect({"TERM": "xterm-256color"}) == "blocks"
    assert detect({"TERM": "tmux-256color", "KITTY_WINDOW_ID": "3"}) == "blocks"  # no passthrough
    assert detect({"TERM": "xterm-kitty", "FSURF_IMAGES": "off"}) == "off"


# ---- input: completeness, completion, highlighting ----------------------------------------


def test_is_complete():
    assert repl.is_complete("x^2 + y^2 = 1")
    assert not repl.is_complete("g(u, v) := (u^2 +")
    assert not repl.is_complete("a := 1 + \\")
    assert repl.is_complete("a := 1 # a comment (with a paren")
    assert repl.is_complete('save "odd(name.png"')
    assert repl.is_complete(":save (x.png")
    assert repl.is_complete("g(u, v) := (u^2 +\n v^2)")


def test_completion_offers_functions_names_keywords_and_commands():
    from prompt_toolkit.completion import CompleteEvent
    from prompt_toolkit.document import Document

    s, _ = session()
    run(s, "wobble := 0.3", "ripple(u) := sin(u)")
    completer = repl._completer(s)

    def offered(text, tab=False):
        event = CompleteEvent(completion_requested=tab)
        return [c.text for c in completer.get_completions(Document(text), event)]

    assert "sin" in offered("si")
    assert "fourier" in offered("fou")
    assert {"sin", "sinh", "sign", "size"} <= set(offered("si"))
    assert "size" not in offered("x + si")  # keywords only start a statement
    assert offered("x + wo") == ["wobble"] and offered("rip") == ["ripple"]
    assert ":save" in offered(":sa") and offered(":pre") == [":preview"]
    assert offered("method mo") == ["monotone"] and offered("orbit theta=3, p") == ["phi="]
    assert offered("x + y") == [] and "x" not in offered("x", tab=True)


def test_tab_takes_one_candidate_at_once_and_completes_fourier_files(tmp_path, monkeypatch):
    from prompt_toolkit.buffer import Buffer
    from prompt_toolkit.document import Document

    monkeypatch.chdir(tmp_path)
    (tmp_path / "ball42.npz").write_bytes(b"")
    s, _ = session()
    run(s, "wobble := 0.3")

    def tab(text):
        buffer = Buffer(completer=repl._completer(s))
        buffer.document = Document(text)
        repl.complete(buffer)
        return buffer.text

    assert tab("b := wob") == "b := wobble"  # one candidate: taken by one press
    assert tab("method cer") == "method certified" and tab("view ev") == "view evals"
    assert tab("fourier(ba") == "fourier(ball42.npz" and tab('fourier("ba') == 'fourier("ball42.npz'
    assert tab("x + sinh") == "x + sinh"  # already whole: nothing to add
    assert tab("x + at") == "x + atan"  # atan and atan2 share atan: filled in, the menu waits for the rest


def test_tab_in_a_real_prompt(tmp_path):
    s, _ = drive("wobble := 0.3\r", "b := wob\t\r", history_file=tmp_path / "history")
    assert s.definitions["b"] == "b := wobble"  # one Tab took the one candidate


def test_highlighting_follows_the_parser_tables():
    lexer = FsurfLexer()

    def kinds(text):
        return [(str(t).removeprefix("Token."), v) for t, v in lexer.get_tokens(text) if v.strip()]

    for name in BUILTIN_FUNCTIONS:
        assert kinds(f"{name}(x)")[0] == ("Name.Builtin", name)
    for name in CONSTANTS:
        assert kinds(f"x = {name}")[-1] == ("Name.Constant", name)
    assert kinds("size 48x48; bounds none")[:2] == [("Keyword", "size"), ("Literal.Number", "48x48")]
    assert ("Keyword", "none") in kinds("bounds none")
    assert kinds("sizes := 2")[0] == ("Name.Variable", "sizes") and kinds("x = size")[-1] == ("Name", "size")
    assert kinds("g(u) := u")[0] == ("Name.Function", "g")
    assert kinds("1e-3 e")[0] == ("Literal.Number", "1e-3") and kinds("1e-3 e")[1] == ("Name.Constant", "e")
    assert kinds(":save out.png")[0] == ("Keyword.Pseudo", ":save")
    assert kinds("view fit") == [("Keyword", "view"), ("Name.Constant", "fit")]
    assert not any("Error" in k for k, _ in kinds('@ $ x ` "unclosed'))


# ---- the prompt, through a pipe ----------------------------------------------------------


def drive(*keys: str, history_file) -> tuple[Session, str]:
    """Type into a real prompt_toolkit prompt (pipe input, no terminal), then Ctrl-D.

    Each argument is typed a moment after the one before, as a person would
    (the grey suggestion from history appears a moment after typing).
    """
    from prompt_toolkit.history import FileHistory
    from prompt_toolkit.input import create_pipe_input
    from prompt_toolkit.output import DummyOutput

    s, out = session()

    def typist():
        for chunk in keys[1:]:
            time.sleep(0.3)
            keyboard.send_text(chunk)
        keyboard.send_text("\x04")

    with create_pipe_input() as keyboard:
        keyboard.send_text(keys[0])
        thread = threading.Thread(target=typist, daemon=True)
        thread.start()
        prompt = repl.prompt_session(s, history=FileHistory(str(history_file)), input=keyboard, output=DummyOutput())
        assert repl.loop(s, prompt) == 0
        thread.join()
    return s, out.getvalue()


def test_prompt_runs_statements_multi_line_definitions_and_commands(tmp_path):
    keys = (
        f"{SMALL}\r"
        "g(u, v) := (u^2 +\r v^2)\r"  # Enter inside '(' continues the line
        "r := 3 + \\\r 0\r"  # so does a trailing backslash
        "sin(x \x03"  # Ctrl-C at the prompt clears the line
        "oops(x) = 1\r"  # an error, then a good statement
        "g(x, y) + z^2 = r^2\r"
        f":save {tmp_path / 'out.png'}\r"
    )
    s, text = drive(keys, history_file=tmp_path / "history")
    assert "unknown function 'oops'" in text and "sin(x" not in text
    assert s.definitions["g"] == "g(u, v) := (u^2 +\n v^2)" and s.env.parameters["r"] == 3
    assert image.read(tmp_path / "out.png").pixels.shape == (48, 48, 4)
    assert f"wrote {tmp_path / 'out.png'}" in text


def test_history_is_kept_between_sessions(tmp_path):
    history = tmp_path / "history"
    drive(f"a := 0.25\r{SMALL}; {SPHERE}\r", history_file=history)
    assert "x^2 + y^2 + z^2 = 9" in history.read_text()
    # a new session: Up recalls the last line; after "a :", → takes the grey suggestion from history
    s, text = drive("\x1b[A\r", "a :", "\x1b[C\r", history_file=history)
    assert s.last is not None and s.last.scene.width == 48
    assert s.env.parameters == {"a": 0.25}


def test_history_path(monkeypatch, tmp_path):
    monkeypatch.setenv("FSURF_HISTORY", str(tmp_path / "h"))
    assert repl.history_path() == tmp_path / "h"
    monkeypatch.delenv("FSURF_HISTORY")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert repl.history_path() == tmp_path / "fsurf" / "history"


# ---- the real shell, under a pseudo-terminal ------------------------------------------------


def shell_env(tmp_path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("KITTY_WINDOW_ID", "TERM_PROGRAM", "TMUX", "NO_COLOR")}
    env.update(
        FSURF_HISTORY=str(tmp_path / "history"),
        FSURF_CACHE_DIR=str(tmp_path / "cache"),
        TERM="xterm-256color",
        PROMPT_TOOLKIT_NO_CPR="1",
    )
    return env


def test_real_repl_under_a_pty(tmp_path):
    pexpect = pytest.importorskip("pexpect")
    child = pexpect.spawn(
        sys.executable,
        ["-m", "fsurf", "repl"],
        cwd=str(tmp_path),
        env=shell_env(tmp_path),
        dimensions=(40, 120),
        encoding="utf-8",
        timeout=60,
    )
    try:
        child.expect("fsurf>")
        child.send(f"{SMALL}\r")
        child.expect("fsurf>")
        child.send("method robust\r")  # its marchers compile in a sixth of the certified default's time
        child.expect("fsurf>")
        child.send(f"{SPHERE}\r")
        # a fresh cache: the first render compiles the marchers for this machine, and says so first
        child.expect("compiling fsurf's .* for this machine, once")
        child.expect(r"48x48 in [\d.]+ s", timeout=900)  # minutes on a loaded 2-core machine
        child.send(":save out.png\r")
        child.expect("wrote out.png")
        child.send("\x04")
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert child.exitstatus == 0
    saved = image.read(tmp_path / "out.png")
    assert saved.pixels.shape == (48, 48, 4) and saved.metadata["fsurf:equation"] == SPHERE
    assert SPHERE in (tmp_path / "history").read_text()


def test_fsurf_without_arguments(tmp_path):
    pexpect = pytest.importorskip("pexpect")
    child = pexpect.spawn(sys.executable, ["-m", "fsurf"], env=shell_env(tmp_path), encoding="utf-8", timeout=60)
    try:
        child.expect("fsurf>")  # a terminal: the REPL
        child.send(":quit\r")
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    piped = subprocess.run([sys.executable, "-m", "fsurf"], capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert piped.returncode == 0 and "usage: fsurf" in piped.stdout  # not a terminal: help, as before


# ---- animate ------------------------------------------------------------------------


def test_animate_renders_frames_shows_the_sheet_and_errors_keep_the_session(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    s, out = session(images="blocks")
    run(s, SMALL, "r := 2", SPHERE.replace("9", "r^2"))
    scene, last = s.scene, s.last
    clear(out)
    run(s, "animate r from 1 to 3, theta from 0 to 90 ease, frames 3")
    folder = tmp_path / "animation_frames"
    assert sorted(os.listdir(folder)) == ["frame.gif", "frame_0000.png", "frame_0001.png", "frame_0002.png"] + [
        "frame_sheet.png"
    ]
    text = out.getvalue()
    assert "3 of 3 frames rendered to animation_frames/frame_%04d.png" in text and "▀" in text
    assert "contact sheet: animation_frames/frame_sheet.png" in text
    assert s.scene == scene and s.last is last  # animating changes nothing
    run(s, "r := 3", "orbit theta=90")  # what the last frame shows
    image.write(tmp_path / "single.png", s.last.rgba)
    assert np.array_equal(image.read(folder / "frame_0002.png").pixels, image.read(tmp_path / "single.png").pixels)
    # frames follow the session's -o pattern when it numbers files
    run(s, ":output o/f_{n}.png", "animate r from 1 to 2, frames 2")
    assert {"f_0.png", "f_1.png"} <= set(os.listdir(tmp_path / "o"))
    # an error is one message, and the session goes on as it was
    assert s.execute("animate q from 0 to 1") is True
    assert s.last_error.message.startswith("unknown name 'q'") and s.scene.env.parameters["r"] == 3


def test_animate_completion_and_highlighting():
    s, _ = session()
    run(s, "a := 1")
    offered = [w for w, _, _ in repl.completions(s, "animate a from 0 to 1 ease ", requested=True)]
    assert offered == ["in-out", "in", "out"]
    words = [w for w, _, _ in repl.completions(s, "animate a from 0 to 1, th")]
    assert words == ["theta"]
    kinds = [(str(t), v) for t, v in FsurfLexer().get_tokens("animate a from 0 to 1 ease out, frames 3") if v.strip()]
    assert ("Token.Keyword", "animate") in kinds and ("Token.Keyword", "from") in kinds
    assert ("Token.Keyword", "out") in kinds and ("Token.Keyword", "frames") in kinds


CACHED_REPL = """
import io
import sys
from pathlib import Path

from prompt_toolkit.input import create_pipe_input
from prompt_toolkit.output import DummyOutput

from fsurf.ui import repl
from fsurf.ui.session import Session
from fsurf.ui.terminal import Screen

image = Path(sys.argv[1]) / "a.png"
s = Session(Screen(io.StringIO(), images="off"))
with create_pipe_input() as keyboard:
    keyboard.send_text(f"a := 0.1\\rsin(x) sin(y) sin(z) = -a; size 48x48\\r:save {image}\\r\\x04")
    assert repl.loop(s, repl.prompt_session(s, input=keyboard, output=DummyOutput())) == 0
print("sympy" in sys.modules, s.last.stats["plan"], image.exists())
"""


def test_the_repl_renders_a_cached_equation_without_sympy(tmp_path):
    """Typed into the REPL (through prompt_toolkit's pipe input), an equation rendered before in another
    process comes from its render plan: the REPL's second process saves the image and never imports sympy."""
    run = [sys.executable, "-c", CACHED_REPL, str(tmp_path)]
    first = subprocess.run(run, check=True, capture_output=True, text=True)
    assert first.stdout.split()[-1] == "True", first.stdout + first.stderr
    (tmp_path / "a.png").unlink()
    again = subprocess.run(run, check=True, capture_output=True, text=True)
    assert again.stdout.split() == ["False", "used", "True"], again.stdout + again.stderr
