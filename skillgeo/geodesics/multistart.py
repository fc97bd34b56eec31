"""Several starts for a constrained path solve, and the choice among their results.

A straight start through an obstacle's centre is a saddle of the clearance (the pushes at its points
all act along the path), and a start on the far side of an obstacle rests in the longer homotopy
class: both are local answers a certificate cannot see (`kkt_optimality` is first-order).  Solving
from `bent_starts` (the start and copies bent to each side within the manifold) and keeping
`shortest_deliverable` gives the shorter class.  Measured on the Nao post scenes (41 cases, the SQP
task-space solver): from the unconstrained swing alone 3 swings rest about the post's far side at
3.3-3.4 x the unconstrained length (the robot then touches the post and falls in MuJoCo); with the
first bent pair as well each ends at 1.32-1.33 x, like the other 38.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from skillgeo.manifold.model import TangentModel, tangent_basis
from skillgeo.status import Status

__all__ = ["BEND", "DELIVERABLE", "bent_starts", "shortest_deliverable"]

#: the bent starts of a path: its midpoint pushed this fraction of its length along each tangent
#: direction normal to the chord, both ways (2 (d - 1) starts beside the path)
BEND = 0.25

#: result states that may be delivered: certified optimal, or at rest short of optimality
DELIVERABLE = (Status.SUCCESS, Status.STALLED)


def bent_starts(model: TangentModel, path: jax.Array) -> jax.Array:
    """[1 + 2 (d - 1), n, D] starts of a constrained solve: the path [n, D] itself and copies bent by
    BEND L sin(pi s) along the tangent directions e_k at its midpoint orthogonal to the chord, in the
    order path, +e_1, ..., +e_{d-1}, -e_1, ..., -e_{d-1}."""
    n, D = path.shape
    Q = tangent_basis(model, path[n // 2])
    u = path[-1] - path[0]
    u = u / jnp.maximum(jnp.linalg.norm(u), 1e-30)
    E = Q - u[:, None] * (u @ Q)[None]  # tangent directions without their chord part
    U, _, _ = jnp.linalg.svd(E, full_matrices=False)
    dirs = U[:, : Q.shape[1] - 1].T  # [d - 1, D] orthonormal, normal to the chord
    L = jnp.sum(jnp.linalg.norm(jnp.diff(path, axis=0), axis=1))
    bump = BEND * L * jnp.sin(jnp.pi * jnp.linspace(0.0, 1.0, n, dtype=path.dtype))
    bent = path[None] + bump[None, :, None] * jnp.concatenate([dirs, -dirs])[:, None, :]
    return jnp.concatenate([path[None], bent])


def shortest_deliverable(res) -> tuple[np.ndarray, object]:
    """(best [S], res with its leaves [S, C, ...] reduced to [S, ...]): per row the start whose result
    is the shortest deliverable one (SUCCESS or STALLED: at rest, feasible, on the skill; the
    optimality label does not rank, so a start near the optimality threshold cannot flip the
    choice), else the one with the largest min_constraint.  res: a result pytree with `status`,
    `length` and `min_constraint` (e.g. `TaskPathResult`), host-side."""
    st, L, h = (np.asarray(a) for a in (res.status, res.length, res.min_constraint))
    ok = np.isin(st, DELIVERABLE)
    best = np.where(ok.any(1), np.argmin(np.where(ok, L, np.inf), 1), np.argmax(h, 1))
    take = lambda a: np.asarray(a)[np.arange(a.shape[0]), best]  # noqa: E731
    return best, jax.tree_util.tree_map(take, res)
