"""Print the facts of the shipped motion weights (from each file's meta) for dmtrack/weights/MODEL_CARD.md.

    python bench/model_card.py [--offsets-data bench/out/coast_train]

With --offsets-data (recordings with det.txt, e.g. the training recordings of
bench/make_coast_data.py), DeformMamba's learned keyframe offsets are computed on the windows of up
to 300 of their tracks (dmtrack.train.windows, the tracker's history rule) and printed per
keyframe: the mean, the spread across windows (std, p10–p90), and the mean by lost age k.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dmtrack.motion.weights_file import load_weights, shipped_weights  # noqa: E402


def offsets_table(net, data: str) -> str:
    import torch

    from dmtrack.motion.net import condition
    from dmtrack.train.data import load_tracks
    from dmtrack.train.windows import AugmentConfig, build_windows

    tracks, _ = load_tracks([f"sim:{data}"], observed=True)
    rng = np.random.default_rng(0)
    tracks = [tracks[i] for i in np.sort(rng.choice(len(tracks), min(300, len(tracks)), replace=False))]
    ws = build_windows(tracks, net.cfg.history_length, AugmentConfig(), seed=0)
    x = torch.from_numpy(ws.history)
    if net.cfg.conditioned:
        x = condition(x, torch.from_numpy(ws.missing), torch.from_numpy(ws.since))
    with torch.no_grad():
        o = net.predictor.offsets(x).numpy()  # (M, K), 0 = oldest entry, T - 1 = newest
    K = o.shape[1]
    lines = [f"learned offsets on {len(ws)} windows of {len(tracks)} tracks from {data} (0 = oldest entry, "
             f"{net.cfg.history_length - 1} = newest):", "",
             "| keyframe | mean | std across windows | p10 – p90 | " + " | ".join(f"mean k={a}–{b}" for a, b in _KB) + " |",
             "|---|---:|---:|---:|" + "---:|" * len(_KB)]
    for i in range(K):
        by_k = [o[(ws.since >= a) & (ws.since <= b), i] for a, b in _KB]
        lines.append(f"| {i + 1} | {o[:, i].mean():.2f} | {o[:, i].std():.2f} | {np.percentile(o[:, i], 10):.2f} – "
                     f"{np.percentile(o[:, i], 90):.2f} | " + " | ".join(f"{v.mean():.2f}" if len(v) else "–" for v in by_k) + " |")
    return "\n".join(lines)


_KB = [(1, 1), (2, 3), (4, 10), (11, 60)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--offsets-data", help="recordings with det.txt for the offset statistics")
    a = ap.parse_args(argv)
    for p in ("deform", "mamba", "lstm"):
        w = shipped_weights(p)
        if not w.is_file():
            print(f"{p}: missing")
            continue
        net, m = load_weights(w)
        n = sum(x.numel() for x in net.parameters())
        tc = m.get("train_config", {})
        print(f"### {p}.pt — {w.stat().st_size / 1024:.0f} KiB, {n} parameters"
              f"{', horizon-conditioned' if net.cfg.conditioned else ''}")
        print(f"- command: `{m.get('command')}`\n- data: {m.get('data')}, seed {tc.get('seed')}; date: {m.get('date')}; "
              f"wall time {m.get('wall_s', 0) / 60:.1f} min (windows built in {m.get('data_s', 0):.0f} s)")
        print(f"- {m.get('train_tracks')} train / {m.get('val_tracks')} val tracks, {m.get('train_windows')} / "
              f"{m.get('val_windows')} windows, {m.get('files')} sequences")
        print(f"- epochs run: {len(m.get('history', []))} of {m.get('epochs')} ({m.get('stopped', 'all epochs')})")
        print("- per epoch (train loss; validation loss, Σ L1 x_mam, Σ L1 fused): " + "; ".join(
            f"{h['epoch']}: {h['train_loss']:.3f}; {h['val_loss']:.3f}, {h['val_l1_mam']:.4f}, {h['val_l1_fuse']:.4f}"
            for h in m.get("history", [])))
        if p == "deform" and a.offsets_data:
            print("\n" + offsets_table(net, a.offsets_data) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
