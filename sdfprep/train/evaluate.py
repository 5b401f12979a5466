"""``sdfprep evaluate``: the AlignSDF metrics of a directory of reconstructed meshes.

Inputs, per kept sample of the test build (manifest order):

* ``MESHES/<id>_hand.ply`` and ``MESHES/<id>_obj.ply`` (or ``.obj``; names from
  :func:`sdfprep.train.reconstruct.mesh_filename`): the predicted meshes, metres, **camera
  frame** (what :func:`~sdfprep.train.reconstruct.write_reconstruction` writes);
* ``MESHES/<id>_pred.json`` (optional, :func:`~sdfprep.train.reconstruct.write_prediction`):
  predicted ``joints_cam`` (21, 3) and ``object_translation_wrist`` (3,), metres. Without it
  Hje and Ote are skipped for that sample (noted);
* the build's stored ground truth: ``joints_cam``, ``wrist_cam``,
  ``object_translation_wrist`` (``docs/format.md``);
* the ground-truth meshes, which a build does not store: ``ground_truth`` is a directory of
  ``<id>_hand.ply`` / ``<id>_obj.ply`` (same names, camera frame, metres) or a dataset reader
  (anything with ``load(sample_id, with_image=False)`` returning a
  :class:`~sdfprep.datasets.HandObjectSample`: the very meshes the build sampled). Without
  it Hse, Hve and Ose are skipped (noted).

The metric definitions are in :mod:`sdfprep.train.metrics` and ``docs/train.md``.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DatasetError, MeshError
from ..tolerances import GT_WRIST_MAX_DISTANCE_M, METRIC_SURFACE_POINTS, METRIC_VOXEL_SIZE_M
from . import metrics as M
from . import protocols as P
from .reconstruct import MESH_FORMATS, PARTS, find_mesh_file, read_prediction

log = logging.getLogger(__name__)

#: The summary: (key in a sample row, paper name, unit, statistic the paper reports).
#: Cr and the collision ratio are percentages of the samples with both predicted meshes.
SUMMARY = (
    ("hse_cm2", "Hse", "cm^2", "median"),
    ("hve_cm2", "Hve", "cm^2", "median"),
    ("ose_cm2", "Ose", "cm^2", "median"),
    ("fscore_hand_1mm", "F@1mm hand", "-", "mean"),
    ("fscore_hand_5mm", "F@5mm hand", "-", "mean"),
    ("fscore_obj_5mm", "F@5mm obj", "-", "mean"),
    ("fscore_obj_10mm", "F@10mm obj", "-", "mean"),
    ("hje_cm", "Hje", "cm", "mean"),
    ("ote_cm", "Ote", "cm", "mean"),
    ("contact", "Cr", "%", "mean"),
    ("pd_cm", "Pd", "cm", "mean"),
    ("iv_cm3", "Iv", "cm^3", "mean"),
    ("collision", "collision", "%", "mean"),
)
_PERCENT = {"contact", "collision"}
_MESH_NAME = re.compile(r"^([0-9]{8})_(hand|obj)\.(" + "|".join(MESH_FORMATS) + r")$")


def _build_targets(build_dir) -> tuple[object, list[dict]]:
    """The build's index and, per kept sample, its stored ground truth (float64 metres)."""
    from sdfprep.store import ShardReader, resolve_source

    index = resolve_source(build_dir)
    reader = ShardReader(index.shard_paths)
    rows = []
    try:
        for sid, k, r in zip(index.sample_id, index.shard, index.row, strict=True):
            meta = reader.meta(int(k))
            rows.append({
                "sample_id": sid,
                "joints_cam": np.asarray(meta["joints_cam"][r], np.float64),
                "wrist_cam": np.asarray(meta["wrist_cam"][r], np.float64),
                "object_translation_wrist": np.asarray(meta["object_translation_wrist"][r],
                                                       np.float64),
                "object_transform": np.asarray(meta["object_transform"][r], np.float64),
                # builds made before the rest box was stored lack it (gSDF's DexYCB Ote
                # then takes it from the ground-truth object mesh)
                "object_rest_box": (np.asarray(meta["object_rest_box"][r], np.float64)
                                    if "object_rest_box" in meta else None),
                "dataset": str(index.dataset),
            })
    finally:
        reader.close()
    return index, rows


def _check_ground_truth(ground_truth):
    if ground_truth is None:
        return None
    if isinstance(ground_truth, (str, os.PathLike)):
        p = Path(ground_truth)
        if not p.is_dir():
            raise ConfigError(f"{p}: ground-truth mesh directory not found")
        return p
    if callable(getattr(ground_truth, "load", None)):
        return ground_truth
    raise ConfigError("ground_truth must be a directory of meshes or a dataset reader (with "
                      f"load(sample_id, with_image=False)), got {type(ground_truth).__name__}")


