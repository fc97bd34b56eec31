"""The Nao walking experiment (paper section IV) end to end: `run(cfg, ctx) -> metrics`.

Chains the `stages` (data, skill manifolds, CV of the dimension, random steps and their
numerical-optimisation baselines, obstacle avoidance (a post and a low box), MJX validation, C MuJoCo
agreement and the obstacle swings with colliding obstacles) and the
`plots`; every stage returns its part of the metrics and is a checkpoint of the run
(`RunContext.stage`: datasets as .npz, models through `skillgeo.save`, step and rollout records
pickled), so an interrupted run resumes after its last finished stage.  :class:`NaoWalkConfig`
defaults run on a 2-core CPU in a few minutes.
"""

from __future__ import annotations

import dataclasses
import time

from skillgeo.experiments.context import JSON, PICKLE
from skillgeo.experiments.nao_walk.config import NaoWalkConfig

__all__ = ["run", "load_skills"]


def _save_data(folder, value) -> None:
    from skillgeo.robots.nao import data as nd

    datasets, m = value
    for leg, ds in datasets.items():
        nd.save_dataset(folder / f"nao_{leg}.npz", ds)
    JSON[0](folder, m)


def _load_data(folder):
    from skillgeo.robots.nao import data as nd

    return {leg: nd.load_dataset(folder / f"nao_{leg}.npz") for leg in ("left", "right")}, JSON[1](folder)


def _save_skills(folder, value) -> None:
    import skillgeo as sg

    skills, graphs, m = value
    for name, model in skills.models.items():
        sg.save(folder / f"model_{name}.npz", model)
    PICKLE[0](folder, (list(skills.models), skills.info, graphs, m))


def load_skills(folder):
    """(SkillSet, graphs, metrics) of a run's ``stages/learn`` checkpoint folder (the four skill
    manifolds as `skillgeo.save` files)."""
    import skillgeo as sg
    from skillgeo.robots.nao.skills import SkillSet

    names, info, graphs, m = PICKLE[1](folder)
    return SkillSet({n: sg.load(folder / f"model_{n}.npz") for n in names}, info), graphs, m


# (save, load) of the stages whose results are datasets (.npz) and skill manifolds (skillgeo.save)
_DATA_IO = (_save_data, _load_data)
_SKILLS_IO = (_save_skills, load_skills)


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
    datasets, M["data"] = ctx.stage("data", lambda: stages.data(cfg, ctx.seed), *_DATA_IO)

    ctx.log("manifolds")
    skills, graphs, M["manifolds"] = ctx.stage("learn", lambda: stages.learn(cfg, datasets, ctx.key), *_SKILLS_IO)

    ctx.log("cv")

    def cv():
        t = time.perf_counter()
        return {"cv": stages.cross_validation(cfg, graphs, ctx.key), "cv_seconds": time.perf_counter() - t}

    M.update(ctx.stage("cv", cv))

    ctx.log("random steps")

    def random_steps():
        steps, timing, generation = stages.random_steps(cfg, skills, ctx.seed)
        return steps, {**timing, **stages.baselines(cfg, steps, timing)}, generation

    steps, M["timing"], M["generation"] = ctx.stage("random_steps", random_steps, *PICKLE)

    ctx.log("obstacles")
    obst, M["obstacle"] = ctx.stage("obstacles", lambda: stages.obstacles(cfg, skills, steps, ctx.seed), *PICKLE)

    ctx.log("mjx")
    roll, M["mjx"], M["mjx_obstacle"] = ctx.stage("mjx", lambda: stages.mjx_validation(cfg, steps, obst), *PICKLE)

    ctx.log("cpu")
    M["cpu_agreement"] = ctx.stage("cpu", lambda: stages.cpu_agreement(cfg, roll, obst))

    ctx.log("figures")
    if cfg.figures:
        M["figures"] = plots.figures(ctx.out, cfg, graphs, steps, obst, roll)
    if cfg.render_frames > 0:
        ctx.log("render")
        M["render"] = plots.render(ctx.out, cfg, obst)
    M["total_seconds"] = time.perf_counter() - T0
    return M
