"""Reading mesh files into plain arrays, without trimesh's processing.

OBJ files are read by the same parser the builds use
(:func:`sdfprep.datasets.shapenet.parse_obj`), so ``inspect-mesh`` reports on exactly the mesh
a build would sign (same vertices, same twin faces, same content hash). Other formats go
through trimesh with ``process=False``, which keeps the file's vertex order and duplicates
(texture seams), so face indices stay aligned with what the file says. Faces are int64
(ObMan's official reader casts to int16, which wraps above 32,767 vertices).
"""

from __future__ import annotations

import os

import numpy as np

from .errors import MeshError
from .geometry.mesh import as_mesh_arrays


def load_mesh_file(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Load a triangle mesh file (OBJ, PLY, OFF, STL, GLB ...).

    Returns
    -------
    vertices : (V, 3) float64, in the file's unit
    faces : (F, 3) int64

    Raises
    ------
    MeshError
        Missing or unreadable file, no triangles, or an invalid mesh.
    DatasetError
        An OBJ file that cannot be parsed (the builds' parser).
    """
    import trimesh

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MeshError(f"{path}: mesh file not found")
    if path.lower().endswith(".obj"):
        from .datasets.shapenet import parse_obj

        return parse_obj(path)
    try:
        loaded = trimesh.load(path, process=False, force="mesh", skip_materials=True)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise MeshError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from exc
    v = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))))
    f = np.asarray(getattr(loaded, "faces", np.zeros((0, 3), np.int64)), dtype=np.int64)
    return as_mesh_arrays(v, f, path)
