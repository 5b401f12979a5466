"""Restricted unpickling shared by every reader of pickled dataset and model files.

ObMan's meta files, ShapeNet's ``model_normalized.pkl`` caches and MANO's model files are
pickles. Loading them with plain ``pickle.load`` would execute whatever a (corrupt or
malicious) file references; :class:`RestrictedUnpickler` resolves only numpy's array, dtype and
scalar reconstruction and builtin containers, and refuses every other global. Readers extend it
with stubs for the few foreign classes their files contain (MANO: chumpy, scipy.sparse).
"""

from __future__ import annotations

import functools
import pickle

import numpy as np


@functools.cache
def allowed_globals() -> dict:
    """(module, name) -> object for numpy reconstruction helpers and builtin containers."""
    import builtins
    import codecs
    import copyreg

    recon = np.ndarray.__reduce__(np.zeros(1))[0]  # numpy's multiarray._reconstruct
    scalar = np.float64(0).__reduce__()[0]  # numpy's multiarray.scalar
    allowed = {}
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed[(mod, "_reconstruct")] = recon
        allowed[(mod, "scalar")] = scalar
    try:  # protocol-5 pickles of arrays
        frombuffer = np.ndarray.__reduce_ex__(np.zeros(1), 5)[0]
        for mod in ("numpy.core.numeric", "numpy._core.numeric"):
            allowed[(mod, "_frombuffer")] = frombuffer
    except Exception:  # pragma: no cover - older numpy
        pass
    allowed[("numpy", "ndarray")] = np.ndarray
    allowed[("numpy", "dtype")] = np.dtype
    for mod in ("builtins", "__builtin__"):
        for name in ("list", "dict", "set", "frozenset", "tuple", "object", "int", "float",
                     "complex", "bool", "str", "bytes", "bytearray", "slice"):
            if hasattr(builtins, name):
                allowed[(mod, name)] = getattr(builtins, name)
    allowed[("copy_reg", "_reconstructor")] = copyreg._reconstructor
    allowed[("copyreg", "_reconstructor")] = copyreg._reconstructor
    allowed[("_codecs", "encode")] = codecs.encode  # protocol-2 bytes (latin-1 strings)
    return allowed


class RestrictedUnpickler(pickle.Unpickler):
    """An Unpickler that refuses every global outside :func:`allowed_globals`.

    Subclasses override :meth:`resolve_extra` to map a few more (module, name) pairs to
    stand-ins, and :attr:`refused` to say in which kind of file a global was refused.
    """

    refused = "is not allowed"

    def resolve_extra(self, module: str, name: str):
        return None

    def find_class(self, module, name):
        extra = self.resolve_extra(module, name)
        if extra is not None:
            return extra
        if module.startswith(("numpy.dtypes", "numpy._core.dtypes")) and name.endswith("DType"):
            import numpy.dtypes as nd  # numpy >= 2 pickles dtypes by their DType class

            if hasattr(nd, name):
                return getattr(nd, name)
        try:
            return allowed_globals()[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"global '{module}.{name}' {self.refused}") from None
