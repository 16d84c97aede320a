"""fsurf view in a real browser: a slider step to its preview on the page, and frames per second while orbiting.

`python -m bench.view [--quick] [--in-process] [--server]`. The server is `fsurf
view --no-browser` in a process of its own, as a user runs it (with
--in-process, and in the tests: fsurf.ui.view.running in a thread of this
one, beside Selenium's client); headless Chromium (bench.browser) loads the page
with a 512² scene, so previews are 256² (aa 1). Times are the page's own:
an input event's timeStamp to the start of the animation frame that draws
the decoded preview (performance.now(), one clock).

- Slider: a real key press (→) on the parameter's slider, one at a time
  once the page has settled on the full image; the preview that answers it.
- Orbit: a drag of real mouse events (the DevTools protocol's
  Input.dispatchMouseEvent), one every 1/60 s, 2 pixels each, for a few
  seconds; frames per second is the number of previews shown during the
  drag over its length, and the lag is each frame's time from the input
  it shows.

The goal (issue 21): a preview within 150 ms of the input and at least 10
frames per second while dragging, for the eggcrate and the torus. The
machine is shared, so the load average is reported beside each row, and
the second table says where a preview's time went: the server's own
figures (march, shading, the image bytes, the CPU seconds its process spent per
frame, every thread) and the page's (the socket, decoding and drawing),
and the CPU the server and the browser used per second of the drag.
With --server, only the server's work per preview frame, without a
browser: CPU and wall time per frame.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import statistics
import subprocess
import sys
import time
import urllib.parse

from bench import browser
from bench.report import Column, Table, markdown, text
from fsurf.ui import view as viewer

SIZE = 512  # the full image; previews are viewer.PREVIEW_SIDE (256) a side
SCENES = {
    "eggcrate": "a := -0.1\nsin(x) sin(y) sin(z) = a\nbounds -5:5\nsize {n}x{n}",
    "torus": "r := 0.4\n(x^2 + y^2 + z^2 + 1 - r^2)^2 = 4 (x^2 + y^2)\nbounds -1.6:1.6\n"
    "orbit theta=25, phi=-35, distance=6\nsize {n}x{n}",
}
PARAMETER = {"eggcrate": "a", "torus": "r"}
GOAL_MS, GOAL_FPS = 150.0, 10.0
MOVE_HZ = 60.0


def load() -> str:
    """The 1-minute load average over the cores, e.g. '5.6 on 2 cores'."""
    try:
        one = os.getloadavg()[0]
    except OSError:
        return "-"
    return f"{one:.1f} on {os.cpu_count()} cores"


class Served:
    """The server the page talks to: its address, and the CPU seconds its process has spent."""

    def __init__(self, url: str, pid: int | None):
        self.url, self.pid = url, pid

    def cpu_seconds(self) -> float:
        return time.process_time() if self.pid is None else browser.process_cpu_seconds(self.pid)


@contextlib.contextmanager
def served(own_process: bool):
    """`fsurf view --no-browser` in a process of its own, or fsurf.ui.view.running in this one."""
    if not own_process:
        with viewer.running() as view:
            yield Served(view.url, None)
        return
    command = [sys.executable, "-m", "fsurf", "view", "--no-browser"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = process.stdout.readline()
        if not first.startswith("fsurf view: "):
            raise RuntimeError(f"fsurf view did not start: {first}{process.stderr.read()}")
        yield Served(first.split(": ", 1)[1].strip(), process.pid)
    finally:
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=60)


def open_scene(driver, view, script: str) -> dict:
    driver.get("about:blank")
    driver.get(view.url + "#" + urllib.parse.urlencode({"script": script}))
    return browser.settle(driver, timeout=600)


def page_log(driver) -> list[dict]:
    return driver.execute_script("return window.fsurfView.log")


def shown(entry: dict) -> float:
    """When a logged image was on screen: the animation frame that draws it (the decode's end, before one ran)."""
    return entry.get("paintedAt") or entry["shownAt"]


def slider_previews(driver, name: str, trials: int) -> list[dict]:
    """The preview that answered each slider step (a real key press), one step at a time: the page's log entries."""
    from selenium.webdriver.common.keys import Keys

    slider = driver.find_element("id", f"slider-{name}")
    answers = []
    for trial in range(trials):
        seen = len(page_log(driver))
        slider.send_keys(Keys.ARROW_RIGHT if trial % 2 == 0 else Keys.ARROW_LEFT)
        browser.settle(driver, timeout=600)
        time.sleep(0.05)  # the last frame's animation callback has run
        previews = [e for e in page_log(driver)[seen:] if e["quality"] == "preview" and e.get("inputAt") is not None]
        if previews:
            answers.append(previews[0])
        time.sleep(0.2)
    return answers


def orbit(driver, view: Served, seconds: float) -> dict:
    """Drag across the image with real mouse events at 60 Hz; frames shown, their rate and their lag."""
    rect = driver.execute_script("return document.getElementById('image').getBoundingClientRect().toJSON()")
    x, y = rect["left"] + rect["width"] / 2 - 100, rect["top"] + rect["height"] / 2

    def mouse(kind: str, at_x: float, buttons: int = 1):
        event = {"type": kind, "x": at_x, "y": y, "button": "left", "buttons": buttons, "clickCount": 1}
        driver.execute_cdp_cmd("Input.dispatchMouseEvent", event)

    seen = len(page_log(driver))
    mouse("mouseMoved", x, 0)
    mouse("mousePressed", x)
    start_page = driver.execute_script("return performance.now()")
    cpu_server, cpu_browser = view.cpu_seconds(), browser.cpu_seconds(driver)
    moves, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        moves += 1
        mouse("mouseMoved", x + 2 * moves)
        pause = start + moves / MOVE_HZ - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
    end_page = driver.execute_script("return performance.now()")
    wall_s = time.perf_counter() - start
    cpu_server, cpu_browser = view.cpu_seconds() - cpu_server, browser.cpu_seconds(driver) - cpu_browser
    mouse("mouseReleased", x + 2 * moves, 0)
    browser.settle(driver, timeout=600)
    frames = [
        e
        for e in page_log(driver)[seen:]
        if e["quality"] == "preview" and start_page <= shown(e) <= end_page and e.get("inputAt") is not None
    ]
    span_s = (end_page - start_page) / 1000
    lags = [shown(e) - e["inputAt"] for e in frames]
    gaps = [shown(b) - shown(a) for a, b in zip(frames, frames[1:], strict=False)]
    return {
        "moves_per_s": moves / span_s,
        "fps": len(frames) / span_s,
        "frame_ms": statistics.median(gaps) if gaps else None,
        "lag_ms": statistics.median(lags) if lags else None,
        "render_ms": _median(frames, "render_ms"),
        "frames": frames,
        "server_cpu": cpu_server / wall_s,  # the server's process (in-process: with Selenium's client too)
        "browser_cpu": cpu_browser / wall_s,  # Chromium's processes and chromedriver
    }


def _median(entries: list[dict], key: str) -> float | None:
    values = [e[key] for e in entries if e.get(key) is not None]
    return statistics.median(values) if values else None


def breakdown(entries: list[dict]) -> dict:
    """Medians of where the previews' time went: the server's figures and the page's."""
    for e in entries:
        e["to_server_ms"] = e["arrivedAt"] - e["inputAt"] - e["server_ms"]  # input → sent, the socket both ways
        e["page_ms"] = shown(e) - e["arrivedAt"]  # decode and draw
    keys = ("idle_ms", "wait_ms", "march_ms", "shade_ms", "render_ms", "encode_ms", "cpu_ms", "to_server_ms", "page_ms")
    return {key: _median(entries, key) for key in keys}


def run(
    quick: bool = False,
    log=print,
    trials: int | None = None,
    seconds: float | None = None,
    own_process: bool = True,
) -> list[Table]:
    """The table: per scene, slider → preview latencies and the orbit's frame rate, with the load."""
    columns = [
        Column("scene", "scene"),
        Column("preview", "preview"),
        Column("slider_ms", "slider→preview ms (median)", ".0f"),
        Column("slider_p90_ms", "p90", ".0f"),
        Column("slider_render_ms", "its render ms", ".0f"),
        Column("fps", "orbit frames/s", ".1f"),
        Column("moves_per_s", "mouse moves/s", ".0f"),
        Column("frame_ms", "ms between frames", ".0f"),
        Column("lag_ms", "input→frame ms", ".0f"),
        Column("orbit_render_ms", "frame render ms", ".0f"),
        Column("goal", "goal met"),
        Column("load", "load (1 min)"),
    ]
    parts = [
        Column("scene", "scene"),
        Column("input", "input"),
        Column("idle_ms", "worker idle ms", ".0f"),
        Column("wait_ms", "queued ms", ".0f"),
        Column("march_ms", "march ms", ".0f"),
        Column("shade_ms", "shade ms", ".0f"),
        Column("render_ms", "render ms", ".0f"),
        Column("encode_ms", "image bytes ms", ".1f"),
        Column("cpu_ms", "server CPU ms/frame", ".0f"),
        Column("to_server_ms", "input, socket ms", ".0f"),
        Column("page_ms", "decode, draw ms", ".0f"),
        Column("cpu_share", "CPU cores: server / browser", ""),
    ]
    title = "fsurf view in headless Chromium: slider and orbit at a 256² preview"
    split_title = "Where a preview's time goes (medians per frame)"
    found = browser.find()
    if isinstance(found, str):
        skipped = f"skipped: {found}"
        return [Table(title, columns, skipped=skipped), Table(split_title, parts, skipped=skipped)]
    trials = trials or (4 if quick else 15)
    seconds = seconds or (2.0 if quick else 5.0)
    rows, splits = [], []
    with served(own_process) as view, browser.chromium() as driver:
        for name, template in SCENES.items():
            before = load()
            log(f"{name}: loading (the first render compiles its kernels)")
            open_scene(driver, view, template.format(n=SIZE))
            slider_previews(driver, PARAMETER[name], 2)  # warm: the preview size's first render
            log(f"{name}: {trials} slider steps")
            answers = slider_previews(driver, PARAMETER[name], trials)
            latencies = sorted(shown(e) - e["inputAt"] for e in answers)
            renders = [e["render_ms"] for e in answers]
            log(f"{name}: orbiting for {seconds:g} s")
            dragged = orbit(driver, view, seconds)
            median = statistics.median(latencies) if latencies else None
            met = median is not None and median <= GOAL_MS and dragged["fps"] >= GOAL_FPS
            rows.append(
                {
                    "scene": name,
                    "preview": f"{viewer.PREVIEW_SIDE}²",
                    "slider_ms": median,
                    "slider_p90_ms": latencies[int(0.9 * (len(latencies) - 1))] if latencies else None,
                    "slider_render_ms": statistics.median(renders) if renders else None,
                    "fps": dragged["fps"],
                    "moves_per_s": dragged["moves_per_s"],
                    "frame_ms": dragged["frame_ms"],
                    "lag_ms": dragged["lag_ms"],
                    "orbit_render_ms": dragged["render_ms"],
                    "goal": "yes" if met else "no",
                    "load": f"{before} → {load()}",
                }
            )
            splits.append({"scene": name, "input": "slider", **breakdown(answers)})
            cpu_share = f"{dragged['server_cpu']:.2f} / {dragged['browser_cpu']:.2f}"
            splits.append({"scene": name, "input": "orbit", **breakdown(dragged["frames"]), "cpu_share": cpu_share})
    notes = [
        f"Full images {SIZE}², previews {viewer.PREVIEW_SIDE}² at aa 1; goal: ≤ {GOAL_MS:.0f} ms from a slider step "
        f"to its preview, ≥ {GOAL_FPS:.0f} frames/s while dragging (mouse moves at {MOVE_HZ:.0f} Hz).",
        "Times are the page's: the input event's timeStamp to the animation frame that draws the decoded preview; "
        "'its render' is the server's render_scene alone; the rest is the socket, the image's bytes (a preview's "
        "raw rows), drawing, and waiting for the worker (the second table).",
        f"{trials} slider steps and a {seconds:g} s drag per scene; Chromium, the server and the renders share the "
        "machine's cores with whatever else runs (the load column).",
    ]
    where = "its own process" if own_process else "this process, beside Selenium's client"
    where_notes = [
        "worker idle: from the worker's previous job to this one; "
        "queued: the request waited for the worker's previous render; render = march + shade + the rest of "
        "render_scene; server CPU: its process's CPU time (all its threads) from the worker taking the request to "
        "the render's end, plus the image bytes' on its own thread (the former includes the previous frame's where the "
        f"two overlapped; the server ran in {where}); input, socket: the page's input "
        "to the image's arrival less the server's time; decode, draw: arrival to the frame that draws it.",
        "CPU cores: CPU seconds per second of the drag, of the server's process and of Chromium's processes with "
        "chromedriver (which relays each mouse move); the machine has 2.",
    ]
    return [Table(title, columns, rows, notes), Table(split_title, parts, splits, where_notes)]


def server_frames(frames: int = 20, log=print) -> list[Table]:
    """The server's work for one preview frame, without a browser: view_scene, render_scene and the image's bytes,
    as the worker does them for an orbiting camera and a moving parameter; CPU time (this process, every thread) and
    wall time per frame, medians after three warm frames. After the first frame the equation's packet kernel is
    asked for (and waited for), as the server does (fsurf.ui.view.PacketPath)."""
    from pathlib import Path

    from fsurf.march import packets
    from fsurf.render import render_scene

    marched = []  # frames marched in packets of rays
    real_march = packets.march

    def counted(*args, **kw):
        marched.append(1)
        return real_march(*args, **kw)

    columns = [
        Column("scene", "scene"),
        Column("method", "preview method"),
        Column("packets", "in packets"),
        Column("cpu_ms", "CPU ms/frame", ".0f"),
        Column("wall_ms", "wall ms/frame", ".0f"),
        Column("bytes_ms", "image bytes CPU ms", ".1f"),
        Column("load", "load (1 min)"),
    ]
    distances = {"eggcrate": 20.0, "torus": 6.0}
    rows = []
    path = viewer.PacketPath()
    path.start()  # where this machine lacks the packet marcher: compiled in a child process, waited for below
    for name, template in SCENES.items():
        before = load()
        text = template.format(n=SIZE)
        parsed = viewer.parse_script(text, Path.cwd(), False)
        value = parsed.scene.env.parameters[PARAMETER[name]]
        cpu, wall, encoded = [], [], []
        log(f"{name}: {frames} preview frames on the server alone")
        for step in range(frames + 3):
            camera = {"theta": 25.0 + 3 * step, "phi": -30.0, "distance": distances[name], "look_at": (0.0, 0.0, 0.0)}
            request = viewer.Request(
                "render", step, text, {**camera, "fov": 40.0}, {PARAMETER[name]: value + 0.001 * step}, "preview"
            )
            cpu_start, start = time.process_time(), time.perf_counter()
            scene = viewer.view_scene(parsed.scene, request, viewer.Limits())
            packets.march = counted
            try:
                result = render_scene(scene)
            finally:
                packets.march = real_march
            encoding = time.process_time()
            viewer.page_image(result.rgba, "preview")
            if step == 0:
                path.after_image(scene)
                path.wait()
            if step == 2:
                marched.clear()
            if step >= 3:
                encoded.append(1000 * (time.process_time() - encoding))
                cpu.append(1000 * (time.process_time() - cpu_start))
                wall.append(1000 * (time.perf_counter() - start))
        rows.append(
            {
                "scene": name,
                "method": scene.method,
                "packets": f"{len(marched)} of {frames}",
                "cpu_ms": statistics.median(cpu),
                "wall_ms": statistics.median(wall),
                "bytes_ms": statistics.median(encoded),
                "load": f"{before} → {load()}",
            }
        )
    path.stop()
    notes = [
        f"{frames} frames of {viewer.PREVIEW_SIDE}² per scene, each of a new camera and parameter value; in packets: "
        "the frames the robust march stepped in packets of rays (fsurf.march.packets), once the equation's packet "
        "kernel was compiled after its first frame, as fsurf view does."
    ]
    return [Table("fsurf view's server alone: one preview frame", columns, rows, notes)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.view", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and a shorter drag")
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    parser.add_argument("--in-process", action="store_true", help="serve from a thread of this process")
    parser.add_argument("--server", action="store_true", help="only the server's work per preview frame, no browser")
    args = parser.parse_args(argv)
    say = lambda *a: print(*a, file=sys.stderr)  # noqa: E731
    if args.server:
        tables = server_frames(frames=8 if args.quick else 20, log=say)
    else:
        tables = run(quick=args.quick, log=say, own_process=not args.in_process)
    for table in tables:
        print(markdown(table) if args.markdown else text(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
