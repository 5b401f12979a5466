"""The official DexYCB splits (S0-S3) and the toolkit's sample index.

The DexYCB toolkit (``dex_ycb_toolkit/dex_ycb.py``) defines four setups, each with a train,
val and test subset, by three index lists: which subjects (into :data:`SUBJECTS`), which
cameras (into :data:`SERIALS`) and which of each subject's 100 sequences (into the
``sorted(os.listdir(subject_dir))`` list) take part. Every frame of every selected
(sequence, camera) is a sample; samples are numbered from 0 in the order

    subject -> sequence -> camera -> frame

(camera-major, frame-minor within a sequence). That number is the toolkit's dataset index;
published id lists (AlignSDF, gSDF) store it as an 8-digit zero-padded string.

=====  ====================================  ============================  =========================
setup  train                                 val                           test
=====  ====================================  ============================  =========================
s0     subjects 0-9, ``i % 5 != 4``          subjects 0-1, ``i % 5 == 4``  subjects 2-9,
                                                                           ``i % 5 == 4``
s1     subjects 0-5 and 9, all sequences     subject 6                     subjects 7, 8
s2     serials 0-5                           serial 6                      serial 7
s3     ``i // 5 not in (3, 7, 11, 15, 19)``  ``i // 5 in (3, 19)``         ``i // 5 in (7, 11, 15)``
=====  ====================================  ============================  =========================

Unlisted dimensions use everything (10 subjects, 8 serials, 100 sequences).

The counting rules are pure functions (:func:`split_definition`, :func:`split_size`,
:func:`iter_split_keys`) so a test can compute expected sizes and orders from the
definitions and a table of frame counts, independently of any files.
:func:`enumerate_split` applies them to a dataset root, reading each sequence's
``meta.yml``.
"""

from __future__ import annotations

import bisect
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

from ..._yaml import YamlLimits, load_bounded_yaml
from ...errors import ConfigError, DatasetError

logger = logging.getLogger(__name__)

#: The toolkit's subject directories, in index order.
SUBJECTS: tuple[str, ...] = (
    "20200709-subject-01", "20200813-subject-02", "20200820-subject-03",
    "20200903-subject-04", "20200908-subject-05", "20200918-subject-06",
    "20200928-subject-07", "20201002-subject-08", "20201015-subject-09",
    "20201022-subject-10",
)

#: The toolkit's camera serials, in index order (the order matters for S2 and for sample order).
SERIALS: tuple[str, ...] = (
    "836212060125", "839512060362", "840412060917", "841412060263",
    "932122060857", "932122060861", "932122061900", "932122062010",
)

#: The toolkit's 21 YCB classes: class id -> model directory name under ``models/``.
YCB_CLASSES: dict[int, str] = {
    1: "002_master_chef_can", 2: "003_cracker_box", 3: "004_sugar_box",
    4: "005_tomato_soup_can", 5: "006_mustard_bottle", 6: "007_tuna_fish_can",
    7: "008_pudding_box", 8: "009_gelatin_box", 9: "010_potted_meat_can",
    10: "011_banana", 11: "019_pitcher_base", 12: "021_bleach_cleanser",
    13: "024_bowl", 14: "025_mug", 15: "035_power_drill", 16: "036_wood_block",
    17: "037_scissors", 18: "040_large_marker", 19: "051_large_clamp",
    20: "052_extra_large_clamp", 21: "061_foam_brick",
}

#: Sequences per subject in the official release (the toolkit asserts it).
SEQUENCES_PER_SUBJECT = 100
#: Frames a sequence's ``meta.yml`` may declare. DexYCB's recordings are a few seconds at
#: 30 fps (S0 train: 465,504 samples in 800 sequences x 8 cameras, ~73 frames each); the bound
#: leaves 100x headroom and keeps a split index (``SplitIndex.refs``: one record per frame)
#: from being asked for 10^18 frames by one file.
SEQUENCE_MAX_FRAMES = 10_000

SETUPS = ("s0", "s1", "s2", "s3")
SUBSETS = ("train", "val", "test")


