"""The page's files: our own (``static/``) and three.js, installed from the npm registry into ``vendor/``.

three.js is not committed: ``bash .ci/setup`` (or ``python -m scanner.web.assets``) asks npm for the
pinned release's tarball (``npm pack``, which checks it against the registry's integrity hash; we check
it again against :data:`THREE_INTEGRITY`) and extracts only the files the page imports, with three's
licence, into ``scanner/web/vendor/three/`` (git-ignored, shipped as package data). The page then
works with no network at all: nothing is ever fetched from a CDN.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

from calibration.errors import ScannerError

log = logging.getLogger(__name__)

HERE = Path(__file__).resolve().parent
STATIC = HERE / "static"
VENDOR = HERE / "vendor" / "three"

THREE_VERSION = "0.187.0"
#: The npm registry's integrity hash of ``three-0.187.0.tgz`` (``npm view three@0.187.0 dist.integrity``).
THREE_INTEGRITY = "sha512-Qiu7R+Cmh8CstZsY1uJOSWnVlfo7ZtNLV7mF8Jltk3LB3AtDu9cRZlcnRKkAk8Y4z6KKw35z7Y7Urd7jWY8etA=="
#: What the page imports (and what those import), plus the licence.
THREE_FILES = (
    "LICENSE",
    "package.json",
    "build/three.module.js",
    "build/three.core.js",
    "examples/jsm/controls/OrbitControls.js",
    "examples/jsm/loaders/PLYLoader.js",
    "examples/jsm/loaders/STLLoader.js",
    "examples/jsm/loaders/OBJLoader.js",
    "examples/jsm/loaders/GLTFLoader.js",
    "examples/jsm/utils/BufferGeometryUtils.js",
    "examples/jsm/utils/SkeletonUtils.js",
)
INSTALL_COMMAND = f"{Path(sys.executable).name} -m scanner.web.assets"


def three_problem(folder: Path = VENDOR) -> str | None:
    """Why the shipped three.js cannot be used (None: it is complete and the pinned version)."""
    missing = [f for f in THREE_FILES if not (folder / f).is_file()]
    if missing:
        return f"three.js is not installed in {folder} (missing {missing[0]})"
    version = json.loads((folder / "package.json").read_text()).get("version")
    if version != THREE_VERSION:
        return f"{folder} holds three.js {version}, not {THREE_VERSION}"
    return None


def require_three(folder: Path = VENDOR) -> Path:
    """The three.js folder, or a :class:`ScannerError` saying how to install it."""
    problem = three_problem(folder)
    if problem:
        raise ScannerError(f"{problem}; the viewer ships three.js {THREE_VERSION} from the npm registry: run "
                           f"'bash .ci/setup' in the source tree, or '{INSTALL_COMMAND}' (needs npm and the "
                           f"registry once; afterwards the page works offline)")
    return folder


def _integrity(path: Path) -> str:
    return "sha512-" + base64.b64encode(hashlib.sha512(path.read_bytes()).digest()).decode()


def install_three(dest: Path = VENDOR, *, npm: str = "npm") -> Path:
    """Fetch three.js :data:`THREE_VERSION` with npm and extract :data:`THREE_FILES` into ``dest``."""
    if shutil.which(npm) is None:
        raise ScannerError(f"'{npm}' is not installed; install Node.js and npm (Debian: apt-get install npm), "
                           f"then run '{INSTALL_COMMAND}' again")
    with tempfile.TemporaryDirectory() as tmp:
        try:
            out = subprocess.run([npm, "pack", f"three@{THREE_VERSION}", "--pack-destination", tmp, "--json",
                                  "--silent"], check=True, capture_output=True, text=True, timeout=600).stdout
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as e:
            detail = (getattr(e, "stderr", "") or str(e)).strip().splitlines()[-1:]
            raise ScannerError(f"npm could not fetch three@{THREE_VERSION} ({' '.join(detail)}); check the "
                               f"connection to the npm registry and run '{INSTALL_COMMAND}' again") from None
        tarball = Path(tmp) / json.loads(out)[0]["filename"]
        if _integrity(tarball) != THREE_INTEGRITY:
            raise ScannerError(f"{tarball.name} does not match its pinned integrity hash; not installing it")
        staging = Path(tmp) / "three"
        with tarfile.open(tarball) as tar:
            for name in THREE_FILES:
                member = tar.getmember(f"package/{name}")
                target = staging / name
                target.parent.mkdir(parents=True, exist_ok=True)
                with tar.extractfile(member) as src:         # type: ignore[union-attr]
                    target.write_bytes(src.read())
        if dest.exists():
            shutil.rmtree(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(staging, dest)
    log.info("three.js %s installed in %s", THREE_VERSION, dest)
    return dest


def main() -> int:
    """``python -m scanner.web.assets [--if-missing]``: install three.js for the viewer."""
    if "--if-missing" in sys.argv[1:] and three_problem() is None:
        return 0
    try:
        print(f"viewer: three.js {THREE_VERSION} in {install_three()}")
    except ScannerError as e:
        print(f"scanner.web.assets: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
