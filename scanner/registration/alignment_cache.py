"""Downsampled views and pairwise ICP results, computed once, in parallel, and ahead of time.

:func:`scanner.registration.multiview.register_views` decides which pairs of
views to align and how to weigh them (the policy); this cache only computes
what it asks for, :func:`scanner.registration.pairwise_icp.downsample_scan` and
:func:`scanner.registration.pairwise_icp.align_pair` unchanged, so the poses are
the same with or without it:

* the pairs missing from the cache are aligned in two threads (open3d's ICP
  releases the GIL);
* each view's coarse cloud (the ICP stages before the last, ``coarse_voxel_m``) is
  made once, for all its pairs;
* a scan session being captured fills it as stations arrive
  (:meth:`AlignmentCache.prefetch`, from :mod:`scanner.sessions.streaming`), so
  that after the last frame only the pairs that involve the last view are left.

Entries are keyed by view index and checked against a fingerprint of the view
(its pose and valid pixels) and of the ICP settings, so a cache filled for
other scans or options is recomputed, not trusted.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import open3d as o3d

from scanner.geometry.range_scan import RangeScan
from scanner.registration.pairwise_icp import PairwiseAlignment, align_pair, coarse_cloud, downsample_scan
from scanner.threads import kernel_threads


def _fingerprint(scan: RangeScan) -> str:
    h = hashlib.sha1(np.ascontiguousarray(scan.turntable_from_camera, dtype=float).tobytes())
    h.update(np.packbits(scan.valid).tobytes())
    return h.hexdigest()


class AlignmentCache:
    """Downsampled clouds per view and pairwise alignments per (source, target) pair."""

    def __init__(self) -> None:
        self._clouds: dict[int, tuple[str, float, o3d.geometry.PointCloud]] = {}
        self._pairs: dict[tuple[int, int], tuple[tuple, PairwiseAlignment]] = {}
        self._coarse: dict[int, tuple[o3d.geometry.PointCloud, float, o3d.geometry.PointCloud]] = {}
        self._lock = threading.Lock()

    def cloud(self, index: int, scan: RangeScan, *, voxel_m: float) -> o3d.geometry.PointCloud:
        """View ``index``'s downsampled cloud (computed now if missing or for another scan)."""
        key = _fingerprint(scan)
        with self._lock:
            hit = self._clouds.get(index)
        if hit is not None and hit[0] == key and hit[1] == voxel_m:
            return hit[2]
        pcd = downsample_scan(scan, voxel_m=voxel_m)
        with self._lock:
            self._clouds[index] = (key, voxel_m, pcd)
        return pcd

    def _coarse_cloud(self, index: int, cloud: o3d.geometry.PointCloud, voxel_m: float) -> o3d.geometry.PointCloud:
        """View ``index``'s cloud ``cloud`` downsampled to ``voxel_m`` (made once per cloud)."""
        with self._lock:
            hit = self._coarse.get(index)
        if hit is not None and hit[0] is cloud and hit[1] == voxel_m:
            return hit[2]
        pcd = coarse_cloud(cloud, voxel_m=voxel_m)
        with self._lock:
            self._coarse[index] = (cloud, voxel_m, pcd)
        return pcd

    def _settings(self, source: int, target: int, icp: dict) -> tuple:
        with self._lock:
            fs, ft = self._clouds[source], self._clouds[target]
        return fs[0], ft[0], fs[1], tuple(sorted((k, v if not isinstance(v, list) else tuple(v))
                                                for k, v in icp.items()))

    def align(self, pairs: Iterable[tuple[int, int]], clouds: Sequence[o3d.geometry.PointCloud] | dict,
              **icp) -> dict[tuple[int, int], PairwiseAlignment]:
        """:func:`align_pair` of ``clouds[source]`` onto ``clouds[target]`` for each (source, target).

        ``clouds`` are those this cache returned; ``icp`` are ``align_pair``'s keyword
        arguments. Pairs not cached (for these clouds and settings) are aligned in parallel.
        """
        pairs = list(dict.fromkeys(pairs))
        out: dict[tuple[int, int], PairwiseAlignment] = {}
        todo = []
        for s, t in pairs:
            settings = self._settings(s, t, icp)
            with self._lock:
                hit = self._pairs.get((s, t))
            if hit is not None and hit[0] == settings:
                out[(s, t)] = hit[1]
            else:
                todo.append((s, t, settings))

        v = icp.get("coarse_voxel_m")     # each view's coarse cloud, once, before the pairs share it
        coarse = {} if v is None else {i: self._coarse_cloud(i, clouds[i], v)
                                       for i in dict.fromkeys(i for s, t, _ in todo for i in (s, t))}

        def run(job):
            s, t, settings = job
            a = align_pair(clouds[s], clouds[t], coarse=(coarse[s], coarse[t]) if coarse else None, **icp)
            with self._lock:
                self._pairs[(s, t)] = (settings, a)
            return (s, t), a

        if len(todo) > 1 and kernel_threads() > 1:
            with ThreadPoolExecutor(kernel_threads()) as pool:
                out.update(pool.map(run, todo))
        else:
            out.update(map(run, todo))
        return {p: out[p] for p in pairs}

    def prefetch(self, scans: dict[int, RangeScan], pairs: Iterable[tuple[int, int]], *, voxel_m: float,
                 **icp) -> None:
        """Downsample ``scans`` (by view index) and align those of ``pairs`` whose views are both given."""
        clouds = {i: self.cloud(i, s, voxel_m=voxel_m) for i, s in scans.items()}
        ready = [(s, t) for s, t in pairs if s in clouds and t in clouds]
        if ready:
            self.align(ready, clouds, **icp)
