"""Import and export of OpenCV FileStorage calibration files (YAML or XML).

Other tools write a camera (and sometimes a stereo pair) under many key names; the reader
accepts the common ones (OpenCV's samples, ROS-like and stereo tools), and the writer uses
OpenCV's sample-calibration keys: ``camera_matrix``, ``distortion_coefficients``,
``image_width``, ``image_height``, ``avg_reprojection_error``, and ``R``, ``T``, ``E``, ``F``,
``M2``, ``D2`` for a stereo pair. Reading is ``cv2.FileStorage``; plain YAML lists of lists (as
some tools write without OpenCV's ``!!opencv-matrix``) are read too.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from calibration.atomic_io import atomic_path
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.frames import make_transform
from calibration.rig_calibration import RigCalibration, StereoPair

CAMERA_MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "K", "M1", "intrinsic", "intrinsics", "mtx", "K1")
DIST_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D", "D1", "dist", "dist_coeff",
             "distortion", "dist1")
SECOND_MATRIX_KEYS = ("M2", "K2", "cameraMatrix2", "camera_matrix_2")
SECOND_DIST_KEYS = ("D2", "distCoeffs2", "dist2", "distortion_coefficients_2")
RMS_KEYS = ("avg_reprojection_error", "rms", "reprojection_error", "rms_px")


def _matrix(node) -> np.ndarray | None:
    """An ``!!opencv-matrix`` map, checked before OpenCV allocates it: ``rows x cols`` must be whole
    numbers matching the length of ``data`` (OpenCV believes the header, and allocates gigabytes for a
    damaged one, or fails with a cv2.error)."""
    rows, cols, data = node.getNode("rows"), node.getNode("cols"), node.getNode("data")
    sizes = node.getNode("sizes")                   # an !!opencv-nd-matrix
    if rows.empty() and cols.empty() and sizes.isSeq():
        dims = [sizes.at(i) for i in range(sizes.size())]
        if not dims or not all(d.isInt() and d.real() >= 0 for d in dims):
            raise ValueError("its sizes are not whole numbers")
        r, c = int(np.prod([d.real() for d in dims])), 1
    elif rows.empty() and cols.empty():
        return None                                 # a map that is not a matrix
    elif not (rows.isInt() and cols.isInt()) or rows.real() < 0 or cols.real() < 0:
        raise ValueError("its rows and cols are not whole numbers")
    else:
        r, c = int(rows.real()), int(cols.real())
    dt = node.getNode("dt").string() if not node.getNode("dt").empty() else "d"
    channels = int(dt[:-1]) if dt[:-1].isdigit() else 1
    n = data.size() if data.isSeq() else (1 if not data.empty() else 0)
    if r * c * channels != n:
        raise ValueError(f"it says {r}x{c} but its data holds {n} numbers")
    try:
        m = node.mat()
    except cv2.error as e:
        raise ValueError(f"OpenCV cannot read it ({e.err or e})") from None
    return None if m is None else np.asarray(m, dtype=float)


def _value(node) -> np.ndarray | float | None:
    if node is None or node.empty() or node.isNone():
        return None
    if node.isMap():
        return _matrix(node)
    if node.isSeq():
        items = [_value(node.at(i)) for i in range(node.size())]
        if any(v is None for v in items) or len({np.shape(v) for v in items}) > 1:
            return None
        return np.asarray(items, dtype=float)
    if node.isReal() or node.isInt():
        return float(node.real())
    return None


def _first(fs, keys: tuple[str, ...], path: Path | None = None):
    for k in keys:
        try:
            v = _value(fs.getNode(k))
        except ValueError as e:
            raise ScannerError(f"{path}: the matrix {k} is damaged: {e}; export the calibration again") from None
        if v is not None:
            return k, v
    return None, None


def _keys(fs) -> list[str]:
    root = fs.root()
    return list(root.keys()) if root.isMap() else []


def _open(path: Path):
    """``cv2.FileStorage`` of the file; plain YAML whose block lists start at column 0 (as
    PyYAML writes them, which OpenCV's parser rejects) is re-indented and read from memory."""
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        if fs.isOpened():
            return fs
    except (cv2.error, SystemError):
        pass
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise ScannerError(f"cannot read {path}: {e}") from None
        lines = [ln for ln in text.splitlines(True) if not ln.startswith("%YAML") and ln.strip() != "---"]
        fixed = "%YAML:1.0\n---\n" + "".join("  " + ln if ln[:1] in "- " and ln.strip() else ln for ln in lines)
        try:
            fs = cv2.FileStorage(fixed, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
            if fs.isOpened():
                return fs
        except (cv2.error, SystemError):
            pass
    raise ScannerError(f"cannot parse {path} as an OpenCV FileStorage YAML/XML calibration; "
                       f"export it from the tool that wrote it as YAML or XML")


def read_opencv(path: str | os.PathLike, *, image_size: tuple[int, int] | None = None,
                translation_unit: str = "m") -> RigCalibration:
    """A rig calibration (camera, optional stereo pair) from an OpenCV FileStorage file.

    Parameters
    ----------
    path : path
        ``.yaml``, ``.yml`` or ``.xml``.
    image_size : (width, height), optional
        Used when the file does not record the image size.
    translation_unit : {"m", "mm"}
        The unit of a stereo pair's ``T`` (OpenCV writes it in the calibration board's units).

    Raises
    ------
    ScannerError
        Unreadable file, no camera matrix (the message lists the keys found), or no image size.
    """
    path = Path(path)
    if not path.is_file():
        raise ScannerError(f"OpenCV calibration file {path} does not exist")
    if translation_unit not in ("m", "mm"):
        raise ScannerError(f"translation_unit must be 'm' or 'mm', got {translation_unit!r}")
    translation_scale = 1.0 if translation_unit == "m" else 1e-3
    fs = _open(path)
    try:
        k_key, k = _first(fs, CAMERA_MATRIX_KEYS, path)
        if k is None or np.size(k) != 9:
            if k is not None:
                raise ScannerError(f"{path}: the camera matrix {k_key} holds {np.size(k)} numbers, not the 9 of a "
                                   f"3x3 matrix; export the calibration again")
            raise ScannerError(f"{path} has no 3x3 camera matrix (looked for {', '.join(CAMERA_MATRIX_KEYS)}); "
                               f"its keys are: {', '.join(_keys(fs)) or 'none'}")
        _, dist = _first(fs, DIST_KEYS, path)
        dist = np.zeros(5) if dist is None else np.asarray(dist, float).ravel()
        if dist.size > 8 and np.any(dist[8:] != 0):
            raise ScannerError(f"{path} uses OpenCV's thin-prism or tilted distortion model ({dist.size} "
                               f"coefficients, non-zero beyond the 8th), which scanner does not model; "
                               f"calibrate again with at most 8 coefficients")
        if dist.size not in (4, 5, 8):
            dist = np.concatenate([dist, np.zeros(5)])[: 5 if dist.size < 5 else 8]
        w = _first(fs, ("image_width", "width"), path)[1]
        h = _first(fs, ("image_height", "height"), path)[1]
        if w is None or h is None:
            size = _first(fs, ("imageSize", "image_size", "img_size", "size"), path)[1]
            if size is not None and np.size(size) == 2:
                w, h = np.asarray(size, float).ravel()
        if w is None or h is None:
            if image_size is None:
                raise ScannerError(f"{path} does not record the image size; pass --image-size WIDTHxHEIGHT")
            w, h = image_size
        _, rms = _first(fs, RMS_KEYS, path)
        camera = CameraModel(int(w), int(h), np.asarray(k).reshape(3, 3), dist,
                             None if rms is None else float(np.ravel(rms)[0]))
        rig = RigCalibration(camera=camera, source=f"opencv:{path.name}")
        rig.quality["camera"] = {"rms_px": camera.rms_px, "imported_from": str(path), "matrix_key": k_key}
        _, r = _first(fs, ("R",), path)
        _, t = _first(fs, ("T",), path)
        if r is not None and t is not None and np.size(r) in (3, 9) and np.size(t) == 3:
            r = np.asarray(r, float)
            rot = cv2.Rodrigues(r.reshape(3, 1))[0] if r.size == 3 else r.reshape(3, 3)
            _, k2 = _first(fs, SECOND_MATRIX_KEYS, path)
            _, d2 = _first(fs, SECOND_DIST_KEYS, path)
            right = CameraModel(int(w), int(h), camera.K if k2 is None else np.asarray(k2).reshape(3, 3),
                                camera.dist if d2 is None else np.asarray(d2, float).ravel())
            t = np.asarray(t, float).ravel() * translation_scale
            if np.linalg.norm(t) > 1.0:
                raise ScannerError(f"{path}: the stereo baseline T is {np.linalg.norm(t):g} long, which as metres "
                                   f"is implausible: it is probably in millimetres (OpenCV writes T in the board's "
                                   f"units); import with --translation-unit mm")
            e = _first(fs, ("E",), path)[1]
            f = _first(fs, ("F",), path)[1]
            rig.stereo = StereoPair(right, make_transform(rot, t),
                                    None if e is None else np.asarray(e).reshape(3, 3),
                                    None if f is None else np.asarray(f).reshape(3, 3))
        rig.check()
        return rig
    except (ValueError, TypeError, cv2.error) as e:
        raise ScannerError(f"{path} does not hold a usable calibration ({e}); export it again from the tool "
                           f"that wrote it") from None
    finally:
        fs.release()


def write_opencv(rig: RigCalibration, path: str | os.PathLike) -> None:
    """Write the camera (and stereo pair) with OpenCV's standard keys; YAML or XML by suffix."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml", ".xml"):
        raise ScannerError(f"OpenCV export needs a .yaml, .yml or .xml file name, got {path.name}")
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            cam = rig.camera
            fs.write("image_width", int(cam.width))
            fs.write("image_height", int(cam.height))
            fs.write("camera_matrix", np.asarray(cam.K, float))
            fs.write("distortion_coefficients", np.asarray(cam.dist, float).reshape(-1, 1))
            if cam.rms_px is not None:
                fs.write("avg_reprojection_error", float(cam.rms_px))
            if rig.stereo is not None:
                st = rig.stereo
                fs.write("M2", np.asarray(st.right.K, float))
                fs.write("D2", np.asarray(st.right.dist, float).reshape(-1, 1))
                fs.write("R", np.asarray(st.right_from_camera[:3, :3], float))
                fs.write("T", np.asarray(st.right_from_camera[:3, 3], float).reshape(3, 1))
                if st.E is not None:
                    fs.write("E", np.asarray(st.E, float))
                if st.F is not None:
                    fs.write("F", np.asarray(st.F, float))
        finally:
            fs.release()
