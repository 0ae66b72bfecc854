"""``chatter predict``: surrogate predictions at the points of a CSV file.

Reads the model written by ``chatter fit`` and a CSV with one column per free parameter;
writes (stdout, or ``--out`` atomically) the points with ``<target>_mean``, ``_std``,
``_lower_95``, ``_upper_95`` and, for a signed target, ``p_unstable``.
"""

from __future__ import annotations

import argparse

NAME = "predict"
HELP = "predict a study output with its fitted surrogate at the points of a CSV file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", metavar="DIR", help="study directory with a fitted surrogate")
    parser.add_argument("points", metavar="POINTS.csv", help="one column per free parameter")
    parser.add_argument("--target", default="instability_index",
                        help="which fitted surrogate (default instability_index)")
    parser.add_argument("--out", default=None, metavar="FILE.csv",
                        help="write here instead of stdout")


def run(args: argparse.Namespace) -> int:
    import sys

    import pandas as pd

    from chatter import StudyError
    from chatter.atomic import atomic_write_text
    from surrogate.study import load_surrogate, model_path

    surrogate = load_surrogate(model_path(args.study, args.target))
    try:
        points = pd.read_csv(args.points)
    except (OSError, ValueError) as exc:
        raise StudyError(f"{args.points}: cannot read the points CSV ({exc})") from None
    text = surrogate.predict(points).to_csv(index=False)
    if args.out:
        atomic_write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0
