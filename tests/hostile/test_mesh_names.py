"""``inspect-mesh`` on a file whose name is not valid UTF-8 (issue 12).

POSIX file names are bytes; Python hands undecodable ones over as lone surrogates
(``b"mesh_\\xff.obj"`` -> ``"mesh_\\udcff.obj"``), which a UTF-8 stream refuses to encode:
the report crashed with UnicodeEncodeError after the work was done. The name is now shown with
the byte escaped (``mesh_\\xff.obj``) in the text report, the JSON and error messages.
"""

from __future__ import annotations

import json
import os
import sys

import pytest
from click.testing import CliRunner
from sdfprep.cli.main import cli, main

TETRAHEDRON = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
SHOWN = "mesh_\\xff.obj"  # how the name is printed


def odd_file(tmp_path, text: str) -> str:
    if sys.getfilesystemencoding().lower().replace("-", "") != "utf8":
        pytest.skip("file names are not decoded as UTF-8 here")
    raw = os.path.join(os.fsencode(tmp_path), b"mesh_\xff.obj")
    try:
        with open(raw, "w") as fh:
            fh.write(text)
    except OSError:
        pytest.skip("this filesystem refuses names that are not UTF-8")
    return os.fsdecode(raw)  # what Python passes in sys.argv: 'mesh_\udcff.obj'


def test_text_report_prints_the_name_escaped(tmp_path):
    name = odd_file(tmp_path, TETRAHEDRON)
    res = CliRunner().invoke(cli, ["inspect-mesh", "--no-double-sided", name])
    assert res.exit_code == 0, (res.output, res.exception)
    assert f"file: {os.fsencode(tmp_path).decode()}/{SHOWN}" in res.output
    assert "vertices: 4" in res.output and "closed: True" in res.output


def test_json_report_is_valid_utf8_with_the_name_escaped(tmp_path):
    name = odd_file(tmp_path, TETRAHEDRON)
    res = CliRunner().invoke(cli, ["inspect-mesh", "--no-double-sided", "--json", name])
    assert res.exit_code == 0, (res.output, res.exception)
    report = json.loads(res.output)
    assert report["file"].endswith(SHOWN) and report["faces"] == 4
    res.output.encode("utf-8")  # no lone surrogate, as "\udcff" escapes would give


def test_error_message_names_the_file_escaped(tmp_path, capsys):
    name = odd_file(tmp_path, "v 0 0 0\nv 1 0 0\nf 1 2 9\n")  # index out of range
    assert main(["inspect-mesh", "--no-double-sided", name]) == 1
    err = capsys.readouterr().err
    assert SHOWN in err and "out of range" in err
