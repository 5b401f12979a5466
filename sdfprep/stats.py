"""What a build produced: counts per filter, SDF distributions, scale factor, bytes, time.

Reads only the output directory (``manifest.json``, ``scale_factors.json`` and the shards).
SDF histograms are computed from an evenly spaced subset of kept samples (``max_samples``),
so stats stay fast on a full dataset; the subset size is reported.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .errors import DatasetError
from .filters import reason_key
from .store.layout import BuildLayout
from .store.records import Manifest, ScaleSummary, load_manifest
from .store.shard import (
    BLOCKS,
    file_sha256,
    open_shard,
    read_rows,
    read_sample_points,
    validate_block_rows,
)
from .tolerances import PAPER_SCALE_FACTORS

log = logging.getLogger(__name__)

__all__ = ["SDF_BINS", "check_output", "compute_stats", "load_manifest", "plot_stats"]

#: Histogram bin edges for SDF values, metres.
SDF_BINS = np.linspace(-0.05, 0.15, 81)


def compute_stats(out_dir, max_samples: int = 200, check: bool = False) -> dict:
    """Statistics of a build output directory.

    Parameters
    ----------
    out_dir : path
    max_samples : int
        Kept samples read for the SDF histograms (evenly spaced over the build).
    check : bool
        Also verify the output (see :func:`check_output`), FIRST: the result is under
        "check". If the statistics then cannot be computed (a damaged shard), the
        DatasetError lists what the check found.
    """
    out = Path(out_dir)
    m = Manifest.load(out)
    if check:
        verified = check_output(out, m)
        try:
            result = _compute_stats(out, m, max_samples)
        except (DatasetError, OSError) as exc:
            found = "; ".join(verified["problems"][:10]) or "no problem found by the check"
            raise DatasetError(f"{out}: statistics failed ({exc}); the output check found "
                               f"{len(verified['problems'])} problem(s): {found}") from exc
        result["check"] = verified
        return result
    return _compute_stats(out, m, max_samples)


def _compute_stats(out: Path, m: Manifest, max_samples: int) -> dict:
    layout = BuildLayout(out)
    cols = m.samples
    status = np.asarray(cols["status"])
    kept = status == "kept"
    reasons: dict[str, int] = {}
    examples: dict[str, str] = {}
    for st, r in zip(cols["status"], cols["reason"], strict=True):
        if st == "kept":
            continue
        key = f"{st}: {reason_key(r)}" if st == "rejected" else "failed"
        reasons[key] = reasons.get(key, 0) + 1
        examples.setdefault(key, r)
    shard_bytes = sum(s.bytes for s in m.shards)
    n_kept = int(kept.sum())
    secs = np.array([s for s in cols.get("seconds") or () if s is not None], float)

    block_totals = np.zeros(4, np.int64)
    hist = {"sdf_hand": np.zeros(len(SDF_BINS) - 1, np.int64),
            "sdf_obj": np.zeros(len(SDF_BINS) - 1, np.int64)}
    sign_methods: dict[str, int] = {}
    kept_rows = [(s, r) for _, s, r in m.kept()]
    pick = set(np.linspace(0, len(kept_rows) - 1, min(max_samples, len(kept_rows))).astype(int)
               ) if kept_rows else set()
    picked = [kept_rows[i] for i in sorted(pick)]
    by_shard: dict[int, list[int]] = {}
    for s, r in picked:
        by_shard.setdefault(s, []).append(r)
    shard_files = {k: layout.resolve(f) for k, f in m.shard_files().items()}
    for path in shard_files.values():
        with open_shard(path) as f:
            ranges = validate_block_rows(read_rows(f["block_rows"], None, None, path),
                                         len(f["points"]), str(path))
            if len(ranges):
                block_totals += (ranges[:, :, 1] - ranges[:, :, 0]).sum(axis=0)
            for a, b in read_rows(f["samples/sign_method"], None, None, path):
                key = f"hand {a.decode()}, object {b.decode()}"
                sign_methods[key] = sign_methods.get(key, 0) + 1
    for s, rows in by_shard.items():
        with open_shard(shard_files[s]) as f:
            for r in rows:
                p = np.vstack([b["points"] for b in read_sample_points(f, r).values()])
                hist["sdf_hand"] += np.histogram(np.clip(p[:, 3], SDF_BINS[0], SDF_BINS[-1]),
                                                 SDF_BINS)[0]
                hist["sdf_obj"] += np.histogram(np.clip(p[:, 4], SDF_BINS[0], SDF_BINS[-1]),
                                                SDF_BINS)[0]
    scale = {}
    if layout.scale_factors.exists():
        scale = ScaleSummary.load(layout.scale_factors).to_dict()
    result = {
        "out_dir": str(out), "dataset": m.dataset, "split": m.split,
        "sdfprep_version": m.sdfprep_version, "config_hash": m.config_hash,
        "counts": {"total": len(status), "kept": n_kept,
                   "rejected": int((status == "rejected").sum()),
                   "failed": int((status == "failed").sum())},
        "reasons": reasons, "reason_examples": examples,
        "points": {name: int(n) for name, n in zip(BLOCKS, block_totals, strict=True)},
        "points_per_sample": float(block_totals.sum() / n_kept) if n_kept else 0.0,
        "sign_methods": sign_methods,
        "sdf_histogram": {"bin_edges_m": SDF_BINS.tolist(),
                          "sdf_hand": hist["sdf_hand"].tolist(),
                          "sdf_obj": hist["sdf_obj"].tolist(),
                          "from_samples": len(picked)},
        "scale": scale,
        "bytes": {"shards": int(shard_bytes), "shards_count": len(m.shards),
                  "per_kept_sample": float(shard_bytes / n_kept) if n_kept else 0.0},
        "seconds_per_sample": ({"mean": float(secs.mean()), "median": float(np.median(secs)),
                                "max": float(secs.max())} if len(secs) else {}),
    }
    result["twins"] = _twin_summary(cols, kept)
    result["scale_setters"] = _scale_setters(cols, kept)
    paper = PAPER_SCALE_FACTORS.get(m.dataset)
    if paper is not None and m.scale_factor:
        result["scale_setters"]["paper_scale_factor"] = paper
        result["scale_setters"]["ratio_to_paper"] = float(m.scale_factor / paper)
    result["annotations"] = _annotation_summary(cols, kept)
    result["categories"] = _category_summary(cols, shard_files)
    result["scale_histogram"] = _scale_histogram(cols, kept)
    result["seconds_histogram"] = _seconds_histogram(cols)
    if m.id_list is not None:
        result["id_list"] = _list_agreement(m)
    if m.filter_chain:
        result["filter_chain"] = m.filter_chain
    return result


#: ShapeNetCore.v2 synsets of the ObMan object classes (and the synthetic tree's mug).
SHAPENET_SYNSETS = {"02876657": "bottle", "02880940": "bowl", "02946921": "can",
                    "03593526": "jar", "03624134": "knife", "02992529": "cellphone",
                    "02942699": "camera", "04074963": "remote", "03797390": "mug"}
#: Bins of the per-sample histograms (1/r, seconds) in the statistics.
HISTOGRAM_BINS = 40


def object_category(model_id: str) -> str:
    """The object category of a model id: ``shapenet/<synset>/<model>`` -> the synset (with
    its class name when known: ``"02946921 can"``), ``ycb/<name>`` -> the YCB object, any
    other id -> itself."""
    parts = str(model_id).split("/")
    if len(parts) == 3 and parts[0] == "shapenet":
        name = SHAPENET_SYNSETS.get(parts[1])
        return f"{parts[1]} {name}" if name else parts[1]
    if len(parts) == 2 and parts[0] == "ycb":
        return parts[1]
    return str(model_id)


def _category_summary(cols: dict, shard_files: dict) -> dict:
    """Samples per object category and status (what ``stats --plot`` draws as kept ratios).

    The categories come from the manifest's ``object_model_id`` column (every sample the
    reader loaded, kept or rejected). A manifest written before that column existed names the
    model of kept samples only, in the shards (``samples/object_model_id``); its rejected and
    failed samples, and samples rejected before loading, are counted under ``not_recorded``
    rather than guessed.

    Returns
    -------
    dict
        ``source`` ("manifest" or "shards, kept samples only"), ``by_category``
        ({category: {"kept", "rejected", "failed"}}) and ``not_recorded`` (the same counts).
    """
    status = list(cols["status"])
    models = cols.get("object_model_id")
    source = "manifest"
    if models is None:
        source = "shards, kept samples only"
        models = [None] * len(status)
        rows: dict[int, list[tuple[int, int]]] = {}
        for i, (st, sh, r) in enumerate(zip(status, cols["shard"], cols["row"], strict=True)):
            if st == "kept":
                rows.setdefault(sh, []).append((i, r))
        for sh, items in rows.items():
            with open_shard(shard_files[sh]) as f:
                stored = read_rows(f["samples/object_model_id"], None, None, shard_files[sh])
            for i, r in items:
                models[i] = stored[r].decode()
    by_category: dict[str, dict[str, int]] = {}
    missing = dict.fromkeys(("kept", "rejected", "failed"), 0)
    for st, model in zip(status, models, strict=True):
        counts = missing if not model else by_category.setdefault(
            object_category(model), dict.fromkeys(("kept", "rejected", "failed"), 0))
        counts[st] += 1
    return {"source": source, "by_category": dict(sorted(by_category.items())),
            "not_recorded": missing}


def _histogram(values, bins: int = HISTOGRAM_BINS, lo: float | None = None) -> dict:
    v = np.asarray(values, float)
    if not len(v):
        return {"bin_edges": [], "counts": []}
    a = float(v.min()) if lo is None else lo
    b = float(v.max())
    if b <= a:
        a, b = a - max(abs(a), 1.0) * 0.01, b + max(abs(b), 1.0) * 0.01
    counts, edges = np.histogram(v, bins=bins, range=(a, b))
    return {"bin_edges": edges.tolist(), "counts": counts.tolist()}


def _scale_histogram(cols: dict, kept: np.ndarray) -> dict:
    """Histogram of the kept samples' per-sample scale ``1 / inside_radius`` (1/m); the
    build's scale factor is its smallest value."""
    r = [x for x, k in zip(cols.get("inside_radius") or [None] * len(kept), kept, strict=True)
         if k and x]
    h = _histogram(1.0 / np.asarray(r, float) if r else [])
    h["samples"] = len(r)
    return h


