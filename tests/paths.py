"""Where the tests find the project and the shared real captures (``../shared/data``, absent in some clones;
``SCANNER_SHARED_DATA`` names another place, e.g. for a git worktree elsewhere)."""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SHARED_DATA = Path(os.environ.get("SCANNER_SHARED_DATA") or ROOT.parent / "shared" / "data")
