"""The simulated rig's design: geometry, optics, photometry and mechanics.

Defaults describe a desktop structured-light turntable scanner: a 1280x1024
camera 0.75 m from a point 0.12 m up the turntable axis, 20 deg above the
platform, and a 1024x768 projector 0.27 m to the camera's right aimed at the
same point (about 21 deg triangulation angle), both with mild lens distortion.
The working volume, a cylinder of radius 0.17 m and height 0.27 m about the
axis, takes objects up to 25 cm across whose footprint stays within 0.17 m of
the axis (most do; a full 25 cm cube, with corners 0.177 m out, does not), and
fills most of the camera image. The elevation was measured: lower sees more of
the downward-facing surfaces a turntable pass misses, higher more of tops and
cavities; 20 deg scored best over a vase, a blob, a torus and a mushroom.

The *rig frame* used here is the turntable frame at a true angle of zero. The
simulated turntable starts at true = reported = 0, so it equals the base frame
of :mod:`calibration.frames` until the turntable is homed elsewhere.

Photometry: irradiance is relative to the projector's full white at the
working distance (``projector_peak``); ``ambient`` adds a uniform,
unshadowed fraction of it. The camera's sensitivity is derived so that full
white on albedo 0.75 at normal incidence at the working distance, with the
default exposure and gain 1, reads ``reference_level`` of full scale after
gamma encoding (so scenes are realistically exposed, with some saturation
headroom).

Surfaces and effects: ``object_albedo`` is grey or an ``(r, g, b)`` triple,
``object_colour="patches"`` gives the object a procedural texture of colour
patches ``object_patch_mm`` across (:func:`sim.world.materials.colour_patches`);
``object_specular``/``object_shininess`` (Blinn-Phong lobe),
``object_subsurface_mm`` and ``interreflection``/``interreflection_radius_mm``
are the hard-surface effects of :mod:`sim.render.light_transport`, all off by
default and free when off. ``camera_colour`` makes the camera RGB (frames
(H, W, 3) in R, G, B order), with ``colour_crosstalk`` between channels.
``stereo`` adds a second camera of the same model ``stereo_baseline_m`` to the
camera's right, toed in to the same target (``rig.cameras["right"]``; its pose
in ``true_calibration().stereo``). Every field can be set from the command line
(``scanner demo --rig-option NAME=VALUE``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.rig_calibration import RigCalibration, StereoPair
from sim.optics.lens import LensDistortion, SimLens


@dataclass(frozen=True)
class SimRigConfig:
    """Everything the simulator needs to know about the rig (metres, degrees, seconds).

    Use :func:`dataclasses.replace` (or :meth:`scaled`) for variants; the
    object is immutable so devices can share it.
    """

    # Camera (native sensor; ``camera_scale`` renders at a fraction of it with the same optics).
    camera_width: int = 1280
    camera_height: int = 1024
    camera_scale: float = 1.0
    camera_hfov_deg: float = 40.0
    camera_principal_offset_px: tuple[float, float] = (4.5, -3.0)
    camera_dist: tuple[float, ...] = (-0.05, 0.02, 4e-4, -3e-4, 0.0)
    camera_distance_m: float = 0.75
    camera_elevation_deg: float = 20.0
    target_height_m: float = 0.12
    # Projector, to the camera's right and aimed at the same target.
    projector_width: int = 1024
    projector_height: int = 768
    projector_hfov_deg: float = 46.0
    projector_dist: tuple[float, ...] = (-0.02, 0.005, -2e-4, 1e-4, 0.0)
    baseline_m: float = 0.27
    # Working volume and platform (a disc with its top at z = 0).
    working_radius_m: float = 0.17
    working_height_m: float = 0.27
    platform_radius_m: float = 0.18
    platform_thickness_m: float = 0.02
    # Photometry.
    projector_peak: float = 1.0
    projector_gamma: float = 1.0
    projector_blur_px: float = 0.7
    ambient: float = 0.03
    object_albedo: float | tuple[float, float, float] = 0.75
    platform_albedo: float = 0.35
    # Hard-surface effects on the object (see sim.render.light_transport); all off by default.
    object_specular: float = 0.0
    object_shininess: float = 40.0
    object_subsurface_mm: float = 0.0
    interreflection: float = 0.0
    interreflection_radius_mm: float = 40.0
    # Colour: the object's texture ("uniform" or "patches") and a colour camera.
    object_colour: str = "uniform"
    object_patch_mm: float = 30.0
    camera_colour: bool = False
    colour_crosstalk: float = 0.0
    camera_blur_px: float = 0.5
    full_well_e: float = 8000.0
    read_noise_e: float = 8.0
    gamma: float = 1 / 2.2
    bit_depth: int = 8
    camera_exposure_s: float = 0.02
    camera_gain: float = 1.0
    reference_level: float = 0.78
    # A second camera (same model), ``stereo_baseline_m`` to the camera's right, toed in to the target.
    stereo: bool = False
    stereo_baseline_m: float = 0.15
    # Mechanics and timing.
    angle_error_std_deg: float = 0.05
    backlash_deg: float = 0.1
    turntable_speed_deg_s: float = 30.0
    turntable_settle_s: float = 0.2
    camera_readout_s: float = 0.03
    projector_latency_s: float = 2 / 60
    # --- Realism (sim.profiles sets these; the defaults are the "ideal" rig, today's renderer) ---
    # Optics outside the estimators' family (sim.optics.lens): higher-order radial (k4), growing
    # decentring (p3) and thin-prism (s1..s4) terms on top of camera_dist / projector_dist.
    camera_k4: float = 0.0
    camera_p3: float = 0.0
    camera_prism: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    projector_k4: float = 0.0
    projector_p3: float = 0.0
    projector_prism: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    # Thin-lens defocus (sim.optics.defocus): f-number (0: a pinhole, no defocus), focal length and
    # focus distance (None: the target). Asymmetric point spread: a comatic tail growing across the
    # field to ``*_psf_asymmetry`` of the light, ``*_psf_tail_px`` (native pixels) out, in the corners.
    camera_f_number: float = 0.0
    camera_focal_mm: float = 8.0
    camera_focus_m: float | None = None
    camera_psf_asymmetry: float = 0.0
    camera_psf_tail_px: float = 1.5
    projector_f_number: float = 0.0
    projector_focal_mm: float = 15.0
    projector_focus_m: float | None = None
    projector_psf_asymmetry: float = 0.0
    projector_psf_tail_px: float = 1.5
    # Projector: principal point height as a fraction of the image height (0.5: centred; near 1:
    # at the bottom edge, an upward throw), response curve ("power": (v/255)**projector_gamma, or
    # "srgb"), light leak (black level, a fraction of white), in-lens flare (a fraction of the
    # image's mean light spread over it: finite ANSI contrast), per-channel gain and gamma factor.
    projector_principal_y: float = 0.5
    projector_response: str = "power"
    projector_black_level: float = 0.0
    projector_flare: float = 0.0
    projector_channel_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    projector_channel_gamma: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # Timing: a blocking projector shows each image before show() returns (after
    # projector_latency_s); otherwise show() returns after projector_show_s and the image appears
    # projector_latency_s later, plus a seeded jitter of std projector_jitter_s.
    projector_blocking: bool = True
    projector_show_s: float = 0.002
    projector_jitter_s: float = 0.0
    # Camera sensor: relative light lost at the image corners (vignetting), photo-response and
    # dark-signal non-uniformity (std of a fixed per-pixel gain, and of a fixed per-pixel offset in
    # electrons, a third of it per column), and the shutter ("global" or "rolling": rows start
    # camera_readout_s / height apart).
    camera_vignetting: float = 0.0
    camera_prnu: float = 0.0
    camera_dsnu_e: float = 0.0
    camera_shutter: str = "global"
    # Turntable mechanics (sim.world.mechanics): axis wobble (a tilt whose direction precesses at
    # turntable_wobble_rate times the platform's angle, zero at angle 0), eccentric runout of the
    # axis (likewise), and a periodic error of the drive (amplitude, period in platform degrees).
    turntable_wobble_deg: float = 0.0
    turntable_wobble_rate: float = 0.4
    turntable_runout_mm: float = 0.0
    turntable_runout_rate: float = 0.4
    turntable_step_error_deg: float = 0.0
    turntable_step_error_period_deg: float = 360.0
    # The calibration board as printed: scale of the print (1: exact), bow at its centre
    # (towards the print side), and the error (std, mm over the pattern's width) of the user's
    # measurement of the printed squares (sim.calibration_operator.SimBoardOperator.measured_board).
    board_print_scale: float = 1.0
    board_bow_mm: float = 0.0
    board_measure_sigma_mm: float = 0.0

    def __post_init__(self) -> None:
        if not 1 <= self.bit_depth <= 16:
            raise ValueError(f"bit_depth must be in 1..16, got {self.bit_depth}")
        for name in ("camera_scale", "full_well_e", "camera_exposure_s", "camera_distance_m",
                     "reference_level", "gamma"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("object_specular", "object_subsurface_mm", "interreflection", "colour_crosstalk"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")
        if not (self.object_shininess > 0 and self.interreflection_radius_mm > 0 and self.object_patch_mm > 0):
            raise ValueError("object_shininess, interreflection_radius_mm and object_patch_mm must be positive")
        if self.colour_crosstalk > 0.5:
            raise ValueError(f"colour_crosstalk must be at most 0.5, got {self.colour_crosstalk}")
        if self.object_colour not in ("uniform", "patches"):
            raise ValueError(f"object_colour must be 'uniform' or 'patches', got {self.object_colour!r}")
        if self.projector_response not in ("power", "srgb"):
            raise ValueError(f"projector_response must be 'power' or 'srgb', got {self.projector_response!r}")
        if self.camera_shutter not in ("global", "rolling"):
            raise ValueError(f"camera_shutter must be 'global' or 'rolling', got {self.camera_shutter!r}")
        for name in ("camera_f_number", "projector_f_number", "camera_psf_asymmetry", "projector_psf_asymmetry",
                     "projector_black_level", "projector_flare", "projector_jitter_s", "projector_show_s",
                     "camera_vignetting", "camera_prnu", "camera_dsnu_e", "turntable_wobble_deg",
                     "turntable_runout_mm", "turntable_step_error_deg", "board_bow_mm", "board_measure_sigma_mm",
                     "projector_latency_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")
        for name in ("camera_psf_asymmetry", "projector_psf_asymmetry", "projector_black_level", "projector_flare",
                     "camera_vignetting"):
            if getattr(self, name) >= 1:
                raise ValueError(f"{name} must be below 1, got {getattr(self, name)}")
        if not (self.camera_focal_mm > 0 and self.projector_focal_mm > 0 and self.board_print_scale > 0
                and self.turntable_step_error_period_deg > 0 and 0.05 <= self.projector_principal_y <= 1.5):
            raise ValueError("need positive focal lengths, board_print_scale and step error period, and "
                             "projector_principal_y in [0.05, 1.5]")
        for name in ("camera_focus_m", "projector_focus_m"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive (or None: the target), got {getattr(self, name)}")
        for name in ("camera_prism", "projector_prism", "projector_channel_gain", "projector_channel_gamma"):
            if len(getattr(self, name)) != (4 if name.endswith("prism") else 3):
                raise ValueError(f"{name} needs {4 if name.endswith('prism') else 3} values, got {getattr(self, name)}")
        if min(self.projector_channel_gain) <= 0 or min(self.projector_channel_gamma) <= 0:
            raise ValueError("projector channel gains and gamma factors must be positive")
        albedo = np.asarray(self.object_albedo, dtype=float)
        if albedo.shape not in ((), (3,)) or not ((albedo >= 0) & (albedo <= 1)).all():
            raise ValueError(f"object_albedo must be in [0, 1], one value or r,g,b; got {self.object_albedo!r}")

    def scaled(self, camera_width: int) -> SimRigConfig:
        """The same rig with the camera rendered ``camera_width`` pixels wide (same optics)."""
        return dataclasses.replace(self, camera_scale=camera_width / self.camera_width)

    # Models and poses.
    def camera_lens(self) -> CameraModel | SimLens:
        """The camera's true lens at the rendered resolution: what the renderer traces rays through.

        A :class:`CameraModel` (OpenCV's five coefficients) on the ideal rig; a
        :class:`~sim.optics.lens.SimLens` once any term outside that family is set.
        """
        native = CameraModel.from_fov(self.camera_width, self.camera_height,
                                      hfov_deg=self.camera_hfov_deg, dist=np.array(self.camera_dist))
        native.K[0, 2] += self.camera_principal_offset_px[0]
        native.K[1, 2] += self.camera_principal_offset_px[1]
        lens = _with_terms(native, self.camera_k4, self.camera_p3, self.camera_prism)
        return lens if self.camera_scale == 1.0 else lens.scaled(self.camera_scale)

    def camera_model(self) -> CameraModel:
        """The camera's true intrinsics at the rendered resolution, in the estimators' model.

        The lens itself on the ideal rig; otherwise the best fit of the five-coefficient model to
        the true lens (:meth:`sim.optics.lens.SimLens.fitted_model`), the closest any calibration
        can come.
        """
        return _fitted(self.camera_lens())

    def projector_lens(self) -> CameraModel | SimLens:
        """The projector's true lens (an inverse camera), principal point at ``projector_principal_y``."""
        native = CameraModel.from_fov(self.projector_width, self.projector_height,
                                      hfov_deg=self.projector_hfov_deg, dist=np.array(self.projector_dist))
        if self.projector_principal_y != 0.5:
            native.K[1, 2] = self.projector_principal_y * self.projector_height - 0.5
        return _with_terms(native, self.projector_k4, self.projector_p3, self.projector_prism)

    def projector_model(self) -> CameraModel:
        """The projector's true intrinsics in the estimators' model (see :meth:`camera_model`)."""
        return _fitted(self.projector_lens())

    def target(self) -> np.ndarray:
        """The point on the axis both devices look at, in the rig frame."""
        return np.array([0.0, 0.0, self.target_height_m])

    def _rig_from_camera(self) -> np.ndarray:
        e = np.deg2rad(self.camera_elevation_deg)
        eye = self.target() + self.camera_distance_m * np.array([0.0, -np.cos(e), np.sin(e)])
        return frames.look_at(eye, self.target())

    def _rig_from_projector(self) -> np.ndarray:
        right = self._rig_from_camera()[:3, 0]
        eye = self._rig_from_camera()[:3, 3] + self.baseline_m * right
        pose = frames.look_at(eye, self.target())
        if self.projector_principal_y != 0.5:
            # An upward throw: the image centre lies above the optical axis, so the projector is
            # pitched down until the centre of its image falls on the target.
            k = self.projector_lens().K
            up = (k[1, 2] - (self.projector_height - 1) / 2.0) / k[1, 1]
            pose[:3, :3] = pose[:3, :3] @ frames.rotation_about_axis([1.0, 0.0, 0.0], -np.arctan(up))
        return pose

    def _rig_from_right_camera(self) -> np.ndarray:
        right = self._rig_from_camera()[:3, 0]
        eye = self._rig_from_camera()[:3, 3] + self.stereo_baseline_m * right
        return frames.look_at(eye, self.target())

    def rig_from_camera(self, name: str = "camera") -> np.ndarray:
        """Pose of a camera ("camera", or "right" for the second one) in the rig frame."""
        if name == "right":
            return self._rig_from_right_camera()
        if name != "camera":
            raise ValueError(f"no camera {name!r}; the sim rig has 'camera' and (with stereo) 'right'")
        return self._rig_from_camera()

    def rig_from_projector(self) -> np.ndarray:
        """Pose of the projector in the rig frame."""
        return self._rig_from_projector()

    def right_from_camera(self) -> np.ndarray:
        """The main camera's frame to the second (right) camera's frame."""
        return frames.invert(self._rig_from_right_camera()) @ self._rig_from_camera()

    def stereo_pair(self) -> StereoPair:
        """The true second camera: model, ``right_from_camera`` and the E and F matrices."""
        model = self.camera_model()
        pose = self.right_from_camera()
        t = pose[:3, 3]
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        e = tx @ pose[:3, :3]
        f = np.linalg.inv(model.K).T @ e @ np.linalg.inv(model.K)
        return StereoPair(right=model, right_from_camera=pose, E=e, F=f / f[2, 2])

    def camera_from_base(self) -> np.ndarray:
        """The rig frame (turntable at true angle 0) to the camera frame."""
        return frames.invert(self._rig_from_camera())

    def camera_from_projector(self) -> np.ndarray:
        return frames.invert(self._rig_from_camera()) @ self._rig_from_projector()

    def projector_working_distance_m(self) -> float:
        """Projector centre to target; the distance at which irradiance is ``projector_peak``."""
        return float(np.linalg.norm(self._rig_from_projector()[:3, 3] - self.target()))

    def true_calibration(self) -> RigCalibration:
        return RigCalibration(camera=self.camera_model(), projector=self.projector_model(),
                              camera_from_projector=self.camera_from_projector(),
                              camera_from_base=self.camera_from_base(), source="simulated-truth",
                              projector_gamma=self.effective_projector_gamma(),
                              stereo=self.stereo_pair() if self.stereo else None)

    # The projector's response.
    def projector_light(self, values: np.ndarray, channel: int | None = None) -> np.ndarray:
        """Relative light (1 at full white) of pixel values in [0, 1] (float32 array), for a grey
        image (``channel`` None) or one colour channel: the response curve, the channel's gain and
        gamma factor, and the black level ``light = black + (1 - black) * gain * curve(v)``."""
        v = np.asarray(values, dtype=np.float32)
        gamma = self.projector_gamma * (1.0 if channel is None else self.projector_channel_gamma[channel])
        if self.projector_response == "srgb":     # IEC 61966-2-1 transfer curve; gamma sets its exponent
            curve = np.where(v <= 0.04045, v / np.float32(12.92),
                             ((v + np.float32(0.055)) / np.float32(1.055)) ** np.float32(gamma))
        else:
            curve = v ** np.float32(gamma)
        gain = 1.0 if channel is None else self.projector_channel_gain[channel]
        black = self.projector_black_level
        if gain == 1.0 and black == 0.0:
            return curve.astype(np.float32, copy=False)
        return (np.float32(black) + np.float32((1.0 - black) * gain) * curve).astype(np.float32)

    def effective_projector_gamma(self) -> float:
        """The exponent of the power law closest to the true response above the black level.

        ``projector_gamma`` itself for a pure power law; for the sRGB curve a least-squares fit in
        log space over grey levels 16..255 (as :func:`calibration.projector_response` fits one).
        """
        if self.projector_response == "power":
            return float(self.projector_gamma)
        v = np.arange(16, 256) / 255.0
        rel = (self.projector_light(v).astype(np.float64) - self.projector_black_level) \
            / (1.0 - self.projector_black_level)
        return float(np.sum(np.log(rel) * np.log(v)) / np.sum(np.log(v) ** 2))

    # Photometry.
    def sensitivity_e_per_s(self) -> float:
        """Photo-electrons per second for unit relative radiance (albedo x irradiance)."""
        linear = self.reference_level ** (1.0 / self.gamma)
        return linear * self.full_well_e / (0.75 * (1.0 + self.ambient) * self.camera_exposure_s)


def _with_terms(native: CameraModel, k4: float, p3: float, prism) -> CameraModel | SimLens:
    """``native`` itself without terms beyond OpenCV's five coefficients, else the :class:`SimLens`."""
    if not (k4 or p3 or any(prism)):
        return native
    d = np.zeros(5)
    if native.dist.size not in (0, 4, 5):
        raise ValueError("the simulated lens's extra terms extend a 4- or 5-coefficient distortion, "
                         f"not {native.dist.size} coefficients")
    d[: native.dist.size] = native.dist
    k1, k2, p1, p2, k3 = d
    return SimLens(native.width, native.height, native.K,
                   LensDistortion((k1, k2, k3, k4), (p1, p2, p3), tuple(prism)))


def _fitted(lens: CameraModel | SimLens) -> CameraModel:
    return lens if isinstance(lens, CameraModel) else lens.fitted_model()
