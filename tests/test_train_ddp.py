"""Two CPU processes on the gloo backend train one epoch through DistributedDataParallel."""
import socket

import pytest

torch = pytest.importorskip("torch")
import torch.distributed as dist  # noqa: E402
import torch.multiprocessing as mp  # noqa: E402

if not dist.is_available():
    pytest.skip("torch.distributed is not available", allow_module_level=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank, world, port, out, result_dir):
    import json

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    from dmtrack.motion.net import MotionNetConfig
    from dmtrack.train.loop import TrainConfig, train
    from dmtrack.train.synthetic import synthetic_tracks

    cfg = TrainConfig(epochs=1, batch_size=64, model=MotionNetConfig(predictor="lstm", d_model=8, lstm_layers=1))
    s = train(cfg, (synthetic_tracks(12, 30, 0), synthetic_tracks(3, 30, 1)), out, progress=False)
    with open(f"{result_dir}/rank{rank}.json", "w") as f:
        json.dump({"world": s["world_size"]}, f)
    dist.destroy_process_group()


def test_two_process_gloo_run(tmp_path):
    import json

    out = tmp_path / "ddp.pt"
    mp.spawn(_worker, args=(2, _free_port(), str(out), str(tmp_path)), nprocs=2, join=True)
    for r in (0, 1):
        assert json.loads((tmp_path / f"rank{r}.json").read_text())["world"] == 2
    from dmtrack.motion.weights_file import load_weights

    net, meta = load_weights(out, predictor="lstm")
    assert meta["world_size"] == 2 and meta["train_windows"] > 0
    # rank 0 alone wrote the log
    assert (tmp_path / "ddp.pt.run" / "log.csv").read_text().count("\n") == 2
