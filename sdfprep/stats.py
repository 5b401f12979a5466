"""What a build produced: counts per filter, SDF distributions, scale factor, bytes, time.

Reads only the output directory (``manifest.json``, ``scale_factors.json`` and the shards).
SDF histograms are computed from an evenly spaced subset of kept samples (``max_samples``),
so stats stay fast on a full dataset; the subset size is reported.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from .errors import DatasetError
from .shards import BLOCKS, file_sha256, open_shard, read_sample_points, validate_block_rows

log = logging.getLogger(__name__)

#: Histogram bin edges for SDF values, metres.
SDF_BINS = np.linspace(-0.05, 0.15, 81)


#: Per-sample manifest columns every reader relies on (all the same length).
MANIFEST_COLUMNS = ("id", "status", "reason", "shard", "row")


def load_manifest(out_dir) -> dict:
    """A build's ``manifest.json``, schema-checked.

    Raises
    ------
    DatasetError
        Missing or unreadable file, or one that is not a manifest: not an object, no
        ``samples`` columns of equal length, no ``shards`` list of ``{index, file}`` with a
        plain relative file name, a status other than kept/rejected/failed, or a kept
        sample without an integer shard and row >= 0. The message names the file.
    """
    path = Path(out_dir) / "manifest.json"
    if not path.exists():
        raise DatasetError(f"{out_dir}: no manifest.json (not an sdfprep build, or unfinished)")
    try:
        m = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable manifest ({exc})") from exc
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read the manifest ({exc})") from exc

    def bad(why):
        return DatasetError(f"{path}: not a valid sdfprep manifest ({why})")

    if not isinstance(m, dict):
        raise bad(f"a JSON {type(m).__name__}, not an object")
    cols = m.get("samples")
    if not isinstance(cols, dict) or any(not isinstance(cols.get(c), list)
                                         for c in MANIFEST_COLUMNS):
        raise bad(f"'samples' must hold the columns {', '.join(MANIFEST_COLUMNS)}")
    lengths = {len(v) for k, v in cols.items() if isinstance(v, list)}
    if len(lengths) != 1:
        raise bad("the 'samples' columns differ in length")
    shards = m.get("shards")
    if not isinstance(shards, list) or any(
            not isinstance(s, dict) or not isinstance(s.get("index"), int)
            or not isinstance(s.get("file"), str) for s in shards):
        raise bad("'shards' must be a list of {index, file}")
    for s in shards:
        f = Path(s["file"])
        if f.is_absolute() or ".." in f.parts:
            raise bad(f"shard file {s['file']!r} is not inside the build")
    for sid, st, sh, row in zip(*(cols[c] for c in ("id", "status", "shard", "row")),
                                strict=True):
        if st not in ("kept", "rejected", "failed"):
            raise bad(f"sample {sid!r} has status {st!r}")
        if st == "kept" and not (isinstance(sh, int) and isinstance(row, int) and row >= 0):
            raise bad(f"kept sample {sid!r} has shard {sh!r}, row {row!r}")
    return m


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
    m = load_manifest(out)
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


def _compute_stats(out: Path, m: dict, max_samples: int) -> dict:
    cols = m["samples"]
    status = np.asarray(cols["status"])
    kept = status == "kept"
    reasons: dict[str, int] = {}
    examples: dict[str, str] = {}
    for st, r in zip(cols["status"], cols["reason"], strict=True):
        if st == "kept":
            continue
        key = f"{st}: {r.split(':', 1)[0]}" if st == "rejected" else "failed"
        reasons[key] = reasons.get(key, 0) + 1
        examples.setdefault(key, r)
    shard_bytes = sum(s["bytes"] for s in m["shards"])
    n_kept = int(kept.sum())
    secs = np.array([s for s in cols["seconds"] if s is not None], float)

    block_totals = np.zeros(4, np.int64)
    hist = {"sdf_hand": np.zeros(len(SDF_BINS) - 1, np.int64),
            "sdf_obj": np.zeros(len(SDF_BINS) - 1, np.int64)}
    sign_methods: dict[str, int] = {}
    kept_rows = [(s, r) for s, r, st in zip(cols["shard"], cols["row"], cols["status"], strict=True)
                 if st == "kept"]
    pick = set(np.linspace(0, len(kept_rows) - 1, min(max_samples, len(kept_rows))).astype(int)
               ) if kept_rows else set()
    picked = [kept_rows[i] for i in sorted(pick)]
    by_shard: dict[int, list[int]] = {}
    for s, r in picked:
        by_shard.setdefault(s, []).append(r)
    shard_files = {s["index"]: out / s["file"] for s in m["shards"]}
    for s in m["shards"]:
        with open_shard(out / s["file"]) as f:
            ranges = validate_block_rows(f["block_rows"][:], len(f["points"]),
                                         str(out / s["file"]))
            if len(ranges):
                block_totals += (ranges[:, :, 1] - ranges[:, :, 0]).sum(axis=0)
            for a, b in f["samples/sign_method"][:]:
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
    sf = out / "scale_factors.json"
    if sf.exists():
        scale = json.loads(sf.read_text())
    result = {
        "out_dir": str(out), "dataset": m["dataset"], "split": m["split"],
        "sdfprep_version": m["sdfprep_version"], "config_hash": m["config_hash"],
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
        "bytes": {"shards": int(shard_bytes), "shards_count": len(m["shards"]),
                  "per_kept_sample": float(shard_bytes / n_kept) if n_kept else 0.0},
        "seconds_per_sample": ({"mean": float(secs.mean()), "median": float(np.median(secs)),
                                "max": float(secs.max())} if len(secs) else {}),
    }
    result["twins"] = _twin_summary(cols, kept)
    if "filter_chain" in m:
        result["filter_chain"] = m["filter_chain"]
    return result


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


def check_output(out_dir, manifest: dict | None = None) -> dict:
    """Verify an output directory: every shard opens, its hash matches the manifest, counts add
    up, every input sample appears exactly once, and nothing is left half-written.

    Returns
    -------
    dict
        {"ok": bool, "problems": [str, ...], "shards_checked": int}
    """
    out = Path(out_dir)
    m = manifest or load_manifest(out)
    problems = []
    cols = m["samples"]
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
    for s in m["shards"]:
        path = out / s["file"]
        if not path.exists():
            problems.append(f"{s['file']}: missing")
            continue
        if file_sha256(path) != s["sha256"]:
            problems.append(f"{s['file']}: sha256 does not match the manifest")
            continue
        try:
            with open_shard(path) as f:
                n = int(f.attrs["n_samples"])
                stored = [x.decode() for x in f["samples/sample_id"][:]]
                ranges = f["block_rows"][:]
                if ranges.shape[0] != n:
                    problems.append(f"{s['file']}: block rows inconsistent")
                else:
                    validate_block_rows(ranges, f["points"].shape[0], s["file"])
        except (DatasetError, OSError, KeyError) as exc:
            problems.append(f"{s['file']}: {exc}")
            continue
        rows = sorted(kept_per_shard.get(s["index"], []))
        if rows != list(range(n)):
            problems.append(f"{s['file']}: holds {n} samples, manifest lists rows {rows[:5]}...")
        manifest_ids = [i for i, st, sh in zip(ids, cols["status"], cols["shard"], strict=False)
                        if st == "kept" and sh == s["index"]]
        if sorted(manifest_ids) != sorted(stored):
            problems.append(f"{s['file']}: sample ids differ from the manifest")
    for tmp in (out / "shards").glob("*.tmp*"):
        problems.append(f"{tmp.relative_to(out)}: leftover temporary file")
    c = m["counts"]
    n_rej = sum(c["rejected"].values()) if isinstance(c["rejected"], dict) else c["rejected"]
    if c["kept"] + n_rej + c["failed"] != c["total"] or c["total"] != len(ids):
        problems.append("manifest counts do not add up")
    return {"ok": not problems, "problems": problems, "shards_checked": len(m["shards"])}


def plot_stats(stats: dict, path) -> None:
    """Write a PNG with the SDF histograms and the per-sample scale distribution."""
    from ._optional import require

    require("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = stats["sdf_histogram"]
    edges = np.asarray(h["bin_edges_m"]) * 1e3
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for name in ("sdf_hand", "sdf_obj"):
        axes[0].stairs(h[name], edges, label=name)
    axes[0].set_xlabel("signed distance (mm), negative inside; tails clipped to the end bins")
    axes[0].set_ylabel(f"points ({h['from_samples']} samples)")
    axes[0].legend()
    counts = stats["counts"]
    labels = ["kept"] + list(stats["reasons"])
    values = [counts["kept"]] + list(stats["reasons"].values())
    axes[1].barh(labels, values)
    axes[1].set_xlabel("samples")
    sf = stats.get("scale", {}).get("scale_factor")
    fig.suptitle(f"{stats['dataset']} {stats['split']}: scale factor "
                 f"{sf:.4f}" if sf else f"{stats['dataset']} {stats['split']}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
