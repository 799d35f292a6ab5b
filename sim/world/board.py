"""A printed calibration board placed in the simulated world, intersected analytically.

The board is a box in its own *board frame* (the frame of :mod:`calibration.boards`): origin at
the outer top-left corner of the printed pattern, +x right along the first row, +y down, +z into
the board, so the printed face is the plane z = 0 and faces -z. The box spans the texture,
``x`` in ``[-margin_m, W / pixels_per_m - margin_m]`` and ``y`` likewise with ``H``, and
``z`` in ``[0, thickness_m]``. Texture pixel centre (row i, col j) is the board point
``x = (j + 0.5) / pixels_per_m - margin_m``, ``y = (i + 0.5) / pixels_per_m - margin_m``.

Why analytic rather than two more triangles in the Open3D scene: the scene is built once in
the turntable frame, and a board held in the rig frame would move in it every turntable step
(a rebuild of the whole BVH); a box is intersected exactly in a few vector operations, by the
slab method (Kay and Kajiya), for camera rays and for shadow rays alike.

Reflectance of the print: texture value 255 is white ink (:data:`WHITE_REFLECTANCE`), 0 black
(:data:`BLACK_REFLECTANCE`), linear in between, sampled bilinearly; the edges and back are
:data:`EDGE_REFLECTANCE`. The renderer averages the print over each camera pixel's footprint
(supersampling), so board images are anti-aliased as a real sensor would see them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibration import frames

WHITE_REFLECTANCE = 0.8
BLACK_REFLECTANCE = 0.04
EDGE_REFLECTANCE = 0.6
FRAMES = ("turntable", "rig")


@dataclass(frozen=True, eq=False)
class BoardProp:
    """A flat printed board: its texture, scale, margin, thickness and pose.

    Attributes
    ----------
    texture : (h, w) uint8
    pixels_per_m, margin_m, thickness_m : float
    frame_from_board : (4, 4)
        Pose in ``frame`` ("turntable": rotates with the platform; "rig": fixed in the
        rig frame, i.e. the turntable frame at true angle 0).
    frame : str
    bow_m : float
        The printed face is not flat but bowed: ``z = -bow_m (1 - rho^2)``, ``rho`` the distance
        from the box's centre over its half-diagonal (0 at the corners, ``-bow_m`` at the centre,
        towards the print side). 0: flat.
    """

    texture: np.ndarray
    pixels_per_m: float
    margin_m: float
    thickness_m: float
    frame_from_board: np.ndarray
    frame: str
    bow_m: float = 0.0

    def __post_init__(self) -> None:
        tex = np.asarray(self.texture)
        if tex.ndim != 2 or tex.dtype != np.uint8 or min(tex.shape) < 2:
            raise ValueError(f"board texture must be an (h, w) uint8 image, got {tex.dtype} {tex.shape}")
        if not (self.pixels_per_m > 0 and self.margin_m >= 0 and self.thickness_m > 0 and self.bow_m >= 0):
            raise ValueError("need pixels_per_m > 0, margin_m >= 0, thickness_m > 0 and bow_m >= 0")
        if self.frame not in FRAMES:
            raise ValueError(f"board frame must be one of {FRAMES}, got {self.frame!r}")
        pose = np.asarray(self.frame_from_board, dtype=float)
        if pose.shape != (4, 4) or not np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-6):
            raise ValueError("board pose must be a rigid 4x4 transform")
        refl = (BLACK_REFLECTANCE + (WHITE_REFLECTANCE - BLACK_REFLECTANCE) * (tex / 255.0)).astype(np.float32)
        object.__setattr__(self, "_reflectance", refl)
        object.__setattr__(self, "frame_from_board", pose)

    @property
    def box_min(self) -> np.ndarray:
        return np.array([-self.margin_m, -self.margin_m, -self.bow_m])

    @property
    def box_max(self) -> np.ndarray:
        h, w = self.texture.shape
        return np.array([w / self.pixels_per_m - self.margin_m, h / self.pixels_per_m - self.margin_m,
                         self.thickness_m])

    def rig_from_board(self, rig_from_turntable: np.ndarray) -> np.ndarray:
        """The board's pose in the rig frame, the platform being at pose ``rig_from_turntable``."""
        if self.frame == "turntable":
            return rig_from_turntable @ self.frame_from_board
        return self.frame_from_board

    # The bowed printed face.
    def _bow_shape(self) -> tuple[np.ndarray, float]:
        lo, hi = self.box_min, self.box_max
        centre = 0.5 * (lo[:2] + hi[:2])
        return centre, float(np.sum((0.5 * (hi[:2] - lo[:2])) ** 2))

    def face_height(self, xy: np.ndarray) -> np.ndarray:
        """z of the printed face at board ``(x, y)`` (..., 2)."""
        centre, r2 = self._bow_shape()
        rho2 = np.sum((np.asarray(xy, float) - centre) ** 2, axis=-1) / r2
        return -self.bow_m * (1.0 - rho2)

    def face_normal(self, xy: np.ndarray) -> np.ndarray:
        """Unit normal (..., 3) of the printed face at board ``(x, y)``, pointing out of the print (-z)."""
        centre, r2 = self._bow_shape()
        g = 2.0 * self.bow_m * (np.asarray(xy, float) - centre) / r2          # d(face height) / d(x, y)
        n = np.concatenate([g, -np.ones(g.shape[:-1] + (1,))], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def face_hits(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Ray parameter (K,) where rays (board frame) meet the printed face (flat or bowed), inf if never.

        The plane ``z = 0`` for a flat board; a bowed face by Newton's method from that plane's hit
        (the face's slope is below ``4 bow / size``, so three steps converge to well under a micron).
        """
        o = np.broadcast_to(np.asarray(origins, float), np.shape(directions))
        d = np.asarray(directions, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[:, 2] / d[:, 2]
            if self.bow_m > 0:
                centre, r2 = self._bow_shape()
                for _ in range(3):
                    p = o + t[:, None] * d
                    g = p[:, 2] - self.face_height(p[:, :2])
                    slope = 2.0 * self.bow_m * (p[:, :2] - centre) / r2
                    t = t - g / (d[:, 2] - np.einsum("ij,ij->i", slope, d[:, :2]))
        return np.where(np.isfinite(t) & (t > 0), t, np.inf)

    def intersect(self, origins: np.ndarray, directions: np.ndarray, *, tnear: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray]:
        """First hit of rays (board frame) with the box.

        Returns
        -------
        t : (K,) float64
            Ray parameter of the entry point (inf where the ray misses or only leaves the box).
        axis : (K,) int
            Axis (0, 1, 2) of the entered face; 2 with a point at z ~ 0 is the printed face.
        """
        o = np.broadcast_to(np.asarray(origins, float), np.shape(directions))
        d = np.asarray(directions, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t0 = (self.box_min - o) * inv
            t1 = (self.box_max - o) * inv
        lo = np.fmin(t0, t1)
        hi = np.fmax(t0, t1)
        lo = np.where(np.isnan(lo), -np.inf, lo)     # ray parallel to a slab, inside it
        hi = np.where(np.isnan(hi), np.inf, hi)
        axis = np.argmax(lo, axis=1)
        t_in = lo[np.arange(len(lo)), axis]
        t_out = hi.min(axis=1)
        hit = (t_in <= t_out) & (t_in > tnear)
        return np.where(hit, t_in, np.inf), axis

    def occludes(self, origins: np.ndarray, directions: np.ndarray, *, tnear: float) -> np.ndarray:
        """(K,) bool: the rays (board frame) meet the box beyond ``tnear`` (shadow rays)."""
        o = np.broadcast_to(np.asarray(origins, float), np.shape(directions))
        d = np.asarray(directions, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t0 = (self.box_min - o) * inv
            t1 = (self.box_max - o) * inv
        lo = np.where(np.isnan(t0), -np.inf, np.fmin(t0, t1)).max(axis=1)
        hi = np.where(np.isnan(t0), np.inf, np.fmax(t0, t1)).min(axis=1)
        return (lo <= hi) & (hi > tnear)

    def reflectance(self, points_board: np.ndarray) -> np.ndarray:
        """Bilinear print reflectance at board points (..., 3) (their z is ignored); edge value outside.

        Sampled with ``cv2.remap`` (bilinear, 1/32-texel position resolution), clamped at the
        texture's border and :data:`EDGE_REFLECTANCE` beyond its outer edge.
        """
        p = np.asarray(points_board, float)
        return self.sample(*self.texel(p[..., :2]))

    def texel(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous texture ``(col, row)`` of board ``(x, y)`` (..., 2): texel centres at integers."""
        xy = np.asarray(xy, float)
        return ((xy[..., 0] + self.margin_m) * self.pixels_per_m - 0.5,
                (xy[..., 1] + self.margin_m) * self.pixels_per_m - 0.5)

    def sample(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Bilinear reflectance at texture coordinates ``(u, v)`` (any equal shapes), float64."""
        refl = self._reflectance
        h, w = refl.shape
        shape = np.shape(u)
        u = np.asarray(u, np.float32).ravel()
        v = np.asarray(v, np.float32).ravel()
        inside = (u >= -0.5) & (u <= w - 0.5) & (v >= -0.5) & (v <= h - 0.5)
        n = u.size
        cols = 1024
        rows = max(1, -(-n // cols))
        mu = np.zeros(rows * cols, np.float32)
        mv = np.zeros(rows * cols, np.float32)
        mu[:n] = np.clip(u, 0.0, w - 1.0)
        mv[:n] = np.clip(v, 0.0, h - 1.0)
        out = cv2.remap(refl, mu.reshape(rows, cols), mv.reshape(rows, cols), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE).ravel()[:n]
        return np.where(inside, out, np.float32(EDGE_REFLECTANCE)).astype(np.float64).reshape(shape)


def camera_hits(board: BoardProp, board_from_camera: np.ndarray, rays_cam: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Board hits of the camera's pixel rays.

    Parameters
    ----------
    board_from_camera : (4, 4)
    rays_cam : (N, 3) float32
        ``(x/z, y/z, 1)`` rays of the pixel centres (so ``t`` is the camera-frame depth).

    Returns
    -------
    t : (N,) float64
        Depth of the board hit (inf where none).
    normals_board : (N, 3) float64
        Unit normal of the entered face in the board frame, facing the ray.
    """
    # Only rays passing the board's bounding sphere (camera rays start at the camera centre) are tested.
    lo, hi = board.box_min, board.box_max
    centre = frames.apply(frames.invert(board_from_camera), (lo + hi)[None] / 2)[0]
    radius = 0.5 * float(np.linalg.norm(hi - lo)) * 1.01 + 1e-6
    r = rays_cam.astype(np.float32, copy=False)
    along = r @ centre.astype(np.float32)
    off2 = float(centre @ centre) - along**2 / np.einsum("ij,ij->i", r, r)
    near = np.flatnonzero((off2 <= radius**2) & (along > -radius))
    t = np.full(len(rays_cam), np.inf)
    normals = np.zeros((len(rays_cam), 3))
    d = frames.rotate(board_from_camera, rays_cam[near].astype(np.float64))
    t_near, axis = board.intersect(board_from_camera[:3, 3], d)
    rows = np.arange(len(near))
    normals[near, axis] = -np.sign(d[rows, axis])
    if board.bow_m > 0:   # rays entering the slab on the print side meet the bowed face inside it
        o = board_from_camera[:3, 3]
        front = np.flatnonzero(np.isfinite(t_near) & (d[:, 2] > 0)
                               & (o[2] + t_near * d[:, 2] < 1e-9))
        t_face = board.face_hits(o, d[front])
        p = o + t_face[:, None] * d[front]
        lo, hi = board.box_min, board.box_max
        on_face = np.isfinite(t_face) & np.all((p[:, :2] >= lo[:2]) & (p[:, :2] <= hi[:2]), axis=1)
        hit = front[on_face]
        t_near[hit] = t_face[on_face]
        n = board.face_normal(p[on_face, :2])
        n[np.einsum("ij,ij->i", n, d[hit]) > 0] *= -1.0
        normals[near[hit]] = n
        axis[hit] = 2
    t[near] = t_near
    return t, normals


def print_reflectance(board: BoardProp, board_from_camera: np.ndarray, rays_cam: np.ndarray,
                      index: np.ndarray, width: int, *, samples: int = 4) -> np.ndarray:
    """Print reflectance averaged over the footprint of camera pixels that see the printed face.

    Each pixel's footprint on the printed face (the plane z = 0, or the bowed face) is the parallelogram spanned by the
    differences to its neighbours' ray hits (the mapping is locally affine);
    ``samples`` x ``samples`` points on it are looked up bilinearly and averaged.

    Parameters
    ----------
    rays_cam : (N, 3)
        All pixel rays of the camera (row-major), ``index`` the flat indices of the pixels
        whose hit is on the printed face, ``width`` the image width.
    """
    o = board_from_camera[:3, 3]
    n_pix = len(rays_cam)

    def plane_points(i: np.ndarray) -> np.ndarray:
        d = frames.rotate(board_from_camera, rays_cam[i].astype(np.float64))
        if board.bow_m > 0:
            t = board.face_hits(o, d)
            return o + np.where(np.isfinite(t), t, np.nan)[:, None] * d
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[2] / d[:, 2]
        return o + t[:, None] * d

    # Forward differences to the next pixel right and down (backward at the last column / row).
    centre = plane_points(index)
    step_x = np.where(index % width < width - 1, 1, -1)
    step_y = np.where(index + width < n_pix, width, -width)
    jx = (plane_points(index + step_x) - centre) * step_x[:, None]
    jy = (plane_points(index + step_y) - centre) * np.sign(step_y)[:, None]
    uc, vc = board.texel(centre[:, :2])
    s = board.pixels_per_m
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    a, b = (o.ravel()[:, None].astype(np.float32) for o in np.meshgrid(offsets, offsets))
    f32 = np.float32
    mu = uc.astype(f32) + a * (jx[:, 0] * s).astype(f32) + b * (jy[:, 0] * s).astype(f32)  # (samples^2, K)
    mv = vc.astype(f32) + a * (jx[:, 1] * s).astype(f32) + b * (jy[:, 1] * s).astype(f32)
    bad = ~(np.isfinite(mu) & np.isfinite(mv))     # a neighbour's ray parallel to the board: no footprint
    mu[bad] = -1e4
    mv[bad] = -1e4
    return board.sample(mu, mv).mean(axis=0)
