"""fsurf view's server without a browser: the token, the page, the render socket, its limits and its refusals.

A websockets client speaks the page's protocol; images are compared with
what `fsurf render` writes for the same scene and camera. The browser's side
is tests/ui/test_view_browser.py.
"""

import contextlib
import dataclasses
import json
import math
import os
import socket
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from helpers.view import Client, cli_render, page_pixels, png_pixels, same_image
from websockets.exceptions import ConnectionClosed, InvalidStatus

from fsurf.camera import Orbit, Pinhole
from fsurf.errors import FsurfError
from fsurf.lang.meaning import fourier_files
from fsurf.render import render_scene
from fsurf.scene import scene_from_text
from fsurf.ui import view as viewer

SPHERE = "x^2 + y^2 + z^2 = 4\nbounds -3:3\nsize 48x40"
CAMERA = {"theta": 41.5, "phi": -12.25, "distance": 11.0, "look_at": [0.25, -0.5, 0.0], "fov": 35.0}


@pytest.fixture(scope="module")
def view():
    with viewer.running(limits=viewer.Limits(max_pixels=600 * 600, max_aa=3, max_seconds=60)) as v:
        yield v


@pytest.fixture
def client(view):
    with Client(view) as c:
        yield c


def get(url: str):
    """(status, headers, body) of a plain GET."""
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status, r.headers, r.read()
    except urllib.error.HTTPError as err:
        return err.code, err.headers, err.read()


# --- addresses and the token ---------------------------------------------------------


def test_binds_loopback_only(view):
    assert viewer.HOST == "127.0.0.1"
    assert view.sockets and {s.getsockname()[0] for s in view.sockets} == {"127.0.0.1"}
    assert view.url.startswith(f"http://127.0.0.1:{view.port}/?token=")


def test_the_page_needs_the_token(view):
    base = f"http://127.0.0.1:{view.port}"
    for path in (
        "/",
        "/?token=",
        "/?token=wrong" + view.token,
        "/static/view.js",
        f"/static/view.js?token={view.token}x",
    ):
        status, _, body = get(base + path)
        assert status == 403, path
        assert b"token" in body
    status, headers, body = get(view.url)
    assert status == 200
    assert headers["Content-Type"].startswith("text/html")
    assert "connect-src 'self'" in headers["Content-Security-Policy"]
    assert view.token.encode() in body and b"__TOKEN__" not in body and b"__WORDS__" not in body
    words = json.loads(body.split(b'id="words">')[1].split(b"</script>")[0])
    assert "sin" in words["functions"] and "orbit" in words["keywords"]
    for name, kind in (("view.js", "javascript"), ("highlight.js", "javascript"), ("view.css", "css")):
        status, headers, body = get(f"{base}/static/{name}?token={view.token}")
        assert status == 200 and kind in headers["Content-Type"] and body
    assert get(f"{base}/static/../view.py?token={view.token}")[0] == 404
    assert get(f"{base}/elsewhere?token={view.token}")[0] == 404


def test_the_socket_needs_the_token(view):
    for token in ("wrong", view.token[:-1], ""):
        with pytest.raises(InvalidStatus) as info:
            Client(view, token=token)
        assert info.value.response.status_code == 403
    # another site's page, knowing the token, still may not open it
    with pytest.raises(InvalidStatus) as info:
        Client(view, origin="http://evil.example")
    assert info.value.response.status_code == 403


def test_a_foreign_host_name_is_refused(view):
    request = urllib.request.Request(view.url, headers={"Host": f"rebound.example:{view.port}"})
    try:
        urllib.request.urlopen(request, timeout=30)
        status = 200
    except urllib.error.HTTPError as err:
        status = err.code
    assert status == 403


# --- rendering ---------------------------------------------------------------------------


def test_a_render_is_what_fsurf_render_writes(client, tmp_path):
    answer = client.render(SPHERE, camera=CAMERA)
    assert isinstance(answer, tuple), answer
    header, png = answer
    assert header["type"] == "image" and header["quality"] == "full"
    assert (header["width"], header["height"]) == (48, 40)
    expected = cli_render(SPHERE, tmp_path / "cli.png", camera=CAMERA)
    assert same_image(png_pixels(png), expected)
    # and the script's own camera when the page has none
    header, png = client.render(SPHERE)
    assert same_image(png_pixels(png), cli_render(SPHERE, tmp_path / "own.png"))
    assert not same_image(png_pixels(png), expected)


