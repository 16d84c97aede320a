"""fourier() data files → validated arrays, and samples → data files.

`.npy` holds the array; `.npz` holds `data` and optionally `box` (lo, hi or
three pairs) and `periodic`. Pickled objects are never loaded, and sizes are
checked from the header before any data is read.

Sampling convention (what `fsurf sample` writes and what `fourier` reads):
array index (i, j, k) is (x, y, z); periodic data has N samples per period,
x_i = lo + i·(hi−lo)/N; other data includes both ends, x_i = lo + i·(hi−lo)/(N−1).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import stat
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fsurf.atomic import atomic_path, check_writable
from fsurf.errors import FsurfError
from fsurf.fourier.options import Box
from fsurf.memory import free_memory, gib


@dataclass(frozen=True, eq=False)
class Data:
    """A validated data file: float64 samples (read-only), and its box and periodic if it says."""

    values: np.ndarray
    box: Box | None
    periodic: bool | None


def load(file: str, shown: str | None = None) -> Data:
    """The file's data, validated; cached by path, modification time and size.

    `.npy` holds the array; `.npz` holds `data` and optionally `box` (lo, hi
    or three pairs) and `periodic`. Pickled objects are never loaded. Every
    problem is one FsurfError naming the file as `shown`.
    """
    shown = shown or file
    try:
        st = os.stat(file)
    except OSError as err:
        raise FsurfError(f"cannot read '{shown}': {err.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise FsurfError(f"'{shown}' is a folder, not a .npy or .npz file")
    return _load(file, st.st_mtime_ns, st.st_size, shown)


@functools.lru_cache(maxsize=8)
def _load(file: str, mtime_ns: int, size: int, shown: str) -> Data:
    try:
        with open(file, "rb") as fh:
            magic = fh.read(6)
            fh.seek(0)
            if magic == b"\x93NUMPY":
                _check_header(fh, shown)
                values, box, periodic = _read(file, shown), None, None
            elif magic.startswith(b"PK"):
                values, box, periodic = _read_npz(file, shown)
            else:
                raise FsurfError(f"'{shown}' is not a NumPy .npy or .npz file")
    except OSError as err:
        raise FsurfError(f"cannot read '{shown}': {err.strerror or err}") from None
    values = _check_values(values, shown)
    return Data(values, box, periodic)


def _check_header(fh, shown: str, what: str = "") -> None:
    """Shape, type and size from the .npy header, before reading any data."""
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            return  # a newer header: np.load checks it
    except (ValueError, OSError, EOFError) as err:
        raise FsurfError(f"'{shown}'{what} is damaged: {err}") from None
    _check_kind(dtype, shown)
    _check_shape(shape, shown)
    samples = math.prod(shape)
    need = samples * (dtype.itemsize + 8)
    free = free_memory()
    if free is not None and need > free:
        dims = " × ".join(map(str, shape))
        raise FsurfError(
            f"'{shown}' is too large for memory: {dims} samples need {gib(need)} to load, and {gib(free)} is free"
        )


def _check_kind(dtype: np.dtype, shown: str) -> None:
    if dtype.hasobject:
        raise FsurfError(f"'{shown}' holds Python objects (a pickled array), which fsurf does not load")
    if dtype.kind == "c":
        raise FsurfError(f"'{shown}' holds complex numbers; fourier() needs real numbers")
    if dtype.kind not in "biuf":
        raise FsurfError(f"'{shown}' holds {dtype} values, not real numbers")


def _check_shape(shape, shown: str) -> None:
    if len(shape) != 3:
        raise FsurfError(
            f"'{shown}' holds a {len(shape)}-D array of shape {tuple(shape)}; fourier() needs a 3-D array (x, y, z)"
        )
    if min(shape) < 2:
        raise FsurfError(f"'{shown}' has shape {tuple(shape)}; fourier() needs at least 2 samples along each axis")


@contextlib.contextmanager
def _load_errors(shown: str):
    """NumPy's load failures as one clear sentence each."""
    try:
        yield
    except MemoryError:
        raise FsurfError(f"'{shown}' is too large for memory") from None
    except (ValueError, EOFError) as err:
        if "Object arrays" in str(err) or "pickled" in str(err):
            raise FsurfError(f"'{shown}' holds Python objects (a pickled array), which fsurf does not load") from None
        raise FsurfError(f"'{shown}' is damaged: {err}") from None


