"""Training: the loss by hand, a tiny run that lowers the loss, data specs, the CLI, resume."""
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dmtrack.motion.net import MotionNet, MotionNetConfig  # noqa: E402
from dmtrack.motion.weights_file import load_weights  # noqa: E402
from dmtrack.train.data import DataError, load_tracks, tracks_from_rows  # noqa: E402
from dmtrack.train.loop import TrainConfig, config_from_dict, evaluate, tensors, train  # noqa: E402
from dmtrack.train.loss import motion_loss  # noqa: E402
from dmtrack.train.synthetic import synthetic_tracks, write_recordings  # noqa: E402
from dmtrack.train.windows import build_windows  # noqa: E402

SMALL = MotionNetConfig(predictor="deform", d_model=16, n_layers=1)


def test_loss_by_hand():
    x = torch.zeros(1, 8)
    x[0, 0] = 1.0
    sigma = torch.ones(1, 8)
    sigma[0, 0] = 2.0
    target = torch.zeros(1, 8)
    # L1 summed over the dimensions = 1 (the paper's 1 : 0.2); NLL = ½·1²/2² + log 2 (other dims: 0 + log 1)
    expected = 1.0 * 1.0 + 0.2 * (0.5 * 0.25 + math.log(2.0))
    assert motion_loss(x, sigma, target).item() == pytest.approx(expected, abs=1e-6)
    # the NLL against the observation z: |x - z| = 3 in dim 0 (σ 2), 1 in dim 1 (σ 1)
    z = torch.zeros(1, 8)
    z[0, 0], z[0, 1] = -2.0, 1.0
    expected = 1.0 + 0.2 * (0.5 * 9 / 4 + math.log(2.0) + 0.5 * 1)
    assert motion_loss(x, sigma, target, observed=z).item() == pytest.approx(expected, abs=1e-6)


def test_tiny_training_run_lowers_the_loss(tmp_path):
    tr, va = synthetic_tracks(40, 50, seed=0), synthetic_tracks(8, 50, seed=1)
    cfg = TrainConfig(epochs=3, batch_size=128, lr=3e-3, warmup_epochs=0.5, model=SMALL)
    val_t = tensors(build_windows(va, 8, cfg.augment, seed=cfg.seed + 1), "cpu")
    torch.manual_seed(cfg.seed)
    before = evaluate(MotionNet(SMALL), val_t, cfg)["loss"]
    out = tmp_path / "w.pt"
    summary = train(cfg, (tr, va), out, progress=False)
    net, meta = load_weights(out, predictor="deform")
    after = evaluate(net, val_t, cfg)["loss"]
    assert after < before
    assert (tmp_path / "w.pt.run" / "log.csv").read_text().count("\n") == 4  # header + 3 epochs
    assert meta["best_val_loss"] == pytest.approx(summary["best_val_loss"])
    # resume: a finished run continues to the new epoch count from its checkpoint
    summary2 = train(cfg, (tr, va), out, resume=True, progress=False)
    assert len(summary2["history"]) == 3


def test_tracks_from_rows_splits_at_frame_gaps():
    frame = np.array([1, 2, 3, 5, 6, 7, 1, 2])
    ids = np.array([1, 1, 1, 1, 1, 1, 2, 2])
    xyxy = np.tile([0.0, 0.0, 10.0, 20.0], (8, 1))
    tracks = tracks_from_rows(frame, ids, xyxy, min_len=2)
    assert [len(t) for t in tracks] == [3, 3, 2]


def test_data_specs(tmp_path):
    root = write_recordings(tmp_path / "sim", n_seq=2, n_tracks=3, length=10)
    tracks, files = load_tracks([f"sim:{root}"])
    assert len(files) == 2 and len(tracks) == 6
    with pytest.raises(DataError, match="KIND:PATH"):
        load_tracks(["video:x"])
    tud = tmp_path / "TUD-Campus"
    write_recordings(tud, 1, 2, 5)
    with pytest.raises(DataError, match="evaluation data"):
        load_tracks([f"mot:{tud}"])
    with pytest.raises(ValueError, match="unknown keys"):
        config_from_dict({"epoch": 3})


def test_cli_train(tmp_path, capsys):
    from companion.cli.main import main

    root = write_recordings(tmp_path / "sim", n_seq=2, n_tracks=6, length=30)
    cfg = tmp_path / "train.yaml"
    cfg.write_text("batch_size: 256\nmodel: {d_model: 16, n_layers: 1}\naugment: {copies: 1}\n")
    out = tmp_path / "m.pt"
    rc = main(["train", "--data", f"sim:{root}", "--out", str(out), "--config", str(cfg), "--epochs", "1",
               "--motion", "lstm", "--no-progress"])
    assert rc == 0 and "wrote" in capsys.readouterr().out
    net, meta = load_weights(out, predictor="lstm")
    assert meta["data"] == [f"sim:{root}"] and meta["train_config"]["epochs"] == 1
    assert main(["train", "--data", "nope", "--out", str(out)]) == 2
    assert main(["train", "--data", f"sim:{tmp_path / 'missing'}", "--out", str(out)]) == 2
