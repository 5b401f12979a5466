"""Training-side access to sdfprep builds (PyTorch is an optional extra).

* :class:`HandObjectSDFDataset` -- ``torch.utils.data.Dataset`` over a build's shards:
  image, 2 x (500 + 500) SDF points in AlignSDF's network units, labels and targets;
* :class:`EpochSampler` -- sends the epoch with each index (for ``persistent_workers``);
* :func:`sdf_l1_loss` -- the reference's clamped L1 SDF loss;
* :class:`TrainConfig`, :func:`train`, :func:`load_run`, :class:`AlignSDF`,
  :class:`ManoLayer` -- the AlignSDF model (paper's g and c), its differentiable MANO layer
  and the resumable training loop (``sdfprep train``; docs/train.md).

``import sdfprep.train`` does not import torch: the names above are loaded on first access
(raising :class:`~sdfprep.errors.MissingDependencyError` when torch is not installed).
The numpy-only pieces live in :mod:`sdfprep.store.reader` (reading builds) and
:mod:`sdfprep.train.augment`.
"""

from __future__ import annotations

_LAZY = {"HandObjectSDFDataset", "EpochSampler", "sdf_l1_loss", "DEFAULT_ROTATION_DEG",
         "IMAGENET_MEAN", "IMAGENET_STD"}
#: Lazily loaded names of the other modules (the model and its training loop need torch;
#: TrainConfig does not).
_LAZY_FROM = {"TrainConfig": "config", "AlignSDF": "models", "ManoLayer": "mano_layer",
              "train": "trainer", "load_run": "trainer", "TrainResult": "trainer"}

__all__ = sorted(_LAZY | set(_LAZY_FROM))


def __getattr__(name):
    if name in _LAZY:
        from . import dataset

        return getattr(dataset, name)
    if name in _LAZY_FROM:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY_FROM[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
