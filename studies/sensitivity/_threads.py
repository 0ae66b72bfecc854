"""SALib's estimators on one BLAS thread.

The bootstraps and kernel density estimates of SALib's analysers do many small numpy linear
algebra calls; a multi-threaded BLAS spends more time starting and synchronising threads than
computing, and on a loaded 2-core machine it is catastrophic. Measured on delta with 200
rows and 3 inputs: 0.3 s on one thread against 1.2-7.8 s with the default threads.
"""

from __future__ import annotations

from typing import Any

from threadpoolctl import threadpool_limits

__all__ = ["one_blas_thread"]


def one_blas_thread() -> Any:
    """A context manager limiting BLAS (OpenBLAS/MKL) to one thread inside it."""
    return threadpool_limits(limits=1, user_api="blas")