def test_the_scene_message_lists_parameters_and_camera(client):
    script = "r := 0.4\nq := 2\nk := 2q\n(x^2 + y^2 + z^2 + 1 - r^2)^2 = 4 (x^2 + y^2)\n"
    script += "orbit theta=25, phi=-35, distance=6\nsize 32x32"
    ident = client.send(script=script, quality="preview")
    _, seen = client.answer(ident)
    (scene,) = [m for m in seen if isinstance(m, dict) and m["type"] == "scene"]
    assert scene["id"] == ident
    sliders = {p["name"]: p for p in scene["parameters"]}
    assert set(sliders) == {"r", "q"}  # k := 2q is an expression, not a parameter
    assert sliders["r"] == {"name": "r", "value": 0.4, "lo": 0.0, "hi": 0.8, "declared": False, "used": True}
    assert sliders["q"]["used"] is False
    camera = scene["camera"]
    assert (camera["theta"], camera["phi"], camera["distance"], camera["exact"]) == (25, -35, 6, True)
    # the same script again: no second scene message
    _, seen = client.answer(client.send(script=script, quality="preview"))
    assert not [m for m in seen if isinstance(m, dict) and m["type"] == "scene"]


def test_parameter_values_from_the_page(client, tmp_path):
    script = "a := 0.3\nx^2 + y^2 + z^2 = 2 + a\nbounds -3:3\nsize 40x40"
    header, png = client.render(script, params={"a": 1.7, "gone": 3.0}, camera=CAMERA)
    expected = cli_render(script + "\na := 1.7", tmp_path / "a.png", camera=CAMERA)
    assert same_image(png_pixels(png), expected)
    assert not same_image(png_pixels(png), cli_render(script, tmp_path / "b.png", camera=CAMERA))


def test_a_preview_is_small_and_plain(client, tmp_path):
    script = "x^2 + y^2 + z^2 = 4\nbounds -3:3\nsize 512x384\naa 2"
    header, payload = client.render(script, camera=CAMERA, quality="preview")
    assert (header["width"], header["height"], header["encoding"]) == (256, 192, "rgba")
    expected = cli_render(script, tmp_path / "p.png", camera=CAMERA, size=(256, 192), aa=1)
    assert same_image(page_pixels(header, payload), expected)
    header, payload = client.render(script, camera=CAMERA, quality="full")
    assert header["encoding"] == "png" and payload.startswith(b"\x89PNG")


def test_a_preview_marches_robust_and_the_full_image_the_scenes_method(client, tmp_path):
    script = "sin(x) sin(y) sin(z) = -0.1\nbounds -5:5\nsize 64x48"
    header, payload = client.render(script, camera=CAMERA, quality="preview")
    assert header["method"] == "robust" and header["solver"].startswith("marching")
    expected = cli_render(script + "\nmethod robust\nset skip_empty=0", tmp_path / "r.png", camera=CAMERA)
    assert same_image(page_pixels(header, payload), expected)
    assert client.render(script, camera=CAMERA, quality="full")[0]["method"] == "certified"
    # a scene that names its method keeps it in previews too
    assert client.render(script + "\nmethod monotone", camera=CAMERA, quality="preview")[0]["method"] == "monotone"


def test_a_preview_refines_its_hits_to_a_preview_tolerance():
    """A preview's tol is PREVIEW_TOL of the scene's size (a 256² pixel spans about 1e-2 of it); the full image
    keeps the scene's, and a scene whose own tol is looser keeps that in previews too."""
    text = "sin(x) sin(y) sin(z) = -0.1\nbounds -5:5"
    base = scene_from_text(text)
    preview = viewer.view_scene(base, viewer.Request("render", 1, text, quality="preview"), viewer.Limits())
    full = viewer.view_scene(base, viewer.Request("render", 2, text, quality="full"), viewer.Limits())
    assert preview.march_settings().tol == pytest.approx(viewer.PREVIEW_TOL * base.size())
    assert full.march_settings().tol == base.march_settings().tol < preview.march_settings().tol
    loose = scene_from_text(text + "\nset tol=0.01")
    looser = viewer.view_scene(loose, viewer.Request("render", 3, text, quality="preview"), viewer.Limits())
    assert looser.march_settings().tol == 0.01


