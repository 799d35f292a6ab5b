"""Where the tests find the project and the shared real captures (``../shared/data``, absent in some clones)."""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
#: ``SCANNER_SHARED_DATA`` points elsewhere (e.g. from a git worktree that is not beside ``shared``).
SHARED_DATA = Path(os.environ.get("SCANNER_SHARED_DATA", ROOT.parent / "shared" / "data"))
