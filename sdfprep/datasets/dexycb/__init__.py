"""DexYCB: the official layout, splits and crop -> :class:`~sdfprep.datasets.HandObjectSample`.

* :mod:`.config`: :class:`DexYCBConfig` (paths, setup, subset, sides) and the constants
  (crop sizes, default contact threshold and rules);
* :mod:`.splits`: the official S0-S3 splits and the toolkit's sample index;
* :mod:`.crop`: the training crop around the projected wrist and its intrinsics;
* :mod:`.reader`: :class:`DexYCBReader` (labels, MANO and YCB resources, ``load``);
* :mod:`.dryrun`: :func:`count_filters` (the filter chain counted without sampling, with
  the build's contact decision) and :func:`export_id_list`.
"""

from .config import CONTACT_RULES, CONTACT_THRESHOLD, CROP_SIZE, OUT_SIZE, DexYCBConfig
from .crop import crop_geometry, render_crop
from .dryrun import FilterCounts, SampleStatus, count_filters, evaluate_sample, export_id_list
from .reader import DexYCBReader, FrameLabels

__all__ = [
    "CONTACT_RULES", "CONTACT_THRESHOLD", "CROP_SIZE", "OUT_SIZE", "DexYCBConfig",
    "DexYCBReader", "FilterCounts", "FrameLabels", "SampleStatus", "count_filters",
    "crop_geometry", "evaluate_sample", "export_id_list", "render_crop",
]
