"""Line-laser sheets rendered as a light source of the simulated world.

A Ciclop-like pair of line lasers stands beside the camera: each laser's apex
is at the camera's height and horizontal distance from the turntable axis, at
``azimuth_deg`` about the axis from the camera (seen from above, counter-
clockwise positive, so laser 0 at -30 deg is on the camera's left and laser 1
at +30 deg on its right), and fans a vertical sheet through the axis (shifted
sideways by ``axis_offset_m``). The lasers are fixed in the rig; the platform
turns through their sheets.

Irradiance at a surface point ``p`` (rig frame) of laser ``i`` with the unit
sheet normal ``n``, offset ``d`` and apex ``o``::

    E = peak * cos(incidence) * (d0 / |p - o|) * profile(n . p - d) * speckle

* ``profile`` is a Gaussian of standard deviation ``sigma_m`` across the sheet
  (0.5 mm by default: a focused diode line at 0.7 m), **averaged over the
  camera pixel's footprint**: the distance to the sheet is linearised over the
  pixel (its gradient along the image x and y from the facet normal and the
  pixel ray), the average over x is exact (a difference of error functions)
  and the one over y is folded into a wider Gaussian (variance + g_y^2 / 12).
  Without it a stripe narrower than a pixel (a 320-pixel test camera sees
  1.7 mm per pixel) would be point-sampled and vanish or alias.
* ``d0 / |p - o|``: a fan spreads in one dimension only, so the fall-off is
  1/distance, relative to the apex-to-axis distance ``d0``.
* Shadows: an occlusion ray from each candidate point towards the apex, cast in
  the turntable frame with ``world.scene`` (like the projector shadows of
  :mod:`sim.render.renderer`), and against the calibration board when there is one.
* Speckle: a multiplicative, unit-mean gamma-distributed factor per pixel with
  contrast (std / mean) ``speckle_contrast``, drawn from a generator seeded
  with the true angle, the board's state and the laser index, so the same
  scene state gives the same speckle (a resumed session re-renders it exactly).
* Points outside the fan (``fan_half_angle_deg`` about the direction to the
  target point) get no light.

The source returns radiance (albedo x irradiance) in the renderer's units
(relative to the projector's full white at its working distance), grey.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.special import ndtr

from calibration import frames
from calibration.rig_calibration import LaserPlane
from sim.rig_config import SimRigConfig
from sim.world import mechanics

_SHADOW_TNEAR_M = 2e-5
_PRESELECT_M = 0.02          # only points this close to a sheet are considered at all
_PROFILE_SIGMAS = 5.0        # the profile is cut off this many (widened) sigmas from the sheet


@dataclass(frozen=True)
class LaserSheetConfig:
    """Placement and photometry of the simulated line lasers (metres, degrees).

    Attributes
    ----------
    azimuth_deg : tuple of float
        Per laser, its apex's azimuth about the turntable axis relative to the
        camera's (counter-clockwise seen from above; negative is the camera's left).
    distance_m : float or None
        Horizontal distance of the apexes from the axis; None: the camera's.
    height_m : float or None
        Height of the apexes above the platform; None: the camera's.
    axis_offset_m : float
        Sideways shift of each sheet from the axis (0: the sheets contain the axis).
    sigma_m : float
        Gaussian standard deviation of the sheet's thickness profile.
    peak : float
        Irradiance at the sheet's centre, normal incidence, distance ``d0``,
        relative to the projector's full white (the ambient light is ``ambient`` of it).
    fan_half_angle_deg : float
        Half the fan angle, about the direction from the apex to the target point.
    speckle_contrast : float
        Standard deviation over mean of the multiplicative speckle (0: none).
    """

    azimuth_deg: tuple[float, ...] = (-30.0, 30.0)
    distance_m: float | None = None
    height_m: float | None = None
    axis_offset_m: float = 0.0
    sigma_m: float = 0.0005
    peak: float = 1.0
    fan_half_angle_deg: float = 40.0
    speckle_contrast: float = 0.15

    def __post_init__(self) -> None:
        if not self.azimuth_deg:
            raise ValueError("need at least one laser")
        if not (self.sigma_m > 0 and self.peak > 0 and 0 < self.fan_half_angle_deg < 90
                and self.speckle_contrast >= 0):
            raise ValueError("need sigma_m > 0, peak > 0, 0 < fan_half_angle_deg < 90, speckle_contrast >= 0")

    @property
    def count(self) -> int:
        return len(self.azimuth_deg)


@dataclass(frozen=True, eq=False)
class Sheet:
    """One laser in the rig frame: apex, unit normal and offset (``normal . x = offset_m``), aim."""

    apex: np.ndarray
    normal: np.ndarray
    offset_m: float
    aim: np.ndarray
    d0_m: float


def laser_sheets(rig: SimRigConfig, lasers: LaserSheetConfig = LaserSheetConfig()) -> list[Sheet]:
    """The lasers' sheets in the rig frame (the turntable frame at a true angle of zero)."""
    eye = frames.invert(rig.camera_from_base())[:3, 3]
    cam_azimuth = np.arctan2(eye[1], eye[0])
    radius = np.hypot(eye[0], eye[1]) if lasers.distance_m is None else lasers.distance_m
    height = eye[2] if lasers.height_m is None else lasers.height_m
    out = []
    for az_deg in lasers.azimuth_deg:
        a = cam_azimuth + np.deg2rad(az_deg)
        radial = np.array([np.cos(a), np.sin(a), 0.0])
        normal = np.array([-np.sin(a), np.cos(a), 0.0])      # horizontal, perpendicular to the sheet
        apex = radius * radial + np.array([0.0, 0.0, height]) + lasers.axis_offset_m * normal
        target = rig.target() + lasers.axis_offset_m * normal
        aim = (target - apex) / np.linalg.norm(target - apex)
        out.append(Sheet(apex, normal, float(normal @ apex), aim, float(np.linalg.norm(target - apex))))
    return out


