"""Imports flow one way: studies -> surrogate -> doe; studies -> fem; chatter at the bottom.

Parses every module's imports (no execution) and fails on any that points upward or sideways.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["chatter", "fem", "doe", "surrogate", "studies", "dashboards"]
ALLOWED = {
    "chatter": set(),
    "fem": {"chatter"},
    "doe": {"chatter"},
    "surrogate": {"chatter", "doe"},
    "dashboards": {"chatter", "surrogate", "doe"},
    "studies": {"chatter", "fem", "doe", "surrogate", "dashboards"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found & set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_point_downward(package):
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for target in _imports(path) - ALLOWED[package] - {package}:
            bad.append(f"{path.relative_to(ROOT)} imports {target}")
    assert not bad, "upward or sideways imports: " + "; ".join(bad)
