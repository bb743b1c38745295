"""Readers and writers of dmtrack.formats on hand-built files in each exact format."""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from dmtrack.formats import (FormatError, FrameTable, MotResultWriter, read_mot_detections, read_mot_results,
                             read_uavdt, read_visdrone, write_mot_results, write_visdrone_results)
from dmtrack.types import Track, TrackState

FIXTURES = Path(__file__).parent / "fixtures" / "formats"


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ---------------------------------------------------------------- readers, well-formed files

def test_mot_detections_10_columns():
    t = read_mot_detections(FIXTURES / "mot_det.txt")
    assert t.columns == 10 and t.skipped == 0 and len(t) == 4
    np.testing.assert_array_equal(t.frame, [1, 1, 2, 4])  # sorted by frame, file order within a frame
    np.testing.assert_array_equal(t.cls, [0, 2, 0, 0])  # -1 -> 0 (one class), 2 kept, 0 kept
    np.testing.assert_array_equal(t.id, [-1, -1, -1, -1])
    np.testing.assert_allclose(t.xyxy[1], [100.5, 200.25, 130.5, 260.25])  # x, y, w, h -> corners
    np.testing.assert_allclose(t.xywh[1], [100.5, 200.25, 30, 60])
    np.testing.assert_allclose(t.score, [0.9, 0.75, 0.25, 0.5])


def test_by_frame_yields_detections_including_gaps():
    t = read_mot_detections(FIXTURES / "mot_det.txt")
    frames = list(t.by_frame())
    assert [f for f, _ in frames] == [1, 2, 3, 4]
    assert [len(d) for _, d in frames] == [2, 1, 0, 1]
    np.testing.assert_array_equal(frames[0][1].classes, [0, 2])
    assert [f for f, _ in t.by_frame(include_empty=False)] == [1, 2, 4]
    assert [f for f, _ in t.by_frame(num_frames=6)] == [1, 2, 3, 4, 5, 6]


def test_mot_detections_7_columns():
    t = read_mot_detections(FIXTURES / "mot_det7.txt")
    assert t.columns == 7 and len(t) == 2
    np.testing.assert_array_equal(t.cls, [0, 0])
    np.testing.assert_allclose(t.xyxy[1], [11, 21, 41, 61])


def test_mot15_gt_and_results():
    t = read_mot_results(FIXTURES / "mot15_gt.txt")
    assert t.columns == 10
    np.testing.assert_array_equal(t.id, [1, 2, 1])
    np.testing.assert_array_equal(t.cls, [-1, -1, -1])
    np.testing.assert_allclose(t.score, [1, 1, 1])


def test_mot17_gt_9_columns():
    t = read_mot_results(FIXTURES / "mot17_gt.txt")
    assert t.columns == 9
    np.testing.assert_array_equal(t.cls, [7, 1, 1])
    np.testing.assert_allclose(t.score, [0, 1, 1])
    np.testing.assert_allclose(t.extra["visibility"], [1, 0.86173, 0.86173])


def test_visdrone():
    t = read_visdrone(FIXTURES / "visdrone_gt.txt")
    np.testing.assert_array_equal(t.cls, [0, 4, 4, 1])
    np.testing.assert_array_equal(t.id, [0, 1, 1, 2])
    np.testing.assert_allclose(t.extra["occlusion"], [0, 0, 1, 2])
    np.testing.assert_allclose(t.extra["truncation"], [0, 0, 0, 1])
    np.testing.assert_allclose(t.xyxy[0], [593, 43, 767, 233])


def test_uavdt():
    t = read_uavdt(FIXTURES / "uavdt_gt.txt")
    np.testing.assert_array_equal(t.frame, [1, 1, 2])
    np.testing.assert_array_equal(t.cls, [1, 3, 1])
    np.testing.assert_allclose(t.score, [1, 1, 1])
    np.testing.assert_allclose(t.extra["out_of_view"], [1, 2, 1])
    np.testing.assert_allclose(t.extra["occlusion"], [1, 3, 2])


@pytest.mark.parametrize("reader", [read_mot_detections, read_mot_results, read_visdrone, read_uavdt])
@pytest.mark.parametrize("text", ["", "\n\n  \n"])
def test_empty_files_are_valid(tmp_path, reader, text):
    t = reader(_write(tmp_path, "empty.txt", text))
    assert len(t) == 0 and t.xyxy.shape == (0, 4) and t.skipped == 0
    assert list(t.by_frame()) == []


