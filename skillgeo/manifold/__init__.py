"""Skill-manifold learning: neighbourhood graph, RBF tangent model, LSML fit, file I/O."""

from skillgeo.manifold.lsml import FitOptions, fit
from skillgeo.manifold.graph import GraphInfo, neighborhood_graph
from skillgeo.manifold.io import load, save
from skillgeo.manifold.model import FitDiagnostics, TangentModel, projector, tangent, tangent_basis

__all__ = [
    "FitDiagnostics",
    "FitOptions",
    "GraphInfo",
    "TangentModel",
    "fit",
    "load",
    "neighborhood_graph",
    "projector",
    "save",
    "tangent",
    "tangent_basis",
]
