"""What users run: sensitivity reports, design proposals, reconciliation, and the ``chatter`` CLI.

``studies`` is the only wiring layer: it imports ``fem``, ``doe`` and ``surrogate``; none of
them imports it.
"""
