"""Arrays → image files (and back), and image comparison.

Renders are float arrays: linear colour with premultiplied alpha, plus depth,
normals and positions. This module is the one place that turns them into
files people can open (PNG, EXR, TIFF, JPEG via OpenImageIO), reads them back
for golden-image tests. It owns the file conventions at that boundary, so no
other stage needs to know them:

- 8- and 16-bit files (PNG, TIFF, JPEG) hold sRGB-encoded colour with
  straight (unassociated) alpha; JPEG has no alpha and is composited over
  white (a scene with a background colour is opaque already, so it keeps
  it). We un-premultiply, encode and quantise here, then tell OpenImageIO
  the data is already unassociated ("oiio:UnassociatedAlpha" = 1) so it does
  not divide by alpha a second time.
- EXR holds float32 linear premultiplied RGBA as given, plus Z (depth, inf
  kept where no hit), N.x N.y N.z and P.x P.y P.z (0 where no hit; alpha says
  which pixels were hit) and `evals` (point evaluations per pixel, the
  marcher's work), zip-compressed.

`read` undoes `write`: it returns linear, premultiplied float32 pixels for
every format. Writes are whole or nothing: OpenImageIO encodes into memory
(libpng would report success on a full disk, libjpeg would exit the process),
then Python copies the bytes to the target through fsurf.atomic. `row_writer` writes an image too big to
hold band by band (for tiled renders), equally whole or nothing. OpenImageIO
is imported inside functions so that `import fsurf` stays fast.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from dataclasses import dataclass, field

import numpy as np

from fsurf.atomic import atomic_path, check_folder
from fsurf.colour import quantised, srgb_decode, srgb_encode
from fsurf.errors import FsurfError

PNG_FILTER_NONE = 0x08  # libpng's PNG_FILTER_NONE, as OpenImageIO's "png:filter" takes it
# OpenImageIO's format name for each extension we write (matched lower-case).
_FORMATS = {".png": "png", ".exr": "openexr", ".tif": "tiff", ".tiff": "tiff", ".jpg": "jpeg", ".jpeg": "jpeg"}
_OIIO_TYPES = {np.uint8: "uint8", np.uint16: "uint16", np.float32: "float"}
_JPEG_QUALITY = "jpeg:95"
_COPY_CHUNK = 1 << 20
_NONFINITE_ERROR = 1e30  # stands in for an infinite error inside OIIO compare


@dataclass
class ImageData:
    """An image read from a file: pixels, channel names, metadata.

    `pixels` is (H, W, C) float32, linear colour with premultiplied alpha
    (what `write` took), row 0 at the top; `channels` names the C channels in
    order; `metadata` holds the file's attributes.
    """

    pixels: np.ndarray
    channels: list[str]
    metadata: dict[str, str | float | int] = field(default_factory=dict)


@dataclass
class Comparison:
    """The result of `compare`: OpenImageIO's error statistics, and the difference.

    Errors are absolute, per channel value. `nfail` counts pixels with any
    channel off by more than failthresh, `nwarn` those off by more than
    warnthresh (failing ones included, as OpenImageIO counts them). A
    non-finite value that differs (inf against a number, NaN against anything
    but NaN) counts as an infinite error.
    """

    meanerror: float
    rms_error: float
    maxerror: float
    max_at: tuple[int, int, int]  # (row, column, channel) of the largest error
    nfail: int
    nwarn: int
    fail_fraction: float
    difference: np.ndarray  # (H, W, C) float32 |a - b|

    @property
    def passed(self) -> bool:
        """True when no pixel fails."""
        return self.nfail == 0

    def summary(self) -> str:
        """One line for a failing test's message."""
        y, x, c = self.max_at
        return (
            f"{self.nfail} pixels fail ({100 * self.fail_fraction:.3g}%), "
            f"{self.nwarn} warn; max error {self.maxerror:.4g} at row {y}, "
            f"column {x}, channel {c}; mean {self.meanerror:.3g}, "
            f"rms {self.rms_error:.3g}"
        )


# --- writing ----------------------------------------------------------------


