"""The reference's hand-part face labels (``face2label_sealed.npy``) and per-point labels.

Grasping Field, AlignSDF and gSDF label every SDF point of the hand with the row of a
hand-drawn per-face table, ``face2label_sealed.npy`` (int8, (1554, 4): coarse part, fine
part, contact region, seal flag; rows 1538-1553 are the wrist seal). sdfprep never ships
that file: :func:`load_face_labels` reads the user's copy, untrusted, into the (n_faces, 2)
``[coarse, fine]`` table that :func:`sdfprep.mano.hand_part_labels` derives otherwise, and
:func:`point_part_labels` labels points the way the reference does: by the triangle a point
was sampled from when it was drawn from the hand's surface, by the nearest hand triangle
otherwise.
"""

from __future__ import annotations

import io
import logging
import os
from pathlib import Path

import numpy as np

from .._files import read_bounded
from ..errors import ConfigError, MeshError
from .constants import NUM_FACES

logger = logging.getLogger(__name__)

#: Largest face-label file accepted (bytes). The reference's is 6,344 bytes; a table for a
#: few thousand faces stays far below this.
FACE_LABELS_MAX_BYTES = 1 << 20
#: Largest label values of columns 0 (coarse: palm, thumb, index, middle, ring, little) and
#: 1 (fine: 0 palm, ``3 * finger + segment + 1``).
_MAX_COARSE, _MAX_FINE = 5, 15


def _read_npy(path: Path) -> np.ndarray:
    """The array of a bounded ``.npy`` file: header checked before the data are read."""
    data = read_bounded(path, FACE_LABELS_MAX_BYTES, "face-label file")
    fmt = np.lib.format
    buf = io.BytesIO(data)
    try:
        version = fmt.read_magic(buf)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(buf)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = fmt.read_array_header_2_0(buf)
        else:
            raise ConfigError(f"{path}: unknown .npy version {version}")
    except ConfigError:
        raise
    except (ValueError, EOFError) as exc:
        raise ConfigError(f"{path}: not a .npy file ({exc})") from None
    if dtype.kind not in "iu" or dtype.fields is not None or dtype.subdtype is not None:
        raise ConfigError(f"{path}: face labels must be a plain integer array, the file holds "
                          f"dtype {dtype}")
    if len(shape) != 2 or shape[1] < 2 or shape[0] == 0:
        raise ConfigError(f"{path}: face labels must be (faces, >= 2 columns), the file holds "
                          f"shape {shape}")
    nbytes = int(shape[0]) * int(shape[1]) * dtype.itemsize
    body = data[buf.tell():]
    if len(body) != nbytes:
        raise ConfigError(f"{path}: the file holds {len(body)} data bytes, its header "
                          f"declares {nbytes} ({dtype} {shape}); truncated or padded")
    a = np.frombuffer(body, dtype=dtype)
    return a.reshape(shape, order="F" if fortran else "C")


