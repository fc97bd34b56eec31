"""Benchmark: issue 20's GPU fit target, n up to 100,000 samples, D=30, d=6, 40 RBFs, 8 restarts,
float32, on the synthetic sum-of-sines manifold of `benchmarks.run`.  Per n: graph seconds and edge
count, the fit's first call (compiles) and second call, its iterations and residual, whether theta
is finite, and the device's peak memory where the backend reports it.  The JSON is rewritten after
each stage (graph, first call, second call), so a run cut off by a time limit keeps what it measured.

    python -m benchmarks.bench_fit_gpu [--ns 10000,100000] --out results/fit_gpu_<card>.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ns", default="10000,100000")
    ap.add_argument("--out", required=True)
    ap.add_argument("--graph-only", action="store_true", help="time the graph (and --check-n) only")
    ap.add_argument("--check-n", type=int, default=0,
                    help="also build the graph at this n with the k-d tree and check it is the same")
    ap.add_argument("--inits", default="projected,chart",
                    help="FitOptions.init values, each optionally INIT:MIN_FRAME_CONDITION:CHUNK:LAYOUT (e.g. "
                         "projected:0, the fit without the vortex rule; projected::65536, edge chunks of 65536; "
                         "projected:::restart, the alternation's restart-major layout): "
                         "the first is timed cold and warm, the others warm")
    ap.add_argument("--skip-chart", action="store_true", help="do not time the chart's Isomap apart")
    a = ap.parse_args(argv)
    import skillgeo as sg
    from skillgeo.manifold.chart import isomap_chart
    from benchmarks.bench_core import CompileMeter
    from benchmarks.run import sines_manifold

    dev = jax.devices()[0]
    from skillgeo.manifold.neighbors import resolve_method

    R = {"device": dev.device_kind, "platform": dev.platform, "jax": jax.__version__,
         "graph_method": resolve_method("auto"), "rows": []}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.check_n:
        X = sines_manifold(a.check_n, 30, 6)
        chk = {"n": a.check_n}
        for m in ("auto", "kdtree"):
            t = time.perf_counter()
            chk[m] = np.asarray(sg.neighborhood_graph(X, method=m))
            chk[m + "_s"] = time.perf_counter() - t
        chk["n_edges"] = int(len(chk["kdtree"]))
        chk["same_edges"] = bool(np.array_equal(chk.pop("auto"), chk.pop("kdtree")))
        R["kdtree_check"] = chk
        print(json.dumps(chk), flush=True)
        out.write_text(json.dumps(R, indent=1))
    for n in (int(v) for v in a.ns.split(",")):
        X = sines_manifold(n, 30, 6)
        t = time.perf_counter()
        E = np.asarray(sg.neighborhood_graph(X))
        row = {"n": n, "D": 30, "dim": 6, "n_rbf": 40, "restarts": 8, "n_edges": int(len(E)),
               "graph_s": time.perf_counter() - t}
        R["rows"].append(row)
        print(json.dumps(row), flush=True)
        out.write_text(json.dumps(R, indent=1))
        if a.graph_only:
            continue
        if not a.skip_chart:
            t = time.perf_counter()
            isomap_chart(X, E, 6, np.random.default_rng(0))
            row["chart_s"] = time.perf_counter() - t  # the chart start's Isomap, on the host
        inits = a.inits.split(",")
        runs = [("first_call_s", 0, inits[0])] + [("run_s" if k == 0 else f"run_{init.replace(':', '_')}_s", 1, init)
                                                   for k, init in enumerate(inits)]
        for name, key, init in runs:  # the first init is the default; the others, ratios in this run
            with CompileMeter() as cm, PhaseMeter() as pm:
                t = time.perf_counter()
                m = sg.fit(X, E, 6, 40, key=jax.random.key(key), restarts=8, store_paths=False,
                           options=_options(sg, init))
                jax.block_until_ready(m.theta)
                row[name] = time.perf_counter() - t
            row[name.replace("_s", "") + "_compile"] = cm.as_dict()
            row[name.replace("_s", "") + "_phases_s"] = pm.as_dict()
            # below FitOptions.min_frame_condition everywhere: "projected" ran its chart restart
            row[name.replace("_s", "") + "_frame_conditions"] = np.asarray(
                m.diagnostics.restart_frame_condition).round(4).tolist()
            print(json.dumps({name: row[name]}), flush=True)
            out.write_text(json.dumps(R, indent=1))
        row.update(iterations=int(m.diagnostics.n_iter), residual=float(m.diagnostics.residual),
                   finite=bool(np.isfinite(np.asarray(m.theta)).all()),
                   peak_bytes=(dev.memory_stats() or {}).get("peak_bytes_in_use"))
        print(json.dumps(row), flush=True)
        out.write_text(json.dumps(R, indent=1))
    return R


class PhaseMeter:
    """Seconds spent in each step of `skillgeo.manifold.lsml.fit` (its module-level functions, each
    waited for), while the context is open: where a fit's time goes beyond the alternation."""

    NAMES = ("_validate", "heldout_split", "choose_centres", "edge_terms_jit", "initial_theta_jit",
             "alternation_problem_jit", "als_restarts", "chunked_features_jit", "restart_frame_conditions_jit",
             "_chart_differences", "centre_residuals_jit", "knn", "centre_frame_conditions_jit")

    def __enter__(self):
        from skillgeo.manifold import lsml
        self.mod, self.saved, self.t = lsml, {}, {}
        for name in self.NAMES:
            fn = getattr(lsml, name)
            self.saved[name] = fn

            def timed(*a, _fn=fn, _name=name, **k):
                t = time.perf_counter()
                out = jax.block_until_ready(_fn(*a, **k))
                self.t[_name] = self.t.get(_name, 0.0) + time.perf_counter() - t
                return out

            setattr(lsml, name, timed)
        return self

    def __exit__(self, *exc):
        for name, fn in self.saved.items():
            setattr(self.mod, name, fn)

    def as_dict(self):
        return {k: round(v, 3) for k, v in self.t.items()}


def _options(sg, spec: str):
    """FitOptions of an --inits entry INIT[:MIN_FRAME_CONDITION[:CHUNK[:LAYOUT]]] (empty parts: the defaults)."""
    init, tau, chunk, layout = (spec.split(":") + ["", "", ""])[:4]
    kw = dict(init=init)
    if tau:
        kw["min_frame_condition"] = float(tau)
    if chunk:
        kw["chunk"] = int(chunk)
    if layout:
        kw["layout"] = layout
    return sg.FitOptions(**kw)


if __name__ == "__main__":
    main()
