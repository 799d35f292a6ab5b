"""End to end: a small simulated turntable scan, checked against the simulator's ground truth."""

import json
import types

import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.demo.run import DemoOptions, run_demo
from scanner.io.ply import read_ply
from scanner.progress.events import ArtifactEvent, TaskEvent, subscribed
from sim.world.objects import builtin_object

pytestmark = pytest.mark.slow


#: The progress events of the module's demo run (tasks, notes, artifacts offered).
EVENTS: list = []


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    options = DemoOptions(out_dir=out, views=8, camera_width=320, seed=3, keep_frames="all")   # realistic rig
    with subscribed(types.SimpleNamespace(handle=EVENTS.append)):
        report = run_demo(options)
    return out, options, report


def test_demo_writes_a_metric_watertight_mesh(demo_run):
    out, _, report = demo_run
    mesh = read_ply(out / "mesh.ply")
    assert len(mesh.triangles) > 1000 and mesh.normals is not None
    assert report["mesh"]["watertight"] and report["rig_profile"] == "realistic"
    assert any("units: metres" in c for c in mesh.comments)
    # Pinned within 2x of what this configuration measures (the README's figures are at 1280 pixels):
    # over the observed surface 0.155% of the diagonal and 79.7% complete, 6.1% of the mesh synthesised.
    seen = report["observed"]
    assert seen["relative_to_diagonal"]["accuracy_median"] < 2 * 0.00155
    assert seen["completeness"] > 0.7 and seen["f_score"] > 0.6
    assert 0.8 < seen["observed_share"] < 0.95           # the bottom and the undersides are never seen
    synth = report["synthesised"]
    assert 0.03 < synth["synthesised_share"] < 0.12 and synth["platform_closure_share"] > 0.5 * synth["synthesised_share"]
    assert report["genus"]["truth"] == 0 and report["genus"]["mesh"] is not None
    assert report["accuracy"]["relative_to_diagonal"]["accuracy_median"] < 2 * 0.00166     # whole mesh: 0.166%
    for name in ("valid", "depth", "mesh"):
        assert (out / "scan_gray" / "previews" / f"{name}.png").stat().st_size > 0
    assert report["points"]["total"] > 0 and set(report["timings_s"]) >= {"calibration", "gray_capture",
                                                                          "gray_reconstruct"}
    # The scan used the estimated calibration; the true one only reconstructs the same frames again
    # (measured ratio 1.03 here; the printed board was measured, the projector's latency too).
    assert report["calibration_source"] == "estimated"
    assert report["calibration"]["accuracy_median_ratio"] < 1.5
    quality = report["calibration"]["quality"]
    assert quality["projector_latency"]["frames"] == 1 and quality["board"] != "checkerboard:9x7:0.025"
    assert (out / "scan_gray" / "true_calibration" / "mesh.ply").exists()
    # The session is an ordinary one: 'scanner reconstruct' reprocesses it offline.
    assert json.loads((out / "scan_gray" / "session.json").read_text())["method"] == "gray"



