"""Surviving mutants judged equivalent, per module, for bench/mutation.py (issue 17).

Each entry: (function, the mutated line exactly as `mutmut show` prints it after the '+',
stripped; several lines joined by one space, why no test can tell it from the original).
Matched by text, so renumbered mutants keep their verdict; an edit of the line drops it and
the survivor is reported again, to be judged again. docs/testing.md lists the same entries.
"""

_F64 = "the value is converted to float64 exactly where it is used next"
_HELPER = ("the helper enters only through a normalised cross product: doubling it doubles "
           "the cross product and its norm exactly, the same unit vector to the bit")
_EMBREE_V = ("embreex copies the vertices into Embree's float32 buffer one by one, rounding "
             "to nearest like astype(float32)")
_EMBREE_F = "embreex copies the indices into Embree's uint32 buffer one by one: the same values"
_ZERO_AREA = ("only the entries of zero-area triangles are left unwritten; their normal is "
              "zero (cos 0), so no hit on them is a back-face hit and their margin is never "
              "read")
_SIDES_DTYPE = ("the sides are +-1 (0 unseen) in any integer or float dtype, and only compared "
                "with each other")
_SIDE_LABELS = ("the sides are only compared with each other and with 0 (unseen): any two "
                "distinct non-zero labels work")
# geometry/twins
_NEG_RESHAPE = "numpy infers any negative reshape dimension like -1"
_NO_TIES = ("`first` holds distinct indices (one per distinct row): no ties, every sort kind "
            "gives the same order")
_INT_FACES = ("faces are integer indices (the contract; MeshSDF, contact and pictures pass "
              "as_mesh_arrays' int64): numpy indexes alike with any integer dtype and the "
              "result takes inverse's int64")
_HALF_EDGES = ("an unstable sort may list an edge's two half-edges the other way round: the "
               "pair (f1, f2) swapped, which the undirected graphs of _orient_patches and the "
               "symmetric `same` do not see; groups and open faces are the same sets")
_ONES = ("the entries only mark edges: connected_components reads the sparsity pattern, and "
         "no (row, column) repeats (two faces share at most one edge; twins are merged), so "
         "no int8 sum can wrap")
_WEAK = ("connection='weak' (the default) gives a directed graph the components of the "
         "undirected one: the same patches and cover sheets")
_PATCH_LABELS = ("connected_components numbers the patches 0 .. n_p - 1 and every label occurs "
                 "in `patch`: the bincount has n_p entries anyway")
_REL = "rel is +-1: x / rel == x * rel exactly"
_DECISION_SIGN = ("only the sign of a non-zero decision is read afterwards (orientation != 0 "
                  "keeps, < 0 flips)")
_BACKEND = ('_make_caster treats every backend name but "open3d" and "embree" as "auto" '
            "(Embree, else open3d)")
_COUNTS = ("pixel counts are small integers, exact in float64, and only subtracted and "
           "compared with 0")
_ARANGE = "adding 0.5 makes the integer range float64: the same values"
_IDS = ("both casters return signed triangle ids, -1 for a miss (embreex int32, open3d "
        "int64): the same mask and indices")

# geometry/mesh
_TRI_LINKED = ("each face still contributes two distinct edges over its three vertices (the "
               "other index pairs are unchanged), so its vertices are linked as before: the "
               "same components and face labels")
_COO_SHAPE = ("rows and cols both list every vertex of every face, so the inferred shape is "
              "square (max index + 1); unreferenced trailing vertices are isolated anyway and "
              "face labels read only referenced vertices")
_RESHAPE_NONE = "reshape(None) returns the array unchanged, and it is already 1-D here"
_RESHAPE_NONE_2 = ("reshape(None) keeps the (F, 1) view; np.unique without axis flattens it, "
                   "and its inverse is reshaped to 1-D on the next line")
_UPPER = "einsum accepts upper-case subscripts: the same contraction"
_SHAPE_INT = ("np.asarray of a tuple of ints is int64 already (numpy's default integer on "
              "64-bit platforms, Windows included since numpy 2): the same bytes")
_EDGE_KEY = ("lo < n and hi < n, so lo * n - hi (and lo / n + hi, for n < 2**26 where 1/n "
             "exceeds the rounding of hi) is still one distinct key per undirected edge; "
             "only the sort order of the groups changes, and counts / forward sums per group "
             "do not depend on it")
_SORT_KIND = ("the per-edge counts and forward sums are sums over each group of equal keys: "
              "any order inside a group (any sort kind) gives the same values")
_ONE_COMP = ("with one component every plane group holds faces of that one component "
             "(cmin == cmax): 0 flagged, as the skipped call returns; 0 components is "
             "unreachable (no faces: IndexError earlier)")
_FACE_INTS = ("weld_exact returns inverse[faces], int64 whatever integer dtype the faces "
              "have (contract: integer faces)")
_FLOOR_BYTES = ("floor(x + shift) is an integer-valued float and never -0.0 (x + 0.0 turns "
                "-0.0 into +0.0, x + 0.5 is never -0.0), so its float64 bytes separate "
                "exactly the keys its int64 value does (8 bytes each: 32 bytes a row)")