def test_crlf_blank_lines_and_trailing_comma(tmp_path):
    path = _write(tmp_path, "det.txt", "1,-1,1,2,3,4,0.5,-1,-1,-1\r\n\r\n2,-1,1,2,3,4,0.5,-1,-1,-1,\r\n")
    t = read_mot_detections(path)
    np.testing.assert_array_equal(t.frame, [1, 2])


def test_missing_file():
    with pytest.raises(FileNotFoundError):
        read_mot_detections(FIXTURES / "no_such_file.txt")


# ---------------------------------------------------------------- malformed lines

GOOD_DET = "1,-1,10,20,30,40,0.9,-1,-1,-1\n"

BAD_LINES = [
    # (reader, bad line, expected field number, field name, words in the reason)
    (read_mot_detections, "2,-1,abc,20,30,40,0.9,-1,-1,-1", 3, "x", "'abc' is not a number"),
    (read_mot_detections, "2,-1,10,20,30,40,nan,-1,-1,-1", 7, "score", "'nan' is not finite"),
    (read_mot_detections, "2,-1,10,inf,30,40,0.9,-1,-1,-1", 4, "y", "'inf' is not finite"),
    (read_mot_detections, "2,-1,10,20,-30,40,0.9,-1,-1,-1", 5, "w", "must be >= 0"),
    (read_mot_detections, "2,-1,10,20,30,-4,0.9,-1,-1,-1", 6, "h", "must be >= 0"),
    (read_mot_detections, "0,-1,10,20,30,40,0.9,-1,-1,-1", 1, "frame", "must be >= 1"),
    (read_mot_detections, "2.5,-1,10,20,30,40,0.9,-1,-1,-1", 1, "frame", "is not an integer"),
    (read_mot_detections, "2,-1,10,20,30,40,0.9,1.5,-1,-1", 8, "cls", "is not an integer"),
    (read_mot_detections, "2,-1,10,20,30,40,0.9,,-1,-1", 8, "cls", "'' is not a number"),
    (read_mot_detections, "2,-1,10,20,30", None, None, "expected 10 or 7 fields"),
    (read_mot_detections, "2,-1,10,20,30,40,0.9", None, None, "expected 10 fields like the rest of the file"),
    (read_mot_results, "2,1.5,10,20,30,40,1,-1,-1,-1", 2, "id", "is not an integer"),
    (read_mot_results, "2,1,10,20,30,40,1,-1", None, None, "expected 10 or 9 or 7 fields"),
    (read_visdrone, "2,1,10,20,30,40,1,12,0,0", 8, "category", "must be <= 11"),
    (read_visdrone, "2,1,10,20,30,40,1,x,0,0", 8, "category", "is not a number"),
    (read_uavdt, "2,1,10,20,30,40,1,1,car", 9, "category", "'car' is not a number"),
]


@pytest.mark.parametrize("reader,bad,field,name,reason", BAD_LINES)
def test_malformed_line_names_file_line_and_field(tmp_path, reader, bad, field, name, reason):
    good = {read_mot_detections: GOOD_DET, read_mot_results: "1,1,10,20,30,40,1,-1,-1,-1\n",
            read_visdrone: "1,1,10,20,30,40,1,4,0,0\n", read_uavdt: "1,1,10,20,30,40,1,1,1\n"}[reader]
    path = _write(tmp_path, "det.txt", good + "\n" + bad + "\n" + good)  # the bad line is line 3
    with pytest.raises(FormatError) as info:
        reader(path)
    err = info.value
    assert str(err).startswith(f"{path}:3: ")
    assert (err.path, err.line, err.field, err.field_name) == (str(path), 3, field, name)
    if field is not None:
        assert f"field {field} ({name})" in str(err)
    assert reason in str(err)


def test_first_bad_line_is_reported(tmp_path):
    path = _write(tmp_path, "det.txt", GOOD_DET + "1,-1,10,20,-1,40,0.9,-1,-1,-1\n" + "1,-1,abc,20,30,40,0.9,-1,-1,-1\n")
    with pytest.raises(FormatError, match=r"det.txt:2: field 5 \(w\)"):
        read_mot_detections(path)


def test_bad_first_line_column_count(tmp_path):
    path = _write(tmp_path, "det.txt", "1,2,3\n" + GOOD_DET)
    with pytest.raises(FormatError, match=r"det.txt:1: expected 10 or 7 fields"):
        read_mot_detections(path)


