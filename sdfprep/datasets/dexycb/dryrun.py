"""The DexYCB dry run: the filter chain counted without sampling, and id-list export.

:func:`count_filters` runs, per sample, the filters a build applies, in the build's order:
hand side (``meta.yml``), valid frame (the labels file), contact. The contact decision is
the build's own (:meth:`sdfprep.geometry.contact.ContactDistances.in_contact` on the same
wrist-frame meshes), so the dry run keeps exactly the samples a build keeps up to its
contact filter, for either rule and any threshold. :func:`export_id_list` writes kept ids
as AlignSDF/gSDF JSON lists.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..._files import atomic_write_json
from ...errors import ConfigError, SdfprepError
from ...filters import Rejection, implausible_hand, reason_key
from ...geometry.contact import in_contact
from .config import CONTACT_RULES, CONTACT_THRESHOLD
from .reader import DexYCBReader

logger = logging.getLogger(__name__)


@dataclass
class SampleStatus:
    """Outcome of the filter chain for one sample.

    status : {"kept", "side", "invalid_frame", "no_contact", "error"}
        "kept" or the :class:`~sdfprep.filters.Rejection` key a build records.
        The first filter that removed it ("kept" if none did).
    mesh_distance, vertex_distance : float
        Metres (:class:`~sdfprep.geometry.contact.ContactDistances`: the mesh distance is 0
        for overlapping solids); NaN when the sample was removed before the contact test.
    """

    sample_id: str
    status: str
    reason: str
    mano_side: str = ""
    mesh_distance: float = math.nan
    vertex_distance: float = math.nan


@dataclass
class FilterCounts:
    """The chain of counts of a dry run (see :func:`count_filters`).

    Attributes
    ----------
    split : str
    contact_rule : str
    threshold : float, metres
    sides : tuple of str
    raw : int
        Samples in the official split.
    after_side : int
        ... whose hand side is in ``sides``.
    after_valid : int
        ... that are also valid frames (hand annotated).
    after_contact : int
        ... whose hand-object distance (by ``contact_rule``) is <= ``threshold``.
    errors : int
        Samples whose files could not be read (status "error"; not kept).
    samples : list of SampleStatus
        One per sample, in toolkit order.
    """

    split: str
    contact_rule: str
    threshold: float
    sides: tuple[str, ...]
    raw: int = 0
    after_side: int = 0
    after_valid: int = 0
    after_plausible: int = 0
    after_contact: int = 0
    errors: int = 0
    samples: list[SampleStatus] = field(default_factory=list)

    @property
    def kept_ids(self) -> list[str]:
        return [s.sample_id for s in self.samples if s.status == "kept"]

    def chain(self) -> list[tuple[str, int]]:
        """``[(step, count), ...]`` in filter order, for printing."""
        sides = "+".join(self.sides)
        plausible = [("plausible hand annotation", self.after_plausible)] if (
            self.after_plausible != self.after_valid) else []
        return [("split", self.raw), (f"{sides} hand", self.after_side),
                ("valid frame", self.after_valid), *plausible,
                (f"contact ({self.contact_rule} <= {self.threshold * 1000:g} mm)",
                 self.after_contact)]

    def kept_ids_under(self, contact_rule: str, threshold: float | None = None) -> list[str]:
        """Ids kept under another rule/threshold, from the recorded distances (no recompute)."""
        if contact_rule not in CONTACT_RULES:
            raise ConfigError(f"contact_rule must be one of {CONTACT_RULES}, got {contact_rule!r}")
        thr = self.threshold if threshold is None else float(threshold)
        return [s.sample_id for s in self.samples if s.status in ("kept", "no_contact")
                and in_contact(contact_rule, s.mesh_distance, s.vertex_distance, thr)]

    def as_dict(self, with_samples: bool = False) -> dict:
        d = {"split": self.split, "contact_rule": self.contact_rule,
             "threshold": self.threshold, "sides": list(self.sides), "raw": self.raw,
             "after_side": self.after_side, "after_valid": self.after_valid,
             "after_contact": self.after_contact, "errors": self.errors}
        if with_samples:
            d["samples"] = [asdict(s) for s in self.samples]
        return d


def evaluate_sample(reader: DexYCBReader, sample_id, contact_rule: str = "vertex",
                    threshold: float = CONTACT_THRESHOLD,
                    plausibility: bool = True) -> SampleStatus:
    """The filter chain for one sample (side, validity, contact), without its image.

    Parameters
    ----------
    reader : DexYCBReader
    sample_id : str
        8-digit toolkit index of ``reader``'s split.
    contact_rule : {"mesh", "vertex"}
    threshold : float
        Metres.

    Returns
    -------
    SampleStatus
        Both contact distances are recorded when the sample reaches the contact test.
    """
    ref = reader.ref(sample_id)
    # the build's own prefilters (hand side, invalid frame), as a build applies them
    why = reader.prefilter(ref)
    if why is not None:
        return SampleStatus(ref.sample_id, reason_key(why), why.split(":", 1)[1].strip(),
                            ref.mano_side)
    labels = reader.read_labels(ref)
    # the build's plausibility filter: the label's wrist against the pose_m forward pass
    why = (implausible_hand(reader.dataset, reader.wrist_discrepancy(ref, labels))
           if plausibility else None)
    if why is not None:
        return SampleStatus(ref.sample_id, Rejection.IMPLAUSIBLE_HAND.value, why, ref.mano_side)
    d = reader.hand_object_distances(ref, labels)
    ok = d.in_contact(contact_rule, threshold)
    reason = "ok" if ok else (f"{contact_rule} distance {d.distance(contact_rule) * 1000:.2f} "
                              f"mm > {threshold * 1000:.2f} mm")
    return SampleStatus(ref.sample_id, "kept" if ok else Rejection.NO_CONTACT.value, reason,
                        ref.mano_side,
                        d.mesh_distance, d.vertex_distance)

def _evaluate_chunk(reader: DexYCBReader, ids: Sequence[str], rule: str, threshold: float,
                    on_error: str, plausibility: bool = True) -> list[SampleStatus]:
    out = []
    for sid in ids:
        try:
            out.append(evaluate_sample(reader, sid, rule, threshold, plausibility))
        except SdfprepError as exc:
            if on_error == "raise":
                raise
            logger.warning("dry run: %s", exc)
            out.append(SampleStatus(f"{int(sid):08d}", "error", str(exc)))
    return out


def _worker_init():
    from ...threads import pin_threads

    pin_threads(1)


def count_filters(reader: DexYCBReader, contact_rule: str = "vertex",
                  threshold: float = CONTACT_THRESHOLD, workers: int = 1,
                  sample_ids: Iterable[str] | None = None, on_error: str = "record",
                  chunk_size: int = 256, plausibility: bool = True) -> FilterCounts:
    """Dry run: the split's size and the count after each filter, without sampling.

    Filters in order: hand side in ``reader.config.sides`` (from ``meta.yml``); valid frame
    (:meth:`DexYCBReader.frame_validity`); contact: keep when the hand-object distance is
    ``<= threshold`` metres, by ``contact_rule`` ``"mesh"`` (python-fcl mesh-to-mesh, 0 when
    one solid contains the other: the paper's definition; default) or ``"vertex"`` (KD-tree
    vertex-to-vertex, what the released id lists used). The decision is the build's
    (:func:`sdfprep.geometry.contact.in_contact` on
    :meth:`DexYCBReader.hand_object_distances`), so ``after_contact`` is what a build with
    the same rule and threshold keeps up to its contact filter. Both distances are recorded
    for every sample that reaches the contact test, whatever the rule.

    Parameters
    ----------
    reader : DexYCBReader
    contact_rule : {"mesh", "vertex"}
    threshold : float
        Metres (default 0.005).
    workers : int
        Processes (>1 uses a spawn pool; each loads the shared MANO/YCB models once).
    sample_ids : iterable of str, optional
        Restrict to these ids (default: the whole split).
    on_error : {"record", "raise"}
        A sample whose files are missing/corrupt is recorded with status "error" (and a
        warning logged), or the error is raised.
    chunk_size : int
        Samples per task for workers > 1.

    Returns
    -------
    FilterCounts
    """
    if contact_rule not in CONTACT_RULES:
        raise ConfigError(f"contact_rule must be one of {CONTACT_RULES}, got {contact_rule!r}")
    try:
        threshold = float(threshold)
    except (TypeError, ValueError):
        raise ConfigError(
            f"contact threshold must be a number (metres), got {threshold!r}") from None
    if not (threshold >= 0 and math.isfinite(threshold)):
        raise ConfigError(f"contact threshold must be a finite distance >= 0 m, got {threshold}")
    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    if on_error not in ("record", "raise"):
        raise ConfigError(f"on_error must be 'record' or 'raise', got {on_error!r}")
    ids = reader.sample_ids() if sample_ids is None else [str(s) for s in sample_ids]
    if workers == 1 or len(ids) <= chunk_size:
        statuses = _evaluate_chunk(reader, ids, contact_rule, threshold, on_error,
                                   plausibility)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        chunks = [ids[i:i + chunk_size] for i in range(0, len(ids), chunk_size)]
        statuses = []
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                 initializer=_worker_init) as pool:
            futs = [pool.submit(_evaluate_chunk, reader, c, contact_rule, threshold, on_error,
                                plausibility)
                    for c in chunks]
            for fu in futs:
                statuses.extend(fu.result())
    fc = FilterCounts(reader.split, contact_rule, threshold, tuple(reader.config.sides),
                      samples=statuses)
    fc.raw = len(statuses)
    by = {}
    for s in statuses:
        by[s.status] = by.get(s.status, 0) + 1
    fc.errors = by.get("error", 0)
    fc.after_side = fc.raw - by.get(Rejection.SIDE.value, 0)
    fc.after_valid = fc.after_side - by.get(Rejection.INVALID_FRAME.value, 0) - fc.errors
    fc.after_plausible = fc.after_valid - by.get(Rejection.IMPLAUSIBLE_HAND.value, 0)
    fc.after_contact = by.get("kept", 0)
    logger.info("DexYCB %s dry run: %s", reader.split,
                ", ".join(f"{k} {v}" for k, v in fc.chain()))
    return fc


def export_id_list(ids: Iterable, path: str | os.PathLike) -> Path:
    """Write sample ids as a JSON list of 8-digit zero-padded toolkit indices
    (``["00000000", "00000005", ...]``, the AlignSDF/gSDF split-file format).

    Parameters
    ----------
    ids : iterable of str or int
        Toolkit indices (``"12"``, ``12`` and ``"00000012"`` are the same sample). Order is
        kept; duplicates are an error.

    Returns
    -------
    Path
        The written file (written atomically).
    """
    out = []
    for x in ids:
        try:
            i = int(x)
        except (TypeError, ValueError):
            raise ConfigError(f"not a DexYCB sample id: {x!r}") from None
        if i < 0 or i > 99_999_999:
            raise ConfigError(f"DexYCB sample index out of range: {x!r}")
        out.append(f"{i:08d}")
    if len(set(out)) != len(out):
        raise ConfigError("id list has duplicates")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, out)
    return path


__all__ = ["FilterCounts", "SampleStatus", "count_filters", "evaluate_sample", "export_id_list"]
