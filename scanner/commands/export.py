"""``scanner export MESH --out X.stl [--scale mm]``: a mesh in another format, for slicers and web pages."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "export"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("export", help="convert a mesh to STL, OBJ, GLB or PLY (e.g. millimetres for a slicer)",
                       description="Read a mesh (PLY, STL, OBJ or GLB) and write it in the format of --out's "
                                   "extension: .stl (binary, for slicers; says whether the mesh is watertight), "
                                   ".obj (with vertex colours, and a .mtl beside it), .glb (binary glTF for the "
                                   "web) or .ply (binary, with normals and colours). The unit is recorded in "
                                   "each file where the format allows.")
    p.add_argument("mesh", type=Path, help="mesh file to read (.ply, .stl, .obj or .glb)")
    p.add_argument("--out", required=True, type=Path, help="file to write; its extension chooses the format")
    p.add_argument("--scale", choices=("m", "mm"), default="m",
                   help="unit of the written coordinates: m (default) or mm, which most slicers expect "
                        "(glTF is always metres)")
    p.add_argument("--input-unit", choices=("m", "mm"), default="m",
                   help="unit of MESH when the file does not say (e.g. an STL from elsewhere; default m)")
    return p


def run(args: argparse.Namespace) -> int:
    from calibration.errors import ScannerError
    from scanner.fusion.meshing import mesh_stats
    from scanner.io.mesh import mesh_format, read_mesh, write_mesh

    fmt = mesh_format(args.out)
    if args.out.resolve() == args.mesh.resolve():
        raise ScannerError(f"--out {args.out} is the input file; choose another name")
    mesh = read_mesh(args.mesh, default_unit=args.input_unit)
    if len(mesh.triangles) == 0:
        raise ScannerError(f"{args.mesh} has no triangles (a point cloud?); only meshes can be exported")
    write_mesh(args.out, mesh, unit=args.scale)
    stats = mesh_stats(mesh.vertices, mesh.triangles)
    lo, hi = mesh.bounds_m
    size = (hi - lo) / (1e-3 if args.scale == "mm" else 1.0)
    unit = "mm" if args.scale == "mm" else "m"
    print(f"wrote {args.out}: {len(mesh.vertices)} vertices, {len(mesh.triangles)} triangles, "
          f"{size[0]:.4g} x {size[1]:.4g} x {size[2]:.4g} {unit}"
          f"{', with colours' if mesh.colours is not None and fmt != '.stl' else ''}")
    if stats.watertight:
        print("watertight: yes (closed, every edge shared by two triangles, consistently oriented)")
    else:
        print(f"watertight: no ({stats.boundary_edges} open edges, edge-manifold {stats.edge_manifold}, "
              f"oriented {stats.oriented}); a slicer may refuse it or repair it")
    if not mesh.unit_recorded:
        print(f"note: {args.mesh.name} does not record its unit; it was read as {args.input_unit} "
              f"(--input-unit)")
    return 0
