"""``chatter simulate``: the time-domain run of one design (``fem.simulate``).

The same reduced wiper the CEA solves, its tip contact kept nonlinear, from steady sliding
plus a small documented perturbation: whether it chatters, at which frequency (the Welch
peak of the primary yoke's acceleration, as measured records are read), how loud, how fast
it grew, how much of the lip sticks or lifts off. ``--csv`` writes the accelerometer record
(``time_s`` and three axes, the measured-record schema of docs/reconcile.md), atomically.
Progress (steps, rate, ETA) goes to stderr unless ``--json``.
"""

from __future__ import annotations

import argparse
import sys

from studies.commands._fem_args import (
    add_design_arguments,
    add_operating_arguments,
    design_parameters,
    number,
    operating_parameters,
    print_json,
)

NAME = "simulate"
HELP = "time-domain run of a design: chatter or not, frequency, amplitude, record"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from fem.simulation import (
        DEFAULT_DURATION_S,
        DEFAULT_PERTURBATION_M_S,
        MAX_TIME_STEP_S,
        STEPS_PER_PERIOD,
    )

    add_design_arguments(parser)
    add_operating_arguments(parser)
    g = parser.add_argument_group("time integration")
    g.add_argument("--duration-s", type=number("duration_s"), default=DEFAULT_DURATION_S,
                   metavar="T", help=f"simulated time, 0.05 to 60 s (default "
                                     f"{DEFAULT_DURATION_S:g})")
    g.add_argument("--time-step-s", type=number("time_step_s"), default=None,
                   metavar="H", help=f"time step, 1e-6 to 2e-3 s (default: {STEPS_PER_PERIOD} "
                                     "steps per period of the highest unstable CEA root, at "
                                     f"most {MAX_TIME_STEP_S:g} s)")
    g.add_argument("--perturbation-m-s", type=number("perturbation_m_s"),
                   default=DEFAULT_PERTURBATION_M_S, metavar="V",
                   help="RMS initial sliding-velocity perturbation of the tips, m/s "
                        f"(default {DEFAULT_PERTURBATION_M_S:g})")
    g.add_argument("--seed", type=int, default=0, help="seed of the perturbation (default 0)")
    g.add_argument("--stop-at-onset", action="store_true",
                   help="end the run at the first stick or lift-off: the linear phase's growth "
                        "rate and frequency, no settled amplitude (a fast growth-rate check)")
    parser.add_argument("--csv", default=None, metavar="FILE",
                        help="write the primary yoke's acceleration record (time, 3 axes)")


def write_record_csv(path: str, result: dict) -> None:
    """The record as a CSV in the measured-record schema, with a commented provenance."""
    import numpy as np

    from chatter.atomic import atomic_write_text

    rec = result["record"]
    cols = ["time_s", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"]
    data = np.column_stack([rec[c] for c in cols])
    p = result["parameters"]
    s = result["settings"]
    head = [
        "# simulated accelerometer record (fem.simulate): the primary yoke's acceleration",
        "# about steady sliding, frame axes x along the blade, y the stroke, z the normal",
        f"# design: neck_width_mm={p['neck_width_mm']:g} neck_height_mm={p['neck_height_mm']:g} "
        f"shoulder_edge_mm={p['shoulder_edge_mm']:g}; glass={p['glass']} "
        f"speed_rad_s={p['speed_rad_s']:g} mu={p['friction_coefficient']:g} "
        f"arm_force_n={p['arm_force_n']:g} setting={p['setting']} fidelity={p['fidelity']}",
        f"# time step {s['time_step_s']:g} s, perturbation {s['perturbation_m_s']:g} m/s, "
        f"seed {s['seed']}",
        ",".join(cols),
    ]
    lines = [",".join(f"{x:.9g}" for x in row) for row in data]
    atomic_write_text(path, "\n".join(head + lines) + "\n")


def _progress(enabled: bool):
    if not enabled:
        return None
    from doe.progress import Progress

    state: dict = {}

    def update(done: int, total: int) -> None:
        bar = state.get("bar")
        if bar is None:
            bar = state["bar"] = Progress(total, label="simulate (time steps)",
                                          line_interval_s=10.0)
        bar.update("ok")
        if done == total:
            bar.close()

    def finish() -> None:  # a run that stopped early (at its onset, or failed)
        bar = state.get("bar")
        if bar is not None and bar.n < bar.total:
            bar.close()

    update.finish = finish  # type: ignore[attr-defined]
    return update


def run(args: argparse.Namespace) -> int:
    from fem.pipeline import split_parameters
    from fem.simulation import simulate

    p = {**design_parameters(args), **operating_parameters(args)}
    split_parameters(p)  # validate everything before any work
    progress = _progress(not args.json)
    res = simulate(p, duration_s=args.duration_s, time_step_s=args.time_step_s,
                   perturbation_m_s=args.perturbation_m_s, seed=args.seed,
                   progress=progress, stop_at_onset=args.stop_at_onset)
    if progress is not None:
        progress.finish()
    if args.csv:
        write_record_csv(args.csv, res)
    out = {k: v for k, v in res.items() if k != "record"}
    if args.csv:
        out["record_csv"] = args.csv
    if args.json:
        print_json(out)
        return 0
    dom = res["dominant_frequency_hz"]
    rate = res["growth_rate_1_s"]
    cea = res["cea_instability_index"]
    amp, stick, sep = (res[k] for k in ("amplitude_m_s2", "stick_fraction",
                                        "separation_fraction"))
    # None where nothing settled: a run stopped at its onset, or one that failed
    onset = (f" (stopped at the onset, {res['nonlinear_onset_s']:.3g} s)"
             if res.get("stopped_at_onset") else "")
    settled = (f"no settled amplitude{onset}" if amp is None else
               f"amplitude {amp:.3g} m/s^2 RMS ({res['amplitude_db']:+.1f} dB)")
    shares = ("" if stick is None else
              f", stick {100 * stick:.1f} %, separation {100 * sep:.1f} %")
    print(f"chatter {'yes' if res['chatter'] else 'no'}"
          f"{' (limit cycle)' if res['limit_cycle'] else ''}: dominant "
          f"{'none' if dom is None else f'{dom:.2f} Hz'}, {settled}, growth "
          f"{'n/a' if rate is None else f'{rate:+.3g} 1/s'} (CEA largest real part "
          f"{'n/a' if cea is None else f'{cea:+.3g} 1/s'}){shares}", file=sys.stdout)
    if res.get("failure"):
        print(f"the run stopped early: {res['failure']}", file=sys.stdout)
    if args.csv:
        print(f"record written to {args.csv}")
    return 0