def write(path, rgba, *, depth=None, normal=None, position=None, evals=None, proof=None, metadata=None) -> None:
    """Write a render to `path`, whole or not at all; the format is its extension.

    `rgba` is (H, W, 4) linear colour with premultiplied alpha. `depth` and
    `evals` (H, W), `normal` and `position` (H, W, 3) go into an EXR as Z,
    evals, N.*, P.* channels, and `proof` (H, W: the certified marcher's 0
    proven, 1 decided, 2 unproven) as `unproven` (1 where a proof ran out of
    budget and dense stepping answered, else 0); the other formats ignore them. `metadata` (str → str/int/float)
    becomes image attributes; PNG, TIFF and JPEG store text only, so numbers
    are written as their str() (and TIFF and JPEG keep only standard names
    such as Software and ImageDescription). Raises FsurfError for an unknown
    extension or a file that cannot be written; an existing file at `path`
    is then left as it was.
    """
    path = os.fspath(path)
    fmt = format_of(path)
    pixels, channels = file_pixels(fmt, rgba, depth, normal, position, evals, proof)
    attrs = _attributes(fmt, metadata)
    check_folder(path)
    # OpenImageIO encodes into memory and Python does the disk I/O: libpng
    # ignores a full disk (a truncated file "succeeds") and libjpeg exits the
    # whole process on one, so neither may write to the disk itself.
    with _scratch_file() as scratch:
        try:
            _oiio_write(scratch, fmt, pixels, channels, attrs)
        except _OIIOError as err:
            raise FsurfError(f"cannot write '{path}': {err}") from None
        _write_atomic(path, scratch)


def file_pixels(
    fmt: str, rgba, depth=None, normal=None, position=None, evals=None, proof=None
) -> tuple[np.ndarray, list[str]]:
    """A render's arrays as the pixels and channel names a file of format `fmt` stores.

    EXR: float32 linear premultiplied RGBA plus the Z, evals, unproven, N.*, P.* given;
    others: sRGB with straight alpha, quantised (see the module docstring).
    """
    rgba = np.asarray(rgba, dtype=np.float32)
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise ValueError(f"rgba must be (H, W, 4), not {rgba.shape}")
    if fmt == "openexr":
        return _exr_pixels(rgba, depth, normal, position, evals, proof)
    return _display_pixels(rgba, fmt)


def _attributes(fmt: str, metadata) -> dict:
    attrs = dict(metadata or {})
    if fmt != "openexr":
        attrs = {k: v if isinstance(v, str) else str(v) for k, v in attrs.items()}
    return attrs


@contextlib.contextmanager
def row_writer(path, width: int, height: int, metadata=None):
    """Write an image band by band, top to bottom, whole or not at all: for images too big to hold.

    Yields a `RowWriter`; the file appears at `path` only when the block ends
    without an exception and every row was written, otherwise nothing is
    left. EXR and TIFF go straight into a hidden file beside `path` (their
    libraries report a full disk); PNG and JPEG are encoded into memory
    first and copied, as `write` does.
    """
    path = os.fspath(path)
    fmt = format_of(path)
    check_folder(path)
    encode_first = fmt in ("png", "jpeg")
    with _scratch_file() if encode_first else atomic_path(path) as name:
        rows = RowWriter(name, path, fmt, width, height, _attributes(fmt, metadata))
        try:
            yield rows
        finally:
            closed = rows.close()
        if not closed:
            raise FsurfError(f"cannot write '{path}': {rows.error() or 'write failed'}")
        if rows.next_row != height:
            raise ValueError(f"only {rows.next_row} of {height} rows of '{path}' were written")
        if encode_first:
            _write_atomic(path, name)


