"""Big-batch MJX validation of generated Nao steps (GPU), with C MuJoCo serial in the same job.

    python benchmarks/bench_nao_mjx_gpu.py --n-steps 4096 --out benchmarks/results/nao_mjx_gpu.json

Steps: stepping data (batched JAX solver) -> 4 skill manifolds -> ``n_steps`` random steps (half per
leg, lengths 0-12 cm) in one batched generation call per leg -> ONE batched MJX rollout of all of
them (sharded over all local devices when there are several) -> ``--n-cpu`` of them on C MuJoCo,
serially -> JSON.  Manifold work runs in float64; MJX in float32 unless ``--float64``.
On CPU use a small ``--n-steps`` (e.g. 16).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-steps", type=int, default=4096)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "nao_mjx_gpu.json")
    ap.add_argument("--n-cpu", type=int, default=32, help="rollouts replayed on C MuJoCo (serial)")
    ap.add_argument("--n-traj", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--float64", action="store_true", help="MJX in float64 (default float32)")
    ap.add_argument("--no-shard", action="store_true")
    ap.add_argument("--cache-dir", type=str, default=str(ROOT / ".jax_cache"))
    a = ap.parse_args(argv)
    if a.n_steps < 2:
        raise SystemExit("--n-steps: need >= 2")

    import jax

    jax.config.update("jax_enable_x64", True)
    try:
        jax.config.update("jax_compilation_cache_dir", a.cache_dir)
    except Exception:  # noqa: BLE001 - cache is optional
        pass
    import jax.numpy as jnp
    import mujoco
    import numpy as np

    from skillgeo.robots import nao
    from skillgeo.robots.nao import data as nd
    from skillgeo.robots.nao import generate as gen
    from skillgeo.robots.nao import skills as sk

    R: dict = {"n_steps": a.n_steps, "device": str(jax.devices()[0]), "n_devices": len(jax.devices()),
               "jax": jax.__version__, "mujoco": mujoco.__version__, "python": platform.python_version()}
    a.out.parent.mkdir(parents=True, exist_ok=True)

    def save(stage: str):  # after every stage, so that a run cut short keeps what it measured
        R["last_stage"] = stage
        tmp = a.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(R, indent=2))
        tmp.replace(a.out)

    t0 = time.perf_counter()
    ds, _ = nd.generate(nd.NaoDataConfig(seed=a.seed, n_traj_per_leg=a.n_traj, points_per_phase=20,
                                         apex=(0.015, 0.045), oversample=2.5, playback=False), progress=False)
    skills, _ = sk.learn_skills(ds, 4, 20, key=jax.random.key(a.seed), n_traj=a.n_traj)
    R["setup_seconds"] = time.perf_counter() - t0
    save("setup")

    rng = np.random.default_rng(a.seed + 1)
    half = [a.n_steps // 2, a.n_steps - a.n_steps // 2]
    parts, gen_s = [], 0.0
    for leg in (0, 1):
        s, g, L, _ = gen.random_step_goals(half[leg], leg, rng)
        t = time.perf_counter()
        b = gen.generate_steps(skills, leg, s, g)
        jax.block_until_ready(b.qpos)
        R[f"generation_first_call_s_leg{leg}"] = time.perf_counter() - t
        save(f"generation leg {leg} first call")
        t = time.perf_counter()
        b = gen.generate_steps(skills, leg, s, g)
        jax.block_until_ready(b.qpos)
        gen_s += time.perf_counter() - t
        q = np.asarray(b.qpos)
        parts.append(dict(q=q, tg=np.asarray(nao.ctrl_from_qpos(jnp.asarray(q))), leg=np.full(half[leg], leg),
                          goal=g + gen.default_support_xy(leg), L=L, ok=np.asarray(b.status) == 0))
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    R["generation_s_per_step_batched"] = gen_s / a.n_steps
    R["generation_ok_fraction"] = float(cat["ok"].mean())
    save("generation")

    if not a.float64:
        jax.config.update("jax_enable_x64", False)  # MJX in float32 from here on
    from skillgeo.robots.nao import rollout as ro

    mx, m = ro.make_mjx_model()
    opts = ro.RolloutOptions()
    run = ro.rollout_batch if (a.no_shard or len(jax.local_devices()) == 1) else ro.rollout_sharded
    args = (mx, m, cat["q"][:, 0], cat["tg"], cat["leg"], cat["goal"])
    t = time.perf_counter()
    o = run(*args, opts=opts)
    jax.block_until_ready(o.stable)
    R["mjx_compile_and_first_run_s"] = time.perf_counter() - t
    save("mjx first call")
    t = time.perf_counter()
    o = run(*args, opts=opts)
    jax.block_until_ready(o.stable)
    t_mjx = time.perf_counter() - t
    od = ro.outcome_dict(o)
    P = cat["tg"].shape[1]
    env_steps = ((P - 1) * opts.rows_per_segment + 1 + opts.settle_rows) * opts.n_substeps
    st = od["stable"].astype(bool)
    ok = cat["ok"]
    R.update({
        "stable_fraction": float(st.mean()),
        "stable_fraction_of_generated_ok": float(st[ok].mean()) if ok.any() else None,
        "median_foot_error_m": float(np.nanmedian(od["foot_error"][ok])) if ok.any() else None,
        "p90_foot_error_m": float(np.nanpercentile(od["foot_error"][ok], 90)) if ok.any() else None,
        "median_support_slip_m": float(np.nanmedian(od["support_slip"])),
        "non_finite": int((od["status"] == 2).sum()),
        "max_step_length_m": float(cat["L"][st & ok].max()) if (st & ok).any() else 0.0,
        "mjx_seconds": t_mjx, "steps_per_s": a.n_steps / t_mjx,
        "mjx_env_steps_per_s": a.n_steps * env_steps / t_mjx, "env_steps_per_rollout": env_steps,
        "mjx_dtype": str(mx.body_mass.dtype), "sharded": run is ro.rollout_sharded,
    })
    save("mjx")
    nc = min(a.n_cpu, a.n_steps)
    idx = np.linspace(0, a.n_steps - 1, nc).astype(int)
    c = ro.cpu_outcomes(m, cat["q"][idx, 0], cat["tg"][idx], cat["leg"][idx], cat["goal"][idx], opts)
    cpu_per = c["seconds"] / nc
    R.update({
        "cpu_n": nc, "cpu_serial_s_per_rollout": cpu_per, "cpu_serial_steps_per_s": 1.0 / cpu_per,
        "speedup_vs_cpu_serial": (a.n_steps / t_mjx) * cpu_per,
        "cpu_agreement_rate": float(np.mean(c["stable"] == st[idx])),
        "cpu_max_foot_error_diff_m": float(np.nanmax(np.abs(c["foot_error"] - od["foot_error"][idx]))),
        "total_seconds": time.perf_counter() - t0,
    })
    save("done")
    print(json.dumps(R, indent=2))
    return R


if __name__ == "__main__":
    main()