def test_the_readme_figures_that_hold_at_the_test_resolution(demo_run):
    # This run is the realism table's setting (benchmarks/realism.py: 320 pixels, 8 views, realistic,
    # estimated calibration) with seed 3: its `gray` row says 0.150% of the diagonal and 79.7% over the
    # observed surface (measured here: 0.155%, 79.7%, F-score 0.76). Pinned within 2x (completeness:
    # the missing share within 2x).
    _, _, report = demo_run
    seen = report["observed"]
    assert seen["relative_to_diagonal"]["accuracy_median"] < 2 * 0.00150
    assert seen["completeness"] > 1 - 2 * (1 - 0.797) and seen["f_score"] > 1 - 2 * (1 - 0.76)
    assert report["genus"] == {"mesh": 0, "truth": 0}            # "watertight, genus 0 like the truth"
    # The calibration against the truth (the README's default-demo row at 1280 pixels; measured here):
    # camera RMS 0.046 px (0.050), residual field 0.011 px systematic against 0.009 px of noise (0.010,
    # 0.009), fx -0.09% (-0.07%); projector fx, fy -0.14%, -0.23% (-0.07%, -0.17%), cx +3.0 px (+2.5);
    # camera-projector 0.12 deg, 0.44 mm (0.03 deg, 0.42 mm): each within 2x.
    cal = report["calibration"]
    camera = cal["quality"]["camera"]
    assert 0.5 * 0.046 < camera["rms_px"] < 2 * 0.046
    assert 0.5 * 0.011 < camera["residual_field"]["systematic_rms_px"] < 2 * 0.011
    assert 0.5 * 0.009 < camera["residual_field"]["noise_rms_px"] < 2 * 0.009
    assert abs(cal["camera"]["fx"]["error_percent"]) < 2 * 0.09 and abs(cal["camera"]["fy"]["error_percent"]) < 2 * 0.09
    assert abs(cal["projector"]["fx"]["error_percent"]) < 2 * 0.14
    assert abs(cal["projector"]["fy"]["error_percent"]) < 2 * 0.23 and abs(cal["projector"]["cx"]["error_px"]) < 2 * 3.0
    assert cal["camera_from_projector"]["rotation_error_deg"] < 2 * 0.12
    assert cal["camera_from_projector"]["translation_error_mm"] < 2 * 0.44
    # Projector gamma 2.12 against the sRGB curve's best power 2.08 (measured 2.116 / 2.083); the board
    # measured as 0.02508 m squares where it was printed 0.3% large, 0.025075 (measured 0.025068).
    assert cal["projector_gamma"]["true"] == pytest.approx(2.08, abs=0.01)
    assert cal["projector_gamma"]["estimated"] == pytest.approx(2.12, abs=0.06)
    square_m = float(cal["quality"]["board"].rsplit(":", 1)[1])
    assert abs(square_m - 0.025075) < 0.25 * (0.025075 - 0.025)

def test_every_stage_reports_progress_and_the_twin_says_what_it_is(demo_run):
    starts = {e.id: e for e in EVENTS if isinstance(e, TaskEvent) and e.kind == "start"}
    ends = [e for e in EVENTS if isinstance(e, TaskEvent) and e.kind == "end"]
    stages = [e.stage for e in starts.values()]
    for stage in ("calibration", "calibration_capture", "calibration_estimate", "capture", "range_scans",
                  "registration", "fusion", "meshing", "evaluation", "twin_reconstruction"):
        assert stage in stages, stage
    by_stage = {e.stage: e for e in ends}
    # The calibration session (silent for over a minute before) counts its board views and estimates.
    views = by_stage["calibration_capture"]
    assert views.total == 14 + 1 + 7 + 1 and views.done == views.total and starts[views.parent].stage == "calibration"
    assert by_stage["calibration_estimate"].done == 4 and by_stage["capture"].done == 8
    # The twin reconstruction names itself, and its range scans and fusion run inside it.
    twin = next(e for e in starts.values() if e.stage == "twin_reconstruction")
    assert "TRUE calibration" in twin.label and "report" in twin.label
    inside = [e.stage for e in starts.values() if e.parent == twin.id]
    assert "range_scans" in inside and "fusion" in inside
    assert not any(e.failed for e in ends)
    offered = {e.name: e for e in EVENTS if isinstance(e, ArtifactEvent)}
    assert set(offered) >= {"frame", "decoded_map", "points", "mesh"}
    decoded = offered["decoded_map"].value()
    assert decoded.shape == (256, 320, 3) and decoded.dtype == np.uint8 and decoded.any()
    assert offered["points"].value().shape[1] == 3


def test_object_placed_is_the_input_moved_rigidly(demo_run):
    out, _, _ = demo_run
    placed = read_ply(out / "object_placed.ply").vertices
    original, _ = builtin_object()
    assert placed.shape == original.shape
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, len(original), (2, 2000))
    d_in = np.linalg.norm(original[i] - original[j], axis=1)
    d_out = np.linalg.norm(placed[i] - placed[j], axis=1)
    assert np.allclose(d_in, d_out, atol=1e-6)
    assert abs(placed[:, 2].min()) < 1e-6


