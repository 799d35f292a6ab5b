"""Scan sessions. Takes a rig file and a session folder; gives every frame on disk (captured,
resumable), then the method's range scans, poses and mesh, offline stage by stage.
"""
