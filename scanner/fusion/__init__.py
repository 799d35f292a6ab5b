"""Stage 4, fusion and meshing. Takes posed range scans; gives a watertight triangle mesh:
TSDF fusion (Curless & Levoy), clean-up, hole filling and closure on the platform.
"""
