"""skillgeo: learn skill manifolds from demonstrations, generate (constrained) geodesics on them.

Havoutis & Ramamoorthy, "Constrained geodesic trajectory generation on learnt
skill manifolds", IROS 2010; LSML after Dollar et al. 2007.
"""

from skillgeo.geodesics import (
    ConstrainedResult,
    GeodesicResult,
    ProjectResult,
    ReachResult,
    clearance,
    constrained_geodesic,
    geodesic,
    project,
    reach,
)
from skillgeo.manifold import (
    FitDiagnostics,
    FitOptions,
    GraphInfo,
    TangentModel,
    fit,
    load,
    neighborhood_graph,
    projector,
    save,
    tangent,
    tangent_basis,
)
from skillgeo.compile_cache import use_compilation_cache
from skillgeo.parallel import batch_mesh, shard_batch, sharded
from skillgeo.status import Status, explain

__version__ = "0.1.0"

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
    "batch_mesh",
    "shard_batch",
    "sharded",
    "Status",
    "explain",
    "use_compilation_cache",
]
