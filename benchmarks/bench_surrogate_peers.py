"""The platform's GP against scikit-learn, OpenTURNS and SMT on identical data and splits.

Data sets (inputs scaled to the unit cube for every library alike):

- Friedman #1 on its five active inputs, n = 64, 128, 256 LHS points (seed 0), RMSE on 2000
  independent LHS points (seed 99);
- the Sobol' G-function, a = (0, 1, 4.5, 9, 99), n = 256 and 512 (a kink at x1 = 1/2);
- Branin, n = 32 and 64;
- a five-parameter FE study (``--fe-study DIR``: ``chatter_index`` on the trusted points of a
  ``chatter sweep doe/examples/wiper.toml`` study), 5-fold CV for fold seeds 0, 1, 2: Q2 and
  coverage over the out-of-fold predictions, the same folds for every model.

Models: ``ours`` (:class:`surrogate.gp.GPSurrogate` as ``chatter fit`` builds it: kernel by
evidence, 5 restarts), on the FE study also ``ours (families)`` (one GP per root family,
:mod:`surrogate.families`); ``sklearn`` (GaussianProcessRegressor, Matern 5/2 ARD + white noise,
its default bounds, normalize_y, 5 restarts: what a new user writes); ``openturns`` kriging
with a constant trend and the Matern 5/2 or squared-exponential covariance (defaults
otherwise); ``smt`` KRG (squared exponential, constant trend) and KPLSK. The 95 % coverage is
that of mean +- 1.96 sd. Fit and predict times are single runs with BLAS on one thread for
every library; ``--timing`` adds the like-for-like fit time (our GP and scikit-learn's with
the *same* kernel, bounds and restarts, median of 5 interleaved runs) and the per-call
predict cost (one point, median of 200 calls).

Peers come from the optional extra: ``pip install -e ".[bench]"``. Run::

    python benchmarks/bench_surrogate_peers.py --analytic --timing \
        --json docs/data/bench_surrogate_peers.json
    python benchmarks/bench_surrogate_peers.py --fe-study STUDY \
        --json docs/data/bench_surrogate_peers_fe.json

(the FE part moves with the FE model: re-run it after a physics change).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.stats import qmc
from threadpoolctl import threadpool_limits

from surrogate import test_functions as tf
from surrogate.gp import GPSurrogate, build_kernel

G_A = np.array([0.0, 1.0, 4.5, 9.0, 99.0])
Z95 = 1.959963984540054


def g_function(x: np.ndarray) -> np.ndarray:
    """Sobol's G-function with a = (0, 1, 4.5, 9, 99) on [0, 1]^5."""
    return np.prod((np.abs(4.0 * x - 2.0) + G_A) / (1.0 + G_A), axis=1)


def _branin_unit(u: np.ndarray) -> np.ndarray:
    b = np.array(tf.BRANIN_BOUNDS)
    return tf.branin(b[:, 0] + u * (b[:, 1] - b[:, 0]))


ANALYTIC = {
    "friedman1": (tf.friedman5, 5, (64, 128, 256)),
    "g_function": (g_function, 5, (256, 512)),
    "branin": (_branin_unit, 2, (32, 64)),
}


# ----------------------------------------------------------------------------- models
class Ours:
    name = "ours"

    def __init__(self, d, seed=0, **kw):
        self.m = GPSurrogate(bounds=[(0.0, 1.0)] * d, n_restarts_optimizer=5,
                             random_state=seed, **kw)

    def fit(self, X, y):
        self.m.fit(X, y)
        self.info = {"kernel": f"{self.m.kernel_family_}+{self.m.trend_}",
                     "bound_hits": [f"{h['hyperparameter']}:{h['feature']}:{h['bound']}"
                                    for h in self.m.bound_hits() if h["severity"] != "info"]}
        return self

    def predict(self, X):
        return self.m.predict(X, return_std=True)


