"""``chatter dashboard KIND INPUT --out FILE``: pages written, bad input is exit 2 and one line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytest.importorskip("plotly")

from studies.cli import main  # noqa: E402


def _reconcile(tmp_path):
    path = tmp_path / "reconcile.json"
    path.write_text(json.dumps({"verdict": "none", "effect": None,
                                "gap_before": {"rmse_hz": 1.0}, "gap_after": {"rmse_hz": 1.0}}))
    return path


def test_cli_writes_page(tmp_path, capsys):
    src = _reconcile(tmp_path)
    out = tmp_path / "out" / "r.html"
    assert main(["dashboard", "reconcile", str(src), "--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert str(out) in capsys.readouterr().out


def test_cli_default_out_next_to_input(tmp_path):
    src = _reconcile(tmp_path)
    assert main(["dashboard", "reconcile", str(src)]) == 0
    assert (tmp_path / "reconcile.html").is_file()


@pytest.mark.parametrize("argv, message", [
    (["dashboard", "sweep", "{tmp}"], "is not a study directory"),
    (["dashboard", "study", "{tmp}"], "is not a study directory"),
    (["dashboard", "sweep", "{tmp}/nope"], "no such file or folder"),
    (["dashboard", "sensitivity", "{tmp}"], "no sensitivity"),
    (["dashboard", "reconcile", "{tmp}/bad.json"], "not valid JSON"),
    (["dashboard", "sweep", "{tmp}", "--trials", "x.csv"], "--trials"),
    (["dashboard", "bogus", "{tmp}"], "invalid choice"),
])
def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, message):
    (tmp_path / "bad.json").write_text("{not json")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    with_exit = None
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse usage errors
        with_exit = exc.code
        code = with_exit
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_cli_subprocess_not_a_study(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "studies", "dashboard", "sweep", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "not a study directory" in proc.stderr


def test_cli_study_with_parts_missing_is_a_page_saying_so(tmp_path, capsys):
    """Only the sweep exists: exit 0, and every other part is an absent section with a
    sentence naming what is missing."""
    from test_dashboards_pages import toy, toy_space

    import doe

    study = tmp_path / "study"
    space = toy_space()
    doe.run_sweep(space, doe.design_lhs(space, 12, seed=0), toy, study, backend="serial",
                  jobs=1, progress=False, evaluator="tests:toy")
    out = tmp_path / "page.html"
    assert main(["dashboard", "study", str(study), "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    text = out.read_text(encoding="utf-8")
    absent = text.count('class="absent"')
    for sentence in ("No surrogate of instability_index", "No sensitivity report",
                     "No design-proposal report", "No reconciliation report",
                     "No stored complex-mode results (cea/*.json)"):
        assert sentence in text
    assert absent >= 7  # surrogate, sensitivity, proposals, reconcile, 3 per-mode sections
