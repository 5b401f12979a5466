"""One contact rule for the DexYCB dry run and the build (sdfprep.geometry.contact).

The dry run (``count_filters`` -> ``DexYCBReader.hand_object_distances``) and the build
(``process_sample`` -> ``contact_measures``) must keep the same samples for either rule and
any threshold, containment included: a hand entirely inside an object, surfaces apart, is in
contact by the mesh rule (mesh distance 0) in both, and not by the vertex rule in either.
The counts of a whole build against the dry run are in ``test_build_datasets.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep.datasets.dexycb import (
    CONTACT_RULES,
    DexYCBConfig,
    DexYCBReader,
    count_filters,
    evaluate_sample,
)
from sdfprep.geometry.contact import contact_distances, contact_measures, mesh_mesh_distance
from sdfprep.geometry.double_sided import DoubleSidedCache, DoubleSidedConfig
from sdfprep.geometry.sampling import SamplingConfig
from sdfprep.geometry.signed import MeshSDF
from sdfprep.pipeline.config import BuildConfig
from sdfprep.pipeline.sample import process_sample
from sdfprep.synthetic.dexycb import write_synthetic_dexycb
from sdfprep.synthetic.mano import synthetic_hand_mesh

from . import geometry_fixtures as fx

THRESHOLD = 0.005  # metres
FAST = DoubleSidedConfig(views=24, resolution=120)
#: Half the side of the box that replaces the grasped model (metres): the stand-in hand
#: (about 0.19 m long) lies well inside it.
BOX_HALF = 0.3


def build_config(rule: str, threshold: float) -> BuildConfig:
    """A build's config with the contact filter, sampling only a few points."""
    return BuildConfig(contact_threshold=threshold, contact_rule=rule, double_sided=FAST,
                       sampling=SamplingConfig(surface_points=100, uniform_points=100),
                       min_inside_fraction=0.0)


def build_in_contact(outcome) -> bool:
    """Whether the build's contact filter passed a sample (any later outcome counts)."""
    return not (outcome.status == "rejected" and outcome.reason.startswith("no_contact"))


def write_obj(path, vertices, faces):
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def boxed(tmp_path_factory):
    """A small synthetic DexYCB tree whose first valid right-hand sample's grasped model is
    replaced by a closed box (model frame) with the sample's hand deep inside it.

    Returns (reader, sample id of that sample).
    """
    root = tmp_path_factory.mktemp("dexycb_boxed")
    tree = write_synthetic_dexycb(root, frames_per_sequence=1, seed=0, subjects=1,
                                  sequences=10, left_fraction=0.0)
    config = DexYCBConfig(tree.root, tree.mano_root, "s0", "train", ("right",), strict=False)
    probe = DexYCBReader(config)
    sid = next(s for s in probe.sample_ids() if probe.prefilter(s) is None)
    sample = probe.load(sid, with_image=False)
    T = sample.object_transform
    centre_model = T[:3, :3].T @ (sample.hand_vertices.mean(axis=0) - T[:3, 3])
    v, f = fx.box((2 * BOX_HALF,) * 3, centre=centre_model)
    name = probe.ref(sid).grasp_ycb_name
    write_obj(tree.root / "models" / name / "textured_simple.obj", v, f)
    return DexYCBReader(config), sid  # a fresh reader: models are cached per reader


def test_hand_inside_object_is_contact_in_dry_run_and_build(boxed):
    reader, sid = boxed
    sample = reader.load(sid, with_image=False)
    fcl_only, crossing = mesh_mesh_distance(sample.hand_vertices, sample.hand_faces,
                                            sample.object_vertices, sample.object_faces)
    assert not crossing and fcl_only > 0.05  # the surfaces are far apart: containment decides

    d = reader.hand_object_distances(sid)  # the dry run's measurement
    assert d.hand_in_object and not d.object_in_hand and not d.surfaces_intersect
    assert d.intersecting and d.mesh_distance == 0.0 and d.vertex_distance > 0.05

    cache = DoubleSidedCache(config=FAST)
    for rule, expected in (("mesh", True), ("vertex", False)):
        dry = evaluate_sample(reader, sid, rule, THRESHOLD)
        counts = count_filters(reader, contact_rule=rule, threshold=THRESHOLD, sample_ids=[sid])
        out = process_sample(sample, build_config(rule, THRESHOLD), cache)
        assert (dry.status == "kept") is expected, (rule, dry)
        assert dry.status == ("kept" if expected else "no_contact")
        assert counts.after_contact == int(expected) and counts.kept_ids == [sid] * expected
        assert build_in_contact(out) is expected, (rule, out.reason)
        assert out.status == ("kept" if expected else "rejected"), out.reason
        # the build measured exactly what the dry run measured
        assert out.measures["contact"][:3] == [d.mesh_distance, d.vertex_distance, 1.0]
        assert out.measures["contact"][3] > 0.05  # deepest hand vertex, from the signed distance
        assert counts.kept_ids_under("mesh") == [sid]
        assert counts.kept_ids_under("vertex") == []


