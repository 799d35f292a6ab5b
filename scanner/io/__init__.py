"""Files at the edges of the pipeline. Takes arrays (images, maps, meshes); gives lossless PNG frames,
PLY meshes and preview images, each written atomically, and reads them back with clear errors.
"""
