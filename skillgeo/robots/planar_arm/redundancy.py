"""Global redundancy resolution ``q*(x)`` of the planar arm (paper, section III-A) and its metrics.

``q*(x) = argmin ||w * q - q_c||^2  s.t.  f(q) = x``: a dense scan of the one-dimensional feasible
curve plus Newton on the Lagrange (KKT) conditions (3 links, global), multi-start SLSQP otherwise;
``dq*/dx`` by the implicit function theorem; distance to and optimality gap on the true manifold.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from skillgeo.robots.planar_arm.arm import (
    PlanarArm, check_q, check_x, cost, fk_np, kinematics_np, wrap_angles,
)

__all__ = ["solve_redundancy", "redundancy_jacobian", "kkt_newton", "ift_jacobian", "manifold_error",
           "optimality_gap"]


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
    q1 = wrap_angles(q1)
    q3 = wrap_angles(phi - q1 - q2)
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


def kkt_newton(arm: PlanarArm, x: np.ndarray, q0: np.ndarray, iters: int = 40, tol: float = 1e-11):
    """Newton on the Lagrange conditions, batched.

    Solves ``2 W (W q - q_c) + J(q)^T lam = 0``, ``f(q) - x = 0`` (``W = diag w``)
    for ``x [m,2]`` from ``q0 [m,n]``. Returns ``(q [m,n], lam [m,2], ok [m])``.
    """
    l = np.asarray(arm.lengths)
    w = np.asarray(arm.w)
    qc = np.asarray(arm.q_c)
    n = q0.shape[-1]
    q = q0.copy()
    f, J, _ = kinematics_np(l, q)
    g = 2 * w * (w * q - qc)
    JJt = J @ np.swapaxes(J, -1, -2) + 1e-12 * np.eye(2)
    lam = -np.linalg.solve(JJt, (J @ g[..., None]))[..., 0]
    done = np.zeros(len(q), bool)
    for _ in range(iters):
        f, J, H = kinematics_np(l, q)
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
    res = np.linalg.norm(fk_np(l, q) - x, axis=-1)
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
        qp, _, ok = kkt_newton(arm, xr, cand.reshape(-1, 3))
        qp = wrap_angles(qp)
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
                    "fun": lambda q: fk_np(l, q) - xi,
                    "jac": lambda q: kinematics_np(l, q)[1],
                }],
                method="SLSQP",
                options={"maxiter": 500, "ftol": 1e-14},
            )
            qr, _, ok = kkt_newton(arm, xi[None], r.x[None])
            qr = wrap_angles(qr[0])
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
    check_x(x)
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
    check_x(x)
    xa = np.asarray(x, np.float64).reshape(-1, 2)
    q = solve_redundancy(arm, xa) if q is None else np.asarray(q, np.float64).reshape(-1, arm.n_links)
    q, lam, _ = kkt_newton(arm, xa, q)
    return ift_jacobian(arm, q, lam)


def ift_jacobian(arm, q, lam):
    """``dq*/dx [m, n, 2]`` at KKT points ``q [m, n]`` with multipliers ``lam [m, 2]`` (see
    :func:`redundancy_jacobian`; ``q, lam`` from :func:`kkt_newton`)."""
    l = np.asarray(arm.lengths)
    w = np.asarray(arm.w)
    n = q.shape[-1]
    _, J, H = kinematics_np(l, q)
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
    check_q(arm, q)
    qa = np.asarray(q, np.float64)
    flat = qa.reshape(-1, arm.n_links)
    x = fk_np(np.asarray(arm.lengths), flat)
    x = x * np.minimum(1.0, arm.reach / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300))
    qs = solve_redundancy(arm, x)
    return np.linalg.norm(wrap_angles(flat - qs), axis=-1).reshape(qa.shape[:-1])


def optimality_gap(arm: PlanarArm, q) -> np.ndarray:
    """``cost(q) - cost(q*(f(q)))`` ``[...]`` (>= 0 up to round-off; ``q`` wrapped to ``(-pi, pi]`` first)."""
    check_q(arm, q)
    qa = wrap_angles(np.asarray(q, np.float64))
    flat = qa.reshape(-1, arm.n_links)
    x = fk_np(np.asarray(arm.lengths), flat)
    x = x * np.minimum(1.0, arm.reach / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-300))
    qs = solve_redundancy(arm, x)
    return (cost(arm, flat) - cost(arm, qs)).reshape(qa.shape[:-1])


