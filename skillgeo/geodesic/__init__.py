"""Geodesics on learnt manifolds: unconstrained (II-B), constrained (II-C, Algorithm 1), reaching."""

from skillgeo.geodesic.constrained import ConstrainedResult, clearance, constrained_geodesic
from skillgeo.geodesic.geodesic import GeodesicResult, geodesic
from skillgeo.geodesic.reach import ProjectResult, ReachResult, project, reach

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
