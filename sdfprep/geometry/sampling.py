"""SDF point sampling with the reference (DeepSDF / AlignSDF) parameters.

Per sample, hand and object are normalised JOINTLY (centre of the union's bounding box,
radius = max vertex distance from it x 1.03) and, for each mesh in that frame:

* 9,400 area-weighted surface points, each perturbed twice with isotropic Gaussian noise of
  sigma sqrt(0.005) = 0.0707 and sqrt(0.0005) = 0.0224 (normalised units): 18,800 points;
* 1,200 points uniform in the cube [-1, 1]^3;

20,000 points per mesh, 40,000 per sample (the reference drops points whose 11-neighbour sign
vote is not unanimous; sdfprep's signs are exact, so every point is kept and the count is fixed).
Every point gets its signed distance to the hand AND to the object, **in metres, negative
inside**, in the frame of the input meshes (the wrist frame in a build), the nearest hand
triangle, the mesh and noise level that produced it and, for surface-derived points, the
triangle it was drawn from (which is what the reference's part labels use).

Determinism: one ``numpy.random.Generator`` (PCG64) seeded with ``seed`` draws, in a fixed
order, hand then object; the geometric queries are deterministic, so a seed gives
bit-identical output.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..tolerances import (
    NOISE_SIGMAS,
    NORMALISATION_BUFFER,
    SURFACE_POINTS_PER_MESH,
    UNIFORM_CUBE_HALF,
    UNIFORM_POINTS_PER_MESH,
)
from .distance import spatial_order
from .mesh import triangle_areas
from .signed import MeshSDF

#: Values of :attr:`SdfSamples.source_mesh`.
SOURCE_HAND, SOURCE_OBJECT = 0, 1
#: Values of :attr:`SdfSamples.noise_level`: the two Gaussian levels, then uniform.
NOISE_WIDE, NOISE_NARROW, NOISE_UNIFORM = 0, 1, 2


@dataclass(frozen=True)
class SamplingConfig:
    """Point-sampling parameters (defaults: the AlignSDF reference).

    Attributes
    ----------
    surface_points : int
        Area-weighted surface points per mesh; each yields one point per noise level.
    noise_sigmas : tuple of float
        Gaussian noise standard deviations, normalised units.
    uniform_points : int
        Points per mesh uniform in [-uniform_half, uniform_half]^3 (normalised units).
    uniform_half : float
    normalisation_buffer : float
        Radius factor of the joint normalisation (1.03).
    """

    surface_points: int = SURFACE_POINTS_PER_MESH
    noise_sigmas: tuple = NOISE_SIGMAS
    uniform_points: int = UNIFORM_POINTS_PER_MESH
    uniform_half: float = UNIFORM_CUBE_HALF
    normalisation_buffer: float = NORMALISATION_BUFFER

    def __post_init__(self):
        if self.surface_points < 0 or self.uniform_points < 0:
            raise ConfigError("point counts must be >= 0")
        if self.points_per_mesh == 0:
            raise ConfigError("sampling would produce no points")
        if any(s <= 0 for s in self.noise_sigmas):
            raise ConfigError(f"noise sigmas must be > 0, got {self.noise_sigmas}")
        if self.uniform_half <= 0 or self.normalisation_buffer < 1.0:
            raise ConfigError("uniform_half must be > 0 and normalisation_buffer >= 1")
        object.__setattr__(self, "noise_sigmas", tuple(float(s) for s in self.noise_sigmas))

    @property
    def points_per_mesh(self) -> int:
        return self.surface_points * len(self.noise_sigmas) + self.uniform_points


@dataclass(frozen=True)
class Normalisation:
    """The per-sample normalised frame: ``x_norm = (x - centre) / radius``.

    Attributes
    ----------
    centre : (3,) float64
        Centre of the joint bounding box, in the input frame (metres).
    radius : float
        Max vertex distance from ``centre`` times the buffer (metres).

    Notes
    -----
    The reference's ``norm.npz`` stores ``offset = -centre`` and ``scale = 1 / radius``.
    """

    centre: np.ndarray
    radius: float

    @property
    def offset(self) -> np.ndarray:
        return -self.centre

    @property
    def scale(self) -> float:
        return 1.0 / self.radius

    def to_normalised(self, x: np.ndarray) -> np.ndarray:
        return (x - self.centre) / self.radius

    def from_normalised(self, x: np.ndarray) -> np.ndarray:
        return x * self.radius + self.centre


def joint_normalisation(hand_vertices, object_vertices, buffer: float = NORMALISATION_BUFFER
                        ) -> Normalisation:
    """Joint normalisation of hand and object (reference ``PreprocessMesh`` step 2).

    Parameters
    ----------
    hand_vertices, object_vertices : (V, 3) array_like of float
        Metres, same frame.
    buffer : float
        Radius factor (1.03).
    """
    allv = np.vstack([np.asarray(hand_vertices, np.float64),
                      np.asarray(object_vertices, np.float64)])
    centre = 0.5 * (allv.min(axis=0) + allv.max(axis=0))
    radius = float(np.linalg.norm(allv - centre, axis=1).max()) * buffer
    if not radius > 0:
        raise ConfigError("hand and object collapse to a point: cannot normalise")
    return Normalisation(centre=centre, radius=radius)


@dataclass
class SdfSamples:
    """Signed-distance samples of one hand-object pair.

    All arrays have one row per point (N = 2 x points_per_mesh, hand-derived rows first).

    Attributes
    ----------
    points : (N, 3) float64
        Positions, metres, in the frame of the input meshes.
    sdf_hand, sdf_obj : (N,) float64
        Signed distance to the hand / object, metres, negative inside.
    hand_triangle : (N,) int32
        Index of the nearest hand triangle (into the hand faces given).
    source_mesh : (N,) uint8
        0 hand, 1 object: which mesh's sampling produced the point.
    noise_level : (N,) uint8
        0 wide Gaussian (sigma 0.0707), 1 narrow (0.0224), 2 uniform in the cube.
    source_triangle : (N,) int32
        Triangle of the source mesh the point was drawn from; -1 for uniform points.
    normalisation : Normalisation
        The joint frame used for sampling.
    sign_method : dict
        {"hand": method, "object": method}.
    exact_winding_points : int
        Points whose winding number needed an exact evaluation.
    """

    points: np.ndarray
    sdf_hand: np.ndarray
    sdf_obj: np.ndarray
    hand_triangle: np.ndarray
    source_mesh: np.ndarray
    noise_level: np.ndarray
    source_triangle: np.ndarray
    normalisation: Normalisation
    sign_method: dict = field(default_factory=dict)
    exact_winding_points: int = 0

    def __len__(self) -> int:
        return len(self.points)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted uniform points on a mesh's surface.

    Returns
    -------
    points : (n, 3) float64
    triangle : (n,) int64
        Triangle each point lies on.

    Notes
    -----
    Triangle by inverse CDF of the areas, then the sqrt(r1) barycentric formula
    ``(1 - sqrt(r1)) a + sqrt(r1)(1 - r2) b + sqrt(r1) r2 c``, as the reference does.
    """
    areas = triangle_areas(vertices, faces)
    cdf = np.cumsum(areas)
    cdf /= cdf[-1]
    tri = np.searchsorted(cdf, rng.random(n), side="right")
    tri = np.minimum(tri, len(faces) - 1)
    r = rng.random((n, 2))
    s1 = np.sqrt(r[:, :1])
    a, b, c = (vertices[faces[tri, k]] for k in range(3))
    pts = (1.0 - s1) * a + s1 * (1.0 - r[:, 1:]) * b + s1 * r[:, 1:] * c
    return pts, tri


