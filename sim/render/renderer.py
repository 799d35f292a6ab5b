"""The renderer: camera images of the world lit by the projector.

Rendering is split in two. The *geometry pass* (:meth:`Renderer.geometry`) runs
once per true turntable angle: it casts one ray per camera pixel centre into
the turntable-frame scene, and for each hit computes the point, the facet
normal, the albedo, the point's position in the projector image (through the
projector's distortion), whether the projector sees it (facing it, not
shadowed: an occlusion ray towards the projector centre, and inside the
projector image), the cosine of incidence and the 1/d^2 fall-off relative to
the working distance. A *capture* (:meth:`Renderer.render`) then only samples
the shown projector image with those maps and models the camera:

1. projector image -> linear intensity (``projector_gamma``), Gaussian blur of
   ``projector_blur_px`` (defocus and pixel fill), bilinear sampling;
2. radiance = albedo * (ambient + peak * cos / (d/d0)^2 * projector light)
   (Lambertian; the ambient light is uniform and unshadowed), plus the
   radiance of every extra light source in ``world.light_sources`` (objects
   with ``radiance(renderer, geometry) -> (H, W) float32 array or None``, in
   the same units as the projector term, e.g. the line lasers);
3. optical blur of ``camera_blur_px``;
4. electrons = radiance * sensitivity * exposure, with shot noise (Gaussian
   approximation of Poisson) and read noise, clipped at 0 and the full well;
5. gain, clipping at full scale, gamma encoding and quantisation to ``bit_depth``.

Pixels whose ray hits nothing see black (plus read noise). Noise is drawn
from a generator seeded with ``(seed, sequence)``, so a frame depends only on
the scene, the settings, the seed and the frame number.

RGB: if the projector shows an (h, w, 3) image the capture is (H, W, 3)
(three channels rendered independently, surfaces at their grey albedo);
otherwise (H, W). With ``camera_colour`` the camera is an RGB camera: frames
are always (H, W, 3), each channel sees its own albedo (a grey pattern lights
all three, an RGB pattern each its own), with ``colour_crosstalk`` mixing the
channels before the sensor noise. A monochrome camera sees the luminance of
RGB albedo (:data:`sim.world.materials.LUMINANCE`).

Materials, the calibration board and the hard-surface effects: each geometry
id has a :class:`~sim.world.materials.Material` (textures are evaluated at the hit
point, the board's print averaged over each pixel's footprint); the board of
``world.board`` is intersected analytically (:mod:`sim.world.board`), merged
with the scene hits (nearest wins) and tested by every shadow ray, and the
scene's triangles shadow it. The specular lobe, subsurface spread and
interreflection of :mod:`sim.render.light_transport` are applied in step 2 when
turned on; with all of them off and a monochrome camera, step 2 is the exact
expression above (frames are bit-identical to the renderer without them).

A renderer renders one camera: the rig's main camera by default, or any other
(``camera_model``, ``rig_from_camera``), e.g. the second camera of a stereo rig.
"""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from calibration import frames
from sim.optics.defocus import BlurLevels, Coma, blur, coc_sigma_px, levels_spanning
from sim.render import light_transport, projector_light, sensor
from sim.world import board as board_prop
from sim.world import mechanics
from sim.world.scene import ProjectorState, World

log = logging.getLogger(__name__)

_SHADOW_TNEAR_M = 2e-5      # start of shadow rays past their surface point (float32-safe)
_OUTSIDE = -1.0e4           # remap coordinate for pixels with no projector light
_LUT_BITS = 18              # linear-signal resolution before gamma encoding


