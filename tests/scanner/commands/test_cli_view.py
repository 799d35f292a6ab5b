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


def test_scan_view_serves_the_session_while_it_is_captured(tmp_path, monkeypatch, capsys):
    """``scanner scan --view``: the live feed has every stage and the session's page its stations; then the
    command waits for Ctrl-C (here: the test reads the server instead)."""
    import http.client
    import json

    from scanner.commands import view
    from tests.scanner.commands.test_cli_scan import write_rig

    seen = {}

    def announce(url, what, *, browser):
        seen["port"], seen["browser"] = int(url.rsplit(":", 1)[1].strip("/")), browser

    def read_the_server_then_stop():
        for path in ("/live/state", "/api/info"):
            conn = http.client.HTTPConnection("127.0.0.1", seen["port"], timeout=10)
            conn.request("GET", path)
            seen[path] = json.loads(conn.getresponse().read())
            conn.close()

    monkeypatch.setattr(view, "_announce", announce)
    monkeypatch.setattr(view, "_wait_for_ctrl_c", read_the_server_then_stop)
    rig = write_rig(tmp_path, 3)
    assert main(["scan", "--rig", str(rig), "--out", str(tmp_path / "s"), "--view", "--no-browser",
                 "--no-progress"]) == 0
    state, info = seen["/live/state"], seen["/api/info"]
    assert seen["browser"] is False and state["finished"] and state["outcome"] == "finished"
    stages = {t["stage"] for t in state["finished_tasks"]}
    assert {"capture", "range_scans", "fusion", "meshing"} <= stages
    assert {"frame", "decoded_map", "points", "mesh"} <= set(state["artifacts"])
    assert state["artifacts"]["mesh"]["path"] == "mesh.ply"
    assert info["kind"] == "session" and [s["captured"] for s in info["stations"]] == [True] * 3
    assert all(s["depth"] for s in info["stations"]) and info["meshes"][0]["path"] == "mesh.ply"
    assert "mesh: " in capsys.readouterr().out
