"""The experiments the runner knows (name -> section dataclass, run function)."""

from __future__ import annotations

import importlib.util

from skillgeo.experiments.arm3 import Arm3Config, run_arm3
from skillgeo.experiments.config import register
from skillgeo.experiments.nao_data import NaoDataExperiment, run_nao_data

register("arm3", Arm3Config, run_arm3)
register("nao_data", NaoDataExperiment, run_nao_data)

if importlib.util.find_spec("skillgeo.experiments.nao_walk") is not None:
    from skillgeo.experiments import nao_walk as _nw

    if hasattr(_nw, "NaoWalkConfig") and hasattr(_nw, "run_nao_walk"):

        def _run_nao_walk(params, seed, out, progress):
            import dataclasses

            if "seed" in {f.name for f in dataclasses.fields(params)}:
                params = dataclasses.replace(params, seed=seed)
            return _nw.run_nao_walk(params, out)

        register("nao_walk", _nw.NaoWalkConfig, _run_nao_walk)