def test_a_slider_move_or_a_drag_neither_parses_nor_compiles(client, view, monkeypatch):
    """After a script's first preview, a new parameter value or camera renders with the same parsed scene and code."""
    from numba.core.dispatcher import Dispatcher

    from fsurf.kernels import cache

    script = "a := -0.1\nsin(x) sin(y) sin(z) = a\nbounds -5:5\nsize 64x48"
    assert client.render(script, camera=CAMERA, params={"a": -0.1}, quality="preview")[0]["type"] == "image"
    view.wait_for_packets()  # the packet kernel the first preview asked for (test_previews_march_in_packets...)
    calls = []

    def counting(name, function):
        return lambda *args, **kw: calls.append(name) or function(*args, **kw)

    monkeypatch.setattr(viewer, "parse_script", counting("parse", viewer.parse_script))
    monkeypatch.setattr(viewer, "parse", counting("parse", viewer.parse))
    monkeypatch.setattr(cache, "_import", counting("kernel", cache._import))  # generated code, loaded or compiled
    monkeypatch.setattr(Dispatcher, "compile", counting("numba", Dispatcher.compile))  # a new specialisation
    for step, value in enumerate((-0.05, 0.0, 0.05)):
        camera = {**CAMERA, "theta": CAMERA["theta"] + 7 * step}
        header, _ = client.render(script, camera=camera, params={"a": value}, quality="preview")
        assert header["type"] == "image" and header["camera"]["theta"] == camera["theta"]
    assert calls == []


def test_previews_march_in_packets_after_an_equations_first_image(client, view, monkeypatch):
    """The first preview of an equation asks for its packet kernel in the background; the next ones march with it."""
    from fsurf.march import packets

    asked, marched = [], []
    monkeypatch.setattr(
        packets, "compile_for_next_image", lambda s, real=packets.compile_for_next_image: asked.append(s) or real(s)
    )
    monkeypatch.setattr(packets, "march", lambda *a, real=packets.march, **k: marched.append(1) or real(*a, **k))
    script = "b := 0.1\nsin(x) sin(y) sin(z) = b\nbounds -5:5\nsize 40x32"
    assert client.render(script, camera=CAMERA, quality="preview")[0]["type"] == "image"
    view.wait_for_packets()  # the kernel is asked for once the image is sent, and compiles in the background
    assert [(s.equation.text, s.method) for s in asked] == [("sin(x) sin(y) sin(z) = b", "robust")]
    marched.clear()
    for theta in (50.0, 60.0):
        header, _ = client.render(script, camera={**CAMERA, "theta": theta}, params={"b": 0.2}, quality="preview")
        assert header["type"] == "image" and header["method"] == "robust"
    assert len(marched) == 2 and len(asked) == 1  # once per equation


def test_the_packet_marcher_compiles_in_a_child_where_the_machine_lacks_it(monkeypatch):
    """Where `fsurf warmup` has not run the packet marcher compiles in a child process; the kernels wait for it."""
    from fsurf.march import packets

    asked, children = [], []
    real_popen = viewer.subprocess.Popen

    def popen(*args, **kw):  # the child is real: it loads the packet marcher from numba's cache, or compiles it there
        children.append(real_popen(*args, **kw))
        return children[-1]

    monkeypatch.setattr(viewer.subprocess, "Popen", popen)
    monkeypatch.setattr(packets.ENTRY, "cached", lambda: bool(children) and children[0].poll() == 0)  # once it is done
    monkeypatch.setattr(packets, "compile_for_next_image", lambda scene: asked.append(scene) or False)
    path = viewer.PacketPath()
    scene = scene_from_text("sin(x) sin(y) sin(z) = -0.1; method robust; size 16x16")
    path.after_image(scene)
    assert asked == []  # no packet marcher yet: the kernel waits
    assert path.start()
    path.wait()
    path.stop()
    assert len(children) == 1 and packets.ENTRY.name in children[0].args[-1] and children[0].returncode == 0
    assert asked == [scene]
    assert not viewer.PacketPath().start()  # compiled: nothing to start


def test_errors_are_located_with_the_caret(client):
    script = "a := 1\nsin(x) + = a"
    message = client.render(script)
    assert message["type"] == "error"
    with pytest.raises(FsurfError) as info:
        scene_from_text(script)
    assert (message["line"], message["column"]) == (info.value.line, info.value.column) == (2, 10)
    assert message["text"] == str(info.value.located(script))
    assert message["text"].endswith("sin(x) + = a\n           ^")
    # a scene error without a place in the text still reads as one sentence
    message = client.render("size 8x8")
    assert message["type"] == "error" and message["message"] == "there is no equation to render yet"


