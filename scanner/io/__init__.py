"""Files at the edges of the pipeline. Takes arrays (images, maps, meshes); gives lossless PNG frames,
meshes (PLY, STL, OBJ, GLB: :mod:`scanner.io.mesh`) and preview images, each written atomically, and
reads them back with clear errors.
"""
