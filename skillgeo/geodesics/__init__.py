"""Geodesics on learnt manifolds: unconstrained (II-B), constrained (II-C, Algorithm 1), reaching."""

from skillgeo.geodesics.constrained import ConstrainedResult, clearance, constrained_geodesic
from skillgeo.geodesics.unconstrained import GeodesicResult, geodesic
from skillgeo.geodesics.reaching import ProjectResult, ReachResult, project, reach

__all__ = [
    "ConstrainedResult",
    "GeodesicResult",
    "ProjectResult",
    "ReachResult",
    "clearance",
    "constrained_geodesic",
    "geodesic",
    "project",
    "reach",
]
