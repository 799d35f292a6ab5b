"""Small helpers shared by the benchmarks: timing medians, logging, JSON output.

Only the standard library is used here so that the file can also be imported
by a benchmark's helper process running in another interpreter (for instance
the OpenCV-contrib peer environment of ``gray_decode.py``).
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any


def log(*parts: Any) -> None:
    """Progress message on stderr (stdout is kept for the JSON result)."""
    print("[bench]", *parts, file=sys.stderr, flush=True)


def time_ms(fn: Callable[[], Any], runs: int = 5, warmup: int = 1) -> tuple[float, list[float], Any]:
    """Run ``fn`` ``warmup`` times untimed, then ``runs`` times timed.

    Returns the median in milliseconds, every timed run in milliseconds, and
    the value the last call returned.
    """
    result = None
    for _ in range(warmup):
        result = fn()
    times = []
    for _ in range(max(1, runs)):
        t0 = time.perf_counter()
        result = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), times, result


def rounded(x: Any, digits: int = 3) -> Any:
    """Round floats (also inside lists and dicts) for a readable JSON line."""
    if isinstance(x, float):
        return round(x, digits)
    if isinstance(x, list):
        return [rounded(v, digits) for v in x]
    if isinstance(x, dict):
        return {k: rounded(v, digits) for k, v in x.items()}
    return x


def emit_json(obj: dict) -> None:
    """Print ``obj`` as one JSON line on stdout: the benchmark's result, last."""
    sys.stdout.flush()
    print(json.dumps(rounded(obj), sort_keys=False), flush=True)


def last_json_line(text: str) -> dict:
    """The JSON object on the last non-empty line of ``text``."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise ValueError("no output")
    return json.loads(lines[-1])
