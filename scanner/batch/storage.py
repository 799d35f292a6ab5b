"""Where sessions and results live: local folders or any fsspec URL (``s3://``, ``gs://``, ``file://``, ...).

A :class:`Location` is just a URL (so it pickles into a task in a few bytes);
the filesystem behind it is found by :func:`fsspec.core.url_to_fs`, with
credentials from wherever that protocol's library looks (environment
variables, config files, an instance role), on the client and on every
worker alike. fsspec is used rather than code of our own because it is what
the scientific Python stack, Dask included, already speaks.

The stages read and write local files (:mod:`scanner.sessions`). For a
session elsewhere, :func:`staged` copies the files a task needs into a
temporary folder on the worker, and :meth:`Location.put` sends the results
back, each file atomically: readers see the old object or the whole new one.
A local location is used in place, without copying.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import fsspec
from fsspec.core import url_to_fs
from fsspec.utils import get_protocol

from calibration.atomic_io import write_bytes_atomic
from calibration.errors import ScannerError

log = logging.getLogger(__name__)

#: Object stores, where writing one object is already atomic (no temporary name and rename needed).
ATOMIC_PUT_PROTOCOLS = frozenset({"s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "adl", "memory"})
_GLOB_CHARS = "*?["


@dataclass(frozen=True)
class Location:
    """A folder or file, local or behind an fsspec URL.

    Local paths are made absolute (workers do not share the client's working
    folder); ``file://`` URLs count as local.
    """

    url: str

    def __reduce__(self):       # only the URL travels to a worker, not a cached filesystem object
        return (Location, (self.url,))

    @classmethod
    def of(cls, path_or_url: str | os.PathLike) -> Location:
        text = os.fspath(path_or_url)
        if _protocol(text) in ("file", "local"):
            return cls(str(Path(fsspec.filesystem("file")._strip_protocol(text)).absolute()))
        stripped = text.rstrip("/")
        return cls(text if stripped.endswith(":") else stripped)      # "memory://" stays whole

    # --- what it is ------------------------------------------------------------------------------
    @property
    def protocol(self) -> str:
        return _protocol(self.url)

    @property
    def is_local(self) -> bool:
        return self.protocol in ("file", "local")

    @property
    def local(self) -> Path:
        """The local path (only for local locations)."""
        if not self.is_local:
            raise ValueError(f"{self.url} is not a local path")
        return Path(self.url)

    @cached_property
    def _fs_path(self):
        try:
            return url_to_fs(self.url)
        except (ImportError, ValueError) as e:
            raise ScannerError(f"cannot open {self.url}: {e} (install the fsspec backend of "
                               f"{self.protocol}://, e.g. s3fs or gcsfs, on the client and the workers)") from None

    @property
    def fs(self) -> fsspec.AbstractFileSystem:
        return self._fs_path[0]

    @property
    def path(self) -> str:
        """The path within the filesystem (no protocol)."""
        return self._fs_path[1]

    @property
    def name(self) -> str:
        return self.path.rstrip("/").rsplit("/", 1)[-1]

    def __truediv__(self, part: str) -> Location:
        if self.is_local:
            return Location(str(self.local / part))
        return Location(self.url.rstrip("/") + "/" + part.strip("/"))

    def __str__(self) -> str:
        return self.url

    def _url_of(self, path: str) -> str:
        """The URL of ``path``, a path in this location's filesystem (as glob returns)."""
        if self.is_local:
            return path
        return self.fs.unstrip_protocol(path)

    # --- reading ---------------------------------------------------------------------------------
    def exists(self) -> bool:
        return self.local.exists() if self.is_local else self.fs.exists(self.path)

    def is_dir(self) -> bool:
        return self.local.is_dir() if self.is_local else self.fs.isdir(self.path)

    def read_bytes(self) -> bytes:
        try:
            return self.local.read_bytes() if self.is_local else self.fs.cat_file(self.path)
        except FileNotFoundError:
            raise ScannerError(f"{self.url} does not exist") from None

    def read_text(self) -> str:
        return self.read_bytes().decode("utf-8")

    def size(self) -> int | None:
        try:
            return self.local.stat().st_size if self.is_local else int(self.fs.size(self.path))
        except FileNotFoundError:
            return None

    def glob(self, pattern: str) -> list[Location]:
        """Locations matching ``pattern`` (relative to this folder; ``*``, ``?``, ``[...]``, ``**``)."""
        base = self.path.rstrip("/")
        return [Location.of(self._url_of(p)) for p in sorted(self.fs.glob(f"{base}/{pattern}"))]

    # --- writing ---------------------------------------------------------------------------------
    def write_bytes(self, data: bytes) -> None:
        """Write the whole file atomically (a temporary name and a rename, or one object put)."""
        if self.is_local:
            write_bytes_atomic(self.local, data)
            return
        fs, path = self.fs, self.path
        parent = path.rstrip("/").rsplit("/", 1)[0]
        fs.makedirs(parent, exist_ok=True)
        if self.protocol in ATOMIC_PUT_PROTOCOLS:
            fs.pipe_file(path, data)
            return
        tmp = f"{parent}/.{path.rsplit('/', 1)[-1]}.{uuid.uuid4().hex[:8]}.part"
        fs.pipe_file(tmp, data)
        fs.mv(tmp, path)

    def write_text(self, text: str) -> None:
        self.write_bytes(text.encode("utf-8"))

    def put(self, local_file: Path) -> None:
        """Copy a local file here, atomically."""
        self.write_bytes(Path(local_file).read_bytes())

    def remove(self) -> None:
        """Delete the file if it is there."""
        if self.is_local:
            self.local.unlink(missing_ok=True)
        elif self.fs.exists(self.path):
            self.fs.rm_file(self.path)


