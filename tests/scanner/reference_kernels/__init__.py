"""The per-view kernels as they were before issue 16 (numpy and OpenCV), the references that
``test_kernels_reference.py`` holds the compiled kernels to, and that ``benchmarks/pipeline.py``
times side by side with them. Copies of the code of commit 6585b71, trimmed to what differs."""
