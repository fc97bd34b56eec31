"""Settings of the Nao walking experiment (YAML section ``nao_walk``)."""

from __future__ import annotations

import dataclasses
from dataclasses import field

__all__ = ["NaoWalkConfig", "SKILLS"]

# the names of skillgeo.robots.nao.skills.SKILLS (not imported: the robot modules load under the run's float64)
SKILLS = ("swing_left", "swing_right", "shift_left", "shift_right")


@dataclasses.dataclass(frozen=True)
class NaoWalkConfig:
    """Experiment settings (YAML section ``nao_walk``; the seed and progress switch are the run's).

    Data: ``n_traj_per_leg`` trajectories of ``points_per_phase`` poses per phase (paper: 25 x 20 =
    500 points per manifold); apex range widened to ``apex`` so that the swing manifold contains the
    higher steps obstacle avoidance needs (paper Fig. 8: ~2 -> ~5 cm).  ``data_dir``: load/save
    ``nao_left.npz``/``nao_right.npz`` there (None: generate in memory).  ``render_frames``: poses
    per row of the offscreen-rendered step past the obstacles (``fig7_step_past_obstacles.png``; 0: none; a
    machine without offscreen GL records ``render.skipped`` instead).  The defaults run on a 2-core
    CPU in a few minutes; ``n_steps=4096`` for a GPU.

    Obstacles (:mod:`skillgeo.robots.nao.leg_obstacles`): ``n_obstacle`` left steps that move the foot
    out are drawn; the ones whose generation is certified are the cases (``obstacle_rounds`` > 1:
    up to that many draws of ``n_obstacle`` steps, until ``n_obstacle`` cases generate, the first
    ``n_obstacle`` of them kept; every refused draw is counted in ``generation_outcomes``), each with the ``obstacle_kinds`` of: a post of ``post_radius`` ("post") and a low box of
    ``box_height`` ("box"; it sits in a 6 mm notch, below the swing foot's MuJoCo tracking error), each ``obstacle_gap``
    from the start and goal footprints; the task-space method keeps every leg geom ``obstacle_margin``
    away, the joint-space method's obstacle points are the poses within ``joint_margin`` (Algorithm 1,
    then the floor lift that keeps ``obstacle_margin``; both task-space solves run at most
    ``task_iter`` iterations; the task-space method starts from the swing and its first
    ``task_starts - 1`` bent copies, :func:`skillgeo.geodesics.multistart.bent_starts`, and keeps the
    shortest deliverable result).  ``feedforward``: the obstacle swings are played (MJX and C MuJoCo, with
    the obstacles colliding) with static feed-forward targets (:mod:`skillgeo.robots.nao.feedforward`).
    ``ball_radius`` / ``ball_margin``: the former ball scene's (``skillgeo.robots.nao.obstacles``), not
    used by the experiment any more.
    """

    data_dir: str | None = None
    n_traj_per_leg: int = field(default=25, metadata={"range": (1, 100000)})
    points_per_phase: int = field(default=20, metadata={"range": (2, 1000)})
    apex: tuple[float, float] = field(default=(0.015, 0.045), metadata={"range": (0.0, 0.2)})
    dim: int = field(default=4, metadata={"range": (1, 10)})
    n_rbf: int = field(default=20, metadata={"range": (1, 1000)})
    restarts: int = field(default=8, metadata={"range": (1, 256)})
    cv_dims: tuple[int, ...] = field(default=(1, 2, 3, 4, 5, 6), metadata={"range": (1, 10)})
    cv_folds: int = field(default=3, metadata={"range": (2, 100)})
    cv_penalty: float = field(default=1.0, metadata={"range": (0.0, 100.0)})
    cv_floor: float = field(default=1e-6, metadata={"range": (1e-300, 1.0)})
    cv_skills: tuple[str, ...] = field(default=("swing_left",), metadata={"choices": SKILLS, "empty": True})
    n_steps: int = field(default=32, metadata={"range": (2, 10**7)})
    step_length: tuple[float, float] = field(default=(0.0, 0.12), metadata={"range": (0.0, 0.3)})
    n_swing: int = field(default=16, metadata={"range": (3, 1000)})
    n_shift: int = field(default=16, metadata={"range": (3, 1000)})
    min_apex: float = field(default=0.015, metadata={"range": (0.0, 0.2)})
    n_obstacle: int = field(default=8, metadata={"range": (0, 10**6)})
    obstacle_rounds: int = field(default=1, metadata={"range": (1, 100)})
    ball_radius: float = field(default=0.015, metadata={"range": (1e-4, 0.2)})
    ball_margin: float = field(default=0.01, metadata={"range": (0.0, 0.2)})
    obstacle_kinds: tuple[str, ...] = field(default=("post",), metadata={"choices": ("post", "box")})
    post_radius: float = field(default=0.004, metadata={"range": (1e-4, 0.1)})
    box_height: float = field(default=0.025, metadata={"range": (1e-3, 0.2)})
    obstacle_gap: float = field(default=0.006, metadata={"range": (0.0, 0.05)})
    obstacle_margin: float = field(default=0.005, metadata={"range": (0.0, 0.05)})
    joint_margin: float = field(default=0.008, metadata={"range": (0.0, 0.1)})
    task_iter: int = field(default=400, metadata={"range": (1, 10**6)})
    task_starts: int = field(default=1, metadata={"range": (1, 64)})
    feedforward: bool = True
    rows_per_segment: int = field(default=5, metadata={"range": (1, 100)})
    n_substeps: int = field(default=10, metadata={"range": (1, 1000)})
    settle_steps: int = field(default=250, metadata={"range": (0, 10**6)})
    mjx_float32: bool = False
    n_cpu_compare: int = field(default=8, metadata={"range": (1, 10**6)})
    n_baseline: int = field(default=4, metadata={"range": (1, 10**6)})
    render_frames: int = field(default=5, metadata={"range": (0, 100)})
    figures: bool = True

    def __post_init__(self):
        """Feasibility (also for direct construction); "field: ..." lets the config loader name the key."""
        if self.n_steps < 2:
            raise ValueError(f"n_steps: need >= 2, got {self.n_steps}")
        if self.n_traj_per_leg < self.cv_folds:
            raise ValueError(f"n_traj_per_leg: {self.cv_folds} CV folds need >= {self.cv_folds} trajectories "
                             f"per leg, got {self.n_traj_per_leg}")
        if not 1 <= self.dim < 11:
            raise ValueError(f"dim: need 1 <= dim < 11, got {self.dim}")
        for name in ("apex", "step_length"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: lower bound {lo} > upper bound {hi}")
        if self.n_baseline > self.n_steps // 2:
            raise ValueError(f"n_baseline: the baselines re-solve left steps; need <= n_steps // 2 = "
                             f"{self.n_steps // 2}, got {self.n_baseline}")
