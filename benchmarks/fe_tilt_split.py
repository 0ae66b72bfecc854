"""Does one GP per holder-tilt end beat one GP of the chatter index? (issue 19, item A)

With a holder-tilt tolerance every FE point is the worse of two ends
(``chatter_index = max(chatter_index_tilt_minus, chatter_index_tilt_plus)``, fem.pipeline),
so the index kinks where the ends cross. This script measures the split that removes that
kink: one GP per end (kernel by evidence each), combined as the maximum of the two
posteriors (:class:`surrogate.families.FamilyMaxSurrogate`: independent GPs, the predictive
median of the maximum and its exact 2.5 / 97.5 % quantiles), gated by
:func:`surrogate.validation.validate` exactly as ``chatter fit`` gates one GP: the same
seed, the same independent 20 % hold-out and the same 5 folds (asserted).

Each end is clipped from below at the lowest combined index of the fit's training points
(``max(max(a, L), max(b, L)) = max(a, b)`` wherever ``max(a, b) >= L``, so the training
target is unchanged): on the wet study one -3 deg end without an unstable root has a band
maximum of -2.9e5 1/s (an overdamped root), which no smooth GP can carry and which never
decides the maximum.

Then, on the hold-out, *what limits it*: Q2 of the maximum when one end's GP is replaced
by the truth, and the share of the squared error at points whose -3 deg end is dominated by
a root above 60 Hz (the 74-80 Hz lever family against the 38-45 Hz one: model card 9b);
and a paired bootstrap of the hold-out Q2 (how much 62 points can tell).

    python benchmarks/fe_tilt_split.py STUDY [--families] [--json FILE]

``STUDY`` is a ``chatter sweep doe/examples/wiper.toml`` study (it needs the
``*_tilt_minus`` / ``*_tilt_plus`` columns); it is only read. ``--families`` adds the root
families (``chatter fit --families on``) on the same split. The figures depend on the FE
model: re-run after a physics change.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import doe
from surrogate.encoding import InputEncoder
from surrogate.families import FamilyMaxSurrogate, family_targets, max_quantile
from surrogate.gp import GPSurrogate
from surrogate.study import training_data
from surrogate.validation import q2_score, validate

TARGET = "chatter_index"
ENDS = (f"{TARGET}_tilt_minus", f"{TARGET}_tilt_plus")
ROOT_COLUMN = "dominant_frequency_hz_tilt_minus"
HIGH_ROOT_HZ = 60.0


class TiltMaxSurrogate(FamilyMaxSurrogate):
    """The maximum of one GP per tilt end, each end clipped at the training points' lowest
    maximum (module docstring); everything else is :class:`FamilyMaxSurrogate`'s."""

    def fit(self, X, Y):
        Y = np.asarray(Y, dtype=float)
        return super().fit(X, np.maximum(Y, np.nanmin(self.combine(Y))))


