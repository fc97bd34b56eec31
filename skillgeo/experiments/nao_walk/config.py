"""Settings of the Nao walking experiment (YAML section ``nao_walk``)."""

from __future__ import annotations

import dataclasses

__all__ = ["NaoWalkConfig"]


@dataclasses.dataclass(frozen=True)
class NaoWalkConfig:
    """Experiment settings (YAML section ``nao_walk``; the seed and progress switch are the run's).

    Data: ``n_traj_per_leg`` trajectories of ``points_per_phase`` poses per phase (paper: 25 x 20 =
    500 points per manifold); apex range widened to ``apex`` so that the swing manifold contains the
    higher steps obstacle avoidance needs (paper Fig. 8: ~2 -> ~5 cm).  ``data_dir``: load/save
    ``nao_left.npz``/``nao_right.npz`` there (None: generate in memory).  ``render_frames``: poses
    per row of the offscreen-rendered step over the ball (``fig7_step_over_ball.png``; 0: none; a
    machine without offscreen GL records ``render.skipped`` instead).  The defaults run on a 2-core
    CPU in a few minutes; ``n_steps=4096`` for a GPU.
    """

    data_dir: str | None = None
    n_traj_per_leg: int = 25
    points_per_phase: int = 20
    apex: tuple = (0.015, 0.045)
    dim: int = 4
    n_rbf: int = 20
    restarts: int = 8
    cv_dims: tuple = (1, 2, 3, 4, 5, 6)
    cv_folds: int = 3
    cv_penalty: float = 1.0
    cv_floor: float = 1e-6
    cv_skills: tuple = ("swing_left",)
    n_steps: int = 32
    step_length: tuple = (0.0, 0.12)
    n_swing: int = 16
    n_shift: int = 16
    min_apex: float = 0.015
    n_obstacle: int = 8
    ball_radius: float = 0.015
    ball_margin: float = 0.01
    rows_per_segment: int = 5
    n_substeps: int = 10
    settle_steps: int = 250
    mjx_float32: bool = False
    n_cpu_compare: int = 8
    n_baseline: int = 4
    render_frames: int = 5
    figures: bool = True

    def __post_init__(self):
        if self.n_steps < 2 or self.n_traj_per_leg < self.cv_folds:
            raise ValueError("n_steps must be >= 2 and n_traj_per_leg >= cv_folds")
        if not 1 <= self.dim < 11:
            raise ValueError(f"dim: need 1 <= dim < 11, got {self.dim}")
