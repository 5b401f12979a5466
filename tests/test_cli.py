"""The CLI: thin commands, one error boundary, exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from cli.main import main

from . import geometry_fixtures as fx


def test_demo_end_to_end(tmp_path, capsys):
    h5py = pytest.importorskip("h5py")
    rc = main(["-q", "demo", "--out", str(tmp_path / "d"), "--seed", "1"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "40,000 signed points" in out
    summary = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert summary["points"] == 40_000
    assert summary["sign_method"] == {"hand": "ray_winding", "object": "ray_winding"}
    assert not summary["double_sided"]["rejected"]
    with h5py.File(tmp_path / "d" / "demo.h5") as f:
        assert f.attrs["units"] == "metres"
        assert f.attrs["sign_convention"] == "negative_inside"
        assert f["points"].shape == (40_000, 3)
        sdf = f["sdf_hand"][:]
        assert (sdf < 0).any() and (sdf > 0).any()


def test_inspect_mesh_json(tmp_path, capsys):
    v, f = fx.sphere(2)
    path = tmp_path / "s.obj"
    trimesh.Trimesh(v, f).export(path)
    assert main(["inspect-mesh", str(path), "--json", "--no-double-sided"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["closed"] and report["sign_method"] == "ray_winding"
    assert report["faces"] == len(f)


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