def _load_mesh(path: Path):
    from ..io_mesh import load_mesh_file

    return load_mesh_file(path)


def _ground_truth_meshes(gt, sample_id: str) -> dict:
    """``{"hand": (v, f) or None, "obj": (v, f) or None}`` of one sample, camera frame."""
    if isinstance(gt, Path):
        out = {}
        for part in PARTS:
            path = find_mesh_file(gt, sample_id, part)
            out[part] = _load_mesh(path) if path is not None else None
        return out
    s = gt.load(sample_id, with_image=False)
    if str(s.sample_id) != sample_id:
        raise DatasetError(f"ground-truth reader returned sample {s.sample_id!r} for "
                           f"{sample_id!r}")
    return {"hand": (np.asarray(s.hand_vertices, np.float64), np.asarray(s.hand_faces)),
            "obj": (np.asarray(s.object_vertices, np.float64), np.asarray(s.object_faces))}


def _check_gt_frame(hand, wrist_cam: np.ndarray, sample_id: str, gt) -> None:
    """The ground-truth hand must lie at the build's wrist (same frame and sample)."""
    d = float(np.linalg.norm(np.asarray(hand[0], np.float64) - wrist_cam, axis=1).min())
    if d > GT_WRIST_MAX_DISTANCE_M:
        raise DatasetError(
            f"sample {sample_id}: the ground-truth hand ({gt}) is {d * 100:.1f} cm from the "
            f"build's wrist (more than {GT_WRIST_MAX_DISTANCE_M * 100:.0f} cm): it is not in "
            "the build's camera frame (OpenCV axes, metres; ObMan's raw frame has y and z "
            "flipped) or belongs to another sample or split")


def evaluate_sample(sample_id: str, meshes_dir, targets: dict, ground_truth=None, *,
                    n_points: int = METRIC_SURFACE_POINTS, seed: int = 0,
                    voxel_size: float = METRIC_VOXEL_SIZE_M, workers: int = 1,
                    protocol="sdfprep") -> dict:
    """Every metric of one sample that its inputs allow.

    Parameters
    ----------
    sample_id : str
    meshes_dir : path
        The predicted meshes and ``<id>_pred.json``.
    targets : dict
        The build's stored ``joints_cam`` (21, 3), ``wrist_cam`` (3,),
        ``object_translation_wrist`` (3,), ``object_transform`` (4, 4) and
        ``object_rest_box`` ((2, 3) or None) of the sample, metres, and its ``dataset``.
    ground_truth : Path, reader or None
        As in :func:`evaluate_meshes`.
    n_points, seed, voxel_size, workers, protocol
        As in :func:`evaluate_meshes`.

    Returns
    -------
    dict
        ``sample_id``; ``hse_cm2``, ``hve_cm2``, ``ose_cm2``, the four F-scores
        (``fscore_hand_1mm``, ...), ``hje_cm``, ``ote_cm``,
        ``pd_cm``, ``iv_cm3`` (float or None when not computable), ``contact``,
        ``collision`` (bool or None); ``hand_scale`` (the Hse fit's scale) ; ``hand_mesh``,
        ``obj_mesh`` (a predicted mesh file was found); ``notes`` (why a metric is missing).

    Raises
    ------
    DatasetError
        A ground-truth hand that is not at the build's wrist (wrong frame), unreadable
        prediction files.
    """
    row = {"sample_id": sample_id, **{key: None for key, *_ in SUMMARY}, "hand_scale": None,
           "notes": []}
    notes = row["notes"]
    proto = P.get_protocol(protocol)
    rest_box = targets.get("object_rest_box")
    pred = {}
    for part in PARTS:
        path = find_mesh_file(meshes_dir, sample_id, part)
        row[f"{part}_mesh"] = path is not None
        if path is None:
            pred[part] = None
            notes.append(f"no predicted {part} mesh")
            continue
        try:
            pred[part] = _load_mesh(path)
        except MeshError as exc:
            pred[part] = None
            notes.append(f"unusable predicted {part} mesh: {exc}")

    if ground_truth is not None and pred["hand"] is not None:
        gt = _ground_truth_meshes(ground_truth, sample_id)
        if gt["hand"] is None:
            notes.append("no ground-truth hand mesh: Hse, Hve, Ose skipped")
        else:
            _check_gt_frame(gt["hand"], targets["wrist_cam"], sample_id, ground_truth)
            with_obj = pred["obj"] is not None and gt["obj"] is not None
            if pred["obj"] is not None and gt["obj"] is None:
                notes.append("no ground-truth object mesh: Ose skipped")
            try:
                row.update(P.shape_metrics(pred["hand"], gt["hand"],
                                           pred["obj"] if with_obj else None,
                                           gt["obj"] if with_obj else None, protocol=proto,
                                           n_points=n_points, seed=seed, workers=workers))
            except MeshError as exc:
                notes.append(f"shape errors not computable: {exc}")
        if rest_box is None and gt["obj"] is not None:
            rest_box = P.rest_box(gt["obj"][0], targets["object_transform"])

    p = read_prediction(meshes_dir, sample_id)
    if "joints_cam" in p:
        row["hje_cm"] = P.joint_error(p["joints_cam"], targets["joints_cam"], proto)
    else:
        notes.append("no predicted joints (<id>_pred.json joints_cam): Hje skipped")
    centre = P.object_centre_wrist(
        proto, dataset=targets.get("dataset", ""),
        centroid_wrist=targets["object_translation_wrist"],
        object_transform=targets.get("object_transform"), wrist_cam=targets["wrist_cam"],
        object_rest_box=rest_box) if "object_translation_wrist" in p else None
    if centre is not None:
        row["ote_cm"] = M.object_translation_error(p["object_translation_wrist"], centre)
    elif "object_translation_wrist" in p:
        notes.append("Ote skipped: gSDF's DexYCB centre is the posed centre of the object's "
                     "rest-frame box, which this build does not store (object_rest_box: "
                     "rebuild) and no ground-truth object mesh was given (--gt or the "
                     "dataset roots)")
    else:
        notes.append("no predicted object translation (<id>_pred.json "
                     "object_translation_wrist): Ote skipped")

    if pred["hand"] is not None and pred["obj"] is not None:
        try:
            it = P.interaction(*pred["hand"], *pred["obj"], protocol=proto,
                               voxel_size=voxel_size)
        except MeshError as exc:
            notes.append(f"interaction metrics not computable: {exc}")
        else:
            row.update(pd_cm=it.pd_cm, contact=it.contact, iv_cm3=it.iv_cm3,
                       collision=it.collision)
    return row


