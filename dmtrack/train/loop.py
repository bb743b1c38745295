"""The training loop: windows -> MotionNet (predictor + gate), AdamW, warm-up, checkpoints, DDP.

The DeformMamba offset network has its own learning rate (lr · offset_lr_mult): at the shared
rate its offsets hardly moved from their initialisation (issue 16). Training stops early when the
validation loss has not improved for `patience` epochs, or when `max_minutes` have passed (the
weights are always those of the best validation epoch).

Distributed: started under torchrun (WORLD_SIZE > 1 in the environment) or by a caller that already
initialised torch.distributed, the model is wrapped in DistributedDataParallel, every rank reads a
DistributedSampler shard of the training windows, and only rank 0 writes the progress bar, the CSV
log, checkpoints and the weights file. Backend: nccl on CUDA, gloo on CPU.

Every rank builds the same windows (same seed), so no data is sent between processes.
"""
from __future__ import annotations

import csv
import dataclasses
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler, TensorDataset

from dmtrack.motion.net import MotionNet, MotionNetConfig
from dmtrack.motion.weights_file import save_weights
from dmtrack.train.data import load_tracks
from dmtrack.train.loss import l1, motion_loss
from dmtrack.train.windows import AugmentConfig, WindowSet, build_windows

log = logging.getLogger(__name__)
CKPT_VERSION = 2


