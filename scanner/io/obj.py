"""Wavefront OBJ files: vertices with colours, normals, triangles, and a material file beside them.

OBJ has no standard vertex colour; the common extension ``v x y z r g b``
(colours in [0, 1], sRGB), which MeshLab, Blender, trimesh and Open3D read, is
written when the mesh has colours. ``vn`` lines carry the vertex normals and
faces are ``f a//a b//b c//c`` (1-based). An ``X.mtl`` beside ``X.obj`` holds one
neutral white material (``Kd 1 1 1``), so viewers that multiply vertex colours
by the material show them unchanged. The unit and frame go in ``#`` comments.

:func:`read_obj` reads these files and most others: polygons are split into
fans, negative (relative) indices are resolved, texture coordinates and
groups are ignored.
"""

from __future__ import annotations

import io
import itertools
import os
from pathlib import Path

import numpy as np

from calibration.atomic_io import atomic_path, write_text_atomic
from calibration.errors import ScannerError
from scanner import __version__
from scanner.io.mesh import Mesh, file_mesh, unit_in, unit_scale, units_comment

MATERIAL = "scanner_vertex_colour"


def _rows(fmt: str, array: np.ndarray) -> str:
    buf = io.StringIO()
    np.savetxt(buf, array, fmt=fmt)
    return buf.getvalue()


def write_obj(path: str | os.PathLike, mesh: Mesh, *, unit: str = "m") -> None:
    """Write ``mesh`` as OBJ (and its ``.mtl``) in ``unit``, atomically."""
    path = Path(path)
    scale = unit_scale(unit)
    mtl = path.with_suffix(".mtl")
    head = [f"# scanner {__version__}", f"# {units_comment(unit)}"]
    head += [f"# {c}" for c in mesh.comments if unit_in([c]) is None and "\n" not in c]
    if not any(c.startswith("frame:") for c in mesh.comments):
        head.append("# frame: turntable (origin on the rotation axis at the platform surface, +z up the axis)")
    head += [f"mtllib {mtl.name}", f"usemtl {MATERIAL}"]
    v = mesh.vertices / scale
    if mesh.colours is not None:
        body = _rows("v %.9g %.9g %.9g %.6g %.6g %.6g", np.hstack([v, mesh.colours / 255.0]))
    else:
        body = _rows("v %.9g %.9g %.9g", v)
    t = mesh.triangles + 1
    if mesh.normals is not None:
        body += _rows("vn %.6g %.6g %.6g", mesh.normals)
        body += _rows("f %d//%d %d//%d %d//%d", np.repeat(t, 2, axis=1))
    else:
        body += _rows("f %d %d %d", t)
    write_text_atomic(mtl, f"# scanner {__version__}: a neutral material; the colours are per vertex\n"
                           f"newmtl {MATERIAL}\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\n")
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(head) + "\n" + body, encoding="ascii")


def _indices(refs: list[str], count: int, path: Path, line: int) -> list[int]:
    out = []
    for r in refs:
        try:
            i = int(r.split("/", 1)[0])
        except ValueError:
            raise ScannerError(f"cannot read OBJ {path}: line {line} has a bad face index {r!r}") from None
        i = i - 1 if i > 0 else count + i
        if not 0 <= i < count:
            raise ScannerError(f"cannot read OBJ {path}: line {line} refers to vertex {r}, but only {count} "
                               f"precede it")
        out.append(i)
    return out


def read_obj(path: str | os.PathLike, *, default_unit: str = "m") -> Mesh:
    """Read an OBJ file's vertices (with ``v x y z r g b`` colours), normals and faces, in metres."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise ScannerError(f"cannot read OBJ {path}: {e.strerror}; check the path") from None
    vertices, colours, normals, triangles, vn_of_vertex, comments = [], [], [], [], {}, []
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        key = words[0]
        try:
            if key in ("v", "vn") and len(words) < 4:
                raise ScannerError(f"cannot read OBJ {path}: line {number} has fewer than three coordinates")
            if key == "v":
                vertices.append([float(w) for w in words[1:4]])
                if len(words) >= 7:
                    colours.append([float(w) for w in words[4:7]])
            elif key == "vn":
                normals.append([float(w) for w in words[1:4]])
            elif key == "f":
                idx = _indices(words[1:], len(vertices), path, number)
                if len(idx) < 3:
                    raise ScannerError(f"cannot read OBJ {path}: line {number} is a face of {len(idx)} corners")
                for a, b in itertools.pairwise(idx[1:]):
                    triangles.append([idx[0], a, b])
                for r, i in zip(words[1:], idx):
                    parts = r.split("/")
                    if len(parts) == 3 and parts[2]:
                        n = int(parts[2])
                        vn_of_vertex[i] = n - 1 if n > 0 else len(normals) + n
            elif key == "#":
                comments.append(line[1:].strip())
        except ValueError:
            raise ScannerError(f"cannot read OBJ {path}: line {number} ({line.strip()[:40]!r}) is not "
                               f"numbers") from None
    v = np.array(vertices, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(v).all():
        raise ScannerError(f"cannot read OBJ {path}: {int((~np.isfinite(v).all(axis=1)).sum())} vertices have "
                           f"coordinates that are not finite numbers; the file is damaged")
    c = None
    if colours and len(colours) == len(vertices) and np.isfinite(colours).all():
        c = np.array(colours, dtype=np.float64)
        c = np.clip(np.rint(c * (255.0 if c.max(initial=0) <= 1.0 else 1.0)), 0, 255).astype(np.uint8)
    n = None
    if normals and len(vn_of_vertex) == len(vertices):
        table = np.array(normals, dtype=np.float64)
        order = np.array([vn_of_vertex[i] for i in range(len(vertices))])
        if order.min() >= 0 and order.max() < len(table) and np.isfinite(table[order]).all():
            n = table[order]
    recorded = unit_in(comments)
    unit = recorded or default_unit
    return file_mesh(path, v * unit_scale(unit), np.array(triangles, dtype=np.int64).reshape(-1, 3), n, comments,
                colours=c, unit=unit, unit_recorded=recorded is not None)
