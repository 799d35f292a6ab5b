"""Decoding on hard surfaces, checked against the simulator's per-pixel projector coordinates.

Each case decodes the same small simulated view of the built-in object with
the Gray-code decoder and the phase decoder, and asserts that it keeps at
least 80 % of the pixels the same decoder keeps on the easy scene (matte,
albedo 0.75, ambient 3 %) and that at most 1 % of its decoded pixels are
wrong by more than one projector pixel. Wrong is judged where the pixel
centre sees a surface (the truth is that surface point's projector
coordinate, lit or in shadow); pixels decoded where the centre sees no
surface at all (light blurred over the silhouette) have no truth to compare.
"""

from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.registry import open_rig
from scanner.decoding.graycode import GrayDecodeOptions, decode_gray_code, gray_code_sequence
from scanner.decoding.phase_decode import PhaseDecodeOptions, decode_phase_shift, wrapped_phase
from scanner.decoding.phase_shift import phase_shift_sequence
from scanner.decoding.phase_spatial import unwrap_least_squares
from scanner.decoding.robust import (
    decode_gray_bits,
    estimate_camera_gamma,
    merge_exposures,
)
from tests.paths import SHARED_DATA

WIDTH = 256
SEED = 2
# Both decoders reject saturated pixels and mixed pixels on shadow and depth edges.
GRAY_OPTIONS = GrayDecodeOptions(saturation_level=250, min_neighbour_modulation_fraction=0.5)
PHASE_OPTIONS = PhaseDecodeOptions(min_neighbour_modulation_fraction=0.5)
METHODS = ("gray", "phase")


def _sequence(method, rig, *, xor_base_bit=None):
    w, h = rig.projector.resolution
    if method == "gray":
        return gray_code_sequence(w, h, xor_base_bit=xor_base_bit)
    return phase_shift_sequence(w, h, xor_base_bit=xor_base_bit)


def _capture(rig, seq):
    out = []
    for image in seq.images():
        rig.projector.show(image)
        out.append(rig.camera.capture().image)
    return np.stack(out)


def _decode(method, frames, seq):
    if method == "gray":
        d = decode_gray_code(frames, seq, options=GRAY_OPTIONS)
        return d.column.astype(np.float32), d.row.astype(np.float32), d.column_valid & d.row_valid
    d = decode_phase_shift(frames, seq, options=PHASE_OPTIONS)
    return d.column, d.row, d.column_valid & d.row_valid


def _view(method, *, exposures_s=None, xor_base_bit=None, **rig_options):
    """Decode one view; with ``exposures_s`` the sequence is captured at each and merged."""
    rig = open_rig("sim", camera_width=WIDTH, seed=SEED, **rig_options)
    with rig:
        seq = _sequence(method, rig, xor_base_bit=xor_base_bit)
        if exposures_s is None:
            px, py, valid = _decode(method, _capture(rig, seq), seq)
        else:
            stacks = []
            for e in exposures_s:
                rig.camera.exposure_s = e
                stacks.append(_capture(rig, seq))
            merged = merge_exposures(stacks, exposures_s)       # response estimated from the stacks
            px, py, valid = _decode(method, merged.frames, seq)
            valid &= ~merged.saturated
        xy, _ = rig.ground_truth.projector_coordinates()
    return px, py, valid, xy


def _score(px, py, valid, xy):
    """(valid pixel count, fraction of judged pixels wrong by more than one projector pixel)."""
    judged = valid & np.isfinite(xy[..., 0])
    err = np.maximum(np.abs(px - xy[..., 0]), np.abs(py - xy[..., 1]))
    return int(valid.sum()), float((err[judged] > 1.0).mean())


@pytest.fixture(scope="module")
def baseline():
    return {m: _score(*_view(m))[0] for m in METHODS}


def _check(method, baseline, *, min_kept=0.8, max_wrong=0.01, **kwargs):
    n, wrong = _score(*_view(method, **kwargs))
    assert n >= min_kept * baseline[method], f"kept {n} of the baseline's {baseline[method]} pixels"
    assert wrong <= max_wrong, f"{wrong:.2%} wrong decodes"
    return n, wrong


