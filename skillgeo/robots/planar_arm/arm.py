"""The planar arm: :class:`PlanarArm`, its forward kinematics (JAX and float64 numpy) and the redundancy cost.

Joint angles are relative (``q[i]`` is the angle of link ``i`` w.r.t. link ``i-1``; link 0 w.r.t.
the +x axis); see the package docstring for the conventions.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["PlanarArm", "fk", "joint_positions", "cost", "fk_np", "kinematics_np", "wrap_angles",
           "check_q", "check_x", "TWO_PI"]

TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------- #
# Arm description
# --------------------------------------------------------------------------- #
@dataclasses.dataclass(frozen=True)
class PlanarArm:
    """Planar serial arm with revolute joints (paper, section III).

    Attributes:
      lengths: link lengths ``[n_links]`` (default three links of 1/3).
      w: redundancy weights ``[n_links]`` (default ``(4, 2, 1)``, section III-A).
      q_c: comfort pose ``[n_links]`` (default zeros).

    Fields are stored as tuples of floats, so the instance is hashable and can
    be passed as a static argument / closed over under ``jax.jit``.
    """

    lengths: tuple[float, ...] = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)
    w: tuple[float, ...] | None = None
    q_c: tuple[float, ...] | None = None

    def __post_init__(self):
        lengths = tuple(float(v) for v in np.ravel(np.asarray(self.lengths, dtype=float)))
        n = len(lengths)
        if n < 1 or not all(np.isfinite(lengths)) or min(lengths) <= 0:
            raise ValueError(f"lengths must be a non-empty sequence of positive floats, got {self.lengths!r}")
        if self.w is None:
            w = (4.0, 2.0, 1.0) if n == 3 else (1.0,) * n
        else:
            w = tuple(float(v) for v in np.ravel(np.asarray(self.w, dtype=float)))
        q_c = (0.0,) * n if self.q_c is None else tuple(float(v) for v in np.ravel(np.asarray(self.q_c, dtype=float)))
        if len(w) != n:
            raise ValueError(f"w must have shape [{n}] (one weight per link), got {len(w)} values")
        if len(q_c) != n:
            raise ValueError(f"q_c must have shape [{n}] (one angle per link), got {len(q_c)} values")
        if min(w) <= 0 or not all(np.isfinite(w)):
            raise ValueError(f"w must be positive and finite, got {w!r}")
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "w", w)
        object.__setattr__(self, "q_c", q_c)

    @property
    def n_links(self) -> int:
        return len(self.lengths)

    @property
    def reach(self) -> float:
        """Outer reach radius ``sum(lengths)``."""
        return float(sum(self.lengths))


def check_q(arm: PlanarArm, q, name: str = "q"):
    """Raise a ValueError naming ``name`` unless ``q`` has shape ``[..., n_links]``."""
    shape = np.shape(q)
    if len(shape) == 0 or shape[-1] != arm.n_links:
        raise ValueError(f"{name} must have shape [..., {arm.n_links}] (n_links={arm.n_links}), got shape {shape}")


def check_x(x, name: str = "x"):
    """Raise a ValueError naming ``name`` unless ``x`` has shape ``[..., 2]``."""
    shape = np.shape(x)
    if len(shape) == 0 or shape[-1] != 2:
        raise ValueError(f"{name} must have shape [..., 2] (planar task points), got shape {shape}")


def wrap_angles(a):
    """Wrap angles ``a [...]`` to ``(-pi, pi]`` (numpy), same shape."""
    return np.pi - np.mod(np.pi - a, TWO_PI)


# --------------------------------------------------------------------------- #
# Kinematics (JAX)
# --------------------------------------------------------------------------- #
def joint_positions(arm: PlanarArm, q) -> jax.Array:
    """Positions of base, joints and end effector.

    Args:
      arm: the arm.
      q: joint angles ``[..., n_links]``.
    Returns:
      ``[..., n_links + 1, 2]``; row 0 is the base (origin), row ``-1`` equals
      :func:`fk`. ``p_k = sum_{i<k} l_i (cos Q_i, sin Q_i)``, ``Q_i = q_0+..+q_i``.
    """
    check_q(arm, q)
    q = jnp.asarray(q)
    l = jnp.asarray(arm.lengths, dtype=q.dtype if jnp.issubdtype(q.dtype, jnp.floating) else None)
    Q = jnp.cumsum(q, axis=-1)
    seg = l[..., :, None] * jnp.stack([jnp.cos(Q), jnp.sin(Q)], axis=-1)  # [..., n, 2]
    pts = jnp.cumsum(seg, axis=-2)
    zero = jnp.zeros_like(pts[..., :1, :])
    return jnp.concatenate([zero, pts], axis=-2)


def fk(arm: PlanarArm, q) -> jax.Array:
    """Forward kinematics ``f(q)``: end-effector position ``[..., 2]`` for ``q [..., n_links]``."""
    check_q(arm, q)
    q = jnp.asarray(q)
    l = jnp.asarray(arm.lengths, dtype=q.dtype if jnp.issubdtype(q.dtype, jnp.floating) else None)
    Q = jnp.cumsum(q, axis=-1)
    return jnp.stack([jnp.sum(l * jnp.cos(Q), axis=-1), jnp.sum(l * jnp.sin(Q), axis=-1)], axis=-1)


def cost(arm: PlanarArm, q):
    """Redundancy cost ``||w * q - q_c||^2`` (section III-A), shape ``[...]`` for ``q [..., n_links]``.

    Uses jax.numpy for JAX inputs (jit/grad friendly), numpy (float64) otherwise.
    """
    check_q(arm, q)
    xp = jnp if isinstance(q, jax.Array) else np
    q = xp.asarray(q)
    w = xp.asarray(arm.w)
    qc = xp.asarray(arm.q_c)
    return xp.sum((w * q - qc) ** 2, axis=-1)


# --------------------------------------------------------------------------- #
# numpy kinematics for the solver (float64)
# --------------------------------------------------------------------------- #
def fk_np(l: np.ndarray, q: np.ndarray) -> np.ndarray:
    """float64 numpy :func:`fk`: link lengths ``l [n]``, ``q [..., n]`` -> end effector ``[..., 2]``."""
    Q = np.cumsum(q, axis=-1)
    return np.stack([np.sum(l * np.cos(Q), -1), np.sum(l * np.sin(Q), -1)], -1)


def kinematics_np(l: np.ndarray, q: np.ndarray):
    """fk ``[m,2]``, Jacobian ``[m,2,n]`` and constraint Hessians ``[m,2,n,n]`` for ``l [n]``, ``q [m,n]``.

    ``df_x/dq_j = -sum_{i>=j} l_i sin Q_i``, ``df_y/dq_j = sum_{i>=j} l_i cos Q_i``,
    ``d2f_x/dq_j dq_k = -sum_{i>=max(j,k)} l_i cos Q_i`` (``sin`` for ``f_y``).
    """
    Q = np.cumsum(q, axis=-1)
    c = l * np.cos(Q)
    s = l * np.sin(Q)
    tc = np.cumsum(c[..., ::-1], -1)[..., ::-1]  # tail sums sum_{i>=j}
    ts = np.cumsum(s[..., ::-1], -1)[..., ::-1]
    f = np.stack([tc[..., 0], ts[..., 0]], -1)
    J = np.stack([-ts, tc], -2)
    n = q.shape[-1]
    idx = np.maximum.outer(np.arange(n), np.arange(n))
    H = np.stack([-tc[..., idx], -ts[..., idx]], -3)
    return f, J, H


