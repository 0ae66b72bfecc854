"""Fault injection: bad inputs for every command, random SIGKILLs of sweep, fit, propose and
reconcile, each followed by a rerun.

Run as a script from the repository root (not collected by pytest)::

    python benchmarks/bench_faults.py                       # 5 kills per command
    python benchmarks/bench_faults.py --kills 5 --seed 0 --json docs/data/bench_faults.json

1. **Bad inputs**: every ``chatter`` command is run as a subprocess on a prepared scratch
   folder (studies swept with the analytic evaluators, a fitted surrogate, measurements)
   with one bad input each: out-of-range numbers, missing or damaged files, names that are
   paths, read-only studies, a missing scheduler... A case passes when the exit status is
   2, stderr is exactly one line starting with ``chatter`` and holding no traceback, and
   nothing in the scratch folder was written, changed or removed (every file's size and
   modification time, every folder's listing).
2. **SIGKILLs**: each command is run once uninterrupted (the reference, timed), then
   ``--kills`` times SIGKILLed (the command's own process only, as a crash would) at a
   moment drawn uniformly over the reference's wall time (seeded), then run again to the
   end. A kill passes when the rerun completes and: *sweep* - exactly the reference's
   rows, each point once; *fit* - the reference's validation and a model that predicts;
   *propose* - every trial completed before the kill kept unchanged, none RUNNING, the
   trial budget met exactly, each verification point once; *reconcile* (``fem:emulator``
   on a 2 x 2 grid, the FE model at coarse fidelity) - the reference's report and FE
   record cache, each record once. Also counted: processes of the killed run still alive
   3 s after the kill, and temporary files left after the rerun.

Prints the table of counts (and writes everything to ``--json PATH``). Wall times depend on
the machine; the counts do not.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHATTER = [sys.executable, "-m", "studies"]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
       "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

ISHIGAMI = """
[study]
evaluator = "doe.analytic:ishigami"
[parameters.x1]
bounds = [-3.0, 3.0]
[parameters.x2]
bounds = [-3.0, 3.0]
[parameters.x3]
bounds = [-3.0, 3.0]
"""
PAUSE = """
[study]
evaluator = "doe.analytic:pause"
[parameters.x1]
bounds = [0.0, 1.0]
[parameters.x2]
bounds = [0.0, 1.0]
[fixed]
delay_s = 0.15
"""
TOY = """
[study]
evaluator = "studies.proposals.toy:evaluate"
[parameters.neck_width_mm]
bounds = [0.5, 2.0]
[parameters.neck_height_mm]
bounds = [0.5, 1.5]
[parameters.friction_coefficient]
bounds = [0.2, 1.2]
[fixed]
shoulder_edge_mm = 0.0
arm_force_n = 10.0
glass = "dry"
speed_rad_s = 1.8
"""
MEASURED = ("design,glass,speed_rad_s,arm_force_n,kind,value_hz\n"
            "baseline,wet,1.8,10,chatter_peak,11.5\n"
            "baseline,dry,1.8,10,no_chatter,\n")
MEASURED_FE = ("design,glass,speed_rad_s,arm_force_n,kind,value_hz\n"
               "baseline,wet,1.8,10,chatter_peak,11.5\n"
               "baseline,wet,1.8,10,chatter_peak,11.7\n"
               "baseline,dry,1.8,10,no_chatter,\n")


def chatter(args, cwd: Path, *, timeout: float = 600, preexec=None
            ) -> subprocess.CompletedProcess:
    return subprocess.run([*CHATTER, *map(str, args)], cwd=cwd, env=ENV, capture_output=True,
                          text=True, timeout=timeout, preexec_fn=preexec)


def must(r: subprocess.CompletedProcess, what: str) -> subprocess.CompletedProcess:
    if r.returncode not in (0, 1):
        raise SystemExit(f"setup step failed ({what}): {r.stderr[-2000:]}")
    return r


def _drop_dac() -> None:
    """preexec_fn: a root process gives up ignoring file permissions (read-only = read-only)."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
        if libc.prctl(24, cap, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl")


READ_ONLY = _drop_dac if os.geteuid() == 0 else None


# -- the scratch folder --------------------------------------------------------------------
def prepare(root: Path) -> None:
    (root / "ishigami.toml").write_text(ISHIGAMI)
    (root / "toy.toml").write_text(TOY)
    (root / "m.csv").write_text(MEASURED)
    (root / "afile.txt").write_text("not a folder\n")
    (root / "adir").mkdir()
    (root / "adir" / "keep.txt").write_text("mine\n")
    must(chatter(["sweep", "ishigami.toml", "--n", 40, "--out", "ish", "--backend", "serial",
                  "--no-progress"], root), "sweep ish")
    must(chatter(["fit", "ish", "--target", "y", "--restarts", 1], root), "fit ish")
    must(chatter(["sweep", "toy.toml", "--n", 30, "--out", "toy", "--backend", "serial",
                  "--no-progress"], root), "sweep toy")
    (root / "p.csv").write_text("x1,x2,x3\n0,0,0\n")
    (root / "pbad.csv").write_text("x1,zz\n0,0\n")
    for name, damage in (("bad-design", "design.parquet"), ("bad-manifest", "manifest.json")):
        shutil.copytree(root / "ish", root / name)
        (root / name / damage).write_bytes(b"PAR1 damaged")
    shutil.copytree(root / "ish", root / "nomodel")
    shutil.rmtree(root / "nomodel" / "surrogates")
    shutil.copytree(root / "ish", root / "badmodel")
    for f in (root / "badmodel" / "surrogates").glob("y.*"):
        if not f.name.endswith(".json"):
            f.write_bytes(b"not a model")
    shutil.copytree(root / "ish", root / "ro")
    for p in [root / "ro", *(root / "ro").rglob("*")]:
        p.chmod(0o555 if p.is_dir() else 0o444)


def snapshot(root: Path) -> dict[str, tuple]:
    out: dict[str, tuple] = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(root))] = ("dir",) if p.is_dir() else (st.st_size, st.st_mtime_ns)
    return out


