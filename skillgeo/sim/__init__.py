"""Generic simulation helpers (no robot imported here): C MuJoCo playback (``cpu``), MJX model
placement (``mjx``), offscreen rendering (``render``), rotation maths (``rotations``) and the
opt-in CPU Cholesky workaround for batched MJX (``jax_compat``).  Robot rollouts live with their
robot (e.g. ``skillgeo.robots.nao.rollout``)."""

from skillgeo.sim.jax_compat import use_xla_cholesky_on_cpu

__all__ = ["use_xla_cholesky_on_cpu"]
