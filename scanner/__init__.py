"""Reconstruction, from captured frames to a metric mesh, laid out as the stages data flows through.

Lowest first (each may import only those below it; checked by the import-linter contracts in
``pyproject.toml``):

=================================  ==============================================================
``progress``                       progress events the stages report and the terminal and the web page show
``decoding`` / ``stereo`` / ``io`` projected codes and their decoders / two-view stereo matching /
                                   PNG, mesh, PFM and preview files
``geometry``                       triangulation, range scans, normals, the working volume
``registration`` / ``fusion``      global registration, ICP, pose graphs / TSDF, Poisson, topology
``views`` / ``merge``              one view's frames to a range scan / any scans to poses and a mesh
``methods``                        scan methods as plug-ins: what to capture, how to process it
``sessions`` / ``rig_calibration`` scan sessions on disk / calibrating a whole rig
``demo`` / ``importers``           the simulated rig end to end, with a report against the truth /
                                   other scanners' captures as sessions
``web``                            the local viewer (``scanner view``, ``--view``), three.js shipped inside
``batch``                          many sessions as one Dask task graph (a task per view, per session)
``commands``, ``cli``              the ``scanner`` command line
=================================  ==============================================================

This package sits on top: it imports :mod:`calibration` and the device interfaces of
:mod:`drivers`, never :mod:`sim` (simulated devices are found by name through
:mod:`drivers.registry`).
"""

__version__ = "0.1.0"