# -- bad inputs ------------------------------------------------------------------------------
def bad_inputs() -> list[tuple[str, list, object]]:
    """(command, arguments, preexec) of one bad input each."""
    ro = READ_ONLY
    cases: list[tuple[str, list, object]] = []

    def add(command: str, *args, preexec=None) -> None:
        cases.append((command, [command, *args], preexec))

    # sweep
    add("sweep", "missing.toml", "--n", 8, "--out", "new")
    add("sweep", "afile.txt", "--n", 8, "--out", "new")  # not TOML
    add("sweep", "ishigami.toml", "--n", 0, "--out", "new")
    add("sweep", "ishigami.toml", "--n", 1000000000000, "--out", "new")
    add("sweep", "ishigami.toml", "--n", 8, "--seed", -1, "--out", "new")
    add("sweep", "ishigami.toml", "--n", 8, "--jobs", 0, "--out", "new")
    add("sweep", "ishigami.toml", "--n", 8, "--timeout-s", -1, "--out", "new")
    add("sweep", "ishigami.toml", "--n", 8, "--retries", -1, "--out", "new")
    add("sweep", "ishigami.toml", "--n", 8, "--chunk-size", 0, "--out", "new")
    add("sweep", "ishigami.toml", "--n", 20, "--design", "sobol", "--out", "new")
    add("sweep", "ishigami.toml", "--n", 8, "--evaluator", "no_such_module:f", "--out", "new")
    add("sweep", "ishigami.toml", "--n", 8, "--out", "afile.txt")
    add("sweep", "ishigami.toml", "--n", 8, "--out", "adir")
    add("sweep", "ishigami.toml", "--n", 40, "--out", "ish")  # exists, no --resume
    add("sweep", "ishigami.toml", "--n", 40, "--seed", 9, "--out", "ish", "--resume")
    add("sweep", "ishigami.toml", "--n", 8, "--out", "new", "--scheduler", "missing.json")
    add("sweep", "ishigami.toml", "--n", 8, "--out", "new", "--backend", "loky",
        "--scheduler", "tcp://127.0.0.1:1")
    add("sweep", "ishigami.toml", "--n", 40, "--out", "ro", "--resume", preexec=ro)
    # status
    add("status", "missing-study")
    add("status", "adir")
    add("status", "bad-design")
    add("status", "bad-manifest")
    # fit
    add("fit", "missing-study")
    add("fit", "ish", "--target", "nope")
    add("fit", "ish", "--target", "x1")
    add("fit", "ish", "--target", "../../x")
    add("fit", "ish", "--target", "y", "--threshold", "nan")
    add("fit", "ish", "--target", "y", "--restarts", -1)
    add("fit", "bad-design", "--target", "y")
    add("fit", "ro", "--target", "y", preexec=ro)
    # predict
    add("predict", "nomodel", "p.csv", "--target", "y")
    add("predict", "ish", "missing.csv", "--target", "y")
    add("predict", "ish", "pbad.csv", "--target", "y")
    add("predict", "badmodel", "p.csv", "--target", "y")
    # propose
    add("propose", "toy", "--trials", 0)
    add("propose", "toy", "--top", 0)
    add("propose", "toy", "--levels", 1)
    add("propose", "toy", "--keep", "nonsense")
    add("propose", "toy", "--target", "../x")
    add("propose", "toy", "--design", "no_such_parameter")
    add("propose", "toy", "--storage", "postgresql+psycopg2://nobody@127.0.0.1:1/none")
    add("propose", "toy", "--jobs", 0)
    add("propose", "missing-study")
    # sensitivity
    add("sensitivity", "ish", "--method", "nope")
    add("sensitivity", "ish", "--method", "sobol", "--n", 20, "--target", "y")
    add("sensitivity", "ish", "--n", 1, "--target", "y")
    add("sensitivity", "ish", "--target", "../x")
    add("sensitivity", "ish", "--target", "y", "--resamples", 0)
    add("sensitivity", "ish", "--method", "morris", "--target", "y", "--scheduler",
        "missing.json")
    # refine
    add("refine", "ish", "--budget", -1, "--target", "y")
    add("refine", "ish", "--budget", 2, "--target", "y", "--threshold", "nan")
    add("refine", "ish", "--budget", 2, "--target", "y", "--jobs", 0)
    add("refine", "missing-study", "--budget", 2)
    # reconcile
    add("reconcile", "missing.csv", "--model", "toy")
    add("reconcile", "afile.txt", "--model", "toy")
    add("reconcile", "speed.csv", "--model", "toy")
    add("reconcile", "force.csv", "--model", "toy")
    add("reconcile", "m.csv", "--model", "toy", "--effects", "nonsense")
    add("reconcile", "m.csv", "--model", "bogus")
    add("reconcile", "m.csv", "--model", "fem:emulator", "--grid-friction", 1)
    add("reconcile", "m.csv", "--model", "toy", "--out", "afile.txt")
    add("reconcile", "m.csv", "--model", "toy", "--scheduler", "tcp://127.0.0.1:1")
    # synthesize
    add("synthesize", "--conditions", "default", "--out", "adir")
    add("synthesize", "--conditions", "missing.csv", "--out", "s.csv")
    add("synthesize", "--conditions", "default", "--strength", 0.5, "--out", "s.csv")
    add("synthesize", "--conditions", "default", "--effect", "stribeck", "--strength", 9,
        "--out", "s.csv")
    # one design
    add("analyze", "--friction-coefficient", 5)
    add("analyze", "--arm-force-n", 7000)
    add("analyze", "--speed-rad-s", 1000)
    add("analyze", "--design", "NOPE")
    add("analyze", "--neck-width-mm", "abc")
    add("modes", "--fidelity", "nope")
    add("modes", "--design", "NOPE")
    add("validate", "--fidelity", "nope")
    # dashboards and the demo
    add("dashboard", "nope", "ish")
    add("dashboard", "study", "missing-study")
    add("dashboard", "study", "ish", "--trials", "p.csv")
    add("dashboard", "sweep", "bad-design", "--out", "d.html")
    add("demo", "--n", 0, "--out", "demo-new")
    add("demo", "--out", "afile.txt")
    return cases


