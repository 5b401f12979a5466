"""Every numeric tolerance and reference parameter of sdfprep, in one place.

Units are stated per constant. "Normalised" means the per-sample frame in which hand and
object together fit in the unit sphere (see :func:`sdfprep.joint_normalisation`).
"""

from __future__ import annotations

import math

# ---------------------------------------------------------------- sign convention
#: sdfprep stores signed distances NEGATIVE INSIDE, positive outside (DeepSDF, AlignSDF).
#: trimesh's ``proximity.signed_distance`` uses the opposite convention.
SIGN_CONVENTION = "negative_inside"

# ---------------------------------------------------------------- mesh topology
#: Triangles whose area is below this fraction of (bounding-box diagonal)^2 count as
#: degenerate: they have no reliable normal and are ignored by orientation tests.
DEGENERATE_AREA_REL = 1e-14

# ---------------------------------------------------------------- distances
#: Triangles of quality (height / longest edge) below this are also searched as their three
#: edges (segments). libigl's closest point on a triangle goes through barycentric coordinates
#: whose float64 error grows like 1/quality^2; measured worst errors, in units of the
#: triangle's length, for points within 1e-9..1e-5 of it: quality 1e-3: 4e-13, 1e-4: 4e-10,
#: 1e-5: 2e-7, 1e-6: 2e-5, 1e-7: 1e-3, 1e-8: 3e-2 (always too far: the point it returns is on
#: the triangle). Every point of a triangle lies within its height of an edge, and a segment's
#: closest point is well conditioned, so the nearer of the two answers is right to ~height.
#: (`bench/sliver_accuracy.py table` prints these figures and sdfprep's.)
SLIVER_QUALITY = 1e-3

# ---------------------------------------------------------------- signing
#: Inside means generalised winding number > this value (closed meshes: an integer >= 1).
WINDING_INSIDE_THRESHOLD = 0.5
#: Fast (approximate) winding numbers within this margin of the threshold are recomputed
#: exactly (sum of solid angles), so open meshes get exact signs where it matters.
FAST_WINDING_EXACT_MARGIN = 0.25
#: Rays cast per point for the signed-crossing winding number on closed meshes; the
#: median of the per-ray winding numbers is used, so one ray grazing an edge cannot flip it.
WINDING_RAYS = 3
#: Twin faces (:mod:`sdfprep.geometry.twins`): view directions and the square ray grid per view
#: of the visibility pass that orients each patch of two-sided (doubled) triangles. Votes are
#: counted per patch, so a coarse grid suffices; the double-sided test keeps its own 100 x 400^2.
TWIN_VIEWS = 32
TWIN_VIEW_RESOLUTION = 128
#: A kept mesh must have an inside: a sample is rejected ("no_interior_<mesh>") when fewer than
#: this fraction of the points drawn near a mesh's surface (both noise levels) are inside it.
#: A solid object puts ~30-50 % of them inside, a 1 mm knife blade in a 20 cm frame ~5 %;
#: a mesh whose winding number vanishes (a soup stored twice, an unclosable sheet) ~0 %.
NO_INTERIOR_MIN_INSIDE_FRACTION = 0.01
#: Points queried per batch: bounds memory of the signing engine (~ 200 B per point).
POINT_BATCH = 65_536

# ---------------------------------------------------------------- sampling (AlignSDF / DeepSDF)
#: Points per mesh (hand or object); a sample has two meshes, so 40,000 points.
POINTS_PER_MESH = 20_000
#: Area-weighted surface points per mesh; each is perturbed twice (two noise levels).
SURFACE_POINTS_PER_MESH = 9_400
#: Uniform points per mesh in the cube [-1, 1]^3 (normalised units).
UNIFORM_POINTS_PER_MESH = POINTS_PER_MESH - 2 * SURFACE_POINTS_PER_MESH  # 1,200
#: Gaussian noise variances of the two perturbations (normalised units squared).
NOISE_VARIANCES = (0.005, 0.0005)
NOISE_SIGMAS = tuple(math.sqrt(v) for v in NOISE_VARIANCES)  # 0.0707, 0.02236
#: Half-width of the uniform cube (normalised units).
UNIFORM_CUBE_HALF = 1.0
#: Joint normalisation buffer: radius = max vertex distance from the box centre x 1.03.
NORMALISATION_BUFFER = 1.03

