"""Batch reconstruction: many sessions at once, as one Dask task graph, on one machine's cores or a cluster.

``scanner batch SESSION_OR_GLOB...`` reconstructs every session it is given
with the stages of a single ``scanner reconstruct``, unchanged: a task per
view (decoding and triangulation, :func:`scanner.sessions.reconstruct.reconstruct_stations`),
then per session registration and fusion
(:func:`scanner.sessions.reconstruct.reconstruct_from_scans`), each session's
results written atomically where ``scanner reconstruct`` would write them.

=========================  ============================================================
``storage``                local folders and fsspec URLs; staging files for a task
``plan``                   the sessions named, their jobs, the resume rule
``tasks``                  what runs on a worker (Dask-free functions)
``cluster``                a local cluster or an existing scheduler
``run``                    the graph submitted, progress, results collected
``summary``                the table and JSON at the end
``compare``                whether two meshes are the same (vertex order aside)
=========================  ============================================================
"""
