"""A file written whole or not at all: a hidden file beside the target, synced, then renamed onto it.

Every file fsurf writes goes through here: images, frames, data files,
generated kernels in the cache. A reader (another process, a Ctrl-C'd
render, a full disk) never sees half a file, and a failed write leaves any
earlier file at that name as it was.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets

from fsurf.errors import FsurfError


@contextlib.contextmanager
def atomic_path(path, *, sync: bool = True):
    """A hidden file name beside `path` to write; renamed onto `path` when the block succeeds.

    The hidden file exists (empty) when the block starts. If the block raises
    (KeyboardInterrupt too), it is removed and `path` stays as it was. `sync`
    flushes it to the disk before the rename (cache files skip that: losing
    one in a power cut only costs a recompile). OS errors become one FsurfError.
    """
    path = os.fspath(path)
    check_folder(path)
    folder, base = os.path.split(path)
    ext = os.path.splitext(path)[1]
    tmp = os.path.join(folder, f".{base}.{secrets.token_hex(4)}.tmp{ext}")
    try:
        open(tmp, "xb").close()
    except OSError as err:
        raise FsurfError(f"cannot write '{path}': {describe(err)}") from err
    try:
        yield tmp
        if sync:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as err:  # KeyboardInterrupt too: never leave tmp behind
        with contextlib.suppress(OSError):
            os.remove(tmp)
        if isinstance(err, OSError):
            raise FsurfError(f"cannot write '{path}': {describe(err)}") from err
        raise


def atomic_write(path, content: bytes | str, *, sync: bool = True) -> None:
    """Write `content` (text is UTF-8) to `path`, whole or not at all."""
    with atomic_path(path, sync=sync) as tmp:
        if isinstance(content, str):
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(content)
        else:
            with open(tmp, "wb") as fh:
                fh.write(content)


def check_folder(path) -> None:
    """Refuse, in one sentence, a path whose folder is missing or is not a folder (before any work is done)."""
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    if not os.path.isdir(folder):
        problem = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise FsurfError(f"cannot write '{path}': folder '{folder}' {problem}")


def check_writable(path) -> None:
    """Refuse, in one sentence and before any work, a path fsurf could not write: its folder missing, not a folder,
    not writable (read-only disk, permissions), or the path itself a folder.

    The probe is what a write does first: a hidden file beside the target is
    created and removed again, so what it finds is what the write would find.
    """
    path = os.fspath(path)
    check_folder(path)
    if os.path.isdir(path):
        raise FsurfError(f"cannot write '{path}': it is a folder")
    folder, base = os.path.split(path)
    probe = os.path.join(folder, f".{base}.{secrets.token_hex(4)}.probe")
    try:
        open(probe, "xb").close()
    except OSError as err:
        raise FsurfError(f"cannot write '{path}': {describe(err)}") from None
    with contextlib.suppress(OSError):
        os.remove(probe)


def describe(err: OSError) -> str:
    """An OS error as the few words a user needs."""
    if err.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if err.errno == errno.EROFS:
        return "the disk is read-only"
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        return "no space left on the disk"
    if err.errno == errno.EISDIR:
        return "it is a folder"
    return (err.strerror or str(err)).lower()
