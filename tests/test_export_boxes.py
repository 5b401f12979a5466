"""Object boxes from the mesh, builds without them, and split names gSDF's config accepts.

The boxes are checked against boxes computed here from the synthetic models' OBJ files as
gSDF's ``preprocess/cocoify_obman.py::get_obj_corners`` and ``cocoify_dexycb.py`` compute
them (numpy and scipy only; :func:`tests.test_export_gsdf.rest_box`): centres and corners
within 0.01 mm, DexYCB's crop box within 0.01 px.
"""

from __future__ import annotations

import ast
import json
import pickle
import shutil

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")
pytest.importorskip("lmdb", reason="the gsdf export writes LMDBs (pip install lmdb)")

from sdfprep.datasets.dexycb import DexYCBReader  # noqa: E402
from sdfprep.datasets.obman import ObManReader  # noqa: E402
from sdfprep.errors import ConfigError, DatasetError  # noqa: E402
from sdfprep.export import export  # noqa: E402
from sdfprep.export_gsdf import default_split_tag, yacs_reads_as_text  # noqa: E402
from sdfprep.pipeline.run import run_build  # noqa: E402

from .dexycb_fixtures import small_reader  # noqa: E402
from .test_export_gsdf import (  # noqa: E402
    CHEAP,
    expected_dexycb_bbox,
    expected_object,
    gsdf_load,
    raw_samples,
    rest_box,
)

MM = 1e-3
#: The issue's bounds: boxes and centres 0.01 mm, the crop box 0.01 px.
BOX_TOL_M = 0.01 * MM
BBOX_TOL_PX = 0.01


@pytest.fixture(scope="module")
def builds(obman_tree, dexycb_small, tmp_path_factory):
    """Two ObMan samples and two grasping DexYCB samples, built once."""
    tree = dexycb_small

    class Two(ObManReader):
        def sample_ids(self):
            return super().sample_ids()[:2]

    class Grasped(DexYCBReader):
        def sample_ids(self):
            ids = [sid for sid in super().sample_ids()
                   if self.ref(sid).mano_side == "right"
                   and tree.kind(*(getattr(self.ref(sid), a) for a in
                                   ("subject", "sequence", "serial", "frame"))) == "contact"]
            return ids[:2]

    tmp = tmp_path_factory.mktemp("boxes")
    run_build(Two(obman_tree.config()), CHEAP, tmp / "obman")
    run_build(Grasped(small_reader(tree).config), CHEAP, tmp / "dexycb")
    return {"obman": (tmp / "obman", obman_tree.shapenet_root),
            "dexycb": (tmp / "dexycb", tree.root)}


def _annotations(to, dataset, result):
    stage = result["stage"]
    split = result["gsdf_split"]
    return {f"{s['aid']:08d}": s for s in gsdf_load(to, dataset, f"{stage.split('_')[0]}_{split}")}


def test_the_build_stores_the_box_of_every_object_vertex(builds):
    for dataset, (build, models) in builds.items():
        raw = raw_samples(build)
        assert raw
        for r in raw.values():
            lo, hi, _, _ = rest_box(r, models)
            np.testing.assert_allclose(r["fields"]["object_rest_box"], [lo, hi], rtol=0,
                                       atol=1e-9, err_msg=dataset)


@pytest.mark.parametrize("dataset", ["obman", "dexycb"])
def test_gsdf_boxes_are_cocoifys_from_the_mesh(builds, dataset, tmp_path):
    build, models = builds[dataset]
    raw = raw_samples(build)
    variants = [("crop", {})]
    if dataset == "dexycb":
        variants.append(("original", {"dexycb_root": models}))
    for name, kw in variants:
        result = export(build, tmp_path / name, format="gsdf", **kw)
        anns = _annotations(tmp_path / name, dataset, result)
        assert sorted(anns) == sorted(raw)
        for sid, s in anns.items():
            exp = expected_object(raw[sid], dataset, models)
            for field in ("obj_center_3d", "obj_corners_3d", "obj_rest_corners_3d",
                          "obj_transform"):
                np.testing.assert_allclose(s[field], exp[field], rtol=0, atol=BOX_TOL_M,
                                           err_msg=f"{dataset} {name} {field}")
            if dataset == "dexycb":
                np.testing.assert_allclose(
                    s["bbox"], expected_dexycb_bbox(raw[sid], exp["obj_corners_3d"],
                                                    crop=name == "crop"),
                    rtol=0, atol=BBOX_TOL_PX)


