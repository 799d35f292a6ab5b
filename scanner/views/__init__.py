"""Per-view pipelines. Takes one station's captured frames and the rig calibration; gives that
view's posed, cropped range scan and its intermediate maps (Gray code, phase shift, laser sectors,
stereo disparities); ``oak_stereo`` turns an OAK's on-device depth or its rectified pair into one.
"""
