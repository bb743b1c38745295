"""Video and detector faults through the whole app: frames of the wrong size or type, a camera that
changes resolution, a stalled / dropped-and-reconnected / failing source, a truncated mp4; a
detector that raises on one frame, NaN / inf / negative boxes, 10,000 detections in one frame,
an empty scene for 10 minutes (synthetic frames on the recording clock, fake source)."""
from __future__ import annotations

import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from companion.detectors.base import SafeDetector
from companion.sources.live import LiveReader
from dmtrack.formats.mot import read_mot_results
from test_fault_kit import (ACTIVE, COASTING, H, IDLE, STOP, T0, TRACK_POINT, W, FakeDetector, FakeSource, SynthTlog,
                            frame_times, one_target, run_app)
from test_fault_replay import check_complete

REC = Path(__file__).parent / "recordings" / "orbit_track"
ERROR = 2   # CAMERA_TRACKING_STATUS_FLAGS_ERROR: lost while still selected (companion/target.py)
APP_BUG_RES = ("companion/app.py Companion.process returns early on a frame of the wrong size without "
               "_send_due: while the camera's resolution is wrong no HEARTBEAT and no tracking status go out")


def selected_run(tmp_path, seconds, fps=15.0, override=None, detector=None, stop_s=None, **kw):
    tl = SynthTlog(seconds)
    tl.command(1.0, TRACK_POINT, 0.5, 0.5, 0.05, 0)
    if stop_s is not None:
        tl.command(stop_s, STOP, 0)
    src = FakeSource(frame_times(seconds, fps=fps), override=override, fps=fps)
    return run_app(tmp_path / "out", src, detector or FakeDetector(one_target), tl.write(tmp_path / "f.tlog"), **kw)


