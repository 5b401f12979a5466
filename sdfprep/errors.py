"""Typed errors raised by the sdfprep library.

The library never prints or exits; the CLI turns these into messages and exit codes.
Every error that concerns one input sample names that sample (or file) in its message,
so a manifest entry built from ``str(error)`` is enough to find the problem.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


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


class TrainingError(SdfprepError):
    """Training cannot go on: a non-finite loss, an unreadable or foreign checkpoint."""


@contextmanager
def error_context(context: str) -> Iterator[None]:
    """Name what was being read in any :class:`SdfprepError` raised inside.

    The error keeps its class and traceback; its message gains the prefix ``"<context>: "``
    (once: an error that already starts with it is left alone). Readers wrap one sample's
    loading in ``error_context("ObMan sample 00000012 (train)")``, so the functions below
    them (file access, parsing) only name their file, and a failure recorded in the manifest
    still says which sample it was.
    """
    try:
        yield
    except SdfprepError as exc:
        message = str(exc)
        if not message.startswith(context):
            exc.args = (f"{context}: {message}",)
        raise
