"""Corrupt shards are never read silently (issue 12, finding 4).

Bytes flipped inside a point chunk of a shard copied between machines used to come back as
changed SDF values (a ``neg`` row read +0.68) with exit 0. Every dataset now carries HDF5's
Fletcher-32 checksum, so each reader (the Dataset, export, stats, stats --check) stops with a
DatasetError naming the file, the dataset and the rows.
"""

from __future__ import annotations

import json
import shutil

import h5py
import pytest

from sdfprep.errors import DatasetError
from sdfprep.export import export
from sdfprep.stats import check_output, compute_stats
from sdfprep.store import BuildLayout, Manifest, file_sha256


def _flip_in_chunks(path, dataset: str, at: int = 7) -> None:
    """Flip one byte inside every stored chunk of ``dataset`` (file offsets from HDF5), so
    that any read of it meets a damaged chunk."""
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        offsets = [ds.id.get_chunk_info(i) for i in range(ds.id.get_num_chunks())]
        offsets = [c.byte_offset + min(at, c.size - 1) for c in offsets]
    with open(path, "r+b") as fh:
        for offset in offsets:
            fh.seek(offset)
            b = fh.read(1)
            fh.seek(offset)
            fh.write(bytes([b[0] ^ 0xFF]))


def _damaged(small_build, tmp_path, dataset, rehash=True):
    copy = tmp_path / "build"
    shutil.copytree(small_build, copy)
    shard = BuildLayout(copy).shard_path(0)
    _flip_in_chunks(shard, dataset)
    if rehash:  # as a careless (or hostile) copy would: the manifest's hash matches again
        m = json.loads((copy / "manifest.json").read_text())
        m["shards"][0]["sha256"] = file_sha256(shard)
        m["shards"][0]["bytes"] = shard.stat().st_size
        (copy / "manifest.json").write_text(json.dumps(m))
    return copy, shard


def test_every_dataset_has_a_checksum(small_build):
    with h5py.File(BuildLayout(small_build).shard_path(0), "r") as f:
        assert f.attrs["checksums"] == "fletcher32"
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        assert names and all(f[n].fletcher32 for n in names), [
            n for n in names if not f[n].fletcher32]


@pytest.mark.parametrize("dataset", ["points", "point_labels"])
def test_flipped_point_bytes_stop_every_reader(small_build, tmp_path, dataset):
    build, shard = _damaged(small_build, tmp_path, dataset)
    with pytest.raises(DatasetError, match=f"{shard.name}.*/{dataset}.*cannot be read"):
        export(build, tmp_path / "to", format="alignsdf", images=False)
    with pytest.raises(DatasetError, match="cannot be read"):
        compute_stats(build, max_samples=10)
    report = check_output(build)
    assert not report["ok"] and any(dataset in p and "cannot be read" in p
                                    for p in report["problems"]), report
    pytest.importorskip("torch")
    from sdfprep.train import HandObjectSDFDataset

    ds = HandObjectSDFDataset(build, image=False)
    with pytest.raises(DatasetError, match=shard.name):
        ds[0]


def test_flipped_metadata_bytes_are_caught(small_build, tmp_path):
    build, shard = _damaged(small_build, tmp_path, "samples/joints_cam")
    with pytest.raises(DatasetError, match="samples/joints_cam.*cannot be read"):
        export(build, tmp_path / "to", format="alignsdf", images=False)


def test_check_reports_a_damaged_copy_even_when_hashes_were_updated(small_build, tmp_path):
    build, _ = _damaged(small_build, tmp_path, "images")
    assert Manifest.load(build).shards[0].sha256 == file_sha256(BuildLayout(build).shard_path(0))
    report = check_output(build)
    assert not report["ok"] and any("images" in p for p in report["problems"]), report


def test_a_fifo_named_as_a_shard_is_refused_not_waited_on(small_build, tmp_path):
    """Finding 8: a FIFO where a shard should be made `stats` hang forever."""
    import os
    import subprocess
    import sys
    import textwrap

    copy = tmp_path / "build"
    shutil.copytree(small_build, copy)
    shard = BuildLayout(copy).shard_path(0)
    shard.unlink()
    os.mkfifo(shard)
    code = textwrap.dedent(f"""
        from sdfprep.errors import DatasetError
        from sdfprep.stats import check_output, compute_stats
        try:
            compute_stats({str(copy)!r})
        except DatasetError as exc:
            assert "not a regular file" in str(exc), exc
        else:
            raise SystemExit("stats read a FIFO")
        report = check_output({str(copy)!r})
        assert not report["ok"] and "not a regular file" in report["problems"][0], report
    """)
    # in a subprocess with a timeout: the bug is a hang
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
