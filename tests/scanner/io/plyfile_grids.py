"""Range-grid PLYs written by another tool (plyfile), as a Cyberware scanner lays them out, for tests."""

from __future__ import annotations

import numpy as np


def write_range_grid(path, points: np.ndarray, valid: np.ndarray, *, text: bool = False, byte_order: str = "=",
                     confidence: np.ndarray | None = None, obj_info: tuple[str, ...] = ()) -> np.ndarray:
    """Write ``points[valid]`` as vertices and the grid as ``range_grid`` lists; returns the vertex table."""
    import plyfile

    rows, cols = valid.shape
    xyz = points[valid].astype(np.float32)
    fields = [("x", "f4"), ("y", "f4"), ("z", "f4")] + ([("confidence", "f4")] if confidence is not None else [])
    vertex = np.empty(len(xyz), dtype=fields)
    vertex["x"], vertex["y"], vertex["z"] = xyz.T
    if confidence is not None:
        vertex["confidence"] = np.asarray(confidence, np.float32)
    index = np.full(rows * cols, -1)
    index[valid.ravel()] = np.arange(len(xyz))
    grid = np.empty(rows * cols, dtype=[("vertex_indices", "O")])
    grid["vertex_indices"] = [np.array([] if i < 0 else [i], dtype=np.int32) for i in index]
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex"),
                     plyfile.PlyElement.describe(grid, "range_grid", val_types={"vertex_indices": "i4"},
                                                 len_types={"vertex_indices": "u1"})],
                    text=text, byte_order=byte_order,
                    obj_info=[f"num_cols {cols}", f"num_rows {rows}", *obj_info]).write(str(path))
    return vertex
