"""fsurf view in a real browser: type, drag, wheel, double-click, slide, and compare with `fsurf render`.

Headless Chromium (Debian's chromium and chromium-driver; .ci/run installs
them) driven by Selenium's WebDriver with real input events. Each image the
page shows is compared with what `fsurf render` writes for the same scene
and camera: the PNG the image element holds, pixel for pixel, and a
screenshot of the element against that PNG drawn over the page's background.
"""

import json
import time
import urllib.parse
from pathlib import Path

import numpy as np
import pytest
from helpers.view import cli_render, png_pixels, same_image

from bench import browser
from fsurf.errors import FsurfError
from fsurf.scene import scene_from_text
from fsurf.ui import view as viewer

FOUND = browser.find()
pytestmark = pytest.mark.skipif(isinstance(FOUND, str), reason=f"no browser for fsurf view's tests: {FOUND}")

ROOT = Path(__file__).resolve().parents[2]
SPHERE = "r := 2\nx^2 + y^2 + z^2 = r^2\nbounds -3:3\nsize 320x240"
STAGE = (0x28, 0x2C, 0x34)  # the stage's background, --panel in view.css


@pytest.fixture(scope="module")
def view():
    with viewer.running() as v:
        yield v


@pytest.fixture(scope="module")
def downloads(tmp_path_factory):
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="module")
def driver(downloads):
    with browser.chromium(downloads=str(downloads)) as d:
        yield d


@pytest.fixture
def page(driver, view):
    """Open the page with a script (and optionally camera/params) in its address; fails on any console error."""
    driver.get_log("browser")

    def open_page(script=None, **fragment):
        if script is not None:
            fragment["script"] = script
        driver.get("about:blank")
        driver.get(view.url + ("#" + urllib.parse.urlencode(fragment) if fragment else ""))
        return browser.settle(driver)

    yield open_page
    errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE" and "favicon" not in e["message"]]
    assert not errors, errors


def screenshot_of_image(driver) -> np.ndarray:
    """The image element as the browser draws it: (H, W, 3) 8-bit sRGB."""
    return _decode_8bit(driver.find_element("id", "image").screenshot_as_png)[..., :3]


def _decode_8bit(data: bytes) -> np.ndarray:
    """PNG bytes → the stored 8-bit values, (H, W, C), no colour conversion."""
    import tempfile

    import OpenImageIO as oiio

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "image.png"
        path.write_bytes(data)
        inp = oiio.ImageInput.open(str(path))
        try:
            return np.asarray(inp.read_image(oiio.UINT8))
        finally:
            inp.close()


def over_stage(png: bytes) -> np.ndarray:
    """The PNG drawn over the stage's colour as a browser composites it (in sRGB values): (H, W, 3) floats."""
    rgba = _decode_8bit(png).astype(np.float64)
    alpha = rgba[..., 3:] / 255
    return rgba[..., :3] * alpha + np.array(STAGE) * (1 - alpha)


def assert_page_draws_what_fsurf_render_writes(driver, tmp_path, script, state):
    """The shown PNG equals `fsurf render` at the page's camera and parameters; so does the element's screenshot."""
    png = browser.shown_png(driver)
    values = "".join(f"\n{name} := {value!r}" for name, value in state["params"].items())
    expected = cli_render(script + values, tmp_path / "cli.png", camera=state["camera"])
    assert same_image(png_pixels(png), expected)
    shot = screenshot_of_image(driver).astype(np.float64)
    drawn = over_stage((tmp_path / "cli.png").read_bytes())
    assert shot.shape == drawn.shape
    assert np.mean(np.abs(shot - drawn) > 3) < 0.002, np.abs(shot - drawn).max()
    return png


