"""Fixtures for the MANO tests: the synthetic stand-in written to a temporary folder.

Real MANO data never enters the repository; every test builds its files here at run time.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdfprep.mano import load_mano
from sdfprep.synthetic.mano import write_synthetic_mano

#: Globals the real MANO_RIGHT.pkl / MANO_LEFT.pkl reference (the v1.2 files shipped in
#: zerchen/gSDF `common/mano/assets/`, inspected with a stub unpickler, no chumpy).
REAL_PICKLE_GLOBALS = {
    "chumpy.ch Ch",
    "chumpy.reordering Select",
    "scipy.sparse.csc csc_matrix",
    "numpy.core.multiarray _reconstruct",
    "numpy ndarray",
    "numpy dtype",
    "__builtin__ set",
}

MIRROR = np.array([-1.0, 1.0, 1.0])


@pytest.fixture(scope="session")
def mano_dir(tmp_path_factory):
    """Folder with MANO_RIGHT.pkl / MANO_LEFT.pkl pickled like the real (chumpy) files."""
    folder = tmp_path_factory.mktemp("mano_chumpy")
    write_synthetic_mano(folder, chumpy_format=True)
    return folder


@pytest.fixture(scope="session")
def clean_mano_dir(tmp_path_factory):
    """Folder with chumpy-free ("cleaned") copies, loadable by smplx."""
    folder = tmp_path_factory.mktemp("mano_clean")
    write_synthetic_mano(folder, chumpy_format=False)
    return folder


@pytest.fixture(scope="session")
def right_model(mano_dir):
    return load_mano(mano_dir, "right")


@pytest.fixture(scope="session")
def left_model(mano_dir):
    return load_mano(mano_dir, "left")


@pytest.fixture(scope="session")
def models(right_model, left_model):
    return {"right": right_model, "left": left_model}


def random_pose(rng, n, ncomps=45, scale=0.6):
    """(n, 3 + ncomps) PCA poses: global rotation ~ N(0, 1) rad, coefficients ~ N(0, scale)."""
    return np.concatenate([rng.normal(size=(n, 3)), scale * rng.normal(size=(n, ncomps))], axis=1)
