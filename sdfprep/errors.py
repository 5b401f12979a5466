"""Typed errors raised by the sdfprep library.

The library never prints or exits; the CLI turns these into messages and exit codes.
Every error that concerns one input sample names that sample (or file) in its message,
so a manifest entry built from ``str(error)`` is enough to find the problem.
"""

from __future__ import annotations


class SdfprepError(Exception):
    """Base class of every error sdfprep raises on purpose."""

    #: Process exit code the CLI uses for this class of error.
    exit_code = 1


class ConfigError(SdfprepError):
    """A configuration value or command-line option is invalid."""

    exit_code = 2


class MissingDependencyError(SdfprepError):
    """An optional accelerator or system library is needed but not importable."""

    exit_code = 3


class MeshError(SdfprepError):
    """A mesh is unusable: empty, NaN/inf vertices, out-of-range faces, zero area, ..."""


class ModelFileError(SdfprepError):
    """A MANO model file is missing, truncated or does not have MANO's structure."""


class DatasetError(SdfprepError):
    """A dataset file is missing or does not have the layout the reader expects."""


class SampleError(SdfprepError):
    """Processing one sample failed; ``sample_id`` says which one."""

    def __init__(self, sample_id: str, reason: str):
        super().__init__(f"sample {sample_id}: {reason}")
        self.sample_id = sample_id
        self.reason = reason
