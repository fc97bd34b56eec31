r"""Three-link planar arm, its redundancy-resolution manifold and ground truth.

Paper, section III ("Experiments on a robotic arm"): a planar arm of three
hinge-coupled links of length 1/3 (task space: the plane, joint space: R^3).
Section III-A fixes the redundancy resolution that defines the skill manifold

.. math::

    q^*(x) = \arg\min_q \|w \odot q - q_c\|^2 \quad \text{s.t.}\quad f(q) = x,

with :math:`w = (4, 2, 1)`, :math:`q_c = 0`, and :math:`f` the forward
kinematics. Training data are task points drawn in the upper half disc
(:math:`-1 \le x \le 1`, :math:`0 \le y \le 1`) and mapped through
:math:`q^*`; the manifold is the surface :math:`\{q^*(x)\}` over that half disc.

Contents
--------
* :class:`PlanarArm`, :func:`fk`, :func:`joint_positions` (JAX; jit/vmap/grad).
* :func:`cost`, :func:`solve_redundancy` (numpy/scipy ground-truth solver).
* :func:`sample_task_points`, :func:`reference_surface` (data, visual trimesh).
* :func:`true_geodesic_length`, :func:`true_geodesic_lengths` (geodesics on the
  true manifold, independent of any learnt model).
* :func:`manifold_error`, :func:`optimality_gap` (metrics).

Conventions
-----------
* Joint angles are relative (``q[i]`` is the angle of link ``i`` w.r.t. link
  ``i-1``; link 0 w.r.t. the +x axis) and are reported in ``(-pi, pi]``.
  The cost is evaluated on these raw values. With the default ``q_c = 0`` this
  representative is exactly the one nearest to the comfort pose, so the
  restricted problem equals the problem over all of R^3. The wrapped cost is a
  minimum of smooth parabolas (a concave kink at ``+-pi``), so a minimiser never
  sits on a wrap boundary except in non-generic ties; all polishing is done on a
  smooth branch and the result is wrapped afterwards. For ``q_c != 0`` the
  ``(-pi, pi]`` convention is kept (cost then depends on the chosen chart).
* Global optimality of :func:`solve_redundancy` is guaranteed (up to the scan
  resolution, then Newton-polished to machine precision) **only for 3 links**;
  other link counts use a multi-start SLSQP local solver.
* Domain margin: task points are drawn with ``|x| <= 0.98 * reach`` by default;
  at ``|x| = reach`` the arm is fully stretched, the Jacobian is singular and
  ``dq*/dx`` blows up like ``(reach - |x|)^{-1/2}``.
* On the x axis (``y = 0``) the mirror symmetry ``q -> -q`` of the cost makes the
  argmin non-unique (``q*`` and ``-q*`` both optimal, apart from the fully
  stretched point). We break the tie by continuity from the open upper half
  plane (limit ``y -> 0+``), so ``q*`` is continuous on the closed half disc.
  Measured on a 1/64 grid (|x| <= 0.98): no branch jump anywhere; the largest
  difference quotient ``||dq*|| / ||dx|| ~ 21`` occurs near ``x = (1/3, 0)``
  (link 3 folded back, ``q3 ~ 3``); it grows only towards full stretch.
* Geodesics: rotating the stretched arm about the base is cheap in joint space
  (only ``q1`` moves), so long geodesics ride the rim ``|x| = R`` of the patch;
  their length therefore depends on the radius margin ``R``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse
import scipy.sparse.csgraph
import scipy.spatial

__all__ = [
    "PlanarArm",
    "fk",
    "joint_positions",
    "cost",
    "solve_redundancy",
    "manifold_error",
    "optimality_gap",
    "sample_task_points",
    "reference_surface",
    "ReferenceSurface",
    "GeodesicResult",
    "true_geodesic_length",
    "true_geodesic_lengths",
    "redundancy_jacobian",
]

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


def _check_q(arm: PlanarArm, q, name: str = "q"):
    shape = np.shape(q)
    if len(shape) == 0 or shape[-1] != arm.n_links:
        raise ValueError(f"{name} must have shape [..., {arm.n_links}] (n_links={arm.n_links}), got shape {shape}")


def _check_x(x, name: str = "x"):
    shape = np.shape(x)
    if len(shape) == 0 or shape[-1] != 2:
        raise ValueError(f"{name} must have shape [..., 2] (planar task points), got shape {shape}")


def _wrap(a):
    """Wrap angles to ``(-pi, pi]`` (numpy)."""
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
    _check_q(arm, q)
    q = jnp.asarray(q)
    l = jnp.asarray(arm.lengths, dtype=q.dtype if jnp.issubdtype(q.dtype, jnp.floating) else None)
    Q = jnp.cumsum(q, axis=-1)
    seg = l[..., :, None] * jnp.stack([jnp.cos(Q), jnp.sin(Q)], axis=-1)  # [..., n, 2]
    pts = jnp.cumsum(seg, axis=-2)
    zero = jnp.zeros_like(pts[..., :1, :])
    return jnp.concatenate([zero, pts], axis=-2)


def fk(arm: PlanarArm, q) -> jax.Array:
    """Forward kinematics ``f(q)``: end-effector position ``[..., 2]`` for ``q [..., n_links]``."""
    _check_q(arm, q)
    q = jnp.asarray(q)
    l = jnp.asarray(arm.lengths, dtype=q.dtype if jnp.issubdtype(q.dtype, jnp.floating) else None)
    Q = jnp.cumsum(q, axis=-1)
    return jnp.stack([jnp.sum(l * jnp.cos(Q), axis=-1), jnp.sum(l * jnp.sin(Q), axis=-1)], axis=-1)


def cost(arm: PlanarArm, q):
    """Redundancy cost ``||w * q - q_c||^2`` (section III-A), shape ``[...]`` for ``q [..., n_links]``.

    Uses jax.numpy for JAX inputs (jit/grad friendly), numpy (float64) otherwise.
    """
    _check_q(arm, q)
    xp = jnp if isinstance(q, jax.Array) else np
    q = xp.asarray(q)
    w = xp.asarray(arm.w)
    qc = xp.asarray(arm.q_c)
    return xp.sum((w * q - qc) ** 2, axis=-1)


# --------------------------------------------------------------------------- #
# numpy kinematics for the solver (float64)
# --------------------------------------------------------------------------- #
def _fk_np(l: np.ndarray, q: np.ndarray) -> np.ndarray:
    Q = np.cumsum(q, axis=-1)
    return np.stack([np.sum(l * np.cos(Q), -1), np.sum(l * np.sin(Q), -1)], -1)


def _kin_np(l: np.ndarray, q: np.ndarray):
    """fk ``[m,2]``, Jacobian ``[m,2,n]`` and constraint Hessians ``[m,2,n,n]``.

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


