"""Per-view pipelines. Takes one station's captured frames and the rig calibration; gives that
view's posed, cropped range scan and its intermediate maps (Gray code, phase shift, laser sectors).
"""
