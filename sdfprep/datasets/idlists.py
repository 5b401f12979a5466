"""Published sample-id lists (AlignSDF, gSDF, plain text) and restricting a split to one.

The training sets of AlignSDF and gSDF are defined by id lists shipped with their code; a
build reproduces one by reading the list (:func:`read_id_list`) and keeping those of its
split's ids that the list names (:func:`restrict_ids`). The forms read (``form`` of
:class:`IdList`):

* ``alignsdf_train``: a JSON object ``{"<dataset>": {}, "train": ["00027414", ...]}``,
  AlignSDF's ``experiments/splits/obman_80k.json`` (87,190 ids), ``obman_30k.json``
  (30,000) and ``dexycb_140k.json`` (148,414);
* ``alignsdf_filenames``: a JSON object ``{"filenames": ["data/<dataset>/<split>/rgb/<id>.jpg",
  ...]}``, AlignSDF's test lists ``input/obman.json`` (6,285) and ``input/dexycb.json``
  (29,464);
* ``gsdf_split``: a JSON list ``["00000000", ...]``, gSDF's ``datasets/obman/splits/*.json``
  and ``datasets/dexycb/splits/*.json`` (e.g. ``train_87k.json``, ``train_s0_29k.json``);
* ``text``: one id per line, ``#`` starts a comment, blank lines are skipped.

(zerchen/AlignSDF@a944dd0, zerchen/gSDF@05101b5.) Ids are 8 ASCII digits: ObMan's frame
stems and DexYCB's toolkit indices (what sdfprep's readers call sample ids). ``gsdf_split``
and ``text`` files may instead hold gSDF's DexYCB keys ``<subject>_<sequence>_<serial>_<frame>``
(e.g. ``1_20200709_141754_836212060125_0``: subject number, sequence directory, camera
serial, frame without padding; the names gSDF gives its ``sdf_data/norm/*.npz`` and mesh
files, ``preprocess/cocoify_dexycb.py``); :func:`resolve_dexycb_keys` maps them to toolkit
indices with the split's index.

Id lists are untrusted input: a file larger than :data:`ID_LIST_MAX_BYTES` is refused
before it is read, every entry must match its pattern exactly, and duplicates are an error
unless asked for; every refusal is a :class:`~sdfprep.errors.ConfigError` (the list is an
option's value) that names the file and the first bad entry.

For the CLI (``--ids FILE``)::

    listed = read_id_list(path)
    if listed.kind == "dexycb_key":
        listed, unknown_keys = resolve_dexycb_keys(listed, reader.index())
    ids, missing = restrict_ids(reader.sample_ids(), listed, dataset=reader.dataset)
    # build `ids`; report `missing` (and `unknown_keys`); hash listed.digest() and record
    # listed.describe() in the manifest
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .._files import read_bounded
from .._records import parse_json
from ..errors import ConfigError
from .dexycb.splits import SUBJECTS, SplitIndex

logger = logging.getLogger(__name__)

#: Largest id-list file read (bytes); the largest published list (AlignSDF's
#: ``dexycb_140k.json``) is 2.4 MB.
ID_LIST_MAX_BYTES = 64 << 20

#: Values of :attr:`IdList.form`.
ID_LIST_FORMS = ("alignsdf_train", "alignsdf_filenames", "gsdf_split", "text")
#: Values of :attr:`IdList.kind`.
ID_KINDS = ("sample_id", "dexycb_key")

_SAMPLE_ID = re.compile(r"[0-9]{8}", re.ASCII)
_DEXYCB_KEY = re.compile(
    r"(?P<subject>10|[1-9])_(?P<sequence>[0-9]{8}_[0-9]{6})_(?P<serial>[0-9]{12})_"
    r"(?P<frame>0|[1-9][0-9]{0,5})", re.ASCII)
_FILENAME = re.compile(
    r"data/(?P<dataset>[A-Za-z0-9_\-]+)/(?P<split>[A-Za-z0-9_\-]+)/rgb/(?P<id>[0-9]{8})\.jpg",
    re.ASCII)
#: gSDF's subject number (``int(subject_dir.split('-')[-1])``) -> subject directory.
_SUBJECT_BY_NUMBER = {int(name.rsplit("-", 1)[1]): name for name in SUBJECTS}


@dataclass(frozen=True)
class IdList:
    """The ids of one id-list file.

    Attributes
    ----------
    ids : tuple of str
        The ids in file order, each once (the first occurrence when duplicates were
        allowed). 8-digit sample ids, or gSDF DexYCB keys when ``kind == "dexycb_key"``.
    form : str
        One of :data:`ID_LIST_FORMS` (see the module doc).
    kind : {"sample_id", "dexycb_key"}
    path : str
        The file read.
    dataset : str or None
        The dataset the file names, when it names one: the key beside ``train`` of an
        AlignSDF split (``"obman"``, ``"dexycb"``) or the ``data/<dataset>/`` of its
        file names; None otherwise.
    split : str or None
        The ``<split>`` of ``alignsdf_filenames`` entries (``"test"``); None otherwise.
    duplicates : tuple of str
        Ids listed more than once (each once, in order of first repetition); empty unless
        read with ``allow_duplicates=True``.
    """

    ids: tuple[str, ...]
    form: str
    kind: str
    path: str
    dataset: str | None = None
    split: str | None = None
    duplicates: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self):
        return iter(self.ids)

    def digest(self) -> str:
        """SHA-256 (hex) of the sorted ids, one per line: the same for every file listing
        the same set, whatever its form and order (a restricted build follows the reader's
        order, so only the set matters). For a build's configuration hash."""
        return hashlib.sha256("\n".join(sorted(self.ids)).encode("ascii")).hexdigest()

    def describe(self) -> dict:
        """JSON-serialisable summary for a manifest: path, form, kind, count, sha256,
        dataset, split, duplicates (count)."""
        return {"path": self.path, "form": self.form, "kind": self.kind, "count": len(self.ids),
                "sha256": self.digest(), "dataset": self.dataset, "split": self.split,
                "duplicates": len(self.duplicates)}


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _read_bounded(path: Path) -> str:
    data = read_bounded(path, ID_LIST_MAX_BYTES, "id list")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: id list is not UTF-8 text (byte {exc.start})") from None


