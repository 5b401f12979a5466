"""Pictures (issue 16): sample cards, the mesh picture, the statistics plot, headless.

Each picture is rendered from a small build (or mesh) and checked by its pixels: every panel
(its axes' box, which :class:`sdfprep.pictures.Picture` reports) must hold enough
non-background pixels inside its frame, so a panel that draws nothing fails; and by the data
counts the picture reports, compared with what the build stores, read here with h5py.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from sdfprep.cli.main import main

from sdfprep.errors import DatasetError

from . import geometry_fixtures as fx

pytest.importorskip("matplotlib", reason="pictures need matplotlib (the plot extra)")

#: Synthetic ObMan models of the build: kept (closed), rejected (open bowl), kept (box).
MODELS = ("can", "bowl", "remote")


@pytest.fixture(scope="module")
def picture_build(tmp_path_factory):
    """A 3-sample synthetic ObMan build with images: 2 kept, the bowl rejected."""
    from sdfprep.datasets.obman import ObManReader
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build
    from sdfprep.synthetic.obman import write_synthetic_obman

    root = tmp_path_factory.mktemp("pictures")
    tree = write_synthetic_obman(root / "data", n_samples=3, models=MODELS)
    out = root / "out"
    report = run_build(ObManReader(tree.config()),
                       BuildConfig(shard_size=4,
                                   double_sided=DoubleSidedConfig(views=20, resolution=80)),
                       out)
    assert report.kept == 2 and report.rejected == {"double_sided_object": 1}
    return out


def _ids(build: Path, status: str) -> list[str]:
    m = json.loads((build / "manifest.json").read_text())["samples"]
    return [i for i, st in zip(m["id"], m["status"], strict=True) if st == status]


def _pixels(picture) -> np.ndarray:
    from PIL import Image

    with Image.open(picture.path) as im:
        return np.asarray(im.convert("RGB"), np.int16)


def _filled(img: np.ndarray, box, margin: int = 4) -> float:
    """Fraction of non-white pixels strictly inside a panel's frame (spines, ticks, labels
    and titles excluded): an axes that draws nothing scores 0."""
    left, top, right, bottom = box
    inner = img[top + margin:bottom - margin, left + margin:right - margin]
    assert inner.size, box
    return float((inner.min(axis=2) < 235).mean())


def _check_panels(picture, minimum: dict) -> None:
    img = _pixels(picture)
    assert img.shape[:2] == (picture.height, picture.width)
    assert set(minimum) <= set(picture.panels), picture.panels
    for name, fraction in minimum.items():
        got = _filled(img, picture.panels[name])
        assert got >= fraction, f"panel {name}: {got:.4f} of its pixels drawn (< {fraction})"


def _view_pixels(picture, margin: int = 4) -> np.ndarray:
    """(n, 3) RGB of the pixels inside the frames of the mesh picture's five views (not the
    legend, which shows every highlight colour)."""
    img = _pixels(picture)
    parts = []
    for i in range(5):
        left, top, right, bottom = picture.panels[f"view{i}"]
        parts.append(img[top + margin:bottom - margin, left + margin:right - margin]
                     .reshape(-1, 3))
    return np.vstack(parts)


def _stored(build: Path, sample_id: str):
    """The sample's per-sample fields, points and meta_json, read with h5py alone."""
    m = json.loads((build / "manifest.json").read_text())
    i = m["samples"]["id"].index(sample_id)
    shard = build / m["shards"][0]["file"]
    row = m["samples"]["row"][i]
    with h5py.File(shard, "r") as f:
        q = f.attrs["point_quantum"]
        blocks = f["block_rows"][row]
        pts = np.vstack([f["points"][s:e] * q for s, e in blocks])
        fields = {k: f["samples"][k][row] for k in f["samples"]}
        o = f["meta_json_offsets"]
        meta = json.loads(f["meta_json"][o[row]:o[row + 1]].tobytes())
    return fields, pts, meta