def run_bad_inputs(root: Path) -> list[dict]:
    row = "design,glass,speed_rad_s,arm_force_n,kind,value_hz\nbaseline,wet,{},{},chatter_peak,11\n"
    (root / "speed.csv").write_text(row.format(1000, 10))
    (root / "force.csv").write_text(row.format(1.8, 7000))
    out = []
    for command, args, preexec in bad_inputs():
        before = snapshot(root)
        t0 = time.perf_counter()
        r = chatter(args, root, timeout=300, preexec=preexec)
        lines = r.stderr.splitlines()
        after = snapshot(root)
        changed = sorted(set(before.items()) ^ set(after.items()))
        case = {
            "command": command, "args": [str(a) for a in args[1:]], "exit": r.returncode,
            "stderr": r.stderr.strip(), "one_line": len(lines) == 1 and lines[0].startswith(
                "chatter") and "Traceback" not in r.stderr,
            "nothing_written": not changed, "changed": [c[0] for c in changed][:5],
            "wall_s": round(time.perf_counter() - t0, 2),
        }
        case["passed"] = case["exit"] == 2 and case["one_line"] and case["nothing_written"]
        out.append(case)
        mark = "ok  " if case["passed"] else "FAIL"
        print(f"{mark} {' '.join(map(str, args))}: exit {r.returncode}: {r.stderr.strip()[:150]}",
              flush=True)
        for c in changed:  # undo, so one failure does not spoil the next case
            path = root / c[0]
            if c[0] not in before and path.exists():
                shutil.rmtree(path) if path.is_dir() else path.unlink()
    return out


