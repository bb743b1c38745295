"""Plain-text outputs of a recording (formats: DESIGN.md §2 "Files").

* ``frames.csv``      ``frame,unix_time`` (frames from 1, UNIX seconds, the frame *stamp*)
* ``seqinfo.ini``     MOTChallenge ``[Sequence]`` name, frameRate, seqLength, imWidth, imHeight
  (what ``dmtrack track`` and MOT tools read the frame rate from)
* ``gt/gt.txt``       MOT17 ``frame,id,x,y,w,h,1,1,vis`` (every target class 1)
* ``gt_visdrone.txt`` VisDrone-MOT ``frame,id,x,y,w,h,score,category,truncation,occlusion``;
  objects: score 1, truncation 0 (< 1 %) / 1 (partial), occlusion 0 (< 1 %) / 1 (≤ 50 %) / 2 (heavy);
  ignored regions (parking lots): id 0, score 0, category 0, truncation 0, occlusion 0
* ``det.txt``         MOT det ``frame,-1,x,y,w,h,score,-1,-1,-1``
* ``gt_world.csv``    ``frame,id,north,east,down`` true ground positions (NED m) of the targets
  annotated in gt.txt, at the frame's exposure time
* ``gt_boxes3d.csv``  ``frame,id,category,north,east,down,yaw,length,width,height``: the cuboids
  (yaw rad from north; down is the ground contact, the box spans down - height .. down)
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_seqinfo", "write_frames_csv", "write_gt", "write_visdrone", "write_det", "write_gt_world", "write_boxes3d"]


def write_seqinfo(path: Path, name: str, fps: float, frames: int, width: int, height: int) -> None:
    with open(path, "w") as f:
        f.write(f"[Sequence]\nname={name}\nimDir=img1\nframeRate={fps:g}\nseqLength={frames}\n"
                f"imWidth={width}\nimHeight={height}\nimExt=.jpg\n")


def write_frames_csv(path: Path, stamps_unix: np.ndarray) -> None:
    with open(path, "w") as f:
        f.write("frame,unix_time\n")
        for i, t in enumerate(stamps_unix, start=1):
            f.write(f"{i},{t:.6f}\n")


def _box(b):
    return f"{b[0]:.2f},{b[1]:.2f},{b[2] - b[0]:.2f},{b[3] - b[1]:.2f}"


def write_gt(path: Path, rows) -> None:
    """rows: iterable of (frame, id, xyxy, vis)."""
    with open(path, "w") as f:
        for fr, tid, b, vis in rows:
            f.write(f"{fr},{tid},{_box(b)},1,1,{vis:.3f}\n")


def write_visdrone(path: Path, rows, ignored) -> None:
    """rows: (frame, id, xyxy, category, truncation, occlusion); ignored: (frame, xyxy)."""
    per_frame: dict[int, list[str]] = {}
    for fr, tid, b, cat, trunc, occ in rows:
        t = 0 if trunc < 0.01 else 1
        o = 0 if occ < 0.01 else (1 if occ <= 0.5 else 2)
        per_frame.setdefault(fr, []).append(f"{fr},{tid},{_box(b)},1,{cat},{t},{o}")
    for fr, b in ignored:
        per_frame.setdefault(fr, []).append(f"{fr},0,{_box(b)},0,0,0,0")
    with open(path, "w") as f:
        for fr in sorted(per_frame):
            f.write("\n".join(per_frame[fr]) + "\n")


def write_det(path: Path, det: np.ndarray) -> None:
    """det (K, >=6): frame, x, y, w, h, score."""
    with open(path, "w") as f:
        for r in det:
            f.write(f"{int(r[0])},-1,{r[1]:.2f},{r[2]:.2f},{r[3]:.2f},{r[4]:.2f},{r[5]:.4f},-1,-1,-1\n")


def write_gt_world(path: Path, rows) -> None:
    """rows: (frame, id, north, east, down)."""
    with open(path, "w") as f:
        f.write("frame,id,north,east,down\n")
        for fr, tid, n, e, d in rows:
            f.write(f"{fr},{tid},{n:.4f},{e:.4f},{d:.4f}\n")


def write_boxes3d(path: Path, rows) -> None:
    """rows: (frame, id, category, north, east, down, yaw, l, w, h)."""
    with open(path, "w") as f:
        f.write("frame,id,category,north,east,down,yaw,length,width,height\n")
        for fr, tid, cat, n, e, d, yaw, l, w, h in rows:
            f.write(f"{fr},{tid},{cat},{n:.4f},{e:.4f},{d:.4f},{yaw:.6f},{l:.4f},{w:.4f},{h:.4f}\n")
