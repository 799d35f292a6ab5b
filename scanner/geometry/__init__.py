"""Stage 2, geometry. Takes decoded correspondences, laser stripes or depth images and the calibration;
gives posed range scans (organised points, normals, confidence) cropped to the working volume.
"""
