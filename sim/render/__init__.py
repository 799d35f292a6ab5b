"""Rendering. Takes the world and what the projector shows or the lasers light; gives the camera's
image: ray casting, shadows, light transport, laser sheets, blur, noise and quantisation.
"""