def _sample_positions(mesh: MeshSDF, norm: Normalisation, config: SamplingConfig,
                      rng: np.random.Generator):
    """Positions (metres) for one mesh, with their noise level and source triangle."""
    vn = norm.to_normalised(mesh.vertices)
    surf, tri = sample_surface(vn, mesh.faces, config.surface_points, rng)
    parts, levels, sources = [], [], []
    for level, sigma in enumerate(config.noise_sigmas):
        parts.append(surf + rng.normal(0.0, sigma, surf.shape))
        levels.append(np.full(len(surf), level, np.uint8))
        sources.append(tri)
    uni = rng.uniform(-config.uniform_half, config.uniform_half, (config.uniform_points, 3))
    parts.append(uni)
    levels.append(np.full(len(uni), len(config.noise_sigmas), np.uint8))
    sources.append(np.full(len(uni), -1, np.int64))
    return (norm.from_normalised(np.vstack(parts)), np.concatenate(levels),
            np.concatenate(sources))


def _unsort(result, order: np.ndarray):
    """A query result on ``points[order]`` put back in the order of ``points``."""
    from dataclasses import replace

    out = {}
    for name in ("distance", "triangle", "winding"):
        a = getattr(result, name)
        b = np.empty_like(a)
        b[order] = a
        out[name] = b
    return replace(result, **out)