def _parse_json(path: Path, text: str):
    """The id list's JSON through sdfprep's one bounded reader
    (:func:`sdfprep._records.parse_json`: nesting depth checked before parsing, no key twice,
    no NaN / Infinity); ConfigError naming the file."""
    return parse_json(text.encode("utf-8"), str(path), what="id list", constants=False,
                      error=ConfigError)


def _classify(path: Path, entries: Sequence, pos: Callable[[int], str],
              allow_keys: bool) -> tuple[list, str]:
    """Check every entry against the id pattern (or, when allowed, all against the DexYCB
    key pattern); return the entries and their kind. ``pos(k)`` names entry k."""
    if not entries:
        raise ConfigError(f"{path}: id list holds no ids")
    kind = None
    for k, e in enumerate(entries):
        if not isinstance(e, str):
            raise ConfigError(f"{path}: {pos(k)}: {_show(e)} is a {type(e).__name__}, ids must "
                              "be strings")
        if _SAMPLE_ID.fullmatch(e):
            this = "sample_id"
        elif allow_keys and _DEXYCB_KEY.fullmatch(e):
            this = "dexycb_key"
        else:
            want = ("an 8-digit sample id or a gSDF DexYCB key "
                    "<subject>_<YYYYMMDD>_<HHMMSS>_<serial>_<frame>" if allow_keys
                    else "an 8-digit sample id")
            raise ConfigError(f"{path}: {pos(k)}: {_show(e)} is not {want}")
        if kind is None:
            kind = this
        elif this != kind:
            raise ConfigError(f"{path}: {pos(k)}: {_show(e)} is a {this} but the list's first "
                              f"entry is a {kind}; one kind per list")
    return list(entries), kind


def _dedupe(path: Path, ids: list[str], pos: Callable[[int], str],
            allow: bool) -> tuple[tuple, tuple]:
    seen: dict[str, int] = {}
    out, dups = [], []
    for k, i in enumerate(ids):
        if i in seen:
            if not allow:
                n = len(ids) - len(set(ids))
                raise ConfigError(f"{path}: {pos(k)}: {i!r} repeats {pos(seen[i])} ({n} "
                                  "repeated entries in all)")
            if i not in dups:
                dups.append(i)
            continue
        seen[i] = k
        out.append(i)
    if dups:
        logger.warning("%s: %d ids listed more than once (first: %s); each kept once", path,
                       len(dups), dups[0])
    return tuple(out), tuple(dups)