@dataclass(eq=False)
class ViewGeometry:
    """Geometry of one view: per-hit arrays plus the full-image maps a capture needs.

    Per-hit arrays follow ``index`` (flat pixel indices, row-major, of the
    pixels whose ray hits the object or the platform); :meth:`image` scatters
    them into an image of the camera's ``shape``.

    Attributes
    ----------
    angle_deg : float
        The true turntable angle (rig frame) the view was computed for.
    shape : (H, W)
    index : (K,) int64
    geometry_id : (K,) int64
        World geometry id of each hit (``World.object_id`` / ``platform_id`` / ``board_id``).
    points_camera, normals_camera : (K, 3) float64
        Hit points and facet normals (towards the camera) in the camera frame;
        ``points_camera[:, 2]`` is the depth.
    albedo : (K,) float64
        Grey (luminance) albedo; the board's print averaged over each pixel's footprint.
    projector_xy : (K, 2) float64
        Continuous projector pixel coordinates of the hit points (pixel centres at integers).
    lit : (K,) bool
        The projector illuminates the point (facing it, unshadowed, inside its image).
    map_x, map_y : (H, W) float32
        ``cv2.remap`` maps into the projector image (far outside where unlit).
    projector_gain : (H, W) float32
        albedo * peak * cos(incidence) * (d0 / d)^2 where lit, else 0.
    ambient_term : (H, W) float32
        albedo * ambient * peak ((H, W, 3) for a colour camera).
    scene_version : int
        ``World.scene_version`` the view was computed for.
    albedo_rgb : (K, 3) float64 or None
        Per-channel albedo (colour camera only).
    surface : light_transport.SurfaceMaps or None
        The maps of the hard-surface effects and colour (None when all are off:
        the capture then uses ``projector_gain`` and ``ambient_term`` alone).
    """

    angle_deg: float
    shape: tuple[int, int]
    index: np.ndarray
    geometry_id: np.ndarray
    points_camera: np.ndarray
    normals_camera: np.ndarray
    albedo: np.ndarray
    projector_xy: np.ndarray
    lit: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray
    projector_gain: np.ndarray
    ambient_term: np.ndarray
    scene_version: int = 0
    albedo_rgb: np.ndarray | None = None
    surface: light_transport.SurfaceMaps | None = None
    #: (K,) projector-frame depth of the hits (for the projector's defocus).
    projector_depth: np.ndarray | None = None
    #: The realism path's per-view blur weights (camera, projector), made on first use.
    blur_levels: dict | None = None

    def image(self, values: np.ndarray, fill, dtype=None) -> np.ndarray:
        """Scatter per-hit ``values`` ((K,) or (K, C)) into an image, ``fill`` elsewhere."""
        values = np.asarray(values)
        out = np.full((self.shape[0] * self.shape[1],) + values.shape[1:], fill,
                      values.dtype if dtype is None else dtype)
        out[self.index] = values
        return out.reshape(self.shape + values.shape[1:])


