"""The Nao walking experiment (paper section IV): `config`, `stages`, `plots`, `experiment` (run)."""

from skillgeo.experiments.nao_walk.config import NaoWalkConfig
from skillgeo.experiments.nao_walk.experiment import run

__all__ = ["NaoWalkConfig", "run"]