@dataclass(frozen=True)
class TrainConfig:
    """Training settings; paper defaults where the paper gives one (DESIGN.md §1.6)."""

    epochs: int = 50
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 0.01
    warmup_epochs: float = 2.0  # linear warm-up, then `schedule`
    schedule: str = "constant"  # "constant" (paper) | "cosine" (to 10 % of lr at the last epoch)
    w_l1: float = 1.0
    w_nll: float = 0.2
    aux_l1: float = 1.0  # weight of L1(x_mam) so the predictor also stands alone (fusion none/average)
    grad_clip: float = 1.0  # max gradient norm, 0 = off
    val_fraction: float = 0.1  # held-out tracks (not windows) for validation
    max_windows: int = 0  # cap on training windows (random subset), 0 = all
    max_tracks: int = 0  # cap on training tracks (random subset, before windows; val gets the same fraction), 0 = all
    seed: int = 0
    threads: int = 1  # torch intra-op threads (1: measured fastest on the 2-core CPU), 0 = torch's default
    offset_lr_mult: float = 1.0  # learning rate of the DeformMamba offset network, × lr
    patience: int = 0  # stop after this many epochs without a better validation loss, 0 = never
    max_minutes: float = 0.0  # stop after the epoch that passes this wall time, 0 = no cap
    observed: bool = False  # observations from the recordings' det.txt (dmtrack.train.data), not synthetic
    model: MotionNetConfig = field(default_factory=MotionNetConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self) -> None:
        from dmtrack.config import check_field_types

        check_field_types(self, "TrainConfig", minimum=0)
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0 or self.warmup_epochs < 0:
            raise ValueError(f"TrainConfig: epochs, batch_size, lr must be positive, warmup_epochs >= 0: {self}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"TrainConfig.val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.schedule not in ("constant", "cosine"):
            raise ValueError(f"TrainConfig.schedule must be 'constant' or 'cosine', got {self.schedule!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def config_from_dict(d: dict, where: str = "config") -> TrainConfig:
    """Nested dict (YAML) -> TrainConfig; unknown keys and bad values raise ValueError naming them."""
    d = dict(d or {})
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = set(d) - known
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; valid: {sorted(known)}")
    try:
        if "model" in d:
            d["model"] = MotionNetConfig(**dict(d["model"]))
        if "augment" in d:
            aug = dict(d["augment"])
            for k in ("pos_noise", "size_noise"):
                if k in aug:
                    aug[k] = tuple(aug[k])
            d["augment"] = AugmentConfig(**aug)
        return TrainConfig(**d)
    except TypeError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def load_train_config(path: str | Path) -> TrainConfig:
    from dmtrack.config import read_yaml

    return config_from_dict(read_yaml(path), str(path))


# --- helpers ------------------------------------------------------------------------------------
def split_tracks(tracks: list[np.ndarray], val_fraction: float, seed: int):
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(tracks))
    n_val = max(1, int(round(val_fraction * len(tracks)))) if len(tracks) > 1 else 0
    return [tracks[i] for i in order[n_val:]], [tracks[i] for i in order[:n_val]] or [tracks[order[0]]]


_FIELDS = ("history", "cv", "kalman", "kalman_sigma", "missing", "since", "target", "target_obs")


def tensors(ws: WindowSet, device) -> tuple[torch.Tensor, ...]:
    """The WindowSet arrays a batch carries, in _FIELDS order."""
    return tuple(torch.from_numpy(np.ascontiguousarray(getattr(ws, k))).to(device) for k in _FIELDS)


def batch_loss(net, batch, cfg: TrainConfig):
    """-> (loss, dict of parts) for one batch of _FIELDS tensors."""
    hist, cv, kal, sig, missing, since, target, target_obs = batch
    x_mam, alpha, sigma_mam = net(hist, cv, kal, sig, missing, since)
    x = alpha * kal + (1 - alpha) * x_mam  # gated fusion (dmtrack.motion.motion_gate)
    sigma = alpha * sig + (1 - alpha) * sigma_mam
    main = motion_loss(x, sigma, target, cfg.w_l1, cfg.w_nll, target_obs)
    aux = l1(x_mam, target)
    return main + cfg.aux_l1 * aux, {"loss": main.detach(), "l1_mam": aux.detach(), "l1_fuse": l1(x, target).detach()}


def param_groups(net: MotionNet, cfg: TrainConfig) -> list[dict]:
    """AdamW groups: the offset network (lr · offset_lr_mult) and everything else (lr)."""
    offsets = getattr(net.predictor, "offsets", None)
    own = {id(p) for p in offsets.parameters()} if offsets is not None else set()
    rest = [p for p in net.parameters() if id(p) not in own]
    groups = [{"params": rest, "lr": cfg.lr}]
    if own:
        groups.append({"params": list(offsets.parameters()), "lr": cfg.lr * cfg.offset_lr_mult})
    return groups


@torch.no_grad()
def evaluate(net, ts: tuple[torch.Tensor, ...], cfg: TrainConfig, batch: int = 4096) -> dict:
    net.eval()
    sums, n = {}, 0
    for i in range(0, len(ts[0]), batch):
        b = tuple(t[i : i + batch] for t in ts)
        _, parts = batch_loss(net, b, cfg)
        for k, v in parts.items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(b[0])
        n += len(b[0])
    net.train()
    return {k: v / max(n, 1) for k, v in sums.items()}


def _lr_factor(step: int, warmup_steps: int, total_steps: int, schedule: str) -> float:
    if warmup_steps and step < warmup_steps:
        return (step + 1) / warmup_steps
    if schedule == "cosine":
        p = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.1 + 0.45 * (1 + math.cos(math.pi * min(p, 1.0)))
    return 1.0


def _setup_distributed(device: torch.device) -> tuple[int, int, bool]:
    """-> (rank, world, started_here)."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size(), False
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        return dist.get_rank(), dist.get_world_size(), True
    return 0, 1, False


# --- the loop -----------------------------------------------------------------------------------
def train(
    cfg: TrainConfig,
    data: list[str] | tuple[list[np.ndarray], list[np.ndarray]],
    out: str | Path,
    workdir: str | Path | None = None,
    resume: bool = False,
    device: str | None = None,
    progress: bool = True,
    meta: dict | None = None,
) -> dict:
    """Train one MotionNet and write the weights file `out` (the best validation epoch).

    data: KIND:PATH specs (dmtrack.train.data) or (train_tracks, val_tracks) already loaded.
    workdir: checkpoints (last.pt) and the CSV log (log.csv); default <out>.run/.
    Returns a summary dict (epochs, losses, wall time, window counts).
    """
    t_start = time.perf_counter()
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    rank, world, started = _setup_distributed(dev)
    if dev.type == "cuda" and world > 1:
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", rank)) % torch.cuda.device_count())
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    out = Path(out)
    workdir = Path(workdir) if workdir else out.with_name(out.name + ".run")
    main_rank = rank == 0
    if main_rank:
        workdir.mkdir(parents=True, exist_ok=True)
        out.parent.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)

    # 1. data: tracks -> train / validation windows (same on every rank)
    files: list[str] = []
    if isinstance(data, tuple):
        train_tracks, val_tracks = data
    else:
        tracks, files = load_tracks(list(data), observed=cfg.observed)
        train_tracks, val_tracks = split_tracks(tracks, cfg.val_fraction, cfg.seed)
    if cfg.max_tracks and len(train_tracks) > cfg.max_tracks:
        rng = np.random.default_rng(cfg.seed)
        n_val = max(1, int(round(cfg.max_tracks * cfg.val_fraction)))
        train_tracks = [train_tracks[i] for i in np.sort(rng.choice(len(train_tracks), cfg.max_tracks, replace=False))]
        if len(val_tracks) > n_val:
            val_tracks = [val_tracks[i] for i in np.sort(rng.choice(len(val_tracks), n_val, replace=False))]
    T = cfg.model.history_length
    train_ws = build_windows(train_tracks, T, cfg.augment, seed=cfg.seed)
    val_ws = build_windows(val_tracks, T, cfg.augment, seed=cfg.seed + 1)
    if cfg.max_windows and len(train_ws) > cfg.max_windows:
        idx = np.random.default_rng(cfg.seed).choice(len(train_ws), cfg.max_windows, replace=False)
        train_ws = train_ws.subset(np.sort(idx))
    train_t, val_t = tensors(train_ws, dev), tensors(val_ws, dev)
    t_data = time.perf_counter() - t_start
    if main_rank:
        log.info("windows: %d train, %d val (%d + %d tracks), built in %.1f s",
                 len(train_ws), len(val_ws), len(train_tracks), len(val_tracks), t_data)

    # 2. model, optimiser, schedule
    net = MotionNet(cfg.model).to(dev)
    model = torch.nn.parallel.DistributedDataParallel(net) if world > 1 else net
    opt = torch.optim.AdamW(param_groups(net, cfg), lr=cfg.lr, weight_decay=cfg.weight_decay)
    dataset = TensorDataset(*train_t)
    g = torch.Generator().manual_seed(cfg.seed)
    sampler = DistributedSampler(dataset, world, rank, shuffle=True, seed=cfg.seed) if world > 1 else RandomSampler(dataset, generator=g)
    loader = DataLoader(dataset, batch_size=cfg.batch_size, sampler=sampler, drop_last=len(dataset) >= cfg.batch_size * world)
    steps_per_epoch = max(1, len(loader))
    warmup = int(round(cfg.warmup_epochs * steps_per_epoch))
    total = cfg.epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: _lr_factor(s, warmup, total, cfg.schedule))

    # 3. resume
    start_epoch, best, history, stale = 0, math.inf, [], 0
    ckpt_path = workdir / "last.pt"
    if resume and ckpt_path.is_file():
        ck = torch.load(str(ckpt_path), map_location=dev, weights_only=False)
        if ck.get("version") != CKPT_VERSION or ck.get("config") != cfg.to_dict():
            raise ValueError(f"{ckpt_path}: checkpoint from a different config or version; remove it or drop --resume")
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optim"])
        sched.load_state_dict(ck["sched"])
        start_epoch, best, history, stale = ck["epoch"] + 1, ck["best"], ck["history"], ck["stale"]
        if main_rank:
            log.info("resumed from %s at epoch %d", ckpt_path, start_epoch + 1)

    # 4. epochs
    csv_path = workdir / "log.csv"
    fields = ["epoch", "train_loss", "val_loss", "val_l1_mam", "val_l1_fuse", "lr", "wall_s"]
    if main_rank and (start_epoch == 0 or not csv_path.is_file()):
        with open(csv_path, "w", newline="") as f:
            csv.writer(f).writerow(fields)
    best_state = ck["best_state"] if start_epoch else {k: v.detach().clone() for k, v in net.state_dict().items()}
    stopped = "all epochs"
    for epoch in range(start_epoch, cfg.epochs):
        if isinstance(sampler, DistributedSampler):
            sampler.set_epoch(epoch)
        model.train()
        bar = loader
        if main_rank and progress:
            from tqdm import tqdm

            bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", leave=False, dynamic_ncols=True)
        tot, n = 0.0, 0
        for batch in bar:
            loss, parts = batch_loss(model, batch, cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip:
                torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            opt.step()
            sched.step()
            tot += float(parts["loss"]) * len(batch[0])
            n += len(batch[0])
            if bar is not loader and n // len(batch[0]) % 50 == 0:
                bar.set_postfix(loss=f"{tot / n:.4f}")
        val = evaluate(net, val_t, cfg)
        row = {"epoch": epoch + 1, "train_loss": tot / max(n, 1), "val_loss": val["loss"], "val_l1_mam": val["l1_mam"],
               "val_l1_fuse": val["l1_fuse"], "lr": sched.get_last_lr()[0], "wall_s": time.perf_counter() - t_start}
        history.append(row)
        if val["loss"] < best:
            best, stale = val["loss"], 0
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        else:
            stale += 1
        if main_rank:
            with open(csv_path, "a", newline="") as f:
                csv.writer(f).writerow([f"{row[k]:.6g}" if isinstance(row[k], float) else row[k] for k in fields])
            log.info("epoch %d/%d train %.4f val %.4f (l1 mam %.4f, fused %.4f)", epoch + 1, cfg.epochs,
                     row["train_loss"], val["loss"], val["l1_mam"], val["l1_fuse"])
            torch.save({"version": CKPT_VERSION, "config": cfg.to_dict(), "model": net.state_dict(), "optim": opt.state_dict(),
                        "sched": sched.state_dict(), "epoch": epoch, "best": best, "history": history,
                        "best_state": best_state, "stale": stale}, str(ckpt_path))
        if cfg.patience and stale >= cfg.patience:
            stopped = f"early stop: no better validation loss for {stale} epochs"
            break
        if cfg.max_minutes and row["wall_s"] >= 60 * cfg.max_minutes:
            stopped = f"time cap: {cfg.max_minutes:g} min"
            break

    # 5. the weights file: the best validation epoch
    wall = time.perf_counter() - t_start
    summary = {"epochs": cfg.epochs, "epochs_run": len(history), "stopped": stopped, "train_windows": len(train_ws), "val_windows": len(val_ws),
               "train_tracks": len(train_tracks), "val_tracks": len(val_tracks), "best_val_loss": best,
               "history": history, "wall_s": wall, "data_s": t_data, "world_size": world, "files": len(files)}
    if main_rank:
        net.load_state_dict(best_state)
        save_weights(out, net.cpu(), {**(meta or {}), "train_config": cfg.to_dict(), **{k: v for k, v in summary.items()}})
    if world > 1:
        dist.barrier()
        if started:
            dist.destroy_process_group()
    return summary
