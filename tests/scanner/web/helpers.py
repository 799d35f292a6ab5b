"""Small mesh files and folders for the viewer's tests: a box of known size in every format the viewer reads,
and a demo folder around it (report, ground truth 0.5 mm larger all round, a one-station session)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import cv2
import numpy as np

from scanner.io.ply import write_ply

#: The box: x, y, z extents in metres, standing on the platform (z from 0), centred on the axis.
BOX_M = (0.060, 0.040, 0.080)
#: The ground truth of the demo folder is this much larger on every side.
TRUTH_OFFSET_M = 0.0005


def box_mesh(size=BOX_M, *, grow_m: float = 0.0):
    """A box with four vertices per face (flat normals): vertices (24, 3), triangles (12, 3), normals."""
    sx, sy, sz = size[0] / 2 + grow_m, size[1] / 2 + grow_m, size[2] + 2 * grow_m
    z0 = -grow_m
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (z0, z0 + sz)])
    faces = [  # (corner indices counter-clockwise from outside, normal)
        ((0, 2, 3, 1), (-1, 0, 0)), ((4, 5, 7, 6), (1, 0, 0)), ((0, 1, 5, 4), (0, -1, 0)),
        ((2, 6, 7, 3), (0, 1, 0)), ((0, 4, 6, 2), (0, 0, -1)), ((1, 3, 7, 5), (0, 0, 1))]
    vertices, normals, triangles = [], [], []
    for quad, n in faces:
        base = len(vertices)
        vertices += [corners[i] for i in quad]
        normals += [n] * 4
        triangles += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return np.array(vertices, float), np.array(triangles, np.int64), np.array(normals, float)


def write_coloured_ply(path: Path, vertices, triangles, rgb) -> None:
    """An ASCII PLY with per-vertex uchar red, green, blue (what the colour work writes, in text)."""
    lines = ["ply", "format ascii 1.0", "comment units: metres", f"element vertex {len(vertices)}",
             "property float x", "property float y", "property float z",
             "property uchar red", "property uchar green", "property uchar blue",
             f"element face {len(triangles)}", "property list uchar int vertex_indices", "end_header"]
    lines += [f"{x:.7f} {y:.7f} {z:.7f} {r} {g} {b}" for (x, y, z), (r, g, b) in zip(vertices, rgb)]
    lines += [f"3 {a} {b} {c}" for a, b, c in triangles]
    path.write_text("\n".join(lines) + "\n")


def write_stl_mm(path: Path, vertices, triangles) -> None:
    """Binary STL in millimetres, saying so in its header (as exports for slicers do)."""
    header = b"scanner test box; units: mm".ljust(80, b" ")
    v = np.asarray(vertices) * 1000.0
    body = bytearray()
    for a, b, c in triangles:
        n = np.cross(v[b] - v[a], v[c] - v[a])
        n = n / np.linalg.norm(n)
        body += struct.pack("<12fH", *n, *v[a], *v[b], *v[c], 0)
    path.write_bytes(header + struct.pack("<I", len(triangles)) + bytes(body))


def write_obj(path: Path, vertices, triangles) -> None:
    lines = ["# scanner test box", "# units: metres"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
    path.write_text("\n".join(lines) + "\n")


def write_glb(path: Path, vertices, triangles) -> None:
    """A minimal binary glTF 2.0 (positions and indices; metres by the format's definition)."""
    pos = np.asarray(vertices, "<f4")
    idx = np.asarray(triangles, "<u4").ravel()
    bin_chunk = pos.tobytes() + idx.tobytes()
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
            "buffers": [{"byteLength": len(bin_chunk)}],
            "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": pos.nbytes, "target": 34962},
                            {"buffer": 0, "byteOffset": pos.nbytes, "byteLength": idx.nbytes, "target": 34963}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
                           "min": pos.min(axis=0).tolist(), "max": pos.max(axis=0).tolist()},
                          {"bufferView": 1, "componentType": 5125, "count": len(idx), "type": "SCALAR"}]}
    js = json.dumps(gltf).encode()
    js += b" " * (-len(js) % 4)
    bin_chunk += b"\0" * (-len(bin_chunk) % 4)
    body = struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(bin_chunk), b"BIN\0") + bin_chunk
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)


def make_demo_folder(root: Path) -> Path:
    """A demo folder as ``scanner demo`` leaves one, around the box: mesh, truth, report, one session."""
    root.mkdir(parents=True, exist_ok=True)
    v, t, n = box_mesh()
    write_ply(root / "mesh.ply", v, t, n, comments=["test box"])
    tv, tt, tn = box_mesh(grow_m=TRUTH_OFFSET_M)
    write_ply(root / "object_placed.ply", tv, tt, tn, comments=["ground truth"])
    (root / "demo.json").write_text(json.dumps({"software": "scanner test", "settings": {"views": 1}}))
    threshold = 0.005 * float(np.linalg.norm(tv.max(axis=0) - tv.min(axis=0)))
    report = {"method": "gray", "views": 1, "calibration_source": "estimated",
              "accuracy": {"accuracy_median_m": TRUTH_OFFSET_M, "accuracy_p90_m": TRUTH_OFFSET_M,
                           "completeness": 1.0, "f_score": 1.0, "threshold_m": threshold,
                           "relative_to_diagonal": {"accuracy_median": 0.004}},
              "mesh": {"triangles": len(t), "watertight": True}, "timings_s": {"total": 1.0},
              "comparison": [{"method": "gray", "median_mm": 0.5, "completeness": 1.0, "f_score": 1.0}]}
    (root / "report.json").write_text(json.dumps(report))
    session = root / "scan_gray"
    station = session / "frames" / "station_000"
    station.mkdir(parents=True)
    (session / "previews").mkdir()
    frame = np.zeros((96, 128), np.uint8)
    cv2.rectangle(frame, (40, 20), (88, 80), 200, -1)
    cv2.imwrite(str(station / "000_white.png"), frame)
    cv2.imwrite(str(session / "previews" / "mesh.png"), frame)
    (station / "station.json").write_text(json.dumps({
        "index": 0, "target_deg": 0.0, "angle_deg": 0.0, "frames": [{"file": "000_white.png"}], "events": []}))
    camera_from_base = [[1, 0, 0, 0], [0, 0, -1, 0.1], [0, 1, 0, 0.8], [0, 0, 0, 1]]
    (session / "calibration.json").write_text(json.dumps({"camera_from_base": camera_from_base}))
    (session / "session.json").write_text(json.dumps({
        "format": "scanner-session", "method": "gray", "camera_size": [128, 96],
        "stations": [{"index": 0, "angle_deg": 0.0, "frames": []}, {"index": 1, "angle_deg": 180.0, "frames": []}]}))
    write_ply(session / "mesh.ply", v, t, n)
    return root
