"""Experiments: YAML configs, the runner (`skillgeo run`), and the paper's experiments."""

from skillgeo.experiments.config import ConfigError, load_config, parse_config
from skillgeo.experiments.runner import RunExists, run

__all__ = ["ConfigError", "RunExists", "load_config", "parse_config", "run"]
