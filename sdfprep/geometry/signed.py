"""Signed distance from points to a triangle mesh, NEGATIVE INSIDE.

Magnitude: the exact Euclidean distance to the nearest triangle of the mesh as given (the
triangle soup; for overlapping parts internal faces count, as in every per-mesh SDF sampler),
found by a float64 search (:class:`~sdfprep.geometry.distance.CertifiedDistance`).

Sign: from the *single-sided* mesh (:func:`sdfprep.geometry.twins.single_sided`): twin
triangles (ShapeNet's two-sided faces) reduced to one copy each, turned towards what an
outside viewer sees. The method is chosen per mesh from that mesh's topology
(:func:`choose_sign_method`):

``"ray_winding"``
    The mesh is closed and consistently oriented (after merging bit-identical vertices), and
    no two of its parts have faces in a common plane (a ray crossing two coincident faces
    reports one hit, which would miscount). Its
    winding number is an integer, computed exactly by signed ray crossings; inside means
    winding >= 1. Right for a single watertight body, for overlapping closed parts (a mug
    whose handle pierces the body: ray *parity* calls the overlap outside, the winding number
    says 2) and for self-intersecting closed meshes (MANO fingers pressed together). An
    inward-oriented closed mesh (negative volume) is handled by flipping the crossings.
``"patched_winding"``
    An open mesh that is otherwise clean (manifold, consistently oriented, holes bounded by
    simple loops): inside is defined as generalised winding number > 0.5, computed EXACTLY
    as the winding number of the mesh closed by a fan patch over every hole (signed ray
    crossings, an integer) minus the patches' own winding number (solid angles of the few
    patch triangles; see :class:`~sdfprep.geometry.winding.PatchedWinding`).
``"fast_winding"``
    Anything else (non-manifold edges, inconsistent orientation, coplanar parts): inside
    is defined as generalised winding number > 0.5, computed with a fast hierarchical
    approximation and recomputed exactly for every point where the approximation lies
    within 0.25 of the threshold (libigl's hierarchical exact winding number).
``"exact_winding"``
    On request only: exact winding numbers for every point, O(points x faces).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, MeshError
from ..tolerances import POINT_BATCH, WINDING_INSIDE_THRESHOLD, WINDING_RAYS
from .distance import CertifiedDistance, TriangleScene, spatial_order
from .mesh import MeshTopology, as_mesh_arrays, face_cross, mesh_topology
from .twins import single_sided
from .winding import (
    PatchedWinding,
    exact_winding_numbers,
    fast_winding_numbers,
    ray_winding_numbers,
)

log = logging.getLogger(__name__)

SIGN_METHODS = ("auto", "ray_winding", "patched_winding", "fast_winding", "exact_winding")


def choose_sign_method(topology: MeshTopology) -> str:
    """The signing method sdfprep uses for a mesh of this topology (see the module doc).

    "patched_winding" is the choice for an open mesh that is otherwise clean; if its holes
    turn out not to be simple loops, :class:`MeshSDF` falls back to "fast_winding".
    """
    if topology.coplanar_part_faces == 0 and topology.nonmanifold_edges == 0 \
            and topology.misoriented_edges == 0:
        return "ray_winding" if topology.boundary_edges == 0 else "patched_winding"
    return "fast_winding"


@dataclass(frozen=True)
class SignedDistanceResult:
    """Signed distances of query points to one mesh.

    Attributes
    ----------
    distance : (N,) float64
        Signed distance, negative inside, in the mesh's unit (metres in sdfprep).
    triangle : (N,) int64
        Index of the nearest triangle of the mesh.
    winding : (N,) float64
        Winding number used for the sign.
    method : str
        The sign method used ("ray_winding", "patched_winding", "fast_winding" or
        "exact_winding").
    n_exact : int
        Points whose winding number was computed exactly (fast_winding refinement).
    """

    distance: np.ndarray
    triangle: np.ndarray
    winding: np.ndarray
    method: str
    n_exact: int = 0


class MeshSDF:
    """A mesh prepared for repeated signed-distance queries (BVHs and topology built once).

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Metres, any frame; query points must be in the same frame.
    faces : (F, 3) array_like of int
    method : {"auto", "ray_winding", "patched_winding", "fast_winding", "exact_winding"}
        "auto" picks by the topology of the single-sided mesh (:func:`choose_sign_method`).
        Forcing "ray_winding" on a mesh that is not closed raises
        :class:`~sdfprep.errors.ConfigError`.
    name : str
        For messages.

    Attributes
    ----------
    single : SingleSided
        The mesh reduced to one oriented triangle per position triple
        (:func:`sdfprep.geometry.twins.single_sided`): what the sign is computed from.
    twins : TwinReport
        What the reduction found (twin sets, reoriented and dropped faces).
    topology : MeshTopology
        Of the single-sided mesh.

    Raises
    ------
    MeshError
        If the mesh is empty, has NaNs, bad indices or only zero-area triangles, or (never
        seen) the twin reduction leaves no face to sign with.

    Notes
    -----
    Distances are to the mesh as given (one copy of each twin set: the same point set) and
    certified (:class:`~sdfprep.geometry.distance.CertifiedDistance`); triangle indices are
    the caller's. Signs come from the single-sided mesh: a ShapeNet model stored with every
    triangle twice (winding number 0 everywhere as stored) is signed as the closed surface
    it is.
    """

    def __init__(self, vertices, faces, method: str = "auto", name: str = "mesh"):
        if method not in SIGN_METHODS:
            raise ConfigError(f"sign method must be one of {SIGN_METHODS}, got {method!r}")
        self.name = name
        self.vertices, self.faces = as_mesh_arrays(vertices, faces, name)
        self.single = single_sided(self.vertices, self.faces)
        self.twins = self.single.report
        sv, sf = self.single.vertices, self.single.sign_faces
        if len(sf) == 0:
            # Not met in the datasets, but it can be built (a doubled Moebius strip whose
            # visibility votes cancel, tests/test_geometry_contact_mutants.py); it used to
            # surface as an IndexError from the topology of an empty mesh.
            raise MeshError(f"{name}: the twin reduction left no face to compute signs from "
                            f"({self.twins})")
        self.topology = mesh_topology(sv, sf, welded=True)
        natural = choose_sign_method(self.topology)
        if method == "auto":
            method = natural
        elif method == "ray_winding" and natural != "ray_winding":
            raise ConfigError(
                f"{name}: 'ray_winding' needs a closed, consistently oriented mesh "
                f"({self.topology.boundary_edges} boundary, {self.topology.nonmanifold_edges} "
                f"non-manifold, {self.topology.misoriented_edges} misoriented edges, "
                f"{self.topology.coplanar_part_faces} faces coplanar with another part)"
            )
        self._patched = None
        if method == "patched_winding":
            self._patched = PatchedWinding.build(sv, sf)
            if self._patched is None:
                log.debug("%s: holes are not simple loops or their patches are coplanar with "
                          "mesh faces; using fast_winding", name)
                method = "fast_winding"
        self.method = method
        self._sign_vertices, self._sign_faces = sv, sf
        self.face_normals = face_cross(sv, sf)
        # An inward-oriented closed mesh has winding -1 inside: flip the crossings.
        self._orientation = -1 if (self.topology.is_closed and self.topology.volume < 0) else 1
        self._scene = None
        self._distance = CertifiedDistance(sv, self.single.distance_faces)
        log.debug(
            "%s: %d faces (%d twin sets, %d reoriented, %d dropped), closed=%s, "
            "components=%d, sign method %s", name, len(self.faces), self.twins.twin_sets,
            self.twins.reoriented_faces, self.twins.dropped_faces, self.topology.is_closed,
            self.topology.components, method,
        )

    @property
    def scene(self) -> TriangleScene:
        """Ray-query BVH of the single-sided mesh (built on first use)."""
        if self._scene is None:
            self._scene = TriangleScene(self._sign_vertices, self._sign_faces)
        return self._scene

    def winding(self, points: np.ndarray, threads: int | None = None) -> tuple[np.ndarray, int]:
        """Winding numbers (N,) float64 of ``points`` by this mesh's method, and n_exact."""
        if len(self._sign_faces) == 0:  # nothing left to enclose anything
            return np.zeros(len(points)), 0
        if self.method == "ray_winding":
            w = ray_winding_numbers(
                self.scene, self.face_normals * self._orientation, points, WINDING_RAYS, threads
            )
            return w.astype(np.float64), 0
        if self.method == "patched_winding":
            return self._patched(points, WINDING_RAYS, threads)
        if self.method == "fast_winding":
            return fast_winding_numbers(self._sign_vertices, self._sign_faces, points)
        return exact_winding_numbers(self._sign_vertices, self._sign_faces, points), len(points)

    def query(self, points, threads: int | None = None, refine: bool = True,
              presorted: bool = False) -> SignedDistanceResult:
        """Signed distances of ``points`` (N, 3) to the mesh; batched to bound memory.

        Distances are always the certified float64 ones; ``refine`` is accepted for
        compatibility and has no effect (it used to choose float32 closest points).
        ``presorted=True`` says the points are already in
        :func:`~sdfprep.geometry.distance.spatial_order` (skips sorting them again).
        """
        p = np.ascontiguousarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {p.shape}")
        n = len(p)
        dist = np.empty(n)
        tri = np.empty(n, np.int64)
        wind = np.empty(n)
        n_exact = 0
        for s in range(0, n, POINT_BATCH):
            # queried along a space-filling curve (cache locality), results put back in order
            m = min(POINT_BATCH, n - s)
            order = s + (np.arange(m) if presorted else spatial_order(p[s : s + m]))
            q = p[order]
            d, t, _ = self._distance.query(q)
            w, k = self.winding(q, threads)
            n_exact += k
            dist[order] = np.where(w > WINDING_INSIDE_THRESHOLD, -d, d)
            tri[order] = self.single.distance_index[t]
            wind[order] = w
        return SignedDistanceResult(dist, tri, wind, self.method, n_exact)


def signed_distance(
    vertices,
    faces,
    points,
    method: str = "auto",
    threads: int | None = None,
    return_details: bool = False,
):
    """Signed distance from points to a triangle mesh, negative inside.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Mesh vertices, metres (any unit works; the result is in the same unit).
    faces : (F, 3) array_like of int
        Triangles, 0-based indices (uint32, int16, ... accepted).
    points : (N, 3) array_like of float
        Query points in the same frame as ``vertices``.
    method : {"auto", "ray_winding", "patched_winding", "fast_winding", "exact_winding"}
        How the sign is decided; "auto" chooses per mesh (see :mod:`sdfprep.geometry.signed`).
    threads : int, optional
        Threads for the native queries; default the process setting of
        :func:`sdfprep.pin_threads` (0 = all cores).
    return_details : bool
        Return a :class:`SignedDistanceResult` (distance, nearest triangle, winding number,
        method used) instead of the bare array.

    Returns
    -------
    (N,) float64 or SignedDistanceResult
        Exact Euclidean point-to-triangle distance, negative inside.
    """
    result = MeshSDF(vertices, faces, method=method).query(points, threads)
    return result if return_details else result.distance
