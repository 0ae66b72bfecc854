"""Test-wide setup: one BLAS thread per process (2 shared cores; sparse solves and many
small dense ones are slower, not faster, with threaded BLAS contending for the cores)."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

try:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
except ImportError:  # pragma: no cover - threadpoolctl is a dependency
    pass