class RowWriter:
    """An OpenImageIO output taking `file_pixels` bands in order; it opens at the first band."""

    def __init__(self, name: str, path: str, fmt: str, width: int, height: int, attrs: dict):
        self.name, self.path, self.fmt = name, path, fmt
        self.width, self.height, self.attrs = width, height, attrs
        self.next_row = 0
        self._out = None

    def write_rows(self, y: int, pixels: np.ndarray, channels: list[str]) -> None:
        """Rows y, y+1, ... of the image: pixels (rows, width, C) and channel names from `file_pixels`."""
        if y != self.next_row or pixels.shape[1] != self.width or y + pixels.shape[0] > self.height:
            raise ValueError(f"rows {y}..{y + pixels.shape[0]} do not continue the image at row {self.next_row}")
        if self._out is None:
            self._open(pixels.dtype, channels)
        if not self._out.write_scanlines(y, y + pixels.shape[0], 0, np.ascontiguousarray(pixels)):
            raise FsurfError(f"cannot write '{self.path}': {self.error() or 'write failed'}")
        self.next_row += pixels.shape[0]

    def _open(self, dtype, channels: list[str]) -> None:
        import OpenImageIO as oiio

        spec = _oiio_spec(self.width, self.height, dtype, self.fmt, channels, self.attrs)
        out = oiio.ImageOutput.create(self.fmt)
        if out is None or not out.open(self.name, spec):
            error = _brief(oiio.geterror() if out is None else out.geterror())
            raise FsurfError(f"cannot write '{self.path}': {error or 'cannot open for writing'}")
        self._out = out

    def close(self) -> bool:
        return self._out.close() if self._out is not None else True

    def error(self) -> str:
        return _brief(self._out.geterror()) if self._out is not None else ""


def format_of(path: str) -> str:
    """OpenImageIO's format name for a path's extension; FsurfError for one we do not write."""
    ext = os.path.splitext(path)[1]
    if ext.lower() not in _FORMATS:
        what = f"unknown image format '{ext}'" if ext else "no file extension"
        raise FsurfError(f"cannot write '{path}': {what} (use .png, .exr, .tif or .jpg)")
    return _FORMATS[ext.lower()]


UNPROVEN = 2  # a pixel's proof value (fsurf.march.frustum) where a proof ran out of budget


def _exr_pixels(rgba, depth, normal, position, evals=None, proof=None):
    h, w = rgba.shape[:2]
    planes, channels = [rgba], ["R", "G", "B", "A"]
    unproven = None if proof is None else (np.asarray(proof) == UNPROVEN)
    for name, arr in (("Z", depth), ("evals", evals), ("unproven", unproven)):
        if arr is not None:
            planes.append(_shaped(np.asarray(arr, dtype=np.float32), (h, w), name)[..., None])
            channels.append(name)
    for name, arr in (("N", normal), ("P", position)):
        if arr is not None:
            a = _shaped(np.asarray(arr, dtype=np.float32), (h, w, 3), name)
            planes.append(np.where(np.isfinite(a), a, np.float32(0)))
            channels += [f"{name}.x", f"{name}.y", f"{name}.z"]
    return np.ascontiguousarray(np.concatenate(planes, axis=2)), channels


def _shaped(a, shape, name):
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, not {a.shape}")
    return a


def _display_pixels(rgba, fmt):
    """Premultiplied linear → straight sRGB, quantised (8-bit, or 16 for TIFF)."""
    alpha = np.clip(rgba[..., 3:], 0.0, 1.0)
    if fmt == "jpeg":  # no alpha: over white (premultiplied colour plus white where it is not covered)
        colour, alpha = rgba[..., :3] + (np.float32(1) - alpha), None
    else:
        safe = np.where(alpha > 0, alpha, np.float32(1))
        colour = np.where(alpha > 0, rgba[..., :3] / safe, np.float32(0))
    encoded = srgb_encode(np.clip(np.nan_to_num(colour), 0.0, 1.0))
    planes = [encoded] if alpha is None else [encoded, alpha]
    values = quantised(np.concatenate(planes, axis=2), np.uint16 if fmt == "tiff" else np.uint8)
    return values, ["R", "G", "B"] if alpha is None else ["R", "G", "B", "A"]


