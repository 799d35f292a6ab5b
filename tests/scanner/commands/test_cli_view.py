"""``scanner view`` and ``scanner demo --no-progress``: clear errors, and progress shown only when asked."""

import pytest

from scanner.cli import main


def test_view_of_nothing_is_one_clear_line(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nope"), "--no-browser"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("scanner: error:") and "does not exist" in err and "\n" not in err
    (tmp_path / "a.txt").write_text("x")
    assert main(["view", str(tmp_path / "a.txt"), "--no-browser"]) == 2
    assert "not a mesh" in capsys.readouterr().err


def test_view_port_must_be_a_port(capsys):
    with pytest.raises(SystemExit) as e:
        main(["view", ".", "--port", "70000"])
    assert e.value.code == 2 and "at most 65535" in capsys.readouterr().err


def test_demo_no_progress_shows_no_bars(tmp_path, monkeypatch, capsys):
    """``scanner demo --no-progress`` (it had none): the stages still report, nothing shows them."""
    import scanner.demo.run as demo_run
    from scanner.progress.events import task

    def fake_run_demo(options):
        with task("capture", "capture (gray)", total=2, unit="station") as bar:
            bar.advance(2)
        return {"accuracy": {"accuracy_median_m": None}, "mesh": {"triangles": 0, "watertight": False},
                "method": "gray", "comparison": [], "timings_s": {"total": 0.0}}

    monkeypatch.setattr(demo_run, "run_demo", fake_run_demo)
    assert main(["demo", "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    quiet = capsys.readouterr()
    assert main(["demo", "--out", str(tmp_path / "b")]) == 0
    shown = capsys.readouterr()
    assert "capture (gray)" not in quiet.err and "mesh: " in quiet.out
    assert "capture (gray): 2/2 stations, done in" in shown.err
