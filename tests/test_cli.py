"""The CLI: thin commands, one error boundary, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from sdfprep.cli.main import main

from . import geometry_fixtures as fx


def test_demo_end_to_end(tmp_path, capsys):
    """The README's first command: synthetic ObMan tree -> build-obman -> stats --check."""
    rc = main(["-q", "demo", "--out", str(tmp_path / "d"), "--samples", "5", "--workers", "1"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "check: OK" in out and "rejected: double_sided_object" in out
    m = json.loads((tmp_path / "d" / "build" / "manifest.json").read_text())
    assert m["counts"]["total"] == 5 and m["counts"]["failed"] == 0
    assert (tmp_path / "d" / "data" / "obman" / "train" / "meta").is_dir()


def test_build_obman_cli_exit_code_on_failures(tmp_path, capsys):
    """A corrupt meta pickle: the build finishes the rest and exits 1 naming the failure."""
    from sdfprep.synthetic.obman import write_synthetic_obman

    syn = write_synthetic_obman(tmp_path / "data", n_samples=4, with_images=False,
                                models=("can", "remote"))
    metas = sorted((syn.obman_root / "train" / "meta").glob("*.pkl"))
    metas[1].write_bytes(metas[1].read_bytes()[:40])
    args = ["-q", "build-obman", "--obman-root", str(syn.obman_root), "--shapenet-root",
            str(syn.shapenet_root), "--mano-root", str(syn.mano_root), "--out",
            str(tmp_path / "out"), "--no-images", "--double-sided-views", "10",
            "--double-sided-resolution", "64"]
    rc = main(args)
    cap = capsys.readouterr()
    assert rc == 1
    assert "1 sample(s) failed" in cap.err and metas[1].stem in cap.err
    assert "kept 3" in cap.out
    # rerun: everything is reused, and the failure is still reported
    assert main(args) == 1
    assert "shards built 0, reused 1" in capsys.readouterr().out
    assert main(["stats", str(tmp_path / "out"), "--check"]) == 0


def test_inspect_mesh_json(tmp_path, capsys):
    v, f = fx.sphere(2)
    path = tmp_path / "s.obj"
    trimesh.Trimesh(v, f).export(path)
    assert main(["inspect-mesh", str(path), "--json", "--no-double-sided"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["stored"]["closed"] and report["sign_method"] == "ray_winding"
    assert report["faces"] == len(f) and report["twins"]["twin_sets"] == 0


def test_inspect_mesh_reports_twin_faces(tmp_path, capsys):
    """A sphere stored twice (ShapeNet's two-sided faces): volume 0 as stored, closed once
    reduced; the double-sided test keeps it."""
    v, f = fx.sphere(2)
    path = tmp_path / "doubled.obj"
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in np.vstack([v, v])]
    for a, b, c in f:
        lines.append(f"f {c + 1 + len(v)} {b + 1 + len(v)} {a + 1 + len(v)}")  # inward first
        lines.append(f"f {a + 1} {b + 1} {c + 1}")
    path.write_text("\n".join(lines) + "\n")
    assert main(["inspect-mesh", str(path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["stored"]["volume"] == pytest.approx(0.0, abs=1e-9)
    assert report["twins"]["opposite_sets"] == len(f) == report["twins"]["reoriented_faces"]
    assert report["single_sided"]["closed"] and report["single_sided"]["volume"] > 3.0
    assert report["sign_method"] == "ray_winding"
    assert report["double_sided"]["rejected"] is False
    assert main(["inspect-mesh", str(path), "--no-double-sided"]) == 0
    assert "opposite_sets" in capsys.readouterr().out


def test_corrupt_mesh_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "broken.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nf 1 2 7\n")
    rc = main(["inspect-mesh", str(path)])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.startswith("error: ") and "broken.obj" in err


def test_mano_convert_error_names_file(tmp_path, capsys):
    bad = tmp_path / "MANO_RIGHT.pkl"
    bad.write_bytes(b"\x80\x02}q\x00(")  # truncated pickle
    rc = main(["mano", "convert", str(bad), str(tmp_path / "out.npz")])
    err = capsys.readouterr().err
    assert rc != 0 and "MANO_RIGHT.pkl" in err


def test_version(capsys):
    assert main(["--version"]) == 0
    assert "sdfprep" in capsys.readouterr().out


def test_inspect_mesh_reads_obj_like_a_build(tmp_path, capsys):
    """A ShapeNet-like OBJ (twins on duplicated positions): inspect-mesh sees the builds' mesh."""
    from sdfprep.datasets.shapenet import parse_obj
    from sdfprep.synthetic.obman import write_shapenet_models

    models = write_shapenet_models(tmp_path, names=("mug",))
    m = models["mug"]
    path = tmp_path / m.class_id / m.model_id / "models" / "model_normalized.obj"
    v, f = parse_obj(str(path))
    assert main(["inspect-mesh", str(path), "--json", "--no-double-sided"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["vertices"] == len(v) and report["faces"] == len(f)
    assert report["twins"]["opposite_sets"] == m.twin_faces > 0
    assert report["single_sided"]["closed"] and report["sign_method"] == "ray_winding"


def test_build_of_a_published_id_list(tmp_path, capsys):
    """--ids: exactly the listed samples are built, a listed sample a filter would reject is
    built anyway and flagged, listed ids the split lacks are reported, stats shows agreement."""
    from sdfprep.synthetic.obman import _MODELS, write_synthetic_obman

    rejected_model = next(n for n, m in _MODELS.items() if m.expected_rejected)
    kept_model = next(n for n, m in _MODELS.items() if not m.expected_rejected)
    syn = write_synthetic_obman(tmp_path / "data", n_samples=4, with_images=False,
                                models=(kept_model, rejected_model))
    bad = next(s for s in syn.ids if syn.samples[s].model == rejected_model)
    good = next(s for s in syn.ids if syn.samples[s].model == kept_model)
    ids = tmp_path / "train.json"  # AlignSDF's experiments/splits form
    ids.write_text(json.dumps({"obman": {}, "train": [bad, good, "99999999"]}))
    out = tmp_path / "out"
    args = ["-q", "build-obman", "--obman-root", str(syn.obman_root), "--shapenet-root",
            str(syn.shapenet_root), "--mano-root", str(syn.mano_root), "--out", str(out),
            "--no-images", "--double-sided-views", "10", "--double-sided-resolution", "64",
            "--ids", str(ids)]
    assert main(args) == 0, capsys.readouterr()
    m = json.loads((out / "manifest.json").read_text())
    cols = m["samples"]
    assert sorted(cols["id"]) == sorted([bad, good])  # the list, not the split
    assert cols["status"] == ["kept", "kept"]
    flag = dict(zip(cols["id"], cols["flag"], strict=True))
    assert flag[bad].startswith("double_sided_object:") and flag[good] == ""
    assert m["id_list"]["form"] == "alignsdf_train" and m["id_list"]["missing"] == ["99999999"]
    capsys.readouterr()
    assert main(["stats", str(out)]) == 0
    text = capsys.readouterr().out
    assert "1 kept as sdfprep's filters would" in text
    assert "double_sided_object 1" in text and "not in the split: 1" in text
    # the same list in another form and order is the same build (the digest is of the set)
    other = tmp_path / "ids.txt"
    other.write_text(f"# gSDF-style text\n{good}\n{bad}\n99999999\n")
    assert main([*args[:-1], str(other)]) == 0
    assert "shards built 0, reused 1" in capsys.readouterr().out


def test_contact_rule_defaults_to_the_released_lists_rule():
    from click.testing import CliRunner
    from sdfprep.cli.main import cli

    text = CliRunner().invoke(cli, ["build-dexycb", "--help"]).output
    assert "[vertex|mesh]" in text and "[default: vertex]" in text.split("--contact-rule")[1][
        :600]
