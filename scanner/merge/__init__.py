"""Stages 3 and 4 together. Takes range scans from any source; gives registered poses
(``poses.json``) and the fused, cleaned mesh.
"""
