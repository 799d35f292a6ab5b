"""Which file a URL may name: only files inside the served folder, whatever the URL tries.

:func:`resolve_under` turns the rest of a request path (still percent-encoded) into a file
under ``root``, refusing, before touching the disk: encoded slashes, backslashes and NUL bytes
(``%2F``, ``%5C``, ``%00``: a path must not hide its separators), absolute paths and drive
letters, empty, ``.`` and ``..`` segments; then resolving symbolic links and refusing anything
that lands outside ``root`` (a link leading out), anything that is not a regular file, and,
when an allow-list is given, any file not on it.
"""

from __future__ import annotations

import re
from collections.abc import Collection
from pathlib import Path, PurePosixPath
from urllib.parse import unquote


class Refused(Exception):
    """A request for a path that is not served; ``status`` is the HTTP status to answer with."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


_ENCODED_SEPARATORS = re.compile(r"%(2f|5c|00)", re.IGNORECASE)
_DRIVE = re.compile(r"^[A-Za-z]:")


def relative_path(encoded: str) -> PurePosixPath:
    """The relative path a request names (``encoded``: the part after the route, not yet unquoted)."""
    if _ENCODED_SEPARATORS.search(encoded):
        raise Refused(400, "encoded separators are not allowed in paths")
    try:
        text = unquote(encoded, errors="strict")
    except UnicodeDecodeError:
        raise Refused(400, "paths must be UTF-8") from None
    if "\\" in text or "\x00" in text:
        raise Refused(400, "backslashes and NUL are not allowed in paths")
    if text.startswith("/") or _DRIVE.match(text):
        raise Refused(400, "absolute paths are not served")
    parts = text.split("/")
    if not text or any(p in ("", ".", "..") for p in parts):
        raise Refused(400, "empty, '.' and '..' path segments are not allowed")
    return PurePosixPath(*parts)


def resolve_under(root: Path, encoded: str, *, allowed: Collection[str] | None = None) -> Path:
    """The regular file under ``root`` that ``encoded`` names; :class:`Refused` otherwise."""
    rel = relative_path(encoded)
    if allowed is not None and str(rel) not in allowed:
        raise Refused(404, "not one of the files shown")
    base = Path(root).resolve(strict=True)
    try:
        real = (base / rel).resolve(strict=True)
    except (FileNotFoundError, NotADirectoryError):
        raise Refused(404, "no such file") from None
    except (OSError, RuntimeError):         # a symlink loop, a name too long
        raise Refused(404, "no such file") from None
    if not real.is_relative_to(base):
        raise Refused(403, "outside the served folder")
    if not real.is_file():
        raise Refused(404, "not a file")
    return real