def test_double_click_picks_the_surface_point(client):
    script = "x^2 + y^2 + z^2 = 4\nbounds -3:3\nsize 64x64"
    header, _ = client.render(script, camera=CAMERA)
    reply, _ = client.answer(client.send("pick", id=header["id"], u=0.5, v=0.5))
    assert reply["hit"] is True and reply["id"] == header["id"]
    point = np.array(reply["position"])
    assert abs(np.linalg.norm(point) - 2) < 1e-6  # on the sphere
    scene = dataclasses.replace(
        scene_from_text(script), camera=Orbit(**{**CAMERA, "look_at": tuple(CAMERA["look_at"])})
    )
    result = render_scene(scene)
    assert np.allclose(point, result.position[32, 32], atol=1e-9)
    assert reply["depth"] == pytest.approx(result.depth[32, 32])
    miss, _ = client.answer(client.send("pick", id=header["id"], u=0.0, v=0.0))
    assert miss["hit"] is False
    old, _ = client.answer(client.send("pick", id=10**9, u=0.5, v=0.5))
    assert old["hit"] is False and "no longer" in old["message"]


def test_saves_are_what_fsurf_render_writes(client, tmp_path):
    from fsurf import image

    (header, data), _ = client.answer(client.send("save", script=SPHERE, camera=CAMERA, format="exr"))
    assert header["type"] == "file" and header["name"] == "scene.exr" and header["mime"] == "image/x-exr"
    (tmp_path / "page.exr").write_bytes(data)
    saved = image.read(tmp_path / "page.exr")
    assert saved.channels[:5] == ["R", "G", "B", "A", "Z"]
    cli_render(SPHERE, tmp_path / "cli.exr", camera=CAMERA)
    assert image.compare(saved.pixels, image.read(tmp_path / "cli.exr").pixels, failthresh=1e-9).nfail == 0
    (header, data), _ = client.answer(client.send("save", script=SPHERE, camera=CAMERA, format="png"))
    (tmp_path / "page.png").write_bytes(data)
    assert image.read(tmp_path / "page.png").metadata["fsurf:equation"] == "x^2 + y^2 + z^2 = 4"


# --- safety --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, why",
    [
        ("/etc/passwd", "is an absolute path"),
        ("../data.npy", "climbs out with '..'"),
        ("sub/../../data.npy", "climbs out with '..'"),
        ("~/data.npy", "is an absolute path"),
    ],
)
def test_data_files_outside_the_folder_are_refused(client, view, name, why):
    script = f'a := 1\nfourier("{name}") = 0.5'
    message = client.render(script)
    assert message["type"] == "error"
    assert why in message["message"] and str(view.root) in message["message"]
    assert (message["line"], message["column"]) == (2, 9)


def test_a_link_out_of_the_folder_is_refused(tmp_path, monkeypatch):
    inside, outside = tmp_path / "served", tmp_path / "elsewhere"
    inside.mkdir()
    outside.mkdir()
    np.save(outside / "blob.npy", np.zeros((4, 4, 4)))
    (inside / "link.npy").symlink_to(outside / "blob.npy")
    monkeypatch.chdir(inside)
    problem = viewer.data_file_problem("link.npy", inside.resolve(), allow_absolute=False)
    assert problem and "is at" in problem and str(outside.resolve()) in problem


def test_data_files_inside_the_folder_render(tmp_path, monkeypatch):
    from fsurf.app.sampling import sample_to_file

    monkeypatch.chdir(tmp_path)
    (tmp_path / "data").mkdir()
    sample_to_file(scene_from_text("x^2 + y^2 + z^2 - 1\nbounds -1.5:1.5"), [12, 12, 12], "data/ball.npz")
    script = "fourier(data/ball.npz) = 0\nbounds -1.5:1.5\nsize 24x24"
    with viewer.running() as v, Client(v) as c:
        header, _ = c.render(script)
        assert header["type"] == "image"
        absolute = c.render(f'fourier("{tmp_path}/data/ball.npz") = 0\nbounds -1.5:1.5\nsize 24x24')
        assert absolute["type"] == "error" and "absolute path" in absolute["message"]
    # --data-root allows absolute names inside it, and still nothing outside
    with viewer.running(data_root=tmp_path / "data") as v, Client(v) as c:
        header, _ = c.render(f'fourier("{tmp_path}/data/ball.npz") = 0\nbounds -1.5:1.5\nsize 24x24')
        assert header["type"] == "image"
        outside = c.render('fourier("/etc/passwd") = 0')
        assert outside["type"] == "error" and "is at /etc/passwd" in outside["message"]