class OursFamilies:
    name = "ours (families)"

    def __init__(self, d, seed=0):
        from surrogate.families import FamilyMaxSurrogate

        self.m = FamilyMaxSurrogate(bounds=[(0.0, 1.0)] * d, n_restarts_optimizer=5,
                                    random_state=seed)

    def fit(self, X, Y):
        self.m.fit(X, Y)
        self.info = {"kernels": [f"{c.kernel_family_}+{c.trend_}" for c in self.m.components_]}
        return self

    def predict(self, X):
        return self.m.predict(X, return_std=True)


class Sklearn:
    name = "sklearn"

    def __init__(self, d, seed=0, kernel=None):
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        if kernel is None:
            kernel = ConstantKernel(1.0) * Matern(np.ones(d), nu=2.5) + WhiteKernel(1e-5)
        self.m = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=5,
                                          random_state=seed)

    def fit(self, X, y):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.m.fit(X, y)
        self.info = {"kernel": str(self.m.kernel_)}
        return self

    def predict(self, X):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return self.m.predict(X, return_std=True)


class OpenTURNS:
    def __init__(self, d, seed=0, covariance="matern52"):
        self.d, self.cov = d, covariance
        self.name = f"openturns ({covariance})"

    def fit(self, X, y):
        import openturns as ot

        d = self.d
        cov = (ot.MaternModel([1.0] * d, [1.0], 2.5) if self.cov == "matern52"
               else ot.SquaredExponential([1.0] * d, [1.0]))
        basis = ot.ConstantBasisFactory(d).build()
        fitter = ot.GaussianProcessFitter(ot.Sample(X), ot.Sample(y[:, None]), cov, basis)
        fitter.run()
        reg = ot.GaussianProcessRegression(fitter.getResult())
        reg.run()
        self.result = reg.getResult()
        self.meta = self.result.getMetaModel()
        self.post = ot.GaussianProcessConditionalCovariance(self.result)
        self.info = {"kernel": str(self.result.getCovarianceModel().getScale())}
        return self

    def predict(self, X):
        import openturns as ot

        s = ot.Sample(X)
        mean = np.asarray(self.meta(s)).reshape(-1)
        var = np.asarray(self.post.getConditionalMarginalVariance(s)).reshape(-1)
        return mean, np.sqrt(np.maximum(var, 0.0))


class SMT:
    def __init__(self, d, seed=0, kind="KRG"):
        self.d, self.kind = d, kind
        self.name = f"smt ({kind})"

    def fit(self, X, y):
        from smt.surrogate_models import KPLSK, KRG

        cls = KRG if self.kind == "KRG" else KPLSK
        kw = {"theta0": [1e-2] * (self.d if cls is KRG else 1), "print_global": False}
        self.m = cls(**kw)
        self.m.set_training_values(X, y)
        self.m.train()
        self.info = {}
        return self

    def predict(self, X):
        mean = np.asarray(self.m.predict_values(X)).reshape(-1)
        var = np.asarray(self.m.predict_variances(X)).reshape(-1)
        return mean, np.sqrt(np.maximum(var, 0.0))


def peers(d: int, seed: int = 0) -> list:
    out = [Ours(d, seed), Sklearn(d, seed)]
    try:
        import openturns  # noqa: F401

        out += [OpenTURNS(d, seed, "matern52"), OpenTURNS(d, seed, "sqexp")]
    except ImportError:
        print("openturns missing: pip install -e '.[bench]'", file=sys.stderr)
    try:
        import smt  # noqa: F401

        out += [SMT(d, seed, "KRG"), SMT(d, seed, "KPLSK")]
    except ImportError:
        print("smt missing: pip install -e '.[bench]'", file=sys.stderr)
    return out


def _scores(y, mean, sd) -> dict:
    y, mean, sd = (np.asarray(a, float) for a in (y, mean, sd))
    sst = float(np.sum((y - y.mean()) ** 2))
    return {"rmse": float(np.sqrt(np.mean((y - mean) ** 2))),
            "q2": 1.0 - float(np.sum((y - mean) ** 2)) / sst,
            "coverage_95": float(np.mean(np.abs(y - mean) <= Z95 * sd))}


