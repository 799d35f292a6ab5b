"""Calibration boards: checkerboards and ChArUco boards, their geometry, textures and detection.

A board is described by a short spec string or a JSON file (see :func:`parse_board`):

* ``checkerboard:COLSxROWS:SQUARE_M`` -- COLS x ROWS *inner* corners, squares of SQUARE_M metres,
  e.g. ``checkerboard:8x6:0.04``;
* ``charuco:SQUARESXxSQUARESY:SQUARE_M:MARKER_M:DICT`` -- OpenCV's ChArUco board,
  e.g. ``charuco:25x18:0.0075:0.0056:DICT_5X5_1000``.

Board frame (see :mod:`calibration.frames`): origin at the outer top-left corner of the printed
pattern, +x to the right along the first row, +y down the columns, +z = x cross y into the board.
Checkerboard inner corner (r, c) is at ((c + 1) s, (r + 1) s, 0) with id ``r * cols + c``;
the top-left square is black. ChArUco corner ids are OpenCV's; OpenCV's own ChArUco board frame
is this frame (its ``getChessboardCorners`` start at (s, s) and grow along +x, then +y).

Textures are rendered here, not with ``CharucoBoard.generateImage``, because the simulator needs
an exact, documented pixel-to-metre mapping at any resolution: texture pixel centre
``(row i, col j)`` is the board point ``x = (j + 0.5) / pixels_per_m - margin_m``,
``y = (i + 0.5) / pixels_per_m - margin_m``.

Detection uses OpenCV: ``findChessboardCornersSB`` (exhaustive, accuracy), falling back to the
classic detector with ``cornerSubPix``, each also tried on a CLAHE-equalised copy (room light);
``aruco.CharucoDetector`` for ChArUco (partial boards; both the current and the legacy
pre-4.6 layout are tried, since boards printed with old OpenCV differ for an even number of rows).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from calibration.board_detection import detect_charuco, detect_checkerboard, refine_checkerboard
from calibration.errors import ScannerError

#: Mean edge width (px, 10%..90% rise) below which OpenCV's documentation of
#: ``estimateChessboardSharpness`` calls a view sharp. Not a limit by default: a blurred view is
#: kept, with a wider corner window (:mod:`calibration.intrinsics`); ``--max-sharpness`` rejects.
SHARPNESS_LIMIT_PX = 3.0

_SPEC_HELP = ("give a board as 'checkerboard:COLSxROWS:SQUARE_M' (inner corners, e.g. checkerboard:8x6:0.04) "
              "or 'charuco:SQUARESXxSQUARESY:SQUARE_M:MARKER_M:DICT' "
              "(e.g. charuco:25x18:0.0075:0.0056:DICT_5X5_1000), or a board JSON file")


@dataclass(frozen=True, eq=False)
class BoardDetection:
    """Corners of a board found in one image.

    Attributes
    ----------
    ids : (N,) int array
        Corner ids (rows of :meth:`Board.corner_points`).
    image_points : (N, 2) float64 array
        Sub-pixel ``(x, y)`` positions (pixel centres at integers).
    object_points : (N, 3) float64 array
        The same corners in the board frame (metres, z = 0).
    """

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    #: ChArUco: True/False if the view shows the legacy/current layout, None if it cannot tell
    #: (partial views that both fit; ids then follow the current layout) and for checkerboards.
    legacy_layout: bool | None = None

    def __len__(self) -> int:
        return int(self.ids.size)


class _BoardBase:
    """What both board kinds share: the texture mapping."""

    spec: str

    @property
    def squares(self) -> tuple[int, int]:  # (squares along x, squares along y)
        raise NotImplementedError

    @property
    def pattern_size_m(self) -> tuple[float, float]:
        """``(width_m, height_m)`` of the printed pattern (all squares, no margin)."""
        sx, sy = self.squares
        return (sx * self.square_m, sy * self.square_m)

    def texture_origin_m(self, margin_m: float = 0.0) -> tuple[float, float]:
        """Board ``(x, y)`` of the outer corner of texture pixel (0, 0): ``(-margin_m, -margin_m)``.

        Pixel centre (row i, col j) is at ``x = (j + 0.5) / pixels_per_m - margin_m``,
        ``y = (i + 0.5) / pixels_per_m - margin_m``.
        """
        return (-float(margin_m), -float(margin_m))

    def _pixel_grid(self, pixels_per_m: float, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
        if not pixels_per_m > 0 or margin_m < 0:
            raise ValueError("pixels_per_m must be positive and margin_m not negative")
        w_m, h_m = self.pattern_size_m
        w = round((w_m + 2 * margin_m) * pixels_per_m)
        h = round((h_m + 2 * margin_m) * pixels_per_m)
        x = (np.arange(w) + 0.5) / pixels_per_m - margin_m
        y = (np.arange(h) + 0.5) / pixels_per_m - margin_m
        return x, y

    def _squares_texture(self, pixels_per_m: float, margin_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """White texture with black squares where ``(r + c)`` is even; also returns square row/col."""
        x, y = self._pixel_grid(pixels_per_m, margin_m)
        sx, sy = self.squares
        col = np.floor(x / self.square_m).astype(int)
        row = np.floor(y / self.square_m).astype(int)
        inside = (row[:, None] >= 0) & (row[:, None] < sy) & (col[None, :] >= 0) & (col[None, :] < sx)
        black = inside & ((row[:, None] + col[None, :]) % 2 == 0)
        return np.where(black, 0, 255).astype(np.uint8), x, y


@dataclass(frozen=True, eq=False)
class CheckerBoard(_BoardBase):
    """A checkerboard of ``cols`` x ``rows`` inner corners and ``square_m`` squares."""

    cols: int
    rows: int
    square_m: float

    @property
    def spec(self) -> str:
        return f"checkerboard:{self.cols}x{self.rows}:{self.square_m:g}"

    @property
    def squares(self) -> tuple[int, int]:
        return (self.cols + 1, self.rows + 1)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize``: (inner corners per row, per column)."""
        return (self.cols, self.rows)

    def corner_points(self) -> np.ndarray:
        """(N, 3) board-frame points of the inner corners, id ``r * cols + c``."""
        r, c = np.mgrid[0 : self.rows, 0 : self.cols]
        pts = np.zeros((self.rows * self.cols, 3))
        pts[:, 0] = (c.ravel() + 1) * self.square_m
        pts[:, 1] = (r.ravel() + 1) * self.square_m
        return pts

    def texture(self, *, pixels_per_m: float, margin_m: float = 0.0) -> np.ndarray:
        """(H, W) uint8 image of the board (255 white, 0 black) with a white margin."""
        return self._squares_texture(pixels_per_m, margin_m)[0]

    def detect(self, image: np.ndarray) -> BoardDetection | None:
        """Find all inner corners (sub-pixel) or return None."""
        corners = detect_checkerboard(_grey(image), self.pattern_size)
        if corners is None:
            return None
        ids = np.arange(self.rows * self.cols)
        return BoardDetection(ids, corners, self.corner_points())

    def refine(self, image: np.ndarray, detection: BoardDetection, *, min_window_px: float) -> BoardDetection:
        """The detection's corners refined with a wider window (for a blurred view; see
        :func:`calibration.board_detection.refine_checkerboard`)."""
        corners = refine_checkerboard(_grey(image), detection.image_points, self.pattern_size,
                                      min_window_px=min_window_px)
        return BoardDetection(detection.ids, corners, detection.object_points, detection.legacy_layout)