def has_glob(text: str) -> bool:
    return any(c in text for c in _GLOB_CHARS)


def _protocol(text: str) -> str:
    protocol = get_protocol(text)
    return "file" if protocol in ("file", "local") else protocol


class Staging:
    """A local folder mirroring some files of a location (see :func:`staged`)."""

    def __init__(self, location: Location, path: Path) -> None:
        self.location = location
        self.path = path

    def fetch(self, files: Iterable[str] = (), folders: Iterable[str] = ()) -> None:
        """Copy ``files`` and whole ``folders`` (paths relative to the location) here; missing ones are
        left out (the stages then say what is missing, as they do for a local session)."""
        if self.location.is_local:
            return
        fs, base = self.location.fs, self.location.path.rstrip("/")
        for folder in folders:
            if fs.isdir(f"{base}/{folder}"):
                (self.path / folder).mkdir(parents=True, exist_ok=True)
                fs.get(f"{base}/{folder}/", str(self.path / folder) + "/", recursive=True)
        wanted = {fs._strip_protocol(f"{base}/{f}"): self.path / f for f in files}
        if wanted:
            # One call, so filesystems that can (object stores) fetch the files concurrently.
            for remote, data in fs.cat(list(wanted), on_error="omit").items():
                target = wanted[fs._strip_protocol(remote)]
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)


@contextlib.contextmanager
def staged(location: Location) -> Iterator[Staging]:
    """A local view of ``location``: the folder itself if it is local (nothing is copied), else a
    temporary folder, removed afterwards, into which :meth:`Staging.fetch` copies what a task needs."""
    if location.is_local:
        yield Staging(location, location.local)
        return
    tmp = Path(tempfile.mkdtemp(prefix="scanner-batch-"))
    try:
        # Under the location's own name, so what records the folder's name (a mesh's header) says the same.
        folder = tmp / (location.name or "root")
        folder.mkdir()
        yield Staging(location, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def work_folder(location: Location) -> Iterator[Path]:
    """A local folder to write results into: ``location`` itself if local, else a temporary one."""
    if location.is_local:
        location.local.mkdir(parents=True, exist_ok=True)
        yield location.local
        return
    tmp = Path(tempfile.mkdtemp(prefix="scanner-batch-work-"))
    try:
        folder = tmp / (location.name or "root")
        folder.mkdir()
        yield folder
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