# --------------------------------------------------------------------------- #
# Redundancy resolution
# --------------------------------------------------------------------------- #
def _branch_configs(l, x, phi, sign):
    """Closed-form 3-link IK for end-effector approach angle ``phi``.

    Wrist ``p = x - l3 (cos phi, sin phi)``, then 2-link IK with elbow ``sign``.
    Shapes: ``x [m,1,2]``, ``phi [m,M]`` -> ``q [m,M,3]``, feasibility ``[m,M]``.
    """
    l1, l2, l3 = l
    px = x[..., 0] - l3 * np.cos(phi)
    py = x[..., 1] - l3 * np.sin(phi)
    r2 = px * px + py * py
    c2 = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    feas = np.abs(c2) <= 1.0 + 1e-12
    q2 = sign * np.arccos(np.clip(c2, -1.0, 1.0))
    q1 = np.arctan2(py, px) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    q1 = _wrap(q1)
    q3 = _wrap(phi - q1 - q2)
    return np.stack([q1, q2, q3], -1), feas


def _scan3(arm: PlanarArm, x: np.ndarray, n_scan: int, n_cand: int):
    """Dense 1-D global scan of the feasible curve; returns ``n_cand`` candidates ``[m,K,3]``.

    The feasible set ``{q : f(q) = x}`` is a closed curve, parameterised by the
    approach angle ``phi`` on the two elbow branches. The admissible ``phi`` lie
    in ``|phi - atan2(x)| <= d`` with ``cos d = (|x|^2 + l3^2 - (l1+l2)^2) / (2|x| l3)``;
    we sample ``phi = atan2(x) + d sin(s)`` so samples cluster at the folds
    (fully stretched elbow) where the two branches join. Candidates are the
    ``n_cand`` lowest local minima of the scanned cost along the curve.
    """
    l = np.asarray(arm.lengths)
    l3 = l[2]
    rho = np.linalg.norm(x, axis=-1)
    theta = np.arctan2(x[:, 1], x[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        cd = (rho**2 + l3**2 - (l[0] + l[1]) ** 2) / (2 * rho * l3)
    cd = np.where(rho > 1e-300, cd, -2.0)
    full = cd <= -1.0
    d = np.where(full, np.pi, np.arccos(np.clip(cd, -1.0, 1.0)))
    s = np.linspace(-np.pi / 2, np.pi / 2, n_scan)
    lin = np.linspace(-np.pi, np.pi, n_scan, endpoint=False)
    off = np.where(full[:, None], lin[None, :], d[:, None] * np.sin(s)[None, :])
    phi = theta[:, None] + off  # [m, M]
    qa, fa = _branch_configs(l, x[:, None, :], phi, +1.0)
    qb, fb = _branch_configs(l, x[:, None, :], phi[:, ::-1], -1.0)
    qs = np.concatenate([qa, qb], 1)  # closed curve ordering [m, 2M, 3]
    feas = np.concatenate([fa, fb], 1)
    c = np.where(feas, cost(arm, qs), np.inf)
    is_min = (c <= np.roll(c, 1, 1)) & (c <= np.roll(c, -1, 1)) & np.isfinite(c)
    cm = np.where(is_min, c, np.inf)
    k = min(n_cand, cm.shape[1])
    idx = np.argpartition(cm, k - 1, axis=1)[:, :k]
    best = np.argmin(c, axis=1)
    idx = np.where(np.isfinite(np.take_along_axis(cm, idx, 1)), idx, best[:, None])
    cand = np.take_along_axis(qs, idx[..., None], 1)
    return cand, np.take_along_axis(c, idx, 1)


def _kkt_newton(arm: PlanarArm, x: np.ndarray, q0: np.ndarray, iters: int = 40, tol: float = 1e-11):
    """Newton on the Lagrange conditions, batched.

    Solves ``2 W (W q - q_c) + J(q)^T lam = 0``, ``f(q) - x = 0`` (``W = diag w``)
    for ``x [m,2]`` from ``q0 [m,n]``. Returns ``(q [m,n], lam [m,2], ok [m])``.
    """
    l = np.asarray(arm.lengths)
    w = np.asarray(arm.w)
    qc = np.asarray(arm.q_c)
    n = q0.shape[-1]
    q = q0.copy()
    f, J, _ = _kin_np(l, q)
    g = 2 * w * (w * q - qc)
    JJt = J @ np.swapaxes(J, -1, -2) + 1e-12 * np.eye(2)
    lam = -np.linalg.solve(JJt, (J @ g[..., None]))[..., 0]
    done = np.zeros(len(q), bool)
    for _ in range(iters):
        f, J, H = _kin_np(l, q)
        g = 2 * w * (w * q - qc)
        r1 = g + np.einsum("mkn,mk->mn", J, lam)
        r2 = f - x
        K = np.zeros((len(q), n + 2, n + 2))
        K[:, :n, :n] = 2 * np.diag(w * w) + np.einsum("mk,mkij->mij", lam, H)
        K[:, :n, n:] = np.swapaxes(J, -1, -2)
        K[:, n:, :n] = J
        rhs = -np.concatenate([r1, r2], -1)
        try:
            step = np.linalg.solve(K, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.stack([np.linalg.lstsq(Ki, ri, rcond=None)[0] for Ki, ri in zip(K, rhs)])
        dq = step[:, :n]
        nrm = np.linalg.norm(dq, axis=-1, keepdims=True)
        scale = np.minimum(1.0, 0.5 / np.maximum(nrm, 1e-300))  # trust region on q
        q = np.where(done[:, None], q, q + scale * dq)
        lam = np.where(done[:, None], lam, lam + scale * step[:, n:])
        done |= nrm[:, 0] < tol  # quadratic convergence: the next step would be ~tol^2
        if done.all():
            break
    res = np.linalg.norm(_fk_np(l, q) - x, axis=-1)
    ok = np.isfinite(q).all(-1) & (res < 1e-11)
    return q, lam, ok


def _solve3(arm: PlanarArm, x: np.ndarray, n_scan: int, n_cand: int, chunk: int = 1024):
    out = np.empty((len(x), 3))
    for a in range(0, len(x), chunk):
        xb = x[a : a + chunk]
        m = len(xb)
        cand, cc = _scan3(arm, xb, n_scan, n_cand)  # [m,K,3]
        K = cand.shape[1]
        xr = np.repeat(xb, K, axis=0)
        qp, _, ok = _kkt_newton(arm, xr, cand.reshape(-1, 3))
        qp = _wrap(qp)
        cp = cost(arm, qp)
        # polishing must not increase the cost noticeably (else it slid to a saddle/other branch)
        cp = np.where(ok & (cp <= cc.reshape(-1) + 1e-6), cp, np.inf).reshape(m, K)
        qp = qp.reshape(m, K, 3)
        best = np.argmin(cp, axis=1)
        qb = qp[np.arange(m), best]
        bad = ~np.isfinite(cp[np.arange(m), best])
        if bad.any():  # fall back to the best exact-constraint scan candidate
            qb[bad] = cand[bad, np.argmin(cc[bad], axis=1)]
        # tie-break on the x axis by continuity from y > 0 (mirror symmetry q -> -q)
        cbest = cp[np.arange(m), best]
        near_axis = np.abs(xb[:, 1]) < 1e-7
        if near_axis.any():
            ties = np.isfinite(cp) & (cp <= cbest[:, None] + 1e-10)
            multi = near_axis & (ties.sum(1) > 1)
            if multi.any():
                xu = xb[multi].copy()
                xu[:, 1] = 1e-5
                qu = _solve3(arm, xu, n_scan, n_cand)
                dist = np.linalg.norm(qp[multi] - qu[:, None, :], axis=-1)
                dist = np.where(ties[multi], dist, np.inf)
                qb[multi] = qp[multi][np.arange(multi.sum()), np.argmin(dist, 1)]
        out[a : a + m] = qb
    return out


def _solve_slsqp(arm: PlanarArm, x: np.ndarray, n_starts: int, seed: int):
    l = np.asarray(arm.lengths)
    w = np.asarray(arm.w)
    qc = np.asarray(arm.q_c)
    n = arm.n_links
    rng = np.random.default_rng(seed)
    out = np.empty((len(x), n))
    for i, xi in enumerate(x):
        best, bestc = None, np.inf
        starts = [np.zeros(n) + 0.1] + list(rng.uniform(-np.pi, np.pi, (n_starts - 1, n)))
        for s0 in starts:
            r = scipy.optimize.minimize(
                lambda q: float(np.sum((w * q - qc) ** 2)),
                s0,
                jac=lambda q: 2 * w * (w * q - qc),
                constraints=[{
                    "type": "eq",
                    "fun": lambda q: _fk_np(l, q) - xi,
                    "jac": lambda q: _kin_np(l, q)[1],
                }],
                method="SLSQP",
                options={"maxiter": 500, "ftol": 1e-14},
            )
            qr, _, ok = _kkt_newton(arm, xi[None], r.x[None])
            qr = _wrap(qr[0])
            c = float(cost(arm, qr))
            if ok[0] and c < bestc:
                best, bestc = qr, c
        if best is None:
            raise ValueError(f"x[{i}]={xi} could not be reached (|x| <= reach={arm.reach}?)")
        out[i] = best
    return out


def solve_redundancy(arm: PlanarArm, x, *, n_scan: int = 512, n_cand: int = 3,
                     n_starts: int = 16, seed: int = 0) -> np.ndarray:
    r"""Ground-truth redundancy resolution ``q*(x)`` (section III-A), batched.

    ``q*(x) = argmin ||w * q - q_c||^2  s.t.  f(q) = x``, angles in ``(-pi, pi]``.

    3 links (global): dense scan of the one-dimensional feasible curve
    (approach angle ``phi`` x two elbow branches, ``2 * n_scan`` samples; see
    ``_scan3``), then Newton on the Lagrange (KKT) conditions from the
    ``n_cand`` best local minima of the scan; the best polished candidate is
    returned. The constraint holds to ~1e-16.
    Other link counts: multi-start SLSQP + KKT Newton polish (local only; global
    optimality not guaranteed).

    Args:
      arm: the arm.
      x: task points ``[m, 2]`` (or ``[2]``), with ``|x| <= reach``.
    Returns:
      ``q [m, n_links]`` (``[n_links]`` for a single point), float64 numpy.
    """
    _check_x(x)
    xa = np.asarray(x, dtype=np.float64)
    single = xa.ndim == 1
    xa = xa.reshape(-1, 2)
    if not np.isfinite(xa).all():
        raise ValueError("x must be finite")
    rho = np.linalg.norm(xa, axis=-1)
    if np.any(rho > arm.reach * (1 + 1e-12)):
        raise ValueError(f"x has points outside the reach radius {arm.reach} (max |x| = {rho.max():.6g}), shape {xa.shape}")
    if arm.n_links == 3:
        q = _solve3(arm, xa, n_scan, n_cand)
    else:
        q = _solve_slsqp(arm, xa, n_starts, seed)
    return q[0] if single else q


def redundancy_jacobian(arm: PlanarArm, x, q=None) -> np.ndarray:
    r"""``dq*/dx`` ``[m, n_links, 2]`` by the implicit function theorem.

    Differentiating the Lagrange conditions ``K [dq; dlam] = [0; I_2]`` with
    ``K = [[2 W^2 + sum_k lam_k d2f_k, J^T], [J, 0]]``. Pass ``q = q*(x)`` to
    skip the solve. Used for the induced metric ``g(x) = Jq*^T Jq*``.
    """
    _check_x(x)
    xa = np.asarray(x, np.float64).reshape(-1, 2)
    q = solve_redundancy(arm, xa) if q is None else np.asarray(q, np.float64).reshape(-1, arm.n_links)
    q, lam, _ = _kkt_newton(arm, xa, q)
    return _ift_jac(arm, q, lam)


def _ift_jac(arm, q, lam):
    l = np.asarray(arm.lengths)
    w = np.asarray(arm.w)
    n = q.shape[-1]
    _, J, H = _kin_np(l, q)
    K = np.zeros((len(q), n + 2, n + 2))
    K[:, :n, :n] = 2 * np.diag(w * w) + np.einsum("mk,mkij->mij", lam, H)
    K[:, :n, n:] = np.swapaxes(J, -1, -2)
    K[:, n:, :n] = J
    rhs = np.zeros((n + 2, 2))
    rhs[n:] = np.eye(2)
    Z = np.linalg.solve(K, np.broadcast_to(rhs, K.shape[:1] + rhs.shape))
    return Z[:, :n, :]


# --------------------------------------------------------------------------- #
# Metrics
# --------------------------------------------------------------------------- #
def manifold_error(arm: PlanarArm, q) -> np.ndarray:
    """Distance to the true manifold along the fibre: ``||q - q*(f(q))||``, shape ``[...]``.

    The difference is taken on wrapped angles (``(-pi, pi]``), so ``q`` and
    ``q + 2 pi k`` give the same error.
    """
    _check_q(arm, q)
    qa = np.asarray(q, np.float64)
    flat = qa.reshape(-1, arm.n_links)
    x = _fk_np(np.asarray(arm.lengths), flat)
    x = x * np.minimum(1.0, arm.reach / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300))
    qs = solve_redundancy(arm, x)
    return np.linalg.norm(_wrap(flat - qs), axis=-1).reshape(qa.shape[:-1])


def optimality_gap(arm: PlanarArm, q) -> np.ndarray:
    """``cost(q) - cost(q*(f(q)))`` ``[...]`` (>= 0 up to round-off; ``q`` wrapped to ``(-pi, pi]`` first)."""
    _check_q(arm, q)
    qa = _wrap(np.asarray(q, np.float64))
    flat = qa.reshape(-1, arm.n_links)
    x = _fk_np(np.asarray(arm.lengths), flat)
    x = x * np.minimum(1.0, arm.reach / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300))
    qs = solve_redundancy(arm, x)
    return (cost(arm, flat) - cost(arm, qs)).reshape(qa.shape[:-1])


# --------------------------------------------------------------------------- #
# Data
# --------------------------------------------------------------------------- #
def _rng_from(key_or_seed) -> np.random.Generator:
    if isinstance(key_or_seed, (int, np.integer)):
        return np.random.default_rng(int(key_or_seed))
    try:  # JAX PRNG key (new-style or raw uint32[2])
        seed = int(jax.random.randint(key_or_seed, (), 0, 2**31 - 1))
    except Exception as e:  # pragma: no cover
        raise ValueError(f"key_or_seed must be an int or a jax PRNG key, got {key_or_seed!r}") from e
    return np.random.default_rng(seed)


def sample_task_points(key_or_seed, n: int, arm: PlanarArm = PlanarArm(), *,
                       max_radius_frac: float = 0.98, min_radius: float = 0.0,
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Random task points in the upper half disc and their ``q*`` (section III-A data).

    Points are uniform in ``{(x, y): y >= 0, min_radius <= |(x,y)| <= max_radius_frac * reach}``
    (for the default arm: inside ``[-1, 1] x [0, 1]``), by rejection sampling.
    The default margin ``0.98`` keeps away from the fully stretched (singular)
    boundary where ``dq*/dx`` is unbounded; use ``1.0`` for the paper's full disc.

    Returns:
      ``(x [n, 2], q [n, n_links])`` float64.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not 0 < max_radius_frac <= 1:
        raise ValueError(f"max_radius_frac must be in (0, 1], got {max_radius_frac}")
    rng = _rng_from(key_or_seed)
    R = max_radius_frac * arm.reach
    pts = np.empty((0, 2))
    while len(pts) < n:
        c = rng.uniform([-R, 0.0], [R, R], size=(2 * n + 16, 2))
        r = np.linalg.norm(c, axis=-1)
        pts = np.concatenate([pts, c[(r <= R) & (r >= min_radius)]])
    x = pts[:n]
    return x, solve_redundancy(arm, x) if n else np.empty((0, arm.n_links))


class ReferenceSurface(NamedTuple):
    """Visual trimesh of the true manifold (section III-A).

    x: task points ``[m, 2]`` (data first, then dense); q: ``q*(x)`` ``[m, n_links]``;
    triangles: vertex indices ``[t, 3]``; is_data: ``[m]`` bool (the first ``n_data``).
    """

    x: np.ndarray
    q: np.ndarray
    triangles: np.ndarray
    is_data: np.ndarray


def reference_surface(arm: PlanarArm = PlanarArm(), n_dense: int = 900, seed: int = 0, *,
                      n_data: int = 100, max_radius_frac: float = 0.98,
                      alpha: float = 2.5) -> ReferenceSurface:
    """``n_data`` data points + ``n_dense`` dense points, Delaunay-triangulated in task space.

    Triangles are dropped when their longest task-space edge exceeds
    ``alpha * median edge length`` (removes the long slivers along the hull
    of the sampled half disc), or when their centroid leaves the half disc.
    """
    x, q = sample_task_points(seed, n_data + n_dense, arm, max_radius_frac=max_radius_frac)
    tri = scipy.spatial.Delaunay(x).simplices
    e = np.stack([np.linalg.norm(x[tri[:, i]] - x[tri[:, (i + 1) % 3]], axis=-1) for i in range(3)], -1)
    emax = e.max(-1)
    cen = x[tri].mean(1)
    keep = (emax <= alpha * np.median(e)) & (cen[:, 1] >= 0) & (np.linalg.norm(cen, axis=-1) <= arm.reach)
    is_data = np.zeros(len(x), bool)
    is_data[:n_data] = True
    return ReferenceSurface(x, q, tri[keep], is_data)


# --------------------------------------------------------------------------- #
# True geodesics
# --------------------------------------------------------------------------- #
class GeodesicResult(NamedTuple):
    """length: converged joint-space length; x_path ``[N, 2]``; q_path ``[N, n_links]``;
    graph_length: Dijkstra length on the task grid (initialisation)."""

    length: float
    x_path: np.ndarray
    q_path: np.ndarray
    graph_length: float


class _Grid(NamedTuple):
    x: np.ndarray
    q: np.ndarray
    graph: scipy.sparse.csr_matrix
    tree: scipy.spatial.cKDTree
    radius: float


@functools.lru_cache(maxsize=8)
def _task_grid(arm: PlanarArm, h: float, max_radius_frac: float) -> _Grid:
    """Cached task-space grid of the half disc, its ``q*`` and a 16-connected graph.

    Edge weights are joint-space chords ``||q*(x_u) - q*(x_v)||``.
    """
    R = max_radius_frac * arm.reach
    k = int(np.ceil(R / h))
    ii, jj = np.meshgrid(np.arange(-k, k + 1), np.arange(0, k + 1), indexing="ij")
    xy = np.stack([ii, jj], -1).reshape(-1, 2) * h
    inside = np.linalg.norm(xy, axis=-1) <= R + 1e-12
    ij = np.stack([ii, jj], -1).reshape(-1, 2)[inside]
    xy = xy[inside]
    q = solve_redundancy(arm, xy)
    index = -np.ones((2 * k + 1, k + 1), int)
    index[ij[:, 0] + k, ij[:, 1]] = np.arange(len(ij))
    offs = [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]
    rows, cols, vals = [], [], []
    for di, dj in offs:
        a = ij[:, 0] + k + di
        b = ij[:, 1] + dj
        ok = (a >= 0) & (a <= 2 * k) & (b >= 0) & (b <= k)
        nb = np.full(len(ij), -1)
        nb[ok] = index[a[ok], b[ok]]
        src = np.nonzero(nb >= 0)[0]
        dst = nb[src]
        rows.append(src)
        cols.append(dst)
        vals.append(np.linalg.norm(q[src] - q[dst], axis=-1) + 1e-15)
    rows, cols, vals = map(np.concatenate, (rows, cols, vals))
    G = scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(len(xy), len(xy))).tocsr()
    return _Grid(xy, q, G, scipy.spatial.cKDTree(xy), R)


def _local_qstar(arm: PlanarArm, grid: _Grid, x: np.ndarray):
    """``q*(x)`` and ``dq*/dx`` ``[m,n,2]`` by KKT Newton warm-started at the nearest grid node.

    Exact (to the Newton tolerance) and consistent with the global solver inside
    the half disc, where ``q*`` is smooth and the grid is fine.
    """
    _, nn = grid.tree.query(x)
    q, lam, ok = _kkt_newton(arm, x, grid.q[nn])
    if not ok.all():  # fall back to the global solver
        bad = ~ok
        q[bad] = solve_redundancy(arm, x[bad])
        q[bad], lam[bad], _ = _kkt_newton(arm, x[bad], q[bad])
    # continuity guard: Newton must stay on the branch of the grid node
    far = np.linalg.norm(_wrap(q - grid.q[nn]), axis=-1) > 0.5
    if far.any():
        q[far] = solve_redundancy(arm, x[far])
        q[far], lam[far], _ = _kkt_newton(arm, x[far], q[far])
    return q, _ift_jac(arm, q, lam)


def _clamp(x, R):
    r = np.linalg.norm(x, axis=-1, keepdims=True)
    s = np.minimum(1.0, R / np.maximum(r, 1e-300))
    return x * s


def _refine(arm, grid, x_path, tol=1e-10, max_iter=300):
    """Minimise the discrete energy ``E = sum_i ||q*(x_{i+1}) - q*(x_i)||^2`` over interior ``x_i``.

    Levenberg-Marquardt on the residuals ``r_i = q*(x_{i+1}) - q*(x_i)`` with the
    exact ``dq*/dx`` (IFT). The Gauss-Newton matrix is block tridiagonal (2x2
    blocks), solved as a banded SPD system. The path is kept on the half-disc
    patch: ``y >= 0`` by an active set (variables on the bound whose gradient
    points outwards are frozen) plus clipping, ``|x| <= R`` by radial projection
    (the induced metric blows up towards full stretch, so this rarely binds).
    """
    R = grid.radius
    xa, xb = x_path[0], x_path[-1]
    qa = _local_qstar(arm, grid, xa[None])[0][0]
    qb = _local_qstar(arm, grid, xb[None])[0][0]
    m = len(x_path) - 2

    def project(xi):
        xi = xi.copy()
        xi[:, 1] = np.maximum(xi[:, 1], 0.0)
        return _clamp(xi, R)

    def energy(xi):
        q, Jq = _local_qstar(arm, grid, xi)
        d = np.diff(np.concatenate([qa[None], q, qb[None]]), axis=0)
        return float(np.sum(d * d)), q, Jq, d

    xi = project(x_path[1:-1])
    E, q, Jq, d = energy(xi)
    mu = 1e-6
    for _ in range(max_iter):
        # local frames: on the rim |x| = R use (radial, tangential) coordinates
        rad = np.linalg.norm(xi, axis=-1)
        u = xi / np.maximum(rad, 1e-300)[:, None]
        B = np.broadcast_to(np.eye(2), (m, 2, 2)).copy()
        g0 = np.einsum("mnk,mn->mk", Jq, d[:-1] - d[1:])
        rim = (rad >= R * (1 - 1e-9)) & (np.einsum("mk,mk->m", g0, u) < 0)  # descent points outwards
        B[rim] = np.stack([u[rim], np.stack([-u[rim, 1], u[rim, 0]], -1)], -1)
        Jt = Jq @ B
        g = np.einsum("mnk,mn->mk", Jt, d[:-1] - d[1:]).reshape(-1)  # (1/2) dE/dz
        Dg = np.einsum("mnk,mnj->mkj", Jt, Jt)  # J_i^T J_i
        Off = -np.einsum("mnk,mnj->mkj", Jt[:-1], Jt[1:])  # block (i, i+1)
        # dense-in-band assembly: upper banded form with bandwidth 3
        nv = 2 * m
        ab = np.zeros((4, nv))
        diag = 2 * Dg
        scale = np.maximum(np.einsum("mkk->mk", diag).reshape(-1), 1e-12)
        ab[3] = np.einsum("mkk->mk", diag).reshape(-1) + mu * scale
        ab[2, 1::2] = diag[:, 0, 1]  # (2i, 2i+1)
        ab[2, 2::2] = Off[:, 1, 0]  # (2i+1, 2i+2)
        ab[1, 2::2] = Off[:, 0, 0]  # (2i, 2i+2)
        ab[1, 3::2] = Off[:, 1, 1]  # (2i+1, 2i+3)
        ab[0, 3::2] = Off[:, 0, 1]  # (2i, 2i+3)
        # active set for y >= 0
        act = np.zeros(nv, bool)
        act[0::2] = rim
        act[1::2] = ~rim & (xi[:, 1] <= 0.0) & (g.reshape(m, 2)[:, 1] > 0)
        rhs = -g.copy()
        if act.any():
            for k in range(1, 4):  # zero couplings of frozen variables
                ab[3 - k, k:][act[:-k] | act[k:]] = 0.0
            ab[3, act] = 1.0
            rhs[act] = 0.0
        try:
            dx = scipy.linalg.solveh_banded(ab, rhs)
        except np.linalg.LinAlgError:
            mu *= 10
            continue
        xn = project(xi + np.einsum("mkj,mj->mk", B, dx.reshape(m, 2)))
        En, qn, Jqn, dn = energy(xn)
        if En <= E:
            step = np.max(np.abs(xn - xi))
            dE = E - En
            xi, E, q, Jq, d = xn, En, qn, Jqn, dn
            mu = max(mu / 4, 1e-12)
            if step < tol or dE <= 1e-16 * E:
                break
        else:
            mu *= 8
            if mu > 1e8:
                break
    x_full = np.concatenate([xa[None], xi, xb[None]])
    q_full = np.concatenate([qa[None], q, qb[None]])
    return x_full, q_full


def _resample(x_poly: np.ndarray, q_poly: np.ndarray, N: int) -> np.ndarray:
    """Resample a task polyline to ``N`` points, uniformly in joint-space arc length."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q_poly, axis=0), axis=-1))])
    if s[-1] <= 0:
        return np.repeat(x_poly[:1], N, 0)
    t = np.linspace(0, s[-1], N)
    return np.stack([np.interp(t, s, x_poly[:, k]) for k in range(2)], -1)


def _geodesic_task(arm, x_a, x_b, n_points, grid_h, max_radius_frac, init="dijkstra"):
    grid = _task_grid(arm, float(grid_h), float(max_radius_frac))
    R = grid.radius
    for nm, xx in (("x_start", x_a), ("x_end", x_b)):
        if xx[1] < -1e-9 or np.linalg.norm(xx) > R * (1 + 1e-9):
            raise ValueError(f"{nm}={xx} (fk of the joint point) is outside the half-disc domain "
                             f"(y >= 0, |x| <= {R:.6g}); shape {np.shape(xx)}")
    x_a = np.array([x_a[0], max(x_a[1], 0.0)])
    x_b = np.array([x_b[0], max(x_b[1], 0.0)])
    _, (ia, ib) = grid.tree.query(np.stack([x_a, x_b]))
    if init == "dijkstra":
        _, pred = scipy.sparse.csgraph.dijkstra(grid.graph, directed=False, indices=ia, return_predecessors=True)
        path = [ib]
        while path[-1] != ia:
            path.append(pred[path[-1]])
            if path[-1] < 0:  # pragma: no cover
                raise RuntimeError("task grid graph is disconnected")
        path = path[::-1]
        xp = np.concatenate([x_a[None], grid.x[path[1:-1]], x_b[None]]) if len(path) > 2 else np.stack([x_a, x_b])
        qp = np.concatenate([_local_qstar(arm, grid, x_a[None])[0], grid.q[path[1:-1]],
                             _local_qstar(arm, grid, x_b[None])[0]]) if len(path) > 2 else \
            _local_qstar(arm, grid, np.stack([x_a, x_b]))[0]
        graph_len = float(np.sum(np.linalg.norm(np.diff(qp, axis=0), axis=-1)))
    else:  # straight task-space segment
        t = np.linspace(0, 1, 4 * n_points)[:, None]
        xp = (1 - t) * x_a + t * x_b
        qp = _local_qstar(arm, grid, xp)[0]
        graph_len = float("nan")
    x0 = _resample(xp, qp, n_points)
    xf, qf = _refine(arm, grid, x0)
    length = float(np.sum(np.linalg.norm(np.diff(qf, axis=0), axis=-1)))
    return GeodesicResult(length, xf, qf, graph_len)


def true_geodesic_length(arm: PlanarArm, q_start, q_end, *, n_points: int = 128, grid_h: float = 1.0 / 64,
                         max_radius_frac: float = 0.98, atol: float | None = 1e-6,
                         init: str = "dijkstra") -> GeodesicResult:
    r"""Geodesic between two manifold points on the true manifold ``{q*(x)}`` (half-disc patch).

    The manifold is the graph of ``x -> q*(x)`` over the task half disc, with
    induced metric ``g(x) = Jq*(x)^T Jq*(x)``, ``Jq* = dq*/dx`` (implicit
    function theorem). Steps: (1) Dijkstra on a cached 16-connected task grid
    (spacing ``grid_h``) with joint-space chord edge weights; (2) resample the
    path to ``n_points`` (uniform joint arc length); (3) minimise the discrete
    energy ``sum_i ||q*(x_{i+1}) - q*(x_i)||^2`` over the interior task points
    (L-BFGS-B, path kept inside ``y >= 0, |x| <= max_radius_frac * reach``).
    The reported length is ``sum_i ||q_{i+1} - q_i||`` of the optimised path
    (a polyline inscribed in the manifold; error O(n_points^-2)).

    Args:
      q_start, q_end: joint points ``[n_links]`` on the manifold (``||q - q*(f(q))|| <= atol``
        unless ``atol`` is None; the path endpoints are ``q*(f(q))``).
    Returns:
      :class:`GeodesicResult` (``x_path [n_points, 2]``, ``q_path [n_points, n_links]``).
    """
    if arm.n_links != 3:
        raise ValueError(f"true_geodesic_length needs a 3-link arm (global q*), got n_links={arm.n_links}")
    qs = np.asarray(q_start, np.float64)
    qe = np.asarray(q_end, np.float64)
    for nm, qq in (("q_start", qs), ("q_end", qe)):
        if qq.shape != (arm.n_links,):
            raise ValueError(f"{nm} must have shape [{arm.n_links}], got shape {qq.shape}")
    if n_points < 3:
        raise ValueError(f"n_points must be >= 3, got {n_points}")
    if atol is not None:
        err = manifold_error(arm, np.stack([qs, qe]))
        if np.any(err > atol):
            raise ValueError(f"q_start/q_end are not on the manifold: ||q - q*(f(q))|| = {err} > atol={atol}")
    l = np.asarray(arm.lengths)
    return _geodesic_task(arm, _fk_np(l, qs), _fk_np(l, qe), n_points, grid_h, max_radius_frac, init)


def true_geodesic_lengths(arm: PlanarArm, q_starts, q_ends, **kw) -> tuple[np.ndarray, list[GeodesicResult]]:
    """Batch of :func:`true_geodesic_length`: ``q_starts, q_ends [m, n_links]`` -> ``(lengths [m], results)``."""
    qa = np.asarray(q_starts, np.float64)
    qb = np.asarray(q_ends, np.float64)
    if qa.ndim != 2 or qa.shape != qb.shape or qa.shape[1] != arm.n_links:
        raise ValueError(f"q_starts and q_ends must both have shape [m, {arm.n_links}], got {qa.shape} and {qb.shape}")
    res = [true_geodesic_length(arm, a, b, **kw) for a, b in zip(qa, qb)]
    return np.array([r.length for r in res]), res
