"""Calibrating a whole rig. Takes a rig (real or simulated) and a board; gives a rig calibration
JSON: camera, projector, response, latency, turntable axis and laser planes, frames on disk first.
"""
