"""Hard-surface effects: off is free and bit-identical; each one changes frames as its model says."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.special import erf

from calibration import frames
from sim.world.materials import Material
from tests.sim.helpers import BLACK, WHITE, capture, linear

# SHA-256 of frames rendered by the renderer as committed before materials, boards and effects
# existed (commit be45ca7, camera_width=320, seed=3). The colour pattern's frame is left out: its
# last bit depends on the CPU's floating-point summation order (it differs between the machine
# that recorded it and others with the same libraries), so for it the test checks that leaving
# the options out and setting every effect to zero give the very same bytes.
_BEFORE = {
    ("white", 0.0): "051b4df5da0626998b7bfe47aa257c02b292ad4133ab959df9659eaea6333f8f",
    ("stripes", 37.0): "4c097319a44482b45f1c6257b1a2203e6261fd7bdeebd440cd1e001f8a29b99c",
}
_EFFECTS_OFF = {"object_specular": 0.0, "object_subsurface_mm": 0.0, "interreflection": 0.0,
                "camera_colour": False, "colour_crosstalk": 0.0, "object_colour": "uniform"}


def _patterns():
    rng = np.random.default_rng(5)
    random = (rng.random((768, 1024)) * 255).astype(np.uint8)
    stripes = np.zeros((768, 1024), np.uint8)
    stripes[:, ::16] = 255
    stripes[:, 1::16] = 255
    return {"white": WHITE, "stripes": stripes, "rgb": np.stack([random, stripes, 255 - random], axis=-1)}


def _render(make_rig, options):
    rig = make_rig(seed=3, **options)
    patterns = _patterns()
    images = {}
    with rig:
        rig.turntable.set_motor(True)
        for name, angle in (("white", 0.0), ("stripes", 37.0), ("rgb", 37.0)):   # 0 first: no move
            rig.turntable.rotate_to(angle)
            images[name] = capture(rig, patterns[name]).image
    return images


def test_all_effects_off_is_bit_identical_to_the_renderer_before_them(make_rig):
    default, off = _render(make_rig, {}), _render(make_rig, _EFFECTS_OFF)
    for (name, _), digest in _BEFORE.items():
        assert hashlib.sha256(default[name].tobytes()).hexdigest() == digest, name
    for name in default:
        assert np.array_equal(default[name], off[name]), name


def _half_vectors(rig, g):
    cfg = rig.ground_truth._world.config
    to_proj = cfg.camera_from_projector()[:3, 3] - g.points_camera
    to_proj /= np.linalg.norm(to_proj, axis=1)[:, None]
    h = to_proj - g.points_camera / np.linalg.norm(g.points_camera, axis=1)[:, None]
    return np.einsum("ij,ij->i", g.normals_camera, h / np.linalg.norm(h, axis=1)[:, None])


def test_specular_lobe_saturates_at_the_mirror_direction_only(make_rig):
    images = {}
    for spec in (0.0, 1.0):
        rig = make_rig(object_specular=spec, object_shininess=50.0)
        with rig:
            images[spec] = capture(rig, WHITE).image.ravel()
            g = rig.ground_truth._renderer.geometry()
            n_dot_h = _half_vectors(rig, g)
            obj = (g.geometry_id == rig.ground_truth._world.object_id) & g.lit
    mirror = obj & (n_dot_h > 0.998)
    far = obj & (n_dot_h < 0.9)
    assert mirror.sum() >= 5
    assert (images[1.0][g.index[mirror]] == 255).all(), "highlights saturate"
    assert images[0.0][g.index[mirror]].max() < 240, "the matte object does not"
    # Away from the lobe ((0.9) ** 50 ~ 0.5 %), the frame is the matte one but for noise.
    diff = images[1.0][g.index[far]].astype(int) - images[0.0][g.index[far]]
    assert abs(np.median(diff)) <= 1


def _white_board(rig, **material):
    world = rig.ground_truth._world
    cfg = world.config
    r = cfg.rig_from_camera()[:3, :3]
    pose = frames.make_transform(r, cfg.target() + [0, -0.1, 0] - r @ np.array([0.08, 0.06, 0.0]))
    world.set_board(np.full((120, 160), 255, np.uint8), pixels_per_m=1000.0, margin_m=0.0, pose=pose, frame="rig")
    if material:
        world.set_material(world.board_id, Material(**material))


def _edge_sigma_mm(rig):
    """Gaussian sigma (mm on the surface) of a projector column edge on the board, fitted as an erf."""
    half = BLACK.copy()
    half[:, :512] = 255
    gt = rig.ground_truth
    cfg = gt._world.config
    with rig:
        white, black, edge = (linear(capture(rig, im).image, rig) for im in (WHITE, BLACK, half))
        board = gt.board_mask()
        pts = gt.points_camera()
        normal = gt.camera_from_board()[:3, 2]
    # Distance within the board from the line where the light plane x_proj = 511.5 cuts it.
    proj = cfg.projector_model()
    cam_from_proj = cfg.camera_from_projector()
    ray = np.linalg.inv(proj.K) @ [511.5, proj.height / 2, 1.0]      # the plane of projector column 511.5
    plane_n = frames.rotate(cam_from_proj, np.cross(ray, [0.0, 1.0, 0.0]))
    plane_n /= np.linalg.norm(plane_n)
    sel = board & (white - black > 0.1)
    d = (pts[sel] - cam_from_proj[:3, 3]) @ plane_n
    s_mm = 1e3 * d / np.sqrt(1 - (plane_n @ normal) ** 2)
    s_mm *= np.sign(np.corrcoef(s_mm, edge[sel])[0, 1])              # bright side positive
    ratio = (edge - black)[sel] / (white - black)[sel]
    near = np.abs(s_mm) < 15
    (_, sigma), _ = curve_fit(lambda s, m, sg: 0.5 * (1 + erf((s - m) / (np.sqrt(2) * sg))),
                               s_mm[near], ratio[near], p0=(0.0, 1.0))
    return abs(sigma)


def test_subsurface_blurs_a_stripe_edge_by_about_the_set_width(make_rig):
    base_rig = make_rig(camera_width=640)
    _white_board(base_rig)
    base = _edge_sigma_mm(base_rig)
    blurred_rig = make_rig(camera_width=640)
    _white_board(blurred_rig, albedo=0.8, subsurface_mm=2.0)
    blurred = _edge_sigma_mm(blurred_rig)
    added = np.sqrt(max(blurred**2 - base**2, 0.0))
    assert base < 1.0
    assert added == pytest.approx(2.0, rel=0.25), (base, blurred)


def test_object_subsurface_option_blurs_only_the_object(make_rig):
    stripes = np.zeros((768, 1024), np.uint8)
    stripes[:, (np.arange(1024) // 16) % 2 == 0] = 255
    frames_by = {}
    for mm in (0.0, 3.0):
        rig = make_rig(object_subsurface_mm=mm)
        with rig:
            frames_by[mm] = linear(capture(rig, stripes).image, rig)
            obj = rig.ground_truth.object_mask()
            plat = rig.ground_truth._renderer.geometry()
            plat = plat.image(plat.geometry_id == rig.ground_truth._world.platform_id, False)
    contrast = {mm: np.std(f[obj]) for mm, f in frames_by.items()}
    assert contrast[3.0] < 0.7 * contrast[0.0], "stripes on the object are washed out"
    assert np.std(frames_by[3.0][plat]) == pytest.approx(np.std(frames_by[0.0][plat]), rel=0.05)


def test_interreflection_raises_dark_pixels_by_about_the_set_fraction(make_rig):
    period = 64
    stripes = np.zeros((768, 1024), np.uint8)
    stripes[:, (np.arange(1024) // (period // 2)) % 2 == 0] = 255
    out = {}
    for fraction in (0.0, 0.2):
        rig = make_rig(interreflection=fraction)
        with rig:
            out[fraction] = (linear(capture(rig, stripes).image, rig), linear(capture(rig, WHITE).image, rig),
                             linear(capture(rig, BLACK).image, rig))
            gt = rig.ground_truth
            xy, lit = gt.projector_coordinates()
            obj = gt.object_mask()
            depth_truth = gt.depth_map()
    phase = np.mod(xy[..., 0], period)
    dark = obj & lit & (phase > period / 2 + 8) & (phase < period - 8)
    assert dark.sum() > 100
    stripes0, white0, black0 = out[0.0]
    rise = np.median(out[0.2][0][dark] - stripes0[dark])
    # The model: fraction x (local mean of the direct radiance); under 50 % stripes that is about half
    # the white-minus-black signal of the object around.
    expected = 0.2 * 0.5 * np.median((white0 - black0)[obj & lit])
    assert rise == pytest.approx(expected, rel=0.3)
    assert np.array_equal(depth_truth, make_rig().ground_truth.depth_map()), "truth is unchanged"


@pytest.mark.parametrize("pattern", ["grey", "rgb"])
def test_all_effects_together_on_a_colour_camera(make_rig, pattern):
    image = WHITE if pattern == "grey" else np.stack([WHITE] * 3, axis=-1)
    frames_by = {}
    for spec in (0.0, 1.0):
        rig = make_rig(camera_colour=True, object_colour="patches", object_specular=spec, object_shininess=50.0,
                       object_subsurface_mm=1.0, interreflection=0.1, colour_crosstalk=0.05)
        with rig:
            frames_by[spec] = capture(rig, image).image.reshape(-1, 3).astype(int)
            g = rig.ground_truth._renderer.geometry()
            obj = (g.geometry_id == rig.ground_truth._world.object_id) & g.lit
            mirror = obj & (_half_vectors(rig, g) > 0.998)
    assert frames_by[1.0].shape == (256 * 320, 3) and mirror.sum() >= 5
    rise = frames_by[1.0][g.index[mirror]] - frames_by[0.0][g.index[mirror]]
    assert (np.median(rise, axis=0) > 30).all(), "the white highlight brightens every channel"
    brightest = frames_by[1.0][g.index[mirror]].max(axis=1)
    assert (brightest >= 250).all() and (brightest == 255).mean() > 0.8, "and saturates the brightest"
