"""From a build to the paper's metrics with sdfprep alone: train -> reconstruct -> evaluate."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")
pytest.importorskip("skimage")

from sdfprep.cli.main import main  # noqa: E402

from sdfprep.datasets.obman import ObManReader  # noqa: E402
from sdfprep.train.config import TrainConfig  # noqa: E402
from sdfprep.train.evaluate import evaluate_meshes  # noqa: E402
from sdfprep.train.reconstruct import reconstruct_run  # noqa: E402
from sdfprep.train.trainer import train  # noqa: E402


@pytest.fixture(scope="module")
def short_run(obman_train_data, tmp_path_factory):
    """Two epochs of the real model (g) on 32 x 32 images: a run directory to reconstruct."""
    build, syn = obman_train_data
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run = tmp_path_factory.mktemp("e2e") / "run"
        train(build, run, TrainConfig(mano_root=str(syn.mano_root), image_size=32, n_pos=8,
                                      n_neg=8, batch_size=4, epochs=2, workers=0, seed=1,
                                      snapshot_every=None))
    finally:
        torch.set_num_threads(n)
    return run


def test_reconstruct_then_evaluate(obman_train_data, short_run, tmp_path):
    build, syn = obman_train_data
    out = tmp_path / "meshes"
    r = reconstruct_run(short_run, build, out, resolution=20, bound=0.6, limit=2)
    assert r["samples"] == 2
    preds = sorted(out.glob("*_pred.json"))
    assert len(preds) == 2
    p = json.loads(preds[0].read_text())
    assert np.asarray(p["joints_cam"]).shape == (21, 3)
    # the predicted joints are placed at the test build's stored wrist (camera frame)
    sid = preds[0].name.split("_")[0]
    from sdfprep.store import ShardReader, resolve_source

    index = resolve_source(build)
    i = index.sample_id.index(sid)
    meta = ShardReader(index.shard_paths).meta(int(index.shard[i]))
    wrist = meta["wrist_cam"][int(index.row[i])]
    joints = np.asarray(p["joints_cam"])
    assert np.linalg.norm(joints[0] - wrist) < 0.05  # the predicted wrist near the true one
    result = evaluate_meshes(out, build, ground_truth=ObManReader(syn.config()), limit=2,
                             n_points=2000)
    assert len(result["samples"]) == 2
    row = result["samples"][0]
    assert row["hje_cm"] is not None and row["hje_cm"] >= 0  # from <id>_pred.json
    # every mesh written is measured; a sample without a zero crossing says so in notes
    for row in result["samples"]:
        assert row["hse_cm2"] is not None or row["notes"], row


def test_reconstruct_cli(obman_train_data, short_run, tmp_path, capsys):
    build, _ = obman_train_data
    rc = main(["-q", "reconstruct", str(short_run), "--build", str(build), "--out",
               str(tmp_path / "m"), "--resolution", "12", "--limit", "1", "--format", "obj"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "reconstructed 1 samples" in text and "sdfprep evaluate" in text
    assert len(list((tmp_path / "m").glob("*_pred.json"))) == 1
