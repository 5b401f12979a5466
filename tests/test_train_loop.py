"""sdfprep.train.trainer and ``sdfprep train``: a run resumed after a stop or a SIGKILL ends
with exactly the weights of an uninterrupted run, the run directory (checkpoints,
metrics.jsonl, loss curve), load_run and sdf_field. (The over-fitting check is
tests/test_train_overfit.py.)"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from sdfprep.cli.main import main  # noqa: E402

from sdfprep.errors import ConfigError, TrainingError  # noqa: E402
from sdfprep.train import HandObjectSDFDataset  # noqa: E402
from sdfprep.train.config import TrainConfig  # noqa: E402
from sdfprep.train.trainer import load_run, train  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """One torch thread (before the module's fixtures: results depend on the thread count);
    on 2 shared cores OpenMP spinning makes 2 threads ~5x slower."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _small(mano_root, **kw) -> TrainConfig:
    """The real architecture on 32 x 32 images and 8 + 8 points per block (CPU-sized)."""
    base = dict(mano_root=str(mano_root), image_size=32, n_pos=8, n_neg=8, batch_size=4,
                epochs=3, lr=1e-4, workers=0, seed=7, snapshot_every=None,
                all_points_from_epoch=2)
    base.update(kw)
    return TrainConfig(**base)


def _checkpoint(run: Path) -> dict:
    return torch.load(run / "checkpoints" / "latest.pt", weights_only=True)


def _assert_same_training(a: dict, b: dict) -> None:
    """Two checkpoints hold bit-identical weights, optimiser and scheduler states, RNG state
    and losses."""
    assert a["epoch"] == b["epoch"]
    assert a["model"].keys() == b["model"].keys()
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert sa.keys() == sb.keys()
    for i in sa:
        for k in sa[i]:
            assert torch.equal(sa[i][k], sb[i][k]), (i, k)
    assert a["scheduler"] == b["scheduler"]
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    drop = ("seconds", "samples_per_s")
    assert ([{k: v for k, v in h.items() if k not in drop} for h in a["history"]]
            == [{k: v for k, v in h.items() if k not in drop} for h in b["history"]])


@pytest.fixture(scope="module")
def uninterrupted(obman_train_build, tmp_path_factory):
    """3 epochs in one go (no workers): the reference of the resume tests."""
    build, mano = obman_train_build
    run = tmp_path_factory.mktemp("run_a") / "run"
    result = train(build, run, _small(mano, snapshot_every=3), checkpoint_every=3)
    return run, result


def test_run_directory(uninterrupted):
    run, result = uninterrupted
    assert result.finished and result.epochs_done == 3 and result.resumed_from == 0
    lines = (run / "metrics.jsonl").read_text().splitlines()
    hist = [json.loads(x) for x in lines]
    assert [h["epoch"] for h in hist] == [0, 1, 2] and hist == result.history
    assert [h["all_points"] for h in hist] == [False, False, True]
    for h in hist:
        assert h["samples"] == 8 and h["lr"] == pytest.approx(1e-4)
        assert np.isfinite(h["total"]) and h["sdf"] <= h["total"]
    assert (run / "loss_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((run / "config.json").read_text())
    assert meta["config"]["epochs"] == 3 and meta["config"]["scale_factor"] > 0
    assert meta["identity_hash"] == result.config.identity_hash()
    assert not list((run / "checkpoints").glob("*.tmp*"))
    snapshot = torch.load(run / "checkpoints" / "epoch-00003.pt", weights_only=True)
    latest = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    # a snapshot holds the weights (for load_run), not the optimiser's state (resume: latest)
    assert snapshot["weights_only"] and snapshot["epoch"] == latest["epoch"] == 3
    assert not {"optimizer", "scheduler", "rng", "history"} & set(snapshot)
    assert snapshot["config"] == latest["config"]
    for k, v in latest["model"].items():
        assert torch.equal(v, snapshot["model"][k]), k


def test_resume_after_stop_is_identical(obman_train_build, uninterrupted, tmp_path):
    """Stopped after epoch 1, resumed (with 2 DataLoader workers this time): the same
    weights, optimiser state, RNG state and losses as the uninterrupted run."""
    build, mano = obman_train_build
    run = tmp_path / "run"
    first = train(build, run, _small(mano, workers=2), stop_after_epoch=1)
    assert not first.finished and first.epochs_done == 1
    assert _checkpoint(run)["epoch"] == 1
    second = train(build, run, _small(mano, workers=2))
    assert second.finished and second.resumed_from == 1
    _assert_same_training(_checkpoint(uninterrupted[0]), _checkpoint(run))
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 3


def test_cli_resume_after_sigkill_is_identical(obman_train_build, uninterrupted, tmp_path):
    """``sdfprep train`` killed (SIGKILL) once its first checkpoint is on disk, then run
    again with the same command: it resumes and ends with the uninterrupted run's weights."""
    build, mano = obman_train_build
    cfg = _small(mano).to_dict()
    cfg.pop("mano_root")
    (tmp_path / "cfg.yaml").write_text("".join(f"{k}: {json.dumps(v)}\n"
                                               for k, v in cfg.items()))
    run = tmp_path / "run"
    args = ["train", str(build), "--out", str(run), "--config", str(tmp_path / "cfg.yaml"),
            "--mano-root", str(mano), "--checkpoint-every", "1", "--threads", "1"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from sdfprep.cli.main import "
                             "main; sys.exit(main(sys.argv[1:]))", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ckpt = run / "checkpoints" / "latest.pt"
    deadline = time.monotonic() + 240
    while not ckpt.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ckpt.exists(), proc.stderr.read().decode()[-2000:]
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert _checkpoint(run)["epoch"] < 3
    assert main(args) == 0
    _assert_same_training(_checkpoint(uninterrupted[0]), _checkpoint(run))
    assert main(args) == 0  # a finished run: nothing to do
    assert _checkpoint(run)["epoch"] == 3


def test_refusals(obman_train_build, uninterrupted, tmp_path, capsys):
    build, mano = obman_train_build
    run, _ = uninterrupted
    with pytest.raises(ConfigError, match="different configuration"):
        train(build, run, _small(mano, lr=2e-4))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not empty"):
        train(build, tmp_path / "other", _small(mano))
    with pytest.raises(ConfigError, match="MANO"):
        train(build, tmp_path / "new", _small(mano).replace(mano_root=None))
    assert main(["train", str(build), "--out", str(run), "--lr", "3e-4", "--image-size",
                 "32"]) == 2
    assert "different configuration" in capsys.readouterr().err
    assert main(["train", str(build), "--out", str(tmp_path / "x"), "--weight",
                 "hands=1"]) == 2
    broken = tmp_path / "broken"
    (broken / "checkpoints").mkdir(parents=True)
    (broken / "config.json").write_bytes((run / "config.json").read_bytes())
    (broken / "checkpoints" / "latest.pt").write_bytes(b"truncated")
    with pytest.raises(TrainingError, match="latest.pt"):
        train(build, broken, _small(mano))


def test_load_run_and_sdf_field(obman_train_build, uninterrupted):
    """load_run gives the trained model (eval mode) and config, without the MANO file; its
    sdf_field on one Dataset item equals the model's forward pass on those points."""
    build, _ = obman_train_build
    run, result = uninterrupted
    model, cfg = load_run(run)
    assert not model.training and cfg == result.config
    ds = HandObjectSDFDataset(build, n_pos=8, n_neg=8, augment=False)
    item = ds[3]
    field = model.sdf_field(item)
    h, o = field(item["hand_points"][:, :3].numpy())
    assert h.shape == (16,) and o.shape == (16,)
    batch = torch.utils.data.default_collate([item])
    with torch.no_grad():
        out = model(batch)
    assert np.allclose(h, out["hand_sdf"][0].numpy(), atol=1e-6)
    assert field.joints_wrist.shape == (1, 21, 3)
    snap, _ = load_run(run, checkpoint="3")  # checkpoints/epoch-00003.pt
    for k, v in snap.state_dict().items():
        assert torch.equal(v, model.state_dict()[k]), k
