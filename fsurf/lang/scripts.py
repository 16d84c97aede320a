"""Script files → text: UTF-8 with or without a byte-order mark; anything else is one sentence saying what it is.

People save scripts from editors that add a BOM, from Windows in
Windows-1252, or pass the wrong file (`fsurf run data.npy`). The first is
read as it is meant; the others are refused with the file, where the first
byte that is not UTF-8 is (line and column) and what that byte would be in
Latin-1, or what kind of file it looks like.
"""

from __future__ import annotations

import codecs
import os

from fsurf.errors import FsurfError

# What a file starting with these bytes is (scripts are UTF-8 text)
_MAGIC = (
    (b"\x93NUMPY", 'a NumPy .npy data file: use it in an equation, as in fourier("{shown}") = 0'),
    (b"PK\x03\x04", 'a zip archive (a .npz data file? use it in an equation, as in fourier("{shown}") = 0)'),
    (b"\x89PNG", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"v/1\x01", "an OpenEXR image"),
    (b"GIF8", "a GIF image"),
    (b"%PDF", "a PDF document"),
    (codecs.BOM_UTF32_LE, "UTF-32 text: save it as UTF-8"),
    (codecs.BOM_UTF32_BE, "UTF-32 text: save it as UTF-8"),
    (codecs.BOM_UTF16_LE, "UTF-16 text: save it as UTF-8"),
    (codecs.BOM_UTF16_BE, "UTF-16 text: save it as UTF-8"),
)


def read_script(path) -> str:
    """The text of a script file; raises FsurfError when it cannot be read or is not UTF-8 text."""
    shown = os.fspath(path)
    try:
        with open(os.path.expanduser(shown), "rb") as fh:
            data = fh.read()
    except IsADirectoryError:
        raise FsurfError(f"cannot read '{shown}': it is a folder, not a script") from None
    except OSError as err:
        raise FsurfError(f"cannot read '{shown}': {(err.strerror or str(err)).lower()}") from None
    return decode_script(data, shown)


def decode_script(data: bytes, shown: str) -> str:
    """Script bytes as text: UTF-8, a leading byte-order mark dropped; else one FsurfError naming `shown`."""
    for magic, what in _MAGIC:
        if data.startswith(magic):
            raise FsurfError(f"'{shown}' is not a script: it is {what.format(shown=shown)}")
    if b"\x00" in data[:8192]:
        raise FsurfError(f"'{shown}' is not a script: it holds binary data (scripts are UTF-8 text)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        start = data.rfind(b"\n", 0, err.start) + 1
        column = len(data[start : err.start].decode("utf-8", errors="replace")) + 1
        byte = data[err.start]
        latin = bytes([byte]).decode("cp1252", errors="replace")
        guess = f" ('{latin}' in Windows-1252 or Latin-1)" if latin.isprintable() and latin != "\ufffd" else ""
        raise FsurfError(
            f"'{shown}' is not UTF-8 text: byte 0x{byte:02x}{guess} at line {line}, column {column}; "
            "save the file as UTF-8"
        ) from None
