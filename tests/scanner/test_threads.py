"""The kernels' thread budget: the environment sets it, a batch task drops it to one."""

import cv2

from scanner import threads


def test_the_environment_sets_the_kernels_threads(monkeypatch):
    monkeypatch.setenv(threads.ENV, "3")
    assert threads.kernel_threads() == 3
    for bad in ("0", "-2", "many", ""):
        monkeypatch.setenv(threads.ENV, bad)
        assert 1 <= threads.kernel_threads() <= 2


def test_a_batch_task_runs_its_kernels_and_opencv_on_one_thread(monkeypatch):
    monkeypatch.delenv(threads.ENV, raising=False)
    before = cv2.getNumThreads()
    try:
        threads.use_one_thread()
        assert threads.kernel_threads() == 1 and cv2.getNumThreads() == 1
    finally:
        cv2.setNumThreads(before)
        monkeypatch.delenv(threads.ENV, raising=False)
