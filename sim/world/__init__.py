"""The simulated world. Takes the rig design and an object; gives the shared scene: the placed
object, its materials, the platform, the calibration board and the state the devices share.
"""
