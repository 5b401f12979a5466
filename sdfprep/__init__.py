"""sdfprep: pose-aligned signed-distance training data for hand-object reconstruction.

The geometry engine (CPU only, no OpenGL):

* :func:`signed_distance` / :class:`MeshSDF` -- exact point-to-triangle distance, negative
  inside, with the sign method chosen per mesh from its topology;
* :func:`sample_sdf` -- the reference 2 x 20,000-point sampling of a hand-object pair, in a
  jointly normalised frame, distances stored in metres;
* :func:`double_sided_test` / :class:`DoubleSidedCache` -- the non-watertight-mesh filter by
  ray casting, cached by mesh content;
* :func:`contact_measures` -- mesh-mesh and vertex-vertex distance, intersection, penetration;
* :func:`pin_threads` -- one native thread per process for multi-process builds.

Units are metres; signed distances are negative inside (:data:`SIGN_CONVENTION`).
Native libraries (open3d, embreex, python-fcl, point-cloud-utils) are imported on first use.
"""

from .errors import (
    ConfigError,
    DatasetError,
    MeshError,
    MissingDependencyError,
    ModelFileError,
    SdfprepError,
    error_context,
)
from .geometry.contact import (
    ContactResult,
    contact_measures,
    mesh_mesh_distance,
    vertex_vertex_distance,
)
from .geometry.double_sided import (
    DoubleSidedCache,
    DoubleSidedConfig,
    DoubleSidedResult,
    double_sided_test,
)
from .geometry.mesh import MeshTopology, mesh_hash, mesh_topology
from .geometry.sampling import (
    Normalisation,
    SamplingConfig,
    SdfSamples,
    joint_normalisation,
    sample_sdf,
)
from .geometry.signed import MeshSDF, SignedDistanceResult, choose_sign_method, signed_distance
from .threads import pin_threads
from .tolerances import SIGN_CONVENTION

__version__ = "0.1.0"

__all__ = [
    "ConfigError", "ContactResult", "DatasetError", "DoubleSidedCache", "DoubleSidedConfig",
    "DoubleSidedResult", "MeshError", "MeshSDF", "MeshTopology", "MissingDependencyError",
    "ModelFileError", "Normalisation", "SIGN_CONVENTION", "SamplingConfig",
    "SdfSamples", "SdfprepError", "SignedDistanceResult", "choose_sign_method",
    "contact_measures", "double_sided_test", "error_context", "joint_normalisation", "mesh_hash",
    "mesh_mesh_distance", "mesh_topology", "pin_threads", "sample_sdf", "signed_distance",
    "vertex_vertex_distance", "__version__",
]
