"""A client for fsurf view's socket, as the page speaks it, and `fsurf render` of the same scene to compare with."""

from __future__ import annotations

import contextlib
import json
import struct
import tempfile
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from fsurf import image
from fsurf.ui import cli

TIMEOUT = 300  # seconds: a first render compiles its kernel, on a loaded machine


class Client:
    """One page's socket: send requests, read the answers to each."""

    def __init__(self, view, token: str | None = None, **options):
        self._stack = contextlib.ExitStack()
        address = f"ws://127.0.0.1:{view.port}/socket?token={view.token if token is None else token}"
        self.socket = self._stack.enter_context(connect(address, **options))
        self.hello = json.loads(self.socket.recv(timeout=TIMEOUT))
        self.next_id = 1
        self.received: list = []

    def close(self) -> None:
        self._stack.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def send(self, kind: str = "render", **fields) -> int:
        ident = fields.pop("id", None) or self.next_id
        self.next_id = ident + 1
        self.socket.send(json.dumps({"type": kind, "id": ident, **fields}))
        return ident

    def recv(self, timeout: float = TIMEOUT):
        """The next message: a dict (text) or (header, payload) (binary)."""
        message = self.socket.recv(timeout=timeout)
        if isinstance(message, str):
            out = json.loads(message)
        else:
            (length,) = struct.unpack(">I", message[:4])
            out = (json.loads(message[4 : 4 + length]), bytes(message[4 + length :]))
        self.received.append(out)
        return out

    def answer(self, ident: int, timeout: float = TIMEOUT):
        """Messages up to the one that ends request `ident` (an image, a file, an error, a cancel or a pick)."""
        seen = []
        while True:
            message = self.recv(timeout)
            seen.append(message)
            header = message[0] if isinstance(message, tuple) else message
            if header.get("id") == ident and header["type"] in ("image", "file", "error", "cancelled", "picked"):
                return message, seen

    def render(self, script: str, **fields):
        """(header, png bytes) of one render, or the error dict."""
        message, _ = self.answer(self.send("render", script=script, **fields))
        return message


def png_pixels(data: bytes) -> np.ndarray:
    """PNG bytes → (H, W, 4) linear premultiplied pixels, as fsurf.image.read gives a file's."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "image.png"
        path.write_bytes(data)
        return image.read(path).pixels


def page_pixels(header: dict, payload: bytes) -> np.ndarray:
    """An image message's pixels as png_pixels gives them: a PNG, or a preview's raw 8-bit sRGB and alpha rows."""
    if header["encoding"] == "png":
        return png_pixels(payload)
    assert header["encoding"] == "rgba" and len(payload) == 4 * header["width"] * header["height"]
    stored = np.frombuffer(payload, dtype=np.uint8).reshape(header["height"], header["width"], 4)
    return png_pixels(image.encode(None, ".png", quantised=stored))  # the same bytes, as the PNG would hold them


def cli_render(script: str, path, camera: dict | None = None, size=None, aa=None) -> np.ndarray:
    """`fsurf render SCRIPT -o path` with the page's orbit camera: the pixels it writes."""
    args = ["render", script, "-o", str(path)]
    if camera is not None:
        args += ["--theta", repr(camera["theta"]), "--phi", repr(camera["phi"]), "--distance", repr(camera["distance"])]
        args += ["--look-at", ",".join(map(repr, camera["look_at"])), "--fov", repr(camera["fov"])]
    if size is not None:
        args += ["--size", f"{size[0]}x{size[1]}"]
    if aa is not None:
        args += ["--aa", str(aa)]
    assert cli.main(args) == 0
    return image.read(path).pixels


def same_image(a: np.ndarray, b: np.ndarray, allowed: float = 0.0) -> bool:
    """OpenImageIO's compare, as the goldens use it: at most `allowed` of the pixels past 1/255."""
    result = image.compare(a, b, failthresh=1.01 / 255)
    return result.fail_fraction <= allowed
