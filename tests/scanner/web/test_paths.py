"""Only files inside the served folder are served, whatever the path tries."""

import os

import pytest

from scanner.web.paths import Refused, resolve_under


@pytest.fixture
def tree(tmp_path):
    root = tmp_path / "served"
    (root / "scan_gray").mkdir(parents=True)
    (root / "mesh.ply").write_bytes(b"ply")
    (root / "scan_gray" / "report.json").write_text("{}")
    (tmp_path / "secret.txt").write_text("not yours")
    os.symlink(tmp_path / "secret.txt", root / "link_out.txt")
    os.symlink(root / "mesh.ply", root / "link_in.ply")
    return root


def test_files_inside_are_served(tree):
    assert resolve_under(tree, "mesh.ply") == (tree / "mesh.ply").resolve()
    assert resolve_under(tree, "scan_gray/report.json").name == "report.json"
    assert resolve_under(tree, "scan%5Fgray/report.json").name == "report.json"     # %5F is "_"
    assert resolve_under(tree, "link_in.ply").name == "mesh.ply"       # a link that stays inside


@pytest.mark.parametrize("path, status", [
    ("../secret.txt", 400), ("scan_gray/../../secret.txt", 400), ("%2e%2e/secret.txt", 400),
    ("..%2fsecret.txt", 400), ("..%2Fsecret.txt", 400), ("scan_gray%2freport.json", 400),
    ("..%5csecret.txt", 400), ("mesh.ply%00.png", 400), ("/etc/passwd", 400), ("%2fetc/passwd", 400),
    ("C:/Windows/win.ini", 400), ("scan_gray//report.json", 400), ("./mesh.ply", 400), ("", 400),
    ("..\\secret.txt", 400), ("%c0%ae%c0%ae/secret.txt", 400),
    ("link_out.txt", 403), ("scan_gray", 404), ("nothing.ply", 404),
])
def test_escapes_are_refused(tree, path, status):
    with pytest.raises(Refused) as e:
        resolve_under(tree, path)
    assert e.value.status == status


def test_an_allow_list_limits_the_files(tree):
    assert resolve_under(tree, "mesh.ply", allowed={"mesh.ply"}).name == "mesh.ply"
    with pytest.raises(Refused):
        resolve_under(tree, "scan_gray/report.json", allowed={"mesh.ply"})
