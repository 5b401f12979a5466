"""Loaders outside the dataset readers are bounded, and declared sizes are checked (issue 22,
classes 3 and 4): the train config (YAML alias bombs, deep nesting, values too large to quote),
torch checkpoints and weights (records inflating past the file), the OBJ parser (memory a small
multiple of the file, a size limit), shards declaring more data than they store, payload
offsets past the data, and images whose header declares too many pixels."""

from __future__ import annotations

import io
import json
import shutil
import struct
import time
import tracemalloc
import zipfile
import zlib

import h5py
import numpy as np
import pytest

from sdfprep.datasets import shapenet
from sdfprep.errors import ConfigError, DatasetError, TrainingError
from sdfprep.store import BuildLayout, ShardReader, file_sha256
from sdfprep.train.config import (
    CONFIG_JSON_MAX_DEPTH,
    CONFIG_YAML_LIMITS,
    MESSAGE_VALUE_CHARS,
    TrainConfig,
    load_config_file,
)


# ============================================================================ train config
def alias_bomb_config() -> str:
    """~500 bytes: nine levels of nine aliases, 9**9 strings once followed, as ``lr``."""
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, 9)]
    return "\n".join(lines) + "\nlr: *a8\n"


def test_a_yaml_alias_bomb_config_is_refused_fast(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(alias_bomb_config())
    assert path.stat().st_size < 600
    t = time.perf_counter()
    with pytest.raises(ConfigError, match="alias bomb") as info:
        TrainConfig.from_dict(load_config_file(path))
    assert time.perf_counter() - t < 0.5
    assert str(path) in str(info.value)


def test_a_yaml_config_nested_too_deep_or_with_a_huge_scalar_is_refused(tmp_path):
    path = tmp_path / "deep.yml"
    depth = CONFIG_YAML_LIMITS.max_depth + 1
    path.write_text("decoder_dims: " + "[" * depth + "]" * depth + "\n")
    with pytest.raises(ConfigError, match="deep"):
        load_config_file(path)
    path.write_text("mano_root: " + "x" * (CONFIG_YAML_LIMITS.max_scalar_chars + 1) + "\n")
    with pytest.raises(ConfigError, match="scalar"):
        load_config_file(path)
    path.write_text("lr: 5e-4\ndecoder_dims: [600, 600]\n")  # within the limits: read
    assert TrainConfig.from_dict(load_config_file(path)).decoder_dims == (600, 600)


def test_a_deeply_nested_json_config_is_an_error_not_a_recursion(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text('{"lr": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(ConfigError) as info:
        load_config_file(path)
    assert str(path) in str(info.value)
    path.write_text('{"lr": ' + "[" * CONFIG_JSON_MAX_DEPTH + "]" * CONFIG_JSON_MAX_DEPTH
                    + "}")
    with pytest.raises(ConfigError, match="deep|nest"):
        load_config_file(path)


def test_a_validation_message_never_quotes_an_unbounded_value():
    shared = ["lol"] * 9
    for _ in range(5):  # 9**6 strings, ~4 MB of repr, built by sharing in a few kB
        shared = [shared] * 9
    t = time.perf_counter()
    with pytest.raises(ConfigError, match="lr") as info:
        TrainConfig.from_dict({"lr": shared})
    assert len(str(info.value)) < MESSAGE_VALUE_CHARS + 100
    assert time.perf_counter() - t < 0.5
    with pytest.raises(ConfigError) as info:
        TrainConfig.from_dict({"x" * 100_000: 1})
    assert len(str(info.value)) < 2000


# ============================================================================ torch files
torch = pytest.importorskip("torch")

from sdfprep.train import trainer  # noqa: E402
from sdfprep.train._torchfile import TORCH_UNCOMPRESSED_SLACK, check_torch_file  # noqa: E402
from sdfprep.train.models import _load_backbone_weights  # noqa: E402

_SEED_NUMEL = 123457  # a size whose BININT encoding occurs only where the tensor's size is


def deflated_tensor_file(path, n_bytes: int) -> None:
    """A torch file of one uint8 tensor of ``n_bytes`` zeros whose record is deflated: a few
    hundred bytes per MB declared (torch.load inflates it all before anything is checked)."""
    buf = io.BytesIO()
    torch.save({"w": torch.zeros(_SEED_NUMEL, dtype=torch.uint8)}, buf)
    src = zipfile.ZipFile(io.BytesIO(buf.getvalue()))
    old, new = b"J" + struct.pack("<i", _SEED_NUMEL), b"J" + struct.pack("<i", n_bytes)
    with zipfile.ZipFile(path, "w", compresslevel=9) as out:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename.endswith("data.pkl"):
                assert data.count(old) >= 2
                out.writestr(info.filename, data.replace(old, new))
            elif "/data/" in info.filename:
                zi = zipfile.ZipInfo(info.filename)
                zi.compress_type = zipfile.ZIP_DEFLATED
                with out.open(zi, "w") as fh:
                    chunk = bytes(1 << 20)
                    for _ in range(n_bytes >> 20):
                        fh.write(chunk)
            else:
                out.writestr(info.filename, data)


@pytest.fixture()
def no_torch_load(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("torch.load reached on a file that should have been refused")

    monkeypatch.setattr(torch, "load", refuse)


def test_a_deflated_big_tensor_is_refused_before_torch_allocates(tmp_path, no_torch_load):
    path = tmp_path / "latest.pt"
    deflated_tensor_file(path, 32 << 20)
    assert path.stat().st_size < 200_000
    tracemalloc.start()
    try:
        with pytest.raises(TrainingError, match="is compressed .* decompression bomb") as info:
            trainer._load_checkpoint(path, "cpu")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(path) in str(info.value)
    assert peak < 2 << 20
    with pytest.raises(ConfigError, match="decompression bomb"):
        _load_backbone_weights(None, path)


def _patch_central_sizes(data: bytes, name: bytes, size: int) -> bytes:
    """The zip ``data`` with the central directory's uncompressed size of ``name`` forged."""
    at = data.find(b"PK\x01\x02")
    out = bytearray(data)
    while at >= 0:
        n = struct.unpack("<H", out[at + 28:at + 30])[0]
        if bytes(out[at + 46:at + 46 + n]).endswith(name):
            out[at + 24:at + 28] = struct.pack("<I", size)
        at = data.find(b"PK\x01\x02", at + 4)
    return bytes(out)


def test_stored_records_declaring_more_than_the_file_are_refused(tmp_path, no_torch_load):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:  # ZIP_STORED, as torch.save writes
        z.writestr("archive/data.pkl", b"\x80\x02}q\x00.")
        z.writestr("archive/data/0", bytes(64))
    path = tmp_path / "w.pt"
    path.write_bytes(_patch_central_sizes(buf.getvalue(), b"data/0",
                                          TORCH_UNCOMPRESSED_SLACK + 4096))
    with pytest.raises(TrainingError, match="records declare"):
        trainer._load_checkpoint(path, "cpu")


def test_a_legacy_format_torch_file_is_refused_with_advice(tmp_path, no_torch_load):
    path = tmp_path / "resnet18.pth"
    torch.save({"w": torch.zeros(3)}, path, _use_new_zipfile_serialization=False)
    with pytest.raises(ConfigError, match="not a torch zip archive") as info:
        _load_backbone_weights(None, path)
    assert str(path) in str(info.value)


def test_a_genuine_checkpoint_passes_the_archive_check(tmp_path):
    path = tmp_path / "ok.pt"
    torch.save({"w": torch.ones(1000), "rng": torch.get_rng_state(), "n": [1, 2]}, path)
    check_torch_file(path, "checkpoint", TrainingError)
    with pytest.raises(TrainingError, match="does not exist"):
        check_torch_file(tmp_path / "missing.pt", "checkpoint", TrainingError)


# ============================================================================ OBJ
def _peak_of(fn, *args) -> int:
    tracemalloc.start()
    try:
        fn(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_the_obj_parser_needs_a_small_multiple_of_the_file(tmp_path):
    one_line = tmp_path / "one_line.obj"  # one 2.4 MB vertex line, then a triangle
    one_line.write_text("v" + " 1" * 1_200_000 + "\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    triangles = tmp_path / "triangles.obj"  # minimal triangles: 8 bytes for 24 of result
    triangles.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * 30_000)
    for path in (one_line, triangles):
        peak = _peak_of(shapenet.parse_obj, str(path))
        assert peak <= 10 * path.stat().st_size, (path.name, peak / path.stat().st_size)


def test_a_one_line_polygon_costs_its_fan_and_little_more(tmp_path):
    path = tmp_path / "fan.obj"  # one face of 120k two-byte tokens: 120k triangles
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf" + " 1 2 3" * 40_000 + "\n")
    tracemalloc.start()
    try:
        v, f = shapenet.parse_obj(str(path))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert f.shape == (119_998, 3) and f[:2].tolist() == [[0, 1, 2], [0, 2, 0]]
    result = f.nbytes + v.nbytes  # 12x the file: int64 triangles, 24 bytes per token
    assert peak <= result + 4 * path.stat().st_size, peak / path.stat().st_size


def test_an_obj_above_the_size_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    path = tmp_path / "big.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n" * 100)
    size = path.stat().st_size
    with pytest.raises(DatasetError, match=f"is {size} bytes, larger than the 1000") as info:
        shapenet.parse_obj(str(path), max_bytes=1000)
    assert str(path) in str(info.value)
    assert shapenet.OBJ_MAX_BYTES >= 256 << 20  # admits ShapeNet's largest models
    monkeypatch.setattr(shapenet, "OBJ_MAX_BYTES", 1000)  # inspect-mesh's path, same limit
    from sdfprep.io_mesh import load_mesh_file

    with pytest.raises(DatasetError, match="larger than"):
        load_mesh_file(path)


def test_obj_blocks_cut_anywhere_give_the_same_mesh(tmp_path, monkeypatch):
    text = ("v 0 0 0\r\nv 1 0 0\rv 0 1 0\nv 1 1 0\x0bf 1 2 3\r\n\r\nf 1 2 3 4\n"
            "f 1 2 3 4 1\nv 0 0 1\xa0\nf -1 -2 -3\n")
    path = tmp_path / "m.obj"
    path.write_bytes(text.encode("utf-8"))
    ref = shapenet.parse_obj(str(path))
    for block, long_line in ((1, 4), (2, 4096), (3, 8), (7, 4096)):
        monkeypatch.setattr(shapenet, "_OBJ_BLOCK_BYTES", block)
        monkeypatch.setattr(shapenet, "_OBJ_LONG_LINE", long_line)
        v, f = shapenet.parse_obj(str(path))
        assert np.array_equal(v, ref[0]) and np.array_equal(f, ref[1])
    assert ref[1].tolist() == [[0, 1, 2], [0, 1, 2], [2, 3, 0], [0, 1, 2], [0, 2, 3],
                               [0, 3, 0], [4, 3, 2]]
    with pytest.raises(DatasetError, match="line 11"):  # splitlines' numbering, any blocks
        path.write_bytes(text.encode() + b"v 1 x 2\n")
        shapenet.parse_obj(str(path))


# ============================================================================ shards
def _tampered_copy(small_build, tmp_path, tamper):
    """A copy of the build whose shard ``tamper(h5py.File)`` changed; the manifest rehashed
    (as a careless or hostile copy would)."""
    copy = tmp_path / "build"
    shutil.copytree(small_build, copy)
    shard = BuildLayout(copy).shard_path(0)
    with h5py.File(shard, "r+") as f:
        tamper(f)
    m = json.loads((copy / "manifest.json").read_text())
    m["shards"][0]["sha256"] = file_sha256(shard)
    m["shards"][0]["bytes"] = shard.stat().st_size
    (copy / "manifest.json").write_text(json.dumps(m))
    return copy, shard


def test_a_shard_declaring_a_huge_dataset_is_refused_before_any_read(small_build, tmp_path):
    def declare_8gb(f):
        f["images"].resize((8 << 30,))  # metadata only: nothing written

    copy, shard = _tampered_copy(small_build, tmp_path, declare_8gb)
    assert shard.stat().st_size < 10 << 20
    reader = ShardReader([shard])
    with pytest.raises(DatasetError, match="declares .* but the file stores") as info:
        reader.meta(0)
    assert str(shard) in str(info.value) and "images" in str(info.value)
    from sdfprep.export import export
    from sdfprep.pictures import sample_card

    with pytest.raises(DatasetError, match="but the file stores"):
        export(copy, tmp_path / "to")
    sid = json.loads((copy / "manifest.json").read_text())["samples"]["id"][0]
    with pytest.raises(DatasetError, match="but the file stores"):
        sample_card(copy, sid, tmp_path / "card.png")


def test_a_dataset_stored_in_another_file_is_refused(small_build, tmp_path):
    outside = tmp_path / "outside.bin"
    outside.write_bytes(bytes(1024))

    def external(f):
        del f["meta_json"]
        f.create_dataset("meta_json", (1024,), np.uint8, external=[(str(outside), 0, 1024)])

    _, shard = _tampered_copy(small_build, tmp_path, external)
    with pytest.raises(DatasetError, match="outside the shard"):
        ShardReader([shard]).meta(0)


def _payload(f, blobs: list[bytes]) -> None:
    """Rewrite the shard's ``images`` with ``blobs``, one per sample row."""
    data = b"".join(blobs)
    f["images"].resize((len(data),))
    f["images"][:] = np.frombuffer(data, np.uint8)
    f["images_offsets"][:] = np.cumsum([0] + [len(b) for b in blobs])


def test_image_offsets_past_the_data_are_refused(small_build, tmp_path):
    def past(f):
        off = f["images_offsets"][:]
        off[-1] = off[-2] + (1 << 30)  # a "1 GB image" in bytes never written
        f["images_offsets"][:] = off

    copy, shard = _tampered_copy(small_build, tmp_path, past)
    reader = ShardReader([shard])
    with pytest.raises(DatasetError, match="offsets .* are not a range"):
        reader.payload(0, "images", len(reader.meta(0)["images_offsets"]) - 2)
    from sdfprep.export import export

    with pytest.raises(DatasetError, match="not a range"):
        export(copy, tmp_path / "to")
    assert not any(p.stat().st_size > 1 << 20 for p in (tmp_path / "to").rglob("*.jpg"))


def png_header(width: int, height: int) -> bytes:
    """A PNG whose header declares ``width`` x ``height`` 8-bit grey pixels, with one row of
    image data (what a decoder allocates comes from the header alone)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(bytes(width + 1))) + chunk(b"IEND", b""))


@pytest.mark.filterwarnings("ignore::PIL.Image.DecompressionBombWarning")  # PIL's, at open
def test_an_image_of_too_many_pixels_is_refused_before_decoding(small_build, tmp_path):
    from sdfprep._images import IMAGE_MAX_PIXELS, decode_image
    from sdfprep.pictures import _decode_image
    from sdfprep.train.dataset import HandObjectSDFDataset

    bomb = png_header(12000, 12000)
    assert 12000 * 12000 > IMAGE_MAX_PIXELS and len(bomb) < 1000
    with pytest.raises(DatasetError, match="12000 x 12000 pixels"):
        decode_image(bomb, "x.h5: sample row 0")
    image, why = _decode_image(bomb)  # show draws the card without it, saying why
    assert image is None and "12000 x 12000 pixels" in why

    copy, _ = _tampered_copy(small_build, tmp_path, lambda f: _payload(f, [bomb, bomb]))
    ds = HandObjectSDFDataset(copy, augment=False, image=True)
    with pytest.raises(DatasetError, match="12000 x 12000 pixels"):
        ds[0]


def test_an_undecodable_image_is_a_dataset_error(small_build, tmp_path):
    from sdfprep._images import decode_image
    from sdfprep.train.dataset import HandObjectSDFDataset

    for junk in (b"not an image", png_header(16, 16)[:40], b"%!PS-Adobe-3.0 EPSF-3.0\n"):
        with pytest.raises(DatasetError, match="not a decodable image"):
            decode_image(junk, "x.h5: sample row 0")
    copy, _ = _tampered_copy(small_build, tmp_path,
                             lambda f: _payload(f, [b"junk", png_header(16, 16)[:40]]))
    ds = HandObjectSDFDataset(copy, augment=False, image=True)
    for i in range(2):
        with pytest.raises(DatasetError, match="not a decodable image"):
            ds[i]


def test_the_degenerate_mesh_test_sees_one_good_triangle_in_any_block():
    from sdfprep.geometry import mesh

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float64)
    for good in (0, mesh._AREA_BLOCK - 1, mesh._AREA_BLOCK, 2 * mesh._AREA_BLOCK + 5):
        f = np.zeros((2 * mesh._AREA_BLOCK + 6, 3), np.int64)  # all collapsed but one
        f[good] = (0, 1, 2)
        assert mesh.as_mesh_arrays(v, f)[1].shape == f.shape
    with pytest.raises(Exception, match="degenerate"):
        mesh.as_mesh_arrays(v, np.zeros((3 * mesh._AREA_BLOCK, 3), np.int64))
