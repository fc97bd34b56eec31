"""Geodesics on learnt manifolds: unconstrained (II-B), constrained (II-C, Algorithm 1), reaching.

Every loop is a solver (`init / step / terminate / finish`) run by `skillgeo.geodesics.driver.solve`.
"""

from skillgeo.geodesics.algorithm1 import Algorithm1, ConstrainedResult, clearance
from skillgeo.geodesics.constrained import ConstrainedGeodesic, constrained_geodesic, constrained_path, constrained_paths
from skillgeo.geodesics.driver import Solver, solve
from skillgeo.geodesics.reaching import Project, ProjectResult, Reach, ReachResult, project, project_point, reach, reach_pose
from skillgeo.geodesics.stick_shorten import GeodesicResult, StickShorten
from skillgeo.geodesics.unconstrained import geodesic, geodesic_path, geodesic_paths

__all__ = [
    "Algorithm1",
    "ConstrainedGeodesic",
    "ConstrainedResult",
    "GeodesicResult",
    "Project",
    "ProjectResult",
    "Reach",
    "ReachResult",
    "Solver",
    "StickShorten",
    "clearance",
    "constrained_geodesic",
    "constrained_path",
    "constrained_paths",
    "geodesic",
    "geodesic_path",
    "geodesic_paths",
    "project",
    "project_point",
    "reach",
    "reach_pose",
    "solve",
]
