"""Reading the JSON reports the pages show: a file, or the reports found in a folder.

Page builders take plain dicts (what ``to_dict()`` of the studies' result classes writes), so
they can be tested with small fixtures and fed from any tool; this module only finds and
parses the files. Every failure is a one-line :class:`chatter.StudyError` naming the file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from chatter import StudyError

__all__ = ["find_reports", "read_json"]


def read_json(path: str | os.PathLike) -> Any:
    """Parse one JSON file (NaN/Infinity accepted, as Python's json writes them)."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StudyError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path}: unreadable ({exc})") from None
    except json.JSONDecodeError as exc:
        raise StudyError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None


def find_reports(source: str | os.PathLike, patterns: tuple[str, ...]) -> list[Path]:
    """``source`` itself if it is a file; else files matching ``patterns`` in ``source``
    and in ``source/reports`` (the study directory layout), sorted by name."""
    source = Path(source)
    if source.is_file():
        return [source]
    if not source.is_dir():
        raise StudyError(f"{source}: no such file or folder")
    found: list[Path] = []
    for folder in (source, source / "reports", source / "proposals", source / "reconcile",
                   source / "surrogates"):
        if folder.is_dir():
            for pattern in patterns:
                found.extend(sorted(folder.glob(pattern)))
    return list(dict.fromkeys(found))
