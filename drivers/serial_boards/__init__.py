"""Serial controller boards. Take a pyserial port or URL; give a Turntable and LineLasers
over the board's line protocol (Horus/GRBL for the Ciclop, FabScan).
"""
