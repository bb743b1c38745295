"""Video sources: frames.csv parsing, FileSource on real mp4s written here with PyAV (exact
time stamps, frame numbers, corrupt and truncated files), OpenCVSource reconnect, LiveReader."""
from __future__ import annotations

import fractions
import logging
import threading
import time
from pathlib import Path

import av
import numpy as np
import pytest

from companion.sources import (FileSource, Frame, LiveReader, OpenCVSource, SourceError, VideoSource,
                               make_source, read_frames_csv, write_frames_csv)
from dmtrack.formats.errors import FormatError

ROOT = Path(__file__).resolve().parents[1]
TB = fractions.Fraction(1, 90000)
W, H = 64, 48


def frame_image(i: int) -> np.ndarray:
    """(H, W, 3) test pattern whose mean grey level encodes i."""
    img = np.full((H, W, 3), (i * 11) % 200 + 20, np.uint8)
    img[: H // 2, : W // 2] = 255 - img[: H // 2, : W // 2]
    return img


def write_video(path: Path, pts: list[int], codec: str = "libx264", creation_time: str | None = None) -> Path:
    """An mp4 (moov first) with the given PTS in 1/90000 s."""
    c = av.open(str(path), "w", options={"movflags": "faststart"})
    if creation_time:
        c.metadata["creation_time"] = creation_time
    s = c.add_stream(codec, rate=30)
    s.width, s.height = W, H
    s.pix_fmt = "yuv420p" if codec == "libx264" else "yuvj420p"
    s.time_base = TB
    s.codec_context.time_base = TB
    if codec == "libx264":
        s.options = {"preset": "ultrafast"}
    for i, p in enumerate(pts):
        f = av.VideoFrame.from_ndarray(frame_image(i), format="bgr24")
        f.pts, f.time_base = p, TB
        for pk in s.encode(f):
            c.mux(pk)
    for pk in s.encode():
        c.mux(pk)
    c.close()
    return path


# jittered 30 fps stamps, in 1/90000 s
PTS = [int(i * 3000 + (0 if i % 4 else 170) + 37 * (i % 3)) for i in range(20)]


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    return write_video(tmp_path_factory.mktemp("v") / "video.mp4", PTS)


# -- frames.csv ----------------------------------------------------------------------------------

def test_frames_csv_roundtrip(tmp_path):
    t = 1767225600.0 + np.arange(5) / 30
    write_frames_csv(tmp_path / "frames.csv", t)
    np.testing.assert_allclose(read_frames_csv(tmp_path / "frames.csv"), t, atol=1e-6)
    (tmp_path / "b.csv").write_text("frame, unix_time, extra\n\n1, 10.5, x\n2,10.6,y\n")
    np.testing.assert_array_equal(read_frames_csv(tmp_path / "b.csv"), [10.5, 10.6])


@pytest.mark.parametrize("text, line, field, words", [
    ("", 1, None, "empty"),
    ("frame,time\n1,1.0\n", 1, None, "header"),
    ("frame,unix_time\n", 1, None, "no frame rows"),
    ("frame,unix_time\n1,1.0\nx,2.0\n", 3, 1, "not a number"),
    ("frame,unix_time\n1,1.0\n2.5,2.0\n", 3, 1, "whole number"),
    ("frame,unix_time\n1,1.0\n3,2.0\n", 3, 1, "expected 2"),
    ("frame,unix_time\n2,1.0\n", 2, 1, "expected 1"),
    ("frame,unix_time\n1,abc\n", 2, 2, "unix_time"),
    ("frame,unix_time\n1,nan\n", 2, 2, "not finite"),
    ("frame,unix_time\n1,5.0\n2,4.0\n", 3, 2, "earlier"),
    ("frame,unix_time\n1\n", 2, None, "2 fields"),
])
def test_frames_csv_errors_name_file_line_field(tmp_path, text, line, field, words):
    p = tmp_path / "frames.csv"
    p.write_text(text)
    with pytest.raises(FormatError) as e:
        read_frames_csv(p)
    assert e.value.line == line and e.value.field == field
    assert str(p) in str(e.value) and words in str(e.value)


# -- FileSource -----------------------------------------------------------------------------------

def test_file_source_pts_times_exact(video):
    src = FileSource(video, video_start=1000.0)
    assert (src.width, src.height) == (W, H) and src.num_frames == len(PTS)
    frames = list(src)
    assert [f.index for f in frames] == list(range(1, len(PTS) + 1))
    np.testing.assert_allclose([f.time for f in frames], [1000.0 + (p - PTS[0]) / 90000 for p in PTS], rtol=0, atol=1e-9)
    f = frames[3]
    assert f.image.shape == (H, W, 3) and f.image.dtype == np.uint8 and f.gray.shape == (H, W)
    assert f.gray is f.gray                                          # cached
    assert abs(float(f.image[H // 2:, W // 2:].mean()) - frame_image(3)[-1, -1, 0]) < 6   # decoded in order
    assert src.stats.frames == len(PTS) and src.stats.corrupt == 0 and not src.stats.truncated
    assert src.read() is None


def test_file_source_frames_csv_and_row_count(video, tmp_path, caplog):
    times = 1767225600.0 + np.arange(len(PTS)) * 0.0333
    write_frames_csv(tmp_path / "frames.csv", times)
    frames = list(FileSource(video, frame_times=tmp_path / "frames.csv"))
    np.testing.assert_allclose([f.time for f in frames], times, atol=1e-6)
    write_frames_csv(tmp_path / "short.csv", times[:-3])
    with pytest.raises(SourceError, match=r"more frames|has only 17 rows"):
        FileSource(video, frame_times=tmp_path / "short.csv")
    write_frames_csv(tmp_path / "long.csv", np.append(times, times[-1] + 1))
    with caplog.at_level(logging.WARNING):
        assert len(list(FileSource(video, frame_times=tmp_path / "long.csv"))) == len(PTS)
    assert "21 rows" in caplog.text


def test_file_source_creation_time_and_missing_times(tmp_path):
    v = write_video(tmp_path / "c.mp4", PTS[:3], creation_time="2026-01-01T00:00:00.000000Z")
    frames = list(FileSource(v))
    assert frames[0].time == 1767225600.0
    assert frames[2].time == pytest.approx(1767225600.0 + (PTS[2] - PTS[0]) / 90000, abs=1e-9)
    bare = write_video(tmp_path / "bare.mp4", PTS[:3])
    with pytest.raises(SourceError, match="neither a frames.csv"):
        FileSource(bare)
    with pytest.raises(SourceError, match="not found"):
        FileSource(tmp_path / "nope.mp4", video_start=0)


def test_corrupt_frame_is_skipped_counted_and_numbering_kept(tmp_path, caplog):
    v = write_video(tmp_path / "mj.mp4", list(range(0, 30000, 3000)), codec="mjpeg")
    with av.open(str(v)) as c:
        pos = [(pk.pos, pk.size) for pk in c.demux() if pk.size]
    data = bytearray(v.read_bytes())
    o, n = pos[4]
    data[o:o + n] = b"\x00" * n                       # frame 5 destroyed
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(bytes(data))
    src = FileSource(bad, video_start=0.0)
    with caplog.at_level(logging.WARNING):
        frames = list(src)
    assert [f.index for f in frames] == [1, 2, 3, 4, 6, 7, 8, 9, 10]
    assert frames[4].time == pytest.approx(5 * 3000 / 90000)
    assert src.stats.corrupt == 1 and "undecodable" in caplog.text


def test_truncated_file_ends_cleanly_with_warning(video, tmp_path, caplog):
    data = video.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    src = FileSource(cut, video_start=0.0)
    with caplog.at_level(logging.WARNING):
        frames = list(src)
    assert 0 < len(frames) < len(PTS)
    assert [f.index for f in frames] == list(range(1, len(frames) + 1))
    assert src.stats.truncated and "truncated" in caplog.text


def test_demo_recording_reads_with_its_frames_csv():
    demo = ROOT / "companion" / "data" / "demo"
    if not (demo / "video.mp4").is_file():
        pytest.skip("companion/data/demo not generated yet")
    times = read_frames_csv(demo / "frames.csv")
    src = make_source(demo / "video.mp4", frame_times=demo / "frames.csv")
    frames = list(src)
    assert len(frames) == len(times) and src.stats.corrupt == 0
    np.testing.assert_array_equal([f.time for f in frames], times)


# -- registry, OpenCV, shape changes ----------------------------------------------------------------

def test_make_source_registry(video):
    with pytest.raises(ValueError, match="valid names: file, opencv"):
        make_source("webcam:0")
    src = make_source(f"file:{video}", video_start=0.0)
    assert isinstance(src, FileSource)
    src.close()
    assert src.read() is None


def test_opencv_source_reconnects_and_stamps_wall_clock(video):
    sleeps = []
    src = OpenCVSource(str(video), max_reconnects=1, backoff_s=0.25, sleep=sleeps.append)
    t0 = time.time()
    frames = list(src)
    assert len(frames) == 2 * len(PTS)                 # the "stream" dropped at its end, reopened once
    assert src.stats.reconnects == 1 and sleeps == [0.25]
    assert [f.index for f in frames] == list(range(1, 2 * len(PTS) + 1))
    ts = np.array([f.time for f in frames])
    assert np.all(np.diff(ts) >= 0) and t0 <= ts[0] <= time.time()
    with pytest.raises(SourceError):
        OpenCVSource("/nonexistent/video.mp4")


class FakeSource(VideoSource):
    """n frames as fast as asked, optionally of changing shapes."""

    def __init__(self, n: int, shapes=None):
        super().__init__()
        self.n, self.i, self.shapes = n, 0, shapes

    def read(self):
        if self.i >= self.n:
            return None
        self.i += 1
        shape = self.shapes[self.i - 1] if self.shapes else (8, 8, 3)
        img = np.zeros(shape, np.uint8)
        self._note_shape(img, "fake")
        self.stats.frames += 1
        return Frame(self.i, self.i / 30.0, img)

    def close(self):
        self.n = 0

    width = height = 8
    fps = 30.0


def test_resolution_changes_are_reported():
    src = FakeSource(4, shapes=[(8, 8, 3), (8, 8, 3), (6, 10, 3), (6, 10, 3)])
    frames = list(src)
    assert src.stats.resolution_changes == 1 and frames[2].shape == (6, 10, 3) and frames[2].width == 10


# -- LiveReader ------------------------------------------------------------------------------------

def test_live_reader_newest_frame_wins_and_counts_drops():
    src = FakeSource(200)
    gate = threading.Event()
    real_read = src.read

    def slow_start_read():
        gate.wait(2.0)
        time.sleep(0.0005)
        return real_read()

    src.read = slow_start_read
    reader = LiveReader(src)
    taken = []
    gate.set()
    while True:
        f = reader.get(timeout=2.0)
        if f is None:
            break
        taken.append(f.index)
        time.sleep(0.01)                            # a slow consumer
    assert reader.ended
    assert reader.stats.dropped > 0 and src.stats.dropped == reader.stats.dropped
    assert len(taken) + reader.stats.dropped == 200 and taken[-1] == 200
    assert taken == sorted(taken)
    reader.close()


def test_live_reader_paces_a_file_by_its_stamps(video):
    start = time.monotonic()
    with LiveReader(FileSource(video, video_start=0.0), paced=True, speed=4.0) as reader:
        taken = []
        while (f := reader.get(timeout=2.0)) is not None:
            taken.append(f)
    elapsed = time.monotonic() - start
    span = (PTS[-1] - PTS[0]) / 90000 / 4.0          # ≈ 0.16 s at 4x
    assert elapsed >= span * 0.9
    assert taken[-1].index == len(PTS) and reader.stats.dropped == 0
    assert reader.get(timeout=0.01) is None


def test_live_reader_stamps_with_the_wall_clock_and_loops(video):
    """A file played live: each frame gets the clock's time when released (not its PTS), and with
    reopen it plays again with frame numbers going on."""
    clock = iter(np.arange(1000.0, 2000.0, 1.0))
    with LiveReader(FileSource(video, video_start=0.0), paced=True, speed=8.0, stamp=lambda: next(clock),
                    reopen=lambda: FileSource(video, video_start=0.0), start=False) as reader:
        assert not reader.started
        reader.start()
        taken = []
        while len(taken) < 2 * len(PTS) and (f := reader.get(timeout=2.0)) is not None:
            taken.append(f)
    idx = [f.index for f in taken]
    assert idx == sorted(set(idx)) and idx[-1] > len(PTS) and idx[0] == 1       # the second pass goes on counting
    times = np.array([f.time for f in taken])
    assert np.all(times >= 1000.0) and np.all(np.diff(times) > 0)                    # stamped by the clock, in order
