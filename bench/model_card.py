"""Print the facts of the shipped motion weights (from each file's meta) for dmtrack/weights/MODEL_CARD.md."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dmtrack.motion.weights_file import load_weights, shipped_weights  # noqa: E402

for p in ("deform", "mamba", "lstm"):
    w = shipped_weights(p)
    if not w.is_file():
        print(f"{p}: missing")
        continue
    net, m = load_weights(w)
    n = sum(x.numel() for x in net.parameters())
    print(f"### {p}.pt — {w.stat().st_size / 1024:.0f} KiB, {n} parameters")
    print(f"- command: `{m.get('command')}`\n- date: {m.get('date')}; wall time {m.get('wall_s', 0) / 60:.1f} min "
          f"(windows built in {m.get('data_s', 0):.0f} s)")
    print(f"- {m.get('train_tracks')} train / {m.get('val_tracks')} val tracks, {m.get('train_windows')} / {m.get('val_windows')} windows, {m.get('files')} sequences")
    print("- validation per epoch (loss, L1 x_mam, L1 fused): " + "; ".join(
        f"{h['epoch']}: {h['val_loss']:.3f}, {h['val_l1_mam']:.4f}, {h['val_l1_fuse']:.4f}" for h in m.get("history", [])))