def run_analytic(seed: int = 0, only: tuple[str, ...] = ()) -> list[dict]:
    rows = []
    for name, (f, d, sizes) in ANALYTIC.items():
        Xt = qmc.LatinHypercube(d=d, seed=99).random(2000)
        yt = f(Xt)
        for n in sizes:
            X = qmc.LatinHypercube(d=d, seed=seed).random(n)
            y = f(X)
            for model in peers(d, seed):
                if only and not any(model.name.startswith(o) for o in only):
                    continue
                t0 = time.perf_counter()
                model.fit(X, y)
                fit_s = time.perf_counter() - t0
                t0 = time.perf_counter()
                mean, sd = model.predict(Xt)
                pred_s = time.perf_counter() - t0
                row = {"data": name, "n": n, "model": model.name, "fit_s": fit_s,
                       "predict_2000_s": pred_s, **_scores(yt, mean, sd), **model.info}
                rows.append(row)
                print(json.dumps(row), flush=True)
    return rows


def run_fe(study: str, target: str = "chatter_index", fold_seeds=(0, 1, 2),
           only: tuple[str, ...] = ()) -> list[dict]:
    """5-fold CV of every model on the trusted points of an FE study (same folds for all)."""
    from sklearn.model_selection import KFold

    import doe
    from surrogate.encoding import InputEncoder
    from surrogate.families import family_targets
    from surrogate.study import training_data

    st = doe.open_study(study)
    enc = InputEncoder.from_space(st.space)
    res = st.results()
    data = training_data(res, enc, target)
    fam = family_targets(res, enc, target)
    Z, y = data.Z, data.y
    d = Z.shape[1]
    rows = []
    print(f"{study}: {data.n_rows} rows, {data.n_untrusted} untrusted, {len(y)} fitted",
          flush=True)
    models = [*peers(d), OursFamilies(d)]
    # our kernel families are chosen once on all points and kept in the folds (the folds
    # re-fit every hyperparameter), as surrogate.validation does; the peers have one kernel
    full = GPSurrogate(bounds=[(0.0, 1.0)] * d, n_restarts_optimizer=0).fit(Z, y)
    models[0].m.set_params(kernel_family=full.kernel_family_, trend=full.trend_)
    from surrogate.families import FamilyMaxSurrogate

    fam_full = FamilyMaxSurrogate(bounds=[(0.0, 1.0)] * d, n_restarts_optimizer=0).fit(Z, fam.Y)
    models[-1].m.set_params(component_kernels=[(c.kernel_family_, c.trend_)
                                               for c in fam_full.components_],
                            family_names=fam.names)
    for model in models:
        if only and not any(model.name.startswith(o) for o in only):
            continue
        for fold_seed in fold_seeds:
            mean, sd = np.empty(len(y)), np.empty(len(y))
            fit_s = 0.0
            for tr, te in KFold(5, shuffle=True, random_state=fold_seed).split(Z):
                target_tr = fam.Y[tr] if isinstance(model, OursFamilies) else y[tr]
                t0 = time.perf_counter()
                model.fit(Z[tr], target_tr)
                fit_s += time.perf_counter() - t0
                mean[te], sd[te] = model.predict(Z[te])
            row = {"data": f"fe:{target}", "n": len(y), "model": model.name,
                   "fold_seed": fold_seed, "fit_s": fit_s / 5, **_scores(y, mean, sd),
                   **model.info}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def run_timing(ns=(64, 128, 256), repeats: int = 5, restarts: int = 5) -> list[dict]:
    """Like-for-like fit time (same kernel, bounds, restarts) and per-call predict cost."""
    from sklearn.gaussian_process import GaussianProcessRegressor

    rows = []
    for n in ns:
        X = qmc.LatinHypercube(d=5, seed=0).random(n)
        y = tf.friedman5(X)
        ours_t, sk_t = [], []
        for _ in range(repeats):
            ours = GPSurrogate(bounds=[(0.0, 1.0)] * 5, kernel_family="matern52",
                               trend="constant", n_restarts_optimizer=restarts, random_state=0)
            t0 = time.perf_counter()
            ours.fit(X, y)
            ours_t.append(time.perf_counter() - t0)
            sk = GaussianProcessRegressor(build_kernel("matern52", "constant", 5), alpha=1e-10,
                                          normalize_y=True, n_restarts_optimizer=restarts,
                                          random_state=0)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sk.fit(X, y)
            sk_t.append(time.perf_counter() - t0)
        x1 = X[:1]
        calls = {"ours": [], "sklearn": []}
        for _ in range(200):
            t0 = time.perf_counter()
            ours.predict(x1, return_std=True)
            calls["ours"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            sk.predict(x1, return_std=True)
            calls["sklearn"].append(time.perf_counter() - t0)
        row = {"n": n, "ours_fit_s": statistics.median(ours_t),
               "sklearn_fit_s": statistics.median(sk_t),
               "fit_ratio": statistics.median(ours_t) / statistics.median(sk_t),
               "same_lml": bool(np.isclose(ours.log_marginal_likelihood_,
                                           sk.log_marginal_likelihood_value_)),
               "ours_predict_call_ms": 1e3 * statistics.median(calls["ours"]),
               "sklearn_predict_call_ms": 1e3 * statistics.median(calls["sklearn"])}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def markdown(rows: list[dict]) -> str:
    """The docs table: one line per data set and size, every model's figure side by side."""
    import pandas as pd

    df = pd.DataFrame(rows)
    key = "q2" if str(df["data"].iloc[0]).startswith("fe:") else "rmse"
    by = ["data", "n"]
    if "fold_seed" in df:
        df = df.groupby([*by, "model"], sort=False).agg(
            q2=("q2", "mean"), rmse=("rmse", "mean"), coverage_95=("coverage_95", "mean"),
            fit_s=("fit_s", "mean"), q2_all=("q2", lambda v: "/".join(f"{x:.3f}" for x in v)),
        ).reset_index()
    lines = []
    for (data, n), part in df.groupby(by, sort=False):
        best = part[key].max() if key == "q2" else part[key].min()
        for r in part.itertuples():
            val = getattr(r, key)
            rel = f"{val - best:+.3f}" if key == "q2" else f"{val / best:.2g}x"
            fig = getattr(r, "q2_all", None) or f"{val:.3g}"
            lines.append(f"| {data} | {n} | {r.model} | {fig} | {rel} | {r.coverage_95:.3f} "
                         f"| {r.fit_s:.2g} |")
    head = (f"| data | n | model | {key.upper()} | vs best | 95 % coverage | fit s |\n"
            "|---|---|---|---|---|---|---|")
    return head + "\n" + "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--analytic", action="store_true", help="Friedman, G-function, Branin")
    ap.add_argument("--timing", action="store_true", help="like-for-like fit and predict time")
    ap.add_argument("--fe-study", default=None, metavar="DIR", help="an FE study directory")
    ap.add_argument("--target", default="chatter_index")
    ap.add_argument("--fold-seeds", type=int, nargs="+", default=[0, 1, 2],
                    help="FE study: KFold shuffle seeds (default 0 1 2)")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the rows here")
    ap.add_argument("--only", nargs="*", default=(), metavar="MODEL",
                    help="run only the models whose names start so (e.g. ours sklearn)")
    ap.add_argument("--table", default=None, metavar="FILE.json",
                    help="print the markdown tables of a stored run and exit")
    a = ap.parse_args()
    if a.table:
        stored = json.loads(Path(a.table).read_text())
        for part in ("analytic", "fe"):
            if stored.get(part):
                print(markdown(stored[part]) + "\n")
        return
    out: dict = {}
    with threadpool_limits(limits=1, user_api="blas"):
        if a.analytic:
            out["analytic"] = run_analytic(only=tuple(a.only))
        if a.timing:
            out["timing"] = run_timing()
        if a.fe_study:
            out["fe"] = run_fe(a.fe_study, a.target, fold_seeds=tuple(a.fold_seeds),
                               only=tuple(a.only))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
