"""Licence-free synthetic stand-ins for the licensed inputs (tests, demo, benchmarks).

Nothing here reads or contains licensed data: every file is generated, deterministically
from a seed, in the on-disk layout of the real release so that the real readers and the
real build run on it unchanged.

Modules
-------
obman
    A synthetic ObMan tree with messy ShapeNet-like models (:func:`obman.write_synthetic_obman`).
dexycb
    A synthetic DexYCB tree with the official structure (:func:`dexycb.write_synthetic_dexycb`).
mano
    A hand-like model with exactly MANO's structure, pickled like the real
    ``MANO_{RIGHT,LEFT}.pkl`` files (:func:`mano.write_synthetic_mano`).
shapes
    Mesh primitives and helpers shared by the generators (:func:`shapes.doubled`, ...).

The real code (:mod:`sdfprep.datasets`, :mod:`sdfprep.mano`, ...) never imports this
package; it depends on the real code, not the reverse. The submodules are not imported
here, so ``import sdfprep.synthetic`` is cheap.
"""