def test_fourier_files_lists_names_without_reading_them():
    text = 'g(u) := fourier("../a b.npy", box=-1:1)\nfourier( # a comment\n  /etc/passwd) + fourier(\\\n ~/x.npy) = 0'
    assert fourier_files(text) == [("../a b.npy", 1, 17), ("/etc/passwd", 3, 3), ("~/x.npy", 4, 2)]
    with pytest.raises(FsurfError):
        fourier_files("fourier(")


def test_oversized_images_and_aa_are_refused(client):
    message = client.render("x^2 + y^2 + z^2 = 4\nsize 5000x5000")
    assert message["type"] == "error"
    assert "5000x5000" in message["message"] and "--max-pixels" in message["message"]
    message = client.render("x^2 + y^2 + z^2 = 4\nsize 8x8\naa 4")
    assert message["type"] == "error" and "aa 4" in message["message"]
    # a preview of an oversized scene is refused too: the limit is on what the scene asks
    message = client.render("x^2 + y^2 + z^2 = 4\nsize 5000x5000", quality="preview")
    assert message["type"] == "error"


def test_a_render_past_the_time_limit_is_stopped():
    limits = viewer.Limits(max_seconds=1e-6)
    with viewer.running(limits=limits) as v, Client(v) as c:
        start = time.perf_counter()
        message = c.render("x^2 + y^2 + z^2 = 4\nsize 400x400")
        assert message["type"] == "error" and "took longer than" in message["message"]
        assert time.perf_counter() - start < 60
        again = c.render("x^2 + y^2 + z^2 = 4\nsize 300x300")  # and it still answers
        assert again["type"] == "error" and "took longer than" in again["message"]


GARBAGE = [
    b"\x00\xff\xfe binary",
    "not json",
    "[1, 2, 3]",
    "null",
    '{"type": 5}',
    '{"type": "render"}',
    '{"type": "render", "id": "one", "script": "x = 1"}',
    '{"type": "render", "id": 1}',
    '{"type": "render", "id": 1, "script": 7}',
    '{"type": "render", "id": 1, "script": "x = 1", "camera": [1]}',
    '{"type": "render", "id": 1, "script": "x = 1", "camera": {"theta": "a"}}',
    json.dumps({"type": "render", "id": 1, "script": "x = 1", "camera": {**CAMERA, "look_at": [1, 2]}}),
    '{"type": "render", "id": 1, "script": "x = 1", "params": {"a": NaN}}',
    '{"type": "render", "id": 1, "script": "x = 1", "params": [1]}',
    '{"type": "render", "id": 1, "script": "x = 1", "quality": "ultra"}',
    '{"type": "save", "id": 1, "script": "x = 1", "format": "../../etc/passwd"}',
    '{"type": "pick", "id": 1, "u": 2, "v": 0}',
    "[" * 100_000,
    json.dumps({"type": "render", "id": 1, "script": "x" * 300_000}),
]


def test_garbage_gets_an_error_reply_and_the_server_carries_on(client):
    for message in GARBAGE:
        client.socket.send(message)
        reply = client.recv(timeout=60)
        assert reply["type"] == "error" and reply["message"].startswith("bad message: "), message[:60]
    header, _ = client.render(SPHERE)
    assert header["type"] == "image"


def test_a_huge_message_closes_only_its_socket(view):
    with Client(view) as c:
        c.socket.send("x" * (4 * viewer.Limits().max_message + 10))
        with pytest.raises(ConnectionClosed) as info:
            while True:
                c.recv(timeout=60)
        assert info.value.rcvd.code == 1009  # message too big
    with Client(view) as c:
        assert c.render(SPHERE)[0]["type"] == "image"


def test_raw_garbage_on_the_port_does_not_stop_the_server(view):
    for junk in (b"\x16\x03\x01\x02\x00 not HTTP at all\r\n\r\n", b"GET / HTTP/1.1\r\n" + b"X: " + b"y" * 100_000, b""):
        with socket.create_connection(("127.0.0.1", view.port), timeout=30) as s:
            s.sendall(junk)
            s.shutdown(socket.SHUT_WR)
            with contextlib.suppress(OSError):  # whatever it answered, or not
                s.recv(1024)
    assert get(view.url)[0] == 200
    with Client(view) as c:
        assert c.render(SPHERE)[0]["type"] == "image"


# --- the worker: newest request wins, stale renders are cancelled -------------------------------