def true_laser_planes(rig: SimRigConfig, lasers: LaserSheetConfig = LaserSheetConfig()) -> list[LaserPlane]:
    """The true laser planes in the camera frame, in laser index order.

    The normal is oriented so that ``distance_m >= 0`` (pointing from the
    camera centre towards the plane), the convention of
    :func:`calibration.laser_planes.fit_laser_plane`.
    """
    camera_from_rig = rig.camera_from_base()
    planes = []
    for sheet in laser_sheets(rig, lasers):
        n = frames.rotate(camera_from_rig, sheet.normal)
        d = float(n @ frames.apply(camera_from_rig, sheet.apex))
        if d < 0:
            n, d = -n, -d
        planes.append(LaserPlane(n, d, 0.0))
    return planes


class LaserSheetSource:
    """The lasers as a light source of :mod:`sim.render.renderer` (``radiance(renderer, geometry)``).

    Lit while ``world.lasers_on[i]``; the per-laser radiance of the current view
    geometry is cached, so laser-on and laser-off frames of one station cost one
    evaluation per laser.
    """

    def __init__(self, world, config: LaserSheetConfig = LaserSheetConfig(), *, seed: int = 0) -> None:
        self.world = world
        self.config = config
        self.seed = int(seed)
        self.sheets = laser_sheets(world.config, config)
        self._cache_key = None
        self._cache: dict[int, np.ndarray] = {}

    def radiance(self, renderer, geometry) -> np.ndarray | None:
        on = [i for i in range(self.config.count) if i < len(self.world.lasers_on) and self.world.lasers_on[i]]
        if not on:
            return None
        key = (id(renderer), id(geometry), geometry.angle_deg, getattr(self.world, "scene_version", 0))
        if key != self._cache_key:
            self._cache_key, self._cache = key, {}
        total = None
        for i in on:
            if i not in self._cache:
                self._cache[i] = self._laser_radiance(renderer, geometry, i)
            total = self._cache[i] if total is None else total + self._cache[i]
        return total

    def _state_bytes(self, index: int, angle_deg: float) -> bytes:
        h = hashlib.blake2b(digest_size=8)
        h.update(np.float64(angle_deg).tobytes())
        h.update(index.to_bytes(2, "little"))
        board = getattr(self.world, "board", None)
        if board is not None:
            h.update(np.asarray(board.frame_from_board, np.float64).tobytes())
        return h.digest()

    def _laser_radiance(self, renderer, g, index: int) -> np.ndarray:
        cfg, sheet = self.config, self.sheets[index]
        cam = renderer.camera
        camera_from_rig = frames.invert(renderer.rig_from_camera)     # the camera this renderer draws
        n_c = frames.rotate(camera_from_rig, sheet.normal)
        apex_c = frames.apply(camera_from_rig, sheet.apex)
        aim_c = frames.rotate(camera_from_rig, sheet.aim)
        d_c = float(n_c @ apex_c)
        out = np.zeros(g.shape, np.float32)
        p_all = g.points_camera
        s_all = p_all @ n_c - d_c
        sel = np.flatnonzero(np.abs(s_all) < _PRESELECT_M)
        if sel.size == 0:
            return out
        p, m, s = p_all[sel], g.normals_camera[sel], s_all[sel]
        # Footprint of a pixel on the surface: d(point)/d(pixel x, y) on the facet's plane.
        z = p[:, 2]
        r = p / z[:, None]
        m_r = np.einsum("ij,ij->i", m, r)
        n_r = r @ n_c
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.abs(m_r) > 1e-6, n_r / m_r, 0.0)
        gx = np.abs(z / cam.K[0, 0] * (n_c[0] - ratio * m[:, 0]))
        gy = np.abs(z / cam.K[1, 1] * (n_c[1] - ratio * m[:, 1]))
        cap = 50.0 * cfg.sigma_m
        gx, gy = np.minimum(gx, cap), np.minimum(gy, cap)
        sigma_y = np.sqrt(cfg.sigma_m**2 + gy**2 / 12.0)
        near = np.abs(s) < _PROFILE_SIGMAS * sigma_y + gx / 2
        # Light direction, incidence, fan.
        to_apex = apex_c - p
        dist = np.linalg.norm(to_apex, axis=1)
        light = to_apex / dist[:, None]
        cos = np.einsum("ij,ij->i", m, light)
        in_fan = -(light @ aim_c) >= np.cos(np.deg2rad(cfg.fan_half_angle_deg))
        cand = np.flatnonzero(near & (cos > 0) & in_fan)
        if cand.size == 0:
            return out
        lit = ~self._shadowed(p[cand], light[cand], g.angle_deg, renderer.rig_from_camera)
        cand = cand[lit]
        if cand.size == 0:
            return out
        sc, gxc, syc = s[cand], gx[cand], sigma_y[cand]
        wide = gxc > 1e-3 * cfg.sigma_m
        with np.errstate(divide="ignore", invalid="ignore"):
            box = cfg.sigma_m * np.sqrt(2 * np.pi) / gxc * (ndtr((sc + gxc / 2) / syc) - ndtr((sc - gxc / 2) / syc))
        point = cfg.sigma_m / syc * np.exp(-0.5 * (sc / syc) ** 2)
        profile = np.where(wide, box, point)
        albedo = np.asarray(g.albedo)[sel[cand]]
        if albedo.ndim == 2:
            albedo = albedo.mean(axis=1)
        value = albedo * cfg.peak * cos[cand] * (sheet.d0_m / dist[cand]) * profile
        if cfg.speckle_contrast > 0:
            k = 1.0 / cfg.speckle_contrast**2
            rng = np.random.default_rng([self.seed, int.from_bytes(self._state_bytes(index, g.angle_deg), "little")])
            value = value * rng.gamma(k, 1.0 / k, size=value.shape)
        flat = out.reshape(-1)
        flat[g.index[sel[cand]]] = value.astype(np.float32)
        return out

    def _shadowed(self, p_cam: np.ndarray, light_cam: np.ndarray, angle_deg: float,
                  rig_from_camera: np.ndarray) -> np.ndarray:
        """(K,) bool: something lies between the points (camera frame) and the laser's apex."""
        tt_from_cam = mechanics.turntable_from_rig(self.world.config, angle_deg) @ rig_from_camera
        rays = np.empty((len(p_cam), 6), np.float32)
        rays[:, :3] = frames.apply(tt_from_cam, p_cam)
        rays[:, 3:] = frames.rotate(tt_from_cam, light_cam)
        hit = self.world.scene.test_occlusions(o3d.core.Tensor.from_numpy(rays),
                                               tnear=_SHADOW_TNEAR_M).numpy().astype(bool)
        board = getattr(self.world, "board", None)
        if board is not None:
            board_from_cam = frames.invert(board.rig_from_board(
                mechanics.rig_from_turntable(self.world.config, angle_deg))) @ rig_from_camera
            hit |= board.occludes(frames.apply(board_from_cam, p_cam), frames.rotate(board_from_cam, light_cam),
                                  tnear=_SHADOW_TNEAR_M)
        return hit
