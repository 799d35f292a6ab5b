"""Stage 1, decoding. Takes camera frames of projected codes (Gray code, phase shifts, colour stripes,
laser lines); gives per-pixel projector coordinates or stripe positions, with validity and confidence.
"""
