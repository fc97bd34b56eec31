"""Config validation, the registry and runner contract, the runner's folder discipline, the arm
experiment on a small setting and the Nao walking experiment's stages on a tiny one."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from skillgeo.experiments import ConfigError, load_config, parse_config, run
from skillgeo.experiments.registry import EXPERIMENTS
from skillgeo.experiments.runner import RunExists

ROOT = Path(__file__).resolve().parents[1]

SMALL = {
    "name": "arm3small",
    "experiment": "arm3",
    "seed": 1,
    "arm3": {
        "n_train": 60, "n_dense": 100, "n_rbf": 8, "restarts": 2, "max_iter": 30,
        "cross_validate": True, "cv_n_rbf": [5, 8], "cv_width_scale": [2.0], "cv_folds": 2,
        "n_geodesics": 4, "n_constrained": 2, "true_geodesic_points": 32, "constrained_max_iter": 300,
    },
}


def test_shipped_configs_validate():
    """Every shipped config validates (an unregistered experiment is a ConfigError: a failure), and
    every registered experiment has a shipped config."""
    shipped = set()
    for p in sorted((ROOT / "configs").glob("*.yaml")):
        cfg = load_config(p)
        assert cfg.name and cfg.experiment in EXPERIMENTS
        shipped.add(cfg.experiment)
    assert shipped == set(EXPERIMENTS)


def test_registry_is_static_and_uniform():
    """One contract: a frozen section dataclass and ``run(cfg, ctx)`` per entry, in a plain dict."""
    import dataclasses
    import inspect

    assert type(EXPERIMENTS) is dict and set(EXPERIMENTS) == {"arm3", "arm7_cup", "nao_data", "nao_walk"}
    for name, exp in EXPERIMENTS.items():
        assert dataclasses.is_dataclass(exp.config) and exp.config.__dataclass_params__.frozen, name
        assert list(inspect.signature(exp.run).parameters) == ["cfg", "ctx"], name
        assert isinstance(exp.x64, bool)
    # the config module takes the table from the registry; the registry knows nothing of configs
    import skillgeo.experiments.registry as reg

    assert "skillgeo.experiments.config" not in inspect.getsource(reg)


def test_runner_owns_x64_context_and_json(tmp_path, monkeypatch):
    """The runner runs the experiment under its declared float64 setting (restored afterwards), hands
    it the context, and writes numpy and JAX values into metrics.json as plain JSON."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from skillgeo.experiments import registry
    from skillgeo.experiments.context import RunContext

    seen = {}

    def probe(cfg, ctx):
        seen["x64"] = jnp.asarray(1.0).dtype == jnp.float64
        seen["ctx"] = ctx
        ctx.log("a log line")
        return {"i": np.int64(3), "f": np.float32(0.5), "a": np.arange(3), "j": jnp.ones(2), "b": np.bool_(True)}

    before = jax.config.jax_enable_x64
    for x64 in (True, False):
        monkeypatch.setitem(registry.EXPERIMENTS, "arm3", registry.Experiment(registry.EXPERIMENTS["arm3"].config,
                                                                              probe, x64))
        m = run(SMALL, tmp_path / f"r{x64}", progress=False)
        assert seen["x64"] is x64 and jax.config.jax_enable_x64 == before
        ctx = seen["ctx"]
        assert isinstance(ctx, RunContext) and ctx.seed == SMALL["seed"] and ctx.progress is False
        assert ctx.out.name == f".r{x64}.partial"  # written into the hidden work folder, renamed at the end
        assert jax.random.key_data(ctx.key).tolist() == jax.random.key_data(jax.random.key(SMALL["seed"])).tolist()
        saved = json.loads((tmp_path / f"r{x64}" / "metrics.json").read_text())
        assert saved == m
        assert {k: saved[k] for k in "ifajb"} == {"i": 3, "f": 0.5, "a": [0, 1, 2], "j": [1.0, 1.0], "b": True}
        assert saved["experiment"] == "arm3" and saved["wall_time_s"] >= 0

    def bad(cfg, ctx):
        return {"x": object()}

    monkeypatch.setitem(registry.EXPERIMENTS, "arm3", registry.Experiment(registry.EXPERIMENTS["arm3"].config, bad, True))
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        run(SMALL, tmp_path / "r3", progress=False)
    assert not (tmp_path / "r3").exists()


