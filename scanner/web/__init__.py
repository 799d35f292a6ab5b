"""The local web viewer. Takes a mesh file, a scan session or a demo folder (and, while a scan runs,
the progress events of :mod:`scanner.progress`); gives a page on 127.0.0.1 to turn, measure and inspect
them, drawn by three.js shipped inside the package (no network needed).
"""
