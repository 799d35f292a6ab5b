"""Stanford ``.conf`` files: the alignment of a set of range scans (Stanford 3D Scanning Repository).

Lines::

    camera tx ty tz qx qy qz qw        a viewing camera for Stanford's tools (ignored)
    mesh NAME tx ty tz qx qy qz qw     a scan not in this set (ignored unless asked for)
    bmesh FILE tx ty tz qx qy qz qw    one scan's pose

The quaternion is ``(qx, qy, qz)`` then the scalar ``qw``; a point ``p`` of the
scan maps to the common frame as ``p_world = R(q)^T p + t`` (verified on the
dragon scans: the other candidate conventions leave neighbouring scans 20-30 mm
apart; see ``/work/shared/data/range_scans/README.md``). So the scan-to-world
matrix is ``[[R(q)^T, t], [0, 0, 0, 1]]``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError


def pose_from_conf(values: list[float]) -> np.ndarray:
    """``world_from_scan`` (4, 4) of one line's ``tx ty tz qx qy qz qw``."""
    t, q = np.asarray(values[:3], float), np.asarray(values[3:7], float)
    if not (np.isfinite(t).all() and np.abs(t).max() < 1e6):
        raise ValueError(f"a translation that is not a finite number of metres: {list(t)}")
    if not np.isfinite(q).all() or np.abs(q).max() == 0 or np.linalg.norm(q / np.abs(q).max()) < 1e-9:
        raise ValueError(f"not a rotation quaternion: {list(q)}")
    q = q / np.abs(q).max()
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix().T
    out[:3, 3] = t
    return out


def conf_line_values(pose: np.ndarray) -> list[float]:
    """The ``tx ty tz qx qy qz qw`` of a ``world_from_scan`` pose (inverse of :func:`pose_from_conf`)."""
    q = Rotation.from_matrix(np.asarray(pose)[:3, :3].T).as_quat()
    return [*np.asarray(pose)[:3, 3].tolist(), *q.tolist()]


def read_conf(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Scan file name (as written in the file) -> ``world_from_scan``, for every ``bmesh`` line.

    Raises
    ------
    ScannerError
        The file is missing or a ``bmesh`` line does not hold a name and seven numbers.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise ScannerError(f"cannot read {path}: {e}") from None
    poses: dict[str, np.ndarray] = {}
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words or words[0] != "bmesh":
            continue
        try:
            if len(words) != 9:
                raise ValueError(f"{len(words) - 1} fields, expected a file name and 7 numbers")
            poses[words[1]] = pose_from_conf([float(w) for w in words[2:]])
        except ValueError as e:
            raise ScannerError(f"{path}, line {number}: bad bmesh line ({e}); fix or remove it") from None
    if not poses:
        raise ScannerError(f"{path} has no 'bmesh FILE tx ty tz qx qy qz qw' lines; it is not a Stanford .conf")
    return poses


def write_conf(path: str | os.PathLike, poses: dict[str, np.ndarray]) -> None:
    """Write ``bmesh`` lines for file name -> ``world_from_scan`` (atomically)."""
    lines = [f"bmesh {name} " + " ".join(f"{v:.9g}" for v in conf_line_values(pose)) for name, pose in poses.items()]
    write_text_atomic(path, "\n".join(lines) + "\n")