EQUIVALENT: dict[str, list[tuple[str, str, str]]] = {
    "mano/forward": [
        ("rodrigues", "small = theta <= 1e-8",
         "at theta = 1e-8 exactly both branches agree to 5e-17 (first-order term)"),
        ("rodrigues", "safe = np.where(small, 2.0, theta)",
         "the divisor of the small angles, whose R is replaced by I + [r]x afterwards"),
        ("pca_to_axisang", "p = np.asarray(pca_pose, dtype=None)", _F64 + " (matmul, concatenate)"),
        ("pca_to_axisang", "p = np.asarray(pca_pose, )", _F64 + " (matmul, concatenate)"),
        ("_full_pose", "p = np.asarray(pose, dtype=None)", "mano_forward passed float64 already"),
        ("_full_pose", "p = np.asarray(pose, )", "mano_forward passed float64 already"),
        ("_full_pose", "if p.shape[+1] != FULL_POSE_DIM:",
         "its one caller passes a 2-D array (atleast_2d): axis 1 is the last"),
        ("mano_forward", "p = np.asarray(pose, dtype=None)", "_full_pose converts again"),
        ("mano_forward", "p = np.asarray(pose, )", "_full_pose converts again"),
        ("mano_forward", "bt = np.atleast_2d(np.asarray(betas, dtype=None))",
         "assigned into the float64 array b"),
        ("mano_forward", "bt = np.atleast_2d(np.asarray(betas, ))",
         "assigned into the float64 array b"),
        ("mano_forward", "if bt.shape[+1] > nb:", "bt is 2-D (atleast_2d): axis 1 is the last"),
        ("mano_forward", "b[:, : bt.shape[+1]] = bt", "bt is 2-D (atleast_2d): axis 1 is the last"),
        ("mano_forward", "t[:] = np.atleast_2d(np.asarray(trans, dtype=None))",
         "assigned into the float64 array t"),
        ("mano_forward", "t[:] = np.atleast_2d(np.asarray(trans, ))",
         "assigned into the float64 array t"),
        ("mano_forward", 'v_shaped = model.v_template[None] + np.einsum("VCK,BK->BVC", '
         "model.shapedirs, b)", "einsum subscripts renamed consistently: the same contraction"),
        ("mano_forward", 'J = np.einsum("JV,BVC->BJC", model.J_regressor, v_shaped)',
         "einsum subscripts renamed consistently"),
        ("mano_forward", "feat = (R[:, 1:] - np.eye(3)).reshape(B, -2)",
         "numpy infers any negative reshape dimension like -1"),
        ("mano_forward", 'v_posed = v_shaped + np.einsum("VCK,BK->BVC", model.posedirs, feat)',
         "einsum subscripts renamed consistently"),
        ("mano_forward", "G[:, :, 3, 3] = None",
         "every G[:, i] is overwritten in the chain loop before it is read"),
        ("mano_forward", "G[:, :, 3, 3] = 2.0",
         "every G[:, i] is overwritten in the chain loop before it is read"),
        ("mano_forward", 'A[:, :, :3, 3] -= np.einsum("BJMN,BJN->BJM", G[:, :, :3, :3], J)',
         "einsum subscripts renamed consistently"),
        ("mano_forward", 'T = np.einsum("VJ,BJMN->BVMN", model.weights, A[:, :, :3, :])',
         "einsum subscripts renamed consistently"),
        ("mano_forward", 'verts = np.einsum("BVMN,BVN->BVM", T[..., :3], v_posed) + T[..., 3]',
         "einsum subscripts renamed consistently"),
        ("kabsch", "H = (a + ca).T @ (b - cb)",
         "the added 2 ca (b - cb)^T term is zero: the columns of b - cb sum to 0"),
        ("kabsch", "H = (a - ca).T @ (b + cb)",
         "the added (a - ca)^T cb term is zero: the columns of a - ca sum to 0"),
        ("kabsch", "D = np.diag([1.0, 1.0, d if (d != 0) or True else 1.0])",
         "d = sign(det) of a product of orthogonal matrices is +-1, never 0"),
        ("kabsch", "D = np.diag([1.0, 1.0, d if d != 1 else 1.0])",
         "for d = +-1 both give d"),
        ("kabsch", "D = np.diag([1.0, 1.0, d if d != 0 else 2.0])", "d is never 0"),
        ("rotmat_to_axisang", "R = np.asarray(R, dtype=None)", "scipy converts to float64"),
        ("rotmat_to_axisang", "R = np.asarray(R, )", "scipy converts to float64"),
        ("rotmat_to_axisang",
         "return Rotation.from_matrix(R.reshape(-2, 3, 3)).as_rotvec()"
         ".reshape(R.shape[:-2] + (3,))",
         "numpy infers any negative reshape dimension like -1"),
        ("recover_global_rotation", "v = np.asarray(verts, dtype=None)",
         "kabsch converts; float32 - float64 promotes exactly"),
        ("recover_global_rotation", "v = np.asarray(verts, )",
         "kabsch converts; float32 - float64 promotes exactly"),
        ("recover_global_rotation", "hp = np.asarray(hand_pose, dtype=None).ravel()",
         "concatenated with float64 zeros: promoted exactly"),
        ("recover_global_rotation", "hp = np.asarray(hand_pose, ).ravel()",
         "concatenated with float64 zeros: promoted exactly"),
        ("mirror_pose", "p = np.asarray(pose, dtype=None)",
         "multiplied by the float64 signs: promoted exactly"),
        ("mirror_pose", "p = np.asarray(pose, )",
         "multiplied by the float64 signs: promoted exactly"),
        ("mirror_pose",
         "return (p.reshape(p.shape[:-1] + (-1, 3)) / MIRROR_AXISANG).reshape(p.shape)",
         "dividing by +-1 is multiplying by it"),
        ("mirror_pose",
         "return (p.reshape(p.shape[:-2] + (-1, 3)) * MIRROR_AXISANG).reshape(p.shape)",
         "the triples are mirrored the same in any leading shape; reshaped back to p.shape"),
        ("mirror_pose",
         "return (p.reshape(p.shape[:-1] + (-2, 3)) * MIRROR_AXISANG).reshape(p.shape)",
         "numpy infers any negative reshape dimension like -1"),
    ],
    "mano/topology": [
        ("_fan", "return np.array([(loop[0], loop[k + 1], loop[k]) for k in range(1, n - 1)], "
         "dtype=None)", "the rows hold numpy int64 ids: the array is int64 anyway"),
        ("_fan", "return np.array([(loop[0], loop[k + 1], loop[k]) for k in range(1, n - 1)], )",
         "the rows hold numpy int64 ids: the array is int64 anyway"),
        ("_two_fan", "return np.array(rows, dtype=None).reshape(-1, 3)",
         "Python ints: int64 on every supported (64-bit) platform"),
        ("_two_fan", "return np.array(rows, ).reshape(-1, 3)",
         "Python ints: int64 on every supported (64-bit) platform"),
        ("_two_fan", "return np.array(rows, dtype=np.int64).reshape(-2, 3)",
         "numpy infers any negative reshape dimension like -1"),
        ("find_boundary_loops", "nv = int(f.max()) + 2",
         "any nv > the largest id keeps the directed-edge key a*nv + b one-to-one"),
        ("find_boundary_loops", "key = he[:, 0] * nv - he[:, 1]",
         "a*nv - b is one-to-one too for 0 <= b < nv"),
        ("find_boundary_loops", "key = he[:, 0] / nv + he[:, 1]",
         "a/nv + b is one-to-one too for 0 <= a < nv (exact in float64 for mesh sizes)"),
        ("find_boundary_loops", "und = np.sort(he, )", "the default axis of a 2-D sort is 1"),
        ("find_boundary_loops", "if counts.max(initial=None) > 2:",
         "unreachable: an edge used 3 times is used twice in one direction, refused before"),
        ("find_boundary_loops", "if counts.max(initial=1) > 2:",
         "unreachable (see above); counts are >= 1 anyway"),
        ("find_boundary_loops", "if counts.max(initial=0) > 3:",
         "unreachable: an edge used 3 times is used twice in one direction, refused before"),
        ("find_boundary_loops", "loops.append(np.array(loop, dtype=None))",
         "Python ints: int64 on every supported (64-bit) platform"),
        ("find_boundary_loops", "loops.append(np.array(loop, ))",
         "Python ints: int64 on every supported (64-bit) platform"),
        ("close_wrist", "mano_sized = f.shape[0] != NUM_FACES",
         "mano_sized only picks a log level (log calls are not mutated: messages are prose)"),
        ("close_wrist", "if mano_sized or len(loop) != WRIST_LOOP_LEN:",
         "decides only whether a warning is logged"),
        ("close_wrist", "if mano_sized and len(loop) == WRIST_LOOP_LEN:",
         "decides only whether a warning is logged"),
        ("close_wrist", "v = np.asarray(vertices, dtype=None)",
         "float32 or int vertices change the apex only at a near-tie of two fans' qualities"),
        ("close_wrist", "v = np.asarray(vertices, )",
         "float32 or int vertices change the apex only at a near-tie of two fans' qualities"),
        ("_fan", "loop = np.roll(loop, +apex_pos)",
         "close_wrist scores and builds the fans through the same mapping k -> apex: the same "
         "set of candidate fans, the same one chosen (apex 0 is 0 either way)"),
        ("close_wrist", "area2 = np.linalg.norm(np.cross(e[:, 1], -e[:, 2]), axis=1)",
         "the cross product of any two edges of a triangle has norm twice its area"),
        ("close_wrist", "area2 = np.linalg.norm(np.cross(e[:, 0], +e[:, 2]), axis=1)",
         "the norm of a cross product does not depend on the sign of a factor"),
        ("close_wrist", "if quality.min() >= best + 1e-12:",
         "differs only when two fans' qualities are within 1e-12"),
        ("close_wrist", "if quality.min() > best - 1e-12:",
         "differs only when two fans' qualities are within 1e-12"),
    ],
    "store/shard": [
        ("decode_points", "return stored.astype(np.float32, copy=None)",
         "the same values; copying or not is invisible to the callers (none writes into it)"),
        ("decode_points", "return stored.astype(np.float32, )",
         "the same values; copying or not is invisible to the callers (none writes into it)"),
        ("decode_points", "return stored.astype(np.float32, copy=True)",
         "the same values; copying or not is invisible to the callers (none writes into it)"),
        ("keep_positive_sign",
         "bounds = np.concatenate([[0], np.cumsum(np.asarray(sizes, None))])",
         "the sizes are ints: cumsum gives int64 anyway"),
        ("keep_positive_sign", "bounds = np.concatenate([[0], np.cumsum(np.asarray(sizes, ))])",
         "the sizes are ints: cumsum gives int64 anyway"),
        ("validate_block_rows",
         'if b.ndim != 3 or b.shape[1:] != (4, 2) or b.dtype.kind not in "XXiuXX":',
         "X is no numpy dtype kind: the same kinds pass"),
    ],
    "geometry/sampling": [
        ("_sample_positions", "parts.append(surf - rng.normal(0.0, sigma, surf.shape))",
         "N(0, sigma) noise is symmetric: the same distribution of points"),
        ("_sample_positions", "sources.append(np.full(len(uni), -1, None))",
         "-1 fills an int64 array anyway (made int32 by sample_sdf)"),
        ("_sample_positions", "sources.append(np.full(len(uni), -1, ))",
         "-1 fills an int64 array anyway (made int32 by sample_sdf)"),
        ("joint_normalisation", "allv = np.vstack([np.asarray(hand_vertices, None),",
         "stacked with the float64 object vertices: promoted exactly"),
        ("joint_normalisation", "allv = np.vstack([np.asarray(hand_vertices, ),",
         "stacked with the float64 object vertices: promoted exactly"),
        ("joint_normalisation", "np.asarray(object_vertices, None)])",
         "stacked with the float64 hand vertices: promoted exactly"),
        ("joint_normalisation", "np.asarray(object_vertices, )])",
         "stacked with the float64 hand vertices: promoted exactly"),
        ("sample_sdf", "refine: bool = False) -> SdfSamples:",
         "refine has no effect since engine version 2 (documented)"),
    ] + [
        ("sample_sdf", f"{var} = {word}_sdf or MeshSDF({word}_vertices, {word}_faces, {arg})",
         "the name only labels the MeshSDF's error messages")
        for var, word in (("hand", "hand"), ("obj", "object"))
        for arg in ("name=None", "", f'name="XX{word}XX"', f'name="{word.upper()}"')
    ] + [
        ("sample_sdf", f"{r} = _unsort({m}.query(points[order], {args}), order)", why)
        for r, m in (("rh", "hand"), ("ro", "obj"))
        for args, why in (
            ("None, refine, presorted=True", "threads only sets parallelism: same results"),
            ("refine, presorted=True", "threads=True is 1 thread: same results"),
            ("threads, None, presorted=True", "refine has no effect (documented)"),
            ("threads, presorted=True", "refine has no effect (documented)"),
            ("threads, refine, presorted=None",
             "presorted=False: the query orders the points again; same results"),
            ("threads, refine, ", "presorted=False: the query orders the points again"),
            ("threads, refine, presorted=False",
             "the query orders the points again; same results, in the same row order"),
        )
    ] + [
        ("sample_surface", "tri = np.searchsorted(cdf, rng.random(n), )",
         "left and right differ only when a uniform draw equals a CDF value (probability 0)"),
        ("sample_surface", "tri = np.minimum(tri, len(faces) + 1)",
         "the clamp never acts: cdf[-1] is 1 exactly and draws are < 1"),
    ],
    "geometry/contact": [
        ("_bvh", "return fcl.CollisionObject(model, None)", "fcl's default is the identity"),
        ("_bvh", "return fcl.CollisionObject(model, )", "fcl's default is the identity"),
        ("_bvh", "model.beginModel(len(faces))", "capacity hints: fcl grows the model"),
        ("_bvh", "model.beginModel(len(vertices), )", "capacity hints: fcl grows the model"),
    ] + [
        ("_fcl_distance", line, "any common shift of both meshes leaves their distance and "
         "intersection unchanged (it only keeps fcl's coordinates small)")
        for line in (
            "centre = 0.5 * (np.minimum(hv.min(None), ov.min(0)) + np.maximum(hv.max(0), "
            "ov.max(0)))",
            "centre = 0.5 * (np.minimum(hv.min(0), ov.min(None)) + np.maximum(hv.max(0), "
            "ov.max(0)))",
            "centre = 0.5 * (np.minimum(hv.min(0), ov.min(0)) + np.maximum(hv.max(None), "
            "ov.max(0)))",
            "centre = 0.5 * (np.minimum(hv.min(0), ov.min(0)) + np.maximum(hv.max(0), "
            "ov.max(None)))",
            "centre = 1.5 * (np.minimum(hv.min(0), ov.min(0)) + np.maximum(hv.max(0), "
            "ov.max(0)))",
            "centre = 0.5 * (np.minimum(hv.min(0), ov.min(0)) - np.maximum(hv.max(0), "
            "ov.max(0)))",
        )
    ] + [
        ("_fcl_distance", line, "python-fcl's defaults: a default request, a fresh result")
        for line in ("fcl.collide(a, b, None, cres)", "dres = None",
                     "d = fcl.distance(a, b, None, dres)",
                     "d = fcl.distance(a, b, fcl.DistanceRequest(), None)",
                     "d = fcl.distance(a, b, fcl.DistanceRequest(), )")
    ] + [
        (func, f'{pre}as_mesh_arrays({args}, {arg}){post}',
         "the name only labels as_mesh_arrays' error messages")
        for func in ("contact_distances", "mesh_mesh_distance")
        for pre, args, word, post in (("hv, hf = ", "hand_vertices, hand_faces", "hand", ""),
                                      ("ov, of = ", "object_vertices, object_faces", "object",
                                       ""))
        for arg in ("None", "", f'"XX{word}XX"', f'"{word.upper()}"')
    ] + [
        ("contains_point", f"single = single_sided(*as_mesh_arrays(v, faces, {arg}))",
         "the name only labels as_mesh_arrays' error messages")
        for arg in ("None", "", '"XXmeshXX"', '"MESH"')
    ] + [
        ("contact_measures", f"{var} = {var} or MeshSDF({word}_vertices, {word}_faces, {arg})",
         "the name only labels the MeshSDF's error messages")
        for var, word in (("hand_sdf", "hand"), ("object_sdf", "object"))
        for arg in ("name=None", "", f'name="XX{word}XX"', f'name="{word.upper()}"')
    ] + [
        ("contact_distances", "hand_in = contains_point(ov, None, hv[0], object_single)",
         "with the single-sided form given, the faces are not used"),
        ("contact_distances", "obj_in = contains_point(hv, None, ov[0], hand_single)",
         "with the single-sided form given, the faces are not used"),
        ("contact_distances", "hand_in = contains_point(ov, of, hv[0], None)",
         "the single-sided form is computed again: the same"),
        ("contact_distances", "hand_in = contains_point(ov, of, hv[0], )",
         "the single-sided form is computed again: the same"),
        ("contact_distances", "obj_in = contains_point(hv, hf, ov[0], None)",
         "the single-sided form is computed again: the same"),
        ("contact_distances", "obj_in = contains_point(hv, hf, ov[0], )",
         "the single-sided form is computed again: the same"),
        ("contact_distances", "hand_in = contains_point(ov, of, hv[1], object_single)",
         "surfaces disjoint: every vertex of a closed mesh is inside the other or none is"),
        ("contact_distances", "obj_in = contains_point(hv, hf, ov[1], hand_single)",
         "surfaces disjoint: every vertex of a closed mesh is inside the other or none is"),
        ("contact_measures", "object_sdf.faces, hand_single=None,",
         "the single-sided form is computed again: the same"),
        ("contact_measures", "object_single=None)",
         "the single-sided form is computed again: the same"),
        ("contact_measures", "object_sdf.faces, object_single=object_sdf.single)",
         "the single-sided form is computed again: the same"),
        ("contact_measures", ")", "the single-sided form is computed again: the same"),
        ("contact_measures",
         "pen = float(max(0.0, -object_sdf.query(hand_sdf.vertices, None).distance.min()))",
         "threads only sets parallelism"),
        ("contact_measures",
         "pen = float(max(0.0, -object_sdf.query(hand_sdf.vertices, ).distance.min()))",
         "threads only sets parallelism"),
        ("contact_measures",
         "open_ = float(max(0.0, -hand_sdf.query(object_sdf.vertices, None).distance.min()))",
         "threads only sets parallelism"),
        ("contact_measures",
         "open_ = float(max(0.0, -hand_sdf.query(object_sdf.vertices, ).distance.min()))",
         "threads only sets parallelism"),
        ("contains_point", "p = np.asarray(point, ).reshape(3)",
         "compared with float64 bounds and converted by the winding number: exact"),
        ("contains_point", "p = np.asarray(point, None).reshape(3)",
         "compared with float64 bounds and converted by the winding number: exact"),
        ("contains_point", "v = np.asarray(vertices, None)",
         "only the box bounds come from v (exact min/max); the sum uses the single-sided form"),
        ("contains_point", "v = np.asarray(vertices, )",
         "only the box bounds come from v (exact min/max); the sum uses the single-sided form"),
        ("contains_point", "p = np.asarray(point, np.float64).reshape(None)",
         "for the (3,) point of every caller reshape(None) keeps (3,)"),
        ("contains_point", "if np.any(p <= v.min(axis=0)) or np.any(p > v.max(axis=0)):",
         "differs on the box's boundary only: there a point is on or outside the surface"),
        ("contains_point", "if np.any(p < v.min(axis=0)) or np.any(p >= v.max(axis=0)):",
         "differs on the box's boundary only: there a point is on or outside the surface"),
        ("contains_point", "if len(single.sign_faces) == 1:",
         "one triangle's winding number has magnitude <= 1/2, and with no sign face (a "
         "doubled Moebius strip, test_geometry_contact_mutants.py) the sum is empty, 0: "
         "False either way"),
        ("contains_point", "return bool(abs(w) >= WINDING_INSIDE_THRESHOLD)",
         "|w| = 1/2 exactly only on the surface (measure zero)"),
        ("vertex_vertex_distance",
         "d, _ = tree.query(np.asarray(object_vertices, np.float64), )", "k=1 is the default"),
        ("vertex_vertex_distance",
         "d, _ = tree.query(np.asarray(object_vertices, np.float64), k=2)",
         "the minimum over the two nearest is the nearest"),
    ] + [
        ("vertex_vertex_distance", line, "cKDTree works in float64 anyway")
        for line in ("d, _ = tree.query(np.asarray(object_vertices, None), k=1)",
                     "d, _ = tree.query(np.asarray(object_vertices, ), k=1)",
                     "tree = cKDTree(np.asarray(hand_vertices, None))",
                     "tree = cKDTree(np.asarray(hand_vertices, ))")
    ],
    "geometry/distance": [
        ("closest_point_on_triangles",
         "dt = np.result_type(np.asarray(points).dtype, np.asarray(tri).dtype, None)",
         "np.result_type reads None as float64: the same type"),
        ("closest_point_on_triangles", "out[m] = value[m] if (value.ndim == 2) or True else value",
         "every value assigned is an (N, 3) array (a corner or a point on an edge): ndim is 2"),
        ("closest_point_on_triangles", 'with np.errstate(divide=None, invalid="ignore"):',
         "as the next: x/0 does not occur (divide=None is numpy's default, 'warn')"),
        ("closest_point_on_triangles", 'with np.errstate(invalid="ignore"):',
         "x/0 needs a zero-area triangle in the face-interior branch, which its edge regions "
         "catch first (va = vb = vc = 0); the other divisions are 0/0 (invalid). With "
         "divide='raise', 400,000 random collinear triangles raised nothing"),
    ] + [
        ("closest_point_on_triangles", line,
         "differs only on the boundary of a corner's region, where the next region's formula "
         "gives the same corner (t = 0 or 1; the projection on a triangle is unique), or a 0/0 "
         "edge falls back to the nearest edge's closest point, that corner")
        for line in ("assign((d1 < 0) & (d2 <= 0), a)", "assign((d1 <= 0) & (d2 < 0), a)",
                     "assign((d3 > 0) & (d4 <= d3), b)", "assign((d3 >= 0) & (d4 < d3), b)",
                     "assign((d6 > 0) & (d5 <= d6), c)", "assign((d6 >= 0) & (d5 < d6), c)")
    ] + [
        ("closest_point_on_triangles", line,
         "differs only on the boundary of edge ac's region: the corners' regions, checked "
         "before, are closed; the face's (or edge bc's, for a collinear triangle) formula "
         "gives the same unique projection there")
        for line in ("m = (vb < 0) & (d2 >= 0) & (d6 <= 0)", "m = (vb <= 0) & (d2 > 0) & (d6 <= 0)",
                     "m = (vb <= 0) & (d2 >= 0) & (d6 < 0)")
    ] + [
        ("closest_point_on_triangles", line,
         "differs only on the boundary of edge bc's region (the face's formula gives the same "
         "projection there); a collinear triangle never reaches edge bc: edge ab or ac, "
         "checked before, holds the whole segment where a point projects (tested on all 6 "
         "corner orders)")
        for line in ("m = (va < 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)",
                     "m = (va <= 0) & ((d4 - d3) > 0) & ((d5 - d6) >= 0)",
                     "m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) > 0)")
    ] + [
        ("closest_point_on_triangles", line,
         "the value where the mask is False, never assigned (assign takes value[m] only)")
        for line in ("t = np.where(m, d1 / (d1 - d3), 1.0)", "t = np.where(m, d2 / (d2 - d6), 1.0)",
                     "t = np.where(m, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 1.0)")
    ] + [
        ("closest_point_on_triangles", f'd{k} = np.einsum("IJ,IJ->I", {x}, {y})',
         "einsum subscripts renamed consistently")
        for k, x, y in ((1, "ab", "ap"), (2, "ac", "ap"), (3, "ab", "bp"), (4, "ac", "bp"),
                        (5, "ab", "cp"), (6, "ac", "cp"))
    ] + [
        ("closest_point_on_triangles", line,
         "differs only on the boundary of edge ab's region (vc = 0, d1 = 0 or d3 = 0): the "
         "corners' regions, checked before, are closed; edge ac's, edge bc's or the face's "
         "formula gives the same unique projection there, and a zero-area triangle (vc = 0 "
         "everywhere) gets it from the edge holding the projection or the 0/0 fallback to the "
         "nearest edge (tested on all 6 corner orders; on 200,000 integer-lattice triangles and "
         "points, 30 % collinear, the same points to 1e-15)")
        for line in ("m = (vc < 0) & (d1 >= 0) & (d3 <= 0)",
                     "m = (vc <= 0) & (d1 > 0) & (d3 <= 0)",
                     "m = (vc <= 0) & (d1 >= 0) & (d3 < 0)")
    ] + [
        ("closest_point_on_triangles", "out[m] = None",
         "every assign() is a corner or edge region, whose closest point lies on the "
         "triangle's boundary; None stores NaN there, and the NaN fallback then computes the "
         "closest point of the nearest of the three edges: the same point (other rounding: "
         "1e-15 on 200,000 integer-lattice triangles)"),
    ] + [
        ("closest_point_on_triangles", line,
         "the fallback sees only triangles with a == b: the one 0/0 a finite triangle leaves "
         "is edge ab's d1 / (d1 - d3) with d1 = d3 = |ab|^2 = 0 (a == c and b == c are caught "
         "by edge ab or a corner; 400,000 random collinear, repeated-corner and near-point "
         "triangles at scales 1e-150 to 1e3 sent no a != b there, only products past "
         "float64's range did, at 1e-160 and 1e100). There segment a-b is the point a = b, "
         "on segment a-c = b-c: dropping or repeating an edge, keeping the last edge or the "
         "later of equal distances gives the same nearest point")
        for line in ("for i, j in ((1, 1), (0, 2), (1, 2)):",
                     "for i, j in ((0, 2), (0, 2), (1, 2)):",
                     "for i, j in ((0, 1), (1, 2), (1, 2)):",
                     "for i, j in ((0, 1), (0, 2), (2, 2)):",
                     "closer = None", "closer = d <= best_d")
    ] + [
        ("closest_point_on_triangles", 'd = np.einsum("IJ,IJ->I", on - q, on - q)',
         "einsum subscripts renamed consistently"),
    ] + [
        ("_closest_on_segments", line,
         "called only by the fallback, i.e. for a == b triangles (see above), whose NaN points "
         "lie outside the closed corner regions: they project strictly inside segment a-c "
         "(= b-c), 0 < t < 1, and the zero-length a-b has t = 0: the clip never acts")
        for line in ("return a + np.clip(t, None, 1.0)[:, None] * ab",
                     "return a + np.clip(t, 0.0, None)[:, None] * ab",
                     "return a + np.clip(t, 0.0, 2.0)[:, None] * ab")
    ] + [
        ("_closest_on_segments",
         "t = np.divide(along, length2, out=None, where=length2 > 0)",
         "t is left uninitialised only for the zero-length segment a-b (a == b): a finite "
         "value gives a + t 0 = a, a NaN or inf gives a NaN distance that never wins, and "
         "the point a lies on segment a-c, which is compared too: the same nearest point"),
    ] + [
        ("_closest_on_segments", f'{v} = np.einsum("IJ,IJ->I", {x}, ab)',
         "einsum subscripts renamed consistently")
        for v, x in (("length2", "ab"), ("along", "points - a"))
    ] + [
        ("CertifiedDistance.__init__", line, "libigl's binding converts to float64 / int64 "
         "itself: the same values (float32 vertices minus a float32 origin are float32 either "
         "way; int32 faces are exact)")
        for line in ("self._v = np.ascontiguousarray(vertices - self.origin, None)",
                     "self._v = np.ascontiguousarray(vertices - self.origin, )",
                     "self._f = np.ascontiguousarray(faces, None)",
                     "self._f = np.ascontiguousarray(faces, )")
    ] + [
        ("CertifiedDistance.query", line, "libigl returns the triangle ids as (N,) int64 "
         "already: the conversion and the reshape do nothing")
        for line in (f"return (np.sqrt(np.maximum(sq, 0.0)), np.asarray(tri, {tail},"
                     for tail in ("np.int64).reshape(None)", "None).reshape(-1)",
                                  ").reshape(-1)", "np.int64).reshape(-2)"))
    ] + [
        ("CertifiedDistance.query", "closer = esq <= sq",
         "a tie is the same distance, and the edge's owner triangle holds that edge's point, so "
         "it is a nearest triangle too and the point a closest point"),
        ("_sliver_edges",
         'longest2 = np.max([np.einsum("IJ,IJ->I", x, x) for x in (b - a, c - b, a - c)], '
         'axis=0)', "einsum subscripts renamed consistently"),
        ("_sliver_edges",
         "pairs = np.sort(f[sliver][:, [[0, 1], [1, 2], [2, 0]]].reshape(-2, 2))  # along "
         "each row", "numpy infers any negative reshape dimension like -1"),
    ] + [
        ("TriangleScene.distance", 'closest = ans["points"].numpy().astype(None) + self.origin',
         "astype(None) is astype(float64)"),
        ("TriangleScene._threads",
         "return default_threads() if (threads is None) or True else int(threads)",
         "threads only sets open3d's parallelism: the same results"),
    ] + [
        (func, line, "threads only sets open3d's parallelism: the same results")
        for func, line in (
            ("TriangleScene.closest_triangle", "ans = self._scene.compute_closest_points(q, )"),
            ("TriangleScene.closest_triangle",
             "ans = self._scene.compute_closest_points(q, nthreads=self._threads(None))"),
            ("TriangleScene.distance", "tri_id = self.closest_triangle(points, None)"),
            ("TriangleScene.distance", "tri_id = self.closest_triangle(points, )"),
            ("TriangleScene.distance", "ans = self._scene.compute_closest_points(q, )"),
            ("TriangleScene.distance",
             "ans = self._scene.compute_closest_points(q, nthreads=self._threads(None))"),
            ("TriangleScene.list_intersections", "self._o3c.Tensor(rays), )"),
            ("TriangleScene.list_intersections",
             "self._o3c.Tensor(rays), nthreads=self._threads(None)"),
            ("TriangleScene.first_hits", "ans = self._scene.cast_rays(self._o3c.Tensor(rays), )"),
            ("TriangleScene.first_hits",
             "ans = self._scene.cast_rays(self._o3c.Tensor(rays), nthreads=self._threads(None))"),
        )
    ],
    "geometry/double_sided": [
        ("fibonacci_sphere", "i = np.arange(n, dtype=None) + 0.5",
         "adding 0.5 makes the integer range float64: the same values"),
        ("fibonacci_sphere", "i = np.arange(n, ) + 0.5",
         "adding 0.5 makes the integer range float64: the same values"),
        ("_image_basis", "helper = np.array([0.0, 0.0, 2.0]) if abs(forward[2]) < 0.9 else "
         "np.array([1.0, 0.0, 0.0])", _HELPER),
        ("_image_basis", "helper = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.9 else "
         "np.array([2.0, 0.0, 0.0])", _HELPER),
        ("_EmbreeCaster.__init__", "vertices=np.ascontiguousarray(vertices, None),", _EMBREE_V),
        ("_EmbreeCaster.__init__", "vertices=np.ascontiguousarray(vertices, ),", _EMBREE_V),
        ("_EmbreeCaster.__init__", "indices=np.ascontiguousarray(faces, None),", _EMBREE_F),
        ("_EmbreeCaster.__init__", "indices=np.ascontiguousarray(faces, ),", _EMBREE_F),
        ("_EmbreeCaster.first_hits", "out = self.scene.run(o, d, output=2)",
         "embreex tests `output` for truth only"),
        ("_LazyCaster.first_hits", "self._caster = _EmbreeCaster(*self._args, )",
         "robust=True is _EmbreeCaster's default"),
    ] + [
        (func, line, "the name only labels as_mesh_arrays' error messages")
        for func, lines in (
            ("double_sided_test", ('name: str = "XXmeshXX") -> DoubleSidedResult:',
                                   'name: str = "MESH") -> DoubleSidedResult:',
                                   "return double_sided_triangles(vertices, faces, config, "
                                   "None)[0]",
                                   "return double_sided_triangles(vertices, faces, config, )[0]")),
            ("double_sided_triangles", (
                'name: str = "XXmeshXX") -> tuple[DoubleSidedResult, np.ndarray]:',
                'name: str = "MESH") -> tuple[DoubleSidedResult, np.ndarray]:',
                "v, f = as_mesh_arrays(vertices, faces, None)",
                "v, f = as_mesh_arrays(vertices, faces, )")),
            ("DoubleSidedCache.test", (
                'def test(self, vertices, faces, name: str = "XXmeshXX") -> DoubleSidedResult:',
                'def test(self, vertices, faces, name: str = "MESH") -> DoubleSidedResult:',
                "v, f = as_mesh_arrays(vertices, faces, None)",
                "v, f = as_mesh_arrays(vertices, faces, )")),
        )
        for line in lines
    ] + [
        (func, f'traversal: str = "{word}") -> tuple[int, int, {ret}]:',
         'only traversal == "robust" is tested for: any other value is the adaptive scheme')
        for func, ret in (("_observe", "int"), ("_observe_triangles", "np.ndarray"))
        for word in ("XXadaptiveXX", "ADAPTIVE")
    ] + [
        ("view_ray_origins",
         "return (row_part[:, None, :] + col_part[None, :, :]).reshape(-2, 3)",
         "numpy infers any negative reshape dimension like -1"),
        ("_observe_triangles", "min_height = np.divide(norm, edge_len, out=None, "
         "where=edge_len > 0)", _ZERO_AREA),
        ("_observe_triangles", "edge_eps = np.divide(DOUBLE_SIDED_EDGE_EPS, min_height, "
         "out=None,", _ZERO_AREA),
        ("_observe_triangles", "edge_eps = np.divide(DOUBLE_SIDED_EDGE_EPS, min_height, "
         "out=np.full_like(norm, None),", _ZERO_AREA),
        ("_observe_triangles", "eps_ext = np.append(edge_eps, np.inf).astype(None)",
         "compared with float32 barycentrics: differs only when one equals the float32 "
         "margin exactly (a tie)"),
        ("_observe_triangles", "eps_ext = np.append(edge_eps, None).astype(np.float32)",
         "entry -1 is a miss's, and a miss is never a back-face hit: never read"),
        ("_observe_triangles", "pix = (np.arange(res, dtype=None) + 0.5) / res * 2.0 - 1.0",
         "adding 0.5 makes the integer range float64: the same values"),
        ("_observe_triangles", "pix = (np.arange(res, ) + 0.5) / res * 2.0 - 1.0",
         "adding 0.5 makes the integer range float64: the same values"),
        ("_observe_triangles", "first_side = np.zeros(n_tri, None)  # 0 unseen, +1 front "
         "(normal to camera), -1 back", _SIDES_DTYPE),
        ("_observe_triangles", "first_side = np.zeros(n_tri, )  # 0 unseen, +1 front "
         "(normal to camera), -1 back", _SIDES_DTYPE),
        # Not listed although equivalent: "cast_robust = None" as the initial value (None is
        # falsy like False and reassigned after each view), because the same text at the end
        # of the loop is a mutant that is not equivalent; matched by text, the entry would
        # hide it (docs/testing.md).
        ("_observe_triangles", "break",
         "unreachable: a normalised mesh lies inside the unit sphere, so every pixel window "
         "is non-empty and view_ray_origins never returns None here"),
        ("_observe_triangles", "ray_dir = direction.astype(None)[None, :]  # one direction "
         "for all rays", "both casters convert the direction to float32 themselves"),
        ("_observe_triangles", "back_tri = np.append(cos >= 0, False)  # index -1 (a miss) is "
         "not a back face", "differs only at cos exactly 0: a degenerate triangle (zero "
         "normal, never hit) or a ray parallel to the triangle's plane (a tie)"),
        ("_observe_triangles", "hits = fast.first_hits(origins, ray_dir, with_uv=None)",
         "None is falsy: the triangles only, as with False"),
        ("_observe_triangles", "bu = bv = np.zeros(0, None)",
         "empty: there is no back-face hit"),
        ("_observe_triangles", "bu = bv = np.zeros(0, )", "empty: there is no back-face hit"),
        ("_observe_triangles", "bu = bv = np.zeros(1, np.float32)",
         "only without back-face hits: one element broadcast against the empty margins is "
         "still empty"),
        ("_observe_triangles", "cast_robust = robust is not None and n_back > "
         "DOUBLE_SIDED_ROBUST_SWITCH * max(n_hit, 2)", "differs only for n_hit <= 1, where "
         "the integer n_back exceeds 0.25 exactly when it exceeds 0.5"),
        ("_observe_triangles", "counted = np.append(np.abs(cos) > DOUBLE_SIDED_GRAZING_COS, "
         "False)[hits]", "differs only when |cos| equals 1e-3 exactly (a tie)"),
        ("_observe_triangles", "near_edge = np.minimum(np.minimum(bu, bv), 1.0 - bu - bv) <= "
         "eps_ext[hits[back]]", "differs only when a float32 barycentric coordinate equals "
         "the margin exactly (a tie)"),
        ("_observe_triangles", "counted[back[near_edge]] = None",
         "None stored into a bool array is False"),
        ("_observe_triangles", "side = np.where(cos < 0, 1, -1).astype(None)  # front when "
         "the normal faces the camera", _SIDES_DTYPE),
        ("_observe_triangles", "side = np.where(cos <= 0, 1, -1).astype(np.int8)  # front "
         "when the normal faces the camera", "differs only at cos exactly 0, a grazing "
         "triangle, never counted: its side is never used"),
        ("_observe_triangles", "side = np.where(cos < 0, 2, -1).astype(np.int8)  # front when "
         "the normal faces the camera", _SIDE_LABELS),
        ("_observe_triangles", "side = np.where(cos < 0, 1, -2).astype(np.int8)  # front when "
         "the normal faces the camera", _SIDE_LABELS),
    ],
    "geometry/winding": [
        ("exact_winding_numbers", line,
         "the batch size only bounds memory: each point's sum is the same in any batch "
         "(the step stays >= 1)")
        for line in ("vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, "
                     "batch_elems: int = 4000001",
                     "step = max(2, batch_elems // max(1, len(f)))",
                     "step = max(1, batch_elems // max(2, len(f)))")
    ] + [
        ("exact_winding_numbers", line,
         "the vertices are only indexed and subtracted from the float64 points: float32 or "
         "int vertices are promoted exactly")
        for line in ("v = np.asarray(vertices, None)", "v = np.asarray(vertices, )")
    ] + [
        ("exact_winding_numbers", line, "the faces only index the vertices: int32 or int64 "
         "give the same rows")
        for line in ("f = np.asarray(faces, None)", "f = np.asarray(faces, )")
    ] + [
        ("exact_winding_numbers", line,
         "the points are only sliced and subtracted from the float64 vertices: promoted "
         "exactly")
        for line in ("p = np.asarray(points, None)", "p = np.asarray(points, )")
    ] + [
        ("exact_winding_numbers", line, "einsum subscripts renamed consistently")
        for line in ('det = np.einsum("IJK,IJK->IJ", a, np.cross(b, c))',
                     '+ np.einsum("IJK,IJK->IJ", a, b) * lc',
                     '+ np.einsum("IJK,IJK->IJ", b, c) * la',
                     '+ np.einsum("IJK,IJK->IJ", c, a) * lb')
    ] + [
        ("fast_winding_numbers", line,
         "another common shift of the vertices and the points: winding numbers do not change "
         "under a translation, the centring only speeds up the approximation's tree (the "
         "comment: values identical), and the exact recomputation near 0.5 takes the "
         "unshifted inputs")
        for line in ("centre = 1.5 * (np.min(vertices, axis=0) + np.max(vertices, axis=0))",
                     "centre = 0.5 * (np.min(vertices, axis=0) - np.max(vertices, axis=0))",
                     "centre = 0.5 * (np.min(vertices, axis=None) + np.max(vertices, axis=0))",
                     "centre = 0.5 * (np.min(vertices, ) + np.max(vertices, axis=0))",
                     "centre = 0.5 * (np.min(vertices, axis=0) + np.max(vertices, axis=None))",
                     "centre = 0.5 * (np.min(vertices, axis=0) + np.max(vertices, ))")
    ] + [
        ("fast_winding_numbers", line, "point-cloud-utils returns (N,) float64 for float64 "
         "input: the conversion and the reshape do nothing (reshape(None) keeps the shape)")
        for line in (").reshape(None)", "None,", ").reshape(-1)", ").reshape(-2)")
    ] + [
        ("fast_winding_numbers", line, "point-cloud-utils takes int32 faces too (tried): the "
         "same indices")
        for line in ("np.ascontiguousarray(faces, None),", "np.ascontiguousarray(faces, ),")
    ] + [
        ("fast_winding_numbers",
         "ambiguous = np.flatnonzero(np.abs(w - WINDING_INSIDE_THRESHOLD) <= "
         "FAST_WINDING_EXACT_MARGIN)",
         "differs only where an approximate value is exactly 0.5 +- the margin (a float "
         "equality); approximate or exact, it is then 0.25 from the threshold: the same "
         "side, the point recomputed or not"),
    ] + [
        ("hierarchical_exact_winding_numbers", line,
         "libigl's binding converts float32 points and vertices, and int32 faces, itself: "
         "the same values (tried: float32 vertices with float64 points give the float64 "
         "result)")
        for line in ("p = np.ascontiguousarray(points, None)", "p = np.ascontiguousarray(points, )",
                     "return np.asarray(igl.winding_number(np.ascontiguousarray(vertices, None),",
                     "return np.asarray(igl.winding_number(np.ascontiguousarray(vertices, ),",
                     "np.ascontiguousarray(faces, None), p),", "np.ascontiguousarray(faces, ), p),")
    ] + [
        ("hierarchical_exact_winding_numbers", line, "libigl returns (N,) float64 already: the "
         "conversion and the reshape do nothing (reshape(None) keeps the shape)")
        for line in ("np.float64).reshape(None)", "None).reshape(-1)", ").reshape(-1)",
                     "np.float64).reshape(-2)")
    ] + [
        ("ray_winding_numbers", line,
         "the points are compared with the float64 box and subtracted from the scene's "
         "float64 origin before the float32 rays are made (TriangleScene.list_intersections): "
         "promoted exactly")
        for line in ("points = np.asarray(points, None)", "points = np.asarray(points, )")
    ] + [
        ("ray_winding_numbers", line, "threads only sets open3d's parallelism: the same hits")
        for line in ("result[in_box] = ray_winding_numbers(scene, face_normals, points[in_box], "
                     "n_rays, None)",
                     "result[in_box] = ray_winding_numbers(scene, face_normals, points[in_box], "
                     "n_rays, )",
                     "ray_ids, tri = scene.list_intersections(pts, np.broadcast_to(d, pts.shape), "
                     "None)",
                     "ray_ids, tri = scene.list_intersections(pts, np.broadcast_to(d, pts.shape), "
                     ")")
    ] + [
        ("ray_winding_numbers", "first = (n_rays + 2) // 2",
         "(n + 1) // 2 == (n + 2) // 2 for odd n, and n_rays is checked odd"),
        ("ray_winding_numbers", "if n_rays == 2:",
         "with one ray counts has one row: no point is undecided and the result is counts[0] "
         "anyway (n_rays = 2 is refused before)"),
        ("ray_winding_numbers", "undecided = np.flatnonzero((counts != counts[1]).any(axis=0))",
         "n_rays >= 3 here (1 returned before): with >= 2 rows, some row differs from row 1 "
         "exactly when some row differs from row 0"),
        ("ray_winding_numbers", "result[undecided] = np.median(allc, axis=0).astype(None)",
         "the median of an odd number of integer counts is one of them: exact in float64, "
         "and the assignment into the int64 result converts it back"),
    ] + [
        ("_patch_lies_on_mesh",
         'probes = np.einsum("KJ,TJD->TKD", bary, patch_tris).reshape(-1, 3)',
         "einsum subscripts renamed consistently"),
        ("_patch_lies_on_mesh",
         'probes = np.einsum("kj,tjd->tkd", bary, patch_tris).reshape(-2, 3)',
         "numpy infers any negative reshape dimension like -1"),
    ] + [
        ("PatchedWinding.build", line, "numpy infers any negative reshape dimension like -1")
        for line in ("a = faces.reshape(-2)", "b = faces[:, [1, 2, 0]].reshape(-2)")
    ] + [
        ("PatchedWinding.build", f"for u, w_ in zip(ba.tolist(), bb.tolist(), {arg}):",
         "ba and bb are one mask of two arrays of equal length: strict has nothing to check")
        for arg in ("strict=None", "", "strict=False")
    ] + [
        ("PatchedWinding.build", line, "a list of Python ints (or of pairs of them) is int64 "
         "anyway")
        for line in ("loops.append(np.asarray(loop, None))", "loops.append(np.asarray(loop, ))",
                     "np.asarray(slices, None))", "np.asarray(slices, ))")
    ] + [
        ("PatchedWinding.build", line,
         "the slit branch is unreachable and does nothing: a loop of 2 needs boundary "
         "half-edges u->v and v->u, but each is the other's reverse, so neither is on the "
         "boundary (and a loop of 1, u->u, is its own reverse); its `continue` is the last "
         "statement of the loop body anyway")
        for line in ("elif len(loop) != 2:  # two half-edges u->v->u: a slit, patched by nothing",
                     "elif len(loop) == 3:  # two half-edges u->v->u: a slit, patched by nothing",
                     "break")
    ] + [
        ("PatchedWinding.build",
         "areas.append(0.5 * np.cross(corners[:, 1] + corners[:, 0],",
         "adds sum_i c0_i x (c - c0_i) = (sum_i c0_i) x c = n c x c = 0: the corners c0 are the "
         "ring's vertices and c is their mean (the same vector area up to rounding)"),
        ("PatchedWinding.build", "corners[:, 2] - corners[:, 1]).sum(axis=0))",
         "(c1 - c0) x (c2 - c1) = (c1 - c0) x (c2 - c0) - (c1 - c0) x (c1 - c0): the cross "
         "product of two edges of a triangle, from either corner"),
    ] + [
        ("PatchedWinding._patch_exact", line, "numpy infers any negative reshape dimension like -1")
        for line in ("flat = tri.reshape(-2, 3)", "f = np.arange(len(flat)).reshape(-2, 3)")
    ] + [
        ("PatchedWinding.patches_winding", line,
         "the batch size only bounds memory: each point's terms are the same in any batch "
         "(the step stays >= 1)")
        for line in ("step = max(2, 2_000_000 // max(1, h))", "step = max(1, 2000001 // max(1, h))",
                     "step = max(1, 2_000_000 // max(2, h))")
    ] + [
        ("PatchedWinding.patches_winding",
         'far_term = -np.einsum("NHK,HK->NH", d, self.patch_vector_areas) / (',
         "einsum subscripts renamed consistently"),
    ] + [
        ("PatchedWinding.__call__", line, "threads only sets open3d's parallelism: the same hits")
        for line in ("closed = ray_winding_numbers(self.scene, self.normals, points, n_rays, None)",
                     "closed = ray_winding_numbers(self.scene, self.normals, points, n_rays, )")
    ] + [
        ("PatchedWinding.__call__",
         "amb = np.flatnonzero(np.abs(w - WINDING_INSIDE_THRESHOLD) <= self.MARGIN)",
         "differs only where the value is exactly 0.5 +- 0.1 (a float equality); recomputed "
         "or not, it is then 0.1 from the threshold, and the dipole terms' error is far "
         "below that (under 0.01 in the tests): the same side"),
    ],
    "geometry/signed": [
        ("MeshSDF.__init__", f"self.topology = mesh_topology(sv, sf, {arg})",
         "welded=True only skips welding the single-sided mesh's vertices, which single_sided "
         "already welded: welding them again is the identity, the same topology")
        for arg in ("welded=None", "", "welded=False")
    ] + [
        ("MeshSDF.__init__", 'self._patched = ""',
         "only read when the method is patched_winding, where it is the PatchedWinding"),
    ] + [
        ("MeshSDF.__init__", line,
         "the orientation only scales the normals whose dot products' signs "
         "ray_winding_numbers counts: a factor 2 keeps every sign")
        for line in ("self._orientation = -2 if (self.topology.is_closed and "
                     "self.topology.volume < 0) else 1",
                     "self._orientation = -1 if (self.topology.is_closed and "
                     "self.topology.volume < 0) else 2")
    ] + [
        ("MeshSDF.__init__", "self._orientation = -1 if (self.topology.is_closed and "
         "self.topology.volume <= 0) else 1",
         "differs only for a closed mesh of signed volume exactly 0 (parts of opposite "
         "orientation and equal volume), which no orientation signs right everywhere"),
        ("MeshSDF.winding", "self.scene, self.face_normals / self._orientation, points, "
         "WINDING_RAYS, threads", "the orientation is +-1: dividing by it is multiplying"),
        ("MeshSDF.winding", "return w.astype(None), 0", "numpy's default dtype is float64"),
    ] + [
        (func, line, "threads only sets the native queries' parallelism: the same answers")
        for func, line in (
            ("MeshSDF.winding", "self.scene, self.face_normals * self._orientation, points, "
             "WINDING_RAYS, None"),
            ("MeshSDF.winding", "self.scene, self.face_normals * self._orientation, points, "
             "WINDING_RAYS, )"),
            ("MeshSDF.winding", "return self._patched(points, WINDING_RAYS, None)"),
            ("MeshSDF.winding", "return self._patched(points, WINDING_RAYS, )"),
            ("MeshSDF.query", "w, k = self.winding(q, None)"),
            ("MeshSDF.query", "w, k = self.winding(q, )"),
            ("signed_distance",
             "result = MeshSDF(vertices, faces, method=method).query(points, None)"),
            ("signed_distance",
             "result = MeshSDF(vertices, faces, method=method).query(points, )"))
    ] + [
        ("MeshSDF.query", "def query(self, points, threads: int | None = None, refine: bool "
         "= False,", "refine has no effect (documented: accepted for compatibility)"),
    ] + [
        ("MeshSDF.query", line,
         "the order of the points within a batch only serves locality: each point's distance "
         "and winding number are its own (test_query_order_is_only_for_locality; the exactly "
         "recomputed fast-winding values can differ in the last bit, which decides no sign)")
        for line in ("presorted: bool = True) -> SignedDistanceResult:",
                     "order = s + (np.arange(m) if (presorted) and False else "
                     "spatial_order(p[s : s + m]))",
                     "order = s + (np.arange(m) if (presorted) or True else "
                     "spatial_order(p[s : s + m]))")
    ] + [
        ("MeshSDF.query", line,
         "every consumer converts the points to float64 itself: integer and float32 points "
         "give bit-identical answers (test_query_result_dtypes_and_order_for_any_input_dtype)")
        for line in ("p = np.ascontiguousarray(points, dtype=None)",
                     "p = np.ascontiguousarray(points, )")
    ] + [
        ("MeshSDF.query", "dist[order] = np.where(w >= WINDING_INSIDE_THRESHOLD, -d, d)",
         "differs only at a winding number of exactly 0.5: on the surface (d = 0, and -0.0 == "
         "0.0) or a float tie of an exact sum"),
    ],
    "filters": [
        ("implausible_hand", 'f"its MANO hand (> {limit * 1001.0:.2f} mm)")',
         "message text: both configured limits (5 mm, 1 mm) print the same to 0.01 mm"),
    ] + [
        ("reason_key", line, "only the text before the first colon is kept: any maxsplit "
         "gives the same first piece")
        for line in ('return reason.split(":", )[0].strip() if reason else ""',
                     'return reason.split(":", 2)[0].strip() if reason else ""')
    ],
    "datasets/dexycb/splits": [
        ("_construct_tuple", f"return tuple(loader.construct_sequence(node, {arg}))",
         "PyYAML fills the deferred inner collections before load returns: the same value")
        for arg in ("deep=None", "", "deep=False")
    ] + [
        ("load_yaml", f'def load_yaml(path: str | os.PathLike, what: str = "{w}"):',
         "`what` only names the file in messages")
        for w in ("XXYAML fileXX", "yaml file", "YAML FILE")
    ] + [
        ("load_yaml", "_check_yaml_events(yaml.parse(text, Loader=_MetaLoader), None, what)",
         "path only names the file in messages"),
        ("load_yaml", "_check_yaml_events(yaml.parse(text, Loader=_MetaLoader), path, None)",
         "`what` only names the file in messages"),
        ("load_yaml", "_check_yaml_events(yaml.parse(text, ), path, what)",
         "parsing builds no object: the default loader's parser gives the same events"),
        ("load_yaml", 'text = data.decode("UTF-8")', "codec names are case-insensitive"),
    ] + [
        ("read_sequence_meta", f"meta = load_yaml(path, {arg})",
         "`what` only names the file in messages")
        for arg in ("None", "", '"XXsequence meta.ymlXX"', '"SEQUENCE META.YML"')
    ] + [
        ("build_split_index", "break",
         "every split's sequence_ind ascends (`_seqs` and `range` in `_DEFINITIONS`, the only "
         "source of `d`): once q >= len(seqs) so is every later q, which `continue` skips too"),
    ],
    "geometry/twins": [
        # weld_positions
        ("weld_positions", "rows = v.view(np.dtype((np.void, v.dtype.itemsize * 3))).reshape(None)",
         "reshape(None) keeps the (V, 1) shape of the void view; np.unique without an axis "
         "flattens it: the same rows and first indices, and the inverse is flattened by "
         "reshape(-1) below"),
        ("weld_positions", "rows = v.view(np.dtype((np.void, v.dtype.itemsize * 3))).reshape(-2)",
         _NEG_RESHAPE),
        ("weld_positions", "order = np.argsort(first, kind=None)",
         _NO_TIES),
        ("weld_positions", "order = np.argsort(first, )",
         _NO_TIES),
        ("weld_positions", 'order = np.argsort(first, kind="STABLE")',
         _NO_TIES),
        ("weld_positions", "return v[first[order]], rank[inverse.reshape(None)].astype(np.int64)",
         "np.unique of the 1-D `rows` returns a 1-D inverse: reshape(None) keeps it"),
        ("weld_positions", "return v[first[order]], rank[inverse.reshape(-2)].astype(np.int64)",
         _NEG_RESHAPE),
        # single_sided
        ("single_sided", "fw = inverse[np.asarray(faces, None)]",
         _INT_FACES),
        ("single_sided", "fw = inverse[np.asarray(faces, )]",
         _INT_FACES),
        ("single_sided", "s = np.sort(fw[good], )",
         "np.sort's default axis is the last: the rows of the 2-D array"),
        ("single_sided", "if n_v <= _SCALAR_KEY_MAX_VERTICES:",
         "at n_v = 2,000,000 exactly the scalar key (a n + b) n + c < n^3 = 8e18 < 2^63 is exact "
         "and orders the triples like the rows: both branches give the same sets, representatives "
         "and order (test_row_keys_give_the_scalar_keys_sets)"),
        ("single_sided", "group = group.reshape(None)",
         "np.unique's inverse of the 1-D key (or of the rows with axis=0) is 1-D already: "
         "reshape(None) keeps it"),
        ("single_sided", "group = group.reshape(-2)", _NEG_RESHAPE),
        ("single_sided", "n_even = np.bincount(group, weights=even, "
         "minlength=len(first)).astype(None)",
         "float64 counts of at most F faces are exact and only compared with 0 and `counts`"),
        ("single_sided", "n_even = np.bincount(group, weights=even, ).astype(np.int64)",
         "every set label 0 .. len(first) - 1 occurs in `group`: the bincount has len(first) "
         "entries anyway"),
        ("single_sided", "flip = orientation[keep] <= 0",
         "kept orientations are non-zero (keep = orientation != 0)"),
        ("single_sided", "flip = orientation[keep] < 1",
         "kept orientations are -1 or +1: < 1 and < 0 agree"),
        # _manifold_pairs
        ("_manifold_pairs", "a = faces.reshape(-2)", _NEG_RESHAPE),
        ("_manifold_pairs", "b = faces[:, [1, 2, 0]].reshape(-2)", _NEG_RESHAPE),
        ("_manifold_pairs", "und = np.minimum(a, b) * n_v - np.maximum(a, b)",
         "a n_v - b is still one-to-one on 0 <= a <= b < n_v (|b - b'| < n_v), only ordered "
         "otherwise; the keys are only grouped"),
        ("_manifold_pairs", "order = np.argsort(und, kind=None)",
         _HALF_EDGES),
        ("_manifold_pairs", "order = np.argsort(und, )",
         _HALF_EDGES),
        ("_manifold_pairs", 'order = np.argsort(und, kind="STABLE")',
         _HALF_EDGES),
        # _orient_patches
        ("_orient_patches", "ones = np.ones(len(r), None)",
         _ONES),
        ("_orient_patches", "ones = np.ones(len(r), )",
         _ONES),
        # one entry per mutant: the two connected_components calls give the same texts
        ("_orient_patches", "directed=None)", _WEAK),
        ("_orient_patches", ")", _WEAK),
        ("_orient_patches", "_, cover = connected_components(coo_matrix((ones, (r, c)), shape=(3 "
         "* n_f,) * 2),",
         "the n_f extra nodes are isolated: the components of the first 2 n_f nodes are the same "
         "sets, and only labels of nodes < n_f are compared, for equality"),
        ("_orient_patches", "directed=True)", _WEAK),
        ("_orient_patches", "directed=None)", _WEAK),
        ("_orient_patches", ")", _WEAK),
        ("_orient_patches", "directed=True)", _WEAK),
        ("_orient_patches", "seen = (front - back) / rel",
         "rel is +-1: x / rel == x * rel exactly (float weights either way)"),
        ("_orient_patches", "patch_vote = np.bincount(patch, weights=seen, )", _PATCH_LABELS),
        ("_orient_patches", "fixed_vote = np.bincount(patch, weights=np.where(free, 0, rel), )",
         _PATCH_LABELS),
        ("_orient_patches", 'vol = np.einsum("ij,ij->i", a, np.cross(b, d)) / rel', _REL),
        ("_orient_patches", 'vol = np.einsum("IJ,IJ->I", a, np.cross(b, d)) * rel',
         "einsum subscripts renamed consistently"),
        ("_orient_patches", "patch_volume = np.bincount(patch, weights=vol, )", _PATCH_LABELS),
        ("_orient_patches", "patch_open = np.bincount(patch, weights=open_face, ) > 0",
         _PATCH_LABELS),
        ("_orient_patches", "decision[closed_left] = np.where(patch_volume[closed_left] < 0, -2, "
         "1)",
         _DECISION_SIGN),
        ("_orient_patches", "decision[closed_left] = np.where(patch_volume[closed_left] < 0, -1, "
         "2)",
         _DECISION_SIGN),
        ("_orient_patches", "orientation = (decision[patch] * rel).astype(None)",
         "float64 -1 / 0 / +1: single_sided only compares the orientation with 0"),
        ("_orient_patches", "orientation = (decision[patch] / rel).astype(np.int64)", _REL),
        ("_orient_patches", "orientation[still & ~free] = 2",
         "2 is kept (!= 0) and not flipped (not < 0), like 1"),
        # _visibility
        ("_visibility", "caster = _make_caster(None, vn, faces, robust=True)  # Embree, else "
         "open3d",
         _BACKEND),
        ("_visibility", 'caster = _make_caster("auto", vn, faces, )  # Embree, else open3d',
         "robust=True is _make_caster's default"),
        ("_visibility", 'caster = _make_caster("XXautoXX", vn, faces, robust=True)  # Embree, '
         "else open3d",
         _BACKEND),
        ("_visibility", 'caster = _make_caster("AUTO", vn, faces, robust=True)  # Embree, else '
         "open3d",
         _BACKEND),
        ("_visibility", "front = np.zeros(n_f, None)",
         _COUNTS),
        ("_visibility", "front = np.zeros(n_f, )",
         _COUNTS),
        ("_visibility", "back = np.zeros(n_f, None)",
         _COUNTS),
        ("_visibility", "back = np.zeros(n_f, )",
         _COUNTS),
        ("_visibility", "pix = (np.arange(resolution, dtype=None) + 0.5) / resolution * 2.0 - 1.0",
         _ARANGE),
        ("_visibility", "pix = (np.arange(resolution, ) + 0.5) / resolution * 2.0 - 1.0",
         _ARANGE),
        ("_visibility", "break",
         "unreachable: a normalised mesh lies inside the unit sphere, so every pixel window is "
         "non-empty and view_ray_origins never returns None here"),
        ("_visibility", "with_uv=False), None)",
         _IDS),
        ("_visibility", "with_uv=False), )",
         _IDS),
        ("_visibility", "with_uv=None), np.int64)",
         "None is falsy: the triangles only, as with False"),
        ("_visibility", "hits = np.asarray(caster.first_hits(origins, "
         "direction.astype(None)[None, :],",
         "both casters convert the direction to float32 themselves"),
        ("_visibility", "counted = np.abs(cos) > DOUBLE_SIDED_GRAZING_COS",
         "differs only when |cos| equals 1e-3 exactly (a tie)"),
        ("_visibility", "facing = counted & (cos <= 0)",
         "cos = 0 is never counted (|cos| >= 1e-3 is required): the same front hits"),
    ],
    "geometry/mesh": [
        ("_components", "rows = faces[:, [1, 1, 2]].reshape(-1)", _TRI_LINKED),
        ("_components", "rows = faces[:, [0, 2, 2]].reshape(-1)", _TRI_LINKED),
        ("_components", "cols = faces[:, [2, 2, 0]].reshape(-1)", _TRI_LINKED),
        ("_components", "cols = faces[:, [1, 2, 1]].reshape(-1)", _TRI_LINKED),
        ("_components", "rows = faces[:, [0, 1, 2]].reshape(-2)", _NEG_RESHAPE),
        ("_components", "cols = faces[:, [1, 2, 0]].reshape(-2)", _NEG_RESHAPE),
        ("_components", "graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), "
         "shape=None)", _COO_SHAPE),
        ("_components", "graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), )",
         _COO_SHAPE),
        ("_components", "graph = coo_matrix((np.ones(len(rows), None), (rows, cols)), "
         "shape=(n_vertices,) * 2)",
         "the entries only mark edges: connected_components reads the sparsity pattern "
         "(a sparse graph's explicit zeros are edges too), whatever their dtype"),
        ("_components", "graph = coo_matrix((np.ones(len(rows), ), (rows, cols)), "
         "shape=(n_vertices,) * 2)",
         "the entries only mark edges: connected_components reads the sparsity pattern "
         "(a sparse graph's explicit zeros are edges too), whatever their dtype"),
        ("_components", "_, labels = connected_components(graph, directed=None)",
         "None is falsy: undirected, as with False"),
        ("_components", "_, labels = connected_components(graph, )", _WEAK),
        ("_components", "_, labels = connected_components(graph, directed=True)", _WEAK),
        ("_components", "face_labels = labels[faces[:, 1]]",
         "the three vertices of a face are in one component: any one gives its label"),
        ("_coplanar_part_faces", "cmax = np.full(group.max() + 1, -2)",
         "np.unique's inverse uses every group 0 .. max, so maximum.at overwrites every "
         "initial value with a component label >= 0"),
        ("_coplanar_part_faces", "n /= np.sign(n[np.arange(len(n)), first])[:, None]",
         "the sign is +-1 (first picks a coordinate > 1e-12 of a unit vector, never 0): "
         "x / s == x * s exactly"),
        ("_coplanar_part_faces",
         "size = float(np.linalg.norm(v.max(0) - v.min(0))) or 2.0",
         "the fallback is used only when all vertices coincide; then every face has zero "
         "area, d is empty and nothing reads size (the no-plane guard returns 0 first)"),
        ("_coplanar_part_faces", 'd = np.einsum("IJ,IJ->I", n, v[f[ok, 0]]) / size', _UPPER),
        ("_coplanar_part_faces", "key = np.ascontiguousarray(np.floor(np.c_[n * 1e6, d * 1e6] "
         "+ shift).astype(None))", _FLOOR_BYTES),
        ("_coplanar_part_faces", "_, group = np.unique(key.view(np.dtype((np.void, 32)))"
         ".reshape(None), return_inverse=True)", _RESHAPE_NONE_2),
        ("_coplanar_part_faces", "_, group = np.unique(key.view(np.dtype((np.void, 32)))"
         ".reshape(-2), return_inverse=True)", _NEG_RESHAPE),
        ("_coplanar_part_faces", "group = group.reshape(None)", _RESHAPE_NONE),
        ("_coplanar_part_faces", "group = group.reshape(-2)", _NEG_RESHAPE),
        ("mesh_hash", "h.update(np.asarray(v.shape, None).tobytes())", _SHAPE_INT),
        ("mesh_hash", "h.update(np.asarray(v.shape, ).tobytes())", _SHAPE_INT),
        ("mesh_hash", "h.update(np.asarray(f.shape, None).tobytes())", _SHAPE_INT),
        ("mesh_hash", "h.update(np.asarray(f.shape, ).tobytes())", _SHAPE_INT),
        ("mesh_topology", "coplanar = _coplanar_part_faces(v, f, labels) if components >= 1 "
         "else 0", _ONE_COMP),
        ("mesh_topology", "coplanar = _coplanar_part_faces(v, f, labels) if (components > 1) "
         "or True else 0", _ONE_COMP),
        ("mesh_topology", "v, f = weld_exact(np.asarray(vertices, np.float64), "
         "np.asarray(faces, None))", _FACE_INTS),
        ("mesh_topology", "v, f = weld_exact(np.asarray(vertices, np.float64), "
         "np.asarray(faces, ))", _FACE_INTS),
        ("mesh_topology", "a = f.reshape(-2)", _NEG_RESHAPE),
        ("mesh_topology", "b = f[:, [1, 2, 0]].reshape(-2)", _NEG_RESHAPE),
        ("mesh_topology", "undirected = lo * n - hi", _EDGE_KEY),
        ("mesh_topology", "undirected = lo / n + hi", _EDGE_KEY),
        ("mesh_topology", "forward = (a < b).astype(None)  # direction of the half-edge along "
         "its undirected edge",
         "float64 0/1 flags: their reduceat sums are small exact integers, compared with 1"),
        ("mesh_topology", "forward = (a <= b).astype(np.int64)  # direction of the half-edge "
         "along its undirected edge",
         "a == b never happens: welded faces have three distinct vertices (weld_exact drops "
         "the others; welded=True promises it)"),
        ("mesh_topology", 'order = np.argsort(undirected, kind=None)', _SORT_KIND),
        ("mesh_topology", "order = np.argsort(undirected, )", _SORT_KIND),
        ("mesh_topology", 'order = np.argsort(undirected, kind="STABLE")', _SORT_KIND),
        ("signed_volume", 'return float(np.einsum("IJ,IJ->I", a, np.cross(b, d)).sum() / 6.0)',
         _UPPER),
        ("weld_exact", "f = inverse.reshape(None)[faces]", _RESHAPE_NONE),
        ("weld_exact", "f = inverse.reshape(-2)[faces]", _NEG_RESHAPE),
    ],
}