def _read(file: str, shown: str) -> np.ndarray:
    with _load_errors(shown):
        return np.load(file, allow_pickle=False)


def _read_npz(file: str, shown: str):
    try:
        with _load_errors(shown):
            with zipfile.ZipFile(file) as zf:
                names = [n[:-4] for n in zf.namelist() if n.endswith(".npy")]
                if "data" not in names:
                    held = ", ".join(sorted(names)) or "nothing"
                    raise FsurfError(f"'{shown}' has no array named 'data' (it holds {held})")
                with zf.open("data.npy") as fh:
                    _check_header(fh, shown, "")
            with np.load(file, allow_pickle=False) as npz:
                values = npz["data"]
                box = npz["box"] if "box" in npz.files else None
                periodic = npz["periodic"] if "periodic" in npz.files else None
    except zipfile.BadZipFile:
        raise FsurfError(f"'{shown}' is damaged: not a valid .npz (zip) file") from None
    if box is not None:
        box = _file_box(box, shown)
    if periodic is not None:
        if periodic.shape != () or periodic.dtype.kind not in "biu":
            raise FsurfError(f"'{shown}': periodic must be one true/false value, got {periodic!r}")
        periodic = bool(periodic)
    return values, box, periodic


def _file_box(box: np.ndarray, shown: str) -> Box:
    if box.dtype.kind not in "biuf":
        raise FsurfError(f"'{shown}': box must hold numbers, got {box.dtype}")
    box = np.asarray(box, dtype=np.float64)
    if box.shape == (2,):
        box = np.stack([box] * 3)
    if box.shape != (3, 2):
        raise FsurfError(f"'{shown}': box must be lo, hi or three pairs (3 × 2), got shape {box.shape}")
    for axis, (lo, hi) in zip("xyz", box, strict=True):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise FsurfError(f"'{shown}': box needs min < max, got {lo:g}:{hi:g} for {axis}")
    return tuple((float(lo), float(hi)) for lo, hi in box)


def _check_values(values: np.ndarray, shown: str) -> np.ndarray:
    _check_kind(values.dtype, shown)
    _check_shape(values.shape, shown)
    values = np.array(values, dtype=np.float64, order="C")
    bad = ~np.isfinite(values)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise FsurfError(
            f"'{shown}' has {int(bad.sum())} NaN or infinite value{'s' if bad.sum() > 1 else ''} (the first at {first})"
        )
    values.setflags(write=False)
    return values


def grid_axes(box: Box, shape, periodic: bool) -> list[np.ndarray]:
    """The sample coordinates along each axis, by the sampling convention in the module docstring."""
    axes = []
    for (lo, hi), n in zip(box, shape, strict=True):
        step = (hi - lo) / (n if periodic else n - 1)
        axes.append(lo + step * np.arange(n, dtype=np.float64))
    return axes


def check_output(path) -> None:
    """Refuse, before any sampling, a path samples cannot be written to: not .npz or .npy, or not writable."""
    if Path(path).suffix.lower() not in (".npz", ".npy"):
        raise FsurfError(f"write samples to a .npz (data, box, periodic) or .npy (data only) file, not '{path}'")
    check_writable(path)


def save(path, data: np.ndarray, box: Box, periodic: bool) -> None:
    """Write samples whole or not at all: .npz holds data, box and periodic; .npy holds the array only."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".npy"):
        raise FsurfError(f"write samples to a .npz (data, box, periodic) or .npy (data only) file, not '{path}'")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        if suffix == ".npz":
            np.savez(fh, data=data, box=np.asarray(box, dtype=np.float64), periodic=np.asarray(bool(periodic)))
        else:
            np.save(fh, data)
