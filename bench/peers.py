"""One interface over our tracker and the motion-only peers, for the benchmark only.

    tracker = make_tracker(name, frame_rate, image_size=(width, height))
    out = tracker.update(dets, frame)     # dets (M, 6) [x1, y1, x2, y2, score, cls] -> (K, 5) [x1, y1, x2, y2, id]

``update`` is ``postprocess(step(prepare(dets), frame))``. The benchmark calls the three parts
separately and times only ``step`` (the tracker's own update call), so that converting a numpy row
matrix into a peer's input type (``sv.Detections``, ``dmtrack.Detections``) is not charged to it.

Every peer runs with its published default parameters; only the frame rate (and, for boxmot,
the image size through a blank frame) is passed, and the camera-motion / appearance parts of
BoT-SORT are switched off so that all trackers are motion-only. Ids in the output are >= 1.

The peers are benchmark-only extras (``bench/requirements-peers.txt``); importing this module
does not import any of them: each adapter imports its package when it is built.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

#: name -> (package, what it is); the order is the order of the results table.
TRACKERS: dict[str, str] = {
    "dmtrack": "dmtrack.Tracker, default TrackerConfig (what `dmtrack track DETS --out RES` runs)",
    "dmtrack-kf-iou": "dmtrack.Tracker, `--motion kalman --assoc iou`",
    "boxmot-bytetrack": "boxmot 25.0.0 ByteTrack()",
    "boxmot-ocsort": "boxmot 25.0.0 OcSort()",
    "boxmot-botsort": "boxmot 25.0.0 BotSort(use_embeddings=False, use_cmc=False, reid_weights=None)",
    "rf-bytetrack": "Roboflow trackers 2.6.1 ByteTrackTracker()",
    "rf-ocsort": "Roboflow trackers 2.6.1 OCSORTTracker()",
    "rf-sort": "Roboflow trackers 2.6.1 SORTTracker()",
}

_EMPTY_OUT = np.zeros((0, 5), dtype=np.float64)


@dataclass
class Adapter:
    """A tracker behind the common interface.

    prepare     (M, 6) float array -> the tracker's own input type (not timed)
    step        (native input, frame) -> the tracker's own output (timed)
    postprocess native output -> (K, 5) [x1, y1, x2, y2, id] float64 (not timed)
    """

    name: str
    tracker: Any
    prepare: Callable[[np.ndarray], Any]
    step: Callable[[Any, np.ndarray | None], Any]
    postprocess: Callable[[Any], np.ndarray]
    frame: np.ndarray | None = None   # blank image passed to trackers that take one

    def update(self, dets: np.ndarray, frame: np.ndarray | None = None) -> np.ndarray:
        return self.postprocess(self.step(self.prepare(dets), self.frame if frame is None else frame))


def _check_dets(dets: np.ndarray) -> np.ndarray:
    dets = np.asarray(dets, dtype=np.float64)
    if dets.size == 0:
        return np.zeros((0, 6), dtype=np.float64)
    if dets.ndim != 2 or dets.shape[1] != 6:
        raise ValueError(f"dets must be (M, 6) [x1, y1, x2, y2, score, cls], got {dets.shape}")
    return dets


# --- dmtrack --------------------------------------------------------------------------------------

#: dmtrack variants: name -> load_tracker_config overrides (as the `dmtrack track` flags give them)
DMTRACK_VARIANTS: dict[str, dict[str, str]] = {
    "dmtrack": {},
    "dmtrack-kf-iou": {"motion": "kalman", "assoc": "iou"},
}


def _make_dmtrack(name: str, frame_rate: float, image_size: tuple[int, int], config=None,
                  motion_model=None) -> Adapter:
    """config: a TrackerConfig for ablations (its frame rate is replaced by ``frame_rate``); None:
    the variant's load_tracker_config. motion_model: a shared, already built motion model (saves
    loading weights per sequence)."""
    from dmtrack import Detections, Tracker, load_tracker_config

    if config is None:
        config = load_tracker_config(None, **DMTRACK_VARIANTS[name])
    tracker = Tracker(config.replace(frame_rate=float(frame_rate)), motion_model=motion_model)

    def prepare(dets: np.ndarray) -> Any:
        return Detections.from_array(_check_dets(dets))

    def step(det: Any, frame: np.ndarray | None) -> Any:
        return tracker.update(det)

    def postprocess(tracks: list) -> np.ndarray:
        if not tracks:
            return _EMPTY_OUT
        out = np.empty((len(tracks), 5), dtype=np.float64)
        for i, t in enumerate(tracks):
            out[i, :4] = t.xyxy
            out[i, 4] = t.track_id
        return out

    return Adapter(name, tracker, prepare, step, postprocess)


# --- boxmot ---------------------------------------------------------------------------------------

def _make_boxmot(name: str, frame_rate: float, image_size: tuple[int, int]) -> Adapter:
    from boxmot import BotSort, ByteTrack, OcSort

    # boxmot installs its logger on first import and logs every instance's config at INFO
    logging.getLogger("boxmot").setLevel(logging.WARNING)
    if name == "boxmot-bytetrack":
        tracker = ByteTrack(frame_rate=int(round(frame_rate)))
    elif name == "boxmot-ocsort":
        tracker = OcSort()   # OC-SORT has no frame-rate parameter (max_age=30 frames)
    elif name == "boxmot-botsort":
        tracker = BotSort(
            reid_weights=None, use_embeddings=False, use_cmc=False, frame_rate=int(round(frame_rate))
        )
    else:
        raise ValueError(f"unknown boxmot tracker {name!r}")
    width, height = image_size
    # boxmot reads only the frame's size for box-only trackers; one blank image is reused.
    frame = np.zeros((int(height), int(width), 3), dtype=np.uint8)

    def prepare(dets: np.ndarray) -> np.ndarray:
        dets = _check_dets(dets).astype(np.float32)
        dets[:, 5] = np.maximum(dets[:, 5], 0.0)     # MOT files carry cls = -1: one class, id 0
        return dets

    def step(dets: np.ndarray, img: np.ndarray | None) -> np.ndarray:
        return tracker.update(dets, img)

    def postprocess(out: np.ndarray) -> np.ndarray:
        # rows [x1, y1, x2, y2, id, conf, cls, det_index]; boxmot ids start at 0
        if len(out) == 0:
            return _EMPTY_OUT
        res = np.asarray(out[:, :5], dtype=np.float64).copy()
        res[:, 4] += 1
        return res

    return Adapter(name, tracker, prepare, step, postprocess, frame=frame)


# --- Roboflow trackers ----------------------------------------------------------------------------

def _make_roboflow(name: str, frame_rate: float, image_size: tuple[int, int], **options: Any) -> Adapter:
    """options: keyword arguments for the tracker's constructor beyond the frame rate (ablations)."""
    import supervision as sv
    from trackers import ByteTrackTracker, OCSORTTracker, SORTTracker

    cls = {"rf-bytetrack": ByteTrackTracker, "rf-ocsort": OCSORTTracker, "rf-sort": SORTTracker}[name]
    tracker = cls(frame_rate=float(frame_rate), **options)

    def prepare(dets: np.ndarray) -> Any:
        dets = _check_dets(dets)
        return sv.Detections(
            xyxy=dets[:, :4].copy(),
            confidence=dets[:, 4].copy(),
            class_id=np.maximum(dets[:, 5], 0).astype(int),
        )

    def step(det: Any, frame: np.ndarray | None) -> Any:
        return tracker.update(det)      # these trackers ignore (and warn about) a frame

    def postprocess(out: Any) -> np.ndarray:
        # sv.Detections with tracker_id; -1 marks unmatched / not yet confirmed detections
        if len(out) == 0 or out.tracker_id is None:
            return _EMPTY_OUT
        keep = np.asarray(out.tracker_id) >= 0
        if not keep.any():
            return _EMPTY_OUT
        res = np.empty((int(keep.sum()), 5), dtype=np.float64)
        res[:, :4] = out.xyxy[keep]
        res[:, 4] = np.asarray(out.tracker_id)[keep] + 1   # Roboflow ids start at 0
        return res

    return Adapter(name, tracker, prepare, step, postprocess)


