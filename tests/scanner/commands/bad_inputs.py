"""A corpus of bad inputs for every subcommand: ``corpus(seed, folder)`` writes the files and lists the cases.

Each case is a command line of ``scanner`` whose input files are bad: damaged copies of valid
files our writers produce (cut short, bytes changed, a number made huge, NaN or of another type,
a JSON value of another type), files of the wrong kind (an image given as a calibration, a mesh as
a session), empty files, folders where files belong and files that do not exist. A damaged copy
joins the corpus only if the reader it is meant for refuses it (so every case is bad input, and
a command that accepted it would have run a whole reconstruction); the command must then turn it
into one line and exit 2.

The seed chooses the damage: the tests keep the cases the readers were fixed against (``seed=0``)
apart from a held-out set (``HELD_OUT_SEEDS``) that was first run only after those fixes.
"""

from __future__ import annotations

import json
import random
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.frames import make_transform
from calibration.opencv_storage import read_opencv, write_opencv
from calibration.rig_calibration import RigCalibration, StereoPair
from scanner.io.images import read_image
from scanner.io.mesh import Mesh, read_mesh, write_mesh
from scanner.io.range_grid import read_range_grid
from scanner.io.stanford_conf import read_conf, write_conf
from scanner.sessions.folder import Session
from scanner.sessions.rig_file import load_rig_file
from tests.bad_files import BAD_JSON_VALUES, BAD_NUMBERS
from tests.paths import EXAMPLES

#: Seeds of the corpus the readers were fixed against, and of the held-out corpus.
DEVELOPMENT_SEEDS = (0,)
HELD_OUT_SEEDS = (101, 202)


@dataclass(frozen=True)
class Case:
    """One command line (``argv`` after ``scanner``) and what is wrong with its input."""

    name: str
    argv: tuple[str, ...]


