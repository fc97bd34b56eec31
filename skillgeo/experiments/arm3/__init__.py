"""The three-link arm experiment (paper section III): `experiment` (config and run), `plots` (Fig. 2, 3)."""

from skillgeo.experiments.arm3.experiment import Arm3Config, run

__all__ = ["Arm3Config", "run"]
