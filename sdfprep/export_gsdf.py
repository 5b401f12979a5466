"""Export a build to the files gSDF's own loaders open (``format="gsdf"``).

gSDF (Chen et al., CVPR 2023; github.com/zerchen/gSDF @ 05101b5) reads, per dataset, a
COCO-style annotation file, a split file of annotation ids, and SDF samples and images under
its own folder and database names. Facts, from the public sources (paths in that repository):

**Where** (``datasets/obman/obman.py``, ``datasets/dexycb/dexycb.py``, class ``__init__``):
everything is relative to the dataset's own folder ``gSDF/datasets/<dataset>/`` (``cur_dir``);
the trainer (``common/base.py``) builds the loader as ``<dataset>('train_' +
cfg.trainset_3d_split)`` (``'test_' + cfg.testset_split`` for testing), so a data split is
``<stage>_<tag>``: ObMan ``stage = data_split.split('_')[0]`` (``train_87k`` -> ``train``),
DexYCB ``stage = '_'.join(data_split.split('_')[:-1])`` (``train_s0_29k`` -> ``train_s0``) and
``setup = stage.split('_')[-1]`` (``s0``).

ObMan (``k`` = the key, below)::

    splits/<stage>_<tag>.json              split file
    obman_<stage>.json                     annotation file
    data/<stage>/rgb/<k>.jpg               image files       data/<stage>/rgb.lmdb       (LMDB)
    data/<stage>/sdf_hand/<k>.npz          SDF files         data/<stage>/sdf_hand.lmdb  (LMDB)
    data/<stage>/sdf_obj/<k>.npz                             data/<stage>/sdf_obj.lmdb
    data/<stage>/norm/<k>.npz              norm files

DexYCB::

    splits/<stage>_<tag>.json              split file
    dexycb_<stage>.json                    annotation file
    data/<subject dir>/<sequence>/<serial>/color_<frame:06d>.jpg    image files
    data/rgb_<setup>.lmdb                  image LMDB
    data/sdf_data/sdf_hand/<k>.npz         SDF files         data/sdf_hand_<setup>.lmdb  (LMDB)
    data/sdf_data/sdf_obj/<k>.npz                            data/sdf_obj_<setup>.lmdb
    data/sdf_data/norm/<k>.npz             norm files

The norm files are read by the ``preprocess/cocoify_*.py`` scripts only (they copy ``scale``
and ``offset`` into the annotation); segmentations (``segm``/``seg_<setup>``, used only with
``cfg.use_inria_aug``, default False) are not written: a build holds none. The evaluation
meshes: ObMan ``data/<stage>/mesh_hand/<k>.obj`` and ``mesh_obj/<k>.obj``, DexYCB
``data/mesh_data/mesh_hand/<k>.obj`` and ``mesh_obj/<k>.obj`` (``_evaluate``, and the
test-time ICP of ``recon.py`` with ``chamfer_optim``), camera frame, metres: the hand with
``closed_fmano.npy``'s faces, the object posed by ``affine_transform`` / ``pose_y``.

**When**: ``datasets/sdf_dataset.py::SDFDataset`` (and ``base_dataset.py``) opens the LMDBs
only with ``cfg.use_lmdb`` (default False, ``playground/*/config.py``) and only in training
mode; otherwise, and always when testing, it reads the image and npz files. SDF samples and
``sdf_scale``/``sdf_offset`` are read only for train stages (ObMan ``stage == 'train'``,
DexYCB ``'train' in stage``).

**Ids and keys**: the split file is a JSON list of annotation ids as 8-digit strings
(``str(id).rjust(8, '0')``); the loader takes ``int()`` of each, looks the annotation up by
``id`` (pycocotools ``COCO.anns``) and its image by ``image_id``; the image's ``file_name``
is the sample key: the file stem of every per-sample file, the key of every LMDB
(``key.encode('ascii')``) and, for the SDF LMDBs, looked up as
``meta_info['keys'].index(key)``. ObMan: id = the 8-digit frame number, ``file_name`` =
that 8-digit string. DexYCB (``preprocess/cocoify_dexycb.py``): id = the toolkit's dataset
index (sdfprep's DexYCB sample id), ``file_name = f"{subject}_{sequence}_{serial}_{frame}"``
with ``subject`` the subject's number without padding (``20200709-subject-01`` -> ``1``),
``sequence`` the ``YYYYMMDD_HHMMSS`` directory, ``serial`` the camera serial and ``frame``
the frame number without padding; the loader splits it on ``_`` (subject directory
``_SUBJECTS[int(k[0]) - 1]``, sequence ``k[1:3]``, serial ``k[-2]``, frame
``k[-1].rjust(6, '0')``).

**Annotation fields** (camera frame, OpenCV axes, metres; JSON lists, read as float32):
``hand_joints_3d`` (21, 3) (ObMan: ``cam_extr @ coords_3d``, i.e. converted from Blender's
frame; DexYCB: ``joint_3d``); ``hand_poses`` (48,) axis-angle, global rotation in the camera
frame then 15 joints (ObMan: Procrustes wrist rotation and the PCA articulation with
``flat_hand_mean=True``; DexYCB: manopth's full pose of ``pose_m`` with
``flat_hand_mean=False``, mean included); DexYCB also ``hand_shapes`` (10,) betas,
``hand_trans`` (3,) (``pose_m[48:51]``), ``ycb_id`` (grasped object, 1..21) and the camera's
``fx``, ``fy``, ``cx``, ``cy`` (pixels; ObMan's loader hard-codes 480, 480, 128, 128);
``obj_transform`` (4, 4) object -> camera without scale (ObMan: the polar rotation of
``affine_transform`` with rows 1, 2 negated, translation kept; DexYCB: ``[R | R c + t]`` of
``pose_y`` with ``c`` the centre of the model's axis-aligned box); ``obj_center_3d`` (3,)
= ``obj_transform`` applied to the origin (ObMan: the posed model origin; DexYCB: the posed
box centre); ``obj_rest_corners_3d`` (8, 3): the box of the rest vertices
``obj_transform^-1 v`` (ObMan: scale kept, corners ordered z, x, y from low to high with
y fastest; DexYCB: centred on ``c``, ``trimesh.bounds.corners`` order);
``obj_corners_3d`` (8, 3) = ``obj_transform`` applied to them; ``bbox`` ``[x0, y0, w, h]``
pixels (ObMan ``[0, 0, 256, 256]``; DexYCB: the box of the 2D joints and projected object
corners, grown by 10 px each side, made square and scaled by 1.25 about its centre,
``common/utils/img_utils.py::process_bbox``); ``sdf_scale`` (1,) and ``sdf_offset`` (3,) from
``norm/<id>.npz`` (train stages).

**sdf_scale / sdf_offset**: the SDF samples are in a per-sample normalised frame,
``x_norm = (x_cam + sdf_offset) * sdf_scale``, SDFs ``sdf_m * sdf_scale``; the loader undoes
it (``xyz / sdf_scale - sdf_offset``), moves to the wrist (``- hand_joints_3d[0]``) and
scales by ``cfg.recon_scale / 2`` (``sdf / sdf_scale * recon_scale / 2``): ``recon_scale``
(6.5 default; 7.0 ObMan, 6.2 DexYCB in the released configs) is the dataset scale factor.

**SDF values**: npz files as AlignSDF's (``pos``/``neg`` (., 4) ``[x, y, z, sdf_own]``,
``pos_other``/``neg_other`` (., 1), ``lab_*`` (., 4) int labels); LMDB values
(``preprocess/cocoify_*.py::general_sdf_folder``) float32 (20000, 6), rows pos then neg,
zero padded: ``[x, y, z, sdf_hand, sdf_obj, label]`` (the hand's coarse part label, for the
object database the ``lab_*_other`` column), with ``meta_info.json`` holding ``name``,
``keys``, ``pos_num``, ``neg_num`` (per key, same order) and ``dim`` = 6. Image LMDB values
are raw uint8 BGR pixels (H, W, 3) at ``cfg.image_size`` (256, 256), read with
``reshape(H, W, C)``; ObMan stores the whole 256 x 256 image, DexYCB the ``bbox`` patch
resampled to 256 x 256 (``generate_patch_image(img, bbox, (256, 256), 1, 0)``: the bbox
centre to the patch centre, bilinear, OpenCV pixel centres, black outside); the loader then
sets its camera from ``fx``..``cy`` and ``bbox`` as if it had cropped the file image.

What sdfprep writes, and where it differs
-----------------------------------------
Everything above, from the build: values via :class:`sdfprep.export._Sample` (the AlignSDF
export's normalisation, so the same ``norm`` values); the files layout always; the LMDBs
(``lmdb=True``, needs the ``lmdb`` package) for train stages, the only ones gSDF opens them
for. DexYCB images are sdfprep's embedded 256 x 256 **wrist crop** (480 x 480 px of the
original, black outside the image), not the 640 x 480 original: ``fx``..``cy`` are the
crop's intrinsics (the shard's ``camera_intrinsics``) and ``bbox`` is gSDF's box mapped into
the crop's pixels, so the geometry gSDF derives is consistent (parts of the box outside the
crop are black). Do not point gSDF at the original DexYCB images with this annotation file.
With ``dexycb_root`` (the DexYCB folder, ``$DEX_YCB_DIR``) the export is what gSDF's own
``cocoify_dexycb.py`` writes instead: the original 640 x 480 colour files copied byte for
byte to gSDF's paths, the original camera (``intrinsics/<serial>_640x480.yml``) as
``fx``..``cy``, ``bbox`` in the original pixels, and the image LMDB's patch cut from the
original (at full resolution: the crop holds 480 x 480 original pixels in 256 x 256).
Object boxes are the mesh's, exactly as ``cocoify_*`` computes them: the build stores the
box of every object vertex in the rest frame (``samples/object_rest_box``) and the export
poses it with the stored transform (float64; ObMan the polar rotation, DexYCB
``pose_y``'s own). A build made before that field is refused with a message to rebuild,
unless ``shapenet_root`` / ``dexycb_root`` (``object_models``) lets the export read the
models. Test stages get the evaluation meshes (``eval_meshes``; they need ``mano_root``
and the models): the object is its model posed with the stored transform (what cocoify
writes); the hand is MANO of the stored pose and shape (DexYCB: ``pose_m``'s hand, moved
by ``wrist - J_0(betas)``: the label's wrist, within the build's 1 mm plausibility bound,
in practice float rounding; ObMan: the MANO fit of ``verts_3d`` with the fit's own
translation, off the dataset's ``verts_3d`` by the stored ``mano_fit_error``, RMS), closed
with gSDF's 14 wrist triangles. Split names are never all digits (gSDF's yacs config would
read ``'20'`` as an integer): the published name (``87k``, ``6k``, ``29k``, ``5k``) for a
whole build of a published ``--ids`` list, else ``sdfprep<n>``. ``hand_trans`` needs the MANO
model (``mano_root``): ``wrist - J_0(betas)``; without it, it is written as ``null`` (the
loader reads it as NaN and never uses it).
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._files import Target
from ._optional import require
from .datasets.dexycb.splits import SUBJECTS
from .errors import ConfigError, DatasetError
from .export import (
    _atomic_write,
    _check_target,
    _lmdb_sdf,
    _Sample,
    _save_npz,
    check_object_boxes,
    checked_sample_id,
)
from .export_models import obj_bytes
from .store import ShardReader, resolve_source

log = logging.getLogger(__name__)

#: gSDF's network input (``cfg.image_size``): the size of every image LMDB value.
GSDF_IMAGE_SIZE = 256
#: ObMan's camera as gSDF's ObMan loader hard-codes it: fx, fy, cx, cy (pixels).
OBMAN_GSDF_CAMERA = (480.0, 480.0, 128.0, 128.0)
#: ObMan's annotation box: the whole 256 x 256 image.
OBMAN_BBOX = [0.0, 0.0, 256.0, 256.0]
#: DexYCB box: margin around the 2D joints and object corners (pixels of the original
#: image) and the growth of the squared box (``process_bbox``).
BBOX_MARGIN_PX = 10.0
BBOX_GROWTH = 1.25
#: Corner order of gSDF's ObMan boxes (``cocoify_obman.py::get_obj_corners``): 1 = the max.
OBMAN_CORNER_BITS = np.array([[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0],
                              [0, 0, 1], [0, 1, 1], [1, 0, 1], [1, 1, 1]], bool)
#: ``trimesh.bounds.corners`` order (gSDF's DexYCB boxes).
TRIMESH_CORNER_BITS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                                [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], bool)
#: What gSDF's key parsing needs from the DexYCB names: a sequence with exactly one ``_``,
#: a serial and frame of digits only (the key is split on ``_``).
DEXYCB_SEQUENCE = re.compile(r"[0-9]{8}_[0-9]{6}")
DEXYCB_SERIAL = re.compile(r"[0-9]{1,32}")
DEXYCB_KEY = re.compile(r"(?:[1-9]|10)_[0-9]{8}_[0-9]{6}_[0-9]{1,32}_[0-9]{1,9}")
#: The ``<tag>`` of ``splits/<stage>_<tag>.json``: no ``_`` (the loader splits on it).
SPLIT_TAG = re.compile(r"[A-Za-z0-9.-]{1,64}")
#: The id-list forms of the published lists (``sdfprep.datasets.idlists``): a build of one
#: of them, exported whole, gets the published split name.
PUBLISHED_ID_LIST_FORMS = ("alignsdf_train", "alignsdf_filenames", "gsdf_split")
#: Black border added before resampling a patch (OpenCV's constant border, see gsdf_patch).
_PAD = 2
#: Samples per LMDB write transaction.
LMDB_COMMIT_EVERY = 64
#: DexYCB's colour images: (width, height) pixels, the size its intrinsics files are for.
DEXYCB_IMAGE_SIZE = (640, 480)
#: Bound on one original DexYCB colour file read for the export (they are ~50-150 kB).
DEXYCB_IMAGE_MAX_BYTES = 32 << 20


@dataclass(frozen=True)
class GsdfLayout:
    """Where gSDF's loaders look for one dataset and stage, relative to its dataset folder
    ``gSDF/datasets/<dataset>/`` (the export's ``to_dir``).

    Attributes
    ----------
    dataset : {"obman", "dexycb"}
    stage : str
        gSDF's ``stage_split``: ObMan ``train`` / ``test``; DexYCB ``train_s0`` etc.
    """

    dataset: str
    stage: str

    @property
    def setup(self) -> str:
        """DexYCB setup (``s0``): the suffix of the LMDB names."""
        return self.stage.split("_")[-1]

    @property
    def reads_sdf(self) -> bool:
        """True when gSDF reads SDF samples for this stage (train stages only)."""
        return self.stage == "train" if self.dataset == "obman" else "train" in self.stage

    @property
    def evaluated(self) -> bool:
        """True for the stages gSDF tests and evaluates on (not train): they get the
        ground-truth meshes its ``_evaluate`` (and its test-time ICP) opens."""
        return not self.reads_sdf

    def annotation(self) -> str:
        return f"{self.dataset}_{self.stage}.json"

    def mesh(self, kind: str, key: str) -> str:
        """``kind`` = ``mesh_hand`` or ``mesh_obj``: the ground-truth mesh ``_evaluate``
        opens (ObMan ``data/<stage>/<kind>/<key>.obj``, DexYCB
        ``data/mesh_data/<kind>/<key>.obj``)."""
        if self.dataset == "obman":
            return f"data/{self.stage}/{kind}/{key}.obj"
        return f"data/mesh_data/{kind}/{key}.obj"

    def split_file(self, tag: str) -> str:
        return f"splits/{self.stage}_{tag}.json"

    def _per_sample(self, kind: str, key: str, ext: str) -> str:
        if self.dataset == "obman":
            return f"data/{self.stage}/{kind}/{key}.{ext}"
        return f"data/sdf_data/{kind}/{key}.{ext}"

    def sdf_npz(self, mesh: str, key: str) -> str:
        """``mesh`` = ``sdf_hand`` or ``sdf_obj``."""
        return self._per_sample(mesh, key, "npz")

    def norm_npz(self, key: str) -> str:
        return self._per_sample("norm", key, "npz")

    def lmdb(self, name: str) -> str:
        """``name`` = ``sdf_hand``, ``sdf_obj`` or ``rgb``."""
        if self.dataset == "obman":
            return f"data/{self.stage}/{name}.lmdb"
        return f"data/{name}_{self.setup}.lmdb"

    def image(self, key: str) -> str:
        if self.dataset == "obman":
            return f"data/{self.stage}/rgb/{key}.jpg"
        parts = key.split("_")
        subject = SUBJECTS[int(parts[0]) - 1]
        return f"data/{subject}/{'_'.join(parts[1:3])}/{parts[-2]}/color_{parts[-1]:0>6}.jpg"

    def lmdb_name(self, name: str) -> str:
        """The ``name`` of a database's ``meta_info.json`` (as gSDF's scripts call them)."""
        if self.dataset == "obman":
            return f"obman_{name}_{self.stage}"
        mode = self.stage.split("_")[0]
        return f"dexycb_{name}_{mode}_{self.setup}"


def yacs_reads_as_text(tag: str) -> bool:
    """True when gSDF's config library reads ``tag`` back as the same string, unquoted:
    yacs decodes a value with ``ast.literal_eval`` (command line and yaml alike) after
    ``yaml.safe_load`` (yaml files), so ``20``, ``1e3``, ``0x1f``, ``yes`` or ``null`` would
    become numbers, booleans or None and fail its type check against the default
    ``'87k'`` (``ValueError: Type mismatch``)."""
    import ast

    import yaml

    try:
        if not isinstance(ast.literal_eval(tag), str):
            return False
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        pass
    try:
        return yaml.safe_load(tag) == tag
    except yaml.YAMLError:
        return False


def default_split_tag(n: int, id_list: dict | None, limited: bool) -> str:
    """The ``<tag>`` of the split file when none is given.

    A build of a published id list (``--ids``: AlignSDF's or gSDF's lists), exported whole
    (every listed id of the split kept, no ``limit``), gets the published name: the count
    in thousands, rounded down, as gSDF names its lists (87,190 ids: ``87k``; 6,285:
    ``6k``; DexYCB 29,656: ``29k``, 5,928: ``5k``). Anything else is ``sdfprep<n>``: never
    all digits, which gSDF's config would read as an integer (``yacs_reads_as_text``).
    """
    if (id_list is not None and not limited and n >= 1000
            and id_list.get("form") in PUBLISHED_ID_LIST_FORMS
            and id_list.get("in_split") == n):
        return f"{n // 1000}k"
    return f"sdfprep{n}"


def gsdf_layout(dataset: str, split: str) -> GsdfLayout:
    """gSDF's stage for a build's dataset and split (ObMan ``train`` -> ``train``, DexYCB
    ``s0_train`` -> ``train_s0``); ConfigError for any other dataset."""
    if dataset == "obman":
        if not re.fullmatch(r"[a-z]+", split or ""):
            raise ConfigError(f"ObMan split {split!r} cannot be a gSDF stage")
        return GsdfLayout("obman", split)
    if dataset == "dexycb":
        m = re.fullmatch(r"(s[0-9])_(train|val|test)", split or "")
        if m is None:
            raise ConfigError(f"DexYCB split {split!r} is not <setup>_<subset> (s0_train, ...)")
        return GsdfLayout("dexycb", f"{m.group(2)}_{m.group(1)}")
    raise ConfigError(f"format 'gsdf' exports ObMan and DexYCB builds only, not {dataset!r}")


def dexycb_key(extra: dict, where: str) -> str:
    """gSDF's DexYCB sample key ``<subject>_<sequence>_<serial>_<frame>`` from a sample's
    ``meta_json`` (subject number unpadded, frame unpadded), checked to be exactly what
    gSDF's loader parses back; DatasetError naming ``where`` otherwise."""
    subject, sequence = extra.get("subject"), extra.get("sequence")
    serial, frame = extra.get("serial"), extra.get("frame")
    if subject not in SUBJECTS:
        raise DatasetError(f"{where}: DexYCB subject {subject!r} is not one of the toolkit's "
                           "subject directories; gSDF cannot name the sample")
    if not isinstance(sequence, str) or DEXYCB_SEQUENCE.fullmatch(sequence) is None:
        raise DatasetError(f"{where}: DexYCB sequence {sequence!r} is not YYYYMMDD_HHMMSS")
    if not isinstance(serial, str) or DEXYCB_SERIAL.fullmatch(serial) is None:
        raise DatasetError(f"{where}: DexYCB camera serial {serial!r} is not a number")
    if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < 10**9:
        raise DatasetError(f"{where}: DexYCB frame {frame!r} is not a frame number")
    key = f"{SUBJECTS.index(subject) + 1}_{sequence}_{serial}_{frame}"
    if DEXYCB_KEY.fullmatch(key) is None:  # defence in depth: the key becomes file names
        raise DatasetError(f"{where}: gSDF key {key!r} is malformed")
    return key