def _seconds_histogram(cols: dict) -> dict:
    """Build time per sample (manifest ``seconds``), one histogram per status on shared
    bins from 0 s: ``bin_edges`` and ``counts`` {status: [...]}."""
    secs = [(s, st) for s, st in zip(cols.get("seconds") or [None] * len(cols["status"]),
                                     cols["status"], strict=True)
            if s is not None]
    if not secs:
        return {"bin_edges": [], "counts": {}}
    v = np.asarray([s for s, _ in secs], float)
    edges = np.asarray(_histogram(v, lo=0.0)["bin_edges"])
    counts = {st: np.histogram([s for s, t in secs if t == st], bins=edges)[0].tolist()
              for st in ("kept", "rejected", "failed")}
    return {"bin_edges": edges.tolist(), "counts": counts}


#: A build's largest inside radius more than this many times its second largest is flagged:
#: one sample alone sets the scale factor (a misplaced wrist, a giant object).
SCALE_OUTLIER_RATIO = 1.25


def _scale_setters(cols: dict, kept: np.ndarray, top: int = 5) -> dict:
    """The kept samples that set the scale factor (largest inside radius first), and whether
    the largest is an outlier (> :data:`SCALE_OUTLIER_RATIO` x the second largest)."""
    radii = [(r, sid) for sid, r, k in zip(cols["id"], cols.get("inside_radius") or
                                           [None] * len(kept), kept, strict=True)
             if k and r]
    radii.sort(reverse=True)
    rows = [{"id": sid, "inside_radius_m": float(r), "scale": float(1.0 / r)}
            for r, sid in radii[:top]]
    outlier = len(radii) >= 2 and radii[0][0] > SCALE_OUTLIER_RATIO * radii[1][0]
    return {"largest": rows, "outlier": bool(outlier),
            "outlier_rule": f"largest inside radius > {SCALE_OUTLIER_RATIO} x the second"}


