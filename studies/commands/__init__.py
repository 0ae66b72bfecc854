"""Subcommands of the ``chatter`` CLI, one module each (discovered by :mod:`studies.cli`)."""
