"""Finding on-manifold poses: projection of a nearby point, and task-space goals.

The paper assumes both endpoints of a path already lie on the manifold and
names locating them as future work (section III-D).  Both operations here move
*along* the learnt tangent field, so the result stays on the manifold through
the sample they start from:

* `project(model, q)`: start at the training sample nearest q and integrate
  dp/dt = P(p) (q - p) (midpoint rule, step alpha); the fixed point is the foot
  of the perpendicular from q, (q - p) orthogonal to T_p.
* `reach(model, q_start, fk, x_goal)`: damped Gauss-Newton on
  1/2 ||fk(q) - x_goal||^2 in tangent coordinates: with Q the orthonormal
  tangent basis and Jt = J(q) Q,  q <- q + Q (Jt^T Jt + mu I)^{-1} Jt^T (x_goal - fk(q)),
  each step clipped to `max_step` (midpoint rule for the tangent frame).  A goal
  whose solution leaves the data's support is flagged, not silently extrapolated.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo._checks import as_finite_array
from skillgeo._jit import jit
from skillgeo.geodesics.path import safe_norm
from skillgeo.manifold.model import TangentModel, tangent_basis

__all__ = ["ProjectResult", "ReachResult", "project", "reach", "REACH_STATUS"]

REACH_STATUS = {0: "reached", 1: "max_iter", 2: "outside support", 3: "non-finite"}


class ProjectResult(NamedTuple):
    """q [D] on-manifold point; distance [] ||q_in - q||; start [] index of the seed sample."""

    q: jax.Array
    distance: jax.Array
    start: jax.Array


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["q", "x", "residual", "iterations", "status", "support_distance"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class ReachResult:
    """q [D] final pose; x [T] fk(q); residual [] ||fk(q) - x_goal||; iterations [];
    status [] (REACH_STATUS); support_distance [] distance from q to the nearest training sample."""

    q: jax.Array
    x: jax.Array
    residual: jax.Array
    iterations: jax.Array
    status: jax.Array
    support_distance: jax.Array


def _tangent_move(model, p, v):
    Q = tangent_basis(model, p)
    return Q @ (Q.T @ v)


def _project_one(model, q, n_steps: int, alpha):
    X = model.samples
    k = jnp.argmin(jnp.sum((X - q) ** 2, axis=1))

    def step(p, _):
        k1 = _tangent_move(model, p, q - p)
        mid = p + 0.5 * alpha * k1
        return p + alpha * _tangent_move(model, mid, q - mid), None

    p, _ = jax.lax.scan(step, X[k], None, length=n_steps)
    return ProjectResult(p, safe_norm(q - p), k)


@partial(jit, static_argnames=("n_steps",))
def _project_jit(model, q, n_steps, alpha):
    fn = partial(_project_one, n_steps=n_steps, alpha=alpha)
    return jax.vmap(fn, in_axes=(None, 0))(model, q) if q.ndim == 2 else fn(model, q)


def project(model: TangentModel, q, *, n_steps: int = 60, alpha: float = 0.5) -> ProjectResult:
    """Bring q [D] (or [B, D]) onto the learnt manifold, near where it is."""
    qa = as_finite_array(q, "q")
    if qa.ndim not in (1, 2) or qa.shape[-1] != model.ambient_dim:
        raise ValueError(f"q: expected shape [{model.ambient_dim}] or [B, {model.ambient_dim}], got {qa.shape}")
    return _project_jit(model, jnp.asarray(qa, model.theta.dtype), n_steps, alpha)




def _reach_one(model, q_start, x_goal, fk: Callable, max_iter: int, tol, mu, max_step, support):
    def residual(q):
        return fk(q) - x_goal

    def gn_dir(q):
        Q = tangent_basis(model, q)
        r = residual(q)
        J = jax.jacfwd(residual)(q)
        Jt = J @ Q
        A = Jt.T @ Jt + mu * jnp.eye(Q.shape[1], dtype=q.dtype)
        return Q @ jnp.linalg.solve(A, -Jt.T @ r)

    def clip(v):
        n = safe_norm(v)
        return v * jnp.minimum(1.0, max_step / jnp.maximum(n, 1e-30))

    class S(NamedTuple):
        q: jax.Array
        it: jax.Array
        res: jax.Array

    def step(s):
        v = clip(gn_dir(s.q))
        v = clip(gn_dir(s.q + 0.5 * v))  # midpoint: frame taken halfway along the step
        q = s.q + v
        return S(q, s.it + 1, safe_norm(residual(q)))

    def cond(s):
        return (s.it < max_iter) & (s.res > tol) & jnp.isfinite(s.res)

    s = jax.lax.while_loop(cond, step, S(q_start, jnp.asarray(0), safe_norm(residual(q_start))))
    sd = jnp.sqrt(jnp.min(jnp.sum((model.samples - s.q) ** 2, axis=1)))
    status = jnp.where(
        ~jnp.isfinite(s.res), 3, jnp.where(sd > support, 2, jnp.where(s.res <= tol, 0, 1))
    )
    return ReachResult(s.q, fk(s.q), s.res, s.it, status.astype(jnp.int32), sd)


@partial(jit, static_argnames=("fk", "max_iter"))
def _reach_jit(model, q_start, x_goal, fk, max_iter, tol, mu, max_step, support):
    fn = partial(_reach_one, fk=fk, max_iter=max_iter, tol=tol, mu=mu, max_step=max_step, support=support)
    if x_goal.ndim == 2:
        qs_axis = 0 if q_start.ndim == 2 else None
        return jax.vmap(fn, in_axes=(None, qs_axis, 0))(model, q_start, x_goal)
    return fn(model, q_start, x_goal)


def reach(
    model: TangentModel,
    q_start,
    fk: Callable[[jax.Array], jax.Array],
    x_goal,
    *,
    max_iter: int = 100,
    tol: float = 1e-6,
    damping: float = 1e-6,
    max_step: float | None = None,
    support: float | None = None,
) -> ReachResult:
    """Move along the manifold from q_start [D] to a pose whose fk(q) matches x_goal [T].

    Args:
      model: a fitted `TangentModel`.
      q_start: [D] on-manifold start (or [B, D]).
      fk: a JAX function q [D] -> x [T] (hashable: a module-level function or a
        `functools.partial` of one; it is a static argument of the jit).
      x_goal: [T] task-space goal, or [B, T] for a batch.
      max_iter, tol: stop when ||fk(q) - x_goal|| <= tol.
      damping: Levenberg-Marquardt damping mu.
      max_step: largest move per iteration (default: the median training-edge length).
      support: distance to the nearest training sample beyond which the result is
        flagged "outside support" (default: `model.support`).
    """
    D = model.ambient_dim
    qs = as_finite_array(q_start, "q_start")
    if qs.ndim not in (1, 2) or qs.shape[-1] != D:
        raise ValueError(f"q_start: expected shape [{D}] or [B, {D}], got {qs.shape}")
    xg = as_finite_array(x_goal, "x_goal")
    if xg.ndim not in (1, 2):
        raise ValueError(f"x_goal: expected shape [T] or [B, T], got {xg.shape}")
    if qs.ndim == 2 and (xg.ndim != 2 or xg.shape[0] != qs.shape[0]):
        raise ValueError(f"x_goal: expected [{qs.shape[0]}, T] to match q_start's batch, got {xg.shape}")
    dt = model.theta.dtype
    X, E = np.asarray(model.samples), np.asarray(model.edges)
    el = np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1)
    max_step = float(np.median(el)) if max_step is None else float(max_step)
    support = float(model.support) if support is None else float(support)
    return _reach_jit(
        model, jnp.asarray(qs, dt), jnp.asarray(xg, dt), fk, int(max_iter),
        jnp.asarray(tol, dt), jnp.asarray(damping, dt), jnp.asarray(max_step, dt), jnp.asarray(support, dt),
    )
