"""What the package declares is true (issue 17): every third-party import is a declared
dependency, the lower bounds are the ones CI installs and tests, the licence and type marker
ship, and the POSIX requirement says so when it is not met."""

from __future__ import annotations

import ast
import importlib.metadata
import re
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("chatter", "fem", "doe", "surrogate", "studies", "dashboards")
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]


def _name(requirement: str) -> str:
    return re.split(r"[\s\[<>=!~;]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _lower_bounds(requirements: list[str]) -> dict[str, str]:
    out = {}
    for r in requirements:
        m = re.search(r">=\s*([0-9][^,;\s]*)", r)
        if m:
            out[_name(r)] = m.group(1)
    return out


def _imports(package: str) -> set[str]:
    """Top-level module names imported anywhere in ``package``."""
    found: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return found


def _declared(requirement: str) -> set[str]:
    """The distribution a requirement names, and those its extras pull in by name
    (``dask[distributed]`` declares ``distributed``)."""
    m = re.search(r"\[([^\]]*)\]", requirement)
    extras = {e.strip().lower() for e in m.group(1).split(",")} if m else set()
    return {_name(requirement)} | extras


def test_every_third_party_import_is_a_declared_dependency():
    declared: set[str] = set()
    for r in PROJECT["dependencies"]:
        declared |= _declared(r)
    for extra in PROJECT["optional-dependencies"].values():
        for r in extra:
            declared |= _declared(r)
    distributions = importlib.metadata.packages_distributions()
    stdlib = set(sys.stdlib_module_names)
    undeclared = {}
    for package in PACKAGES:
        for module in sorted(_imports(package) - stdlib - set(PACKAGES) - {"__future__"}):
            dists = {d.lower().replace("_", "-") for d in distributions.get(module, [module])}
            if not dists & declared:
                undeclared[module] = package
    assert not undeclared, f"imported but not declared in pyproject.toml: {undeclared}"


def test_ci_installs_and_tests_exactly_the_declared_lower_bounds():
    pins = {}
    for line in (ROOT / ".ci" / "constraints-min.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[_name(name)] = version.strip()
    extras = PROJECT["optional-dependencies"]
    bounds = _lower_bounds(PROJECT["dependencies"] + extras["dask"] + extras["dashboards"])
    bounds["distributed"] = bounds["dask"]  # dask[distributed] pins both
    assert {k: Version(v) for k, v in pins.items()} == {k: Version(v) for k, v in bounds.items()}
    ci = (ROOT / ".ci" / "run").read_text()
    assert "constraints-min.txt" in ci


def test_the_licence_and_the_type_marker_ship():
    assert PROJECT["license"] == "MIT" and PROJECT["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    for package in PACKAGES:
        assert (ROOT / package / "py.typed").is_file()
        assert "py.typed" in data[package]


def test_the_platform_is_declared_and_said_when_missing():
    assert "Operating System :: POSIX" in PROJECT["classifiers"]
    probe = ("import sys\nsys.modules['fcntl'] = None\n"
             "try:\n    import doe\nexcept ImportError as exc:\n    print(exc)\n")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert "needs a POSIX system (Linux, macOS)" in r.stdout, r.stdout + r.stderr
