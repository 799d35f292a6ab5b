"""Atomic file output: readers see the old file or the complete new one, never half of one.

Used for every output the project writes (frames, range scans, meshes, reports),
so a killed process leaves nothing that could be taken as good. A write the
disk refuses (full, read-only) becomes a :class:`StorageError` saying where,
how much space is left and how to carry on (:func:`storage_error`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from calibration.errors import ScannerError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is fsynced and renamed onto ``path``.

    ``suffix`` defaults to the target's suffix, so writers that pick the format
    from the file name (OpenCV, numpy) still work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.stem + ".",
                               suffix=path.suffix if suffix is None else suffix)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp_path, path)
    except OSError as e:
        if e.filename is None:      # a write() the disk refused names no file: name the one being written
            e.filename = str(path)
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


#: errno values that mean "the storage refused": no space, over quota, read-only, no permission, too big.
STORAGE_ERRNOS = frozenset(getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EROFS", "EACCES", "EPERM",
                                                              "EFBIG") if hasattr(errno, name))


class StorageError(ScannerError):
    """The disk refused a write (full, read-only, no permission); what was written before is intact."""


def is_storage_error(e: BaseException) -> bool:
    return isinstance(e, OSError) and e.errno in STORAGE_ERRNOS


def storage_error(e: OSError, *, folder: str | os.PathLike | None = None, then: str | None) -> StorageError:
    """A one-line error for a refused write under ``folder`` (default: the folder of the file it names):
    what, where, how much space is left, and ``then`` (how to carry on once the cause is fixed; None: the
    caller says it)."""
    what = os.strerror(e.errno) if e.errno else str(e)
    full = e.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC), errno.EFBIG)
    where = (f" writing {e.filename}" if full or e.errno == errno.EROFS else f": {e.filename}") if e.filename else ""
    if folder is None:
        folder = Path(e.filename).parent if e.filename else Path.cwd()
    existing = Path(folder)
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    try:
        free = f"; {shutil.disk_usage(existing).free / 1e6:.0f} MB free there"
    except OSError:
        free = ""
    if full:
        fix = "free some space (or move the folder to a larger disk)"
    elif e.errno == errno.EROFS:
        fix = "make the folder writable (or choose a writable one)"
    else:                           # EACCES, EPERM: a file or folder this user may not write (or read)
        fix = "check its permissions (or choose a folder you may write to)"
    return StorageError(f"{what}{where} (in {folder}{free}): {fix}" + (f", then {then}" if then else ""))
