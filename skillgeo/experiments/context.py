"""What the runner hands an experiment besides its config section: `RunContext`."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import jax

from skillgeo.experiments.progress import bar

__all__ = ["RunContext"]


def _quiet(msg: str) -> None:
    pass


@dataclasses.dataclass(frozen=True)
class RunContext:
    """The run's seed, output folder, progress switch and logger.

    ``seed``: all randomness of the run derives from it (``key`` is ``jax.random.key(seed)``).
    ``out``: the folder the experiment writes its figures and files into (the runner writes
    ``config.yaml`` and ``metrics.json``).  ``progress``: show progress bars (``bar``).
    ``log(msg)``: one line of progress text (silent by default).
    """

    seed: int
    out: Path
    progress: bool = True
    log: Callable[[str], None] = _quiet

    @property
    def key(self) -> jax.Array:
        return jax.random.key(self.seed)

    def bar(self, total: int, desc: str):
        """A progress bar context (``update(n)``, ``set_postfix_str(s)``), inert without ``progress``."""
        return bar(total, desc, disable=not self.progress)
