"""``scanner reconstruct DEMO_DIR`` names the sessions inside the folder instead of only refusing it."""

from scanner.cli import main


def test_a_demo_folder_names_its_sessions(tmp_path, capsys):
    demo = tmp_path / "demo-out"
    for name in ("scan_gray", "scan_phase"):
        (demo / name).mkdir(parents=True)
        (demo / name / "session.json").write_text("{}")
    (demo / "calibration").mkdir()
    assert main(["reconstruct", str(demo), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(demo / "scan_gray") in err and str(demo / "scan_phase") in err
    assert f"scanner reconstruct {demo / 'scan_gray'}" in err
    assert "calibration" not in err.replace("scanner reconstruct", "")


def test_an_empty_folder_still_says_how_to_start_a_session(tmp_path, capsys):
    assert main(["reconstruct", str(tmp_path), "--no-progress"]) == 2
    assert "is not a scan session" in capsys.readouterr().err