@dataclass(frozen=True)
class SplitDefinition:
    """Index lists of one (setup, subset): which subjects, serials and sequences.

    Attributes
    ----------
    setup, subset : str
    subject_ind : tuple of int
        Indices into :data:`SUBJECTS`, ascending.
    serial_ind : tuple of int
        Indices into :data:`SERIALS`, ascending.
    sequence_ind : tuple of int
        Indices into each subject's sorted sequence list (0..99), ascending.
    """

    setup: str
    subset: str
    subject_ind: tuple[int, ...]
    serial_ind: tuple[int, ...]
    sequence_ind: tuple[int, ...]

    @property
    def subjects(self) -> tuple[str, ...]:
        return tuple(SUBJECTS[i] for i in self.subject_ind)

    @property
    def serials(self) -> tuple[str, ...]:
        return tuple(SERIALS[i] for i in self.serial_ind)


def _seqs(pred: Callable[[int], bool]) -> tuple[int, ...]:
    return tuple(i for i in range(SEQUENCES_PER_SUBJECT) if pred(i))


_ALL_SUBJ = tuple(range(len(SUBJECTS)))
_ALL_SER = tuple(range(len(SERIALS)))
_ALL_SEQ = tuple(range(SEQUENCES_PER_SUBJECT))

_DEFINITIONS: dict[tuple[str, str], tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]] = {
    # s0: seen subjects, views and objects; every 5th trial held out
    ("s0", "train"): (_ALL_SUBJ, _ALL_SER, _seqs(lambda i: i % 5 != 4)),
    ("s0", "val"): ((0, 1), _ALL_SER, _seqs(lambda i: i % 5 == 4)),
    ("s0", "test"): (tuple(range(2, 10)), _ALL_SER, _seqs(lambda i: i % 5 == 4)),
    # s1: unseen subjects
    ("s1", "train"): ((0, 1, 2, 3, 4, 5, 9), _ALL_SER, _ALL_SEQ),
    ("s1", "val"): ((6,), _ALL_SER, _ALL_SEQ),
    ("s1", "test"): ((7, 8), _ALL_SER, _ALL_SEQ),
    # s2: unseen views
    ("s2", "train"): (_ALL_SUBJ, tuple(range(6)), _ALL_SEQ),
    ("s2", "val"): (_ALL_SUBJ, (6,), _ALL_SEQ),
    ("s2", "test"): (_ALL_SUBJ, (7,), _ALL_SEQ),
    # s3: unseen grasped objects (blocks of 5 trials = one object)
    ("s3", "train"): (_ALL_SUBJ, _ALL_SER, _seqs(lambda i: i // 5 not in (3, 7, 11, 15, 19))),
    ("s3", "val"): (_ALL_SUBJ, _ALL_SER, _seqs(lambda i: i // 5 in (3, 19))),
    ("s3", "test"): (_ALL_SUBJ, _ALL_SER, _seqs(lambda i: i // 5 in (7, 11, 15))),
}


def normalise_setup(setup: str, subset: str) -> tuple[str, str]:
    """Lower-case and check a (setup, subset) pair ("S0" -> "s0"); ConfigError if unknown."""
    s = str(setup).strip().lower()
    t = str(subset).strip().lower()
    if s not in SETUPS:
        raise ConfigError(f"DexYCB setup must be one of {', '.join(SETUPS)} (any case), "
                          f"got {setup!r}")
    if t not in SUBSETS:
        raise ConfigError(f"DexYCB subset must be one of {', '.join(SUBSETS)}, got {subset!r}")
    return s, t


def split_definition(setup: str, subset: str) -> SplitDefinition:
    """The official index lists of a (setup, subset), e.g. ``split_definition("s0", "train")``."""
    s, t = normalise_setup(setup, subset)
    subj, ser, seq = _DEFINITIONS[(s, t)]
    return SplitDefinition(s, t, subj, ser, seq)


def iter_split_keys(definition: SplitDefinition,
                    num_frames: Callable[[int, int], int]) -> Iterator[tuple[int, int, int, int]]:
    """Keys of the split's samples in toolkit order.

    Parameters
    ----------
    definition : SplitDefinition
    num_frames : callable (subject_ind, sequence_ind) -> int
        Frame count of a sequence.

    Yields
    ------
    (subject_ind, sequence_ind, serial_ind, frame) : tuple of int
        The n-th tuple yielded is the sample with toolkit index n.
    """
    for n in definition.subject_ind:
        for q in definition.sequence_ind:
            nf = int(num_frames(n, q))
            for c in definition.serial_ind:
                for f in range(nf):
                    yield n, q, c, f


def split_size(definition: SplitDefinition, num_frames: Callable[[int, int], int]) -> int:
    """Number of samples: sum over selected (subject, sequence) of frames x serials."""
    total = 0
    for n in definition.subject_ind:
        for q in definition.sequence_ind:
            total += int(num_frames(n, q)) * len(definition.serial_ind)
    return total


# ----------------------------------------------------------------------------- files
class _MetaLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """A safe YAML loader that also accepts ``!!python/tuple`` (as in DexYCB calibration
    files); nothing else beyond plain YAML is constructed."""


def _construct_tuple(loader, node):
    return tuple(loader.construct_sequence(node, deep=True))


_MetaLoader.add_constructor("tag:yaml.org,2002:python/tuple", _construct_tuple)


#: DexYCB's YAML files (meta.yml, calibration) are a few KB; anything this large is not one.
YAML_MAX_BYTES = 1 << 20
#: Aliases a DexYCB YAML file may hold (its files have none): a 582-byte file of nested
#: aliases otherwise expands to gigabytes once traversed ("billion laughs").
YAML_MAX_ALIASES = 64
#: Nodes (scalars and collections) a DexYCB YAML file may expand to with its aliases followed
#: (meta.yml has ~40, an intrinsics file ~30). 64 aliases alone still allow 3^21 nodes
#: (three aliases of the previous level per level), which ``np.asarray``, ``str`` or ``repr``
#: of the value would traverse.
YAML_MAX_NODES = 100_000
#: Nesting depth of collections (DexYCB's files nest 3 deep: extrinsics, camera, matrix).
#: PyYAML composes and builds ``!!python/tuple`` recursively, one Python frame per level: 500
#: brackets raise RecursionError.
YAML_MAX_DEPTH = 16
#: Characters of one scalar (DexYCB's longest are ~40-character calibration names). PyYAML
#: converts a sexagesimal int ``1:2:3:...`` of n parts with n big-integer multiplications
#: (quadratic: a 200 kB scalar runs for minutes) and refuses ints over 4,300 digits.
YAML_MAX_SCALAR_CHARS = 1024


_LIMITS = YamlLimits(YAML_MAX_BYTES, YAML_MAX_ALIASES, YAML_MAX_NODES, YAML_MAX_DEPTH,
                     YAML_MAX_SCALAR_CHARS)


def load_yaml(path: str | os.PathLike, what: str = "YAML file"):
    """Read a DexYCB YAML file; DatasetError naming the file if it is missing, unparsable or
    holds a value PyYAML cannot convert, or is beyond the bounds above (checked on the
    parser's events before anything is built, :func:`sdfprep._yaml.load_bounded_yaml`):
    larger than :data:`YAML_MAX_BYTES`, more than :data:`YAML_MAX_ALIASES` aliases or
    :data:`YAML_MAX_NODES` nodes once they are followed, nested deeper than
    :data:`YAML_MAX_DEPTH`, a scalar longer than :data:`YAML_MAX_SCALAR_CHARS`."""
    return load_bounded_yaml(path, what, _LIMITS, loader=_MetaLoader, kind="DexYCB YAML file",
                             error=DatasetError)


@dataclass(frozen=True)
class SequenceMeta:
    """What the reader needs from one sequence's ``meta.yml``.

    Attributes
    ----------
    subject : str
        Subject directory name, e.g. ``"20200709-subject-01"``.
    sequence : str
        Sequence directory name, ``YYYYMMDD_HHMMSS``.
    num_frames : int
    ycb_ids : tuple of int
        YCB class ids present (keys of :data:`YCB_CLASSES`), in the labels' ``pose_y`` order.
    ycb_grasp_ind : int
        Index into ``ycb_ids`` of the grasped object.
    mano_side : str
        ``meta['mano_sides'][0]``: "right" or "left".
    mano_calib : str
        ``meta['mano_calib'][0]``: the ``calibration/mano_<name>`` directory suffix.
    serials : tuple of str
        ``meta['serials']`` (informational; the split's cameras come from :data:`SERIALS`).
    extrinsics : str
    """

    subject: str
    sequence: str
    num_frames: int
    ycb_ids: tuple[int, ...]
    ycb_grasp_ind: int
    mano_side: str
    mano_calib: str
    serials: tuple[str, ...] = ()
    extrinsics: str = ""

    @property
    def grasp_ycb_id(self) -> int:
        return self.ycb_ids[self.ycb_grasp_ind]


def read_sequence_meta(dexycb_root: str | os.PathLike, subject: str, sequence: str) -> SequenceMeta:
    """Parse ``<root>/<subject>/<sequence>/meta.yml``.

    Raises
    ------
    DatasetError
        Naming the file: missing, not YAML, missing keys or values of the wrong kind.
    """
    path = Path(dexycb_root) / subject / sequence / "meta.yml"
    meta = load_yaml(path, "sequence meta.yml")
    where = f"{path} (sequence {subject}/{sequence})"
    if not isinstance(meta, dict):
        raise DatasetError(f"{where}: meta.yml must be a mapping, got {type(meta).__name__}")
    missing = [k for k in ("num_frames", "ycb_ids", "ycb_grasp_ind", "mano_sides", "mano_calib")
               if k not in meta]
    if missing:
        raise DatasetError(f"{where}: meta.yml lacks key(s) {', '.join(missing)}")
    try:
        num_frames = int(meta["num_frames"])
        ycb_ids = tuple(int(y) for y in meta["ycb_ids"])
        grasp = int(meta["ycb_grasp_ind"])
        sides = list(meta["mano_sides"])
        calib = list(meta["mano_calib"])
        serials = tuple(str(s) for s in meta.get("serials") or ())
        extr = str(meta.get("extrinsics", ""))
    except (TypeError, ValueError, OverflowError) as exc:  # OverflowError: int(.inf)
        raise DatasetError(f"{where}: meta.yml has a malformed value ({exc})") from exc
    if not 0 <= num_frames <= SEQUENCE_MAX_FRAMES:
        raise DatasetError(f"{where}: num_frames must be 0..{SEQUENCE_MAX_FRAMES}, "
                           f"got {num_frames}")
    if not ycb_ids or any(y not in YCB_CLASSES for y in ycb_ids):
        raise DatasetError(f"{where}: ycb_ids {list(ycb_ids)} are not DexYCB class ids 1-21")
    if not 0 <= grasp < len(ycb_ids):
        raise DatasetError(
            f"{where}: ycb_grasp_ind {grasp} out of range for {len(ycb_ids)} objects")
    if not sides or sides[0] not in ("right", "left"):
        raise DatasetError(f"{where}: mano_sides must be ['right'] or ['left'], got {sides!r}")
    if not calib or not str(calib[0]):
        raise DatasetError(f"{where}: mano_calib is empty")
    return SequenceMeta(subject, sequence, num_frames, ycb_ids, grasp, str(sides[0]),
                        str(calib[0]), serials, extr)


def list_sequences(dexycb_root: str | os.PathLike, subject: str, strict: bool = True) -> list[str]:
    """``sorted(os.listdir(<root>/<subject>))`` restricted to directories.

    With ``strict`` the subject must exist and hold exactly 100 sequences (as the toolkit
    asserts); otherwise a missing subject gives ``[]``.
    """
    d = Path(dexycb_root) / subject
    if not d.is_dir():
        if strict:
            raise DatasetError(f"{d}: DexYCB subject directory not found")
        return []
    seqs = sorted(e.name for e in os.scandir(d) if e.is_dir())
    if strict and len(seqs) != SEQUENCES_PER_SUBJECT:
        raise DatasetError(f"{d}: expected {SEQUENCES_PER_SUBJECT} sequence directories (the "
                           f"official layout), found {len(seqs)}; use strict=False for a "
                           f"partial copy (its indices are then not the toolkit's)")
    return seqs


@dataclass(frozen=True)
class SampleRef:
    """One sample of a split: where its files are and its sequence's metadata.

    Attributes
    ----------
    index : int
        Toolkit dataset index; ``sample_id == f"{index:08d}"``.
    subject, sequence, serial : str
        Directory names; files are ``<root>/<subject>/<sequence>/<serial>/..._<frame:06d>``.
    frame : int
    mano_side, mano_calib : str
    ycb_ids : tuple of int
    ycb_grasp_ind : int
    num_frames : int
        Frames of the sequence.
    """

    index: int
    subject: str
    sequence: str
    serial: str
    frame: int
    mano_side: str
    mano_calib: str
    ycb_ids: tuple[int, ...]
    ycb_grasp_ind: int
    num_frames: int

    @property
    def sample_id(self) -> str:
        return f"{self.index:08d}"

    @property
    def grasp_ycb_id(self) -> int:
        return self.ycb_ids[self.ycb_grasp_ind]

    @property
    def grasp_ycb_name(self) -> str:
        return YCB_CLASSES[self.grasp_ycb_id]

    @property
    def frame_dir(self) -> str:
        """``<subject>/<sequence>/<serial>`` (relative to the root)."""
        return f"{self.subject}/{self.sequence}/{self.serial}"

    @property
    def color_relpath(self) -> str:
        return f"{self.frame_dir}/color_{self.frame:06d}.jpg"

    @property
    def depth_relpath(self) -> str:
        return f"{self.frame_dir}/aligned_depth_to_color_{self.frame:06d}.png"

    @property
    def labels_relpath(self) -> str:
        return f"{self.frame_dir}/labels_{self.frame:06d}.npz"

    def describe(self) -> str:
        return f"sample {self.sample_id} ({self.frame_dir} frame {self.frame})"


@dataclass(frozen=True)
class _Block:
    start: int  # toolkit index of the block's first sample
    meta: SequenceMeta
    serial: str


class SplitIndex:
    """Compact toolkit index of a split: one block per (sequence, camera).

    ``ref(i)`` builds the :class:`SampleRef` of index ``i`` by bisection, so a 465k-sample
    split costs one small record per (sequence, camera), not per sample.
    """

    def __init__(self, setup: str, subset: str, blocks: Sequence[_Block], total: int):
        self.setup, self.subset = setup, subset
        self._blocks = list(blocks)
        self._starts = [b.start for b in self._blocks]
        self._by_key: dict[tuple[str, str, str], _Block] | None = None
        self.total = int(total)

    def __len__(self) -> int:
        return self.total

    def ref(self, index: int) -> SampleRef:
        if not 0 <= index < self.total:
            raise IndexError(index)
        k = bisect.bisect_right(self._starts, index) - 1
        b = self._blocks[k]
        m = b.meta
        return SampleRef(index, m.subject, m.sequence, b.serial, index - b.start, m.mano_side,
                         m.mano_calib, m.ycb_ids, m.ycb_grasp_ind, m.num_frames)

    def sample_indices(self, frame_step: int = 1) -> list[int]:
        """Toolkit indices of the samples whose frame (index within its sequence) is a
        multiple of ``frame_step``, in toolkit order (``frame_step=1``: 0 .. N-1)."""
        if isinstance(frame_step, bool) or not isinstance(frame_step, int) or frame_step < 1:
            raise ConfigError(f"frame_step must be a positive int, got {frame_step!r}")
        if frame_step == 1:
            return list(range(self.total))
        out: list[int] = []
        for b in self._blocks:
            out.extend(range(b.start, b.start + b.meta.num_frames, frame_step))
        return out

    def index_of(self, subject: str, sequence: str, serial: str, frame: int) -> int | None:
        """Toolkit index of (subject directory, sequence directory, camera serial, frame),
        or None when the split has no such sample."""
        if self._by_key is None:
            self._by_key = {(b.meta.subject, b.meta.sequence, b.serial): b for b in self._blocks}
        b = self._by_key.get((subject, sequence, serial))
        if b is None or not 0 <= frame < b.meta.num_frames:
            return None
        return b.start + frame

    def refs(self) -> list[SampleRef]:
        out = []
        for b in self._blocks:
            m = b.meta
            for f in range(m.num_frames):
                out.append(SampleRef(b.start + f, m.subject, m.sequence, b.serial, f, m.mano_side,
                                     m.mano_calib, m.ycb_ids, m.ycb_grasp_ind, m.num_frames))
        return out

    def sequences(self) -> list[SequenceMeta]:
        """Metadata of the split's sequences, in order (each once)."""
        seen, out = set(), []
        for b in self._blocks:
            key = (b.meta.subject, b.meta.sequence)
            if key not in seen:
                seen.add(key)
                out.append(b.meta)
        return out


def build_split_index(dexycb_root: str | os.PathLike, setup: str, subset: str,
                      strict: bool = True) -> SplitIndex:
    """The split's compact index (see :func:`enumerate_split`)."""
    d = split_definition(setup, subset)
    root = Path(dexycb_root)
    if not root.is_dir():
        raise DatasetError(f"{root}: DexYCB root directory not found")
    blocks: list[_Block] = []
    start = 0
    for n in d.subject_ind:
        subject = SUBJECTS[n]
        seqs = list_sequences(root, subject, strict)
        if not strict and seqs and len(seqs) != SEQUENCES_PER_SUBJECT:
            logger.warning("%s has %d sequences, not %d: indices are not the toolkit's",
                           root / subject, len(seqs), SEQUENCES_PER_SUBJECT)
        for q in d.sequence_ind:
            if q >= len(seqs):
                continue
            meta = read_sequence_meta(root, subject, seqs[q])
            for c in d.serial_ind:
                blocks.append(_Block(start, meta, SERIALS[c]))
                start += meta.num_frames
    logger.debug("DexYCB %s_%s: %d samples in %d (sequence, camera) blocks",
                 d.setup, d.subset, start, len(blocks))
    return SplitIndex(d.setup, d.subset, blocks, start)


def enumerate_split(dexycb_root: str | os.PathLike, setup: str, subset: str,
                    strict: bool = True) -> list[SampleRef]:
    """All samples of an official split in toolkit order, ``refs[i].index == i``.

    Parameters
    ----------
    dexycb_root : path
        ``$DEX_YCB_DIR``.
    setup : {"s0", "s1", "s2", "s3"} (any case)
    subset : {"train", "val", "test"}
    strict : bool
        True (default): require the official layout (every subject directory with exactly
        100 sequences), so indices are the toolkit's. False: enumerate a partial copy
        (missing subjects and sequence positions beyond the listing are skipped).

    Raises
    ------
    ConfigError
        Unknown setup or subset.
    DatasetError
        Missing root/subject, wrong number of sequences (strict), or a bad ``meta.yml``
        (naming the file).
    """
    return build_split_index(dexycb_root, setup, subset, strict).refs()


__all__ = [
    "SUBJECTS", "SERIALS", "YCB_CLASSES", "SEQUENCES_PER_SUBJECT", "SETUPS", "SUBSETS",
    "SplitDefinition", "split_definition", "normalise_setup", "iter_split_keys", "split_size",
    "SequenceMeta", "read_sequence_meta", "list_sequences", "load_yaml", "SampleRef",
    "SplitIndex", "build_split_index", "enumerate_split",
]