# -- SIGKILLs --------------------------------------------------------------------------------
def _family(pid: int) -> set[int]:
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parents[int(stat.parent.name)] = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
    out, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parents.items() if p in frontier} - out
        out |= frontier
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] == "Z")


def kill_at(args, cwd: Path, at_s: float) -> dict:
    """Start ``chatter ARGS``, SIGKILL its own process after ``at_s`` (if still running)."""
    proc = subprocess.Popen([*CHATTER, *map(str, args)], cwd=cwd, env=ENV,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + at_s
    family: set[int] = set()
    while time.monotonic() < deadline and proc.poll() is None:
        family |= _family(proc.pid)
        time.sleep(0.05)
    killed = proc.poll() is None
    if killed:
        family |= _family(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    time.sleep(3.0)
    orphans = sorted(p for p in family if _alive(p))
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # clean up whatever is left of our session
    except ProcessLookupError:
        pass
    for p in orphans:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return {"at_s": round(at_s, 2), "killed": killed, "orphans": len(orphans)}


def temps(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*.tmp"))


def _results(study: Path):
    import doe

    res = doe.open_study(study).results()
    return res.drop(columns=[c for c in ("elapsed_s",) if c in res.columns])


def kills_sweep(root: Path, n_kills: int, rng: random.Random) -> list[dict]:
    (root / "pause.toml").write_text(PAUSE)
    args = ["sweep", "pause.toml", "--n", 60, "--jobs", 2, "--chunk-size", 2, "--no-progress"]
    t0 = time.perf_counter()
    must(chatter([*args, "--out", "sweep-ref"], root), "reference sweep")
    wall = time.perf_counter() - t0
    ref = _results(root / "sweep-ref")
    out = []
    for i in range(n_kills):
        name = f"sweep-{i}"
        k = kill_at([*args, "--out", name], root, rng.uniform(0.05, 0.95) * wall)
        r = chatter([*args, "--out", name, "--resume"], root)
        res = _results(root / name) if r.returncode == 0 else None
        k.update(command="sweep", rerun_exit=r.returncode, temps=temps(root / name))
        k["passed"] = bool(r.returncode == 0 and res is not None and res.equals(ref)
                           and res["point_id"].is_unique and not k["temps"])
        out.append(k)
    return out, wall


def kills_fit(root: Path, n_kills: int, rng: random.Random) -> list[dict]:
    args = ["fit", None, "--target", "y", "--restarts", 2, "--seed", 0]
    shutil.copytree(root / "ish", root / "fit-ref")
    t0 = time.perf_counter()
    must(chatter(["fit", "fit-ref", *args[2:]], root), "reference fit")
    wall = time.perf_counter() - t0
    ref = json.loads((root / "fit-ref" / "surrogates" / "y.validation.json").read_text())
    out = []
    for i in range(n_kills):
        name = f"fit-{i}"
        shutil.copytree(root / "ish", root / name)
        shutil.rmtree(root / name / "surrogates")
        k = kill_at(["fit", name, *args[2:]], root, rng.uniform(0.05, 0.95) * wall)
        r = chatter(["fit", name, *args[2:]], root)
        got = json.loads((root / name / "surrogates" / "y.validation.json").read_text()) \
            if r.returncode in (0, 1) else None
        p = chatter(["predict", name, "p.csv", "--target", "y"], root)
        same = got is not None and {k_: v for k_, v in got.items() if k_ != "context"} == {
            k_: v for k_, v in ref.items() if k_ != "context"}
        k.update(command="fit", rerun_exit=r.returncode, temps=temps(root / name))
        k["passed"] = bool(same and p.returncode == 0 and not k["temps"])
        out.append(k)
    return out, wall


def _trials(journal: Path) -> list:
    import optuna

    from studies.proposals._search import open_storage

    if not journal.exists():
        return []
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = open_storage(str(journal))
    if "proposals" not in optuna.get_all_study_names(storage):
        return []
    return optuna.load_study(study_name="proposals", storage=storage).trials


def kills_propose(root: Path, n_kills: int, rng: random.Random) -> list[dict]:
    import doe

    trials = 16
    args = ["--trials", trials, "--top", 2, "--backend", "serial", "--force", "--json"]
    shutil.copytree(root / "toy", root / "propose-ref")
    t0 = time.perf_counter()
    must(chatter(["propose", "propose-ref", *args], root), "reference propose")
    wall = time.perf_counter() - t0
    out = []
    for i in range(n_kills):
        name = f"propose-{i}"
        shutil.copytree(root / "toy", root / name)
        journal = root / name / "proposals" / "optuna.journal"
        k = kill_at(["propose", name, *args], root, rng.uniform(0.05, 0.95) * wall)
        done = {t.number: (t.params, t.value) for t in _trials(journal)
                if t.state.name == "COMPLETE"}
        r = chatter(["propose", name, *args], root)
        after = _trials(journal)
        complete = [t for t in after if t.state.name == "COMPLETE"]
        kept = all(n in {t.number: 0 for t in complete} and
                   next(t for t in complete if t.number == n).params == p for n, (p, _) in
                   done.items())
        # every verification point once (a sub-study of the killed run's own candidates
        # may stay unfinished: the rerun's search, reseeded, proposes others)
        subs_ok = all(doe.open_study(s).results()["point_id"].is_unique
                      for s in (root / name / "proposals").glob("verify-*"))
        k.update(command="propose", rerun_exit=r.returncode, n_complete_before=len(done),
                 n_complete=len(complete),
                 n_running=sum(t.state.name == "RUNNING" for t in after),
                 temps=temps(root / name))
        k["passed"] = bool(r.returncode == 0 and kept and len(complete) == trials
                           and k["n_running"] == 0 and subs_ok and not k["temps"]
                           and (root / name / "reports" / "proposals.json").exists())
        out.append(k)
    return out, wall


def _report(folder: Path) -> dict:
    report = json.loads((folder / "reconcile.json").read_text())
    report.pop("timings_s", None)  # wall times and cache hits differ; the rest must not
    return report


def kills_reconcile(root: Path, n_kills: int, rng: random.Random) -> list[dict]:
    (root / "mfe.csv").write_text(MEASURED_FE)
    args = ["reconcile", "mfe.csv", "--model", "fem:emulator", "--grid-friction", 3,
            "--grid-strength", 3, "--effects", "stribeck", "--jobs", 2]
    t0 = time.perf_counter()
    must(chatter([*args, "--out", "rec-ref"], root), "reference reconcile")
    wall = time.perf_counter() - t0
    ref = _report(root / "rec-ref")
    ref_cache = sorted(p.name for p in (root / "rec-ref" / "fe-cache").glob("*.json"))
    out = []
    for i in range(n_kills):
        name = f"rec-{i}"
        k = kill_at([*args, "--out", name], root, rng.uniform(0.05, 0.95) * wall)
        r = chatter([*args, "--out", name], root)
        cache = sorted(p.name for p in (root / name / "fe-cache").glob("*.json"))
        same = r.returncode == 0 and _report(root / name) == ref
        k.update(command="reconcile", rerun_exit=r.returncode, n_records=len(cache),
                 temps=temps(root / name))
        k["passed"] = bool(same and cache == ref_cache and not k["temps"])
        out.append(k)
    return out, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=5, help="SIGKILLs per command (5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill moments")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--only", choices=("bad", "kills"), default=None)
    parser.add_argument("--commands", default="sweep,fit,propose,reconcile",
                        help="the commands to kill (comma-separated)")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    result: dict = {"kills_per_command": args.kills, "seed": args.seed}
    with tempfile.TemporaryDirectory(prefix="chatter-faults-") as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        prepare(root)
        print(f"prepared {root} in {time.perf_counter() - t0:.0f} s", flush=True)
        try:
            if args.only in (None, "bad"):
                result["bad_inputs"] = run_bad_inputs(root)
            if args.only in (None, "kills"):
                result["kills"] = {}
                wanted = args.commands.split(",")
                for name, fn in (("sweep", kills_sweep), ("fit", kills_fit),
                                 ("propose", kills_propose), ("reconcile", kills_reconcile)):
                    if name not in wanted:
                        continue
                    rows, wall = fn(root, args.kills, rng)
                    result["kills"][name] = {"reference_wall_s": round(wall, 1), "runs": rows}
                    print(f"{name}: {sum(r['passed'] for r in rows)}/{len(rows)} kills passed "
                          f"(reference {wall:.1f} s)", flush=True)
                    if args.json:  # as it goes: a later failure keeps what is done
                        args.json.write_text(json.dumps(result, indent=1) + "\n")
        finally:
            for p in [root / "ro", *(root / "ro").rglob("*")]:
                if p.exists() and p.is_dir():
                    p.chmod(0o755)
    summary(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


def summary(result: dict) -> None:
    if "bad_inputs" in result:
        cases = result["bad_inputs"]
        by: dict[str, list] = {}
        for c in cases:
            by.setdefault(c["command"], []).append(c)
        print("\n| command | bad inputs | exit 2 | one line | nothing written |")
        print("| --- | --- | --- | --- | --- |")
        for command, rows in by.items():
            print(f"| {command} | {len(rows)} | {sum(r['exit'] == 2 for r in rows)} | "
                  f"{sum(r['one_line'] for r in rows)} | "
                  f"{sum(r['nothing_written'] for r in rows)} |")
        print(f"| **all** | {len(cases)} | {sum(r['exit'] == 2 for r in cases)} | "
              f"{sum(r['one_line'] for r in cases)} | "
              f"{sum(r['nothing_written'] for r in cases)} |")
    if "kills" in result:
        print("\n| command | reference wall s | SIGKILLs | killed mid-run | rerun complete, "
              "nothing lost or repeated | processes left 3 s after | temp files left |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for command, block in result["kills"].items():
            rows = block["runs"]
            print(f"| {command} | {block['reference_wall_s']} | {len(rows)} | "
                  f"{sum(r['killed'] for r in rows)} | {sum(r['passed'] for r in rows)} | "
                  f"{sum(r['orphans'] for r in rows)} | {sum(len(r['temps']) for r in rows)} |")


if __name__ == "__main__":
    main()
