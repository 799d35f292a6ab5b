"""Where the tests find the project and the shared real captures (``../shared/data``, absent in some clones).

``SCANNER_SHARED_DATA`` names another place; otherwise the shared data sit beside the project's
root (``../shared/data``), or beside the nearest parent folder that has them (a git worktree a
level deeper, ``wt/NAME``).
"""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SHARED_DATA = Path(os.environ.get("SCANNER_SHARED_DATA") or next(
    (p / "shared" / "data" for p in ROOT.parents if (p / "shared" / "data").is_dir()), ROOT.parent / "shared" / "data"))