def _quantiles(values) -> dict:
    v = np.asarray([x for x in values if x is not None], float)
    if not len(v):
        return {}
    return {"n": int(len(v)), "median": float(np.median(v)), "q0.99": float(np.quantile(v, 0.99)),
            "max": float(v.max())}


def _annotation_summary(cols: dict, kept: np.ndarray) -> dict:
    """First-run insurance over the kept samples (metres): the distance between each
    dataset's wrist joint and the wrist of its own MANO hand, and the MANO fit residual."""
    n = len(kept)
    wd = [w for w, k in zip(cols.get("wrist_discrepancy") or [None] * n, kept, strict=True)
          if k]
    fe = [f for f, k in zip(cols.get("mano_fit_error") or [None] * n, kept, strict=True) if k]
    warned: dict[str, int] = {}
    for w in cols.get("warnings") or [None] * n:
        for note in w or ():
            warned[reason_key(note)] = warned.get(reason_key(note), 0) + 1
    return {"wrist_discrepancy_m": _quantiles(wd), "mano_fit_error_m": _quantiles(fe),
            "warnings": warned}


def _list_agreement(m: Manifest) -> dict:
    """How a build of a published id list agrees with sdfprep's filters."""
    c = m.samples
    flags = c.get("flag") or [""] * len(c["id"])
    agreed, flagged, rejected, failed = 0, {}, {}, 0
    for st, reason, flag in zip(c["status"], c["reason"], flags, strict=True):
        if st == "kept" and not flag:
            agreed += 1
        elif st == "kept":
            key = reason_key(flag)
            flagged[key] = flagged.get(key, 0) + 1
        elif st == "rejected":
            key = reason_key(reason)
            rejected[key] = rejected.get(key, 0) + 1
        else:
            failed += 1
    info = m.id_list
    return {"list": info.get("path"), "form": info.get("form"), "listed": info.get("count"),
            "not_in_split": len(info.get("missing") or []),
            "listed_and_kept": agreed, "listed_but_filters_would_reject": flagged,
            "listed_and_rejected": rejected, "failed": failed}


