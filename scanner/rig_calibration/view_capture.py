"""Capturing structured-light views through the device interfaces, straight to disk.

Every frame is written (lossless PNG, atomically) before anything is decoded,
and a view's ``view.json`` is written last, so a view folder without it is
known to be incomplete and is captured again on resume. Nothing here knows
whether the devices are real or simulated.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from drivers.camera import Camera
from drivers.projector import Projector
from drivers.turntable import Turntable
from scanner.decoding.graycode import GrayCodeSequence
from scanner.io.images import to_grey, write_png
from scanner.io.removed_frames import removed_message

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CapturedFrame:
    """What is recorded about one frame of a view."""

    file: str
    pattern: str
    sequence: int
    timestamp_s: float
    sha256: str


@dataclass(frozen=True)
class ViewRecord:
    """A complete captured view (the contents of ``view.json``)."""

    index: int
    angle_deg: float          # reported by the turntable
    frames: list[CapturedFrame]
    timings_s: dict[str, float] = field(default_factory=dict)

    @classmethod
    def load(cls, path: Path) -> ViewRecord:
        d = json.loads(path.read_text())
        return cls(d["index"], d["angle_deg"], [CapturedFrame(**f) for f in d["frames"]],
                   d.get("timings_s", {}))


def view_dir(session: Path, index: int) -> Path:
    return session / "frames" / f"view_{index:03d}"




def capture_view(session: Path, index: int, angle_deg: float, *, camera: Camera, projector: Projector | None,
                 turntable: Turntable | None, sequence: GrayCodeSequence,
                 settle_frames: int = 0) -> ViewRecord:
    """Rotate to ``angle_deg``, project every pattern of ``sequence`` and store each frame.

    Frames are checked for a consecutive sequence number: a dropped frame means
    the image may predate the pattern change, so the pattern is captured again.
    """
    folder = view_dir(session, index)
    folder.mkdir(parents=True, exist_ok=True)
    if turntable is not None:
        turntable.rotate_to(angle_deg)
        angle_deg = turntable.position_deg
    pending = []
    last_seq = None
    t_move = time.perf_counter()
    t_camera = 0.0
    # Frames are encoded and written by a background thread while the next one is captured;
    # the view's record is written only after every file is on disk.
    with ThreadPoolExecutor(1) as writer:
        for i, spec in enumerate(sequence.specs):
            if projector is not None:           # None: frames under the room's light (a laser rig)
                projector.show(sequence.image(i))
            t0 = time.perf_counter()
            for _ in range(settle_frames):
                camera.capture()
            for _attempt in range(3):
                frame = camera.capture()
                if last_seq is None or frame.sequence == last_seq + 1 + settle_frames:
                    break
                log.warning("view %d pattern %s: frame sequence jumped from %s to %d; capturing again",
                            index, spec.name, last_seq, frame.sequence)
                last_seq = frame.sequence - 1 - settle_frames
            else:
                raise ScannerError(f"view {index}: camera keeps dropping frames; check the connection, "
                                   f"then resume the session")
            last_seq = frame.sequence
            t_camera += time.perf_counter() - t0
            name = f"{i:03d}_{spec.name}.png"
            pending.append((name, spec.name, frame, writer.submit(write_png, folder / name, to_grey(frame.image))))
        t_wait = time.perf_counter()
        records = [CapturedFrame(name, pattern, frame.sequence, frame.timestamp_s, job.result())
                   for name, pattern, frame, job in pending]
    t_write = time.perf_counter() - t_wait
    if projector is not None:
        projector.blank()
    record = ViewRecord(index, float(angle_deg), records,
                        {"camera": t_camera, "write_wait": t_write, "total": time.perf_counter() - t_move})
    write_text_atomic(folder / "view.json", json.dumps(asdict(record), indent=1))
    return record


def load_view_frames(session: Path, record: ViewRecord, *, verify: bool = True) -> np.ndarray:
    """Read a view's frames back as an (N, H, W) array, checking their checksums.

    Files are read and decoded in a few threads (PNG decoding and hashing release the GIL).
    """
    folder = view_dir(session, record.index)

    def read(f: CapturedFrame) -> np.ndarray:
        path = folder / f.file
        if not path.exists() and (why := removed_message(path)):
            raise ScannerError(f"{why}; the calibration it gave is kept, but re-estimating from these frames "
                               f"needs a calibration session captured again (--keep-frames all keeps them)")
        data = path.read_bytes() if path.exists() else b""
        if verify and hashlib.sha256(data).hexdigest() != f.sha256:
            raise ScannerError(f"frame {path} is missing or does not match its checksum; "
                               f"recapture view {record.index} (delete {folder} and resume)")
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ScannerError(f"frame {path} cannot be decoded; recapture view {record.index}")
        return img

    with ThreadPoolExecutor(min(4, os.cpu_count() or 1)) as pool:
        images = list(pool.map(read, record.frames))
    shapes = {im.shape for im in images}
    if len(shapes) != 1:
        raise ScannerError(f"the frames of view {record.index} differ in size {sorted(shapes)}; recapture it")
    return np.stack(images)


def completed_view(session: Path, index: int) -> ViewRecord | None:
    """The record of view ``index`` if it was captured completely, else None."""
    path = view_dir(session, index) / "view.json"
    if not path.exists():
        return None
    try:
        return ViewRecord.load(path)
    except (ValueError, KeyError, TypeError):
        return None


def timestamp() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
