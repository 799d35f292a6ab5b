"""Simulated devices. Take commands through the same interfaces as the real drivers
(Camera, Projector, Turntable, LineLaser); give frames rendered from the shared world.
"""
