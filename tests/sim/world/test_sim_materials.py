"""Materials and colour: per-geometry materials, RGB albedo, procedural patches, the colour camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim.errors import SimConfigError
from sim.world.materials import LUMINANCE, Material, colour_patches
from tests.sim.helpers import BLACK, WHITE, capture, linear


def _interior(mask, px=2):
    return cv2.erode(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)).astype(bool)


def _object_lit(rig):
    gt = rig.ground_truth
    return _interior(gt.object_mask() & gt.projector_coordinates()[1])


def test_material_validates_its_values():
    with pytest.raises(ValueError, match="albedo"):
        Material(albedo=1.5)
    with pytest.raises(ValueError, match="albedo"):
        Material(albedo=(0.1, 0.2))
    with pytest.raises(ValueError, match="specular"):
        Material(specular=-1.0)
    assert Material(albedo=(0.5, 0.2, 0.1)).is_colour and not Material().is_colour


def test_set_material_changes_the_frame_and_invalidates_the_geometry(make_rig):
    rig = make_rig()
    world = rig.ground_truth._world
    with rig:
        before = linear(capture(rig, WHITE).image, rig)
        obj = _object_lit(rig)
        version = world.scene_version
        world.set_material(world.object_id, Material(albedo=world.config.object_albedo / 2))
        assert world.scene_version == version + 1
        after = linear(capture(rig, WHITE).image, rig)
    assert np.median(after[obj] / before[obj]) == pytest.approx(0.5, abs=0.03)
    assert world.albedo_by_id[world.object_id] == pytest.approx(world.config.object_albedo / 2)
    with pytest.raises(ValueError, match="geometry id"):
        world.set_material(99, Material())


def test_mono_camera_sees_the_luminance_of_an_rgb_albedo(make_rig):
    rgb = (0.8, 0.2, 0.1)
    signals = {}
    for albedo in (0.75, rgb):
        rig = make_rig(object_albedo=albedo)
        with rig:
            signals[albedo] = linear(capture(rig, WHITE).image, rig)
            obj = _object_lit(rig)
    ratio = np.median(signals[rgb][obj] / signals[0.75][obj])
    assert ratio == pytest.approx(float(np.dot(rgb, LUMINANCE)) / 0.75, rel=0.04)


def test_colour_camera_sees_each_channel_of_the_albedo(make_rig):
    rig = make_rig(camera_colour=True, object_albedo=(0.8, 0.4, 0.1))
    with rig:
        white = linear(capture(rig, WHITE).image, rig)
        black = linear(capture(rig, BLACK).image, rig)
        rig.projector.blank()
        dark = rig.camera.capture().image
        obj = _object_lit(rig)
    assert white.shape == (256, 320, 3) and dark.shape == (256, 320, 3), "colour frames are always RGB"
    signal = (white - black)[obj]
    assert np.median(signal[:, 0] / signal[:, 1]) == pytest.approx(2.0, rel=0.05)
    assert np.median(signal[:, 0] / signal[:, 2]) == pytest.approx(8.0, rel=0.15)


def test_rgb_pattern_lights_each_channel_and_crosstalk_leaks_a_fraction(make_rig):
    red = np.zeros((768, 1024, 3), np.uint8)
    red[..., 0] = 255
    out = {}
    for crosstalk in (0.0, 0.1):
        rig = make_rig(camera_colour=True, colour_crosstalk=crosstalk)
        with rig:
            out[crosstalk] = [linear(capture(rig, im).image, rig) for im in (red, WHITE, BLACK)]
            obj = _object_lit(rig)
    r0, w0, b0 = out[0.0]
    assert np.median((r0 - b0)[obj][:, 0] / (w0 - b0)[obj][:, 0]) == pytest.approx(1.0, abs=0.03)
    assert np.abs(np.median((r0 - b0)[obj][:, 1:], axis=0)).max() < 0.01, "green and blue see only ambient"
    r1, _, b1 = out[0.1]
    red_signal = np.median((r1 - b1)[obj][:, 0])
    leak = np.median((r1 - b1)[obj][:, 1:], axis=0)
    np.testing.assert_allclose(leak / red_signal, 0.05 / 0.9, rtol=0.15)


def test_colour_patches_are_a_few_cm_of_saturated_and_pastel_colours():
    tex = colour_patches(patch_m=0.03, seed=1)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.1, 0.1, (4000, 3))
    colours = tex(pts)
    distinct = np.unique(colours, axis=0)
    saturation = distinct.max(axis=1) / distinct.min(axis=1)
    assert len(distinct) >= 8
    assert (saturation > 5).sum() >= 3 and ((saturation < 2) & (distinct.min(axis=1) > 0.5)).sum() >= 2
    # Constant within a patch: points 1 mm apart mostly share a colour, points 10 cm apart mostly do not.
    same_near = (tex(pts + 0.001) == colours).all(axis=1).mean()
    same_far = (tex(pts + 0.1) == colours).all(axis=1).mean()
    assert same_near > 0.85 and same_far < 0.3


def test_patches_object_in_colour_and_in_mono(make_rig):
    colour_rig = make_rig(camera_colour=True, object_colour="patches")
    mono_rig = make_rig(object_colour="patches")
    with colour_rig, mono_rig:
        c = linear(capture(colour_rig, WHITE).image, colour_rig) - linear(capture(colour_rig, BLACK).image, colour_rig)
        m = linear(capture(mono_rig, WHITE).image, mono_rig) - linear(capture(mono_rig, BLACK).image, mono_rig)
        obj = _object_lit(colour_rig)
    hue = np.argmax(c[obj], axis=1)
    assert min(np.bincount(hue, minlength=3)) > 0.05 * obj.sum(), "red, green and blue dominated patches"
    # The monochrome camera sees the luminance of the colour camera's channels.
    lum = c @ LUMINANCE
    assert np.median(np.abs(m[obj] - lum[obj])) < 0.02
    assert np.median(m[obj] / lum[obj]) == pytest.approx(1.0, abs=0.03)


def test_colour_options_from_command_line_strings(make_rig):
    rig = make_rig(object_albedo="0.8,0.2,0.1", camera_colour="true", object_specular="0.5")
    cfg = rig.ground_truth._world.config
    assert cfg.object_albedo == (0.8, 0.2, 0.1) and cfg.camera_colour is True and cfg.object_specular == 0.5
    with pytest.raises(SimConfigError, match="boolean"):
        make_rig(camera_colour="maybe")
    with pytest.raises(SimConfigError, match="object_colour"):
        make_rig(object_colour="tartan")
    with pytest.raises(SimConfigError, match="object_albedo"):
        make_rig(object_albedo="0.8,0.2")