@contextlib.contextmanager
def _scratch_file():
    """A file name for OpenImageIO to write to: in memory where Linux allows."""
    if hasattr(os, "memfd_create") and os.path.isdir("/proc/self/fd"):
        fd = os.memfd_create("fsurf-image")
        try:
            yield f"/proc/self/fd/{fd}"
        finally:
            os.close(fd)
    else:
        with tempfile.TemporaryDirectory(prefix="fsurf-") as folder:
            yield os.path.join(folder, "image")


def _write_atomic(path: str, source: str) -> None:
    """Copy `source` to a hidden file beside `path`, sync it, rename it onto `path`."""
    with atomic_path(path) as tmp, open(tmp, "r+b") as dst, open(source, "rb") as src:
        shutil.copyfileobj(src, dst, _COPY_CHUNK)


class _OIIOError(Exception):
    """OpenImageIO said no; the message is its geterror() text."""


def _oiio_write(name, fmt, pixels, channels, attrs) -> None:
    import OpenImageIO as oiio

    h, w, _ = pixels.shape
    spec = _oiio_spec(w, h, pixels.dtype, fmt, channels, attrs)
    out = oiio.ImageOutput.create(fmt)
    if out is None:
        raise _OIIOError(_brief(oiio.geterror()) or "no OpenImageIO writer")
    try:
        if not out.open(name, spec):
            raise _OIIOError(_brief(out.geterror()) or "cannot open for writing")
        if not out.write_image(pixels):
            raise _OIIOError(_brief(out.geterror()) or "write failed")
    finally:
        closed = out.close()
    if not closed:
        raise _OIIOError(_brief(out.geterror()) or "write failed on close")


def _oiio_spec(w: int, h: int, dtype, fmt: str, channels, attrs):
    """The ImageSpec for our pixels in format `fmt`: channels, colour space, compression, metadata."""
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(w, h, len(channels), _OIIO_TYPES[np.dtype(dtype).type])
    spec.channelnames = tuple(channels)
    spec.alpha_channel = channels.index("A") if "A" in channels else -1
    spec.z_channel = channels.index("Z") if "Z" in channels else -1
    for key, value in attrs.items():
        spec.attribute(key, value)
    if fmt == "openexr":
        spec.attribute("compression", "zip")
        spec.attribute("oiio:ColorSpace", "Linear")  # OIIO 3 names it lin_rec709_scene
    else:
        if fmt != "png":  # PNG's writer marks its 8- and 16-bit output sRGB itself (the same bytes), and naming a
            spec.attribute("oiio:ColorSpace", "sRGB")  # colour space starts OIIO's colour config: 0.1 s a process
        spec.attribute("oiio:UnassociatedAlpha", 1)  # already straight: no divide
        if fmt == "jpeg":
            spec.attribute("Compression", _JPEG_QUALITY)
            spec.attribute("jpeg:subsampling", "4:4:4")  # keep sharp silhouettes
        elif fmt == "tiff":
            spec.attribute("compression", "zip")
    return spec


def _brief(message: str, limit: int = 200) -> str:
    line = message.strip().splitlines()[0] if message.strip() else ""
    return line if len(line) <= limit else line[: limit - 1] + "…"


def write_difference(path, a, b, scale: float = 10.0) -> None:
    """Write |a − b| × scale as an opaque image, to see where a golden test failed.

    `a` and `b` are paths or (H, W, C) arrays. Colour channels show their own
    differences; an alpha difference shows in all three; a non-finite
    difference is full white. Atomic, like `write`.
    """
    diff = _difference(*_pair(a, b))
    if diff.shape[2] >= 3:
        vis = diff[..., :3]
        if diff.shape[2] >= 4:
            vis = np.maximum(vis, diff[..., 3:4])
    else:
        vis = np.repeat(diff.max(axis=2, keepdims=True), 3, axis=2)
    vis = np.clip(np.nan_to_num(vis * scale, nan=1.0, posinf=1.0), 0.0, 1.0)
    opaque = np.ones(vis.shape[:2] + (1,), np.float32)
    write(path, np.concatenate([vis, opaque], axis=2).astype(np.float32))