def _twin_summary(cols: dict, kept: np.ndarray) -> dict:
    """Twin-face handling over the kept samples (manifest columns of engine version 2).

    ``samples_with_two_sided_objects``: kept samples whose object had twin sets of both
    windings (ShapeNet's two-sided faces), reduced to a single-sided mesh before signing;
    ``object_faces_reoriented`` / ``object_faces_dropped``: summed over those samples;
    ``min_object_inside_fraction``: the smallest fraction of a kept object's near-surface
    points that lie inside it (the ``no_interior`` guard keeps it above its threshold).
    """
    twins = cols.get("twins_object") or [None] * len(kept)
    inside = cols.get("inside_fraction") or [None] * len(kept)
    rec = [t for t, k in zip(twins, kept, strict=True) if k and t is not None]
    fr = [x[1] for x, k in zip(inside, kept, strict=True) if k and x is not None]
    return {
        "samples_with_two_sided_objects": int(sum(1 for t in rec if t[1] > 0)),
        "object_twin_sets": int(sum(t[0] for t in rec)),
        "object_faces_reoriented": int(sum(t[2] for t in rec)),
        "object_faces_dropped": int(sum(t[3] for t in rec)),
        "min_object_inside_fraction": float(min(fr)) if fr else None,
        "samples_recorded": len(rec),
    }