# -- frames ---------------------------------------------------------------------------------------
BAD_FRAMES = {
    30: np.zeros((H, W), np.uint8),                 # gray camera
    31: np.full((H, W, 3), 0.5, np.float32),        # float image
    32: np.zeros((H, W, 4), np.uint8),              # BGRA
    33: np.zeros((0, 0, 3), np.uint8),              # nothing decoded
    34: np.zeros((H // 2, W // 2, 3), np.uint8),    # wrong size
    35: np.full((H, W, 3), np.nan),                 # float64 with NaN
    36: np.zeros((H, W, 3), np.uint16),             # 16-bit
    37: np.zeros((H, W, 1), np.uint8),              # one channel
    38: np.zeros((W,), np.uint8),                   # not an image
    39: np.zeros((H, W, 5), np.uint8),              # five channels
}


@pytest.mark.parametrize("annotate", [False, True])
def test_frames_of_wrong_size_or_type_are_converted_or_dropped_and_counted(tmp_path, annotate):
    """Found by this suite: a float64 frame crashed cv2.cvtColor (CMC / motion detector) and a gray
    frame crashed the annotated-video writer; now Frame converts what it can (as_bgr8) and reports
    size 0 for what it cannot, which the app drops and counts."""
    seconds, fps = 4.0, 15.0
    run = selected_run(tmp_path, seconds, fps, override=BAD_FRAMES, annotate=annotate, cmc="auto")
    n = int(seconds * fps)
    dropped = 4                                      # 0x0, half size, 1-D, 5 channels
    check_complete(run, n - dropped)
    assert run.summary["dropped_frames"] == dropped
    assert run.summary["frames"] + run.summary["dropped_frames"] == n      # every frame accounted for
    assert run.status_at(seconds - 0.2) == ACTIVE
    if annotate:
        import av

        with av.open(str(run.out / "annotated.mp4")) as c:
            assert sum(1 for _ in c.decode(video=0)) == n - dropped


def test_camera_changes_resolution_frames_dropped_counted_app_stays_up(tmp_path):
    seconds, fps = 6.0, 15.0
    small = np.zeros((H // 2, W // 2, 3), np.uint8)
    change = int(3.0 * fps)
    run = selected_run(tmp_path, seconds, fps, override={k: small for k in range(change, int(seconds * fps) + 1)})
    assert run.summary["frames"] == change - 1
    assert run.summary["dropped_frames"] == int(seconds * fps) - change + 1
    assert read_mot_results(run.out / "tracks.txt").num_frames == change - 1


def test_camera_changes_resolution_heartbeat_and_status_go_on(tmp_path):
    seconds, fps = 6.0, 15.0
    small = np.zeros((H // 2, W // 2, 3), np.uint8)
    run = selected_run(tmp_path, seconds, fps, override={k: small for k in range(45, int(seconds * fps) + 1)})
    hb = [m._timestamp - T0 for m in run.of("HEARTBEAT")]
    assert max(hb) > seconds - 1.5                                  # still alive for the GCS
    assert run.status_at(seconds - 0.2) in (IDLE, ACTIVE | COASTING, ERROR)  # lost, not a stale ACTIVE


def test_source_stall_in_live_mode_keeps_heartbeats_going(tmp_path):
    """A live camera that stalls 2.5 s: the loop keeps serving MAVLink (heartbeat at 1 Hz) and
    picks the stream up again."""
    fps = 15.0
    times = time.time() + np.arange(int(5 * fps)) / fps
    src = LiveReader(FakeSource(times, override={30: 2.5}, fps=fps), paced=True)
    t0 = time.time()
    run = run_app(tmp_path / "out", src, FakeDetector(one_target), None)
    hb = np.array([m._timestamp for m in run.of("HEARTBEAT")]) - t0
    stall = (30 / fps, 30 / fps + 2.5)
    assert np.sum((hb > stall[0] + 0.2) & (hb < stall[1])) >= 2
    assert run.summary["frames"] + run.summary["dropped_frames"] == len(times)
    # live: the frames overdue after the stall are skipped (newest wins, counted), the stream goes on
    assert run.summary["frames"] >= 30 and read_mot_results(run.out / "tracks.txt").frame.max() == len(times)


def test_stream_drops_and_reconnects_target_coasts_then_is_reacquired(tmp_path):
    """An RTSP-like source loses 2 s of video and comes back (frame stamps jump)."""
    fps = 15.0
    times = np.concatenate([frame_times(4, fps=fps), frame_times(4, start=T0 + 6.0, fps=fps)])
    tl = SynthTlog(10.0)
    tl.command(1.0, TRACK_POINT, 0.5, 0.5, 0.05, 0)
    run = run_app(tmp_path / "out", FakeSource(times, fps=fps), FakeDetector(one_target), tl.write(tmp_path / "f.tlog"),
                  lost_timeout_s=3.0)
    check_complete(run, len(times))
    assert run.status_at(3.9) == ACTIVE and run.status_at(9.5) == ACTIVE
    ids = {int(m.rec_top_x * 1000) for m in run.of("CAMERA_TRACKING_IMAGE_STATUS") if m.tracking_status == ACTIVE}
    assert ids                                                       # reported all along
    tracks = read_mot_results(run.out / "tracks.txt")
    centre = tracks.id[(tracks.xyxy[:, 0] > 120) & (tracks.xyxy[:, 0] < 170)]
    assert len(set(centre.tolist())) == 1                           # the same track id across the drop


def test_source_that_raises_mid_stream_leaves_complete_outputs(tmp_path):
    fps = 15.0
    src = FakeSource(frame_times(4, fps=fps), override={40: OSError("stream reset by peer")}, fps=fps)
    tl = SynthTlog(4.0)
    with pytest.raises(OSError, match="stream reset"):
        run_app(tmp_path / "out", src, FakeDetector(one_target), tl.write(tmp_path / "f.tlog"))
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["frames"] == 39
    assert read_mot_results(tmp_path / "out" / "tracks.txt").num_frames == 39


def _copy_recording(tmp_path, faststart: bool) -> Path:
    import av

    rec = tmp_path / "rec"
    shutil.copytree(REC, rec, ignore=shutil.ignore_patterns("gt*", "video.mp4"))
    if faststart:   # remux with the index (moov) first, as a streaming recorder writes it
        with av.open(str(REC / "video.mp4")) as src, \
                av.open(str(rec / "video.mp4"), "w", options={"movflags": "faststart"}) as dst:
            s_in = src.streams.video[0]
            s_out = dst.add_stream_from_template(s_in)
            for pkt in src.demux(s_in):
                if pkt.dts is not None:
                    pkt.stream = s_out
                    dst.mux(pkt)
    else:
        shutil.copy(REC / "video.mp4", rec / "video.mp4")
    data = (rec / "video.mp4").read_bytes()
    (rec / "video.mp4").write_bytes(data[: int(len(data) * 0.55)])
    return rec


def test_truncated_mp4_runs_to_where_it_ends(tmp_path):
    from companion.app_cli import main

    rec = _copy_recording(tmp_path, faststart=True)
    out = tmp_path / "out"
    rc = main(["--recording", str(rec), "--no-annotate", "--out", str(out), "--latency", "0.03"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert 60 < summary["frames"] < 240
    assert read_mot_results(out / "tracks.txt").num_frames <= summary["frames"]
    assert summary["commands"]["accepted"] >= 1          # the TRACK_POINT at frame 30 was still served


def test_truncated_mp4_without_index_exits_with_one_clear_line(tmp_path, capsys):
    from companion.app_cli import main

    rec = _copy_recording(tmp_path, faststart=False)
    rc = main(["--recording", str(rec), "--no-annotate", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "video.mp4" in err[0] and "moov" in err[0]


# -- detector ---------------------------------------------------------------------------------------
def test_detector_exception_on_one_frame(tmp_path):
    def flaky(frame):
        if frame.index == 40:
            raise RuntimeError("CUDA error: an illegal memory access")
        return one_target(frame)

    run = selected_run(tmp_path, 5.0, detector=SafeDetector(FakeDetector(flaky)))
    check_complete(run, 75)
    assert run.summary["detector_errors"] == 1
    assert run.status_at(40 / 15 + 0.05) in (ACTIVE, ACTIVE | COASTING) and run.status_at(4.9) == ACTIVE
    tracks = read_mot_results(run.out / "tracks.txt")
    centre = tracks.id[(tracks.xyxy[:, 0] > 120) & (tracks.xyxy[:, 0] < 170)]
    assert len(set(centre.tolist())) == 1                           # the target kept its id


def test_nan_inf_negative_boxes_are_dropped_and_counted(tmp_path):
    junk = np.array([[np.nan, 10, 20, 30, 0.9, 0], [np.inf, 10, 20, 30, 0.9, 0], [10, 10, -np.inf, 30, 0.9, 0],
                     [-500, -500, -400, -400, 0.9, 0], [50, 50, 40, 40, 0.9, 0], [60, 60, 70, 70, np.nan, 0],
                     [1e30, 1e30, 2e30, 2e30, 0.9, 0], [80, 80, 80, 80, 0.9, 0]])

    def noisy(frame):
        return np.vstack([one_target(frame), junk]) if frame.index % 3 == 0 else one_target(frame)

    run = selected_run(tmp_path, 5.0, detector=FakeDetector(noisy))
    check_complete(run, 75)
    assert run.summary["dropped_detections"] >= 25 * 4
    tracks = read_mot_results(run.out / "tracks.txt")
    assert np.all(np.isfinite(tracks.xyxy)) and np.all(np.abs(tracks.xyxy) < 1e6)
    for m in run.of("CAMERA_TRACKING_IMAGE_STATUS"):
        if m.tracking_status & ACTIVE:
            assert all(math.isfinite(v) and -0.5 <= v <= 1.5 for v in (m.rec_top_x, m.rec_top_y, m.rec_bottom_x, m.rec_bottom_y))
    from mav.camera_protocol import decode_track_list

    for tl in decode_track_list(run.of("DEBUG_FLOAT_ARRAY")).values():   # unused slots are NaN by design
        assert all(math.isfinite(v) for t in tl for v in (t.cx, t.cy, t.w, t.h, t.score))
    assert run.status_at(4.9) == ACTIVE


def test_ten_thousand_detections_in_one_frame(tmp_path):
    """Completes with sane output; its time and memory are figures of bench/bench_soak.py --burst."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, [W, H], (10_000, 2))
    burst = np.column_stack([xy, xy + rng.uniform(2, 12, (10_000, 2)), rng.uniform(0.1, 1.0, 10_000), np.zeros(10_000)])

    def det(frame):
        return burst if frame.index == 30 else one_target(frame)

    run = selected_run(tmp_path, 4.0, detector=FakeDetector(det))
    check_complete(run, 60)
    tracks = read_mot_results(run.out / "tracks.txt")
    assert np.all(np.isfinite(tracks.xyxy))
    assert np.bincount(tracks.frame.astype(int)).max() <= 10_000
    assert run.status_at(3.9) == ACTIVE                              # the selected target survived the burst


@pytest.mark.parametrize("fps", [10.0, pytest.param(30.0, marks=pytest.mark.skipif(
    os.environ.get("DMTRACK_SOAK") != "1", reason="18,000 frames (~20 s): set DMTRACK_SOAK=1"))])
def test_empty_scene_for_ten_minutes(tmp_path, fps):
    """10 minutes with nothing in them (fake source on the replay clock; 6,000 frames in CI, 18,000
    at 30 fps with DMTRACK_SOAK=1): no track, no crash, every frame counted, heartbeats all along,
    the status IDLE."""
    seconds = 600.0
    tl = SynthTlog(seconds, attitude_hz=2.0, position_hz=1.0)
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(lambda f: np.zeros((0, 6))),
                  tl.write(tmp_path / "f.tlog"), status_hz=1.0)
    check_complete(run, int(seconds * fps))
    assert run.summary["tracks_created"] == 0 and run.summary["detections"] == 0
    hb = np.array([m._timestamp for m in run.of("HEARTBEAT")]) - T0
    assert len(hb) >= seconds - 2 and np.diff(hb).max() < 1.5
    assert {m.tracking_status for m in run.of("CAMERA_TRACKING_IMAGE_STATUS")} == {IDLE}