def test_a_newer_request_cancels_a_stale_full_render(client):
    # every pixel supersampled 3x3: seconds of marching on any machine (0.36 s a pass on an idle one)
    slow = "sin(x) sin(y) sin(z) = -0.1\nbounds -5:5\nsize 400x400\naa 3\nset adaptive_aa=0"
    first = client.send(script=slow, camera=CAMERA, quality="full")
    scene = client.recv()  # sent once the script is parsed, just before the render starts
    assert scene["type"] == "scene" and scene["id"] == first
    time.sleep(0.2)
    second = client.send(script=slow, camera={**CAMERA, "theta": 50.0}, quality="preview")
    answers = {}
    while len(answers) < 2:
        message = client.recv()
        header = message[0] if isinstance(message, tuple) else message
        answers[header["id"]] = header
    assert answers[first]["type"] == "cancelled"
    assert answers[second]["type"] == "image" and answers[second]["quality"] == "preview"


def test_the_script_compiles_before_the_page_asks(monkeypatch):
    """At start the worker renders the script once, so its kernels are compiled while the browser opens."""
    import importlib

    module = importlib.import_module("fsurf.render")  # the package binds fsurf.render to the function
    rendered = []
    real = module.render_scene
    monkeypatch.setattr(module, "render_scene", lambda scene, **kw: rendered.append(scene) or real(scene, **kw))
    script = "x^2 + y^2 + z^2 = 3.0625\nsize 16x16"
    with viewer.running(script) as v:
        deadline = time.time() + 300
        while v.renderer.done < 1 and time.time() < deadline:
            time.sleep(0.05)
        # with the scene's method (the full images') and the previews' (PREVIEW_METHOD)
        marched = [(s.equation.text, s.method) for s in rendered]
        assert marched == [("x^2 + y^2 + z^2 = 3.0625", "certified"), ("x^2 + y^2 + z^2 = 3.0625", "robust")]
        assert not v.pages


def test_the_next_render_starts_while_the_last_image_is_encoded(monkeypatch):
    """The image bytes and the send run beside the worker: a preview asked for meanwhile renders at once; requests that
    arrive during that render wait, and only the newest of them is rendered after it."""
    import importlib

    module = importlib.import_module("fsurf.render")
    rendering, encoding, release, second, hold = [], threading.Event(), threading.Event(), threading.Event(), []
    real_render, real_image = module.render_scene, viewer.page_image

    def render(scene, **kw):
        rendering.append(scene.env.parameters["a"])
        if scene.env.parameters["a"] == 1.1:  # the second request's render: held while newer ones arrive
            second.set()
            hold.append(release.wait(60))
        return real_render(scene, **kw)

    def slow_image(rgba, quality):
        if not release.is_set():
            encoding.set()
            release.wait(60)
        return real_image(rgba, quality)

    script = "a := 1.5\nx^2 + y^2 + z^2 = a^2\nbounds -3:3\nsize 24x24"
    with viewer.running(script) as v:
        deadline = time.time() + 300
        while v.renderer.done < 1 and time.time() < deadline:  # the start-up render, whose PNG nobody waits for
            time.sleep(0.05)
        monkeypatch.setattr(module, "render_scene", render)
        monkeypatch.setattr(viewer, "page_image", slow_image)
        with Client(v) as c:
            first = c.send(script=script, camera=CAMERA, params={"a": 1.0}, quality="preview")
            assert encoding.wait(60)  # the first image's bytes are being made, and held
            c.send(script=script, camera=CAMERA, params={"a": 1.1}, quality="preview")
            assert second.wait(10)  # rendered while the first image is still being encoded
            for a in (1.2, 1.3):  # while the second renders: 1.2 is dropped for 1.3
                last = c.send(script=script, camera=CAMERA, params={"a": a}, quality="preview")
            time.sleep(0.2)
            release.set()
            c.answer(last)
    images = [m[0]["id"] for m in c.received if isinstance(m, tuple)]
    assert images == [first, first + 1, last] and rendering == [1.0, 1.1, 1.3] and hold == [True]


class FakePage:
    def __init__(self):
        self.view = type("V", (), {"limits": viewer.Limits(max_seconds=30)})()
        self.sent = []

    def send_json(self, message):
        self.sent.append(message)


