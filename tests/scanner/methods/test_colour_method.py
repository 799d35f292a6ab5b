"""The colour-stripe decoder on the simulated rig against its ground truth, and the ``colour`` method through a session.

The simulator renders the pattern onto a multi-coloured vase (saturated and
pastel patches) with a colour camera; its ground truth gives the projector
column each camera pixel sees, which the decoder never sees.
"""

from pathlib import Path

import numpy as np
import pytest

from calibration.errors import ScannerError
from drivers.registry import open_rig
from scanner.decoding.colour.decode import colour_stripe_sequence, decode_colour_stripes
from scanner.demo.evaluation import distances_to_mesh
from scanner.io.ply import read_ply
from scanner.methods import ScanPlan, get_method
from scanner.methods.colour import PATTERN
from scanner.sessions.reconstruct import reconstruct_session
from scanner.sessions.start import start_scan

CAMERA_WIDTH = 480          # 3/8 of the sim's 1280x1024 camera
STRIPE_PX = 10              # about 5 camera pixels a stripe at this size


@pytest.fixture(scope="module", params=["patches", "uniform"])
def view(request):
    """One frame of the pattern on the vase, and the true projector column of each lit object pixel."""
    with open_rig("sim", camera_width=CAMERA_WIDTH, object_colour=request.param, camera_colour=True) as rig:
        cal = rig.ground_truth.calibration()
        seq = colour_stripe_sequence(cal.projector.width, cal.projector.height, stripe_px=STRIPE_PX)
        rig.projector.show(seq.image())
        frame = rig.camera.capture().image
        xy, lit = rig.ground_truth.projector_coordinates()
        on_object = lit & rig.ground_truth.object_mask()
    return request.param, frame, seq, xy[..., 0], on_object, lit


def test_decodes_most_lit_object_pixels_to_subpixel_columns(view):
    colour, frame, seq, truth, on_object, lit = view
    assert frame.ndim == 3
    dec = decode_colour_stripes(frame, seq)
    ok = np.isfinite(dec.projector_x)
    decoded = (ok & on_object).sum() / on_object.sum()
    err = np.abs(dec.projector_x - truth)[ok & on_object]
    wrong = (err > 1).mean()
    # Measured at this size: patches 86% decoded, 9.4% wrong (> 1 projector px), median 0.18 px;
    # uniform 90%, 7.0%, 0.14 px (at 1280x1024 with 6 px stripes: 90% / 4.5% / 0.07 px on the patches).
    limits = {"patches": (0.80, 0.14, 0.3), "uniform": (0.85, 0.11, 0.25)}[colour]
    assert decoded > limits[0]
    assert wrong < limits[1]
    assert np.median(err) < limits[2]
    # Hardly anything is decoded where the projector does not reach (background, shadows).
    assert (ok & ~lit).sum() < 0.03 * ok.sum()


def test_colour_method_stations_and_pattern():
    method = get_method("colour", {"stripe_px": "10"})
    stations = method.stations(ScanPlan.evenly(4), projector_size=(320, 240))
    assert [s.angle_deg for s in stations] == [0.0, 90.0, 180.0, 270.0]
    assert all([f.pattern for f in s.frames] == [PATTERN] for s in stations)
    img = method.pattern_image(PATTERN, (320, 240))
    assert np.array_equal(img, colour_stripe_sequence(320, 240, stripe_px=10).image())
    assert method.options_dict(capture_only=True) == {"stripe_px": 10}
    with pytest.raises(ScannerError, match="needs a projector"):
        method.stations(ScanPlan.evenly(2), projector_size=None)
    with pytest.raises(ScannerError, match="no pattern"):
        method.pattern_image("gray_0", (320, 240))


RIG = f"""
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
[scan]
method = "colour"
views = 3
[scan.options]
stripe_px = {STRIPE_PX}
[sim]
camera_width = {CAMERA_WIDTH}
seed = 1
[sim.options]
object_colour = "patches"
camera_colour = true
"""


def test_colour_session_scans_the_multicoloured_object(tmp_path: Path):
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG)
    outcome = start_scan(rig, tmp_path / "S", progress=False)
    frames = outcome.session.load_frames(0, [PATTERN])
    assert frames.shape[-1] == 3                      # stored in colour
    result = reconstruct_session(outcome.session, progress=False)
    truth = read_ply(tmp_path / "S" / "ground_truth" / "object_placed.ply")
    assert len(result.scans) == 3 and len(result.triangles) > 0
    for scan in result.scans:
        # Posed from the reported turntable angles; measured: 10k points, median 0.25-0.29 mm.
        d = distances_to_mesh(scan.world_points()[0], truth.vertices, truth.triangles)
        assert scan.count > 5000
        assert np.median(d) < 0.6e-3
        assert np.percentile(d, 90) < 2.5e-3