def check_output(out_dir, manifest: Manifest | None = None) -> dict:
    """Verify an output directory: every shard opens, its hash matches the manifest, counts add
    up, every input sample appears exactly once, and nothing is left half-written.

    Returns
    -------
    dict
        {"ok": bool, "problems": [str, ...], "shards_checked": int}
    """
    out = Path(out_dir)
    layout = BuildLayout(out)
    m = manifest or Manifest.load(out)
    problems = []
    cols = m.samples
    ids = cols["id"]
    if len(set(ids)) != len(ids):
        problems.append(f"{len(ids) - len(set(ids))} sample ids appear more than once")
    kept_per_shard: dict[int, list[int]] = {}
    for sid, st, shard, row, reason in zip(ids, cols["status"], cols["shard"], cols["row"],
                                           cols["reason"], strict=False):
        if st not in ("kept", "rejected", "failed"):
            problems.append(f"sample {sid}: unknown status {st!r}")
        elif st == "kept":
            kept_per_shard.setdefault(shard, []).append(row)
        elif not reason:
            problems.append(f"sample {sid}: {st} without a reason")
    for s in m.shards:
        path = layout.resolve(s.file)
        if not path.exists():
            problems.append(f"{s.file}: missing")
            continue
        try:
            digest = file_sha256(path)
        except DatasetError as exc:  # a FIFO or device where the shard should be
            problems.append(f"{s.file}: {exc}")
            continue
        if digest != s.sha256:
            problems.append(f"{s.file}: sha256 does not match the manifest")
            continue
        try:
            with open_shard(path) as f:
                n = int(f.attrs["n_samples"])
                stored = [x.decode() for x in f["samples/sample_id"][:]]
                ranges = f["block_rows"][:]
                if ranges.shape[0] != n:
                    problems.append(f"{s.file}: block rows inconsistent")
                else:
                    validate_block_rows(ranges, f["points"].shape[0], s.file)
                _read_every_chunk(f, s.file)
        except (DatasetError, OSError, KeyError) as exc:
            problems.append(f"{s.file}: {exc}")
            continue
        rows = sorted(kept_per_shard.get(s.index, []))
        if rows != list(range(n)):
            problems.append(f"{s.file}: holds {n} samples, manifest lists rows {rows[:5]}...")
        manifest_ids = [i for i, sh, _ in m.kept() if sh == s.index]
        if sorted(manifest_ids) != sorted(stored):
            problems.append(f"{s.file}: sample ids differ from the manifest")
    for tmp in layout.shards_dir.glob("*.tmp*"):
        problems.append(f"{tmp.relative_to(out)}: leftover temporary file")
    c = m.counts
    n_rej = sum(c["rejected"].values()) if isinstance(c["rejected"], dict) else c["rejected"]
    if c["kept"] + n_rej + c["failed"] != c["total"] or c["total"] != len(ids):
        problems.append("manifest counts do not add up")
    return {"ok": not problems, "problems": problems, "shards_checked": len(m.shards)}


def _read_every_chunk(f, where: str, rows: int = 1 << 16) -> None:
    """Read every dataset of an open shard, ``rows`` at a time, so that HDF5 verifies each
    chunk's Fletcher-32 checksum (and decompresses it); DatasetError on the first failure."""
    import h5py

    datasets = []
    f.visititems(lambda name, obj: datasets.append(obj) if isinstance(obj, h5py.Dataset)
                 else None)
    for ds in datasets:
        n = ds.shape[0] if ds.shape else 0
        if not ds.shape:
            read_rows(ds, None, None, where)
        for start in range(0, n, rows):
            read_rows(ds, start, min(start + rows, n), where)


def plot_stats(stats: dict, path):
    """Write a PNG of a build's statistics (needs matplotlib; headless).

    Six panels (:func:`sdfprep.pictures.stats_picture`, ``docs/pictures.md``): the SDF
    histograms, the outcomes (kept and each rejection reason), the filter funnel, the kept
    ratio per object category, the per-sample ``1/r`` with the scale factor marked, and the
    build time per sample.

    Parameters
    ----------
    stats : dict
        :func:`compute_stats`'s result.
    path : path
        The PNG written.

    Returns
    -------
    sdfprep.pictures.Picture
        The file, its size and each panel's pixel box and data count.
    """
    from .pictures import stats_picture

    return stats_picture(stats, path)
