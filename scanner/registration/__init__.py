"""Stage 3, registration. Takes range scans with initial poses (turntable angles);
gives refined poses from pairwise ICP and a pose graph, with per-edge diagnostics.
"""