def read_id_list(path: str | os.PathLike, *, allow_duplicates: bool = False) -> IdList:
    """Read a published or hand-written id list (the forms of the module doc).

    The form is detected from the content: a JSON object with ``train`` (AlignSDF split) or
    ``filenames`` (AlignSDF test list), a JSON list (gSDF split), else text with one id per
    line (``#`` comments, blank lines ignored).

    Parameters
    ----------
    path : str or os.PathLike
    allow_duplicates : bool
        False (default): an id listed twice is an error (no published list has one, and a
        build takes each sample once). True: keep the first occurrence and report the
        repeated ids in :attr:`IdList.duplicates` (logged as a warning).

    Returns
    -------
    IdList
        The ids in file order, the detected form and kind, and the dataset and split the
        file names (if any).

    Raises
    ------
    ConfigError
        Naming the file: missing, not a regular file, over :data:`ID_LIST_MAX_BYTES`, not
        UTF-8, invalid JSON (line and column), a JSON object with neither or both of
        ``train`` / ``filenames``, an entry that is not a string matching the id pattern
        (the first one, by position: JSON entries count from 0, text lines from 1), mixed
        kinds, file names naming different datasets or splits, no ids, or a repeated id.
    """
    path = Path(path)
    text = _read_bounded(path)
    head = text.lstrip()[:1]
    dataset = split = None
    if head == "{":
        doc = _parse_json(path, text)
        has = [k for k in ("train", "filenames") if k in doc]
        if len(has) != 1:
            raise ConfigError(
                f"{path}: a JSON object id list needs exactly one of 'train' (AlignSDF split) "
                f"or 'filenames' (AlignSDF test list); it has keys {_show(sorted(doc))}")
        key = has[0]
        entries = doc[key]
        if not isinstance(entries, list):
            raise ConfigError(f"{path}: '{key}' must be a JSON list, got "
                              f"{type(entries).__name__}")

        def pos(k):
            return f"'{key}' entry {k}"

        if key == "train":
            form = "alignsdf_train"
            names = [k for k, v in doc.items() if k != "train" and isinstance(v, dict)]
            other = [k for k in doc if k != "train" and k not in names]
            if other:
                logger.debug("%s: ignoring keys %s beside 'train'", path, other)
            if len(names) == 1:
                dataset = names[0]
            ids, kind = _classify(path, entries, pos, allow_keys=False)
        else:
            form = "alignsdf_filenames"
            ids = []
            first = None
            for k, e in enumerate(entries):
                m = _FILENAME.fullmatch(e) if isinstance(e, str) else None
                if m is None:
                    raise ConfigError(f"{path}: {pos(k)}: {_show(e)} is not "
                                      "'data/<dataset>/<split>/rgb/<8 digits>.jpg'")
                if first is None:
                    first = (m["dataset"], m["split"])
                elif (m["dataset"], m["split"]) != first:
                    raise ConfigError(f"{path}: {pos(k)}: {_show(e)} is not in "
                                      f"data/{first[0]}/{first[1]}/ like entry 0")
                ids.append(m["id"])
            ids, kind = _classify(path, ids, pos, allow_keys=False)
            dataset, split = first
    elif head == "[":
        form = "gsdf_split"
        doc = _parse_json(path, text)

        def pos(k):
            return f"entry {k}"

        ids, kind = _classify(path, doc, pos, allow_keys=True)
    else:
        form = "text"
        entries, lines = [], []
        for n, line in enumerate(text.splitlines(), start=1):
            entry = line.split("#", 1)[0].strip()
            if entry:
                entries.append(entry)
                lines.append(n)

        def pos(k):
            return f"line {lines[k]}"

        ids, kind = _classify(path, entries, pos, allow_keys=True)
    unique, dups = _dedupe(path, ids, pos, allow_duplicates)
    return IdList(unique, form, kind, str(path), dataset, split, dups)


def parse_dexycb_key(key: str) -> tuple[str, str, str, int]:
    """Split a gSDF DexYCB key into (subject directory, sequence directory, serial, frame).

    Parameters
    ----------
    key : str
        ``<subject>_<YYYYMMDD>_<HHMMSS>_<serial>_<frame>``, e.g.
        ``"1_20200709_141754_836212060125_0"`` (gSDF ``preprocess/cocoify_dexycb.py``:
        ``'_'.join([str(subject), video_id, sub_video_id, str(frame_idx)])`` with
        ``subject = int(<subject dir>.split('-')[-1])``).

    Returns
    -------
    (subject, sequence, serial, frame) : (str, str, str, int)
        ``("20200709-subject-01", "20200709_141754", "836212060125", 0)``.

    Raises
    ------
    ConfigError
        Not a key of that form, or no DexYCB subject has that number.
    """
    m = _DEXYCB_KEY.fullmatch(key) if isinstance(key, str) else None
    if m is None:
        raise ConfigError(f"{_show(key)} is not a gSDF DexYCB key "
                          "<subject>_<YYYYMMDD>_<HHMMSS>_<serial>_<frame>")
    subject = _SUBJECT_BY_NUMBER.get(int(m["subject"]))
    if subject is None:
        raise ConfigError(f"{_show(key)}: DexYCB has no subject {m['subject']}")
    return subject, m["sequence"], m["serial"], int(m["frame"])