def test_skip_bad_lines_counts_and_warns(tmp_path, caplog):
    text = GOOD_DET + "2,-1,abc,20,30,40,0.9,-1,-1,-1\n" + "2,-1,1,2\n" + "0,-1,1,2,3,4,0.5,-1,-1,-1\n" + GOOD_DET
    path = _write(tmp_path, "det.txt", text)
    with caplog.at_level(logging.WARNING, logger="dmtrack.formats"):
        t = read_mot_detections(path, skip_bad_lines=True)
    assert len(t) == 2 and t.skipped == 3
    assert any("skipped 3 malformed line(s)" in r.getMessage() and "det.txt:2" in r.getMessage()
               for r in caplog.records)


def test_skip_bad_lines_all_bad(tmp_path):
    t = read_mot_detections(_write(tmp_path, "det.txt", "a,b\nc,d\n"), skip_bad_lines=True)
    assert len(t) == 0 and t.skipped == 2


# ---------------------------------------------------------------- writers

def test_write_mot_results_from_corner_array(tmp_path):
    rows = np.array([[2, 7, 10, 20, 40.555, 60, 0.98765],
                     [1, 3, 0, 0, 1, 2, 1.0]])  # frame, id, x1, y1, x2, y2, conf
    path = tmp_path / "out" / "seq.txt"
    assert write_mot_results(path, rows) == 2
    assert path.read_text() == "1,3,0.00,0.00,1.00,2.00,1.00,-1,-1,-1\n2,7,10.00,20.00,30.55,40.00,0.99,-1,-1,-1\n"
    assert [p.name for p in path.parent.iterdir()] == ["seq.txt"]  # no temporary file left behind
    back = read_mot_results(path)
    np.testing.assert_array_equal(back.id, [3, 7])
    np.testing.assert_allclose(back.xyxy[1], [10, 20, 40.55, 60], atol=0.01)


def test_write_mot_results_from_tracks_and_table(tmp_path):
    track = Track(track_id=5, xyxy=np.array([1.0, 2.0, 4.0, 8.0]), score=0.5, cls=0, state=TrackState.TRACKED)
    path = tmp_path / "a.txt"
    write_mot_results(path, [(1, [track]), (2, []), (3, [track])])
    assert path.read_text() == "1,5,1.00,2.00,3.00,6.00,0.50,-1,-1,-1\n3,5,1.00,2.00,3.00,6.00,0.50,-1,-1,-1\n"
    table = read_mot_results(path)
    write_mot_results(tmp_path / "b.txt", table)
    assert (tmp_path / "b.txt").read_text() == path.read_text()
    write_mot_results(tmp_path / "c.txt", [])
    assert (tmp_path / "c.txt").read_text() == ""


def test_streaming_writer_flushes_complete_frames(tmp_path):
    track = Track(track_id=1, xyxy=np.array([0.0, 0.0, 10.0, 10.0]), score=0.9, cls=4, state=TrackState.TRACKED)
    path = tmp_path / "live.txt"
    with MotResultWriter(path) as w:
        w.write_frame(1, [track])
        assert path.read_text() == "1,1,0.00,0.00,10.00,10.00,0.90,-1,-1,-1\n"  # visible before close
        w.write_frame(2, [track])
    assert len(read_mot_results(path)) == 2
    with MotResultWriter(tmp_path / "vis.txt", class_column=True) as w:
        w.write_frame(1, [track])
    assert (tmp_path / "vis.txt").read_text() == "1,1,0.00,0.00,10.00,10.00,0.90,4,-1,-1\n"


def test_write_visdrone_results_round_trip(tmp_path):
    table = FrameTable(frame=[1, 1], id=[1, 2], xyxy=[[0, 0, 10, 10], [5, 5, 7, 9]], score=[0.9, 0.4], cls=[4, 1])
    path = tmp_path / "seq.txt"
    write_visdrone_results(path, table)
    assert path.read_text() == "1,1,0.00,0.00,10.00,10.00,0.90,4,-1,-1\n1,2,5.00,5.00,2.00,4.00,0.40,1,-1,-1\n"
    back = read_visdrone(path)
    np.testing.assert_array_equal(back.cls, [4, 1])
    np.testing.assert_allclose(back.xyxy, table.xyxy)


def test_frame_table_checks_lengths():
    with pytest.raises(ValueError, match="id has 1 rows"):
        FrameTable(frame=[1, 2], id=[1], xyxy=np.zeros((2, 4)), score=[1, 1], cls=[0, 0])