def test_dry_run_decides_like_the_build_on_every_sample(boxed):
    """Each rule and threshold 0 or 5 mm, one camera of each sequence of the boxed tree
    (the hand inside the box, and the synthetic contact / mesh-only / far frames)."""
    reader, _ = boxed
    first = {}
    for sid in reader.sample_ids():
        ref = reader.ref(sid)
        if reader.prefilter(sid) is None:
            first.setdefault(ref.sequence, sid)
    assert len(first) >= 4
    cache = DoubleSidedCache(config=FAST)
    seen = set()
    for sid in first.values():
        sample = reader.load(sid, with_image=False)
        d = reader.hand_object_distances(sid)
        seen.add("inside" if d.hand_in_object else "crossing" if d.surfaces_intersect
                 else "apart")
        for rule in CONTACT_RULES:
            for threshold in (0.0, THRESHOLD):
                dry = evaluate_sample(reader, sid, rule, threshold)
                out = process_sample(sample, build_config(rule, threshold), cache)
                assert (dry.status == "kept") is build_in_contact(out), (sid, rule, threshold)
                assert out.measures["contact"][:2] == [dry.mesh_distance, dry.vertex_distance]
    assert {"inside", "apart"} <= seen


def deepest_inside_point(vertices, faces):
    """The grid point deepest inside a closed mesh and its depth (metres)."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    axes = [np.linspace(a, b, 24) for a, b in zip(lo, hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    sd = MeshSDF(vertices, faces).query(grid).distance
    k = int(np.argmin(sd))
    return grid[k], float(-sd[k])


@pytest.mark.parametrize("case", ["hand_in_box", "cube_in_hand", "cube_apart"])
def test_contact_distances_is_the_builds_measurement(case):
    """The MANO stand-in inside a box, a small cube inside the stand-in, and a cube beside
    it: the shared measurement (what the dry run calls) equals ``contact_measures``'s."""
    hv, hf = synthetic_hand_mesh("right")
    if case == "hand_in_box":
        ov, of = fx.box((0.5, 0.5, 0.5), centre=hv.mean(axis=0))
    else:
        p, depth = deepest_inside_point(hv, hf)
        assert depth > 0.004
        if case == "cube_in_hand":
            ov, of = fx.box((depth,) * 3, centre=p)  # half-diagonal 0.87 depth: inside
        else:
            ov, of = fx.box((depth,) * 3, centre=hv.max(axis=0) + 0.02)
    d = contact_distances(hv, hf, ov, of)
    r = contact_measures(hv, hf, ov, of)
    assert (r.mesh_distance, r.vertex_distance, r.surfaces_intersect, r.hand_in_object,
            r.object_in_hand) == (d.mesh_distance, d.vertex_distance, d.surfaces_intersect,
                                  d.hand_in_object, d.object_in_hand)
    assert not d.surfaces_intersect
    assert d.hand_in_object is (case == "hand_in_box")
    assert d.object_in_hand is (case == "cube_in_hand")
    fcl_only, _ = mesh_mesh_distance(hv, hf, ov, of)
    assert fcl_only > 0
    if case == "cube_apart":
        assert d.mesh_distance == fcl_only and not d.in_contact("mesh", 0.0)
        assert r.penetration_depth == r.object_penetration_depth == 0.0
    else:
        assert d.mesh_distance == 0.0 and d.in_contact("mesh", 0.0)
        assert not d.in_contact("vertex", 0.0)
        depth = r.penetration_depth if case == "hand_in_box" else r.object_penetration_depth
        assert depth > 0
