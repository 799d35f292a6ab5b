"""The simulator's own optics, outside the estimators' family of models.

``lens``: a distortion polynomial (radial to r^8, decentring that grows with the radius, thin
prism) that OpenCV's five coefficients cannot represent, and the best fit of those five to it
(the "true calibration" a report compares with). ``defocus``: the thin-lens circle of
confusion, spatially varying blur by depth and an asymmetric point spread.
"""
