"""Dataset readers: the real on-disk layouts of ObMan and DexYCB -> HandObjectSample records.

Readers are small picklable objects (a config dataclass each); ``load(sample_id)`` returns a
:class:`HandObjectSample` in the camera frame (OpenCV axes, metres).
"""

from .base import HandObjectSample, SampleReader
from .dexycb import DexYCBConfig, DexYCBReader, count_filters, export_id_list
from .idlists import IdList, read_id_list, resolve_dexycb_keys, restrict_ids
from .obman import ObManConfig, ObManReader

__all__ = ["DexYCBConfig", "DexYCBReader", "HandObjectSample", "IdList", "ObManConfig",
           "ObManReader", "SampleReader", "count_filters", "export_id_list", "read_id_list",
           "resolve_dexycb_keys", "restrict_ids"]
