"""What an export reads besides the build: the object models and the MANO hand.

A build stores everything its exports need per sample except the meshes themselves, which
gSDF's evaluation opens (``mesh_hand/<key>.obj``, ``mesh_obj/<key>.obj``; and the object
boxes of a build made before they were stored): :class:`ObjectModels` reads an object's
model from the dataset folders by the stored ``object_model_id``, exactly as the build's
readers read it, and :func:`hand_vertices` poses MANO from the stored pose and shape.

Frames: models in their model frame (the file's), posed hands in the camera frame (OpenCV
axes); metres.
"""

from __future__ import annotations

import logging
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np

from .errors import DatasetError

log = logging.getLogger(__name__)

#: Models kept in memory by one :class:`ObjectModels` (ShapeNet models reach ~100k vertices).
MODEL_CACHE_SIZE = 16


class ObjectModels:
    """``object_model_id -> (vertices, faces)``: an object's model as the build's reader read
    it, from the dataset folders.

    Parameters
    ----------
    shapenet_root : path, optional
        ShapeNetCore.v2 (ObMan's objects, ``shapenet/<synset>/<model>``): the model's
        ``model_normalized.pkl`` when present, else ``model_normalized.obj``, as
        :class:`sdfprep.datasets.obman.ObManReader` reads them.
    dexycb_root : path, optional
        The DexYCB folder (``ycb/<name>``): ``models/<name>/textured_simple.obj``, as
        :class:`sdfprep.datasets.dexycb.DexYCBReader` reads it.

    Calling it returns ``vertices`` (V, 3) float64 (model frame, the file's units: metres
    for YCB, ShapeNet's unit box) and ``faces`` (F, 3) int64, read-only. Raises DatasetError
    for an id of another kind, a folder that was not given (naming the option), a name
    that is not a plain directory name or not a YCB object, or missing and corrupt files;
    MeshError for an unusable mesh.
    """

    def __init__(self, shapenet_root=None, dexycb_root=None):
        self.shapenet_root = None if shapenet_root is None else os.fspath(shapenet_root)
        self.dexycb_root = None if dexycb_root is None else Path(os.fspath(dexycb_root))
        self._cache: OrderedDict = OrderedDict()

    def __call__(self, object_model_id: str) -> tuple[np.ndarray, np.ndarray]:
        hit = self._cache.get(object_model_id)
        if hit is not None:
            self._cache.move_to_end(object_model_id)
            return hit
        v, f = self._load(object_model_id)
        v.setflags(write=False)
        f.setflags(write=False)
        self._cache[object_model_id] = (v, f)
        while len(self._cache) > MODEL_CACHE_SIZE:
            self._cache.popitem(last=False)
        return v, f

    def _load(self, object_model_id: str) -> tuple[np.ndarray, np.ndarray]:
        from .datasets.shapenet import load_shapenet_model, parse_obj

        kind, _, name = str(object_model_id).partition("/")
        if kind == "shapenet":
            if self.shapenet_root is None:
                raise DatasetError(f"object {object_model_id!r}: the ShapeNet model is needed; "
                                   "give --shapenet-root (shapenet_root)")
            synset, _, model = name.partition("/")
            v, f, _ = load_shapenet_model(self.shapenet_root, synset, model)
            return v, f
        if kind == "ycb":
            from .datasets.dexycb.splits import YCB_CLASSES

            if self.dexycb_root is None:
                raise DatasetError(f"object {object_model_id!r}: the YCB model is needed; give "
                                   "--dexycb-root (dexycb_root)")
            if name not in YCB_CLASSES.values():  # also keeps the name a plain folder name
                raise DatasetError(f"object {object_model_id!r} is not one of DexYCB's YCB "
                                   "objects")
            path = self.dexycb_root / "models" / name / "textured_simple.obj"
            if not path.is_file():
                raise DatasetError(f"{path}: YCB model {name} not found")
            return parse_obj(str(path))
        raise DatasetError(f"object model id {object_model_id!r} is neither shapenet/... nor "
                           "ycb/...")


def hand_vertices(model, pose, betas, trans) -> np.ndarray:
    """(778, 3) float64: the MANO hand of a stored sample, camera frame, metres.

    Parameters
    ----------
    model : ManoModel
        The right hand's model (:func:`sdfprep.mano.load_mano`).
    pose : (48,) float
        The stored ``mano_pose``: global rotation in the camera frame, then 15 joints,
        absolute (the mean included), radians.
    betas : (10,) float
    trans : (3,) float
        MANO's translation (metres), added after skinning.
    """
    from .mano import mano_forward

    return mano_forward(model, np.asarray(pose, np.float64), np.asarray(betas, np.float64),
                        trans=np.asarray(trans, np.float64), pose_format="axisang",
                        flat_hand_mean=True).vertices


def obj_bytes(vertices, faces) -> bytes:
    """A Wavefront OBJ of a triangle mesh: ``v x y z`` lines (metres, 10 significant digits:
    below 0.1 um at 1 m) then ``f a b c`` lines (1-based), what trimesh and gSDF read."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64) + 1
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise DatasetError(f"mesh of vertices {v.shape} and faces {f.shape} is not a "
                           "triangle mesh")
    lines = [f"v {x:.10g} {y:.10g} {z:.10g}" for x, y, z in v.tolist()]
    lines += [f"f {a} {b} {c}" for a, b, c in f.tolist()]
    return ("\n".join(lines) + "\n").encode("ascii")


__all__ = ["MODEL_CACHE_SIZE", "ObjectModels", "hand_vertices", "obj_bytes"]
