"""Packaging: every package is installed, under the sdfprep namespace only."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib", reason="Python >= 3.11 reads pyproject.toml")

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_directory_is_listed_in_pyproject():
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(conf["packages"])
    mapping = conf.get("package-dir", {})
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for p in (ROOT / "sdfprep").rglob("__init__.py")}
    found |= {name for name, folder in mapping.items() if (ROOT / folder / "__init__.py").is_file()}
    assert found == listed, f"not listed: {found - listed}; listed but absent: {listed - found}"
    assert mapping == {"sdfprep.cli": "cli"}


def test_no_top_level_cli_package_is_installed(tmp_path):
    """Outside the checkout, ``import cli`` must fail and ``sdfprep.cli`` must work."""
    code = ("import importlib.util, sys\n"
            "assert importlib.util.find_spec('cli') is None, 'a top-level cli is installed'\n"
            "import sdfprep.cli.main\n"
            "print(sdfprep.cli.main.__file__)\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, env={"PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    assert Path(res.stdout.strip()).parent == ROOT / "cli"
    exe = Path(sys.executable).parent / "sdfprep"
    if exe.exists():
        out = subprocess.run([str(exe), "--help"], cwd=tmp_path, capture_output=True, text=True)
        assert out.returncode == 0 and "build-obman" in out.stdout