#: The README's figure for room light, a dark object and a glossy lobe: "over 95% of their pixels with
#: under 0.2% wrong", pinned within 2x (at most 10% lost, 0.4% wrong). Measured at 256 pixels: kept
#: 99.0 / 99.6 / 95.6% (Gray), 99.1 / 99.6 / 95.6% (phase); wrong 0.07 / 0.07 / 0.11%, 0.06 / 0.11 / 0.09%.
README_BOUNDS = {"min_kept": 0.90, "max_wrong": 0.004}


def _renders_differently(**options) -> bool:
    """Whether the simulator renders ``options`` at all (a striped frame differs from the plain one)."""
    images = []
    for opts in ({}, options):
        rig = open_rig("sim", camera_width=96, seed=SEED, **opts)
        with rig:
            w, h = rig.projector.resolution
            stripes = np.where((np.arange(w) // 32) % 2 == 0, 255, 0).astype(np.uint8)
            rig.projector.show(np.broadcast_to(stripes, (h, w)).copy())
            images.append(rig.camera.capture().image.astype(int))
    return bool(np.abs(images[0] - images[1]).max() > 2)


@pytest.mark.parametrize("method", METHODS)
def test_ambient_light_30_percent(method, baseline):
    _check(method, baseline, ambient=0.3, **README_BOUNDS)


@pytest.mark.parametrize("method", METHODS)
def test_dark_object(method, baseline):
    _check(method, baseline, object_albedo=0.1, **README_BOUNDS)


@pytest.mark.parametrize("method", METHODS)
def test_dark_object_in_room_light(method, baseline):
    _check(method, baseline, object_albedo=0.1, ambient=0.3)


@pytest.mark.parametrize("method", METHODS)
def test_black_object_in_room_light_with_merged_exposures(method, baseline):
    """Albedo 0.02: one exposure leaves too few grey levels; merging three keeps the pixels, correctly."""
    single, _ = _score(*_view(method, object_albedo=0.02, ambient=0.3))
    merged, _ = _check(method, baseline, object_albedo=0.02, ambient=0.3, exposures_s=(0.02, 0.08, 0.32))
    assert merged > single


@pytest.mark.parametrize("method", METHODS)
def test_saturated_pixels_are_rejected_and_recovered_by_a_short_exposure(method, baseline):
    px, py, valid, xy = _view(method, camera_gain=2.5)       # overexposed: the bright parts clip
    n_single, wrong = _score(px, py, valid, xy)
    assert wrong <= 0.01                                       # rejected, not decoded wrongly
    assert n_single < 0.95 * baseline[method]
    n_merged, _ = _check(method, baseline, camera_gain=2.5, exposures_s=(0.005, 0.02))
    assert n_merged > n_single


@pytest.mark.parametrize("method", METHODS)
def test_glossy_object(method, baseline):
    assert _renders_differently(object_specular=1.0)      # the effect under test is rendered
    # A strong, broad lobe: highlights saturate the camera over several per cent of the object.
    _check(method, baseline, object_specular=2.0, object_shininess=20.0, **README_BOUNDS)


@pytest.mark.parametrize("method", METHODS)
def test_subsurface_scattering(method, baseline):
    assert _renders_differently(object_subsurface_mm=5.0)
    _check(method, baseline, object_subsurface_mm=1.0)


def test_xor_codes_survive_interreflections(baseline):
    """Strong interreflection flips the wide Gray stripes; XOR codes (base stripes 32 px) do not."""
    assert _renders_differently(interreflection=1.0)
    _, plain_wrong = _score(*_view("gray", interreflection=1.0))
    xor_n, xor_wrong = _score(*_view("gray", interreflection=1.0, xor_base_bit=4))
    assert xor_n >= 0.8 * baseline["gray"] and xor_wrong <= 0.01
    assert plain_wrong > 2 * xor_wrong
    # The phase decoder's Gray code as XOR codes too (its bit 0 has 8 px stripes: base bit 2, 32 px).
    _check("phase", baseline, interreflection=1.0, xor_base_bit=2)


def test_xor_sequences_decode_exactly():
    seq = gray_code_sequence(200, 120, xor_base_bit=1)
    d = decode_gray_code(np.stack(seq.images()), seq)
    assert d.column_valid.all() and np.array_equal(d.column, np.broadcast_to(np.arange(200), (120, 200)))
    assert np.array_equal(d.row, np.broadcast_to(np.arange(120)[:, None], (120, 200)))
    # All XOR patterns change at least every 4 pixels (no wide stripes left).
    for i, s in enumerate(seq.specs):
        if s.axis == "col" and s.bit >= 1:
            runs = np.diff(np.flatnonzero(np.diff(seq.image(i)[0].astype(int)) != 0))
            assert runs.max() <= 4
    with pytest.raises(ValueError, match="xor_base_bit"):
        gray_code_sequence(200, 120, xor_base_bit=7)


def test_merge_keeps_the_longest_unsaturated_exposure_scaled():
    rng = np.random.default_rng(0)
    radiance = rng.uniform(5, 200, (3, 20, 30))          # linear grey levels at exposure 1
    stacks = [np.clip(np.rint(radiance * e), 0, 255).astype(np.uint8) for e in (1.0, 4.0)]
    m = merge_exposures(stacks, (0.01, 0.04), camera_gamma=1.0)
    long_ok = (radiance * 4).max(axis=0) < 250
    assert np.array_equal(m.exposure_index == 1, long_ok)
    assert not m.saturated.any()
    # In units of the long exposure: pixels from the short one are scaled by 4.
    assert np.allclose(m.frames, np.where(long_ok, np.rint(radiance * 4), np.rint(radiance) * 4), atol=1e-4)
    clipped = merge_exposures([np.full((2, 4, 4), 255, np.uint8)] * 2, (0.01, 0.02))
    assert clipped.saturated.all()


def test_camera_response_is_estimated_from_the_exposures():
    rng = np.random.default_rng(4)
    linear = rng.uniform(0.01, 0.25, (4, 30, 40))
    stacks = [np.clip(np.rint(255 * (linear * e) ** (1 / 2.2)), 0, 255).astype(np.uint8) for e in (1.0, 3.0)]
    assert estimate_camera_gamma(stacks, (0.01, 0.03)) == pytest.approx(1 / 2.2, abs=0.02)
    merged = merge_exposures(stacks, (0.01, 0.03))
    assert merged.camera_gamma == pytest.approx(1 / 2.2, abs=0.02)
    # Linearised and scaled, both exposures agree with the true radiance (units of the long one).
    expected = 255 * linear * 3.0
    ok = expected > 20
    assert np.median(np.abs(merged.frames[ok] / expected[ok] - 1)) < 0.05


def test_gray_bits_without_inverses_use_per_pixel_thresholds():
    seq = gray_code_sequence(64, 8, rows=False)
    imgs = seq.images()
    bits = [imgs[i] for i, s in enumerate(seq.specs) if s.axis == "col" and not s.inverted]
    rng = np.random.default_rng(1)
    albedo = rng.uniform(0.2, 1.0, (8, 64))
    ambient = rng.uniform(0, 60, (8, 64))
    frames = [np.clip(albedo * b * 0.7 + ambient, 0, 255).astype(np.uint8) for b in bits]
    truth = np.broadcast_to(np.arange(64), (8, 64))
    d = decode_gray_bits(frames)
    # Columns off in every bit (0) or on in every bit (42: Gray code 111111) have no threshold
    # without white and black frames; all others decode.
    gray = np.arange(64) ^ (np.arange(64) >> 1)
    constant = (gray == 0) | (gray == 63)
    assert d.valid[:, ~constant].all() and not d.valid[:, constant].any()
    assert np.array_equal(d.code[:, ~constant], truth[:, ~constant])
    white = np.clip(albedo * 255 * 0.7 + ambient, 0, 255).astype(np.uint8)
    black = np.clip(ambient, 0, 255).astype(np.uint8)
    d2 = decode_gray_bits(frames, white=white, black=black)
    assert d2.valid.all() and np.array_equal(d2.code, truth)
    flat = decode_gray_bits([np.full((8, 64), 90, np.uint8)] * len(bits))
    assert not flat.valid.any()


# Real captures (kylemcdonald/structured-light, uncalibrated): plausible maps, skipped without the data.
REAL = SHARED_DATA / "structured_light" / "kylemcdonald"


def _real(folder: str) -> Path:
    path = REAL / folder
    if not path.is_dir():
        pytest.skip(f"real captures not present ({path})")
    return path


def test_real_gray_code_mannequin_decodes_to_monotonic_maps():
    """9 bits per axis, y and x interleaved, no inverses: per-pixel thresholds from the bits themselves."""
    path = _real("graycode_mannequin")
    images = [cv2.imread(str(path / f"{i}.jpg"), cv2.IMREAD_GRAYSCALE) for i in range(1, 19)]
    bits = 7                      # the two finest bits are below the camera's resolution
    for axis, frames in (("y", images[0::2]), ("x", images[1::2])):
        d = decode_gray_bits(frames[:bits])
        assert 0.25 < d.valid.mean() < 0.8                     # the lit wall and figure, not the dark room
        step = np.diff(d.code, axis=1 if axis == "x" else 0)
        both = (d.valid[:, 1:] & d.valid[:, :-1]) if axis == "x" else (d.valid[1:] & d.valid[:-1])
        assert (step[both] >= 0).mean() > 0.95                  # codes grow left to right / top to bottom
        lo, hi = np.percentile(d.code[d.valid], [1, 99])
        # x spans the code space; y three quarters of it (768 of 1024 rows were projected)
        assert hi - lo > (0.9 if axis == "x" else 0.65) * 2 ** bits


def test_real_three_step_phase_face_gives_a_smooth_relief():
    path = _real("threephase_kyle_face")
    frames = [cv2.resize(cv2.imread(str(path / f"phase{i}.png"), cv2.IMREAD_GRAYSCALE), (320, 240),
                         interpolation=cv2.INTER_AREA) for i in (1, 2, 3)]
    phase, modulation = wrapped_phase(frames)
    mean = np.mean(np.stack(frames).astype(np.float32), axis=0)
    mask = (modulation >= 8) & (modulation >= 0.15 * mean)
    assert 0.2 < mask.mean() < 0.6 and mask[100:140, 140:180].mean() > 0.95   # the face, centred
    pairs = mask[1:] & mask[:-1]
    assert (np.abs(np.angle(np.exp(1j * np.diff(phase, axis=0))))[pairs] < np.pi / 4).mean() > 0.97
    unwrapped = unwrap_least_squares(phase, mask)
    congruent = np.abs(np.angle(np.exp(1j * (unwrapped - phase))))[mask] < np.pi / 4
    assert congruent.mean() > 0.9
    # Horizontal fringes: the unwrapped phase grows steadily down the face, over several periods.
    assert (np.diff(unwrapped, axis=0)[pairs] > 0).mean() > 0.9 or (np.diff(unwrapped, axis=0)[pairs] < 0).mean() > 0.9
    assert np.ptp(np.percentile(unwrapped[mask], [2, 98])) > 4 * 2 * np.pi
    # Minus its best plane it is a relief: smooth (small second differences) yet not flat.
    ys, xs = np.nonzero(mask)
    a = np.column_stack([xs, ys, np.ones_like(xs)]).astype(float)
    relief = np.full(mask.shape, np.nan)
    relief[mask] = unwrapped[mask] - a @ np.linalg.lstsq(a, unwrapped[mask], rcond=None)[0]
    second = np.abs(relief[2:] - 2 * relief[1:-1] + relief[:-2])
    assert np.nanmedian(second) < 0.15 and np.ptp(np.nanpercentile(relief, [2, 98])) > 3.0
