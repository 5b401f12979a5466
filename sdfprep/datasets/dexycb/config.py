"""DexYCB reader options (:class:`DexYCBConfig`) and the dataset's fixed constants."""

from __future__ import annotations

import numbers
import os
from dataclasses import dataclass

from ...errors import ConfigError
from ...geometry.contact import CONTACT_RULES
from ...tolerances import CONTACT_THRESHOLD_M
from .splits import normalise_setup

#: Side of the square crop taken from the 640 x 480 colour image (pixels).
CROP_SIZE = 480
#: Side of the resized training crop (pixels).
OUT_SIZE = 256
JPEG_QUALITY = 95
#: Default contact threshold (metres): hand and object at most 5 mm apart.
CONTACT_THRESHOLD = CONTACT_THRESHOLD_M
_SIDES = ("right", "left")
#: Largest frame step accepted (a DexYCB sequence has fewer frames than this).
MAX_FRAME_STEP = 1000


def _as_path_str(value, name) -> str:
    if isinstance(value, (str, os.PathLike)) and os.fspath(value):
        return os.fspath(value)
    raise ConfigError(f"DexYCBConfig.{name} must be a non-empty path, got {value!r}")


@dataclass(frozen=True)
class DexYCBConfig:
    """Options of a :class:`DexYCBReader`.

    Attributes
    ----------
    dexycb_root : str
        ``$DEX_YCB_DIR`` (subjects, ``calibration/``, ``models/``).
    mano_root : str
        Folder (or file) with ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` (see :func:`load_mano`).
    setup : {"s0", "s1", "s2", "s3"}
        Official setup; "S0" etc. accepted and stored lower-case.
    subset : {"train", "val", "test"}
    sides : tuple of str
        Hand sides kept by the side filter of :func:`count_filters` (default right only,
        as AlignSDF/gSDF). :meth:`DexYCBReader.sample_ids` is never filtered.
    strict : bool
        Require the official layout (10 subjects x 100 sequences) so indices are the
        toolkit's; False reads partial copies (indices then differ from published lists).
    frame_step : int
        Keep only frames whose index within their sequence is a multiple of this (1: every
        frame, the default and the AlignSDF lists; 5: gSDF's ``s0`` lists, which keep
        frames 0, 5, 10, ... of every (sequence, camera)). Sample ids stay the toolkit
        indices of the kept frames (not renumbered), so they match gSDF's published ids.
        Applied by :meth:`DexYCBReader.sample_ids`.
    wrist_cap : {"reference", "single_fan"}
        How the hand's wrist is closed (:func:`sdfprep.mano.close_wrist`; default the
        reference's two fans).
    hand_labels : str, optional
        The user's ``face2label_sealed.npy``; default: labels from the skinning weights.
    """

    dexycb_root: str
    mano_root: str
    setup: str = "s0"
    subset: str = "train"
    sides: tuple[str, ...] = ("right",)
    strict: bool = True
    frame_step: int = 1
    wrist_cap: str = "reference"
    hand_labels: str | None = None

    def __post_init__(self):
        from ..base import check_hand_options

        check_hand_options(self, "DexYCBConfig")
        object.__setattr__(self, "dexycb_root", _as_path_str(self.dexycb_root, "dexycb_root"))
        object.__setattr__(self, "mano_root", _as_path_str(self.mano_root, "mano_root"))
        setup, subset = normalise_setup(self.setup, self.subset)
        object.__setattr__(self, "setup", setup)
        object.__setattr__(self, "subset", subset)
        sides = (self.sides,) if isinstance(self.sides, str) else self.sides
        try:
            sides = tuple(str(s).lower() for s in sides)
        except TypeError:
            raise ConfigError(f"DexYCBConfig.sides must be a tuple of 'right'/'left', "
                              f"got {self.sides!r}") from None
        if not sides or any(s not in _SIDES for s in sides) or len(set(sides)) != len(sides):
            raise ConfigError(f"DexYCBConfig.sides must be a non-empty subset of "
                              f"('right', 'left') without repeats, got {self.sides!r}")
        object.__setattr__(self, "sides", sides)
        if not isinstance(self.strict, bool):
            raise ConfigError(f"DexYCBConfig.strict must be a bool, got {self.strict!r}")
        step = self.frame_step
        if isinstance(step, bool) or not isinstance(step, numbers.Integral) \
                or not 1 <= step <= MAX_FRAME_STEP:
            raise ConfigError(f"DexYCBConfig.frame_step must be an int from 1 to "
                              f"{MAX_FRAME_STEP}, got {step!r}")
        object.__setattr__(self, "frame_step", int(step))

    @property
    def split(self) -> str:
        return f"{self.setup}_{self.subset}"


__all__ = ["CONTACT_RULES", "CONTACT_THRESHOLD", "CROP_SIZE", "DexYCBConfig", "JPEG_QUALITY",
           "MAX_FRAME_STEP", "OUT_SIZE"]