def test_typing_an_equation_draws_it(driver, page, tmp_path):
    from selenium.webdriver.common.keys import Keys

    page("x^2 + y^2 + z^2 = 1\nsize 96x96")
    editor = driver.find_element("id", "script")
    editor.send_keys(Keys.CONTROL, "a")
    editor.send_keys(Keys.DELETE)
    script = "a := 0.3\nsin(x) sin(y) sin(z) = a - 0.35\nsize 200x160"
    editor.send_keys(script)
    browser.wait(driver, f"return window.fsurfView.state.script === {json.dumps(script)}")
    state = browser.settle(driver)
    assert state["camera"] is None  # the script's own camera
    assert_page_draws_what_fsurf_render_writes(driver, tmp_path, script, state)
    classes = driver.execute_script(
        "return [...document.querySelectorAll('#backdrop span')].map((s) => s.className + ':' + s.textContent)"
    )
    assert "nb:sin" in classes and "nv:a" in classes and "vm:x" in classes and "m:0.35" in classes
    assert driver.find_element("id", "slider-a").get_attribute("value") == "0.3"


def test_dragging_orbits_the_camera(driver, page, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains

    before = page(SPHERE)
    start = before["info"]["camera"]
    image = driver.find_element("id", "image")
    width = image.size["width"]
    count_repaints = "window.repaints = 0; new MutationObserver(() => window.repaints++).observe(document.getElementById('backdrop'), {childList: true});"  # noqa: E501
    driver.execute_script(count_repaints)
    actions = ActionChains(driver, duration=20)
    actions.move_to_element(image).click_and_hold()
    for _ in range(6):
        actions.move_by_offset(10, -5)
    actions.release().perform()
    state = browser.settle(driver)
    turned = state["camera"]
    k = 180 / width
    assert turned["theta"] == pytest.approx(start["theta"] - 60 * k)
    assert turned["phi"] == pytest.approx(start["phi"] + 30 * k)
    assert turned["distance"] == start["distance"] and turned["look_at"] == start["look_at"]
    assert any(entry["quality"] == "preview" for entry in driver.execute_script("return window.fsurfView.log"))
    assert driver.execute_script("return window.repaints") == 0  # the editor is left alone while frames stream
    assert_page_draws_what_fsurf_render_writes(driver, tmp_path, SPHERE, state)


def test_a_preview_is_drawn_from_its_raw_rows_as_fsurf_render_draws_it(driver, page, tmp_path):
    """A drag's previews arrive as raw 8-bit rows (no PNG) and the canvas shows them: read back from the canvas
    as it was drawn, a preview is `fsurf render`'s PNG at the preview's size, camera and method."""
    page(SPHERE)
    keep_first_preview = """
        const put = CanvasRenderingContext2D.prototype.putImageData;
        window.drawnPreview = null;
        CanvasRenderingContext2D.prototype.putImageData = function (data, x, y) {
            put.call(this, data, x, y);
            if (window.drawnPreview === null) {
                const back = this.getImageData(0, 0, data.width, data.height).data;
                window.drawnPreview = {width: data.width, height: data.height,
                                       bytes: btoa(Array.from(back, (b) => String.fromCharCode(b)).join(""))};
            }
        };"""
    driver.execute_script(keep_first_preview)  # from now on: the page's own previews were drawn before
    image = driver.find_element("id", "image")
    driver.execute_script("arguments[0].dispatchEvent(new WheelEvent('wheel', {deltaY: 120, bubbles: true}))", image)
    browser.settle(driver)
    drawn = driver.execute_script("return window.drawnPreview")
    assert drawn is not None, "no preview was drawn from raw rows"
    entry = [e for e in driver.execute_script("return window.fsurfView.log") if e["quality"] == "preview"][-1]
    assert entry["encoding"] == "rgba" and (drawn["width"], drawn["height"]) == (entry["width"], entry["height"])
    import base64

    shown = np.frombuffer(base64.b64decode(drawn["bytes"]), dtype=np.uint8).reshape(entry["height"], entry["width"], 4)
    script = SPHERE + "\nmethod robust\nset skip_empty=0"
    cli_render(script, tmp_path / "p.png", camera=entry["camera"], size=(entry["width"], entry["height"]), aa=1)
    expected = _decode_8bit((tmp_path / "p.png").read_bytes()).astype(np.int64)
    opaque = expected[..., 3] == 255
    assert opaque.mean() > 0.05 and np.array_equal(shown[..., 3] == 255, opaque)
    assert np.abs(shown[opaque].astype(np.int64) - expected[opaque]).max() <= 1


def test_the_wheel_zooms(driver, page, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains, ScrollOrigin

    before = page(SPHERE)
    image = driver.find_element("id", "image")
    ActionChains(driver).scroll_from_origin(ScrollOrigin.from_element(image), 0, 200).perform()
    state = browser.settle(driver)
    assert state["camera"]["distance"] == pytest.approx(before["info"]["camera"]["distance"] * np.exp(200 * 0.0015))
    assert_page_draws_what_fsurf_render_writes(driver, tmp_path, SPHERE, state)


def test_double_click_centres_on_the_surface(driver, page, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains

    page(SPHERE)
    image = driver.find_element("id", "image")
    ActionChains(driver).move_to_element_with_offset(image, 12, -9).double_click().perform()
    browser.wait(driver, "return window.fsurfView.state.camera")  # set once the server says where that is
    state = browser.settle(driver)
    look_at = np.array(state["camera"]["look_at"])
    assert np.linalg.norm(look_at) == pytest.approx(2, abs=1e-6)  # a point of the sphere r = 2
    assert look_at[0] > 0 and look_at[1] > 0  # right of and above the old centre, as clicked
    assert_page_draws_what_fsurf_render_writes(driver, tmp_path, SPHERE, state)


def test_a_slider_sets_its_parameter(driver, page, tmp_path):
    from selenium.webdriver.common.keys import Keys

    page(SPHERE)
    slider = driver.find_element("id", "slider-r")
    assert (slider.get_attribute("min"), slider.get_attribute("max")) == ("0", "4")
    slider.send_keys(*[Keys.ARROW_LEFT] * 150)  # 150 steps of 4/1000
    state = browser.settle(driver)
    assert state["params"]["r"] == pytest.approx(2 - 150 * 0.004)
    box = driver.find_element("css selector", ".slider input[type=number]")
    assert float(box.get_attribute("value")) == pytest.approx(state["params"]["r"])
    png = assert_page_draws_what_fsurf_render_writes(driver, tmp_path, SPHERE, state)
    assert not same_image(png_pixels(png), cli_render(SPHERE, tmp_path / "r2.png"))
    # the full image was asked for only once the newest preview was on screen (not while the page decoded it)
    *_, preview, full = driver.execute_script("return window.fsurfView.log")
    assert (preview["quality"], full["quality"]) == ("preview", "full") and full["id"] == preview["id"] + 1
    assert full["sentAt"] >= preview["shownAt"]


def test_errors_show_in_the_editor_with_the_caret(driver, page):
    script = "a := 1\nsin(x) + = a"
    page(script)
    box = driver.find_element("id", "error")
    assert box.is_displayed()
    with pytest.raises(FsurfError) as info:
        scene_from_text(script)
    assert box.text == str(info.value.located(script))
    marked = driver.execute_script("return [...document.querySelectorAll('#backdrop .bad')].map((s) => s.textContent)")
    assert marked == ["="]
    assert "stale" in driver.find_element("id", "image").get_attribute("class") or not driver.execute_script(
        "return window.fsurfView.state.shownId"
    )
    # fixing it clears the error
    from selenium.webdriver.common.keys import Keys

    editor = driver.find_element("id", "script")
    editor.send_keys(Keys.CONTROL, Keys.END, Keys.NULL, Keys.BACKSPACE * 5, "= a")
    browser.wait(driver, "return window.fsurfView.state.shownId > 0 && !window.fsurfView.state.error")
    assert not box.is_displayed()
    assert not driver.execute_script("return document.querySelectorAll('#backdrop .bad').length")


def test_data_files_outside_the_folder_are_refused_on_the_page(driver, page):
    page('fourier("/etc/passwd") = 0')
    assert "is an absolute path" in driver.find_element("id", "error").text


def test_the_address_restores_the_view(driver, page, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    page(SPHERE)
    image = driver.find_element("id", "image")
    drag = ActionChains(driver, duration=20).move_to_element(image).click_and_hold().move_by_offset(-40, 25)
    drag.release().perform()
    driver.find_element("id", "slider-r").send_keys(*[Keys.ARROW_RIGHT] * 40)
    state = browser.settle(driver)
    png = browser.shown_png(driver)
    address = driver.current_url
    assert "#script=" in address and "theta=" in address and "params=r" in address
    driver.get("about:blank")
    driver.get(address)
    restored = browser.settle(driver)
    assert restored["script"] == SPHERE
    assert restored["camera"] == state["camera"] and restored["params"] == state["params"]
    assert browser.shown_png(driver) == png
    assert driver.find_element("id", "slider-r").get_attribute("value") == str(state["params"]["r"])


def test_the_page_saves_image_and_script(driver, page, downloads, tmp_path):
    from fsurf import image

    page(SPHERE, theta="10", phi="-30", distance="12", look_at="0,0,0", fov="40")
    driver.find_element("id", "save-png").click()
    driver.find_element("id", "save-exr").click()
    driver.find_element("id", "save-script").click()
    names = ("scene.png", "scene.exr", "scene.fsurf")
    end = time.monotonic() + 300
    while not all((downloads / n).exists() for n in names) and time.monotonic() < end:
        time.sleep(0.1)
    time.sleep(0.5)  # Chromium renames the finished file into place
    assert (downloads / "scene.fsurf").read_text() == SPHERE
    camera = {"theta": 10.0, "phi": -30.0, "distance": 12.0, "look_at": [0.0, 0.0, 0.0], "fov": 40.0}
    expected = cli_render(SPHERE, tmp_path / "cli.png", camera=camera)
    assert same_image(image.read(downloads / "scene.png").pixels, expected)
    assert image.read(downloads / "scene.exr").channels[4] == "Z"
    mesh_button = driver.find_element("id", "save-mesh")
    assert mesh_button.is_displayed() == (viewer.find_mesher() is not None)


TRICKY = [
    "",
    "size 512x512; bounds -5:5, -5:5, -2:2; method robust",
    "sizes := 3\nx = size",
    "a := 1e-3; 2x^2 + 3 sin(x)(y - 1) = e",
    "g(u, v) := u^2 + v^2\ng(x, y) = z",
    ":save out.png\n  :help",
    'save "out dir/a.png"; save renders/b.png',
    'front "#ffcc00"; back gold # a comment\nbackground 0.1, 0.1, 0.2',
    "animate a from 0 to 1 ease in-out, theta from 0 to 360, frames 120; fps := 2",
    "orbit theta=30, phi=-20, distance=20; set max_steps=500, tol=1e-9 \\\n  x",
    "fourier(scan.npz, box=-1:1, periodic=true) = 0.5",
    "bounds none\nmethod certified\n'unclosed",
    "x ** 2 ;;  ü @ $ = y",
]


def test_the_page_highlights_as_the_repl(driver, page):
    """highlight.js and the REPL's Pygments lexer give every character the same class."""
    from pygments.token import STANDARD_TYPES

    from fsurf.ui.highlight import FsurfLexer

    page("x = 1")
    texts = TRICKY + [path.read_text() for path in sorted((ROOT / "gallery").glob("*.fsurf"))]
    lexer = FsurfLexer()
    for text in texts:
        expected = []
        for _, kind, value in lexer.get_tokens_unprocessed(text):
            expected += [STANDARD_TYPES[kind]] * len(value)
        got = driver.execute_script("return window.fsurfView.highlighter.classes(arguments[0])", text)
        assert got == expected, text


def test_the_benchmark_measures_both_scenes():
    """bench/view.py's table: a latency and a frame rate per scene (no time asserted: the machine is shared)."""
    from bench import view as bench_view

    table, where = bench_view.run(quick=True, log=lambda *a: None, trials=2, seconds=1.0, own_process=False)
    assert [row["scene"] for row in table.rows] == ["eggcrate", "torus"]
    for row in table.rows:
        assert row["slider_ms"] > 0 and row["slider_render_ms"] > 0 and row["fps"] > 0, row
        assert row["preview"] == "256²" and row["goal"] in ("yes", "no") and "cores" in row["load"]
    # where the time went: the server's own figures and the page's, for a slider step and a drag of each scene
    assert [(row["scene"], row["input"]) for row in where.rows] == [
        (scene, kind) for scene in ("eggcrate", "torus") for kind in ("slider", "orbit")
    ]
    for row in where.rows:
        assert row["march_ms"] > 0 and row["encode_ms"] > 0 and row["cpu_ms"] > 0 and row["page_ms"] >= 0, row
