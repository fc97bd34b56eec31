"""Experiments: YAML configs, the registry (one contract: ``run(cfg, ctx) -> metrics``), the runner
(`skillgeo run`), and the paper's experiments (`arm3`, `nao_data`, `nao_walk`)."""

from skillgeo.experiments.config import ConfigError, load_config, parse_config
from skillgeo.experiments.context import RunContext
from skillgeo.experiments.registry import EXPERIMENTS, Experiment
from skillgeo.experiments.runner import RunExists, run

__all__ = ["EXPERIMENTS", "ConfigError", "Experiment", "RunContext", "RunExists", "load_config", "parse_config", "run"]