@pytest.mark.parametrize("dataset", ["obman", "dexycb"])
def test_alignsdf_meta_boxes_are_the_mesh_box(builds, dataset, tmp_path):
    """``meta/<id>.pkl``: the centre and 8 corners of the mesh's rest box (x slowest),
    posed, in the frame AlignSDF's loader expects (ObMan: Blender's, cam_extr undone)."""
    build, models = builds[dataset]
    export(build, tmp_path / "a", format="alignsdf", images=False)
    E = np.diag([1.0, -1.0, -1.0]) if dataset == "obman" else np.eye(3)
    for sid, r in raw_samples(build).items():
        lo, hi, R, t = rest_box(r, models)
        rest = np.array([(lo + hi) / 2] + [[x, y, z] for x in (lo[0], hi[0])
                                           for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        with open(tmp_path / "a" / "meta" / f"{sid}.pkl", "rb") as fh:
            meta = pickle.load(fh)
        np.testing.assert_allclose(meta["obj_rest_corners_3d"], rest, rtol=0, atol=BOX_TOL_M)
        np.testing.assert_allclose(meta["obj_corners_3d"], (rest @ R.T + t) @ E.T, rtol=0,
                                   atol=BOX_TOL_M)


def _without_boxes(build, to):
    """A copy of ``build`` as sdfprep wrote it before the boxes were stored."""
    shutil.copytree(build, to)
    for shard in sorted((to / "shards").glob("shard-*.h5")):
        with h5py.File(shard, "r+") as f:
            del f["samples/object_rest_box"]
    return to


@pytest.mark.parametrize("dataset", ["obman", "dexycb"])
def test_a_build_without_boxes_is_refused_unless_the_models_are_given(builds, dataset,
                                                                       tmp_path):
    build, models = builds[dataset]
    old = _without_boxes(build, tmp_path / "old")
    root = {"obman": "shapenet_root", "dexycb": "dexycb_root"}[dataset]
    for fmt in ("gsdf", "alignsdf", "gsdf-lmdb"):
        with pytest.raises(DatasetError, match="rebuild it .*--shapenet-root .*--dexycb-root"):
            export(old, tmp_path / fmt, format=fmt)
        assert not (tmp_path / fmt).exists()  # refused before anything was written
    new = export(build, tmp_path / "new", format="gsdf")
    again = export(old, tmp_path / "again", format="gsdf", **{root: models})
    a = _annotations(tmp_path / "new", dataset, new)
    b = _annotations(tmp_path / "again", dataset, again)
    for sid in a:
        for field in ("obj_center_3d", "obj_corners_3d", "obj_rest_corners_3d"):
            np.testing.assert_allclose(b[sid][field], a[sid][field], rtol=0, atol=1e-9)
    export(old, tmp_path / "align", format="alignsdf", images=False, **{root: models})


def test_the_cli_reads_the_models_of_a_build_without_boxes(builds, tmp_path, capsys):
    from sdfprep.cli.main import main

    build, models = builds["obman"]
    old = _without_boxes(build, tmp_path / "old")
    assert main(["export", str(old), "--to", str(tmp_path / "a")]) != 0
    err = capsys.readouterr().err
    assert "rebuild it" in err and "shard-00000.h5" in err and "Traceback" not in err
    assert main(["export", str(old), "--to", str(tmp_path / "b"), "--shapenet-root",
                 str(models), "--no-images"]) == 0


# ----------------------------------------------------------------------------- split names
def test_split_names_are_never_all_digits_and_stay_text_for_yacs():
    for n in (1, 4, 20, 999, 1000, 87190):
        tag = default_split_tag(n, None, False)
        assert not tag.isdigit() and yacs_reads_as_text(tag)
        assert not isinstance(_literal(tag), (int, float))
    for tag in ("20", "19", "1e3", "0x1f", "1.5", "yes", "null", "true", "off"):
        assert not yacs_reads_as_text(tag), tag
    for tag in ("87k", "6k", "s0", "sdfprep20", "nan"):
        assert yacs_reads_as_text(tag), tag


def _literal(text):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


@pytest.mark.parametrize("form", ["gsdf_split", "alignsdf_train", "alignsdf_filenames"])
def test_a_whole_published_list_gets_its_published_name(form):
    for n, name in ((87190, "87k"), (6285, "6k"), (29656, "29k"), (5928, "5k"),
                    (148416, "148k"), (138659, "138k"), (30000, "30k")):
        listed = {"form": form, "count": n, "in_split": n}
        assert default_split_tag(n, listed, False) == name
        assert default_split_tag(n, listed, True).startswith("sdfprep")  # a --limit cut
        assert default_split_tag(n - 1, listed, False) == f"sdfprep{n - 1}"  # one failed
    assert default_split_tag(6285, {"form": "text", "in_split": 6285}, False) == "sdfprep6285"


def test_the_export_names_a_published_build_and_refuses_numeric_tags(builds, tmp_path):
    build, _ = builds["obman"]
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    m = json.loads((copy / "manifest.json").read_text())
    n = m["counts"]["kept"]
    m["id_list"] = {"path": "splits/train_87k.json", "form": "gsdf_split", "count": n,
                    "in_split": n}
    (copy / "manifest.json").write_text(json.dumps(m))
    r = export(copy, tmp_path / "a", format="gsdf", images=False)
    assert r["gsdf_split"] == f"sdfprep{n}"  # fewer than 1000: no published name fits
    for bad in ("20", "1e3", "yes"):
        with pytest.raises(ConfigError, match="yacs"):
            export(copy, tmp_path / bad, format="gsdf", split_tag=bad)
    r = export(copy, tmp_path / "b", format="gsdf", images=False, split_tag="87k")
    assert r["gsdf_split"] == "87k" and (tmp_path / "b" / "splits" / "train_87k.json").is_file()
