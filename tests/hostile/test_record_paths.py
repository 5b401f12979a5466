"""Strings from records that become paths (issue 22, class 2): the manifest's dataset and split
names in export file names, manifest ids as card names, ``build.json`` names the dataset
reader joins into its input paths. Each passes :func:`sdfprep._files.plain_name`; a failure
is an error naming the file and field, and nothing is written anywhere."""

from __future__ import annotations

import json
import shutil

import pytest
from sdfprep.cli.main import main

from sdfprep._files import plain_name
from sdfprep.errors import ConfigError, DatasetError
from sdfprep.export import export

HOSTILE = ["../../x", "/abs/olute", "", "a/b", "a\\b", "..", ".", "nul\x00", "x" * 256]


def files_under(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file() or p.is_symlink())


@pytest.fixture
def tampered(small_build, tmp_path):
    """A private copy of the small build, deep enough that ``../..`` stays in tmp_path, and
    a function that rewrites one manifest field."""
    build = tmp_path / "a" / "b" / "build"
    shutil.copytree(small_build, build)

    def set_field(key, value, index=None):
        m = json.loads((build / "manifest.json").read_text())
        if index is None:
            m[key] = value
        else:
            m["samples"][key][index] = value
        (build / "manifest.json").write_text(json.dumps(m))

    return build, set_field


@pytest.mark.parametrize("value", HOSTILE)
def test_plain_name_refuses_anything_but_one_plain_component(value):
    with pytest.raises(DatasetError, match="field 'x'.*not a plain file name"):
        plain_name(value, "some.json: field 'x'")


@pytest.mark.parametrize("value", [5, None, ["a"], b"abc"])
def test_plain_name_refuses_other_types(value):
    with pytest.raises(ConfigError, match="not a plain file name"):
        plain_name(value, "field", ConfigError)


@pytest.mark.parametrize("value", ["obman", "s0_train", "00000012", "a.b-c_D", "x" * 255])
def test_plain_name_accepts_plain_names(value):
    assert plain_name(value, "field") == value


@pytest.mark.parametrize("field", ["dataset", "split"])
@pytest.mark.parametrize("value", ["../../x", "/tmp/sdfprep-hostile-abs"])
def test_manifest_names_never_become_export_paths(tampered, tmp_path, field, value):
    build, set_field = tampered
    set_field(field, value)
    before = files_under(tmp_path)
    with pytest.raises(DatasetError, match=rf"manifest.json: field '{field}'"):
        export(build, tmp_path / "a" / "b" / "to", format="alignsdf")
    assert files_under(tmp_path) == before  # refused before a byte was written


def test_cli_export_names_the_manifest_field(tampered, tmp_path, capsys):
    build, set_field = tampered
    set_field("dataset", "../../x")
    assert main(["export", str(build), "--to", str(tmp_path / "to")]) == 1
    err = capsys.readouterr().err
    assert "manifest.json: field 'dataset'" in err and "Traceback" not in err
    assert not (tmp_path / "to").exists()


@pytest.mark.parametrize("rejected", [False, True])
def test_show_all_card_names_from_manifest_ids_are_checked(tampered, tmp_path, capsys,
                                                           rejected):
    build, set_field = tampered
    set_field("id", "../../escaped_card", index=0)
    if rejected:
        set_field("status", "rejected", index=0)
    out = tmp_path / "a" / "b" / "cards"
    before = files_under(tmp_path)
    argv = ["show", str(build), "--all", "--out", str(out)] + (["--rejected"] if rejected
                                                                else [])
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "manifest.json: field 'id'" in err and "escaped_card" in err
    assert "Traceback" not in err
    assert files_under(tmp_path) == before and not out.exists()


@pytest.mark.parametrize("field, value", [("split", "../../x"), ("reader.split", "/etc"),
                                          ("reader.setup", "../s0"),
                                          ("reader.subset", "a/../b")])
def test_build_json_names_that_become_reader_paths_are_checked(tampered, field, value):
    from sdfprep.pictures import reader_from_build

    build, _ = tampered
    d = json.loads((build / "build.json").read_text())
    d["dataset"] = "dexycb" if "set" in field else "obman"
    d["reader"] = {"obman_root": "/nonexistent", "shapenet_root": "/nonexistent",
                   "dexycb_root": "/nonexistent", "mano_root": "/nonexistent"}
    if field == "split":
        d["split"] = value
    else:
        d["reader"][field.split(".")[1]] = value
    (build / "build.json").write_text(json.dumps(d))
    with pytest.raises(DatasetError, match=rf"build.json: field '{field}'.*not a plain"):
        reader_from_build(build)
