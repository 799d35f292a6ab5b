"""Today's (before issue 16) working-volume crop: every pixel moved to the turntable frame."""

from __future__ import annotations

import numpy as np

from calibration import frames
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.working_volume import WorkingVolume


def crop(volume: WorkingVolume, scan: RangeScan) -> RangeScan:
    world = frames.apply(scan.turntable_from_camera, np.nan_to_num(scan.points).astype(np.float64))
    return scan.masked(volume.contains(world))
