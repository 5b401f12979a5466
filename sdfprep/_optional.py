"""Imports of native accelerators that fail only when used, with a message saying what to install.

``import sdfprep`` never imports open3d, embreex or python-fcl: a machine without libusb
(open3d) or without a wheel for one of them can still read shards, run the CLI's ``--help``
and use the training package. The first call that needs the library raises
:class:`~sdfprep.errors.MissingDependencyError` naming the package or system library.
"""

from __future__ import annotations

import functools
import importlib

from .errors import MissingDependencyError

_HINTS = {
    "open3d": "pip install open3d; on Debian/Ubuntu it also needs the system library "
    "libusb-1.0 (apt-get install libusb-1.0-0)",
    "embreex": "pip install embreex",
    "fcl": "pip install python-fcl",
    "point_cloud_utils": "pip install point-cloud-utils",
    "h5py": "pip install h5py",
    "igl": "pip install libigl",
    "torch": "pip install torch==2.13.0 (the CPU build)",
}


@functools.cache
def require(module: str):
    """Import and return ``module``, or raise MissingDependencyError with an install hint."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # includes a missing shared library (OSError is wrapped)
        hint = _HINTS.get(module, f"pip install {module}")
        raise MissingDependencyError(
            f"sdfprep needs '{module}' for this operation but it cannot be imported "
            f"({exc}). Install it: {hint}."
        ) from exc
