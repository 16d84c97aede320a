"""fsurf.image: files written whole or not at all, colour conventions, compare, preview."""

from __future__ import annotations

import errno
import os
import subprocess
import sys

import numpy as np
import pytest

from fsurf import image
from fsurf.colour import srgb_decode, srgb_encode
from fsurf.errors import FsurfError

CHANNELS_ALL = ["R", "G", "B", "A", "Z", "N.x", "N.y", "N.z", "P.x", "P.y", "P.z"]
METADATA = {
    "fsurf:equation": "sin(x) sin(y) sin(z) = -0.1; r = √(x²+y²) θ",
    "fsurf:camera": "eye=(12, 9, 15) look_at=(0, 0, 0) fov=40",
    "fsurf:settings": '{"method": "robust", "bounds": [-5, 5]}',
    "fsurf:version": "0.1.0",
    "Software": "fsurf 0.1.0",
    "ImageDescription": "an egg crate\nsecond line",
}


def raw_pixels(path, fmt="uint8"):
    """The values stored in the file, with no alpha or colour conversion."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    try:
        return inp.read_image(fmt)
    finally:
        inp.close()


def premultiplied(h=6, w=8, seed=0):
    rng = np.random.default_rng(seed)
    colour = rng.random((h, w, 3), dtype=np.float32)
    alpha = rng.random((h, w, 1), dtype=np.float32)
    alpha[0, 0] = 0.0
    alpha[0, 1] = 1.0
    return np.concatenate([colour * alpha, alpha], axis=2)


def render_like(h=5, w=7, seed=1):
    """rgba, depth, normal, position as a render gives them (no hit in a corner)."""
    rng = np.random.default_rng(seed)
    rgba = premultiplied(h, w, seed)
    depth = rng.uniform(1, 30, (h, w))
    normal = rng.normal(size=(h, w, 3))
    position = rng.normal(size=(h, w, 3)) * 5
    miss = np.zeros((h, w), bool)
    miss[:2, :3] = True
    rgba[miss] = 0
    depth[miss] = np.inf
    normal[miss] = np.nan
    position[miss] = np.nan
    return rgba, depth, normal, position, miss


def leftovers(folder, keep):
    return sorted(set(os.listdir(folder)) - set(keep))


# --- PNG --------------------------------------------------------------------


def test_png_round_trip(tmp_path):
    rgba = premultiplied()
    path = tmp_path / "out.png"
    image.write(path, rgba)
    got = image.read(path)
    assert got.channels == ["R", "G", "B", "A"]
    assert got.pixels.dtype == np.float32 and got.pixels.shape == rgba.shape
    np.testing.assert_allclose(got.pixels, rgba, atol=0.01)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"sRGB" in path.read_bytes()[:100]  # tagged as sRGB
    assert leftovers(tmp_path, ["out.png"]) == []


def test_png_stores_straight_srgb_alpha_once(tmp_path):
    # premultiplied linear (0.25, 0.1, 0, 0.5) is straight linear (0.5, 0.2, 0)
    rgba = np.array([[[0.25, 0.1, 0.0, 0.5], [1, 1, 1, 1], [0, 0, 0, 0], [0.5, 0.5, 0.5, 1]]], np.float32)
    path = tmp_path / "alpha.png"
    image.write(path, rgba)
    stored = raw_pixels(path).tolist()
    assert round(255 * float(srgb_encode(0.5))) == 188
    assert stored == [[[188, 124, 0, 128], [255, 255, 255, 255], [0, 0, 0, 0], [188, 188, 188, 255]]]
    back = image.read(path).pixels[0, 0]
    np.testing.assert_allclose(back, [0.25, 0.1, 0.0, 0.5], atol=0.005)


def test_png_with_render_channels_keeps_rgba_only(tmp_path):
    rgba, depth, normal, position, _ = render_like()
    image.write(tmp_path / "r.png", rgba, depth=depth, normal=normal, position=position)
    assert image.read(tmp_path / "r.png").channels == ["R", "G", "B", "A"]


def test_extension_is_case_insensitive(tmp_path):
    image.write(tmp_path / "OUT.PNG", premultiplied())
    assert (tmp_path / "OUT.PNG").read_bytes()[:4] == b"\x89PNG"
    image.write(tmp_path / "x.TIFF", premultiplied())
    assert image.read(tmp_path / "x.TIFF").channels == ["R", "G", "B", "A"]


# --- EXR --------------------------------------------------------------------


def test_exr_round_trip_with_depth_normal_position(tmp_path):
    rgba, depth, normal, position, miss = render_like()
    path = tmp_path / "out.exr"
    image.write(path, rgba, depth=depth, normal=normal, position=position)
    got = image.read(path)
    assert got.channels == CHANNELS_ALL
    px = got.pixels
    assert px.dtype == np.float32
    np.testing.assert_array_equal(px[..., :4], rgba)  # float32, exact
    np.testing.assert_array_equal(px[..., 4], depth.astype(np.float32))  # inf kept
    assert np.all(np.isinf(px[miss, 4]))
    np.testing.assert_array_equal(px[..., 5:8], np.where(miss[..., None], 0, normal).astype(np.float32))
    np.testing.assert_array_equal(px[..., 8:11], np.where(miss[..., None], 0, position).astype(np.float32))
    assert got.metadata["compression"] == "zip"


def test_exr_channels_follow_what_is_given(tmp_path):
    rgba, depth, _, position, _ = render_like()
    image.write(tmp_path / "a.exr", rgba)
    assert image.read(tmp_path / "a.exr").channels == ["R", "G", "B", "A"]
    image.write(tmp_path / "b.exr", rgba, depth=depth, position=position)
    assert image.read(tmp_path / "b.exr").channels == ["R", "G", "B", "A", "Z", "P.x", "P.y", "P.z"]


def test_wrong_shapes_are_programming_errors(tmp_path):
    with pytest.raises(ValueError):
        image.write(tmp_path / "a.png", np.zeros((4, 4, 3), np.float32))
    with pytest.raises(ValueError):
        image.write(tmp_path / "a.exr", np.zeros((4, 4, 4), np.float32), depth=np.zeros((4, 5)))
    assert os.listdir(tmp_path) == []


# --- metadata ---------------------------------------------------------------


@pytest.mark.parametrize("ext", [".png", ".exr"])
def test_metadata_round_trips(tmp_path, ext):
    path = tmp_path / f"meta{ext}"
    image.write(path, premultiplied(), metadata={**METADATA, "fsurf:width": 512, "fsurf:scale": 1.5})
    md = image.read(path).metadata
    for key, value in METADATA.items():
        assert md[key] == value
    if ext == ".exr":  # EXR keeps the type
        assert md["fsurf:width"] == 512 and md["fsurf:scale"] == 1.5
    else:  # PNG text chunks hold text
        assert md["fsurf:width"] == "512" and md["fsurf:scale"] == "1.5"
    assert all(isinstance(v, (str, int, float)) for v in md.values())


# --- TIFF and JPEG ----------------------------------------------------------


def test_tiff_is_16_bit_srgb_straight_alpha(tmp_path):
    rgba = premultiplied()
    path = tmp_path / "out.tif"
    image.write(path, rgba, metadata={"Software": "fsurf"})
    stored = raw_pixels(path, "uint16")
    assert stored[0, 1, 3] == 65535 and stored[0, 0].tolist() == [0, 0, 0, 0]
    straight = rgba[0, 1, :3] / rgba[0, 1, 3]
    np.testing.assert_array_equal(stored[0, 1, :3], np.floor(srgb_encode(straight) * 65535 + 0.5))
    got = image.read(path)
    np.testing.assert_allclose(got.pixels, rgba, atol=1e-4)
    assert got.metadata["Software"] == "fsurf"


def test_jpeg_is_over_white_without_alpha(tmp_path):
    rgba = np.zeros((16, 16, 4), np.float32)
    rgba[:, :8] = [0.25, 0.1, 0.05, 0.5]  # half-covered: over white is (0.75, 0.6, 0.55)
    path = tmp_path / "out.jpeg"
    image.write(path, rgba)
    got = image.read(path)
    assert got.channels == ["R", "G", "B"]
    np.testing.assert_allclose(got.pixels[4, 2], [0.75, 0.6, 0.55], atol=0.02)  # JPEG is lossy
    np.testing.assert_allclose(got.pixels[4, 13], [1, 1, 1], atol=0.01)


def test_jpeg_of_a_scene_with_a_background_keeps_it(tmp_path):
    import fsurf

    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=24, height=24, bounds=(-2, 2), background=(0.1, 0.2, 0.3))
    r.save(tmp_path / "bg.jpg")
    corner = image.read(tmp_path / "bg.jpg").pixels[0, 0]
    np.testing.assert_allclose(corner, srgb_decode(np.array([0.1, 0.2, 0.3])), atol=0.01)


def test_exr_carries_evaluations_per_pixel(tmp_path):
    import fsurf

    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=24, height=20, bounds=(-2, 2), settings={"polynomial": 0})
    r.save(tmp_path / "e.exr")
    got = image.read(tmp_path / "e.exr")
    assert "evals" in got.channels
    np.testing.assert_array_equal(got.pixels[..., got.channels.index("evals")], r.evals)
    assert r.evals.shape == (20, 24) and r.evals.max() > 0 and (r.evals[0, 0] == 0)  # the corner misses the box


# --- errors and atomicity ---------------------------------------------------


def test_unknown_extension(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FsurfError) as err:
        image.write("out.bmpx", premultiplied())
    assert err.value.message == "cannot write 'out.bmpx': unknown image format '.bmpx' (use .png, .exr, .tif or .jpg)"
    with pytest.raises(FsurfError, match="no file extension"):
        image.write("out", premultiplied())
    assert os.listdir(tmp_path) == []


def test_missing_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FsurfError) as err:
        image.write("a/b/out.png", premultiplied())
    assert err.value.message == "cannot write 'a/b/out.png': folder 'a/b' does not exist"
    assert os.listdir(tmp_path) == []


def test_folder_that_is_a_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a").write_text("not a folder")
    with pytest.raises(FsurfError, match="folder 'a' is not a folder"):
        image.write("a/out.png", premultiplied())


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores folder permissions")
def test_read_only_folder(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(FsurfError, match="permission denied"):
            image.write(folder / "out.png", premultiplied())
        assert os.listdir(folder) == []
    finally:
        folder.chmod(0o700)


@pytest.fixture
def old_target(tmp_path):
    target = tmp_path / "out.png"
    target.write_bytes(b"old content")
    return target


def test_failed_rename_keeps_old_file(old_target, monkeypatch):
    def refuse(src, dst):
        raise PermissionError(errno.EACCES, "Permission denied", str(dst))

    monkeypatch.setattr(image.os, "replace", refuse)
    with pytest.raises(FsurfError) as err:
        image.write(old_target, premultiplied())
    assert err.value.message == f"cannot write '{old_target}': permission denied"
    assert old_target.read_bytes() == b"old content"
    assert leftovers(old_target.parent, ["out.png"]) == []


def test_oiio_write_error_keeps_old_file(old_target, monkeypatch):
    import OpenImageIO as oiio

    monkeypatch.setattr(oiio.ImageOutput, "write_image", lambda self, pixels: False)
    with pytest.raises(FsurfError, match=r"^error: cannot write '.*out\.png': write failed"):
        image.write(old_target, premultiplied())
    assert old_target.read_bytes() == b"old content"
    assert leftovers(old_target.parent, ["out.png"]) == []


def test_disk_full_keeps_old_file(old_target, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(image.os, "fsync", full)  # the hidden file has data by now
    with pytest.raises(FsurfError) as err:
        image.write(old_target, premultiplied())
    assert err.value.message == f"cannot write '{old_target}': no space left on the disk"
    assert old_target.read_bytes() == b"old content"
    assert leftovers(old_target.parent, ["out.png"]) == []


def test_interrupt_while_copying_cleans_up_and_propagates(old_target, monkeypatch):
    def half_then_interrupt(src, dst, length=0):
        dst.write(src.read(20))
        raise KeyboardInterrupt

    monkeypatch.setattr(image.shutil, "copyfileobj", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        image.write(old_target, premultiplied())
    assert old_target.read_bytes() == b"old content"
    assert leftovers(old_target.parent, ["out.png"]) == []


def test_interrupt_while_encoding_touches_nothing(old_target, monkeypatch):
    def interrupt(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(image, "_oiio_write", interrupt)
    with pytest.raises(KeyboardInterrupt):
        image.write(old_target, premultiplied())
    assert old_target.read_bytes() == b"old content"
    assert leftovers(old_target.parent, ["out.png"]) == []


def test_encoding_happens_off_disk(tmp_path, monkeypatch):
    seen = []
    real = image._oiio_write
    monkeypatch.setattr(image, "_oiio_write", lambda name, *a: (seen.append(name), real(name, *a)))
    image.write(tmp_path / "out.jpg", premultiplied())
    assert seen and not seen[0].startswith(str(tmp_path))


def test_overwrites_existing_file(old_target):
    image.write(old_target, premultiplied())
    assert old_target.read_bytes()[:4] == b"\x89PNG"
    assert leftovers(old_target.parent, ["out.png"]) == []


def test_read_errors(tmp_path):
    with pytest.raises(FsurfError, match="cannot read '.*nope.png': no such file"):
        image.read(tmp_path / "nope.png")
    (tmp_path / "bad.png").write_text("this is not a png")
    with pytest.raises(FsurfError, match="cannot read '.*bad.png': "):
        image.read(tmp_path / "bad.png")


# --- compare ----------------------------------------------------------------


def test_compare_identical(tmp_path):
    rgba, depth, normal, position, _ = render_like()
    image.write(tmp_path / "a.exr", rgba, depth=depth, normal=normal, position=position)
    c = image.compare(tmp_path / "a.exr", str(tmp_path / "a.exr"), failthresh=1e-6)
    assert (c.nfail, c.nwarn, c.maxerror, c.meanerror, c.rms_error, c.fail_fraction) == (0, 0, 0, 0, 0, 0)
    assert c.passed and c.difference.shape == (5, 7, 11) and not c.difference.any()


def test_compare_differing():
    a = np.zeros((8, 8, 4), np.float32)
    b = a.copy()
    b[2, 5, 1] = 0.5  # fails
    b[6, 1, 3] = 0.05  # warns only
    c = image.compare(a, b, failthresh=0.1, warnthresh=0.01)
    assert (c.nfail, c.nwarn) == (1, 2)  # nwarn counts the failing pixel too
    assert c.maxerror == pytest.approx(0.5) and c.max_at == (2, 5, 1)
    assert c.fail_fraction == pytest.approx(1 / 64)
    assert c.meanerror == pytest.approx(0.55 / a.size)
    np.testing.assert_array_equal(c.difference, np.abs(a - b))
    assert not c.passed and "1 pixels fail" in c.summary()


def test_compare_non_finite():
    a = np.full((4, 4), np.inf)
    assert image.compare(a, a.copy(), failthresh=0.01).passed  # no hit == no hit
    b = a.copy()
    b[1, 2] = 3.0
    c = image.compare(a, b, failthresh=0.01)
    assert c.nfail == 1 and c.maxerror == np.inf and c.difference[1, 2, 0] == np.inf
    n = np.full((4, 4, 3), np.nan)
    assert image.compare(n, n.copy(), failthresh=0.01).passed
    m = n.copy()
    m[0, 0] = 0.0
    assert image.compare(n, m, failthresh=0.01).nfail == 1


def test_compare_shape_mismatch():
    with pytest.raises(FsurfError, match="different shapes"):
        image.compare(np.zeros((4, 4, 4)), np.zeros((4, 5, 4)), failthresh=0.1)


def test_write_difference(tmp_path):
    a = premultiplied()
    b = a.copy()
    b[3, 4, 0] += 0.05
    image.write_difference(tmp_path / "diff.png", a, b)
    d = image.read(tmp_path / "diff.png").pixels
    assert d[3, 4, 0] == pytest.approx(0.5, abs=0.01)  # 0.05 × scale 10
    assert np.all(d[..., 3] == 1) and d[..., :3].sum() == pytest.approx(d[3, 4, 0], abs=1e-6)
    assert leftovers(tmp_path, ["diff.png"]) == []


# --- terminal preview -------------------------------------------------------


def test_import_is_light():
    code = "import fsurf.image, sys; assert 'OpenImageIO' not in sys.modules"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root, env=env)


def test_encode_trades_size_for_time_with_the_png_level(tmp_path):
    rng = np.random.default_rng(5)
    rgba = np.zeros((32, 48, 4), np.float32)
    rgba[8:24, 8:40] = [0.2, 0.5, 0.8, 1.0]
    rgba[..., :3] += rng.random((32, 48, 3), dtype=np.float32) * 0.01 * rgba[..., 3:]
    stored, quick, default = (image.encode(rgba, ".png", png_level=level) for level in (0, 1, None))
    assert len(stored) > len(quick) >= len(default)
    pixels = []
    for name, data in (("stored", stored), ("quick", quick), ("default", default)):
        (tmp_path / f"{name}.png").write_bytes(data)
        pixels.append(image.read(tmp_path / f"{name}.png").pixels)
    assert np.array_equal(pixels[0], pixels[1]) and np.array_equal(pixels[1], pixels[2])


def test_a_stored_png_has_unfiltered_rows():
    """At level 0 every row is stored with filter None: libpng's choosing of a filter per row was most of the time."""
    import struct
    import zlib

    rgba = np.zeros((24, 20, 4), np.float32)
    rgba[4:20, 2:18] = [0.6, 0.3, 0.1, 1.0]
    rgba[..., 0] += np.linspace(0.0, 0.3, 20, dtype=np.float32) * rgba[..., 3]  # a ramp: Sub or Up would pay
    data = image.encode(rgba, ".png", png_level=0)
    at, idat = 8, b""
    while at < len(data):
        (length,) = struct.unpack(">I", data[at : at + 4])
        if data[at + 4 : at + 8] == b"IDAT":
            idat += data[at + 8 : at + 8 + length]
        at += 12 + length
    rows = zlib.decompress(idat)
    stride = 1 + 20 * 4  # a filter byte, then 8-bit RGBA
    assert len(rows) == 24 * stride and all(rows[row * stride] == 0 for row in range(24))