def load_face_labels(path: str | os.PathLike, n_faces: int) -> np.ndarray:
    """Read a per-face hand-part label table such as the reference's
    ``face2label_sealed.npy``, checked, for a closed hand of ``n_faces`` faces.

    The file is untrusted: at most :data:`FACE_LABELS_MAX_BYTES`, a plain ``.npy`` (no pickle;
    the header's dtype and shape are checked before the data are used) holding an integer
    (rows, columns >= 2) array. Columns 0 and 1 are kept: coarse part 0-5 (palm, thumb,
    index, middle, ring, little) and fine part 0-15 (0 palm, ``3 * finger + segment + 1``),
    whose finger must agree with the coarse part in every row. Further columns (the
    reference's contact region and seal flag) are ignored.

    Rows follow the closed hand's faces: MANO's 1,538 faces in their order, then the cap.
    The reference's table has 1,554 rows, for Grasping Field's 16-triangle sealed hand; its
    rows from 1,538 on (the seal) are all the same, so any cap of ``n_faces - 1538``
    triangles gets that label. Hence a file with more rows than ``n_faces`` is accepted when
    every row from 1,538 on is identical (the extra rows are dropped); otherwise the row
    count must equal ``n_faces``.

    Parameters
    ----------
    path : str or os.PathLike
        The user's copy of the table (sdfprep ships none).
    n_faces : int
        Faces of the closed hand the labels are for (1552 for
        :func:`sdfprep.mano.close_wrist` on MANO).

    Returns
    -------
    (n_faces, 2) int8
        ``[coarse, fine]`` per face, like :func:`sdfprep.mano.hand_part_labels`.

    Raises
    ------
    ConfigError
        Naming the file: missing, unreadable, too large, not a plain integer ``.npy``, the
        wrong shape or row count, labels out of range or coarse/fine disagreeing (the first
        bad row is named).
    """
    path = Path(path)
    if isinstance(n_faces, bool) or not isinstance(n_faces, (int, np.integer)) or n_faces < 1:
        raise ConfigError(f"n_faces must be a positive int, got {n_faces!r}")
    n_faces = int(n_faces)
    raw = _read_npy(path)
    rows = raw.shape[0]
    if rows < n_faces:
        raise ConfigError(f"{path}: face labels have {rows} rows, the closed hand has {n_faces} "
                          "faces")
    if rows > n_faces:
        seal = raw[NUM_FACES:]
        if n_faces < NUM_FACES or not len(seal) or np.any(seal != seal[0]):
            raise ConfigError(
                f"{path}: face labels have {rows} rows for a hand of {n_faces} faces; extra "
                f"rows are only dropped when every row from {NUM_FACES} on (the wrist seal) is "
                "the same")
        logger.debug("%s: %d face-label rows, the last %d (seal rows) dropped for a %d-face hand",
                     path, rows, rows - n_faces, n_faces)
    table = raw[:n_faces, :2].astype(np.int64)
    coarse, fine = table[:, 0], table[:, 1]
    bad = np.flatnonzero((coarse < 0) | (coarse > _MAX_COARSE) | (fine < 0) | (fine > _MAX_FINE))
    if bad.size:
        k = int(bad[0])
        raise ConfigError(f"{path}: row {k} has labels {table[k].tolist()}; coarse must be "
                          f"0-{_MAX_COARSE} and fine 0-{_MAX_FINE} ({bad.size} bad rows)")
    finger = np.where(fine > 0, (fine - 1) // 3 + 1, 0)
    bad = np.flatnonzero(finger != coarse)
    if bad.size:
        k = int(bad[0])
        raise ConfigError(f"{path}: row {k} has coarse {int(coarse[k])} but fine {int(fine[k])} "
                          f"(finger {int(finger[k])}); columns swapped or not a hand-part table "
                          f"({bad.size} such rows)")
    return table.astype(np.int8)


def point_part_labels(face_labels, nearest_triangle, source_triangle, from_hand) -> np.ndarray:
    """Per-point hand-part labels as the reference assigns them.

    A point drawn from the hand's surface (then perturbed) takes the label of the triangle it
    was drawn from, even where another triangle is nearer (as the reference's sampler
    does); every other point (uniform points, points drawn from the object) takes the label
    of its nearest hand triangle.

    Parameters
    ----------
    face_labels : (F, C) int array
        Per-face labels of the closed hand, rows in the order of the hand faces the
        triangles index (:func:`load_face_labels` or :func:`sdfprep.mano.hand_part_labels`).
    nearest_triangle : (N,) int array
        Nearest hand triangle of each point (``SdfSamples.hand_triangle``).
    source_triangle : (N,) int array
        Triangle the point was drawn from, -1 for uniform points
        (``SdfSamples.source_triangle``; indices into the source mesh's faces).
    from_hand : (N,) bool array
        True where the hand's sampling produced the point
        (``SdfSamples.source_mesh == SOURCE_HAND``).

    Returns
    -------
    (N, C) array of ``face_labels``' dtype

    Raises
    ------
    MeshError
        Arrays of mismatched lengths, or a used triangle index outside ``face_labels``.
    """
    labels = np.asarray(face_labels)
    near = np.asarray(nearest_triangle).astype(np.int64, copy=False)
    src = np.asarray(source_triangle).astype(np.int64, copy=False)
    hand = np.asarray(from_hand, dtype=bool)
    if labels.ndim != 2 or near.ndim != 1 or not (near.shape == src.shape == hand.shape):
        raise MeshError(f"point_part_labels: face_labels (F, C) and three (N,) arrays needed, "
                        f"got {labels.shape}, {near.shape}, {src.shape}, {hand.shape}")
    own = hand & (src >= 0)
    tri = np.where(own, src, near)
    if tri.size and (tri.min() < 0 or tri.max() >= labels.shape[0]):
        raise MeshError(f"point_part_labels: triangle index {int(tri.min())}..{int(tri.max())} "
                        f"outside the {labels.shape[0]} labelled faces")
    return labels[tri]


__all__ = ["FACE_LABELS_MAX_BYTES", "load_face_labels", "point_part_labels"]


def closed_hand(mano_root, side: str, *, wrist_cap: str = "reference",
                hand_labels: str | os.PathLike | None = None):
    """One side's MANO model, its closed faces and face labels, as every reader uses them.

    Parameters
    ----------
    mano_root : path
        Folder or file accepted by :func:`sdfprep.mano.load_mano`.
    side : {"right", "left"}
    wrist_cap : {"reference", "single_fan"}
        :func:`sdfprep.mano.close_wrist`'s cap (the reference's two fans by default).
    hand_labels : path, optional
        The user's ``face2label_sealed.npy`` (:func:`load_face_labels`); default: the labels
        :func:`sdfprep.mano.hand_part_labels` derives from the skinning weights.

    Returns
    -------
    model : ManoModel
    faces : (F, 3) int64, read-only
        MANO's 1538 faces and the wrist cap.
    labels : (F, 2) int8, read-only
        Coarse and fine part of every face.
    """
    from .model import load_mano
    from .topology import close_wrist, hand_part_labels

    model = load_mano(mano_root, side=side)
    faces = close_wrist(model.faces, cap=wrist_cap)
    labels = (load_face_labels(hand_labels, len(faces)) if hand_labels is not None
              else hand_part_labels(model))
    faces.setflags(write=False)
    labels.setflags(write=False)
    return model, faces, labels


def labels_digest(hand_labels) -> str | None:
    """sha256 of a face-label file (what a build hashes: its content, not its path)."""
    if hand_labels is None:
        return None
    import hashlib

    return hashlib.sha256(_read_npy(Path(hand_labels)).tobytes()).hexdigest()