def sample_sdf(hand_vertices, hand_faces, object_vertices, object_faces, seed: int,
               config: SamplingConfig | None = None, threads: int | None = None,
               hand_sdf: MeshSDF | None = None, object_sdf: MeshSDF | None = None,
               refine: bool = True) -> SdfSamples:
    """Sample signed-distance points for one hand-object pair.

    Parameters
    ----------
    hand_vertices : (778, 3) array_like of float
        Hand, metres (a build passes the wrist frame).
    hand_faces : (F_h, 3) array_like of int
        Closed hand faces (MANO's 1,538 plus the wrist cap).
    object_vertices, object_faces : array_like
        Object mesh, metres, same frame.
    seed : int
        Seed of the sample's random generator (same seed: bit-identical output).
    config : SamplingConfig, optional
    threads : int, optional
        Threads for native queries (default: process setting, see :func:`sdfprep.pin_threads`).
    hand_sdf, object_sdf : MeshSDF, optional
        Already-built query structures for the same meshes (skips rebuilding them).
    refine : bool
        No effect since engine version 2 (distances are always the certified float64 ones,
        :class:`~sdfprep.geometry.distance.CertifiedDistance`); kept so old calls still run.

    Returns
    -------
    SdfSamples
    """
    config = config or SamplingConfig()
    hand = hand_sdf or MeshSDF(hand_vertices, hand_faces, name="hand")
    obj = object_sdf or MeshSDF(object_vertices, object_faces, name="object")
    norm = joint_normalisation(hand.vertices, obj.vertices, config.normalisation_buffer)
    rng = np.random.Generator(np.random.PCG64(seed))
    hp, hl, ht = _sample_positions(hand, norm, config, rng)
    op, ol, ot = _sample_positions(obj, norm, config, rng)
    points = np.vstack([hp, op])
    # Both meshes are queried along one space-filling curve (cache locality); rows are
    # returned in the drawing order.
    order = spatial_order(points)
    rh = _unsort(hand.query(points[order], threads, refine, presorted=True), order)
    ro = _unsort(obj.query(points[order], threads, refine, presorted=True), order)
    return SdfSamples(
        points=points,
        sdf_hand=rh.distance,
        sdf_obj=ro.distance,
        hand_triangle=rh.triangle.astype(np.int32),
        source_mesh=np.concatenate([np.full(len(hp), SOURCE_HAND, np.uint8),
                                    np.full(len(op), SOURCE_OBJECT, np.uint8)]),
        noise_level=np.concatenate([hl, ol]),
        source_triangle=np.concatenate([ht, ot]).astype(np.int32),
        normalisation=norm,
        sign_method={"hand": rh.method, "object": ro.method},
        exact_winding_points=rh.n_exact + ro.n_exact,
    )