def make_tracker(name: str, frame_rate: float, image_size: tuple[int, int] = (1280, 720), **options: Any) -> Adapter:
    """Build the named tracker with its default parameters at ``frame_rate``.

    image_size  (width, height) of the video, used only for the blank frame handed to boxmot.
    options     for ablations only: dmtrack takes ``config`` / ``motion_model``, the Roboflow
                trackers constructor keywords; the published defaults are what the tables use.
    """
    if name in DMTRACK_VARIANTS:
        return _make_dmtrack(name, frame_rate, image_size, **options)
    if name.startswith("boxmot-") and name in TRACKERS:
        return _make_boxmot(name, frame_rate, image_size)
    if name.startswith("rf-") and name in TRACKERS:
        return _make_roboflow(name, frame_rate, image_size, **options)
    raise ValueError(f"unknown tracker {name!r}; valid names: {', '.join(TRACKERS)}")


def runnable(spec: str, error, notes: list[str]) -> list[str]:
    """The comma-separated tracker names of ``spec`` that can be built here. An unknown name is
    ``error(message)`` (argparse's ``p.error``); one that cannot be built (missing package) is
    skipped with its reason appended to ``notes``."""
    names = [n.strip() for n in spec.split(",") if n.strip()]
    for n in names:
        if n not in TRACKERS:
            error(f"unknown tracker {n!r}; valid: {', '.join(TRACKERS)}")
    out = []
    for n in names:
        why = available(n)
        if why:
            notes.append(f"skipped tracker {n}: {why}")
        else:
            out.append(n)
    return out


def available(name: str) -> str | None:
    """None when ``name`` can be built here, else the reason it cannot (missing package...)."""
    try:
        make_tracker(name, 30.0, (64, 64))
    except ImportError as exc:     # a peer (or dmtrack.tracker) is not installed / not written yet
        return f"{type(exc).__name__}: {exc}"
    return None