@pytest.mark.parametrize(
    "patch, match",
    [
        ({"arm3": {"n_rbff": 3}}, r"arm3.n_rbff: unknown key; allowed keys are \["),
        ({"arm3": {"n_rbf": "ten"}}, r"arm3.n_rbf: expected an integer"),
        ({"arm3": {"n_rbf": 0}}, r"arm3.n_rbf: 0 is out of range; allowed \[1, 500\]"),
        ({"arm3": {"init": "straight"}}, r"arm3.init: 'straight' is not allowed; choose one of \['graph', 'walk'\]"),
        ({"arm3": {"cross_validate": "yes"}}, r"arm3.cross_validate: expected true or false"),
        ({"experiment": "arm4"}, r"experiment: 'arm4' is not allowed"),
        ({"extra": 1}, r"extra: unknown key"),
        ({"seed": -1}, r"seed: -1 is out of range"),
    ],
)
def test_bad_configs_are_rejected_with_the_key(patch, match):
    data = yaml.safe_load(yaml.safe_dump(SMALL))
    for k, v in patch.items():
        if isinstance(v, dict):
            data[k].update(v)
        else:
            data[k] = v
    with pytest.raises(ConfigError, match=match):
        parse_config(data)


def test_overrides_and_cli_errors(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(SMALL))
    cfg = load_config(p, ["arm3.n_rbf=12", "seed=3"])
    assert cfg.params.n_rbf == 12 and cfg.seed == 3
    r = subprocess.run([sys.executable, "-m", "skillgeo.cli", "run", str(p), "--set", "arm3.n_rbf=-2"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "arm3.n_rbf" in r.stderr


@pytest.mark.timeout(900)
def test_arm3_small_end_to_end(tmp_path):
    out = tmp_path / "run1"
    m = run(SMALL, out, progress=False)
    files = {f.name for f in out.iterdir()}
    assert {"config.yaml", "metrics.json", "DONE", "model_paper.npz", "model_cv.npz", "fig2a_samples.png",
            "fig2b_graph_tangents.png", "fig2c_geodesics.png", "fig3_constrained.png", "cv.png"} <= files
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["paper"]["geodesic"]["n"] == 4
    assert saved["paper"]["geodesic"]["manifold_error_mean_rad"] < 0.05
    assert not list(tmp_path.glob(".*partial*"))
    # same config again into the same folder: resumes (returns the stored metrics)
    again = run(SMALL, out, progress=False)
    assert again["wall_time_s"] == saved["wall_time_s"]
    # a different config into that folder is refused
    other = yaml.safe_load(yaml.safe_dump(SMALL))
    other["seed"] = 2
    with pytest.raises(RunExists):
        run(other, out, progress=False)


def test_interrupted_run_keeps_its_work_folder(tmp_path, monkeypatch):
    """An interrupted run leaves no run folder, but keeps its work folder (what a re-run resumes),
    unlocked (tests/test_resume.py resumes such folders)."""
    from skillgeo.experiments import registry

    def boom(cfg, ctx):
        (ctx.out / "half.png").write_text("x")
        raise KeyboardInterrupt

    monkeypatch.setitem(registry.EXPERIMENTS, "arm3", registry.Experiment(registry.EXPERIMENTS["arm3"].config, boom, True))
    with pytest.raises(KeyboardInterrupt):
        run(SMALL, tmp_path / "run2", progress=False)
    assert not (tmp_path / "run2").exists()
    assert [p.name for p in tmp_path.iterdir()] == [".run2.partial"]
    assert sorted(p.name for p in (tmp_path / ".run2.partial").iterdir()) == ["code.txt", "config.yaml", "half.png"]


# ---- the Nao walking experiment on a tiny setting: every stage, the figures, the runner's record.
# (Compiles dominate: one step-generation program per leg, the obstacle pool's batch, both avoidances,
# MJX; n_steps=2 makes the single-step timing reuse leg 0's program, min_apex=0 leaves out the lift.)

NAO_TINY = {
    "name": "naotiny",
    "experiment": "nao_walk",
    "seed": 3,
    "nao_walk": {
        "n_traj_per_leg": 12, "points_per_phase": 12, "apex": [0.015, 0.04], "n_rbf": 20, "restarts": 2,
        "cv_dims": [3, 4], "cv_folds": 2, "n_steps": 2, "n_swing": 12, "n_shift": 10, "min_apex": 0.0, "n_obstacle": 1,
        "rows_per_segment": 3, "settle_steps": 150, "n_cpu_compare": 2, "n_baseline": 1, "render_frames": 0,
    },
}


@pytest.fixture(scope="module")
def nao_tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("nao") / "run"
    m = run(NAO_TINY, out, progress=False)
    return m, out


@pytest.mark.slow  # compiles dominate: 5-7 minutes on 2 cores, beyond the default run's budget
@pytest.mark.timeout(900)
def test_nao_walk_tiny_data_learn_cv(nao_tiny_run):
    m, _ = nao_tiny_run
    assert m["experiment"] == "nao_walk" and m["config"]["seed"] == 3 and m["config"]["n_steps"] == 2
    assert m["data"]["loaded"] is False and m["data"]["kept"] == {"left": 12, "right": 12}
    info = m["manifolds"]["info"]
    assert set(info) == {"swing_left", "swing_right", "shift_left", "shift_right"}
    assert all(v["n_samples"] > 20 and 0 < v["fit_residual"] < 0.1 for v in info.values()), info
    cv = m["cv"]["swing_left"]
    assert cv["dims"] == [3, 4] and cv["chosen_dim"] in (3, 4) and len(cv["heldout_error"]) == 2
    assert cv["heldout_error"][1] < cv["heldout_error"][0]  # a larger tangent space explains more


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_nao_walk_tiny_steps_obstacles_mjx(nao_tiny_run):
    m, out = nao_tiny_run
    assert sum(m["generation"]["status_counts"].values()) == 2
    t = m["timing"]
    assert t["single_step_s"] > 0 and t["scipy_trf_s_per_traj"] > 0 and t["speedup_batched_vs_scipy"] > 0
    ob = m["obstacle"]
    assert ob["n_cases"] <= 1 and ob["kinds"] == ["post"]
    n = ob["n_cases"]
    assert sum(ob["generation_outcomes"].values()) == 1 and ob["generation_outcomes"].get("ok", 0) == n
    assert m["mjx"]["n_rollouts"] == 2 and m["mjx"]["n_random_steps"] == 2
    assert 0 <= m["mjx"]["stable_fraction"] <= 1 and m["mjx"]["non_finite"] == 0
    mo = m["mjx_obstacle"]
    assert mo["n_cases"] == n
    if n:  # the obstacle swings in MJX with colliding obstacles (skillgeo.robots.nao.scene_mjx)
        assert {"unconstrained", "joint", "task", "feedforward", "compile_s", "run_s"} <= set(mo)
        assert all(0 <= mo[k]["cases_with_contact"] <= n and 0 <= mo[k]["stable"] <= n for k in ("unconstrained", "joint", "task"))
        for k in ("joint_space_points", "task_space_fk"):  # per case, to join with the scenes' contacts and falls
            per = ob[k]["status_per_case"]
            assert len(per) == n and {str(v): per.count(v) for v in set(per)} == ob[k]["status_counts"]
    assert m["cpu_agreement"]["n"] == 2 and m["cpu_agreement"]["agreement_rate"] == 1.0
    assert m["figures"] == ["fig4_neighbourhood_graphs.png", "fig5_generated_swings.png", "fig6_obstacle.png",
                            "outcomes_by_length_width.png"]
    assert all((out / f).stat().st_size > 1000 for f in m["figures"]) and "render" not in m
    assert json.loads((out / "metrics.json").read_text()) == m


@pytest.mark.timeout(600)
def test_nao_walk_data_stage_saves_then_loads(tmp_path):
    from skillgeo.experiments.nao_walk import NaoWalkConfig, stages

    cfg = NaoWalkConfig(data_dir=str(tmp_path / "d"), n_traj_per_leg=3, points_per_phase=6, cv_folds=2)
    ds, m = stages.data(cfg, seed=5)
    assert m["loaded"] is False and sorted(p.name for p in (tmp_path / "d").iterdir()) == ["nao_left.npz", "nao_right.npz"]
    ds2, m2 = stages.data(cfg, seed=5)
    assert m2["loaded"] is True
    for k in ("left", "right"):
        np.testing.assert_array_equal(ds2[k].qpos, ds[k].qpos)


def test_nao_render_without_an_obstacle_case_is_skipped(tmp_path):
    """A draw whose steps were all refused makes no obstacle case (`obstacle_scene.obstacles`); the
    render stage then says so instead of raising KeyError (it crashed a nao_walk run here)."""
    from types import SimpleNamespace

    from skillgeo.experiments.nao_walk import plots

    assert plots.render(tmp_path, SimpleNamespace(n_swing=16, render_frames=5), SimpleNamespace(steps={})) == {
        "skipped": "no obstacle case"}