def test_rerun_resumes_without_recapturing(demo_run):
    out, options, report = demo_run
    frames = sorted((out / "scan_gray" / "frames").rglob("*.tif")) + sorted((out / "calibration").rglob("*.png"))
    assert len(frames) > 8 * 42
    stamps = {p: p.stat().st_mtime_ns for p in frames}
    again = run_demo(options)
    assert {p: p.stat().st_mtime_ns for p in frames} == stamps
    assert again["points"] == report["points"]
    assert again["accuracy"]["accuracy_median_m"] == pytest.approx(report["accuracy"]["accuracy_median_m"], rel=0.05)


def test_resume_with_other_settings_is_refused(demo_run):
    _, options, _ = demo_run
    from dataclasses import replace
    with pytest.raises(ScannerError, match="other settings"):
        run_demo(replace(options, views=9))


def test_incomplete_station_is_captured_again(tmp_path):
    options = DemoOptions(out_dir=tmp_path, views=3, camera_width=160, progress=False, true_calibration=True,
                          rig_profile="ideal")
    run_demo(options)
    station = tmp_path / "scan_gray" / "frames" / "station_001"
    (station / "station.json").unlink()          # as if the process died before the station was complete
    first = min(station.glob("0*_*"))             # a frame file (Zstandard TIFF)
    first.write_bytes(b"half a file")
    report = run_demo(options)
    assert json.loads((station / "station.json").read_text())["index"] == 1
    assert report["points"]["per_scan"][1] > 0


def test_methods_compared_on_the_same_rig(tmp_path):
    report = run_demo(DemoOptions(out_dir=tmp_path, views=4, camera_width=200, progress=False,
                                  methods=("gray", "phase"), true_calibration=True, rig_profile="ideal"))
    rows = {row["method"]: row for row in report["comparison"]}
    assert set(rows) == {"gray", "phase"} and rows["gray"]["frames_per_view"] == 42
    for row in rows.values():
        assert row["median_pct_diagonal"] < 1.0 and row["completeness"] > 0.3
    assert report["method"] == "gray" and (tmp_path / "scan_phase" / "mesh.ply").exists()


def test_unknown_method_is_refused(tmp_path):
    with pytest.raises(ScannerError, match="unknown method"):
        run_demo(DemoOptions(out_dir=tmp_path, methods=("moire",), progress=False))


def test_the_projector_methods_on_the_harsh_rig_give_a_mesh_or_say_what_defeated_them(tmp_path):
    # (Every method, estimated calibration included: benchmarks/realism.py.)
    methods = ("gray", "phase", "colour")
    options = DemoOptions(out_dir=tmp_path, views=3, camera_width=96, progress=False, methods=methods,
                          true_calibration=True, rig_profile="harsh")
    try:
        report = run_demo(options)
    except ScannerError as e:            # a clear stop is an answer; any other exception fails the test
        assert str(e) and "\n" not in str(e)
        return
    assert report["rig_profile"] == "harsh"
    assert all(report["methods"][m]["mesh"]["triangles"] > 0 for m in methods)


def test_a_camera_with_1_5_px_of_blur_scans(tmp_path):
    # (That it calibrates, every view kept: tests/calibration/test_soft_lenses.py.) At 320 pixels
    # 1.5 px of blur averages out the Gray code's two finest bits; the decoder leaves them out
    # instead of invalidating the pixels (it kept ~600 points a view, 0.4% of the diagonal, 3%
    # complete). Measured here: 20.8k points, 0.240% of the diagonal, 74.7% of the observed surface
    # (at 0.5 px: 21.8k, 0.175%, 79.9%).
    report = run_demo(DemoOptions(out_dir=tmp_path, views=4, camera_width=320, seed=1, progress=False,
                                  true_calibration=True, rig_options={"camera_blur_px": 1.5}))
    seen = report["observed"]
    assert report["points"]["total"] > 0.5 * 20757 and report["mesh"]["triangles"] > 1000
    assert seen["relative_to_diagonal"]["accuracy_median"] < 2 * 0.0024
    assert seen["completeness"] > 0.6
