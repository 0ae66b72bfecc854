"""Regenerate the dashboard screenshots of docs/dashboards.md (docs/img/dashboard-*.png).

Builds the study page of a study directory (normally a ``chatter demo`` output), opens it in
headless Chromium as the browser test does (``dashboards._browser.open_page``: fresh
profile, offline, every figure drawn, no console error) and saves one PNG per section shown
in the docs; the coverage shot is the stability section's pairwise map after a click on its
"state" button (the coverage section holds that map itself only when there is no stability
to map). With Pillow installed the PNGs are reduced to a 256-colour palette (the pages
are flat colours; this keeps each file well under 400 kB). Run::

    chatter demo --out /tmp/demo                       # a few minutes on 2 cores
    OPENBLAS_NUM_THREADS=1 python docs/screenshots.py /tmp/demo [--out docs/img]
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

import dashboards
from dashboards._browser import open_page

#: (file name, section key or key prefix) in the order the docs show them.
SHOTS = (
    ("dashboard-overview.png", "overview"),
    ("dashboard-stability.png", "stability"),
    ("dashboard-cea-map.png", "cea-map"),
    ("dashboard-cea-loci.png", "cea-loci"),
    ("dashboard-cea-shapes.png", "cea-shapes"),
    ("dashboard-surrogate.png", "surrogate-predicted"),
    ("dashboard-surrogate-slices.png", "surrogate-slices"),
    ("dashboard-sensitivity.png", "sensitivity-"),
    ("dashboard-proposals.png", "proposals-verified"),
)
#: The pairwise map recoloured by state: the design's coverage.
COVERAGE_SHOT = "dashboard-coverage.png"
WIDTH = 1280


def _shrink(path: Path) -> None:
    try:
        from PIL import Image
    except ImportError:  # keep the browser's PNG as it is
        return
    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", help="study directory (e.g. a chatter demo output)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "img"),
                    help="folder of the PNGs (default docs/img)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    page = dashboards.study_page(a.study)
    keys = [s.key for s in page.sections if not s.absent]
    sections = {}
    for name, key in SHOTS:
        match = next((k for k in keys if k == key or (key.endswith("-") and
                                                       k.startswith(key))), None)
        if match is None:
            print(f"skipped {name}: no section {key!r} with data on this page", file=sys.stderr)
            continue
        sections[match] = out / name
    coverage, interact = out / COVERAGE_SHOT, None
    if "stability-pairs" in page.figures:
        def interact(browser_page) -> Path:  # click "state", then shoot the figure
            browser_page.locator("#plot-stability-pairs .updatemenu-button").filter(
                has_text=re.compile(r"^state$")).click()
            browser_page.mouse.move(0, 0)  # away, so that plotly's mode bar hides again
            browser_page.wait_for_timeout(500)
            browser_page.locator("#fig-stability-pairs").screenshot(path=str(coverage))
            return coverage
    elif "coverage" in keys:
        sections["coverage"] = coverage
    with tempfile.TemporaryDirectory() as tmp:
        html = page.write(Path(tmp) / "dashboard.html")
        report = open_page(html, sections=sections, viewport=(WIDTH, 900), interact=interact)
    if report.errors or report.drawn != {p["id"] for p in report.plots}:
        print(f"the page did not render cleanly: {report.errors}", file=sys.stderr)
        return 1
    shots = [(path, f"section {key}") for key, path in sections.items()]
    if report.interaction is not None:
        shots.append((report.interaction, "the pairwise map coloured by state"))
    for path, what in shots:
        _shrink(path)
        print(f"{path} ({path.stat().st_size / 1e3:.0f} kB) <- {what}")
    print(f"page opened in {report.open_s:.2f} s, {len(report.plots)} figures drawn")
    return 0


if __name__ == "__main__":
    sys.exit(main())
