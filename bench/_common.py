"""Helpers shared by the benchmarks (not a benchmark itself).

A benchmark run as ``.venv/bin/python bench/X.py`` has ``bench/`` on ``sys.path`` (the
script's directory), so ``import _common`` needs no path edit. Importing this module has no
side effects: it pins no threads and imports ``sdfprep``, ``trimesh`` and ``h5py`` only
inside the functions that need them.

* meshes: :func:`mug` (closed two-part object), :func:`open_variant` (a few faces removed);
* timing: :func:`cpu` (best process CPU time of N calls);
* shards: :func:`synthetic_build` (a small synthetic ObMan build), :func:`tile_shard`
  (a shard of n samples repeating a build's samples, stored as the build stores them).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np


# ------------------------------------------------------------------------------- meshes
def mug(body_sections: int, major: int, minor: int, centre):
    """A closed two-part object (cylinder + torus handle piercing it), ~hand-object size.

    Parameters
    ----------
    body_sections : int
        Sections of the body cylinder (radius 3.5 cm, height 9 cm).
    major, minor : int
        Major and minor sections of the torus handle (radii 2.5 cm and 7 mm).
    centre : array_like (3,)
        Translation added to every vertex, metres.

    Returns
    -------
    vertices : (V, 3) float64, metres
    faces : (F, 3) int64, the body's faces then the handle's
    """
    import trimesh

    body = trimesh.creation.cylinder(radius=0.035, height=0.09, sections=body_sections)
    handle = trimesh.creation.torus(major_radius=0.025, minor_radius=0.007,
                                    major_sections=major, minor_sections=minor)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.04, 0.0, 0.0])
    v = np.vstack([body.vertices, handle.vertices]) + centre
    f = np.vstack([body.faces, handle.faces + len(body.vertices)])
    return v, f


def open_variant(v, f, fraction=0.005, seed=0):
    """The same object with a few faces removed: open, signed by winding numbers.

    Each face is dropped with probability ``fraction`` (seeded); the vertices are kept.
    """
    g = np.random.default_rng(seed)
    keep = g.random(len(f)) > fraction
    return v, f[keep]


# ------------------------------------------------------------------------------- timing
def cpu(fn, repeat):
    """Best process CPU time of ``repeat`` calls of ``fn()``.

    Returns
    -------
    seconds : float
        The smallest ``time.process_time`` difference over the calls.
    out
        What the last call returned.
    """
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


# ------------------------------------------------------------------------------- shards
def synthetic_build(tmp: Path) -> Path:
    """Build a 6-sample synthetic ObMan tree under ``tmp`` (shards of 8) and return the
    build's output folder."""
    from sdfprep.demo import build_synthetic_obman
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig

    return build_synthetic_obman(tmp, 6, BuildConfig(
        shard_size=8, double_sided=DoubleSidedConfig(views=20, resolution=100)))[1]


def tile_shard(src_path: Path, dst_path: Path, n: int, checksums: bool | None = None) -> None:
    """A shard of ``n`` samples: the source's samples repeated, stored exactly as the
    source stores them (format 2: chunk-aligned blocks, filters and chunks copied).
    ``checksums``: Fletcher-32 on every dataset (True), on none (False), or as the source
    (None)."""
    import h5py

    from sdfprep.store.shard import _create_checked_integer_points

    with h5py.File(src_path, "r") as src, h5py.File(dst_path, "w") as dst:
        m = int(src.attrs["n_samples"])
        chunk = int(src.attrs["point_chunk_rows"])
        rep = np.arange(n) % m
        dst.attrs.update(dict(src.attrs))
        dst.attrs["n_samples"] = n
        ranges = src["block_rows"][()]
        first = ranges[:, 0, 0]
        end = -(-ranges[:, 3, 1] // chunk) * chunk  # every block is padded to whole chunks
        sizes = end - first
        starts = np.concatenate([[0], np.cumsum(sizes[rep])])
        dst.create_dataset("block_rows", data=ranges[rep] - first[rep, None, None]
                           + starts[:-1, None, None])
        for name in ("points", "point_labels", "hand_triangle"):
            d = src[name]
            data = d[()]
            parts = [data[first[r]:end[r]] for r in rep]
            kw = _filters(d, checksums)
            if kw.get("fletcher32") and kw.get("scaleoffset") is not None:
                # h5py refuses this pair; the store builds it with HDF5's own calls
                _create_checked_integer_points(dst, d.dtype)
                out = dst[name]
                out.resize(sum(len(p) for p in parts), axis=0)
                out[...] = np.concatenate(parts)
            else:
                dst.create_dataset(name, data=np.concatenate(parts), **kw)
        dst.attrs["n_points"] = int(starts[-1])
        g = dst.create_group("samples")
        for name in src["samples"]:
            g.create_dataset(name, data=src["samples"][name][()][rep])
        for name in ("images", "meta_json"):
            o = src[f"{name}_offsets"][()]
            b = src[name][()]
            parts = [b[o[r]:o[r + 1]] for r in rep]
            lens = np.array([len(p) for p in parts], np.int64)
            dst.create_dataset(name, data=np.concatenate(parts))
            dst.create_dataset(f"{name}_offsets", data=np.concatenate([[0], np.cumsum(lens)]))


def _filters(ds, checksums: bool | None = None):
    """The chunking and filter keywords of an h5py dataset, for ``create_dataset``."""
    kw = {"chunks": ds.chunks}
    if ds.fletcher32 if checksums is None else checksums:
        kw["fletcher32"] = True
    if ds.compression:
        kw["compression"] = ds.compression
        if ds.compression_opts is not None:
            kw["compression_opts"] = ds.compression_opts
    if ds.shuffle:
        kw["shuffle"] = True
    if ds.scaleoffset is not None:
        kw["scaleoffset"] = ds.scaleoffset
    return kw
