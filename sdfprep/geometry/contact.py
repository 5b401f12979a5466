"""Hand-object contact measures, in metres.

* ``mesh_distance``: minimum distance between the two triangle meshes (python-fcl, exact
  triangle-triangle distance over BVHs); 0 when they intersect or one contains the other.
  This is the paper's definition of "hand and object more than 5 mm apart".
* ``vertex_distance``: minimum distance between hand vertices and object vertices (KD-tree);
  what the released DexYCB id lists were filtered with (``cKDTree(hand).query(obj)``). It is
  always >= ``mesh_distance``.
* ``intersecting``: whether the two solids overlap: a hand triangle intersects an object
  triangle (fcl collide), or one mesh lies entirely inside the other.
* ``penetration_depth``: the deepest hand vertex inside the object (its distance to the
  object's surface), 0 when no hand vertex is inside: the usual hand-object penetration measure
  (ObMan, Hasson et al. 2019). fcl's mesh-mesh distance is 0 for any overlap, so the depth
  comes from sdfprep's signed distance instead.
* ``object_penetration_depth``: the same with the roles swapped (object vertices in the hand).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from .._optional import require
from .mesh import as_mesh_arrays
from .signed import MeshSDF


@dataclass(frozen=True)
class ContactResult:
    """Contact measures of a hand-object pair (metres); see the module doc."""

    mesh_distance: float
    vertex_distance: float
    intersecting: bool
    penetration_depth: float
    object_penetration_depth: float

    def as_dict(self) -> dict:
        return asdict(self)


def _bvh(vertices: np.ndarray, faces: np.ndarray):
    fcl = require("fcl")
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(vertices, faces)
    model.endModel()
    return fcl.CollisionObject(model, fcl.Transform())


def mesh_mesh_distance(hand_vertices, hand_faces, object_vertices, object_faces
                       ) -> tuple[float, bool]:
    """Minimum triangle-mesh distance (metres) and whether the meshes intersect.

    Both meshes are shifted by a common centre before being handed to fcl, so its internal
    arithmetic works on small coordinates.
    """
    fcl = require("fcl")
    hv, hf = as_mesh_arrays(hand_vertices, hand_faces, "hand")
    ov, of = as_mesh_arrays(object_vertices, object_faces, "object")
    centre = 0.5 * (np.minimum(hv.min(0), ov.min(0)) + np.maximum(hv.max(0), ov.max(0)))
    a, b = _bvh(hv - centre, hf), _bvh(ov - centre, of)
    cres = fcl.CollisionResult()
    fcl.collide(a, b, fcl.CollisionRequest(), cres)
    if cres.is_collision:
        return 0.0, True
    dres = fcl.DistanceResult()
    d = fcl.distance(a, b, fcl.DistanceRequest(), dres)
    return float(max(d, 0.0)), False


def vertex_vertex_distance(hand_vertices, object_vertices) -> float:
    """Minimum hand-vertex to object-vertex distance (metres), by KD-tree."""
    tree = cKDTree(np.asarray(hand_vertices, np.float64))
    d, _ = tree.query(np.asarray(object_vertices, np.float64), k=1)
    return float(d.min())


def contact_measures(hand_vertices, hand_faces, object_vertices, object_faces,
                     hand_sdf: MeshSDF | None = None, object_sdf: MeshSDF | None = None,
                     threads: int | None = None) -> ContactResult:
    """All contact measures of a hand-object pair.

    Parameters
    ----------
    hand_vertices, object_vertices : (V, 3) array_like of float
        Metres, same frame.
    hand_faces, object_faces : (F, 3) array_like of int
    hand_sdf, object_sdf : MeshSDF, optional
        Prebuilt signed-distance structures of the same meshes, reused for penetration.
    """
    hand_sdf = hand_sdf or MeshSDF(hand_vertices, hand_faces, name="hand")
    object_sdf = object_sdf or MeshSDF(object_vertices, object_faces, name="object")
    mesh_d, intersecting = mesh_mesh_distance(hand_sdf.vertices, hand_sdf.faces,
                                              object_sdf.vertices, object_sdf.faces)
    vert_d = vertex_vertex_distance(hand_sdf.vertices, object_sdf.vertices)
    if intersecting:
        hand_in_obj = object_sdf.query(hand_sdf.vertices, threads).distance
        obj_in_hand = hand_sdf.query(object_sdf.vertices, threads).distance
        pen = float(max(0.0, -hand_in_obj.min()))
        open_ = float(max(0.0, -obj_in_hand.min()))
    else:  # disjoint surfaces: one may still contain the other entirely
        pen = open_ = 0.0
        if object_sdf.query(hand_sdf.vertices[:1], threads).distance[0] < 0:
            pen = float(-object_sdf.query(hand_sdf.vertices, threads).distance.min())
        if hand_sdf.query(object_sdf.vertices[:1], threads).distance[0] < 0:
            open_ = float(-hand_sdf.query(object_sdf.vertices, threads).distance.min())
        if pen > 0 or open_ > 0:  # containment: the solids overlap without touching surfaces
            mesh_d, intersecting = 0.0, True
    return ContactResult(mesh_d, vert_d, intersecting, pen, open_)
