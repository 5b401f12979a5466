"""The double-sided (non-watertight) mesh test, by ray casting instead of OpenGL rendering.

The reference sampler (DeepSDF / AlignSDF ``PreprocessMesh``) renders the mesh from 100 views
and flags a triangle as *bad* when it is seen from both of its sides: such a triangle bounds no
solid (an open sheet, a zero-thickness wall), so no sign is defined next to it. sdfprep casts
the same pixels as orthographic rays on the CPU:

* the mesh is normalised on its own (bounding-box centre, radius = max vertex distance x 1.03),
  so the result depends only on the mesh and is cached by its content hash: an object model
  shared by thousands of samples is tested once;
* ``views`` directions on a Fibonacci sphere; from each, a ``resolution`` x ``resolution``
  grid of parallel rays covering [-1, 1]^2 starts at distance 1.1 from the centre;
* the first triangle each ray hits is observed from the side its ray comes from; hits whose
  |cos(normal, ray)| < 1e-3 are grazing and not counted (the reference shader discards them);
* per observation, in view order: the first observation of a triangle stores its side; a
  later observation from the other side marks it bad; every observation of a bad triangle,
  from then on, is a *wrong observation*;
* a back-face hit within 2e-6 (normalised units) of a triangle edge is not counted: at a
  silhouette a float32 ray can report the back-facing neighbour of the edge it grazes, and
  one such observation would condemn a large triangle (a closed box failed the test without
  this). A front-face hit near an edge is counted: the ray does meet that side;
* reject when wrong / all observations > 0.02 or bad / all triangles > 0.05 (AlignSDF).

Differences from the reference, by design: normalisation per mesh rather than joint with the
hand (needed for caching; the ratios are resolution-independent to first order), and a grazing
hit hides nothing behind it (the reference's discarded fragment would reveal the surface behind).
"""

from __future__ import annotations

import logging
import os
import threading
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .._files import atomic_write_json
from .._optional import require
from .._records import field, read_json
from ..errors import ConfigError, DatasetError, SdfprepError
from ..tolerances import (
    DOUBLE_SIDED_CAMERA_DISTANCE,
    DOUBLE_SIDED_EDGE_EPS,
    DOUBLE_SIDED_GRAZING_COS,
    DOUBLE_SIDED_MAX_BAD_TRI,
    DOUBLE_SIDED_MAX_WRONG_OBS,
    DOUBLE_SIDED_RESOLUTION,
    DOUBLE_SIDED_ROBUST_SWITCH,
    DOUBLE_SIDED_VIEWS,
    NORMALISATION_BUFFER,
)
from .mesh import as_mesh_arrays, face_cross, mesh_hash

log = logging.getLogger(__name__)

#: Bump when the algorithm changes in a way that changes results (invalidates caches).
DOUBLE_SIDED_ALGORITHM_VERSION = 4


