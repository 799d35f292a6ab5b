"""The import arrows point one way: the import-linter contracts of pyproject.toml hold, and can fail."""

import os
import shutil
import subprocess
import sys

from tests.paths import ROOT

_LINT = ("import sys; from importlinter.cli import lint_imports; "
         "sys.exit(lint_imports(config_filename='pyproject.toml'))")


def _lint(root) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([sys.executable, "-c", _LINT], cwd=root, capture_output=True, text=True, env=env)


def test_import_contracts_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "BROKEN" not in r.stdout


def test_an_import_running_back_up_the_stages_breaks_a_contract(tmp_path):
    """A decoder importing the sessions layer must fail the check (so the check can fail)."""
    for name in ("calibration", "drivers", "sim", "scanner", "tests"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "*.png"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    decoder = tmp_path / "scanner" / "decoding" / "graycode.py"
    decoder.write_text(decoder.read_text() + "\nfrom scanner.sessions import folder  # noqa: E402,F401\n")
    r = _lint(tmp_path)
    assert r.returncode != 0
    assert "scanner/: the pipeline's stages, highest first BROKEN" in r.stdout
    assert "scanner.decoding.graycode -> scanner.sessions.folder" in r.stdout