# ---------------------------------------------------------------- double-sided test
DOUBLE_SIDED_VIEWS = 100
DOUBLE_SIDED_RESOLUTION = 400
#: Camera distance from the centre, in units of the normalised radius (reference: 1.1).
DOUBLE_SIDED_CAMERA_DISTANCE = 1.1
#: Hits with |cos(normal, ray)| below this are grazing and not counted (reference shader).
DOUBLE_SIDED_GRAZING_COS = 1e-3
#: Back-face hits closer than this to a triangle edge (normalised units) observe the edge, not
#: a side, and are not counted (float32 rays grazing a silhouette edge may report the back
#: face of the edge's far neighbour).
DOUBLE_SIDED_EDGE_EPS = 2e-6
#: After a view with more than this fraction of its hits on back faces (which the fast ray
#: traversal re-casts robustly), the next view is cast robustly throughout.
DOUBLE_SIDED_ROBUST_SWITCH = 0.25
#: Reject when wrong observations / observations exceeds this (AlignSDF: 0.02).
DOUBLE_SIDED_MAX_WRONG_OBS = 0.02
#: Reject when bad triangles / triangles exceeds this (AlignSDF: 0.05; DeepSDF 0.03).
DOUBLE_SIDED_MAX_BAD_TRI = 0.05

# ---------------------------------------------------------------- contact
#: A DexYCB frame is "in contact" when hand and object are at most this far apart (metres).
CONTACT_THRESHOLD_M = 0.005

#: Plausibility of a hand annotation (metres): the dataset's wrist joint against the wrist of
#: the MANO hand the same annotation describes. ObMan: ``coords_3d[0]`` against the MANO fit
#: of ``verts_3d`` (a fit with zero betas: the real data agree to ~1 mm); DexYCB: ``joint_3d[0]``
#: against the MANO forward pass of ``pose_m`` with the subject's betas (both come from one fit
#: in the toolkit's data). Beyond these a sample's joints and mesh describe different hands
#: (a zeroed or corrupt file) and would move the dataset's scale factor.
WRIST_DISCREPANCY_MAX_M = {"obman": 5e-3, "dexycb": 1e-3}

# ---------------------------------------------------------------- evaluation metrics (AlignSDF)
#: Points sampled on each mesh (area-weighted) for the chamfer distances Hse, Hve, Ose.
METRIC_SURFACE_POINTS = 30_000
#: Voxel edge of the intersection volume Iv (metres): the paper's 0.5 cm.
METRIC_VOXEL_SIZE_M = 0.005
#: Iterations at most of the alignment fits (ICP) of Hse and Hve (the reference's 100).
ICP_MAX_ITERATIONS = 100
#: An ICP step that lowers the chamfer distance by less than
#: max(ICP_ABS_TOL_M2, ICP_REL_TOL * chamfer) ends the fit (m^2; (0.1 um)^2 absolute).
ICP_ABS_TOL_M2 = 1e-14
ICP_REL_TOL = 1e-9
#: A ground-truth hand mesh farther than this from the build's stored wrist (metres, nearest
#: vertex) is in another frame than the build (e.g. ObMan's raw frame, y and z flipped): an error.
GT_WRIST_MAX_DISTANCE_M = 0.05

#: The dataset scale factors AlignSDF hard-codes (``SdfScaleFactor``), from its released
#: configurations; a full split built by sdfprep is compared with them (warning above
#: ``PAPER_SCALE_FACTOR_WARN``, relative).
PAPER_SCALE_FACTORS = {"obman": 7.018621123357809, "dexycb": 6.205380387894951}
PAPER_SCALE_FACTOR_WARN = 0.05
#: Fewest kept samples for that comparison: the paper's splits hold tens of thousands of
#: samples (ObMan 87k, DexYCB S0 ~150k); the factor of a small tree (the demo's synthetic
#: ObMan, a user's first 50 samples) says nothing about them.
PAPER_SCALE_FACTOR_MIN_SAMPLES = 1000
