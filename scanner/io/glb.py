"""Binary glTF 2.0 (``.glb``) files, for web pages and viewers.

glTF is in metres with +y up; the turntable frame has +z up. The vertex data
stays in the turntable frame and the one node carries the rotation that stands
it up (-90 degrees about x), so viewers show the object upright and the numbers
in the file are the scan's own. Colours are ``COLOR_0`` (linear RGB float, as
glTF defines it, converted from the mesh's sRGB), normals ``NORMAL``, indices
``uint32``. The frame and the software are recorded in ``asset.extras``.

:func:`read_glb` reads such files and most others: every triangle primitive of
every mesh in the default scene, with its node transforms, brought back to +z
up. Draco or meshopt compression, sparse accessors and external buffers are
refused with a message saying so.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np

from calibration import frames
from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError
from scanner import __version__
from scanner.io.mesh import Mesh, file_mesh
from scanner.io.srgb import linear_to_srgb8, srgb8_to_linear

_MAGIC, _JSON, _BIN = 0x46546C67, 0x4E4F534A, 0x004E4942
_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: Node rotation (x, y, z, w) taking the turntable frame (+z up) to glTF's +y up: -90 deg about x.
Y_UP_FROM_Z_UP = (-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))
_COMPONENT = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


def write_glb(path: str | os.PathLike, mesh: Mesh, *, unit: str = "m") -> None:
    """Write ``mesh`` as a binary glTF file, atomically (glTF is in metres: ``unit`` must be ``"m"``)."""
    if unit != "m":
        raise ScannerError(f"glTF files are in metres by definition; export {Path(path).name} without "
                           f"--scale {unit} (or choose .stl, .obj or .ply for {unit})")
    positions = mesh.vertices.astype("<f4")
    arrays = [("POSITION", positions, _ARRAY_BUFFER)]
    if mesh.normals is not None:
        arrays.append(("NORMAL", mesh.normals.astype("<f4"), _ARRAY_BUFFER))
    if mesh.colours is not None:
        arrays.append(("COLOR_0", srgb8_to_linear(mesh.colours).astype("<f4"), _ARRAY_BUFFER))
    arrays.append(("indices", mesh.triangles.astype("<u4").reshape(-1), _ELEMENT_ARRAY_BUFFER))
    blob, views, accessors, attributes = b"", [], [], {}
    for name, array, target in arrays:
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes, "target": target})
        accessor = {"bufferView": len(views) - 1, "componentType": _UINT if name == "indices" else _FLOAT,
                    "count": len(array), "type": "SCALAR" if name == "indices" else "VEC3"}
        if name == "POSITION" and len(array):
            accessor["min"] = positions.min(axis=0).astype(float).tolist()
            accessor["max"] = positions.max(axis=0).astype(float).tolist()
        accessors.append(accessor)
        if name != "indices":
            attributes[name] = len(accessors) - 1
        blob = _pad(blob + array.tobytes(), b"\0")
    doc = {
        "asset": {"version": "2.0", "generator": f"scanner {__version__}",
                  "extras": {"units": "metres", "frame": "turntable (+z up); the node stands it up as glTF's +y",
                             "comments": list(mesh.comments)}},
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "scan", "rotation": list(Y_UP_FROM_Z_UP)}],
        "meshes": [{"name": "scan", "primitives": [{"attributes": attributes, "indices": len(accessors) - 1,
                                                     "mode": 4, "material": 0}]}],
        "materials": [{"name": "vertex colour", "pbrMetallicRoughness": {
            "baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(blob)}],
    }
    text = _pad(json.dumps(doc, separators=(",", ":")).encode("utf-8"), b" ")
    total = 12 + 8 + len(text) + 8 + len(blob)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(struct.pack("<III", _MAGIC, 2, total))
        f.write(struct.pack("<II", len(text), _JSON) + text)
        f.write(struct.pack("<II", len(blob), _BIN) + blob)


def _node_matrix(node: dict) -> np.ndarray:
    m = _node_transform(node)
    if not np.isfinite(m).all() or np.abs(m).max() > 1e12:
        raise ValueError(f"a node's transform is not finite: {m.tolist()}")
    return m


def _node_transform(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T   # column-major in the file
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = r * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return m


class _Reader:
    def __init__(self, path: Path, doc: dict, blob: bytes) -> None:
        self.path, self.doc, self.blob = path, doc, blob

    def fail(self, what: str) -> ScannerError:
        return ScannerError(f"cannot read glTF {self.path}: {what}")

    def natural(self, value, what: str) -> int:
        """``value`` if it is a whole number >= 0 (JSON may hold anything)."""
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise self.fail(f"{what} {value!r} is not a whole number >= 0")
        return value

    def accessor(self, index: int) -> np.ndarray:
        a = self.doc["accessors"][index]
        if "sparse" in a:
            raise self.fail("sparse accessors are not supported; re-export without them")
        if a.get("bufferView") is None:
            raise self.fail(f"accessor {index} has no data")
        view = self.doc["bufferViews"][a["bufferView"]]
        if view.get("buffer", 0) != 0 or "uri" in self.doc["buffers"][view.get("buffer", 0)]:
            raise self.fail("its data is in an external file; give the .glb with embedded data")
        dtype = np.dtype(_COMPONENT[a["componentType"]])
        width = _WIDTH[a["type"]]
        start = self.natural(view.get("byteOffset", 0), "byteOffset") + self.natural(a.get("byteOffset", 0),
                                                                                      "byteOffset")
        stride = self.natural(view.get("byteStride") or dtype.itemsize * width, "byteStride")
        count = self.natural(a["count"], "count")
        if stride < dtype.itemsize * width:
            raise self.fail(f"accessor {index}'s byteStride {stride} is shorter than one element")
        need = start + stride * max(count - 1, 0) + dtype.itemsize * width
        if count and need > len(self.blob):
            raise self.fail(f"accessor {index} runs past the end of the binary chunk; the file is truncated")
        raw = np.frombuffer(self.blob, np.uint8, count=need - start if count else 0, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, shape=(count, dtype.itemsize * width), strides=(stride, 1))
        with np.errstate(invalid="ignore"):         # a signalling NaN warns when cast; meshes are checked later
            values = np.ascontiguousarray(rows).view(dtype).reshape(count, width).astype(np.float64)
        if a.get("normalized"):
            values /= float(np.iinfo(dtype).max)
        return values

    def indices(self, index: int) -> np.ndarray:
        """(T, 3) triangle indices of an accessor, which must hold whole numbers."""
        values = self.accessor(index)
        if not (np.isfinite(values).all() and (values == np.round(values)).all()) or values.size % 3:
            raise self.fail(f"accessor {index} does not hold whole triangles of vertex indices")
        return values.astype(np.int64).reshape(-1, 3)

    def primitives(self):
        """(primitive, world-from-mesh matrix) of every mesh in the default scene."""
        nodes = self.doc.get("nodes", [])
        scenes = self.doc.get("scenes", [{"nodes": list(range(len(nodes)))}])
        stack = [(i, np.eye(4)) for i in scenes[self.doc.get("scene", 0)].get("nodes", [])]
        while stack:
            i, parent = stack.pop()
            node = nodes[i]
            m = parent @ _node_matrix(node)
            if "mesh" in node:
                for prim in self.doc["meshes"][node["mesh"]]["primitives"]:
                    yield prim, m
            stack += [(c, m) for c in node.get("children", [])]


def read_glb(path: str | os.PathLike) -> Mesh:
    """Read the triangles of a binary glTF file's default scene, in metres, +z up."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScannerError(f"cannot read glTF {path}: {e.strerror}; check the path") from None
    if len(data) < 20 or struct.unpack_from("<I", data)[0] != _MAGIC:
        raise ScannerError(f"cannot read glTF {path}: not a binary glTF (.glb) file")
    try:
        n_json, kind = struct.unpack_from("<II", data, 12)
        if kind != _JSON:
            raise ValueError("the first chunk is not JSON")
        doc = json.loads(data[20: 20 + n_json])
        blob = b""
        if len(data) >= 28 + n_json:
            n_bin, kind = struct.unpack_from("<II", data, 20 + n_json)
            blob = data[28 + n_json: 28 + n_json + n_bin] if kind == _BIN else b""
    except (ValueError, struct.error) as e:
        raise ScannerError(f"cannot read glTF {path}: {e}; the file is damaged") from None
    required = doc.get("extensionsRequired", [])
    if required:
        raise ScannerError(f"cannot read glTF {path}: it needs {', '.join(required)} (e.g. Draco compression), "
                           f"which is not supported; re-export it uncompressed")
    reader = _Reader(path, doc, blob)
    z_up_from_y_up = frames.invert(_node_matrix({"rotation": Y_UP_FROM_Z_UP}))
    vs, ts, ns, cs = [], [], [], []
    offset = 0
    try:
        for prim, world_from_mesh in reader.primitives():
            if prim.get("mode", 4) != 4:
                continue        # points and lines are not surfaces
            m = z_up_from_y_up @ world_from_mesh
            v = reader.accessor(prim["attributes"]["POSITION"])
            idx = (reader.indices(prim["indices"]) if "indices" in prim else np.arange(len(v)).reshape(-1, 3))
            vs.append(frames.apply(m, v))
            ts.append(idx + offset)
            offset += len(v)
            if "NORMAL" in prim["attributes"]:
                n = frames.rotate(m, reader.accessor(prim["attributes"]["NORMAL"]))
                ns.append(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
            else:
                ns.append(None)
            cs.append(reader.accessor(prim["attributes"]["COLOR_0"])[:, :3] if "COLOR_0" in prim["attributes"]
                      else None)
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise ScannerError(f"cannot read glTF {path}: malformed ({type(e).__name__}: {e})") from None
    if not vs:
        raise ScannerError(f"cannot read glTF {path}: its scene has no triangle meshes")
    normals = np.concatenate(ns) if all(n is not None for n in ns) else None
    colours = None
    if all(c is not None for c in cs):
        colours = linear_to_srgb8(np.concatenate(cs))
    extras = doc.get("asset", {}).get("extras", {})
    comments = [str(c) for c in extras.get("comments", [])] if isinstance(extras, dict) else []
    return file_mesh(path, np.concatenate(vs), np.concatenate(ts), normals, comments, colours=colours, unit="m",
                unit_recorded=True)