def test_sample_card_panels_hold_the_stored_sample(picture_build, tmp_path):
    """Every panel of a kept sample's card is drawn, from the stored data: all 21 joints
    and the centroid inside the image, every stored inside point in each view, slices
    covering their panel, and the text quoting the build's scale factor."""
    from sdfprep.pictures import sample_card

    sid = _ids(picture_build, "kept")[0]
    pic = sample_card(picture_build, sid, tmp_path / "card.png")
    assert (pic.width, pic.height) == (1600, 1500)
    _check_panels(pic, {"image": 0.9, "front": 0.05, "top": 0.05, "side": 0.05,
                        "slice_hand": 0.8, "slice_object": 0.8, "slab": 0.02, "text": 0.01})
    fields, pts, _ = _stored(picture_build, sid)
    inside = int(((pts[:, 3] < 0) | (pts[:, 4] < 0)).sum())
    assert inside > 1000
    assert pic.data["front"] == pic.data["top"] == pic.data["side"] == inside
    assert pic.data["image"] == 22  # 21 joints + the object centroid, all in the frame
    assert pic.data["slice_hand"] > 0.5 * 160 ** 2 and pic.data["slice_object"] > 0.5 * 160 ** 2
    sf = json.loads((picture_build / "scale_factors.json").read_text())["scale_factor"]
    text = pic.texts["text"]
    assert f"build scale factor {sf:.4f}" in text
    assert "object double-sided test: wrong observations 0.0000" in text
    assert "sign methods: hand ray_winding" in text
    assert f"{fields['object_model_id'].decode()}" in text


def test_projected_joints_land_on_the_dataset_2d_annotation(picture_build):
    """The image panel's projection (stored joints_cam with the stored intrinsics of the
    embedded image) agrees with the dataset's own 2D joints (ObMan coords_2d, in meta_json)
    to a tenth of a pixel."""
    from sdfprep.pictures import project_points

    sid = _ids(picture_build, "kept")[0]
    fields, _, meta = _stored(picture_build, sid)
    uv = project_points(fields["joints_cam"], fields["camera_intrinsics"])
    assert np.abs(uv - np.asarray(meta["coords_2d"])).max() < 0.1
    assert np.isnan(project_points([[0.0, 0.0, -1.0]], fields["camera_intrinsics"])).all()


def test_wrist_slice_interpolates_the_stored_points():
    """The slice is an interpolation of stored points near z = 0: a planar SDF comes back
    exactly, points far from the plane are not used, and an empty slab is an error."""
    from sdfprep.pictures import wrist_slice

    g = fx.rng(3)
    xyz = g.uniform(-0.05, 0.05, (20_000, 3))
    sdf = 0.3 * xyz[:, 0] - 0.2 * xyz[:, 1] + 0.004
    far = xyz[:, 2] > 0.02
    sdf[far] = 1.0  # off the plane: must not leak into the slice
    pts = np.c_[xyz, sdf, sdf]
    sl = wrist_slice(pts, 3, extent=(-0.03, 0.03, -0.03, 0.03), grid=40)
    assert sl.half_width <= 0.004 and len(sl.points) >= 1500
    xx, yy = np.meshgrid(sl.x, sl.y)
    assert np.nanmax(np.abs(sl.values - (0.3 * xx - 0.2 * yy + 0.004))) < 1e-9
    assert np.isfinite(sl.values).mean() > 0.95
    with pytest.raises(DatasetError, match="wrist plane"):
        wrist_slice(pts[np.abs(pts[:, 2]) > 0.02], 4)


def test_rejected_card_from_the_inputs(picture_build, tmp_path):
    """A rejected sample is drawn from the input tree named in build.json: its image, its
    mesh vertices in three views, and the manifest's reason."""
    from sdfprep.pictures import rejected_card

    sid = _ids(picture_build, "rejected")[0]
    pic = rejected_card(picture_build, sid, tmp_path / "rejected.png")
    _check_panels(pic, {"image": 0.9, "front": 0.005, "top": 0.005, "side": 0.005,
                        "text": 0.005})
    assert pic.data["front"] == pic.data["top"] == pic.data["side"] > 778  # MANO's 778 + object
    m = json.loads((picture_build / "manifest.json").read_text())["samples"]
    reason = m["reason"][m["id"].index(sid)]
    assert reason.startswith("double_sided_object: ")
    assert reason[:60] in pic.texts["text"].replace("\n  ", " ")