def test_the_renderer_drops_waiting_requests_and_lets_previews_finish():
    ran, started, release = [], threading.Event(), threading.Event()

    def run(job, check):
        started.set()
        release.wait(10)
        try:
            check(0.5)
        except viewer.Stale:
            ran.append(("cancelled", job.request.id))
            return
        ran.append(("done", job.request.id))

    renderer = viewer.Renderer(run)
    page = FakePage()
    request = viewer.Request("render", 1, "x = 1", quality="preview")
    renderer.submit(viewer.Job(request, page))
    started.wait(10)
    for ident in (2, 3, 4):  # while 1 runs: 2 and 3 are dropped for 4
        renderer.submit(viewer.Job(dataclasses.replace(request, id=ident), page))
    release.set()
    deadline = time.time() + 10
    while len(ran) < 2 and time.time() < deadline:
        time.sleep(0.01)
    assert ran == [("done", 1), ("done", 4)] and renderer.dropped == 2 and renderer.cancelled == 0
    # a full render is cancelled by any newer request of its page; a save is not
    ran.clear()
    started.clear()
    release.clear()
    renderer.submit(viewer.Job(dataclasses.replace(request, id=5, quality="full"), page))
    started.wait(10)
    renderer.submit(viewer.Job(dataclasses.replace(request, id=6, kind="save", format="png"), page))
    renderer.submit(viewer.Job(dataclasses.replace(request, id=7), page))
    release.set()
    while len(ran) < 3 and time.time() < deadline + 10:
        time.sleep(0.01)
    renderer.stop()
    assert ran[0] == ("cancelled", 5) and sorted(ran[1:]) == [("done", 6), ("done", 7)]


def test_a_failing_job_is_reported_and_the_worker_goes_on():
    calls = []

    def run(job, check):
        calls.append(job.request.id)
        if job.request.id == 1:
            raise RuntimeError("boom")

    renderer = viewer.Renderer(run)
    page = FakePage()
    renderer.submit(viewer.Job(viewer.Request("render", 1, "x = 1"), page))
    deadline = time.time() + 10
    while not page.sent and time.time() < deadline:
        time.sleep(0.01)
    renderer.submit(viewer.Job(viewer.Request("render", 2, "x = 1"), page))
    while len(calls) < 2 and time.time() < deadline:
        time.sleep(0.01)
    renderer.stop()
    assert calls == [1, 2] and page.sent[0]["type"] == "error" and "internal error" in page.sent[0]["message"]


# --- sliders, cameras and meshes -------------------------------------------------------------


def test_default_slider_ranges():
    assert viewer.slider_range(0.4, None) == {"lo": 0.0, "hi": 0.8, "declared": False}
    assert viewer.slider_range(-0.1, None) == {"lo": -0.2, "hi": 0.0, "declared": False}
    assert viewer.slider_range(0.0, None) == {"lo": -1.0, "hi": 1.0, "declared": False}


def test_a_declared_range_is_the_sliders(tmp_path):
    """`a := 0.3 in 0:1` spans its slider 0 to 1; a later `a := 0.5` without one drops it."""

    def sliders(script):
        return {s["name"]: s for s in viewer.parse_script(script, tmp_path, False).info["parameters"]}

    script = "a := 0.3 in 0:1\nb := 2\nx^2 + y^2 + z^2 = a + b\n"
    found = sliders(script)
    assert found["a"] == {"name": "a", "value": 0.3, "lo": 0.0, "hi": 1.0, "declared": True, "used": True}
    assert found["b"]["declared"] is False and (found["b"]["lo"], found["b"]["hi"]) == (0.0, 4.0)
    assert sliders(script + "a := 0.5\n")["a"]["declared"] is False


def test_a_pinhole_camera_becomes_the_same_orbit():
    pinhole = Pinhole(eye=(12.0, 9.0, 15.0), look_at=(1.0, -0.5, 0.5), fov=33.0)
    orbit = viewer.orbit_of(pinhole)
    assert orbit["exact"] is True
    as_orbit = Orbit(**{k: orbit[k] for k in ("theta", "phi", "distance", "fov")}, look_at=tuple(orbit["look_at"]))
    for a, b in zip(pinhole.basis(), as_orbit.basis(), strict=True):
        assert np.allclose(a, b, atol=1e-12)
    assert viewer.orbit_of(Pinhole(up=(0.0, 0.0, 1.0)))["exact"] is False
    assert viewer.orbit_of(Orbit(theta=10, phi=20, distance=3))["theta"] == 10


class FakeMesh:
    def __init__(self, scene, resolution):
        self.scene, self.resolution = scene, resolution

    def save(self, path):
        with open(path, "w") as fh:
            fh.write(f"solid {self.scene.equation.text} at {self.resolution}\n")


