"""Offline HTML dashboards built from stored study results (never trigger a solve)."""