def _damage_bytes(rng: random.Random, data: bytes) -> bytes:
    kind = rng.choice(["truncate", "replace", "insert", "number", "empty"])
    if kind == "empty" or not data:
        return b""
    if kind == "truncate":
        return data[:rng.randrange(len(data))]
    at = rng.randrange(len(data))
    if kind == "replace":
        chunk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        return data[:at] + chunk + data[at + len(chunk):]
    if kind == "insert":
        return data[:at] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 16))) + data[at:]
    import re
    numbers = list(re.finditer(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?", data[:4096]))
    if not numbers:
        return data[:at]
    m = rng.choice(numbers)
    return data[:m.start()] + rng.choice(BAD_NUMBERS).encode() + data[m.end():]


def _damage_json(rng: random.Random, document) -> bytes:
    doc = json.loads(json.dumps(document))
    if rng.random() < 0.2:
        return _damage_bytes(rng, json.dumps(doc).encode())
    paths, stack = [], [((), doc)]
    while stack:
        prefix, value = stack.pop()
        if prefix:
            paths.append(prefix)
        items = value.items() if isinstance(value, dict) else enumerate(value[:3]) if isinstance(value, list) else ()
        stack += [((*prefix, k), v) for k, v in items]
    path = rng.choice(paths)
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if isinstance(parent, dict) and rng.random() < 0.25:
        del parent[path[-1]]
    else:
        parent[path[-1]] = rng.choice(BAD_JSON_VALUES)
    return json.dumps(doc).encode()


def _refused(read: Callable, path: Path) -> bool:
    try:
        read(path)
    except ScannerError:
        return True
    return False


def _bad_copy(rng: random.Random, path: Path, out: Path, damage: Callable[[], bytes], read: Callable,
              tries: int = 40) -> Path:
    """``out``, holding a damaged ``path`` that ``read`` refuses (damage drawn until one is)."""
    for _ in range(tries):
        out.write_bytes(damage())
        if _refused(read, out):
            return out
    raise AssertionError(f"no damage of {path.name} in {tries} tries was refused by {read.__name__}")


def _rig() -> RigCalibration:
    camera = CameraModel(64, 48, np.array([[60.0, 0, 32], [0, 60, 24], [0, 0, 1]]), np.zeros(5), 0.3)
    return RigCalibration(camera=camera, projector=CameraModel(80, 60, np.array([[90.0, 0, 40], [0, 90, 30],
                                                                                   [0, 0, 1]]), np.zeros(5)),
                          camera_from_projector=make_transform(np.eye(3), [0.1, 0, 0]),
                          camera_from_base=make_transform(np.eye(3), [0, 0.05, 0.6]), source="corpus",
                          stereo=StereoPair(camera, make_transform(np.eye(3), [0.05, 0, 0])))


def _mesh() -> Mesh:
    rng = np.random.default_rng(0)
    v = rng.uniform(-0.05, 0.05, (30, 3))
    return Mesh(v, np.array([[i, i + 1, i + 2] for i in range(0, 27, 3)]), colours=None)


def _range_grid_text() -> bytes:
    rows, cols = 4, 5
    pts = [(0.01 * c, 0.01 * r, 0.5) for r in range(rows) for c in range(cols)]
    head = ["ply", "format ascii 1.0", f"obj_info num_cols {cols}", f"obj_info num_rows {rows}",
            f"element vertex {len(pts)}", "property float x", "property float y", "property float z",
            f"element range_grid {rows * cols}", "property list uchar int vertex_indices", "end_header"]
    body = [f"{x} {y} {z}" for x, y, z in pts] + [f"1 {i}" for i in range(rows * cols)]
    return ("\n".join(head + body) + "\n").encode()


def corpus(seed: int, folder: Path, *, session: Path) -> list[Case]:
    """Write the bad inputs of ``seed`` under ``folder`` and return the cases.

    ``session`` is a small captured session (copied and damaged; the original is left alone).
    """
    rng = random.Random(seed)
    folder.mkdir(parents=True, exist_ok=True)
    good = folder / "good"
    good.mkdir(exist_ok=True)
    out = folder / "out"
    rig = _rig()
    rig.save(good / "rig.json")
    write_opencv(rig, good / "cam.yaml")
    write_opencv(rig, good / "cam.xml")
    for fmt in (".ply", ".stl", ".obj", ".glb"):
        write_mesh(good / f"mesh{fmt}", _mesh())
    (good / "grid.ply").write_bytes(_range_grid_text())
    write_conf(good / "scans.conf", {"grid.ply": np.eye(4)})
    image = np.random.default_rng(seed).integers(0, 255, (48, 64), dtype=np.uint8)
    cv2.imwrite(str(good / "left.png"), image)
    cv2.imwrite(str(good / "right.png"), image)
    (good / "board.json").write_text(json.dumps({"type": "checkerboard", "inner_corners": [8, 6], "square_m": 0.04}))
    rig_toml = (EXAMPLES / "sim.toml").read_bytes()

    def bad(name: str, source: Path, read: Callable, *, as_json=None) -> Path:
        data = source.read_bytes()
        damage = (lambda: _damage_json(rng, as_json)) if as_json is not None else (lambda: _damage_bytes(rng, data))
        return _bad_copy(rng, source, folder / name, damage, read)

    cases: list[Case] = []

    def add(name: str, *argv) -> None:
        cases.append(Case(f"{name}", tuple(str(a) for a in argv)))

    # --- wrong kinds, empty and missing files, folders (the same for every seed) -------------------------
    (folder / "empty.json").write_bytes(b"")
    (folder / "empty.ply").write_bytes(b"")
    (folder / "a_folder.ply").mkdir(exist_ok=True)
    (folder / "not_a_session").mkdir(exist_ok=True)
    missing = folder / "missing.json"

    # --- damaged files of every kind ----------------------------------------------------------------------
    rig_dict = json.loads((good / "rig.json").read_text())
    cal = bad("cal.json", good / "rig.json", RigCalibration.load, as_json=rig_dict)
    yaml = bad("cal.yaml", good / "cam.yaml", read_opencv)
    xml = bad("cal.xml", good / "cam.xml", read_opencv)
    meshes = {fmt: bad(f"bad{fmt}", good / f"mesh{fmt}", read_mesh) for fmt in (".ply", ".stl", ".obj", ".glb")}
    grid = bad("bad_grid.ply", good / "grid.ply", read_range_grid)
    conf = bad("bad.conf", good / "scans.conf", read_conf)
    left = bad("bad_left.png", good / "left.png", read_image)
    board = bad("bad_board.json", good / "board.json", _parse_board_file,
                as_json=json.loads((good / "board.json").read_text()))
    rig_file = _bad_copy(rng, EXAMPLES / "sim.toml", folder / "bad_rig.toml",
                         lambda: _damage_toml(rng, rig_toml), load_rig_file)
    sessions = [_bad_session(rng, session, folder / f"session_{k}") for k in range(3)]
    bad_manifest = _bad_session(rng, session, folder / "session_manifest", kinds=("manifest", "calibration"))

    # --- the subcommands ------------------------------------------------------------------------------------
    for s in sessions:
        add(f"reconstruct {s.name}", "reconstruct", s, "--no-progress")
    add("reconstruct, a bad --calibration", "reconstruct", session, "--calibration", cal, "--out",
        out / "r.ply", "--no-progress")
    add("reconstruct, a bad OpenCV --calibration", "reconstruct", session, "--calibration", yaml, "--out",
        out / "r2.ply", "--no-progress")
    add("reconstruct a folder that is no session", "reconstruct", folder / "not_a_session")
    add("reconstruct a mesh", "reconstruct", meshes[".ply"])
    add("scan, a bad rig file", "scan", "--rig", rig_file, "--out", out / "scan")
    add("scan, a rig file that is a mesh", "scan", "--rig", meshes[".obj"], "--out", out / "scan2")
    add("scan --resume a damaged session", "scan", "--resume", sessions[0], "--no-progress")
    add("calibrate camera, a bad image", "calibrate", "camera", left, good / "right.png", "--board",
        "checkerboard:8x6:0.04", "--out", out / "c.json")
    add("calibrate camera, a bad board file", "calibrate", "camera", good / "left.png", "--board", board,
        "--out", out / "c.json")
    (folder / "turntable_views" / "turntable").mkdir(parents=True, exist_ok=True)
    add("calibrate turntable, a bad calibration", "calibrate", "turntable", folder / "turntable_views", "--board",
        "checkerboard:8x6:0.04", "--calibration", cal, "--out", out / "t.json")
    add("calibrate laser, a bad calibration", "calibrate", "laser", good / "left.png", "--board",
        "checkerboard:8x6:0.04", "--calibration", xml, "--out", out / "l.json")
    add("calibrate laser, a bad image", "calibrate", "laser", left, "--board", "checkerboard:8x6:0.04",
        "--calibration", good / "rig.json", "--out", out / "l.json")
    add("calibrate session, a bad rig file", "calibrate", "session", "--rig", rig_file, "--out", out / "s.json")
    add("calibrate stereo, a bad image", "calibrate", "stereo", "--left", left, "--right", good / "right.png",
        "--board", "checkerboard:8x6:0.04", "--out", out / "st.json")
    add("calibration import, a bad YAML", "calibration", "import", yaml, "--out", out / "i.json")
    add("calibration import, a bad XML", "calibration", "import", xml, "--out", out / "i.json")
    add("calibration import, an image", "calibration", "import", good / "left.png", "--out", out / "i.json")
    add("calibration export, a bad JSON", "calibration", "export", cal, "--out", out / "e.yaml")
    add("calibration export, an empty file", "calibration", "export", folder / "empty.json", "--out", out / "e.yaml")
    add("demo, a bad object", "demo", "--object", meshes[".ply"], "--out", out / "demo", "--no-progress")
    add("demo, a bad STL object", "demo", "--object", meshes[".stl"], "--out", out / "demo2", "--no-progress")
    add("stereo, a bad left image", "stereo", left, good / "right.png", "--max-disp", "16", "--out", out / "d.pfm")
    add("stereo, a bad calibration", "stereo", good / "left.png", good / "right.png", "--max-disp", "16",
        "--calibration", cal, "--out", out / "d.pfm")
    add("stereo, a mesh as the right image", "stereo", good / "left.png", meshes[".glb"], "--max-disp", "16",
        "--out", out / "d.pfm")
    add("merge, a bad range grid", "merge", grid, good / "grid.ply", "--out", out / "m.ply")
    add("merge, a bad mesh", "merge", meshes[".ply"], good / "mesh.ply", "--out", out / "m.ply")
    add("merge, a bad .conf", "merge", good / "grid.ply", "--poses", conf, "--out", out / "m.ply")
    add("merge, an empty file", "merge", folder / "empty.ply", good / "mesh.ply", "--out", out / "m.ply")
    for fmt, mesh in meshes.items():
        add(f"view a bad {fmt}", "view", mesh, "--no-browser")
        add(f"export a bad {fmt}", "export", mesh, "--out", out / f"x{'.stl' if fmt != '.stl' else '.ply'}")
    add("view a session with a damaged manifest or calibration", "view", bad_manifest, "--no-browser")
    add("view a folder named like a mesh", "view", folder / "a_folder.ply", "--no-browser")
    add("export a missing file", "export", missing.with_suffix(".ply"), "--out", out / "x.stl")
    add("export an empty file", "export", folder / "empty.ply", "--out", out / "x.stl")
    return cases


def _parse_board_file(path: Path):
    from calibration.boards import parse_board
    return parse_board(path)


def _damage_toml(rng: random.Random, text: bytes) -> bytes:
    import re
    if rng.random() < 0.3:
        return _damage_bytes(rng, text)
    lines = list(re.finditer(rb"^(\s*[A-Za-z_][\w-]*\s*=\s*)(.+?)(\s*(#.*)?)$", text, re.MULTILINE))
    m = rng.choice(lines)
    value = rng.choice(["-1", "0", "nan", "inf", "1e308", "99999999999999999999", '"text"', "true", "[]", "[1, 2]",
                        "{}", "1.5", "1979-05-27"])
    return text[:m.start(2)] + value.encode() + text[m.end(2):]


def _bad_session(rng: random.Random, session: Path, copy: Path,
                 kinds=("manifest", "record", "frame", "calibration")) -> Path:
    """A copy of ``session`` with its manifest, a station record or a frame damaged so that opening
    it (manifest, records, the first station's frames) is refused."""
    for _ in range(40):
        if copy.exists():
            shutil.rmtree(copy)
        shutil.copytree(session, copy)
        what = rng.choice(kinds)
        if what == "manifest":
            (copy / "session.json").write_bytes(_damage_json(rng, json.loads((session / "session.json").read_text())))
        elif what == "calibration":
            (copy / "calibration.json").write_bytes(b"")
        else:
            station = copy / "frames" / "station_000"
            record = json.loads((station / "station.json").read_text())
            if what == "record":
                (station / "station.json").write_bytes(_damage_json(rng, record))
            else:
                frame = rng.choice(record["frames"])
                data = _damage_bytes(rng, (station / frame["file"]).read_bytes())
                (station / frame["file"]).write_bytes(data)
                import hashlib
                frame["sha256"] = hashlib.sha256(data).hexdigest()
                (station / "station.json").write_text(json.dumps(record))
        try:
            opened = Session(copy)
            index = opened.stations[0].index
            rec = opened.completed_record(index)
            if rec is not None:           # a station that is not complete is captured again, not refused
                opened.load_frames(index, [f.name for f in rec.frames])
        except ScannerError:
            return copy
    raise AssertionError("no damage of the session was refused")