def write_gif(path, frames: list[np.ndarray], fps: float) -> None:
    """An animated GIF of (H, W, 3) uint8 sRGB frames (one subimage a frame), looping, written whole or not at all."""
    import OpenImageIO as oiio

    path = os.fspath(path)
    h, w = frames[0].shape[:2]
    spec = oiio.ImageSpec(w, h, 3, "uint8")
    spec.attribute("FramesPerSecond", oiio.TypeRational, (round(fps * 1000), 1000))
    spec.attribute("oiio:LoopCount", 0)  # loop forever
    with atomic_path(path, sync=False) as tmp:
        out = oiio.ImageOutput.create("gif")
        ok = out is not None and out.open(tmp, (spec,) * len(frames))
        for i, frame in enumerate(frames):
            ok = ok and (i == 0 or out.open(tmp, spec, "appendsubimage")) and out.write_image(frame)
        error = out.geterror() if out is not None else oiio.geterror()
        ok = out is not None and out.close() and ok
        if not ok:
            raise FsurfError(f"cannot write '{path}': {_brief(error) or 'the GIF writer failed'}")


# --- reading ----------------------------------------------------------------


def header_attribute(path, name: str) -> str | None:
    """A string attribute from an image file's header (no pixels decoded); None when absent or unreadable."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        return None
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        oiio.geterror()  # clear it
        return None
    try:
        return inp.spec().get_string_attribute(name) or None
    finally:
        inp.close()


def read(path) -> ImageData:
    """Read an image file back as linear, premultiplied float32 pixels.

    Integer files (PNG, TIFF, JPEG) are sRGB-decoded unless OpenImageIO
    reports a linear colour space, and straight alpha is premultiplied;
    float files (EXR) are returned as stored. Raises FsurfError for a
    missing or unreadable file.
    """
    import OpenImageIO as oiio

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FsurfError(f"cannot read '{path}': no such file")
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # give straight alpha as stored
    inp = oiio.ImageInput.open(path, config)
    if inp is None:
        raise FsurfError(f"cannot read '{path}': {_brief(oiio.geterror())}")
    try:
        spec = inp.spec()
        pixels = inp.read_image("float")
        error = inp.geterror()
    finally:
        inp.close()
    if pixels is None:
        raise FsurfError(f"cannot read '{path}': {_brief(error) or 'read failed'}")
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    channels = list(spec.channelnames)
    metadata = {p.name: _plain(p.value) for p in spec.extra_attribs}
    colorspace = str(metadata.get("oiio:ColorSpace", "")).lower()
    if spec.format.basetype not in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE):
        if "lin" not in colorspace:
            colour = [i for i, n in enumerate(channels) if n not in ("A", "Z")]
            pixels[..., colour] = srgb_decode(pixels[..., colour])
        if spec.alpha_channel >= 0 and spec.get_int_attribute("oiio:UnassociatedAlpha"):
            alpha = pixels[..., spec.alpha_channel : spec.alpha_channel + 1]
            others = [i for i in range(len(channels)) if i != spec.alpha_channel]
            pixels[..., others] *= alpha
    return ImageData(pixels=pixels, channels=channels, metadata=metadata)


def _plain(value):
    return value if isinstance(value, (str, int, float)) else str(value)


# --- comparing --------------------------------------------------------------


def compare(a, b, *, failthresh: float, warnthresh: float | None = None) -> Comparison:
    """Compare two images with OpenImageIO's ImageBufAlgo.compare.

    `a` and `b` are paths (read with `read`, so in linear premultiplied
    values) or (H, W, C) / (H, W) float arrays of the same shape. Raises
    FsurfError when the shapes differ.
    """
    import OpenImageIO as oiio

    a, b = _pair(a, b)
    warnthresh = failthresh if warnthresh is None else warnthresh
    # OIIO mishandles inf and NaN: equal ones become 0, differing ones a huge gap.
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    broken = ~(np.isfinite(a) & np.isfinite(b)) & ~same
    fa = np.where(np.isfinite(a) & ~broken, a, np.float32(0))
    fb = np.where(np.isfinite(b) & ~broken, b, np.float32(0))
    fb[broken] = _NONFINITE_ERROR
    r = oiio.ImageBufAlgo.compare(_buffer(fa), _buffer(fb), failthresh, warnthresh)
    mean, rms, top = r.meanerror, r.rms_error, r.maxerror
    if broken.any():
        mean = rms = top = float("inf")
    h, w = a.shape[:2]
    return Comparison(
        meanerror=float(mean),
        rms_error=float(rms),
        maxerror=float(top),
        max_at=(int(r.maxy), int(r.maxx), int(r.maxc)),
        nfail=int(r.nfail),
        nwarn=int(r.nwarn),
        fail_fraction=int(r.nfail) / (h * w),
        difference=_difference(a, b),
    )


def _pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a, b = _pixels_of(a), _pixels_of(b)
    if a.shape != b.shape:
        raise FsurfError(f"cannot compare images of different shapes: {a.shape} and {b.shape}")
    return a, b


def _pixels_of(image) -> np.ndarray:
    if isinstance(image, (str, os.PathLike)):
        return read(image).pixels
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3:
        raise ValueError(f"an image must be (H, W, C), not {a.shape}")
    return a


def _difference(a, b) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        diff = np.abs(a - b)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    diff[same] = 0  # inf - inf and NaN - NaN are no difference
    diff[np.isnan(diff)] = np.inf
    return diff


def _buffer(pixels: np.ndarray):
    import OpenImageIO as oiio

    h, w, c = pixels.shape
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, c, "float"))
    buf.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, c), np.ascontiguousarray(pixels))
    return buf


# --- in memory ---------------------------------------------------------------


def encode(rgba, ext: str = ".png", *, png_level: int | None = None, quantised=None) -> bytes:
    """A render as the bytes of an image file, encoded in memory (on Linux; elsewhere via a temporary file).

    For the terminal graphics protocols (kitty, iTerm2), which take a PNG, and
    fsurf view's page. `ext` picks the format as `write` does; colour
    conventions are the same. `png_level` (0-9) trades size for time: a
    256² frame took 97 ms at OpenImageIO's default and 37 ms at level 1
    (55 KB against 43 KB; medians of 9, on the loaded 2-core machine), which
    is worth it for images that only cross a local socket. At level 0 the
    rows are stored unfiltered too (PNG filter None): libpng's adaptive
    filter choice tries every filter on every row, 16 of the 17 ms OpenImageIO
    took to write a 256² frame, for bytes that are stored uncompressed anyway.
    """
    fmt = format_of("image" + ext)
    if quantised is not None and fmt == "png":  # the 8-bit straight sRGB and alpha already made (shade.display_bytes)
        pixels, channels = np.ascontiguousarray(quantised, dtype=np.uint8), ["R", "G", "B", "A"]
    else:
        pixels, channels = file_pixels(fmt, rgba)
    attrs = {}
    if png_level is not None and fmt == "png":
        attrs["png:compressionLevel"] = int(png_level)
        if png_level == 0:
            attrs["png:filter"] = PNG_FILTER_NONE
    with _scratch_file() as scratch:
        try:
            _oiio_write(scratch, fmt, pixels, channels, attrs)
        except _OIIOError as err:
            raise FsurfError(f"cannot encode the image as {ext}: {err}") from None
        with open(scratch, "rb") as fh:
            return fh.read()


def resize(image: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """(H, W, C) → (out_h, out_w, C): each output pixel the mean of the source pixels under it (nearest when enlarging).

    A box filter keeps premultiplied colour in range, and took a sixth of the time of OpenImageIO's
    resize filter (15 against 97 ms for a 256² frame, medians of 9 on the 2-core machine).
    """
    for axis, (n, size) in enumerate(((image.shape[0], out_h), (image.shape[1], out_w))):
        starts = (np.arange(size) * n) // size
        counts = np.maximum(np.diff(np.append(starts, n)), 1)
        sums = np.add.reduceat(image, starts, axis=axis)
        shape = [1, 1, 1]
        shape[axis] = size
        image = sums / counts.reshape(shape)
    return image