def test_show_cli_all_kept_and_rejected(picture_build, tmp_path, capsys):
    """``sdfprep show``: one card, --all --limit, --all --rejected, and a usage error."""
    kept = _ids(picture_build, "kept")
    rejected = _ids(picture_build, "rejected")
    assert main(["show", str(picture_build), "--all", "--limit", "1", "--out",
                 str(tmp_path / "kept")]) == 0
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == [f"{kept[0]}.png"]
    assert main(["show", str(picture_build), "--all", "--rejected", "--out",
                 str(tmp_path / "rej")]) == 0
    assert sorted(p.name for p in (tmp_path / "rej").iterdir()) == [
        f"{rejected[0]}_rejected.png"]
    assert main(["show", str(picture_build), rejected[0], "--out",
                 str(tmp_path / "one.png")]) == 0  # a single id: drawn as what it is
    assert (tmp_path / "one.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert "wrote 1 card(s) of kept samples" in out and "wrote 1 card(s) of rejected" in out
    assert main(["show", str(picture_build), "--out", str(tmp_path / "x.png")]) == 2


def test_rejected_cards_name_the_missing_input(picture_build, tmp_path, capsys):
    """Inputs not reachable: a clear error naming the recorded path that is missing."""
    copy = tmp_path / "build"
    shutil.copytree(picture_build, copy)
    d = json.loads((copy / "build.json").read_text())
    d["reader"]["shapenet_root"] = str(tmp_path / "moved" / "ShapeNetCore.v2")
    (copy / "build.json").write_text(json.dumps(d))
    rc = main(["show", str(copy), "--all", "--rejected", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "shapenet_root" in err and str(tmp_path / "moved" / "ShapeNetCore.v2") in err
    del d["reader"]["obman_root"]
    (copy / "build.json").write_text(json.dumps(d))
    from sdfprep.pictures import reader_from_build

    with pytest.raises(DatasetError, match="does not record the input paths.*obman_root"):
        reader_from_build(copy)


def _fin_mesh():
    """A box (centred at the origin) with a fin on one edge (1 non-manifold edge, 2 open
    edges) and one face stored twice with both windings (a two-sided twin set)."""
    v, f = fx.box()
    a, b, _ = f[0]
    apex = 2.5 * (v[a] + v[b]) / 2  # out of the box, away from the edge's middle
    v = np.vstack([v, apex])
    top = int(np.argmax(v[f].mean(axis=1)[:, 2]))  # a face of the +z side: in view0
    f = np.vstack([f, [[a, b, len(v) - 1]], f[[top]][:, ::-1]])
    return v, f


def test_mesh_picture_highlights_each_defect(tmp_path):
    """inspect-mesh's picture: counts equal mesh_report's, and each kind of defect is
    visible in its colour (orange bad triangles and red open edges on the double-sided
    knife; pink non-manifold edges and blue twins on the fin box)."""
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.geometry.report import mesh_report
    from sdfprep.io_mesh import load_mesh_file
    from sdfprep.pictures import mesh_picture
    from sdfprep.synthetic.obman import shapenet_obj_text

    cfg = DoubleSidedConfig(views=20, resolution=80)
    path = tmp_path / "knife.obj"
    path.write_text(shapenet_obj_text("knife"))
    v, f = load_mesh_file(path)
    pic = mesh_picture(v, f, tmp_path / "knife.png", config=cfg, name="knife")
    _check_panels(pic, {f"view{i}": 0.002 for i in range(5)} | {"text": 0.005})
    r, g, b = _view_pixels(pic).T
    orange = (r > 200) & (g > 100) & (g < 175) & (b < 100)
    red = (r > 170) & (g < 80) & (b < 80)
    assert orange.sum() > 2000 and red.sum() > 200
    text = pic.texts["text"]
    assert "double-sided test: REJECTED" in text and "twin triangles (blue surface): 1440" in text
    report = mesh_report(v, f, double_sided=False)
    assert f"open edges (red): {report['single_sided']['boundary_edges']}" in text

    v, f = _fin_mesh()
    pic = mesh_picture(v, f, tmp_path / "fin.png", double_sided=False, name="fin")
    report = mesh_report(v, f, double_sided=False)
    assert report["single_sided"]["nonmanifold_edges"] == 1
    assert "non-manifold edges (pink): 1" in pic.texts["text"]
    assert "twin triangles (blue surface): 2 in 1 sets (1 two-sided)" in pic.texts["text"]
    r, g, b = _view_pixels(pic).T
    pink = (r > 200) & (g > 100) & (g < 160) & (b > 170)
    blue = (b > r + 60) & (b > g + 20)
    assert pink.sum() > 50 and blue.sum() > 200


def test_inspect_mesh_plot_cli(tmp_path, capsys):
    """``inspect-mesh FILE --plot out.png --json``: stdout stays JSON, the PNG is written."""
    import trimesh

    v, f = fx.box()
    path = tmp_path / "box.obj"
    trimesh.Trimesh(v, f, process=False).export(path)
    assert main(["inspect-mesh", str(path), "--json", "--no-double-sided", "--plot",
                 str(tmp_path / "box.png")]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["faces"] == 12
    assert "wrote" in cap.err and (tmp_path / "box.png").read_bytes()[:4] == b"\x89PNG"


def test_inspect_mesh_plot_runs_the_double_sided_test_once(tmp_path, capsys, monkeypatch):
    """``inspect-mesh --plot --json``: the report's double-sided verdict is the one drawn,
    computed once, and equals the report without ``--plot``."""
    import trimesh

    from sdfprep.geometry import double_sided as ds

    v, f = fx.box()
    path = tmp_path / "box.obj"
    trimesh.Trimesh(v, f, process=False).export(path)
    assert main(["inspect-mesh", str(path), "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    calls = []
    real = ds.double_sided_triangles
    monkeypatch.setattr(ds, "double_sided_triangles",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    assert main(["inspect-mesh", str(path), "--json", "--plot", str(tmp_path / "b.png")]) == 0
    plotted = json.loads(capsys.readouterr().out)
    assert len(calls) == 1
    assert plotted == plain and "double_sided" in plotted


def test_stats_plot_panels(picture_build, tmp_path):
    """stats --plot: six panels with data; the funnel, the categories (the rejected bowl
    counted in its category, from the manifest), 1/r and build time come from the build."""
    from sdfprep.stats import compute_stats, plot_stats

    s = compute_stats(picture_build)
    cats = s["categories"]
    assert cats["source"] == "manifest"
    assert cats["by_category"]["02880940 bowl"] == {"kept": 0, "rejected": 1, "failed": 0}
    assert cats["by_category"]["02946921 can"]["kept"] == 1
    assert sum(cats["not_recorded"].values()) == 0
    assert s["scale_histogram"]["samples"] == 2
    edges = s["scale_histogram"]["bin_edges"]
    assert edges[0] == pytest.approx(s["scale"]["scale_factor"])  # 1/r starts at the factor
    assert sum(sum(c) for c in s["seconds_histogram"]["counts"].values()) == 3
    pic = plot_stats(s, tmp_path / "stats.png")
    assert (pic.width, pic.height) == (1800, 900)
    _check_panels(pic, {"sdf": 0.01, "outcomes": 0.1, "funnel": 0.1, "categories": 0.1,
                        "scale": 0.01, "seconds": 0.002})
    assert pic.data["funnel"] == len(s["filter_chain"]) == 2
    assert pic.data["categories"] == 3


def test_categories_of_a_manifest_without_model_ids(picture_build, tmp_path):
    """A manifest written before the object_model_id column: kept samples' categories come
    from the shards, the rejected bowl is 'not recorded' (not guessed)."""
    from sdfprep.stats import compute_stats

    copy = tmp_path / "old"
    shutil.copytree(picture_build, copy)
    m = json.loads((copy / "manifest.json").read_text())
    del m["samples"]["object_model_id"]
    (copy / "manifest.json").write_text(json.dumps(m))
    cats = compute_stats(copy)["categories"]
    assert cats["source"] == "shards, kept samples only"
    assert "02880940 bowl" not in cats["by_category"]
    assert cats["by_category"]["04074963 remote"] == {"kept": 1, "rejected": 0, "failed": 0}
    assert cats["not_recorded"] == {"kept": 0, "rejected": 1, "failed": 0}


def test_demo_writes_a_card_and_the_stats_plot(tmp_path, capsys):
    """``sdfprep demo`` ends with one sample card and the statistics plot, and says where."""
    assert main(["-q", "demo", "--out", str(tmp_path / "d"), "--samples", "3",
                 "--workers", "1"]) == 0
    out = capsys.readouterr().out
    for name, label in (("card.png", "sample card:"), ("stats.png", "statistics plot:")):
        path = tmp_path / "d" / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"{label}" in out and str(path) in out


def test_pictures_are_lazy_and_headless(tmp_path):
    """``import sdfprep`` (and sdfprep.pictures) imports no matplotlib; drawing imports no
    pyplot and leaves the process's backend alone."""
    code = f"""
import sys
import sdfprep, sdfprep.pictures, sdfprep.stats
assert "matplotlib" not in sys.modules, "matplotlib imported by import sdfprep"
import matplotlib
before = dict.__getitem__(matplotlib.rcParams, "backend")  # raw: reading it resolves nothing
from sdfprep.pictures import mesh_picture
v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
f = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
p = mesh_picture(v, f, {str(tmp_path / "t.png")!r}, double_sided=False)
assert p.path.exists() and p.data["view0"] == 4
assert "matplotlib.pyplot" not in sys.modules
assert dict.__getitem__(matplotlib.rcParams, "backend") == before
"""
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_card_without_a_decodable_image(small_build, tmp_path):
    """The toy build's image bytes are not an image: the card still draws the projected
    joints and centroid on the frame the intrinsics imply, and says why."""
    from sdfprep.pictures import sample_card

    sid = _ids(small_build, "kept")[0]
    pic = sample_card(small_build, sid, tmp_path / "card.png")
    assert pic.data["image"] == 22 and pic.data["front"] > 1000
    _check_panels(pic, {"image": 0.008, "front": 0.05, "slice_hand": 0.5})  # joints, bones


def test_rejected_card_of_a_dexycb_build(tmp_path):
    """A DexYCB build's reader is recreated from build.json too: a left hand rejected by
    the side prefilter (no category recorded: rejected before loading) is drawn from the
    tree, its image, vertices and reason."""
    from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader
    from sdfprep.pictures import rejected_card
    from sdfprep.pipeline.config import BuildConfig
    from sdfprep.pipeline.run import run_build
    from sdfprep.synthetic.dexycb import write_synthetic_dexycb

    tree = write_synthetic_dexycb(tmp_path / "data", frames_per_sequence=1, subjects=1,
                                  sequences=5, left_fraction=1.0)
    reader = DexYCBReader(DexYCBConfig(tree.root, tree.mano_root, "s0", "train", ("right",),
                                       strict=False))
    run_build(reader, BuildConfig(shard_size=4), tmp_path / "out", limit=2)
    sid = _ids(tmp_path / "out", "rejected")[0]
    pic = rejected_card(tmp_path / "out", sid, tmp_path / "card.png")
    _check_panels(pic, {"image": 0.9, "front": 0.005, "top": 0.005, "side": 0.005})
    assert pic.data["front"] > 778 and "reason: side: left hand" in pic.texts["text"]
