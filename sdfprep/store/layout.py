"""Where everything of a build lives: one :class:`BuildLayout` per output directory.

Every path of a build is named here and nowhere else::

    OUT/.sdfprep-build          marker: this directory is an sdfprep build (format, version, time)
    OUT/.sdfprep-lock           advisory lock (``flock``) held by the driver while a build runs
    OUT/build.json              what is being built: dataset, split, reader and build config + hash
    OUT/shards/shard-00000.h5   samples (docs/format.md), final once renamed from a unique
                                temporary name (``shard-00000.h5.tmp-<pid>-<random>``)
    OUT/shards/shard-00000.json the shard's record (:class:`~sdfprep.store.records.ShardRecord`)
    OUT/cache/double_sided/     per-model double-sided results (content-hashed JSON)
    OUT/manifest.json           :class:`~sdfprep.store.records.Manifest`: every input sample
    OUT/scale_factors.json      :class:`~sdfprep.store.records.ScaleSummary`

Only the names matched by :meth:`BuildLayout.is_shard_file` and :meth:`is_shard_temporary`
and the files in :data:`TOP_FILES` are sdfprep's to delete (``--overwrite``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

#: The file that makes a directory an sdfprep build; written when a build starts.
MARKER = ".sdfprep-build"
#: The advisory lock file a running build holds (``fcntl.flock``, POSIX only).
LOCK = ".sdfprep-lock"
#: What a build writes at the top of ``OUT`` that ``--overwrite`` replaces.
TOP_FILES = ("manifest.json", "scale_factors.json")

_SHARD_FILE = re.compile(r"shard-[0-9]{5,}\.(h5|json)")
_SHARD_TEMP = re.compile(r"shard-[0-9]{5,}\.(h5|json)\.tmp.*")


def shard_name(index: int) -> str:
    """``shard-00000``: the stem of shard ``index``'s file and record."""
    return f"shard-{index:05d}"


@dataclass(frozen=True)
class BuildLayout:
    """The paths of one build output directory ``root`` (nothing is created here)."""

    root: Path

    def __init__(self, root):
        object.__setattr__(self, "root", Path(root))

    @property
    def marker(self) -> Path:
        return self.root / MARKER

    @property
    def lock(self) -> Path:
        return self.root / LOCK

    @property
    def build_json(self) -> Path:
        return self.root / "build.json"

    @property
    def manifest(self) -> Path:
        return self.root / "manifest.json"

    @property
    def scale_factors(self) -> Path:
        return self.root / "scale_factors.json"

    @property
    def shards_dir(self) -> Path:
        return self.root / "shards"

    @property
    def double_sided_cache(self) -> Path:
        return self.root / "cache" / "double_sided"

    @staticmethod
    def shard_file(index: int) -> str:
        """Shard ``index``'s file relative to the root, as records and the manifest store it."""
        return f"shards/{shard_name(index)}.h5"

    def shard_path(self, index: int) -> Path:
        return self.root / self.shard_file(index)

    def record_path(self, index: int) -> Path:
        return self.shards_dir / f"{shard_name(index)}.json"

    def resolve(self, relative: str) -> Path:
        """A file named by a record or the manifest (already checked to be relative and
        free of ``..``; see :func:`~sdfprep.store.records.check_relative`)."""
        return self.root / relative

    @staticmethod
    def is_shard_file(name: str) -> bool:
        """A shard file or record name (``shard-NNNNN.h5`` / ``.json``)."""
        return _SHARD_FILE.fullmatch(name) is not None

    @staticmethod
    def is_shard_temporary(name: str) -> bool:
        """A half-written shard file or record (``shard-NNNNN.h5.tmp*``)."""
        return _SHARD_TEMP.fullmatch(name) is not None

    def create(self) -> None:
        """Make ``shards/`` and the double-sided cache directory, each folder checked to be
        a real directory inside the root (a planted link is a ConfigError naming it)."""
        from .._files import Target

        target = Target(self.root)
        target.dir(self.shards_dir.relative_to(self.root))
        target.dir(self.double_sided_cache.relative_to(self.root))
