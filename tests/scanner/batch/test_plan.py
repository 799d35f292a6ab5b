"""Which sessions a batch is given (folders, demo folders, globs, URLs), their names, and bad input."""

from __future__ import annotations

import pytest

from calibration.errors import ScannerError
from scanner.batch.plan import find_sessions, names
from scanner.batch.storage import Location
from scanner.cli import main


def fake_sessions(root, *relative):
    for r in relative:
        (root / r).mkdir(parents=True)
        (root / r / "session.json").write_text("{}")


def test_sessions_from_folders_demo_folders_globs_and_urls(tmp_path):
    fake_sessions(tmp_path, "demo1/scan_gray", "demo1/scan_phase", "demo2/scan_gray", "lone")
    (tmp_path / "demo1" / "calibration").mkdir()                        # not a session: left out
    found = find_sessions([str(tmp_path / "demo1"), str(tmp_path / "demo*" / "scan_gray"),
                           f"file://{tmp_path / 'lone'}", str(tmp_path / "lone")])
    assert [s.url for s in found] == [str(tmp_path / p) for p in
                                      ("demo1/scan_gray", "demo1/scan_phase", "demo2/scan_gray", "lone")]
    # The last folder, or as many as make the names differ.
    assert names(found) == ["demo1/scan_gray", "demo1/scan_phase", "demo2/scan_gray", f"{tmp_path.name}/lone"]
    assert names(found[1:]) == ["scan_phase", "scan_gray", "lone"]
    assert names([Location.of("memory://a/x/s"), Location.of("memory://b/x/s")]) == ["a/x/s", "b/x/s"]
    with pytest.raises(ScannerError, match="matches no session"):
        find_sessions([str(tmp_path / "nothing*")])
    with pytest.raises(ScannerError, match="is not a session"):
        find_sessions([str(tmp_path / "demo1" / "calibration")])


def test_locations_are_absolute_and_travel_as_their_url(tmp_path, monkeypatch):
    import pickle

    monkeypatch.chdir(tmp_path)
    loc = Location.of("relative/s")
    assert loc.is_local and loc.url == str(tmp_path / "relative" / "s")
    remote = Location.of("memory://bucket/sessions/")
    assert remote.url == "memory://bucket/sessions" and not remote.is_local
    (remote / "a.json").write_text("{}")
    assert (remote / "a.json").read_text() == "{}" and (remote / "a.json").size() == 2
    assert pickle.loads(pickle.dumps(remote / "a.json")) == remote / "a.json"
    (remote / "a.json").remove()
    assert not (remote / "a.json").exists()


def test_the_command_names_a_bad_argument_in_one_line(tmp_path, capsys):
    assert main(["batch", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("scanner: error: ") and "is not a session" in err and "\n" not in err