def resolve_dexycb_keys(listed: IdList, index: SplitIndex) -> tuple[IdList, tuple[str, ...]]:
    """Map an id list of gSDF DexYCB keys to the split's 8-digit sample ids.

    Parameters
    ----------
    listed : IdList
        ``kind == "dexycb_key"`` (a list of sample ids is returned as it is).
    index : SplitIndex
        The split's index, every frame (``DexYCBReader.index()``; the reader's
        ``frame_step`` is applied later, by :func:`restrict_ids`).

    Returns
    -------
    resolved : IdList
        Same path, form and order, ``kind == "sample_id"``, one id per key found.
    unknown : tuple of str
        Keys naming no sample of this split (other split, subject, sequence, camera, or a
        frame past the sequence's end), in list order.
    """
    if listed.kind != "dexycb_key":
        return listed, ()
    ids, unknown = [], []
    for key in listed.ids:
        subject, sequence, serial, frame = parse_dexycb_key(key)
        i = index.index_of(subject, sequence, serial, frame)
        if i is None:
            unknown.append(key)
        else:
            ids.append(f"{i:08d}")
    if unknown:
        logger.info("%s: %d of %d DexYCB keys are not in %s_%s (first: %s)", listed.path,
                    len(unknown), len(listed.ids), index.setup, index.subset, unknown[0])
    resolved = IdList(tuple(ids), listed.form, "sample_id", listed.path, listed.dataset,
                      listed.split, listed.duplicates)
    return resolved, tuple(unknown)


def restrict_ids(reader_ids: Sequence[str], listed: IdList | Iterable[str], *,
                 dataset: str | None = None) -> tuple[list[str], list[str]]:
    """The reader's ids that a list names, and the listed ids the reader does not have.

    The ids to build keep the **reader's order** (its canonical order: sorted ObMan stems,
    DexYCB toolkit order), not the list's: a build cuts its ids into shards in order and
    resumes by those chunks, so the same set of ids gives the same shards whichever file
    listed it and however the file was ordered (AlignSDF's lists are shuffled, gSDF's
    sorted; both name the same 87,190 ObMan ids); a restricted build's shards follow the
    unrestricted build's order; and neighbouring DexYCB frames share sequence metadata,
    calibration and object models the reader caches. Training shuffles anyway; the list's
    own order stays in :attr:`IdList.ids`.

    Parameters
    ----------
    reader_ids : sequence of str
        ``reader.sample_ids()`` (for DexYCB after ``frame_step``).
    listed : IdList or iterable of str
        8-digit sample ids (an :class:`IdList` of DexYCB keys must go through
        :func:`resolve_dexycb_keys` first).
    dataset : str, optional
        ``reader.dataset``; when given and the list names another dataset
        (:attr:`IdList.dataset`), that is an error.

    Returns
    -------
    ids_to_build : list of str
        Reader ids named by the list, in the reader's order.
    listed_missing : list of str
        Listed ids the reader does not have (not in the split, past the split's end, or
        dropped by ``frame_step``), in the list's order.

    Raises
    ------
    ConfigError
        A list of unresolved DexYCB keys, or a list naming another dataset.
    """
    if isinstance(listed, IdList):
        if listed.kind != "sample_id":
            raise ConfigError(f"{listed.path}: the list holds DexYCB keys; map them to sample "
                              "ids with resolve_dexycb_keys(listed, reader.index()) first")
        if dataset is not None and listed.dataset is not None and listed.dataset != dataset:
            raise ConfigError(f"{listed.path}: the list is for dataset {listed.dataset!r}, "
                              f"this build reads {dataset!r}")
        wanted = list(listed.ids)
    else:
        wanted = [str(i) for i in listed]
    wanted_set = set(wanted)
    ids = [i for i in reader_ids if i in wanted_set]
    have = set(reader_ids)
    missing = [i for i in wanted if i not in have]
    logger.info("id list: %d of %d listed ids are in the split (%d not); %d of the split's %d "
                "ids kept", len(wanted) - len(missing), len(wanted), len(missing), len(ids),
                len(have))
    return ids, missing


__all__ = ["ID_KINDS", "ID_LIST_FORMS", "ID_LIST_MAX_BYTES", "IdList", "parse_dexycb_key",
           "read_id_list", "resolve_dexycb_keys", "restrict_ids"]