def box_corners(lo, hi, bits) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box ``[lo, hi]`` in the order of ``bits``."""
    return np.where(bits, np.asarray(hi, np.float64), np.asarray(lo, np.float64))


def object_pose(s: _Sample, rotation, translation, dataset: str) -> dict:
    """gSDF's object fields from a sample's rest box (``s.rest_lo``, ``s.rest_hi``: the box
    of every vertex of the object, rest frame: scale kept, rotation and translation
    removed) and its pose, as ``cocoify_obman.get_obj_corners`` / ``cocoify_dexycb`` compute
    them from the mesh.

    Parameters
    ----------
    s : _Sample
    rotation : (3, 3) float
        Object rotation: ObMan the polar factor of the model -> camera transform, DexYCB
        the pose's own rotation (``pose_y[:, :3]``).
    translation : (3,) float
        Camera-frame translation of the model origin (metres).
    dataset : {"obman", "dexycb"}

    Returns
    -------
    dict
        ``obj_transform`` (4, 4), ``obj_center_3d`` (3,), ``obj_corners_3d`` (8, 3),
        ``obj_rest_corners_3d`` (8, 3), float64, camera frame (OpenCV), metres.
    """
    R = np.asarray(rotation, np.float64)
    t = np.asarray(translation, np.float64)
    lo, hi = s.rest_lo, s.rest_hi
    if dataset == "obman":  # origin = the model's own, scale stays in the rest box
        rest, origin = box_corners(lo, hi, OBMAN_CORNER_BITS), t
    else:  # the model frame moved to its box centre
        centre = (lo + hi) / 2.0
        rest, origin = box_corners(lo, hi, TRIMESH_CORNER_BITS) - centre, R @ centre + t
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, origin
    return {"obj_transform": T, "obj_center_3d": origin, "obj_corners_3d": rest @ R.T + origin,
            "obj_rest_corners_3d": rest}


def gsdf_bbox(points_2d) -> np.ndarray:
    """gSDF's DexYCB box ``[x0, y0, w, h]`` (pixels) around ``points_2d`` (N, 2): grown by
    :data:`BBOX_MARGIN_PX` each side, squared about its centre, then scaled by
    :data:`BBOX_GROWTH`."""
    p = np.asarray(points_2d, np.float64)
    tl, br = p.min(axis=0), p.max(axis=0)
    x0, y0 = tl - BBOX_MARGIN_PX
    w, h = br - tl + 2 * BBOX_MARGIN_PX
    cx, cy = x0 + w / 2.0, y0 + h / 2.0
    side = max(w, h) * BBOX_GROWTH
    return np.array([cx - side / 2.0, cy - side / 2.0, side, side])


def project(K, points) -> np.ndarray:
    """(N, 2) pixels of camera-frame ``points`` (N, 3) through intrinsics ``K`` (3, 3)."""
    K = np.asarray(K, np.float64)
    p = np.asarray(points, np.float64)
    return np.stack([K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2],
                     K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]], axis=1)


def dexycb_crop_bbox(extra: dict, corners_cam, joints_cam, where: str,
                     crop: bool = True) -> np.ndarray:
    """gSDF's box of one DexYCB sample, in the pixels of sdfprep's embedded crop.

    The box is computed in the original 640 x 480 image as gSDF does (label ``joint_2d`` and
    the object corners projected with the full intrinsics; the joints projected when the
    label has no 2D joints), then mapped into the crop: crop pixel ``u`` samples original
    pixel ``crop_origin + u * crop_size / crop_out_size`` (pixel centres at integers).
    ``crop=False``: the box in the original image's pixels (the export from the original
    images, ``dexycb_root``).
    """
    try:
        K_full = np.asarray(extra["intrinsics_full"], np.float64).reshape(3, 3)
        origin = np.asarray(extra["crop_origin"], np.float64).reshape(2)
        a = float(extra["crop_size"]) / float(extra["crop_out_size"])
        j2d = np.asarray(extra.get("joint_2d", np.full((21, 2), -1.0)), np.float64)
        j2d = j2d.reshape(21, 2)
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: DexYCB metadata lacks the crop geometry "
                           f"({type(exc).__name__}: {exc}); rebuild with this sdfprep") from None
    if np.all(j2d == -1.0):
        j2d = project(K_full, joints_cam)
    full = gsdf_bbox(np.vstack([j2d, project(K_full, corners_cam)]))
    out = np.concatenate([(full[:2] - origin) / a, full[2:] / a]) if crop else full
    if not np.all(np.isfinite(out)) or a <= 0:
        raise DatasetError(f"{where}: DexYCB box is not finite")
    return out


def hand_trans(model, wrist, betas) -> np.ndarray:
    """(3,) MANO translation (manopth's ``th_trans``, DexYCB ``pose_m[48:51]``) that puts the
    wrist of a hand of shape ``betas`` (10,) at ``wrist`` (3,) (camera frame, metres): the
    root joint does not move under the pose, so ``wrist = J_0(betas) + trans`` with
    ``J_0 = J_regressor[0] @ (v_template + shapedirs @ betas)``."""
    b = np.asarray(betas, np.float64)
    j0 = model.J_regressor[0] @ (model.v_template + model.shapedirs[:, :, :len(b)] @ b)
    return np.asarray(wrist, np.float64) - j0


def gsdf_patch(image, bbox, size: int = GSDF_IMAGE_SIZE) -> np.ndarray:
    """gSDF's ``generate_patch_image(img, bbox, (size, size), 1, 0)``: the ``bbox`` region
    resampled to ``size`` x ``size`` (bilinear, black outside), as uint8 BGR (H, W, 3).

    Output pixel ``j`` samples input ``centre + (j - size / 2) * w / size`` (OpenCV pixel
    centres at integers), ``centre = x0 + w / 2``; PIL addresses pixel corners, hence the
    half-pixel terms. The image is padded with :data:`_PAD` black pixels first, so that
    samples near its border blend with black as OpenCV's constant border does (PIL alone
    would repeat the edge pixel).
    """
    from PIL import Image

    x0, y0, w, h = (float(v) for v in bbox)
    ax, ay = w / size, h / size
    cx = x0 + w / 2.0 - ax * (size / 2.0 + 0.5) + 0.5 + _PAD
    cy = y0 + h / 2.0 - ay * (size / 2.0 + 0.5) + 0.5 + _PAD
    padded = Image.new("RGB", (image.width + 2 * _PAD, image.height + 2 * _PAD))
    padded.paste(image.convert("RGB"), (_PAD, _PAD))
    resample = getattr(Image, "Resampling", Image).BILINEAR
    affine = getattr(Image, "Transform", Image).AFFINE
    out = padded.transform((size, size), affine, (ax, 0.0, cx, 0.0, ay, cy),
                           resample=resample, fillcolor=(0, 0, 0))
    return np.ascontiguousarray(np.asarray(out, np.uint8)[:, :, ::-1])


def _decode_rgb(jpg: bytes, where: str, what: str = "embedded image", size=None):
    """Decoded RGB PIL image; with ``size`` (width, height) checked from the header before
    any pixel is decoded (a forged header cannot make it allocate)."""
    from ._images import decode_image

    return decode_image(jpg, where, what=what, size=size)


class _Lmdb:
    """One gSDF database being written: puts batched into transactions of
    :data:`LMDB_COMMIT_EVERY` samples, ``meta_info.json`` written (atomically) on finish."""

    def __init__(self, lmdb, path: Path, name: str, sdf: bool, map_size: int):
        self.path = path
        self.env = lmdb.open(str(path), map_size=map_size)
        self.txn = self.env.begin(write=True)
        self.pending = 0
        self.info = {"name": name, "keys": []}
        if sdf:
            self.info.update(pos_num=[], neg_num=[], dim=6)

    def put(self, key: str, value: np.ndarray, pos: int | None = None,
            neg: int | None = None) -> None:
        self.txn.put(key.encode("ascii"), np.ascontiguousarray(value).tobytes())
        self.info["keys"].append(key)
        if pos is not None:
            self.info["pos_num"].append(int(pos))
            self.info["neg_num"].append(int(neg))
        self.pending += 1
        if self.pending >= LMDB_COMMIT_EVERY:
            self.txn.commit()
            self.txn = self.env.begin(write=True)
            self.pending = 0

    def finish(self) -> None:
        self.txn.commit()
        self.txn = None
        _atomic_write(self.path / "meta_info.json", json.dumps(self.info).encode())

    def close(self) -> None:
        if self.txn is not None:
            self.txn.abort()
            self.txn = None
        self.env.close()


def _tolist(a) -> list:
    return np.asarray(a, np.float64).tolist()


def _write_annotation(to: Target, rel: str, images: list, src, info: dict) -> Path:
    """The COCO file ``{"info", "images", "annotations"}`` at ``rel`` from the annotation
    lines already written to the scratch file ``src`` (one JSON object per line), written
    as every file of the export (:class:`~sdfprep._files.Target`). Returns its path."""
    src.seek(0)
    with to.open(rel, "w") as out:
        out.write('{"info": ' + json.dumps(info) + ', "images": ')
        out.write(json.dumps(images, separators=(",", ":")))
        out.write(', "annotations": [')
        for i, line in enumerate(src):
            if i:
                out.write(",\n")
            out.write(line.rstrip("\n"))
        out.write("]}\n")
    return to.path(rel)


def export_gsdf(out_dir, to_dir, *, images: bool = True, lmdb: bool = True, npz: bool = True,
                object_vertices=None, mano_root=None, dexycb_root=None,
                split_tag: str | None = None, map_size: int = 1 << 40,
                limit: int | None = None, progress=None, overwrite: bool = False,
                shapenet_root=None, object_models=None,
                eval_meshes: bool | None = None) -> dict:
    """Write a build as gSDF's dataset folder ``gSDF/datasets/<dataset>/`` (the module
    docstring lists every file and field).

    Parameters
    ----------
    out_dir : path
        A build output directory (or shard file(s); see :func:`resolve_source`), ObMan or
        DexYCB.
    to_dir : path
        The folder to write (gSDF's ``datasets/<dataset>/``, or a new folder to merge into
        it): new or empty (ConfigError otherwise), unless ``overwrite``.
    images : bool
        Write the images (files, and the image LMDB). A build made with ``--no-images``
        has none: export with ``images=False`` and gSDF cannot open images.
    lmdb : bool
        Also write the LMDB databases gSDF opens with ``use_lmdb: true`` (train stages only;
        needs the ``lmdb`` package).
    npz : bool
        Write the per-sample SDF npz files gSDF opens with ``use_lmdb: false`` (its default;
        ~2 MB per sample; train stages only).
    object_vertices : callable, optional
        ``f(sample_id, meta_json) -> (V, 3)`` posed object vertices, camera frame, metres,
        to take the object boxes from (default: the box the build stored,
        ``samples/object_rest_box``, of every vertex of the object mesh).
    mano_root : path, optional
        MANO model file or folder (``MANO_RIGHT.pkl``): DexYCB ``hand_trans`` is then
        ``wrist - J_0(betas)``, else ``null``; the hands of the evaluation meshes.
    dexycb_root : path, optional
        DexYCB builds: the DexYCB folder (``$DEX_YCB_DIR``). The images are then its original
        640 x 480 colour files (copied byte for byte), ``fx``..``cy`` its original camera and
        ``bbox`` in original pixels, as gSDF's ``cocoify_dexycb.py`` writes them; the image
        LMDB holds gSDF's patch of the original. Default: sdfprep's embedded 256 x 256 crop
        with the crop's camera (module docstring). Every original is checked to exist
        before anything is written.
    split_tag : str, optional
        The ``<tag>`` of ``splits/<stage>_<tag>.json``, i.e. what follows ``train_`` /
        ``train_s0_`` in gSDF's ``trainset_3d_split``; one that gSDF's config reads back
        as the same text unquoted (:func:`yacs_reads_as_text`). Default
        (:func:`default_split_tag`): the published name (``87k``, ``6k``, ...) for a whole
        build of a published id list, else ``sdfprep<n>``.
    map_size : int
        LMDB map size (bytes of address space; sparse).
    limit : int, optional
        Export only the first ``limit`` kept samples.
    progress : callable, optional
        Called as ``progress(done, total)`` after each sample.
    overwrite : bool
        Write into a non-empty ``to_dir``: files of the same names are replaced, others stay.
    shapenet_root : path, optional
        ObMan builds: ShapeNetCore.v2, for the object meshes (and the boxes of a build made
        before they were stored). DexYCB builds read the models from ``dexycb_root``.
    object_models : callable, optional
        ``f(object_model_id) -> (vertices, faces)`` in the model frame instead (default
        :class:`sdfprep.export_models.ObjectModels` of the two roots).
    eval_meshes : bool, optional
        Write the ground-truth meshes gSDF's ``_evaluate`` opens (``mesh_hand/<key>.obj``,
        ``mesh_obj/<key>.obj``, camera frame, metres): the MANO hand of the stored pose
        (``mano_root``) with gSDF's closed wrist, and the object model posed with the stored
        transform. Default: for the stages gSDF evaluates (not train), where both are then
        required.

    Returns
    -------
    dict
        ``samples``, ``to_dir``, ``dataset``, ``split`` (the build's), ``stage`` (gSDF's),
        ``gsdf_split`` (the value for ``trainset_3d_split`` / ``testset_split``),
        ``annotation``, ``split_file`` and ``lmdb`` (paths written).

    Raises
    ------
    ConfigError
        Not an ObMan or DexYCB build, a bad ``split_tag``, a non-empty ``to_dir``,
        ``dexycb_root`` for an ObMan build or not a directory, ``shapenet_root`` for a
        DexYCB build, evaluation meshes without ``mano_root`` or the object models.
    DatasetError
        Before anything is written: a sample id that is not 8 digits, a left hand (gSDF
        reads right hands), DexYCB names gSDF's key cannot hold, two samples with one key,
        an original image missing under ``dexycb_root``, a shard without stored object
        boxes (a build older than them) when no models can be read. While writing, also: an original
        image that is unreadable or not 640 x 480.
        While writing: a sample without an image
        (``images=True``), an unreadable image, DexYCB metadata without the crop geometry
        or the grasped object's id.
    ConfigError
        While writing: a folder of ``to_dir`` (``data/``, ``splits/``, an ``.lmdb``) that
        is a symbolic link or not a directory, an LMDB ``data.mdb`` / ``lock.mdb`` that is a
        link (nothing is written through a link planted in the target).
    MissingDependencyError
        ``lmdb=True`` without the ``lmdb`` package.
    ModelFileError
        An unusable ``mano_root`` (before anything is written).
    """
    index = resolve_source(out_dir)
    layout = gsdf_layout(index.dataset, index.split)
    n = len(index) if limit is None else min(limit, len(index))
    if split_tag is None:
        tag = default_split_tag(n, _id_list_of(out_dir), limit is not None and n < len(index))
    else:
        tag = str(split_tag)
    if SPLIT_TAG.fullmatch(tag) is None:
        raise ConfigError(f"split_tag {tag!r}: letters, digits, '.' and '-' only (gSDF splits "
                          "the split name on '_')")
    if not yacs_reads_as_text(tag):
        raise ConfigError(f"split_tag {tag!r}: gSDF's config (yacs) would read it unquoted as "
                          "a number or boolean, not as the split name; use e.g. "
                          f"'{tag}k' or 'n{tag}'")
    if shapenet_root is not None and layout.dataset != "obman":
        raise ConfigError(f"shapenet_root is for ObMan builds; this build is {layout.dataset!r}")
    if object_models is None and (shapenet_root is not None or dexycb_root is not None):
        from .export_models import ObjectModels

        object_models = ObjectModels(shapenet_root=shapenet_root, dexycb_root=dexycb_root)
    check_object_boxes(index, n, object_vertices, object_models)
    eval_meshes = layout.evaluated if eval_meshes is None else bool(eval_meshes)
    if eval_meshes and (mano_root is None or object_models is None):
        root = "shapenet_root" if layout.dataset == "obman" else "dexycb_root"
        need = " and ".join(
            ([] if mano_root is not None else ["mano_root (--mano-root: the hands)"])
            + ([] if object_models is not None else
               [f"{root} (--{root.replace('_', '-')}: the objects)"]))
        raise ConfigError(f"stage {layout.stage!r} is one gSDF evaluates: its _evaluate opens "
                          f"{layout.mesh('mesh_hand', '<key>')} and mesh_obj/<key>.obj, "
                          f"which need {need}; or export without them (eval_meshes=False, "
                          "--no-eval-meshes)")
    originals = None
    if dexycb_root is not None:
        if layout.dataset != "dexycb":
            raise ConfigError("dexycb_root is for DexYCB builds; this build is "
                              f"{layout.dataset!r}")
        originals = Path(os.fspath(dexycb_root))
        if not originals.is_dir():
            raise ConfigError(f"dexycb_root {originals} is not a directory")
        if not images:
            log.warning("dexycb_root is unused with images=False, except for the camera and "
                        "bbox, which refer to the original images")
    lmdb_mod = require("lmdb") if lmdb and layout.reads_sdf else None
    if not images:
        log.warning("images=False: no images are written; gSDF cannot load this export "
                    "without adding them")
    to = Path(to_dir)
    reader = ShardReader(index.shard_paths)
    try:
        keys = _checked_keys(index, reader, n, layout, originals)  # all checked before writing
        model = None
        if mano_root is not None and (layout.dataset == "dexycb" or eval_meshes):
            from .mano import load_mano

            model = load_mano(mano_root, "right")
        elif layout.dataset == "dexycb":
            log.warning("no mano_root: DexYCB hand_trans is written as null (gSDF reads it "
                        "but does not use it)")
        _check_target(to, overwrite)
        result = _write(index, reader, layout, keys, Target(to), images=images,
                        lmdb_mod=lmdb_mod,
                        npz=npz, object_vertices=object_vertices, model=model, tag=tag,
                        map_size=map_size, progress=progress, originals=originals,
                        object_models=object_models,
                        meshes=_EvalMeshes(model, object_models) if eval_meshes else None)
    finally:
        reader.close()
    log.info("exported %d samples of %s %s to %s (gSDF layout, stage %s)", n, index.dataset,
             index.split, to, layout.stage)
    return result


def original_image_path(dexycb_root: Path, extra: dict) -> Path:
    """``<root>/<subject>/<sequence>/<serial>/color_<frame:06d>.jpg`` of a sample's
    ``meta_json`` (names already checked by :func:`dexycb_key`: no separators, no dots)."""
    return (Path(dexycb_root) / extra["subject"] / extra["sequence"] / extra["serial"]
            / f"color_{int(extra['frame']):06d}.jpg")


def _checked_keys(index, reader: ShardReader, n: int, layout: GsdfLayout,
                  originals: Path | None = None) -> list:
    """The gSDF key of each of the first ``n`` samples, all checked (ids, sides, names,
    uniqueness, the original image under ``originals``); DatasetError naming the shard
    otherwise."""
    keys, seen, warned = [], {}, False
    for i in range(n):
        k, row = int(index.shard[i]), int(index.row[i])
        where = f"{index.shard_paths[k]}: sample {index.sample_id[i]!r}"
        sid = checked_sample_id(index.sample_id[i], index.shard_paths[k])
        K = reader.meta(k)["camera_intrinsics"][row].astype(np.float64)
        cam = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        if (layout.dataset == "obman" and not warned
                and not np.allclose(cam, OBMAN_GSDF_CAMERA, atol=1e-3)):
            log.warning("%s: camera %s differs from the one gSDF's ObMan loader assumes %s",
                        where, cam, OBMAN_GSDF_CAMERA)
            warned = True
        side = reader.meta(k)["hand_side"][row]
        side = side.decode() if isinstance(side, bytes) else str(side)
        if side != "right":
            raise DatasetError(f"{where}: a {side} hand; gSDF reads right hands only")
        extra = reader.meta_json(k, row) if layout.dataset == "dexycb" else None
        key = sid if layout.dataset == "obman" else dexycb_key(extra, where)
        if originals is not None and not original_image_path(originals, extra).is_file():
            raise DatasetError(f"{where}: original image {original_image_path(originals, extra)}"
                               " not found (is dexycb_root the DexYCB folder of this build?)")
        if key in seen:
            raise DatasetError(f"{where}: gSDF key {key!r} is also sample {seen[key]!r}'s")
        seen[key] = sid
        keys.append(key)
    return keys


def _annotation(s: _Sample, m: dict, row: int, extra: dict, dataset: str, sid: str,
                where: str, model, originals: bool = False) -> dict:
    """One sample's COCO annotation (gSDF's fields, camera frame, metres; see the module
    docstring); ``originals``: the camera and box of the original DexYCB image."""
    T = s.object_transform
    # cocoify_obman takes the polar rotation of the affine transform; cocoify_dexycb the
    # rotation of pose_y as it is
    obj = object_pose(s, s.rotation if dataset == "obman" else T[:3, :3], T[:3, 3], dataset)
    ann = {"id": int(sid), "image_id": int(sid),
           "hand_joints_3d": _tolist(s.joints_cam),
           "hand_poses": _tolist(m["mano_pose"][row]),
           "hand_shapes": _tolist(m["mano_betas"][row]),
           **{f: _tolist(v) for f, v in obj.items()},
           "sdf_scale": _tolist(s.scale), "sdf_offset": _tolist(s.offset)}
    if dataset == "obman":
        ann["bbox"] = list(OBMAN_BBOX)
        return ann
    K = m["camera_intrinsics"][row].astype(np.float64)
    ann["bbox"] = _tolist(dexycb_crop_bbox(extra, obj["obj_corners_3d"], s.joints_cam, where,
                                           crop=not originals))
    if originals:
        K = np.asarray(extra["intrinsics_full"], np.float64).reshape(3, 3)
    ycb_id = extra.get("ycb_id")
    if isinstance(ycb_id, bool) or not isinstance(ycb_id, int) or not 1 <= ycb_id <= 21:
        raise DatasetError(f"{where}: DexYCB metadata has no grasped object id (1..21), got "
                           f"{ycb_id!r}")
    ann.update(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
               ycb_id=ycb_id)
    ann["hand_trans"] = (_tolist(hand_trans(model, s.wrist, m["mano_betas"][row]))
                         if model is not None else [None, None, None])
    return ann


def _write(index, reader: ShardReader, layout: GsdfLayout, keys: list, to: Target, *, images,
           lmdb_mod, npz, object_vertices, model, tag, map_size, progress,
           originals: Path | None = None, object_models=None, meshes=None) -> dict:
    dataset, n = layout.dataset, len(keys)
    dbs = {}
    gsdf_images, ids = [], []
    info = {"description": "sdfprep export (format gsdf)", "dataset": dataset,
            "sdfprep_split": index.split, "stage": layout.stage,
            "images": "original" if originals is not None else "sdfprep crop"}
    try:
        if lmdb_mod is not None:
            for name in ("sdf_hand", "sdf_obj") + (("rgb",) if images else ()):
                p = to.lmdb_dir(layout.lmdb(name))  # opened at once, as checked
                dbs[name] = _Lmdb(lmdb_mod, p, layout.lmdb_name(name), name != "rgb", map_size)
        with to.scratch(layout.annotation() + ".lines") as lines:
            for i, key in enumerate(keys):
                sid = index.sample_id[i]
                k, row = int(index.shard[i]), int(index.row[i])
                where = f"{index.shard_paths[k]}: sample {sid}"
                s = _Sample(reader, k, row, dataset, object_vertices, sid, object_models)
                extra = reader.meta_json(k, row)
                ann = _annotation(s, reader.meta(k), row, extra, dataset, sid, where, model,
                                  originals is not None)
                lines.write(json.dumps(ann, separators=(",", ":")) + "\n")
                gsdf_images.append({"id": int(sid), "file_name": key})
                ids.append(sid)
                _save_npz(_writable(to, layout.norm_npz(key)), offset=s.offset, scale=s.scale)
                if layout.reads_sdf:
                    _write_sdf(s, to, layout, key, dbs, npz)
                if meshes is not None:
                    for kind, mesh in (("mesh_hand", meshes.hand(s, reader.meta(k), row, extra)),
                                       ("mesh_obj", meshes.object(s, reader.meta(k), row))):
                        _atomic_write(_writable(to, layout.mesh(kind, key)), obj_bytes(*mesh))
                if images and originals is not None:
                    _write_original_image(original_image_path(originals, extra), where, to,
                                          layout, key, ann["bbox"], dbs)
                elif images:
                    _write_image(reader, k, row, where, to, layout, key, ann["bbox"], dbs)
                if progress is not None:
                    progress(i + 1, n)
            for db in dbs.values():
                db.finish()
            anno_path = _write_annotation(to, layout.annotation(), gsdf_images, lines, info)
    finally:
        for db in dbs.values():
            db.close()
    split_path = _writable(to, layout.split_file(tag))
    _atomic_write(split_path, json.dumps(ids, indent=1).encode())
    gsdf_split = f"{layout.stage}_{tag}".split("_", 1)[1]
    return {"samples": n, "to_dir": str(to.root), "dataset": dataset, "split": index.split,
            "stage": layout.stage, "gsdf_split": gsdf_split, "annotation": str(anno_path),
            "split_file": str(split_path), "lmdb": [str(db.path) for db in dbs.values()]}


class _EvalMeshes:
    """The ground-truth meshes of gSDF's evaluation, from a build: camera frame (OpenCV
    axes), metres, as ``cocoify_dexycb.py`` writes them and ``obman.py`` reads them.

    The hand is the MANO hand of the stored pose and shape with gSDF's closed wrist
    (``closed_fmano.npy``: MANO's 1538 faces and the reference's 14-triangle cap, which
    :func:`sdfprep.mano.close_wrist` ``cap="reference"`` builds). Its translation: ObMan the
    fit's own (``meta_json['mano_trans']``, the MANO fit of ``verts_3d``), DexYCB
    ``wrist - J_0(betas)`` (:func:`hand_trans`). The object is its model posed with the
    stored ``object_transform`` (the model's faces).
    """

    def __init__(self, model, object_models):
        from .mano import close_wrist

        self.model = model
        self.faces = close_wrist(model.faces, cap="reference")
        self.object_models = object_models

    def hand(self, s: _Sample, m: dict, row: int, extra: dict):
        from .export_models import hand_vertices

        betas = m["mano_betas"][row]
        trans = extra.get("mano_trans")
        if trans is None:
            trans = hand_trans(self.model, s.wrist, betas)
        return hand_vertices(self.model, m["mano_pose"][row], betas, trans), self.faces

    def object(self, s: _Sample, m: dict, row: int):
        v, f = self.object_models(m["object_model_id"][row].decode())
        T = s.object_transform
        return np.asarray(v, np.float64) @ T[:3, :3].T + T[:3, 3], f


def _id_list_of(out_dir) -> dict | None:
    """The ``id_list`` a build's manifest records (``--ids``), None for shard files or a
    build of a whole split."""
    from .store.records import Manifest

    if not (isinstance(out_dir, (str, os.PathLike)) and Path(out_dir).is_dir()):
        return None
    return Manifest.load(Path(out_dir)).id_list


def _writable(to: Target, rel: str) -> Path:
    """The path of file ``rel`` in the export, every folder above it checked to be a real
    directory inside the target (created if missing)."""
    return to.path(rel)


def _write_sdf(s: _Sample, to: Target, layout: GsdfLayout, key: str, dbs: dict,
               npz: bool) -> None:
    for name, mesh in (("sdf_hand", "hand"), ("sdf_obj", "obj")):
        if npz:
            _save_npz(_writable(to, layout.sdf_npz(name, key)), **s.npz(mesh))
        if name in dbs:
            value, pos, neg = _lmdb_sdf(s, mesh)
            dbs[name].put(key, value, pos, neg)


def _write_image(reader: ShardReader, k: int, row: int, where: str, to: Target,
                 layout: GsdfLayout, key: str, bbox, dbs: dict) -> None:
    jpg = reader.payload(k, "images", row)
    if not jpg:
        raise DatasetError(f"{where}: no embedded image (built with --no-images?); export "
                           "with images=False")
    _atomic_write(_writable(to, layout.image(key)), jpg)
    if "rgb" in dbs:
        im = _decode_rgb(jpg, where)
        if layout.dataset == "obman" and im.size != (GSDF_IMAGE_SIZE, GSDF_IMAGE_SIZE):
            raise DatasetError(f"{where}: ObMan image is {im.size}, gSDF reads 256 x 256")
        dbs["rgb"].put(key, gsdf_patch(im, bbox))


def _write_original_image(path: Path, where: str, to: Target, layout: GsdfLayout, key: str,
                          bbox, dbs: dict) -> None:
    """Copy an original DexYCB colour file (bounded read, checked to decode at 640 x 480)
    and put gSDF's patch of it into the image LMDB."""
    from ._files import read_bounded

    jpg = read_bounded(path, DEXYCB_IMAGE_MAX_BYTES, "DexYCB colour image", DatasetError)
    # 640 x 480: the size DexYCB's intrinsics (and so the annotation's camera) are for
    im = _decode_rgb(jpg, where, f"original image {path}", DEXYCB_IMAGE_SIZE)
    _atomic_write(_writable(to, layout.image(key)), jpg)
    if "rgb" in dbs:
        dbs["rgb"].put(key, gsdf_patch(im, bbox))


__all__ = ["GsdfLayout", "box_corners", "dexycb_key", "export_gsdf", "gsdf_bbox",
           "gsdf_layout", "gsdf_patch", "hand_trans", "object_pose", "original_image_path",
           "project"]
