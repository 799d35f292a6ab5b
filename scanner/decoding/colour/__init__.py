"""One-shot colour structured light. Takes one RGB frame of De Bruijn colour stripes; gives
per-pixel projector columns: the pattern, its edges, their row-wise matching and 2D consistency.
"""
