"""``scanner demo --passes 2`` end to end, at the smallest size that still merges two passes (160 px, 4 stops).

The README's two-pass figures (99.9% of the true surface within 0.5% of the diagonal, the underside
covered) are of the default demo at 1280 px and 16 stops, which takes minutes; at 160 px and 4 stops
the same path covers about 78% (measured), so this test pins the path and its report -- it failed
with a KeyError on the report's genus before -- not the README's figures, which the component tests
(registration of the passes, fusion without closure) and ``benchmarks/`` cover.
"""

from __future__ import annotations

import json

from scanner.cli import main


def test_two_passes_are_registered_and_fused_without_platform_closure(tmp_path):
    out = tmp_path / "D"
    assert main(["demo", "--out", str(out), "--views", "4", "--camera-width", "160", "--rig-profile", "ideal",
                 "--true-calibration", "--passes", "2", "--no-progress"]) == 0
    merged = json.loads((out / "merged_gray" / "report.json").read_text())
    assert merged["merged"] == 2 and merged["platform_closure"] is False
    assert merged["alignments"] and all(a["accepted"] for a in merged["alignments"])
    assert merged["genus"]["truth"] == 0 and merged["mesh"]["components"] == 1
    accuracy = merged["accuracy"]
    assert accuracy["completeness"] > 0.6 and accuracy["accuracy_median_m"] < 1e-3     # measured 0.78, 0.44 mm
    report = json.loads((out / "report.json").read_text())
    assert report["genus"] == merged["genus"] and (out / "mesh.ply").read_bytes() == (
        out / "merged_gray" / "mesh.ply").read_bytes()
    # The second pass's object was laid down: its session is a pass of its own.
    assert (out / "scan_gray_pass2" / "session.json").exists()