@dataclass(frozen=True)
class DoubleSidedConfig:
    """Parameters of the double-sided test (defaults: the AlignSDF reference)."""

    views: int = DOUBLE_SIDED_VIEWS
    resolution: int = DOUBLE_SIDED_RESOLUTION
    max_wrong_obs_ratio: float = DOUBLE_SIDED_MAX_WRONG_OBS
    max_bad_tri_ratio: float = DOUBLE_SIDED_MAX_BAD_TRI
    backend: str = "auto"  # "embree" (embreex), "open3d", or "auto" (embree if importable)

    def __post_init__(self):
        if self.views < 1:
            raise ConfigError(f"double-sided views must be >= 1, got {self.views}")
        if self.resolution < 2:
            raise ConfigError(f"double-sided resolution must be >= 2, got {self.resolution}")
        for name in ("max_wrong_obs_ratio", "max_bad_tri_ratio"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.backend not in ("auto", "embree", "open3d"):
            raise ConfigError("double-sided backend must be auto|embree|open3d, got "
                              f"{self.backend!r}")

    def cache_key(self) -> dict:
        """The parameters that change the observation counts (thresholds do not)."""
        return {"views": self.views, "resolution": self.resolution,
                "algorithm": DOUBLE_SIDED_ALGORITHM_VERSION}


@dataclass(frozen=True)
class DoubleSidedResult:
    """Outcome of the double-sided test for one mesh.

    Attributes
    ----------
    observations : int
        Ray hits counted (non-grazing first hits over all views).
    wrong_observations : int
        Observations of triangles after they were seen from both sides.
    bad_triangles, triangles : int
        Triangles seen from both sides; all triangles of the mesh.
    wrong_obs_ratio, bad_tri_ratio : float
        The two ratios the thresholds apply to.
    rejected : bool
        Whether either ratio exceeds its threshold.
    mesh_hash : str
        Content hash of the tested mesh (cache key).
    """

    observations: int
    wrong_observations: int
    bad_triangles: int
    triangles: int
    wrong_obs_ratio: float
    bad_tri_ratio: float
    rejected: bool
    mesh_hash: str

    @property
    def reason(self) -> str:
        """Human-readable verdict with both ratios."""
        verdict = "rejected" if self.rejected else "accepted"
        return (
            f"double-sided test {verdict}: wrong observations {self.wrong_obs_ratio:.4f}, "
            f"bad triangles {self.bad_tri_ratio:.4f}"
        )


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) float64 unit vectors spread evenly on the sphere (golden-angle spiral)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _image_basis(forward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(forward, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(forward, e1)


class _EmbreeCaster:
    def __init__(self, vertices, faces, robust: bool = True):
        rtcore_scene = require("embreex.rtcore_scene")
        mesh_construction = require("embreex.mesh_construction")
        self.scene = rtcore_scene.EmbreeScene(robust=robust)
        mesh_construction.TriangleMesh(
            scene=self.scene,
            vertices=np.ascontiguousarray(vertices, np.float32),
            indices=np.ascontiguousarray(faces, np.int32),
        )

    def first_hits(self, origins, directions, with_uv: bool = True):
        """(triangle (N,) int32 with -1 for a miss, barycentric u, v (N,) float32), or only
        the triangles without ``with_uv`` (faster: embreex then writes one array).

        origins (N, 3) float32; directions (N, 3) or (1, 3) float32 (one for all rays).
        """
        o = np.ascontiguousarray(origins, np.float32)
        d = np.ascontiguousarray(directions, np.float32)
        if not with_uv:
            return self.scene.run(o, d)
        out = self.scene.run(o, d, output=1)
        return out["primID"], out["u"], out["v"]


class _Open3dCaster:
    def __init__(self, vertices, faces):
        from .distance import TriangleScene

        self.scene = TriangleScene(vertices, faces)

    def first_hits(self, origins, directions, with_uv: bool = True):
        return self.scene.first_hits(origins, np.broadcast_to(directions, origins.shape),
                                     with_uv=with_uv)


class _LazyCaster:
    """A robust Embree caster whose scene is built on first use (most meshes never need it)."""

    def __init__(self, vertices, faces):
        self._args = (vertices, faces)
        self._caster = None

    def first_hits(self, origins, directions, with_uv: bool = True):
        if self._caster is None:
            self._caster = _EmbreeCaster(*self._args, robust=True)
        return self._caster.first_hits(origins, directions, with_uv)


def _make_caster(backend: str, vertices, faces, robust: bool = True):
    if backend == "open3d":
        return _Open3dCaster(vertices, faces)
    if backend == "embree":
        return _EmbreeCaster(vertices, faces, robust)
    try:
        return _EmbreeCaster(vertices, faces, robust)
    except Exception as exc:  # embreex missing or unusable: open3d casts the same rays
        log.debug("embreex unavailable (%s); double-sided test uses open3d", exc)
        return _Open3dCaster(vertices, faces)


def double_sided_test(vertices, faces, config: DoubleSidedConfig | None = None,
                      name: str = "mesh") -> DoubleSidedResult:
    """Run the double-sided test on one mesh (no cache; see :class:`DoubleSidedCache`).

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Any frame and unit (the mesh is normalised internally).
    faces : (F, 3) array_like of int
    config : DoubleSidedConfig, optional
    name : str
        For error messages.

    Returns
    -------
    DoubleSidedResult
    """
    return double_sided_triangles(vertices, faces, config, name)[0]


#: Largest double-sided cache file read back (bytes): sdfprep writes about 300.
CACHE_FILE_MAX_BYTES = 64 << 10


def _cached_counts(path, n_faces: int) -> tuple[int, int, int, int]:
    """``(observations, wrong_observations, bad_triangles, triangles)`` of a cache file,
    read bounded and typed: integers >= 0, the wrong observations at most the observations,
    the bad triangles at most the triangles, which must be the mesh's ``n_faces`` (the file
    is named after the mesh's hash). DatasetError naming the file and field otherwise."""
    where = str(path)
    counts = read_json(path, "double-sided cache file", limit=CACHE_FILE_MAX_BYTES)
    if not isinstance(counts, dict):
        raise DatasetError(f"{where}: a JSON {type(counts).__name__}, not an object")
    obs = field(counts, "observations", int, where=where, min=0)
    wrong = field(counts, "wrong_observations", int, where=where, min=0, max=obs)
    n_tri = field(counts, "triangles", int, where=where, min=n_faces, max=n_faces)
    bad = field(counts, "bad_triangles", int, where=where, min=0, max=n_tri)
    return obs, wrong, bad, n_tri


def _verdict(obs, wrong, bad, n_tri, config, digest) -> DoubleSidedResult:
    wrong_ratio = wrong / obs if obs else 1.0  # a mesh nobody can see is not usable
    bad_ratio = bad / n_tri
    return DoubleSidedResult(
        observations=int(obs),
        wrong_observations=int(wrong),
        bad_triangles=int(bad),
        triangles=int(n_tri),
        wrong_obs_ratio=float(wrong_ratio),
        bad_tri_ratio=float(bad_ratio),
        rejected=bool(wrong_ratio > config.max_wrong_obs_ratio
                      or bad_ratio > config.max_bad_tri_ratio),
        mesh_hash=digest,
    )


def normalised_mesh(v: np.ndarray, f: np.ndarray):
    """The mesh normalised on its own (box centre, radius = max vertex distance x 1.03).

    Returns
    -------
    vn : (V, 3) float64
        Normalised vertices (inside the unit sphere).
    norm : (F,) float64
        Twice each triangle's area, normalised units.
    unit : (F, 3) float64
        Unit normals following the winding (zero for degenerate triangles).
    """
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    radius = float(np.linalg.norm(v - centre, axis=1).max()) * NORMALISATION_BUFFER
    vn = (v - centre) / radius
    normals = face_cross(vn, f)
    norm = np.linalg.norm(normals, axis=1)
    unit = np.divide(normals, norm[:, None], out=np.zeros_like(normals), where=norm[:, None] > 0)
    return vn, norm, unit


def view_ray_origins(vn: np.ndarray, view: np.ndarray, pix: np.ndarray):
    """(N, 3) float32 origins of one view's orthographic rays that can hit the mesh, or None.

    ``view`` is the unit camera direction (rays travel along ``-view``), ``pix`` the pixel
    centres in [-1, 1] (``resolution`` of them). Only the pixels inside the mesh's projected
    bounding rectangle are cast; pixel (row r, column c) starts at camera + x_c e1 + y_r e2.
    """
    res = len(pix)
    e1, e2 = _image_basis(-view)
    pu, pv = vn @ e1, vn @ e2
    cols = _pixel_range(pu.min(), pu.max(), res)
    rows = _pixel_range(pv.min(), pv.max(), res)
    if cols is None or rows is None:
        return None
    camera = view * DOUBLE_SIDED_CAMERA_DISTANCE
    row_part = (pix[rows[0]:rows[1], None] * e2 + camera).astype(np.float32)
    col_part = (pix[cols[0]:cols[1], None] * e1).astype(np.float32)
    return (row_part[:, None, :] + col_part[None, :, :]).reshape(-1, 3)


def _observe(v: np.ndarray, f: np.ndarray, config: DoubleSidedConfig,
             traversal: str = "adaptive") -> tuple[int, int, int]:
    """(observations, wrong observations, bad triangles) of one mesh.

    ``traversal="robust"`` casts every ray with Embree's robust traversal (the tests compare
    it with the default "adaptive" scheme described in :func:`_observe_triangles`).
    """
    total, wrong, bad = _observe_triangles(v, f, config, traversal)
    return total, wrong, int(bad.sum())


def double_sided_triangles(vertices, faces, config: DoubleSidedConfig | None = None,
                           name: str = "mesh") -> tuple[DoubleSidedResult, np.ndarray]:
    """The double-sided test with its per-triangle outcome (no cache).

    Parameters
    ----------
    vertices : (V, 3) array_like of float
        Any frame and unit.
    faces : (F, 3) array_like of int
    config : DoubleSidedConfig, optional
    name : str
        For error messages.

    Returns
    -------
    result : DoubleSidedResult
        The same verdict and counts as :func:`double_sided_test`.
    bad : (F,) bool
        The triangles seen from both sides (``result.bad_triangles == bad.sum()``), in the
        caller's face order.
    """
    config = config or DoubleSidedConfig()
    v, f = as_mesh_arrays(vertices, faces, name)
    obs, wrong, bad = _observe_triangles(v, f, config)
    return _verdict(obs, wrong, int(bad.sum()), len(f), config, mesh_hash(v, f)), bad


def _observe_triangles(v: np.ndarray, f: np.ndarray, config: DoubleSidedConfig,
                       traversal: str = "adaptive") -> tuple[int, int, np.ndarray]:
    """(observations, wrong observations, (F,) bool mask of the bad triangles) of one mesh
    (``traversal`` as in :func:`_observe`)."""
    vn, norm, unit = normalised_mesh(v, f)

    # Barycentric margin equal to DOUBLE_SIDED_EDGE_EPS normalised units from each edge.
    edge_len = np.linalg.norm(vn[f[:, [1, 2, 0]]] - vn[f], axis=2).max(axis=1)
    min_height = np.divide(norm, edge_len, out=np.zeros_like(norm), where=edge_len > 0)
    edge_eps = np.divide(DOUBLE_SIDED_EDGE_EPS, min_height, out=np.full_like(norm, np.inf),
                         where=min_height > 0)
    # Per-triangle tables with one extra entry at index -1: the casters report a miss as
    # triangle -1, so a single gather answers "hit and ..." for every ray at once.
    eps_ext = np.append(edge_eps, np.inf).astype(np.float32)

    # Embree's robust (watertight) traversal costs ~40 % more per ray than its fast one.
    # Where the two differ, the ray passed within float error of an edge: either it reports
    # the neighbour across the edge (such hits fall under the edge rule below), or it slips
    # through the crack and reports a surface behind. Behind the wall of a closed part lies
    # its inside, seen from the back, so every ray that reports a back face is cast again
    # robustly. A slip that lands on a front face (a part inside another part, a sheet in
    # front of a surface) goes undetected: against robust traversal throughout, at most 2
    # of ~5.7 M counts differ on the benchmark meshes and the bad triangles never do
    # (bench/bench_double_sided_ab.py --vs-robust; tests/test_geometry_double_sided.py).
    # A view whose rays legitimately see many back faces (an open mesh seen through its
    # holes) would pay twice, so after a view with more than DOUBLE_SIDED_ROBUST_SWITCH of
    # its hits on back faces the next view is cast robustly throughout. The open3d backend
    # has one traversal and casts everything once.
    fast = _make_caster(config.backend, vn, f, robust=traversal == "robust")
    robust = _LazyCaster(vn, f) if isinstance(fast, _EmbreeCaster) and traversal != "robust" \
        else None
    n_tri = len(f)
    res = config.resolution
    pix = (np.arange(res, dtype=np.float64) + 0.5) / res * 2.0 - 1.0

    first_side = np.zeros(n_tri, np.int8)  # 0 unseen, +1 front (normal to camera), -1 back
    bad = np.zeros(n_tri, bool)
    total = 0
    wrong = 0
    cast_robust = False
    for view in fibonacci_sphere(config.views):
        direction = -view  # rays travel from the camera towards the centre
        origins = view_ray_origins(vn, view, pix)
        if origins is None:
            continue
        ray_dir = direction.astype(np.float32)[None, :]  # one direction for all rays
        cos = unit @ direction  # per triangle, constant within an orthographic view
        back_tri = np.append(cos > 0, False)  # index -1 (a miss) is not a back face
        if robust is not None and not cast_robust:
            # Fast rays report only the triangle; the rays that report a back face are cast
            # again robustly, with barycentrics for the edge rule below.
            hits = fast.first_hits(origins, ray_dir, with_uv=False)
            back = np.flatnonzero(back_tri[hits])
            n_back = len(back)
            if n_back:
                rh, ru, rv = robust.first_hits(origins[back], ray_dir)
                hits[back] = rh
                still = back_tri[rh]
                back, bu, bv = back[still], ru[still], rv[still]
            else:
                bu = bv = np.zeros(0, np.float32)
        else:
            hits, u_all, v_all = (robust if cast_robust else fast).first_hits(origins, ray_dir)
            back = np.flatnonzero(back_tri[hits])
            n_back = len(back)
            bu, bv = u_all[back], v_all[back]
        n_hit = int(np.count_nonzero(hits >= 0))
        cast_robust = robust is not None and n_back > DOUBLE_SIDED_ROBUST_SWITCH * max(n_hit, 1)
        # Counted: hits that are not grazing, except back-face hits on (within float32 error
        # of) an edge: at a silhouette a ray grazing the edge may report the back-facing
        # neighbour, and one such observation would condemn a large triangle. (A front-face
        # report near an edge is geometrically right: the ray does meet that side.)
        counted = np.append(np.abs(cos) >= DOUBLE_SIDED_GRAZING_COS, False)[hits]
        near_edge = np.minimum(np.minimum(bu, bv), 1.0 - bu - bv) < eps_ext[hits[back]]
        counted[back[near_edge]] = False
        counts = np.bincount(hits[counted], minlength=n_tri)
        seen = counts > 0
        side = np.where(cos < 0, 1, -1).astype(np.int8)  # front when the normal faces the camera
        new = seen & (first_side == 0)
        first_side[new] = side[new]
        bad |= seen & ~new & (side != first_side)
        total += int(counts.sum())
        wrong += int(counts[bad].sum())
    return total, wrong, bad


def _pixel_range(lo: float, hi: float, res: int):
    """Half-open range of pixel indices whose centres may fall in [lo, hi] (one pixel margin)."""
    first = max(0, int(np.floor((lo + 1.0) * res / 2.0)) - 1)
    last = min(res, int(np.ceil((hi + 1.0) * res / 2.0)) + 1)
    return (first, last) if first < last else None


class DoubleSidedCache:
    """Double-sided results keyed by mesh content, in memory and optionally on disk.

    Parameters
    ----------
    directory : path, optional
        Where to keep one small JSON file per (mesh hash, parameters). Safe to share between
        processes: files are written to a temporary name and renamed atomically.
    config : DoubleSidedConfig, optional
    """

    def __init__(self, directory: str | os.PathLike | None = None,
                 config: DoubleSidedConfig | None = None):
        self.config = config or DoubleSidedConfig()
        self.directory = Path(directory) if directory is not None else None
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
        self._memory: dict[str, DoubleSidedResult] = {}
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def _key(self, digest: str) -> str:
        k = self.config.cache_key()
        return f"{digest}-v{k['views']}-r{k['resolution']}-a{k['algorithm']}"

    def test(self, vertices, faces, name: str = "mesh") -> DoubleSidedResult:
        """The mesh's result, computed at most once per content and parameters."""
        v, f = as_mesh_arrays(vertices, faces, name)
        digest = mesh_hash(v, f)
        key = self._key(digest)
        with self._lock:
            hit = self._memory.get(key)
        if hit is None and self.directory is not None:
            path = self.directory / f"{key}.json"
            if path.exists():
                try:
                    hit = _verdict(*_cached_counts(path, len(f)), self.config, digest)
                except SdfprepError as exc:
                    log.warning("ignoring unreadable double-sided cache file %s: %s", path, exc)
        if hit is not None:
            self.hits += 1
            with self._lock:
                self._memory[key] = hit
            return hit
        self.misses += 1
        obs, wrong, bad = _observe(v, f, self.config)
        result = _verdict(obs, wrong, bad, len(f), self.config, digest)
        with self._lock:
            self._memory[key] = result
        if self.directory is not None:
            path = self.directory / f"{key}.json"
            atomic_write_json(path, asdict(result))
        return result