def _summary(report) -> dict:
    return {k: getattr(report, k) for k in ("n_train", "n_holdout", "q2_holdout", "q2_cv",
                                            "q2_loo", "coverage_95", "coverage_95_holdout")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study")
    ap.add_argument("--families", action="store_true", help="also the root families")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, metavar="FILE")
    a = ap.parse_args()
    st = doe.open_study(a.study)
    enc = InputEncoder.from_space(st.space)
    res = st.results()
    missing = [c for c in (*ENDS, ROOT_COLUMN) if c not in res.columns]
    if missing:
        sys.exit(f"{a.study}: no {', '.join(missing)} columns (a study without a holder-tilt "
                 "tolerance has one end)")
    data = training_data(res, enc, TARGET, extra_columns=[*ENDS, ROOT_COLUMN])
    Z, y, E = data.Z, data.y, data.extra
    ends = E[:, :2]
    if not np.allclose(ends.max(axis=1), y):
        sys.exit(f"{TARGET} is not the maximum of {ENDS} on this study")
    kw = {"bounds": [(0.0, 1.0)] * enc.n_features, "n_restarts_optimizer": 5,
          "random_state": a.seed}
    print(f"{a.study}: {data.n_rows} rows, {data.n_untrusted} untrusted, {len(y)} fitted",
          file=sys.stderr, flush=True)
    out: dict = {"study": str(a.study), "n_used": len(y), "seed": a.seed}
    reports = {}
    with threadpool_limits(limits=1, user_api="blas"):
        runs = [("one GP", GPSurrogate(**kw), y),
                ("tilt ends", TiltMaxSurrogate(**kw, family_names=["minus", "plus"]), ends)]
        if a.families:
            fam = family_targets(res, enc, TARGET)
            runs.append(("root families", FamilyMaxSurrogate(**kw, family_names=fam.names),
                         fam.Y))
        for name, est, target in runs:
            t0 = time.perf_counter()
            rep = validate(est, Z, target, random_state=a.seed, threshold=None,
                           feature_names=enc.feature_names)
            reports[name] = rep
            out[name] = {**_summary(rep), "fit_s": time.perf_counter() - t0,
                         "kernels": [f"{c['kernel_family']}+{c['trend']}"
                                     for c in rep.kernel_selection if c.get("chosen")]}
            print(name, json.dumps(out[name]), file=sys.stderr, flush=True)
        ho = np.asarray(reports["one GP"].holdout_indices)
        for name, rep in reports.items():
            assert rep.holdout_indices == reports["one GP"].holdout_indices, name
            assert rep.cv_indices == reports["one GP"].cv_indices, name
        # what limits the split: its design-part fit with one end replaced by the truth
        design = np.asarray(reports["one GP"].cv_indices)
        split = TiltMaxSurrogate(**kw).fit(Z[design], ends[design])
        one = GPSurrogate(**kw).fit(Z[design], y[design])
        floor = float(np.min(y[design]))
        mu, sd = map(np.column_stack, zip(*(c.predict(Z[ho], return_std=True)
                                            for c in split.components_), strict=True))
        truth = np.maximum(ends[ho], floor)
        y_ho = y[ho]
        err_split = (y_ho - max_quantile(mu, sd, 0.5)) ** 2
        err_one = (y_ho - one.predict(Z[ho])) ** 2
        high = E[ho, 2] > HIGH_ROOT_HZ
        # the hold-out Q2 is itself uncertain on a few dozen points: paired bootstrap
        rng = np.random.default_rng(a.seed)
        pred_one, pred_split = one.predict(Z[ho]), max_quantile(mu, sd, 0.5)
        boot = np.array([(q2_score(y_ho[i], pred_one[i]),
                          q2_score(y_ho[i], pred_split[i]) - q2_score(y_ho[i], pred_one[i]))
                         for i in rng.integers(0, len(ho), (2000, len(ho)))])
        out["holdout_analysis"] = {
            "q2_one_gp": q2_score(y_ho, one.predict(Z[ho])),
            "q2_split": q2_score(y_ho, max_quantile(mu, sd, 0.5)),
            "q2_minus_end_gp_alone": q2_score(truth[:, 0], mu[:, 0]),
            "q2_plus_end_gp_alone": q2_score(truth[:, 1], mu[:, 1]),
            "q2_split_minus_end_exact": q2_score(y_ho, np.maximum(truth[:, 0], mu[:, 1])),
            "q2_split_plus_end_exact": q2_score(y_ho, np.maximum(mu[:, 0], truth[:, 1])),
            "q2_one_gp_bootstrap_95": np.percentile(boot[:, 0], [2.5, 97.5]).tolist(),
            "q2_split_minus_one_gp_bootstrap_95": np.percentile(boot[:, 1],
                                                                [2.5, 97.5]).tolist(),
            "n_minus_root_above_60hz": int(high.sum()),
            "sse_share_minus_root_above_60hz": {"one GP": float(err_one[high].sum()
                                                                / err_one.sum()),
                                                "tilt ends": float(err_split[high].sum()
                                                                   / err_split.sum())},
            "noise_fraction": {"minus": split.components_[0].hyperparameters()[
                "noise_fraction"], "plus": split.components_[1].hyperparameters()[
                "noise_fraction"]},
        }
    print(json.dumps(out, indent=1, default=float))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
