"""Reference manifolds with known geodesics for the anchored-geodesic tests (issue 16).

Each class samples the manifold, maps points to the true surface (for off-surface distances) and
gives true geodesic distances from its own coordinates and metric, never from skillgeo."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize


class Cylinder:
    """Radius 1, angle theta in [0, turns * 2 pi], height z in [0, 1]; geodesics unroll: sqrt(dtheta^2 + dz^2)."""

    D, d = 3, 2

    def __init__(self, turns: float = 0.75):
        self.tmax = turns * 2 * np.pi

    def sample(self, rng, n, margin=0.0):
        th = rng.uniform(margin, self.tmax - margin, n)
        z = rng.uniform(margin, 1 - margin, n)
        return np.stack([np.cos(th), np.sin(th), z], 1), np.stack([th, z], 1)

    def distance_to_surface(self, X):
        return np.abs(np.hypot(X[..., 0], X[..., 1]) - 1.0)

    def geodesic_length(self, ua, ub):
        return np.hypot(ua[:, 0] - ub[:, 0], ua[:, 1] - ub[:, 1])

    def tangent(self, u):
        th = u[:, 0]
        return np.stack([np.stack([-np.sin(th), np.cos(th), 0 * th], 1), np.tile([0, 0, 1.0], (len(u), 1))], 2)


class TorusPatch:
    """Torus with radii R (tube centre) and r (tube), patch phi in [0, pi] around the axis and theta in
    [-pi/2, pi/2] around the tube (the outer half: positive Gaussian curvature); metric
    ds^2 = (R + r cos theta)^2 dphi^2 + r^2 dtheta^2.  True geodesics: a discretised energy
    minimisation (400 segments) in (phi, theta) with scipy's L-BFGS, started from the straight line."""

    D, d = 3, 2

    def __init__(self, R: float = 1.0, r: float = 0.45):
        self.R, self.r = R, r
        self.lo, self.hi = np.array([0.0, -np.pi / 2]), np.array([np.pi, np.pi / 2])

    def embed(self, u):
        ph, th = u[..., 0], u[..., 1]
        rho = self.R + self.r * np.cos(th)
        return np.stack([rho * np.cos(ph), rho * np.sin(ph), self.r * np.sin(th)], -1)

    def sample(self, rng, n, margin=0.0):
        u = rng.uniform(self.lo + margin, self.hi - margin, (n, 2))
        return self.embed(u), u

    def distance_to_surface(self, X):
        rho = np.hypot(X[..., 0], X[..., 1])
        return np.abs(np.hypot(rho - self.R, X[..., 2]) - self.r)

    def tangent(self, u):
        ph, th = u[:, 0], u[:, 1]
        e1 = np.stack([-np.sin(ph), np.cos(ph), 0 * ph], 1)
        e2 = np.stack([-np.sin(th) * np.cos(ph), -np.sin(th) * np.sin(ph), np.cos(th)], 1)
        return np.stack([e1, e2], 2)

    def _length(self, u):
        du = np.diff(u, axis=0)
        th = 0.5 * (u[1:, 1] + u[:-1, 1])
        return np.sum(np.sqrt(((self.R + self.r * np.cos(th)) * du[:, 0]) ** 2 + (self.r * du[:, 1]) ** 2))

    def geodesic_length(self, ua, ub, m: int = 400):
        return self.geodesics(ua, ub, m)[0]

    def geodesics(self, ua, ub, m: int = 400):
        """(lengths [k], paths [k, m + 1, 2] in (phi, theta)) of the true geodesics from ua to ub."""
        out, paths = [], []
        for a, b in zip(ua, ub):
            t = np.linspace(0, 1, m + 1)[1:-1, None]
            x0 = (a + t * (b - a)).ravel()

            def energy(x):
                u = np.concatenate([a[None], x.reshape(-1, 2), b[None]])
                du = np.diff(u, axis=0)
                th = 0.5 * (u[1:, 1] + u[:-1, 1])
                w = (self.R + self.r * np.cos(th)) ** 2
                e = np.sum(w * du[:, 0] ** 2 + self.r**2 * du[:, 1] ** 2) * m
                # gradient (midpoint rule in theta)
                g = np.zeros_like(u)
                gdu = 2 * m * np.stack([w * du[:, 0], self.r**2 * du[:, 1]], 1)
                g[1:] += gdu
                g[:-1] -= gdu
                dw = -2 * (self.R + self.r * np.cos(th)) * self.r * np.sin(th) * 0.5 * du[:, 0] ** 2 * m
                g[1:, 1] += dw
                g[:-1, 1] += dw
                return e, g[1:-1].ravel()

            res = minimize(energy, x0, jac=True, method="L-BFGS-B", options=dict(maxiter=20000, gtol=1e-12, ftol=1e-15))
            paths.append(np.concatenate([a[None], res.x.reshape(-1, 2), b[None]]))
            out.append(self._length(paths[-1]))
        return np.asarray(out), np.asarray(paths)

    def inside(self, u, tol: float = 0.0):
        """[...] bool: coordinates u [..., 2] within the patch (by tol radians)."""
        return np.all((u >= self.lo - tol) & (u <= self.hi + tol), axis=-1)


class CircleProduct:
    """A flat 4-torus patch: the product of 4 circles of radii rho_k (angles in [0, span]) in R^8,
    zero-padded to R^12 and rotated by a fixed random orthogonal matrix; geodesic distance
    sqrt(sum_k rho_k^2 dtheta_k^2) (the product metric is flat)."""

    D, d = 12, 4

    def __init__(self, rho=(0.5, 0.6, 0.7, 0.8), span: float = 1.2, seed: int = 7):
        self.rho = np.asarray(rho)
        self.span = span
        q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(12, 12)))
        self.rot = q

    def embed(self, u):
        c, s = self.rho * np.cos(u), self.rho * np.sin(u)
        x = np.concatenate([np.stack([c, s], -1).reshape(u.shape[:-1] + (8,)), np.zeros(u.shape[:-1] + (4,))], -1)
        return x @ self.rot.T

    def sample(self, rng, n, margin=0.0):
        u = rng.uniform(margin, self.span - margin, (n, 4))
        return self.embed(u), u

    def distance_to_surface(self, X):
        y = X @ self.rot
        pairs = y[..., :8].reshape(y.shape[:-1] + (4, 2))
        radial = np.linalg.norm(pairs, axis=-1) - self.rho
        return np.sqrt(np.sum(radial**2, -1) + np.sum(y[..., 8:] ** 2, -1))

    def geodesic_length(self, ua, ub):
        return np.sqrt(np.sum((self.rho * (ua - ub)) ** 2, -1))

    def tangent(self, u):
        T = np.zeros(u.shape[:1] + (12, 4))
        for k in range(4):
            v = np.zeros(u.shape[:1] + (12,))
            v[:, 2 * k], v[:, 2 * k + 1] = -np.sin(u[:, k]), np.cos(u[:, k])
            T[:, :, k] = v @ self.rot.T
        return T
