"""Checks on the REAL MANO files; skipped unless SDFPREP_MANO_DIR names a folder holding
MANO_RIGHT.pkl and MANO_LEFT.pkl (licensed data, never in the repository or CI)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from sdfprep.mano import close_wrist, find_boundary_loops, hand_part_labels, load_mano, mano_forward

MANO_DIR = os.environ.get("SDFPREP_MANO_DIR")
pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not MANO_DIR,
                       reason="set SDFPREP_MANO_DIR to the folder with the MANO pkl files"),
]


@pytest.mark.parametrize("side", ["right", "left"])
def test_real_model_loads_and_closes(side):
    model = load_mano(Path(MANO_DIR), side)
    assert "chumpy" not in sys.modules
    assert model.shapedirs.shape == (778, 3, 10)
    loops = find_boundary_loops(model.faces)
    assert [len(loop) for loop in loops] == [16]
    closed = close_wrist(model.faces)
    out = mano_forward(model, np.zeros(48), pose_format="axisang", flat_hand_mean=False)
    mesh = trimesh.Trimesh(out.vertices, closed, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert 0.1 < np.linalg.norm(out.joints[12] - out.joints[0]) < 0.25
    labels = hand_part_labels(model)
    assert set(labels[:, 0].tolist()) == set(range(6))


def test_real_right_model_gets_the_closed_fmano_cap():
    """On the real right model the default cap is closed_fmano.npy's rows 1538-1551 (each the
    same oriented triangle, possibly rotated), and the loop is the documented one."""
    from sdfprep.mano.constants import REFERENCE_WRIST_LOOP

    from .test_mano_wrist_cap import REFERENCE_CAP, canon

    model = load_mano(Path(MANO_DIR), "right")
    (loop,) = find_boundary_loops(model.faces)
    k = loop.tolist().index(REFERENCE_WRIST_LOOP[0])
    assert tuple(np.roll(loop, -k).tolist()) == REFERENCE_WRIST_LOOP
    cap = close_wrist(model.faces)[1538:]
    assert [canon(t) for t in cap] == [canon(t) for t in REFERENCE_CAP]