class Renderer:
    """Renders camera frames of a :class:`~sim.world.scene.World`; caches the geometry of the last angle.

    Parameters
    ----------
    world : World
    camera_model : CameraModel, optional
        The rendered camera's intrinsics; the rig configuration's camera by default.
    rig_from_camera : (4, 4), optional
        The rendered camera's pose in the rig frame; the main camera's by default.
    noise_stream : int
        Selects this camera's sensor-noise stream (cameras of one rig differ).
    """

    def __init__(self, world: World, *, camera_model=None, rig_from_camera: np.ndarray | None = None,
                 noise_stream: int = 1) -> None:
        self.world = world
        cfg = world.config
        self.camera = cfg.camera_lens() if camera_model is None else camera_model
        self.projector = cfg.projector_lens()
        if rig_from_camera is None:
            self._rig_from_camera = frames.invert(cfg.camera_from_base())
            self._camera_from_projector = cfg.camera_from_projector()
        else:
            self._rig_from_camera = np.array(rig_from_camera, dtype=float)
            self._camera_from_projector = frames.invert(self._rig_from_camera) @ cfg.rig_from_projector()
        self._noise_stream = int(noise_stream)
        self._d0 = cfg.projector_working_distance_m()
        self._sensitivity = cfg.sensitivity_e_per_s()
        self._geometry: ViewGeometry | None = None
        self._pattern_version = -1
        self._pattern: np.ndarray | None = None
        levels = (1 << cfg.bit_depth) - 1
        self._out_dtype = np.uint8 if cfg.bit_depth <= 8 else np.uint16
        x = np.linspace(0.0, 1.0, 1 << _LUT_BITS)
        self._lut = np.round(x ** cfg.gamma * levels).astype(self._out_dtype)
        self._realism = realism_on(cfg)
        if self._realism:
            self._projector_levels = projector_light.levels(cfg, float(self.projector.K[0, 0]))
            self._camera_levels = _camera_levels(cfg, float(self.camera.K[0, 0]))
            k = self.camera.K
            self._camera_coma = Coma(self.camera.shape, (float(k[0, 2]), float(k[1, 2])), cfg.camera_psf_asymmetry,
                                     cfg.camera_psf_tail_px * cfg.camera_scale)
            self._projector_coma = projector_light.projector_coma(cfg, self.projector)
            self._light_cache: list[tuple[int, list[np.ndarray] | None]] = []
            self._radiance_cache: list[tuple[ViewGeometry, tuple, np.ndarray]] = []
            self._patterns: tuple | None = None

    @property
    def rig_from_camera(self) -> np.ndarray:
        """Pose of the rendered camera in the rig frame (a copy)."""
        return self._rig_from_camera.copy()

    @property
    def camera_from_projector(self) -> np.ndarray:
        """The projector frame to the rendered camera's frame (a copy)."""
        return self._camera_from_projector.copy()

    # Geometry pass.
    def geometry(self) -> ViewGeometry:
        """The view geometry at the world's current true angle (cached)."""
        angle = self.world.true_angle_deg
        g = self._geometry
        if g is None or g.angle_deg != angle or g.scene_version != self.world.scene_version:
            t0 = time.perf_counter()
            self._geometry = self._compute_geometry(angle)
            log.debug("geometry pass at %.4f deg: %.3f s", angle, time.perf_counter() - t0)
        return self._geometry

    def _compute_geometry(self, angle_deg: float) -> ViewGeometry:
        world, cfg, cam, proj = self.world, self.world.config, self.camera, self.projector
        tt_from_cam = mechanics.turntable_from_rig(cfg, angle_deg) @ self._rig_from_camera
        rays_cam = cam.pixel_rays().reshape(-1, 3)
        rays = np.empty((rays_cam.shape[0], 6), np.float32)
        rays[:, :3] = tt_from_cam[:3, 3]
        rays[:, 3:] = frames.rotate(tt_from_cam, rays_cam)
        ans = world.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        t = ans["t_hit"].numpy()
        board = world.board
        if board is None:
            idx = np.flatnonzero(np.isfinite(t))
            on_board = np.zeros(len(idx), bool)
        else:   # merge the board's exact hits with the scene's: nearest wins
            rig_from_board = board.rig_from_board(mechanics.rig_from_turntable(cfg, angle_deg))
            board_from_cam = frames.invert(frames.invert(self._rig_from_camera) @ rig_from_board)
            t_board, n_board = board_prop.camera_hits(board, board_from_cam, rays_cam)
            nearer = t_board < t
            t = np.where(nearer, t_board, t)
            idx = np.flatnonzero(np.isfinite(t))
            on_board = nearer[idx]
        # Rays are (x/z, y/z, 1) in the camera frame, so t is the camera-frame depth.
        p_cam = rays_cam[idx].astype(np.float64) * t[idx, None].astype(np.float64)
        n_cam = frames.rotate(frames.invert(tt_from_cam),
                              ans["primitive_normals"].numpy()[idx].astype(np.float64))
        gid = ans["geometry_ids"].numpy()[idx].astype(np.int64)
        if board is not None:
            n_cam[on_board] = frames.rotate(frames.invert(board_from_cam), n_board[idx[on_board]])
            gid[on_board] = world.board_id
        n_cam[np.einsum("ij,ij->i", n_cam, p_cam) > 0] *= -1.0
        albedo = np.zeros(len(idx))
        for geometry, a in world.albedo_by_id.items():
            albedo[gid == geometry] = a
        light_transport.textured_albedo(world, gid, p_cam, tt_from_cam, albedo)
        if board is not None:
            printed = on_board & (n_board[idx, 2] < 0)
            albedo[printed] = board_prop.print_reflectance(board, board_from_cam, rays_cam, idx[printed],
                                                           cam.width)
        # Projector light: direction, incidence, fall-off and image position (camera frame).
        to_proj = self._camera_from_projector[:3, 3] - p_cam
        dist = np.linalg.norm(to_proj, axis=1)
        l_cam = to_proj / dist[:, None]
        cos = np.einsum("ij,ij->i", n_cam, l_cam)
        uv, z = proj.project(frames.apply(frames.invert(self._camera_from_projector), p_cam))
        inside = ((z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= proj.width - 0.5)
                  & (uv[:, 1] >= -0.5) & (uv[:, 1] <= proj.height - 0.5))
        # Shadows: occlusion rays (turntable frame) from candidates towards the projector centre.
        cand = np.flatnonzero((cos > 0) & inside)
        shadow_rays = np.empty((len(cand), 6), np.float32)
        shadow_rays[:, :3] = frames.apply(tt_from_cam, p_cam[cand])
        shadow_rays[:, 3:] = frames.rotate(tt_from_cam, l_cam[cand])
        lit = np.zeros(len(idx), bool)
        lit[cand] = ~world.scene.test_occlusions(o3d.core.Tensor.from_numpy(shadow_rays),
                                                 tnear=_SHADOW_TNEAR_M).numpy().astype(bool)
        if board is not None:   # the board shadows the scene (not itself: a box is convex)
            off = cand[~on_board[cand]]
            lit[off] &= ~board.occludes(frames.apply(board_from_cam, p_cam[off]),
                                        frames.rotate(board_from_cam, l_cam[off]), tnear=_SHADOW_TNEAR_M)
        gain = np.where(lit, albedo * cfg.projector_peak * cos * (self._d0 / dist) ** 2, 0.0)
        geometry = ViewGeometry(
            angle_deg=angle_deg, shape=cam.shape, index=idx, geometry_id=gid, points_camera=p_cam,
            normals_camera=n_cam, albedo=albedo, projector_xy=uv, lit=lit,
            map_x=None, map_y=None, projector_gain=None, ambient_term=None, projector_depth=z)
        uv_lit = np.where(lit[:, None], uv, _OUTSIDE).astype(np.float32)
        geometry.map_x = geometry.image(uv_lit[:, 0], _OUTSIDE)
        geometry.map_y = geometry.image(uv_lit[:, 1], _OUTSIDE)
        geometry.projector_gain = geometry.image(gain.astype(np.float32), 0.0)
        geometry.ambient_term = geometry.image((albedo * cfg.ambient * cfg.projector_peak)
                                               .astype(np.float32), 0.0)
        geometry.scene_version = world.scene_version
        geometry.surface = light_transport.surface_maps(
            world, geometry, cos=cos, l_cam=l_cam, dist=dist, d0=self._d0,
            focal_px=float(cam.K[0, 0]), tt_from_cam=tt_from_cam)
        return geometry

    # Captures.
    def _projector_light(self) -> np.ndarray | None:
        """The shown image as blurred linear intensity in [0, 1] (cached per image), or None when dark."""
        world = self.world
        if world.projector_version != self._pattern_version:
            self._pattern_version = world.projector_version
            image = world.projector_image
            if image is None or not image.any():
                self._pattern = None if image is None or image.ndim == 2 else np.zeros(image.shape, np.float32)
            else:
                lin = (image.astype(np.float32) * (1.0 / 255.0)) ** world.config.projector_gamma
                sigma = world.config.projector_blur_px
                self._pattern = cv2.GaussianBlur(lin, (0, 0), sigma) if sigma > 0 else lin
        return self._pattern

    def render(self, *, exposure_s: float, gain: float, sequence: int, seed: int,
               start_s: float | None = None) -> np.ndarray:
        """One camera frame of the current world state.

        Parameters
        ----------
        exposure_s, gain : float
            Camera settings.
        sequence : int
            Frame number; with ``seed`` it selects the noise.
        seed : int
        start_s : float, optional
            Virtual time the exposure starts (for a projector that is not blocking, whose output
            may change during the frame); None: the image last given is on throughout.

        Returns
        -------
        (H, W) or (H, W, 3) array, uint8 (``bit_depth`` <= 8) or uint16.
        """
        if self._realism:
            return self._render_realistic(exposure_s, gain, sequence, seed, start_s)
        cfg = self.world.config
        g = self.geometry()
        light = self._projector_light()
        if g.surface is not None:
            if light is not None:
                light = cv2.remap(light, g.map_x, g.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            radiance = light_transport.radiance(g, light, cfg)
        elif light is None:
            radiance = g.ambient_term.copy()
        else:
            light = cv2.remap(light, g.map_x, g.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            if light.ndim == 3:
                radiance = light * g.projector_gain[..., None] + g.ambient_term[..., None]
            else:
                radiance = cv2.multiply(light, g.projector_gain)
                cv2.add(radiance, g.ambient_term, dst=radiance)
        radiance = self._other_light(g, radiance)
        if cfg.camera_blur_px > 0:
            radiance = cv2.GaussianBlur(radiance, (0, 0), cfg.camera_blur_px)
        electrons = radiance * np.float32(self._sensitivity * exposure_s)
        return self._encode(electrons, gain=gain, sequence=sequence, seed=seed)

    def _other_light(self, g: ViewGeometry, radiance: np.ndarray) -> np.ndarray:
        """Add the world's other light sources (lasers) and the colour camera's crosstalk."""
        cfg = self.world.config
        for source in self.world.light_sources:
            extra = source.radiance(self, g)
            if extra is not None:
                radiance = radiance + (extra[..., None] if radiance.ndim == 3 and extra.ndim == 2 else extra)
        if cfg.camera_colour and cfg.colour_crosstalk > 0:
            radiance = light_transport.crosstalk(radiance, cfg.colour_crosstalk)
        return radiance

    def _encode(self, electrons: np.ndarray, *, gain: float, sequence: int, seed: int,
                noise: np.ndarray | None = None) -> np.ndarray:
        """Shot and read noise, the full well, gain, gamma encoding and quantisation (``electrons`` is reused).

        ``noise`` (standard normal, ``electrons``' shape) is drawn here unless given.
        """
        cfg = self.world.config
        if noise is None:
            rng = np.random.default_rng([int(seed), self._noise_stream, int(sequence)])
            noise = rng.standard_normal(electrons.shape, dtype=np.float32)
        sigma = np.sqrt(electrons + np.float32(cfg.read_noise_e**2))
        electrons += sigma * noise
        np.clip(electrons, 0.0, cfg.full_well_e, out=electrons)
        scale = np.float32(gain / cfg.full_well_e * ((1 << _LUT_BITS) - 1))
        code = electrons * scale
        np.minimum(code, np.float32((1 << _LUT_BITS) - 1), out=code)
        code += np.float32(0.5)
        return self._lut[code.astype(np.int32)]

    # The realism path (sim.profiles): defocus, coma, a real projector's light and timing, sensor patterns.
    def frame_state_key(self, start_s: float | None, exposure_s: float) -> bytes:
        """The world's state key for a frame exposed from ``start_s`` (what was on the projector's output)."""
        parts = self._exposure_parts(start_s, exposure_s)
        if parts is None:
            return self.world.state_key()
        if len(parts) == 1 and parts[0][1] is None:
            return self.world.state_key(projector_digest=parts[0][0].digest)
        h = hashlib.blake2b(digest_size=8)
        for state, rows in parts:
            h.update(state.digest or b"dark")
            h.update(np.round(rows * 1e4).astype(np.int32).tobytes())
        return self.world.state_key(projector_digest=h.digest())

    def _exposure_parts(self, start_s: float | None, exposure_s: float):
        cfg = self.world.config
        if not self._realism or cfg.projector_blocking or start_s is None:
            return None
        window = exposure_s + (cfg.camera_readout_s if cfg.camera_shutter == "rolling" else 0.0)
        return sensor.row_weights(cfg, self.camera.height, start_s, exposure_s,
                                  self.world.projector_states(start_s, start_s + window))

    def _render_realistic(self, exposure_s: float, gain: float, sequence: int, seed: int,
                          start_s: float | None) -> np.ndarray:
        cfg = self.world.config
        g = self.geometry()
        parts = self._exposure_parts(start_s, exposure_s) or [(self.world.projector_timeline[-1], None)]
        radiance = None
        for state, rows in parts:
            r = self._scene_radiance(g, state)
            if rows is not None:
                r = r * (rows[:, None] if r.ndim == 2 else rows[:, None, None])
            radiance = r if radiance is None else radiance + r
        electrons = radiance * np.float32(self._sensitivity * exposure_s)
        if self._patterns is None:
            self._patterns = sensor.fixed_patterns(cfg, self.camera, seed=seed, stream=self._noise_stream)
        gain_map, offset = self._patterns
        if gain_map is not None:
            electrons *= gain_map if electrons.ndim == 2 else gain_map[..., None]
        if offset is not None:
            electrons += offset if electrons.ndim == 2 else offset[..., None]
            np.maximum(electrons, 0.0, out=electrons)
        return self._encode(electrons, gain=gain, sequence=sequence, seed=seed,
                            noise=self._bank_noise(electrons.shape, seed=seed, sequence=sequence))

    def _bank_noise(self, shape: tuple[int, ...], *, seed: int, sequence: int) -> np.ndarray:
        """Standard normal noise for one frame, cut from a bank drawn once per camera.

        Drawing 1.3 million normals costs more than the rest of the sensor model, and the realism
        path renders more frames (the ones a measured latency discards), so each frame takes a
        seeded offset into a bank of 2^22 values more than a frame and a seeded sign: within a
        frame the noise is as independent as drawn noise; one pixel's noise in two frames is
        independent unless their offsets coincide (probability ~1e-6 per pair).
        """
        size = int(np.prod(shape))
        bank = getattr(self, "_noise_bank", None)
        if bank is None or len(bank) < size + (1 << 22):
            bank = np.random.default_rng([int(seed), self._noise_stream, 77]).standard_normal(
                size + (1 << 22), dtype=np.float32)
            self._noise_bank = bank
        rng = np.random.default_rng([int(seed), self._noise_stream, int(sequence)])
        start = int(rng.integers(0, len(bank) - size))
        noise = bank[start : start + size].reshape(shape)
        return -noise if rng.random() < 0.5 else noise

    def _scene_radiance(self, g: ViewGeometry, state: ProjectorState) -> np.ndarray:
        """Radiance at the sensor (after the lens's blur) with ``state`` on the projector (cached, read-only)."""
        key = (state.version, tuple(bool(on) for on in self.world.lasers_on))
        for geometry, k, value in self._radiance_cache:
            if geometry is g and k == key:
                return value
        cfg = self.world.config
        light = self._sampled_light(g, state)
        if g.surface is not None:
            radiance = light_transport.radiance(g, light, cfg)
        elif light is None:
            radiance = g.ambient_term.copy()
        elif light.ndim == 3:
            radiance = light * g.projector_gain[..., None] + g.ambient_term[..., None]
        else:
            radiance = light * g.projector_gain + g.ambient_term
        radiance = self._other_light(g, radiance)
        levels = self._blur_levels(g)["camera"]
        radiance = levels.apply(radiance) if levels is not None else blur(radiance, cfg.camera_blur_px)
        radiance = self._camera_coma.apply(radiance)
        radiance = np.asarray(radiance, np.float32)
        radiance.setflags(write=False)
        self._radiance_cache = [*self._radiance_cache[-2:], (g, key, radiance)]
        return radiance

    def _sampled_light(self, g: ViewGeometry, state: ProjectorState) -> np.ndarray | None:
        """The projector's light reaching each camera pixel's point (per unit gain), or None when off."""
        if state.image is None:
            return None
        layers = None
        for version, value in self._light_cache:
            if version == state.version:
                layers = value
        if layers is None:
            layers = projector_light.light_levels(self.world.config, state.image, self._projector_levels,
                                                  self._projector_coma)
            self._light_cache = [*self._light_cache[-3:], (state.version, layers)]
        sampled = [cv2.remap(layer, g.map_x, g.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                   for layer in layers]
        return self._blur_levels(g)["projector"].blend(sampled)

    def _blur_levels(self, g: ViewGeometry) -> dict:
        """Per-view weights of the camera's and the projector's blur levels (depend on geometry only)."""
        if g.blur_levels is None:
            cfg = self.world.config
            sigma = projector_light.defocus_sigma_px(cfg, g.projector_depth, float(self.projector.K[0, 0]))
            out = {"projector": BlurLevels.mix(self._projector_levels, g.image(sigma, np.nan)), "camera": None}
            if cfg.camera_f_number > 0:
                depth = g.image(g.points_camera[:, 2], np.nan)
                far = float(np.nanmax(depth)) if np.isfinite(depth).any() else cfg.camera_distance_m
                depth = np.where(np.isfinite(depth), depth, far)
                out["camera"] = BlurLevels.mix(self._camera_levels, _camera_sigma(cfg, depth,
                                                                                  float(self.camera.K[0, 0])))
            g.blur_levels = out
        return g.blur_levels


def realism_on(cfg) -> bool:
    """Whether any effect of the realism path is on (otherwise the renderer is the ideal one, bit for bit)."""
    return bool(cfg.camera_f_number > 0 or cfg.projector_f_number > 0 or cfg.camera_psf_asymmetry > 0
                or cfg.projector_psf_asymmetry > 0 or cfg.projector_response != "power"
                or cfg.projector_black_level > 0 or cfg.projector_flare > 0
                or tuple(cfg.projector_channel_gain) != (1.0, 1.0, 1.0)
                or tuple(cfg.projector_channel_gamma) != (1.0, 1.0, 1.0)
                or not cfg.projector_blocking or cfg.camera_vignetting > 0 or cfg.camera_prnu > 0
                or cfg.camera_dsnu_e > 0)


def _camera_sigma(cfg, depth_m: np.ndarray, focal_px: float) -> np.ndarray:
    focus = cfg.camera_focus_m or cfg.camera_distance_m
    return coc_sigma_px(depth_m, focal_px=focal_px, aperture_m=cfg.camera_focal_mm * 1e-3 / cfg.camera_f_number,
                        focus_m=focus, base_sigma_px=cfg.camera_blur_px)


def _camera_levels(cfg, focal_px: float) -> np.ndarray:
    """Camera blur levels over the working volume's depth range (one level without defocus)."""
    if cfg.camera_f_number <= 0:
        return np.array([float(cfg.camera_blur_px)])
    reach = 1.3 * max(cfg.working_radius_m, 0.5 * cfg.working_height_m)
    d = cfg.camera_distance_m
    return levels_spanning(_camera_sigma(cfg, np.linspace(max(d - reach, 0.05), d + reach, 64), focal_px))
