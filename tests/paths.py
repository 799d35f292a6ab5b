"""Where the tests find the project and the shared real captures (``../shared/data``, absent in some clones).

The shared data sit beside the project's root (``../shared/data``); a git worktree a level deeper
(``wt/NAME``) finds them beside the nearest parent folder that has them.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SHARED_DATA = next((p / "shared" / "data" for p in ROOT.parents if (p / "shared" / "data").is_dir()),
                   ROOT.parent / "shared" / "data")
