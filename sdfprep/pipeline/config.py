"""Build configuration: everything that changes the output, frozen and hashed.

The resolved config is written (as JSON, with its sha256) into every shard and into the
manifest, so an output directory says exactly how it was made, and a rerun with a different
config refuses to mix with it (unless told to overwrite).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from ..errors import ConfigError
from ..geometry.contact import CONTACT_RULES
from ..geometry.double_sided import DoubleSidedConfig
from ..geometry.sampling import SamplingConfig
from ..store.shard import SHARD_FORMAT_VERSION
from ..tolerances import NO_INTERIOR_MIN_INSIDE_FRACTION

#: Version of the signing engine's results (bump when stored SDFs of the same inputs change):
#: part of every build's config, so a rerun over an older build's shards refuses to mix them.
#: 2: twin faces reduced to a single-sided mesh, certified float64 distances.
#: 3: the reference's wrist cap (two fans from vertices 122 and 215), hand-surface points
#: labelled by their source triangle, the implausible-hand filter.
ENGINE_VERSION = 3

#: On-disk format version of shards and manifest (bump on incompatible change).
FORMAT_VERSION = SHARD_FORMAT_VERSION

COMPRESSIONS = ("gzip", "lzf", "none")
PRECISIONS = ("1um", "float32", "float16")


@dataclass(frozen=True)
class BuildConfig:
    """How samples are built and stored (independent of the dataset's paths).

    Attributes
    ----------
    seed : int
        Base seed; each sample's generator is seeded from (seed, dataset, split, sample id),
        so a sample's points do not depend on worker count, shard or --limit.
    shard_size : int
        Input samples per shard (kept ones are written; rejected/failed are recorded).
    compression : {"gzip", "lzf", "none"}
        HDF5 filter for the point arrays (with byte shuffle).
    compression_level : int
        gzip level 1-9.
    precision : {"1um", "float32", "float16"}
        How point coordinates and SDFs are stored. "1um" (default): float32 rounded to
        1e-6 m by HDF5's scale-offset filter (error <= 1 um, ~0.56 MB per sample);
        "float32": lossless (~0.77 MB); "float16": ~1e-4 m resolution (~0.43 MB).
    embed_images : bool
        Store the sample's image bytes in the shard.
    contact_threshold : float or None
        Reject samples whose hand-object distance exceeds this (metres); None = no filter.
    contact_rule : {"vertex", "mesh"}
        Which distance the contact filter uses: vertex-to-vertex (the default: object
        vertices against a KD-tree of the hand vertices, what produced the released DexYCB
        id lists) or mesh-to-mesh (python-fcl, 0 when one solid contains the other: the
        paper's sentence). Both through :func:`sdfprep.geometry.contact.in_contact`, the same
        decision as the DexYCB dry run.
    reject_double_sided : bool
        Drop samples whose object (or hand) fails the double-sided test.
    min_inside_fraction : float
        Reject a sample ("no_interior_object" / "no_interior_hand") when fewer than this
        fraction of the points drawn near a mesh's surface are inside it: no stored mesh
        without an inside.
    flag_only : bool
        The filters flag instead of reject (a build of a published id list, ``--ids``): a
        sample one of them would reject is built anyway, and the first such reason is its
        ``flag`` in the manifest. The dataset's cheap prefilters (DexYCB: hand side, invalid
        frames) still reject: an invalid frame has no hand to build.
    check_plausibility : bool
        Reject a sample ("implausible_hand") whose dataset wrist joint is farther from the
        wrist of its own MANO hand than ``tolerances.WRIST_DISCREPANCY_MAX_M`` allows for
        the dataset (a zeroed or corrupt annotation).
    engine_version : int
        :data:`ENGINE_VERSION` of the code that built it (not a choice; recorded and hashed).
    sampling, double_sided : configs of the engine.
    """

    seed: int = 0
    shard_size: int = 256
    compression: str = "gzip"
    compression_level: int = 4
    precision: str = "1um"
    embed_images: bool = True
    contact_threshold: float | None = None
    contact_rule: str = "vertex"
    reject_double_sided: bool = True
    min_inside_fraction: float = NO_INTERIOR_MIN_INSIDE_FRACTION
    check_plausibility: bool = True
    flag_only: bool = False
    engine_version: int = ENGINE_VERSION
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    double_sided: DoubleSidedConfig = field(default_factory=DoubleSidedConfig)

    def __post_init__(self):
        if self.shard_size < 1:
            raise ConfigError(f"shard size must be >= 1, got {self.shard_size}")
        if self.compression not in COMPRESSIONS:
            raise ConfigError(
                f"compression must be one of {COMPRESSIONS}, got {self.compression!r}")
        if not 1 <= self.compression_level <= 9:
            raise ConfigError(f"compression level must be 1-9, got {self.compression_level}")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.contact_rule not in CONTACT_RULES:
            raise ConfigError(f"contact rule must be one of {CONTACT_RULES}, "
                              f"got {self.contact_rule!r}")
        if self.contact_threshold is not None and self.contact_threshold < 0:
            raise ConfigError("contact threshold must be >= 0 metres")
        if not 0.0 <= self.min_inside_fraction < 1.0:
            raise ConfigError(
                f"min_inside_fraction must be in [0, 1), got {self.min_inside_fraction}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sampling"]["noise_sigmas"] = list(self.sampling.noise_sigmas)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> BuildConfig:
        d = dict(d)
        sampling = SamplingConfig(**{**d.pop("sampling"),})
        double_sided = DoubleSidedConfig(**d.pop("double_sided"))
        return cls(sampling=sampling, double_sided=double_sided, **d)


def config_hash(payload: dict) -> str:
    """sha256 of a JSON document with sorted keys (stable across runs and machines)."""
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def sample_seed(base_seed: int, dataset: str, split: str, sample_id: str) -> int:
    """Seed of one sample's generator: a hash of (base seed, dataset, split, sample id)."""
    h = hashlib.sha256(f"{base_seed}/{dataset}/{split}/{sample_id}".encode()).digest()
    return int.from_bytes(h[:8], "little")
