"""Physics: blade geometry -> mesh -> preload -> real modes -> complex modes.

``fem`` depends on numpy, scipy, scikit-fem and meshio only (and the bottom layer ``chatter``).
Public calls (docs/architecture.md):

* :func:`evaluate` - one flat record (the instability index and scalars) for the sweeps;
* :func:`analyze` - the complex modes and scalars of one design at one operating point;
* :func:`modal_analysis` - component, windscreen and assembly natural frequencies.

They are imported lazily so that ``import fem`` stays cheap for worker processes.
"""

from __future__ import annotations

__all__ = ["analyze", "evaluate", "modal_analysis"]


def __getattr__(name: str):
    if name in __all__:
        from fem import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'fem' has no attribute {name!r}")
