"""Surviving mutants judged equivalent, per module, for bench/mutation.py (issue 17).

Each entry: (function, the mutated line exactly as `mutmut show` prints it after the '+',
stripped; several lines joined by one space, why no test can tell it from the original).
Matched by text, so renumbered mutants keep their verdict; an edit of the line drops it and
the survivor is reported again, to be judged again. docs/testing.md lists the same entries.
"""

_F64 = "the value is converted to float64 exactly where it is used next"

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
         "one triangle's winding number has magnitude <= 1/2: False either way"),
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
    ],
}
