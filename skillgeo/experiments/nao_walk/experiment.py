"""The Nao walking experiment (paper section IV) end to end: `run(cfg, ctx) -> metrics`.

Chains the `stages` (data, skill manifolds, CV of the dimension, random steps and their
numerical-optimisation baselines, ball avoidance, MJX validation, C MuJoCo agreement) and the
`plots`; every stage returns its part of the metrics.  :class:`NaoWalkConfig` defaults run on a
2-core CPU in a few minutes.
"""

from __future__ import annotations

import dataclasses
import time

from skillgeo.experiments.nao_walk.config import NaoWalkConfig

__all__ = ["run"]


def run(cfg: NaoWalkConfig, ctx) -> dict:
    """Run the whole experiment (float64: the runner enables it); figures go into ``ctx.out``."""
    import jax

    # the stages import the robot modules: only now, under the run's float64
    from skillgeo.experiments.nao_walk import plots, stages
    from skillgeo.sim import use_xla_cholesky_on_cpu

    use_xla_cholesky_on_cpu()  # MJX batches on CPU need it; from here on, as before the redesign (same figures)

    # the record of the settings keeps the run's seed and progress switch beside the section's fields
    M: dict = {"config": {"seed": ctx.seed, **dataclasses.asdict(cfg), "progress": ctx.progress},
               "device": str(jax.devices()[0]), "device_kind": jax.devices()[0].device_kind, "jax": jax.__version__}
    T0 = time.perf_counter()
    datasets, M["data"] = stages.data(cfg, ctx.seed)

    ctx.log("manifolds")
    skills, graphs, M["manifolds"] = stages.learn(cfg, datasets, ctx.key)

    ctx.log("cv")
    t = time.perf_counter()
    M["cv"] = stages.cross_validation(cfg, graphs, ctx.key)
    M["cv_seconds"] = time.perf_counter() - t

    ctx.log("random steps")
    steps, timing, M["generation"] = stages.random_steps(cfg, skills, ctx.seed)
    M["timing"] = {**timing, **stages.baselines(cfg, steps, timing)}

    ctx.log("obstacles")
    obst, M["obstacle"] = stages.obstacles(cfg, skills, steps, ctx.seed)

    ctx.log("mjx")
    roll, M["mjx"], M["mjx_obstacle"] = stages.mjx_validation(cfg, steps, obst)

    ctx.log("cpu")
    M["cpu_agreement"] = stages.cpu_agreement(cfg, roll)

    ctx.log("figures")
    if cfg.figures:
        M["figures"] = plots.figures(ctx.out, cfg, graphs, steps, obst, roll)
    if cfg.render_frames > 0:
        ctx.log("render")
        M["render"] = plots.render(ctx.out, cfg, obst)
    M["total_seconds"] = time.perf_counter() - T0
    return M
