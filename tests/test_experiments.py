"""Config validation, the runner's folder discipline, and the arm experiment on a small setting."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from skillgeo.experiments import ConfigError, load_config, parse_config, run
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
    for p in sorted((ROOT / "configs").glob("*.yaml")):
        try:
            cfg = load_config(p)
        except ConfigError as e:
            if "is not allowed; choose one of" in str(e) and "experiment" in str(e):
                pytest.skip(f"{p.name}: experiment not available in this build")
            raise
        assert cfg.name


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


def test_interrupted_run_leaves_no_folder(tmp_path, monkeypatch):
    from skillgeo.experiments import config as cfgmod

    def boom(params, seed, out, progress):
        (out / "half.png").write_text("x")
        raise KeyboardInterrupt

    cfgmod._ensure_registered()
    cls, _ = cfgmod.EXPERIMENTS["arm3"]
    monkeypatch.setitem(cfgmod.EXPERIMENTS, "arm3", (cls, boom))
    with pytest.raises(KeyboardInterrupt):
        run(SMALL, tmp_path / "run2", progress=False)
    assert not (tmp_path / "run2").exists()
    assert not list(tmp_path.iterdir())
