"""Luxonis OAK devices. Take a depthai device; give a Camera (mono or colour, IR emitters,
factory calibration) and on-device stereo depth as a range source.
"""
