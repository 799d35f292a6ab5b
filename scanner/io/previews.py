"""Preview images for people: decoded maps, masks, depth, and a shaded render of a mesh."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.io.images import write_png
from scanner.io.srgb import linear_to_srgb8, srgb8_to_linear


def write_image(path: Path, image: np.ndarray) -> None:
    """Write a grey or RGB preview as PNG, atomically."""
    write_png(path, image, rgb=True)


def colour_map(values: np.ndarray, valid: np.ndarray, *, vmin: float | None = None,
               vmax: float | None = None) -> np.ndarray:
    """An RGB image of ``values`` (turbo colour map), black where not ``valid``."""
    v = values.astype(np.float64)
    ok = valid & np.isfinite(v)
    if not ok.any():
        return np.zeros(values.shape + (3,), np.uint8)
    lo = np.min(v[ok]) if vmin is None else vmin
    hi = np.max(v[ok]) if vmax is None else vmax
    scaled = np.clip((v - lo) / max(hi - lo, 1e-12), 0, 1)
    img = cv2.applyColorMap((np.nan_to_num(scaled) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    img[~ok] = 0
    return img


def mask_image(mask: np.ndarray) -> np.ndarray:
    return np.where(mask, 255, 0).astype(np.uint8)


def render_mesh(vertices: np.ndarray, triangles: np.ndarray, *, width: int = 800, height: int = 800,
                elevation_deg: float = 25.0, azimuth_deg: float = -60.0,
                colours: np.ndarray | None = None) -> np.ndarray:
    """A Lambert-shaded render of a mesh (turntable frame, z up) by ray casting; no display needed.

    Grey (H, W) uint8, or with ``colours`` ((V, 3) uint8 sRGB vertex colours) RGB (H, W, 3).
    """
    import open3d as o3d  # here, not at the top: the other previews must not pay its import

    img = np.full((height, width), 30, np.uint8)
    if len(triangles) == 0:
        return img if colours is None else np.repeat(img[..., None], 3, axis=2)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2
    cam = CameraModel.from_fov(width, height, hfov_deg=30.0)
    dist = radius / np.tan(np.radians(13.0))
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    eye = centre + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    world_from_cam = frames.look_at(eye, centre)
    rays = frames.rotate(world_from_cam, cam.pixel_rays().reshape(-1, 3).astype(np.float64))
    origins = np.broadcast_to(eye, rays.shape)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32)))
    hit = scene.cast_rays(o3d.core.Tensor(np.hstack([origins, rays]).astype(np.float32)))
    t = hit["t_hit"].numpy()
    n = hit["primitive_normals"].numpy().astype(np.float64)
    d = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    light = -d * 0.6 + 0.4 * np.array([0.0, 0.0, 1.0])
    light /= np.linalg.norm(light, axis=1, keepdims=True)
    shade = np.abs(np.einsum("ij,ij->i", n, light))
    hit_mask = np.isfinite(t)
    if colours is None:
        val = np.where(hit_mask, 40 + 200 * shade, 30)
        return val.reshape(height, width).astype(np.uint8)
    # Barycentric vertex colour at each hit, shaded (in linear light) and encoded back to sRGB.
    prim = np.where(hit_mask, hit["primitive_ids"].numpy(), 0).astype(np.int64)
    uv = hit["primitive_uvs"].numpy().astype(np.float64)
    corners = srgb8_to_linear(colours)[triangles[prim]]          # (N, 3 corners, 3)
    bary = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
    colour = np.einsum("nk,nkc->nc", bary, corners) * (0.25 + 0.85 * shade)[:, None]
    out = np.where(hit_mask[:, None], linear_to_srgb8(colour), 30).astype(np.uint8)
    return out.reshape(height, width, 3)


def with_colour_bar(image: np.ndarray, vmin: float, vmax: float, *, label: str = "", ticks: int = 5) -> np.ndarray:
    """``image`` (RGB, turbo-coloured from ``vmin`` to ``vmax``) with a labelled colour bar beside it."""
    h = image.shape[0]
    bar_w, text_w = max(12, h // 25), 70
    ramp = np.linspace(1.0, 0.0, h)[:, None].repeat(bar_w, axis=1)
    bar = colour_map(ramp, np.ones(ramp.shape, bool), vmin=0.0, vmax=1.0)
    panel = np.full((h, bar_w + text_w, 3), 255, np.uint8)
    panel[:, :bar_w] = bar
    scale = max(0.35, min(0.6, h / 900))
    for i in range(ticks):
        frac = i / max(ticks - 1, 1)
        y = round((1 - frac) * (h - 1))
        y_text = min(max(y + 4, 12), h - 3)
        cv2.line(panel, (bar_w, y), (bar_w + 4, y), (0, 0, 0), 1)
        cv2.putText(panel, f"{vmin + frac * (vmax - vmin):.4g}", (bar_w + 6, y_text), cv2.FONT_HERSHEY_SIMPLEX,
                    scale, (0, 0, 0), 1, cv2.LINE_AA)
    if label:
        cv2.putText(panel, label, (bar_w + 6, h // 2), cv2.FONT_HERSHEY_SIMPLEX, scale, (80, 80, 80), 1, cv2.LINE_AA)
    gap = np.full((h, 6, 3), 255, np.uint8)
    return np.hstack([image, gap, panel])


def disparity_preview(disparity: np.ndarray, min_disp: float, max_disp: float) -> np.ndarray:
    """An RGB preview of a disparity map (turbo colours, black where unknown) with a colour bar in pixels."""
    valid = np.isfinite(disparity)
    image = colour_map(disparity, valid, vmin=float(min_disp), vmax=float(max_disp))
    return with_colour_bar(image, float(min_disp), float(max_disp), label="px")