@dataclass(frozen=True, eq=False)
class CharucoBoard(_BoardBase):
    """OpenCV's ChArUco board: ``squares_x`` x ``squares_y`` squares with ArUco markers in the white ones.

    ``legacy`` is the marker layout: False for OpenCV >= 4.6, True for boards made by older
    OpenCV (they differ when ``squares_y`` is even), None to find out from the images
    (:func:`calibration.intrinsics.calibrate_camera` then settles on the layout most views show).
    """

    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str
    legacy: bool | None = None

    @property
    def spec(self) -> str:
        return (f"charuco:{self.squares_x}x{self.squares_y}:{self.square_m:g}:{self.marker_m:g}:"
                f"{self.dictionary}")

    @property
    def squares(self) -> tuple[int, int]:
        return (self.squares_x, self.squares_y)

    def cv_board(self, *, legacy: bool | None = None):
        """The ``cv2.aruco.CharucoBoard`` (``legacy``: OpenCV < 4.6 layout; default the board's own)."""
        legacy = bool(self.legacy) if legacy is None else legacy
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        b = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)
        b.setLegacyPattern(legacy)
        return b

    def corner_points(self) -> np.ndarray:
        """(N, 3) board-frame points of the chessboard corners, in OpenCV's id order."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def texture(self, *, pixels_per_m: float, margin_m: float = 0.0, legacy: bool | None = None) -> np.ndarray:
        """(H, W) uint8 image of the board (255 white, 0 black) with a white margin."""
        board = self.cv_board(legacy=legacy)
        x, y = self._pixel_grid(pixels_per_m, margin_m)
        col = np.floor(x / self.square_m).astype(int)
        row = np.floor(y / self.square_m).astype(int)
        inside = (row[:, None] >= 0) & (row[:, None] < self.squares_y) & \
                 (col[None, :] >= 0) & (col[None, :] < self.squares_x)
        white = np.zeros((self.squares_y, self.squares_x), bool)  # the squares holding markers
        for corners in board.getObjPoints():
            centre = np.asarray(corners, dtype=np.float64).reshape(4, 3)[:, :2].mean(axis=0)
            white[int(centre[1] // self.square_m), int(centre[0] // self.square_m)] = True
        black = inside & ~white[np.clip(row, 0, self.squares_y - 1)[:, None], np.clip(col, 0, self.squares_x - 1)[None, :]]
        img = np.where(black, 0, 255).astype(np.uint8)
        bits_n = board.getDictionary().markerSize + 2  # marker bits including the black border
        for mid, corners in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints()):
            c = np.asarray(corners, dtype=np.float64).reshape(4, 3)
            x0, y0 = c[0, 0], c[0, 1]
            cols = np.nonzero((x >= x0) & (x < x0 + self.marker_m))[0]
            rows = np.nonzero((y >= y0) & (y < y0 + self.marker_m))[0]
            if cols.size == 0 or rows.size == 0:
                continue
            bits = cv2.aruco.generateImageMarker(board.getDictionary(), int(mid), bits_n, borderBits=1)
            bj = np.clip(((x[cols] - x0) / self.marker_m * bits_n).astype(int), 0, bits_n - 1)
            bi = np.clip(((y[rows] - y0) / self.marker_m * bits_n).astype(int), 0, bits_n - 1)
            img[np.ix_(rows, cols)] = bits[np.ix_(bi, bj)]
        return img

    def detect(self, image: np.ndarray) -> BoardDetection | None:
        """Find ChArUco corners (a partial board is fine) or return None."""
        found = detect_charuco(_grey(image), self)
        if found is None:
            return None
        ids, corners, legacy = found
        return BoardDetection(ids, corners, self.corner_points()[ids], legacy)


Board = CheckerBoard | CharucoBoard


def _grey(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if img.dtype != np.uint8:
        scale = 255.0 / max(float(img.max()), 1e-12) if img.dtype.kind == "f" else 255.0 / np.iinfo(img.dtype).max
        img = np.clip(img.astype(np.float64) * scale, 0, 255).astype(np.uint8)
    return img


def _positive(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ScannerError(f"board {what} {text!r} is not a number; {_SPEC_HELP}") from None
    if not v > 0:
        raise ScannerError(f"board {what} must be positive, got {text}; {_SPEC_HELP}")
    return v


def _make(kind: str, size: tuple[int, int], square_m: float, marker_m: float | None, dictionary: str | None):
    if len(size) != 2:
        raise ScannerError(f"a board size has two numbers (columns, rows), got {list(size)}; {_SPEC_HELP}")
    for what, value in (("square size", square_m), ("marker size", marker_m)):
        if value is not None and not (np.isfinite(value) and 0 < value < 10):
            raise ScannerError(f"board {what} must be a positive number of metres, got {value}; {_SPEC_HELP}")
    if max(size) > 1000:
        raise ScannerError(f"a board of {size[0]}x{size[1]} is not plausible; {_SPEC_HELP}")
    if kind == "checkerboard":
        if min(size) < 2:
            raise ScannerError(f"a checkerboard needs at least 2x2 inner corners, got {size[0]}x{size[1]}; "
                               f"{_SPEC_HELP}")
        return CheckerBoard(size[0], size[1], square_m)
    if min(size) < 2:
        raise ScannerError(f"a ChArUco board needs at least 2x2 squares, got {size[0]}x{size[1]}; {_SPEC_HELP}")
    if not (dictionary or "").startswith("DICT_") or not hasattr(cv2.aruco, dictionary):
        raise ScannerError(f"unknown ArUco dictionary {dictionary!r} (e.g. DICT_5X5_1000, DICT_4X4_50); "
                           f"{_SPEC_HELP}")
    if not marker_m < square_m:
        raise ScannerError(f"ChArUco marker size {marker_m:g} m must be smaller than the square {square_m:g} m; "
                           f"{_SPEC_HELP}")
    board = CharucoBoard(size[0], size[1], square_m, marker_m, dictionary)
    n_markers = size[0] * size[1] // 2
    if n_markers > board.cv_board().getDictionary().bytesList.shape[0]:
        raise ScannerError(f"{dictionary} has too few markers for a {size[0]}x{size[1]} ChArUco board "
                           f"({n_markers} needed); choose a larger dictionary")
    return board


def parse_board(spec: str | os.PathLike) -> Board:
    """A board from a spec string or a board JSON file.

    Parameters
    ----------
    spec : str or path
        ``checkerboard:COLSxROWS:SQUARE_M``, ``charuco:SQUARESXxSQUARESY:SQUARE_M:MARKER_M:DICT``, or
        a JSON file ``{"type": "checkerboard", "inner_corners": [8, 6], "square_m": 0.04}`` /
        ``{"type": "charuco", "squares": [25, 18], "square_m": 0.0075, "marker_m": 0.0056,
        "dictionary": "DICT_5X5_1000"}``.

    Raises
    ------
    ScannerError
        The spec is malformed; the message shows both accepted forms.
    """
    text = os.fspath(spec).strip()
    m = re.fullmatch(r"(checkerboard|charuco):(\d+)[xX](\d+):([^:]+)(?::([^:]+):([^:]+))?", text)
    if m:
        kind, c, r, sq, mk, dic = m.groups()
        if (kind == "charuco") != (mk is not None):
            raise ScannerError(f"wrong board spec {text!r}: {_SPEC_HELP}")
        return _make(kind, (int(c), int(r)), _positive(sq, "square size"),
                     None if mk is None else _positive(mk, "marker size"), dic)
    path = Path(text)
    if text.lower().endswith(".json") or (path.is_file() and ":" not in text):
        try:
            d = json.loads(path.read_text())
            kind = d["type"]
            if kind == "checkerboard":
                return _make(kind, tuple(int(v) for v in d["inner_corners"]), float(d["square_m"]), None, None)
            if kind == "charuco":
                board = _make(kind, tuple(int(v) for v in d["squares"]), float(d["square_m"]),
                              float(d["marker_m"]), str(d["dictionary"]))
                return replace(board, legacy=None if d.get("legacy") is None else bool(d["legacy"]))
            raise KeyError("type")
        except FileNotFoundError:
            raise ScannerError(f"board file {path} does not exist; {_SPEC_HELP}") from None
        except ScannerError as e:
            raise ScannerError(f"board file {path}: {e}") from None
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError, OverflowError) as e:
            raise ScannerError(f"cannot read board file {path} ({type(e).__name__}: {e}); {_SPEC_HELP}") from None
    raise ScannerError(f"wrong board spec {text!r}: {_SPEC_HELP}")


def board_sharpness(image: np.ndarray, board: Board, detection: BoardDetection) -> float | None:
    """Mean edge width (px, 10%..90% rise) of a detected checkerboard, or None if not measurable.

    Uses ``cv2.estimateChessboardSharpness`` (needs the whole checkerboard); ChArUco views and
    failures give None. OpenCV calls views below :data:`SHARPNESS_LIMIT_PX` sharp.
    """
    if not isinstance(board, CheckerBoard) or len(detection) != board.rows * board.cols:
        return None
    try:
        retval, _ = cv2.estimateChessboardSharpness(_grey(image), board.pattern_size,
                                                    detection.image_points.astype(np.float32).reshape(-1, 1, 2))
    except cv2.error:
        return None
    s = float(retval[0])
    return s if np.isfinite(s) and s > 0 else None
