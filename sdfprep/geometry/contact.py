"""Hand-object contact measures, in metres, and the contact rule of every filter.

* ``mesh_distance``: minimum distance between the two triangle meshes (python-fcl, exact
  triangle-triangle distance over BVHs); 0 when they intersect or one contains the other.
  This is the paper's definition of "hand and object more than 5 mm apart".
* ``vertex_distance``: minimum distance between hand vertices and object vertices (KD-tree);
  what the released DexYCB id lists were filtered with (``cKDTree(hand).query(obj)``). It is
  always >= the fcl distance of the surfaces; containment does not change it.
* ``intersecting``: whether the two solids overlap: a hand triangle intersects an object
  triangle (fcl collide), or one mesh lies entirely inside the other.
* ``penetration_depth``: the deepest hand vertex inside the object (its distance to the
  object's surface), 0 when no hand vertex is inside: the usual hand-object penetration measure
  (ObMan, Hasson et al. 2019). fcl's mesh-mesh distance is 0 for any overlap, so the depth
  comes from sdfprep's signed distance instead.
* ``object_penetration_depth``: the same with the roles swapped (object vertices in the hand).

The contact decision is made in one place, so that every caller keeps the same samples:
:func:`contact_distances` measures a pair (fcl collide, then fcl distance and the containment
test :func:`contains_point` only when the surfaces do not intersect) and
:func:`in_contact` decides: the rule's distance (:func:`contact_distance`) <= the threshold.
The build (:func:`contact_measures`, called by ``sdfprep.pipeline.sample.process_sample``)
and the DexYCB dry run (``DexYCBReader.hand_object_distances``, called by
``sdfprep.datasets.dexycb.count_filters``) both go through it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from .._optional import require
from ..errors import ConfigError
from ..tolerances import WINDING_INSIDE_THRESHOLD
from .mesh import as_mesh_arrays
from .signed import MeshSDF
from .twins import SingleSided, single_sided
from .winding import exact_winding_numbers

#: The contact rules: which distance :func:`contact_distance` compares with the threshold.
CONTACT_RULES = ("mesh", "vertex")


def contact_distance(rule: str, mesh_distance: float, vertex_distance: float) -> float:
    """The distance a contact rule compares with the threshold (metres).

    Parameters
    ----------
    rule : {"mesh", "vertex"}
        "mesh": the mesh-to-mesh distance, 0 for overlapping solids (containment included);
        "vertex": the vertex-to-vertex distance.
    mesh_distance, vertex_distance : float
        Metres, as measured by :func:`contact_distances`.

    Raises
    ------
    ConfigError
        Unknown rule.
    """
    if rule == "mesh":
        return float(mesh_distance)
    if rule == "vertex":
        return float(vertex_distance)
    raise ConfigError(f"contact rule must be one of {CONTACT_RULES}, got {rule!r}")


def in_contact(rule: str, mesh_distance: float, vertex_distance: float,
               threshold: float) -> bool:
    """THE contact decision: the rule's distance is at most ``threshold`` metres.

    A NaN distance (never measured) is not in contact.
    """
    return contact_distance(rule, mesh_distance, vertex_distance) <= threshold


@dataclass(frozen=True)
class ContactDistances:
    """What the contact filter needs of a hand-object pair (see :func:`contact_distances`).

    Attributes
    ----------
    mesh_distance : float
        Metres: fcl's triangle-mesh distance of the surfaces, 0 when they intersect or when
        one solid contains the other.
    vertex_distance : float
        Metres: minimum hand-vertex to object-vertex distance.
    surfaces_intersect : bool
        A hand triangle intersects an object triangle (fcl collide).
    hand_in_object, object_in_hand : bool
        Containment without touching surfaces (:func:`contains_point` of one vertex of the
        enclosed mesh); tested only when the surfaces do not intersect, False otherwise.
    """

    mesh_distance: float
    vertex_distance: float
    surfaces_intersect: bool
    hand_in_object: bool
    object_in_hand: bool

    @property
    def intersecting(self) -> bool:
        """The solids overlap: crossing surfaces or containment."""
        return self.surfaces_intersect or self.hand_in_object or self.object_in_hand

    def distance(self, rule: str) -> float:
        """:func:`contact_distance` of this pair (metres)."""
        return contact_distance(rule, self.mesh_distance, self.vertex_distance)

    def in_contact(self, rule: str, threshold: float) -> bool:
        """:func:`in_contact` of this pair under ``rule`` and ``threshold`` (metres)."""
        return in_contact(rule, self.mesh_distance, self.vertex_distance, threshold)


@dataclass(frozen=True)
class ContactResult(ContactDistances):
    """All contact measures of a hand-object pair (metres); see the module doc.

    :class:`ContactDistances` plus the penetration depths (metres, >= 0) from the meshes'
    signed distances.
    """

    penetration_depth: float
    object_penetration_depth: float

    def as_dict(self) -> dict:
        return {**asdict(self), "intersecting": self.intersecting}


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
    hv, hf = as_mesh_arrays(hand_vertices, hand_faces, "hand")
    ov, of = as_mesh_arrays(object_vertices, object_faces, "object")
    return _fcl_distance(hv, hf, ov, of)


def _fcl_distance(hv: np.ndarray, hf: np.ndarray, ov: np.ndarray, of: np.ndarray
                  ) -> tuple[float, bool]:
    """:func:`mesh_mesh_distance` of meshes already checked by ``as_mesh_arrays``."""
    fcl = require("fcl")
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


def contains_point(vertices, faces, point, single: SingleSided | None = None) -> bool:
    """Whether the solid a mesh bounds contains a point: the containment test of contact.

    Inside means: ``point`` lies in the axis-aligned bounding box of ``vertices`` (closed
    box) and the exact generalised winding number of the mesh's single-sided form (twin
    faces reduced, :func:`~sdfprep.geometry.twins.single_sided`, what signed distances are
    signed from) has magnitude above :data:`~sdfprep.tolerances.WINDING_INSIDE_THRESHOLD`.
    For a closed mesh this is exactly "inside the solid", whichever way it is oriented (the
    winding number is an integer, non-zero inside the solid and 0 outside it, in particular
    outside the box, which only skips the sum); a soup is never said to contain a point
    outside its box.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Metres, the point's frame.
    faces : (F, 3) array_like of int
    point : (3,) array_like of float
        Metres.
    single : SingleSided, optional
        ``single_sided(vertices, faces)`` if already computed (a :class:`MeshSDF`'s
        ``single``); computed here only when the point is inside the box.

    Returns
    -------
    bool
    """
    v = np.asarray(vertices, np.float64)
    p = np.asarray(point, np.float64).reshape(3)
    if np.any(p < v.min(axis=0)) or np.any(p > v.max(axis=0)):
        return False
    if single is None:
        single = single_sided(*as_mesh_arrays(v, faces, "mesh"))
    if len(single.sign_faces) == 0:
        return False
    w = exact_winding_numbers(single.vertices, single.sign_faces, p[None])[0]
    return bool(abs(w) > WINDING_INSIDE_THRESHOLD)


def contact_distances(hand_vertices, hand_faces, object_vertices, object_faces,
                      hand_single: SingleSided | None = None,
                      object_single: SingleSided | None = None) -> ContactDistances:
    """Measure a hand-object pair for the contact filter (the one definition; module doc).

    fcl collide; when the surfaces do not intersect, fcl distance and the containment test
    (:func:`contains_point`) of the hand's vertex 0 in the object and the object's vertex 0
    in the hand: with disjoint surfaces a closed mesh lies entirely inside or entirely
    outside the other, so one vertex decides. Containment sets ``mesh_distance`` to 0.

    Parameters
    ----------
    hand_vertices, object_vertices : (V, 3) array_like of float
        Metres, same frame. The results are bit-identical for bit-identical inputs, so
        callers that must agree pass the same frame (the build and the dry run: the wrist
        frame, origin at MANO joint 0).
    hand_faces, object_faces : (F, 3) array_like of int
    hand_single, object_single : SingleSided, optional
        The meshes' single-sided forms if already computed (``MeshSDF.single``).

    Returns
    -------
    ContactDistances

    Raises
    ------
    MeshError
        Unusable mesh (empty, NaN, bad indices).
    """
    hv, hf = as_mesh_arrays(hand_vertices, hand_faces, "hand")
    ov, of = as_mesh_arrays(object_vertices, object_faces, "object")
    mesh_d, surfaces = _fcl_distance(hv, hf, ov, of)
    vert_d = vertex_vertex_distance(hv, ov)
    hand_in = obj_in = False
    if not surfaces:  # disjoint surfaces: one solid may still contain the other entirely
        hand_in = contains_point(ov, of, hv[0], object_single)
        obj_in = contains_point(hv, hf, ov[0], hand_single)
        if hand_in or obj_in:
            mesh_d = 0.0
    return ContactDistances(mesh_d, vert_d, surfaces, hand_in, obj_in)


def contact_measures(hand_vertices, hand_faces, object_vertices, object_faces,
                     hand_sdf: MeshSDF | None = None, object_sdf: MeshSDF | None = None,
                     threads: int | None = None) -> ContactResult:
    """All contact measures of a hand-object pair: :func:`contact_distances` and depths.

    Parameters
    ----------
    hand_vertices, object_vertices : (V, 3) array_like of float
        Metres, same frame.
    hand_faces, object_faces : (F, 3) array_like of int
    hand_sdf, object_sdf : MeshSDF, optional
        Prebuilt signed-distance structures of the same meshes, reused for the containment
        test (their single-sided forms) and the penetration depths.

    Returns
    -------
    ContactResult
        The depths are measured over every vertex of the enclosed mesh when the surfaces
        intersect or that mesh is contained, else 0.
    """
    hand_sdf = hand_sdf or MeshSDF(hand_vertices, hand_faces, name="hand")
    object_sdf = object_sdf or MeshSDF(object_vertices, object_faces, name="object")
    d = contact_distances(hand_sdf.vertices, hand_sdf.faces, object_sdf.vertices,
                          object_sdf.faces, hand_single=hand_sdf.single,
                          object_single=object_sdf.single)
    pen = open_ = 0.0
    if d.surfaces_intersect or d.hand_in_object:
        pen = float(max(0.0, -object_sdf.query(hand_sdf.vertices, threads).distance.min()))
    if d.surfaces_intersect or d.object_in_hand:
        open_ = float(max(0.0, -hand_sdf.query(object_sdf.vertices, threads).distance.min()))
    return ContactResult(d.mesh_distance, d.vertex_distance, d.surfaces_intersect,
                         d.hand_in_object, d.object_in_hand, pen, open_)