def test_mesh_saves_go_through_fsurfs_mesher(monkeypatch):
    calls = []

    def fake_mesh(scene, resolution=128, progress=None):
        calls.append(resolution)
        progress(1, 2)
        return FakeMesh(scene, resolution)

    monkeypatch.setattr(viewer, "find_mesher", lambda: fake_mesh)
    with viewer.running(name="ball") as v, Client(v) as c:
        assert c.hello["mesh_formats"] == list(viewer.MESH_TYPES)
        (header, data), _ = c.answer(c.send("save", script=SPHERE, format=".stl", resolution=64))
        assert header == {"type": "file", "id": header["id"], "name": "ball.stl", "mime": "model/stl"}
        assert data == b"solid x^2 + y^2 + z^2 = 4 at 64\n"
        too_fine, _ = c.answer(c.send("save", script=SPHERE, format=".stl", resolution=100_000))
        assert too_fine["type"] == "error" and "resolution" in too_fine["message"]
    assert calls == [64]


def test_a_real_mesh_downloads(client):
    import trimesh

    (header, data), _ = client.answer(client.send("save", script=SPHERE, format=".stl", resolution=16), timeout=600)
    assert header["type"] == "file" and header["name"].endswith(".stl")
    import io

    mesh = trimesh.load(io.BytesIO(data), file_type="stl")
    assert len(mesh.faces) > 0 and math.isclose(np.linalg.norm(mesh.vertices, axis=1).mean(), 2, rel_tol=0.05)


def test_the_wheel_ships_the_page(tmp_path):
    """A non-editable install has the page: hatchling puts fsurf/ui/static in the wheel."""
    import subprocess
    import sys
    import zipfile

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp_path), root],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    (wheel,) = tmp_path.glob("fsurf-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("index.html", *viewer.STATIC):
        assert f"fsurf/ui/static/{name}" in names
    assert "fsurf/ui/view.py" in names and "bench/view.py" in names and "bench/browser.py" in names


def test_the_package_ships_the_page():
    for name in ("index.html", *viewer.STATIC):
        assert viewer._static_file(name)
    assert "__TOKEN__" in viewer._static_file("index.html").decode()
    assert os.path.basename(viewer.__file__) == "view.py"


# --- the command -------------------------------------------------------------------------


def test_fsurf_view_serves_a_script_until_ctrl_c(tmp_path):
    import signal
    import subprocess
    import sys

    script = tmp_path / "ball.fsurf"
    script.write_text(SPHERE + "\n")
    process = subprocess.Popen(
        [sys.executable, "-m", "fsurf", "view", str(script), "--no-browser", "--max-aa", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        first = process.stdout.readline()
        assert first.startswith("fsurf view: http://127.0.0.1:"), first + process.stderr.read()
        url = first.split(": ", 1)[1].strip()
        assert get(url)[0] == 200
        port, token = int(url.split(":")[2].split("/")[0]), url.split("token=")[1]
        fake = type("View", (), {"port": port, "token": token})()
        with Client(fake) as c:
            assert c.hello["script"] == SPHERE + "\n" and c.hello["name"] == "ball"
            assert c.hello["limits"]["max_aa"] == 2
            assert c.render(SPHERE)[0]["type"] == "image"
    finally:
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    assert "fsurf view stopped" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["missing.fsurf"], "cannot read 'missing.fsurf'"),
        (["--token", "short"], "--token must be at least 16"),
        (["--max-pixels", "0"], "--max-pixels must be a positive number"),
        (["--data-root", "nowhere"], "--data-root must be a folder"),
        (["--port", "70000"], "--port must be from 0 to 65535"),
    ],
)
def test_fsurf_view_refuses_bad_options(tmp_path, args, message):
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "fsurf", "view", "--no-browser", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_fsurf_view_says_when_its_port_is_taken(tmp_path):
    import subprocess
    import sys

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = subprocess.run(
            [sys.executable, "-m", "fsurf", "view", "--no-browser", "--port", str(port)],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            timeout=120,
        )
    assert r.returncode == 2 and f"cannot serve on 127.0.0.1:{port}" in r.stderr, r.stderr


def test_the_benchmarks_server_frames():
    """`python -m bench.view --server`: the server's CPU and wall time per preview frame, without a browser."""
    from bench import view as bench_view

    (table,) = bench_view.server_frames(frames=1, log=lambda *a: None)
    assert [(row["scene"], row["method"]) for row in table.rows] == [("eggcrate", "robust"), ("torus", "robust")]
    assert all(row["cpu_ms"] > 0 and row["wall_ms"] > 0 and row["bytes_ms"] > 0 for row in table.rows)
    # the eggcrate's frames march in packets once its packet kernel is compiled; the torus is solved as a polynomial
    assert [row["packets"] for row in table.rows] == ["1 of 1", "0 of 1"]