def _evaluate_task(args) -> dict:
    sid, meshes_dir, targets, gt, kw = args
    return evaluate_sample(sid, meshes_dir, targets, gt, **kw)


def summarise(rows: list[dict]) -> dict:
    """The summary of per-sample rows: per metric its paper statistic, mean, median, count.

    Returns
    -------
    dict
        ``{key: {"name", "unit", "statistic", "value", "mean", "median", "n", "missing"}}``
        for each metric of :data:`SUMMARY`; ``value`` is the statistic the paper reports
        (None when no sample has the metric). Cr and the collision ratio are percentages.
    """
    out = {}
    for key, name, unit, stat in SUMMARY:
        vals = np.array([float(r[key]) for r in rows if r.get(key) is not None], np.float64)
        if key in _PERCENT:
            vals = vals * 100.0
        mean = float(vals.mean()) if len(vals) else None
        median = float(np.median(vals)) if len(vals) else None
        out[key] = {"name": name, "unit": unit, "statistic": stat,
                    "value": mean if stat == "mean" else median, "mean": mean,
                    "median": median, "n": int(len(vals)), "missing": len(rows) - len(vals)}
    return out


def evaluate_meshes(meshes_dir, build_dir, *, ground_truth=None,
                    n_points: int = METRIC_SURFACE_POINTS, seed: int = 0,
                    voxel_size: float = METRIC_VOXEL_SIZE_M, sample_ids=None,
                    limit: int | None = None, workers: int = 1,
                    progress: Callable[[int, int], None] | None = None,
                    protocol="sdfprep") -> dict:
    """The AlignSDF metrics (and gSDF's F-scores) of reconstructed meshes against a build.

    Parameters
    ----------
    meshes_dir : path
        Predicted ``<id>_hand.ply`` / ``<id>_obj.ply`` (or ``.obj``), camera frame, metres,
        and optional ``<id>_pred.json`` (predicted joints and object translation).
    build_dir : path
        The sdfprep build of the evaluated split (its stored joints, wrist, object
        translation).
    ground_truth : path or reader, optional
        Ground-truth meshes: a directory with the same file names (camera frame, metres), or
        a dataset reader over the build's dataset and split. None: Hse, Hve, Ose skipped.
    n_points : int
        Points per mesh for the chamfer distances (30,000).
    seed : int
        Surface-sampling seed (the same for every sample).
    voxel_size : float
        Iv voxel edge, metres (0.005).
    sample_ids : sequence of str, optional
        Evaluate only these kept samples (default: all, manifest order).
    limit : int, optional
        Only the first ``limit`` of them.
    workers : int
        Processes (spawned, one native thread each); 1 evaluates in this process.
    progress : callable, optional
        ``progress(done, total)`` after each sample.
    protocol : str or Protocol
        Whose conventions the metrics follow (:data:`sdfprep.train.protocols.PROTOCOLS`):
        ``"sdfprep"`` (default), ``"alignsdf"`` or ``"gsdf"``.

    Returns
    -------
    dict
        ``meshes_dir``, ``build_dir``, ``dataset``, ``split``, ``settings`` (points, seed,
        voxel size, ground truth, protocol), ``units``, ``samples`` (one row per sample, see
        :func:`evaluate_sample`), ``summary`` (:func:`summarise`) and ``notes``.

    Raises
    ------
    ConfigError
        Invalid settings or unknown sample ids.
    DatasetError
        An unreadable build, no prediction for any evaluated sample (wrong directory),
        ground-truth meshes in another frame.
    """
    meshes_dir = Path(meshes_dir)
    if not meshes_dir.is_dir():
        raise ConfigError(f"{meshes_dir}: meshes directory not found")
    if isinstance(n_points, bool) or int(n_points) != n_points or n_points < 1:
        raise ConfigError(f"n_points must be a positive integer, got {n_points!r}")
    if not (isinstance(voxel_size, (int, float)) and math.isfinite(voxel_size)
            and voxel_size > 0):
        raise ConfigError(f"voxel_size must be > 0 (metres), got {voxel_size!r}")
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    proto = P.get_protocol(protocol)
    gt = _check_ground_truth(ground_truth)
    index, targets = _build_targets(build_dir)
    by_id = {t["sample_id"]: t for t in targets}
    if sample_ids is not None:
        unknown = [s for s in sample_ids if str(s) not in by_id]
        if unknown:
            raise ConfigError(f"{build_dir}: not kept samples of the build: {unknown[:5]}")
        targets = [by_id[str(s)] for s in sample_ids]
    if limit is not None:
        targets = targets[:max(0, int(limit))]

    notes = []
    present = set()
    for name in os.listdir(meshes_dir):
        m = _MESH_NAME.match(name)
        if m:
            present.add(m.group(1))
    stray = sorted(present - set(by_id))
    if stray:
        notes.append(f"{len(stray)} mesh file id(s) in {meshes_dir} are not kept samples of "
                     f"the build (ignored), e.g. {stray[:3]}")
    have_pred = [t for t in targets if t["sample_id"] in present
                 or (meshes_dir / f"{t['sample_id']}_pred.json").is_file()]
    if targets and not have_pred:
        raise DatasetError(f"{meshes_dir}: no predicted mesh or <id>_pred.json for any of the "
                           f"{len(targets)} evaluated samples of {build_dir}; wrong directory?")
    if gt is None:
        notes.append("no ground-truth meshes given: Hse, Hve, Ose and the F-scores are not "
                     "computed")
    if proto.rotation_fit == "none":
        notes.append(f"protocol {proto.name}: no Hve (its evaluation aligns nothing)")

    kw = {"n_points": int(n_points), "seed": int(seed), "voxel_size": float(voxel_size),
          "protocol": proto}
    tasks = [(t["sample_id"], str(meshes_dir), t, gt, kw) for t in targets]
    rows: list[dict] = []
    if workers == 1 or len(tasks) <= 1:
        for task in tasks:
            rows.append(_evaluate_task(task))
            if progress is not None:
                progress(len(rows), len(tasks))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from ..threads import pin_threads

        with ProcessPoolExecutor(int(workers), mp_context=mp.get_context("spawn"),
                                 initializer=pin_threads, initargs=(1,)) as pool:
            for row in pool.map(_evaluate_task, tasks, chunksize=4):
                rows.append(row)
                if progress is not None:
                    progress(len(rows), len(tasks))
    summary = summarise(rows)
    log.info("evaluated %d samples of %s %s: %s", len(rows), index.dataset, index.split,
             ", ".join(f"{v['name']} {v['value']:.4g}" for v in summary.values()
                       if v["value"] is not None))
    return {
        "meshes_dir": str(meshes_dir), "build_dir": str(build_dir),
        "dataset": index.dataset, "split": index.split,
        "settings": {"n_points": int(n_points), "seed": int(seed),
                     "voxel_size_m": float(voxel_size), "protocol": proto.name,
                     "ground_truth": (str(gt) if isinstance(gt, Path) else
                                      (repr(gt) if gt is not None else None))},
        "units": {key: ("true/false per sample, % of samples in the summary"
                        if key in _PERCENT else unit) for key, _, unit, _ in SUMMARY},
        "samples": [_jsonable_row(r) for r in rows],
        "summary": summary,
        "notes": notes,
    }


def _jsonable_row(row: dict) -> dict:
    out = {}
    for k, v in row.items():
        if isinstance(v, (np.floating, float)):
            v = float(v) if math.isfinite(v) else None
        elif isinstance(v, np.bool_):
            v = bool(v)
        out[k] = v
    return out
