"""A simulated structured-light turntable rig: devices, a shared world model and a renderer.

Open it by name through the ``scanner.rigs`` entry point (``sim``), or directly
with :func:`sim.rig.open_simulated_rig`. The simulated devices implement the
:mod:`drivers` interfaces; :class:`sim.ground_truth.SimGroundTruth` exposes what
only a simulator knows (true mesh, calibration, angle, depth) for tests.
"""
