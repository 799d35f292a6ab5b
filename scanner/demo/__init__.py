"""The demo. Takes the simulated rig and an object; gives a calibrated scan per method and a
report against the ground truth (read only at the end): accuracy, calibration vs truth, timings.
"""
