"""Roofline of the batched geodesic on a GPU (issue 20): achieved FLOP/s and bytes/s against the card's peaks.

The work and traffic of one path-step come from XLA's own cost analysis of ONE vmapped
`StickShorten.step` over B paths (bench_geodesic_parts' ``step`` program, compiled on the backend this
runs on: run it on the GPU for the GPU's fusion decisions), divided by B.  The times come from a
bench_geodesic_parts JSON measured on the card (``--measured``): ``step_s`` (that one step alone) and
``solve_s`` over ``lane_steps`` (the whole staged loop, every stepped lane counted, masked ones too).
Achieved rate = work / time.  Two points per batch: the step alone (what the kernels reach) and the loop
(what the while loop leaves of it).

    python -m benchmarks.roofline --measured benchmarks/results/geodesic_parts_gpu_h200.json --card h200

writes ``results/roofline_<card>_<backend>.json`` and ``.png``.  Peaks: `PEAKS` (the makers' data sheets,
SXM parts, FP32 without tensor cores).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.bench_geodesic_parts import parts

HERE = Path(__file__).resolve().parent

#: card -> (FP32 non-tensor FLOP/s, HBM bytes/s), from NVIDIA's H100 SXM and H200 SXM data sheets
PEAKS = {"h100": (67e12, 3.35e12), "h200": (67e12, 4.8e12)}


def step_cost(step, init, start, model, qa, qb) -> dict:
    """XLA's cost analysis of the compiled one-step program at batch B = len(qa): flops and bytes
    accessed in all and per path-step."""
    s0 = jax.eval_shape(lambda: init(model, start(model, qa, qb)))  # shapes only: nothing runs
    ca = step.lower(model, s0).compile().cost_analysis()
    ca = ca[0] if isinstance(ca, (list, tuple)) else ca
    B = qa.shape[0]
    flops, nbytes = float(ca.get("flops", np.nan)), float(ca.get("bytes accessed", np.nan))
    return {"flops": flops, "bytes": nbytes, "flops_per_path_step": flops / B, "bytes_per_path_step": nbytes / B}


def achieved(cost: dict, row: dict) -> dict:
    """FLOP/s and bytes/s of the step alone and of the loop (per lane-step) from a measured row."""
    out = {"step": {"flop_s": cost["flops"] / row["step_s"], "byte_s": cost["bytes"] / row["step_s"]}}
    if "lane_steps" in row:
        per = row["solve_s"] / row["lane_steps"]
        out["loop"] = {"flop_s": cost["flops_per_path_step"] / per, "byte_s": cost["bytes_per_path_step"] / per}
    return out


def plot(res: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    peak_f, peak_b = res["peaks"]["flop_s"], res["peaks"]["byte_s"]
    ai = np.logspace(-2, 3, 200)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.loglog(ai, np.minimum(peak_f, ai * peak_b), "k-", lw=1.5, label=f"{res['card'].upper()} roof")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (B, row) in enumerate(res["batches"].items()):
        c = colors[k % len(colors)]
        intensity = row["cost"]["flops"] / row["cost"]["bytes"]
        for part, mark in (("step", "o"), ("loop", "s")):
            if part in row["achieved"]:
                ax.loglog(intensity, row["achieved"][part]["flop_s"], mark, color=c, ms=7 if part == "step" else 10,
                          mfc=c if part == "step" else "none",
                          label=f"B={B} {'one step' if part == 'step' else 'staged loop'}")
    ax.set_xlabel("arithmetic intensity (flop / byte, XLA cost analysis)")
    ax.set_ylabel("FLOP/s")
    ax.set_title(f"batched geodesic step, {res['card'].upper()} (cost from {res['cost_backend']})", fontsize=10)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--measured", required=True, help="a bench_geodesic_parts JSON measured on --card")
    ap.add_argument("--card", choices=sorted(PEAKS), required=True)
    ap.add_argument("--out", default=None, help="JSON path (default results/roofline_<card>_<backend>.json)")
    a = ap.parse_args(argv)
    measured = json.loads(Path(a.measured).read_text())
    rows = {int(B): r for B, r in measured["batches"].items() if "step_s" in r}
    if not rows:
        raise SystemExit(f"--measured: {a.measured} has no per-part rows (run bench_geodesic_parts without --api-only)")
    model, QA, QB, (start, init, step, _, _) = parts(max(rows), int(measured["n_points"]))
    peak_f, peak_b = PEAKS[a.card]
    res = {"card": a.card, "measured": str(a.measured), "cost_backend": jax.default_backend(), "jax": jax.__version__,
           "peaks": {"flop_s": peak_f, "byte_s": peak_b}, "batches": {}}
    for B, row in sorted(rows.items()):
        cost = step_cost(step, init, start, model, jnp.asarray(QA[:B], jnp.float32), jnp.asarray(QB[:B], jnp.float32))
        ach = achieved(cost, row)
        frac = {p: {"of_flop_peak": v["flop_s"] / peak_f, "of_byte_peak": v["byte_s"] / peak_b} for p, v in ach.items()}
        res["batches"][str(B)] = {"cost": cost, "achieved": ach, "fraction_of_peak": frac}
        print(B, json.dumps(res["batches"][str(B)]), flush=True)
    out = Path(a.out) if a.out else HERE / "results" / f"roofline_{a.card}_{jax.default_backend()}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    res["figure"] = str(plot(res, out.with_suffix(".png")).name)
    out.write_text(json.dumps(res, indent=1))
    return res


if __name__ == "__main__":
    main()
