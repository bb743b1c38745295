"""mav.camera_protocol: messages field by field against common.xml, the track list, the schedule,
and mavlogdump decoding a tlog of what the companion sends."""
from __future__ import annotations

import json
import math
import struct
import subprocess
import sys

import pytest

from mav._pymavlink import mavlink, mavutil
from mav.camera_protocol import (
    FLAG_SELECTED, TRACK_LIST_MSG_ID, TRACK_LIST_NAME, TRACKS_PER_MESSAGE, CameraIdentity, CameraReporter,
    GeoFix, MessageSchedule, ReportRates, TargetReport, TrackEntry, decode_track_list, pack,
)

W, H = 1280, 720


def wire(msg, mav):
    """Pack with ``mav`` and decode with a fresh parser: what a receiver sees."""
    return mavlink.MAVLink(None).decode(bytearray(pack(msg, mav)))


@pytest.fixture
def rep():
    return CameraReporter(CameraIdentity(sysid=1, compid=100, resolution=(W, H)))


def test_heartbeat_identifies_a_camera(rep):
    m = wire(rep.heartbeat(), rep.mav)
    assert m.get_msgId() == 0 and m.get_type() == "HEARTBEAT"
    assert (m.type, m.autopilot) == (30, 8)                  # MAV_TYPE_CAMERA, MAV_AUTOPILOT_INVALID
    assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 100)
    assert m.base_mode == 0 and m.system_status == mavlink.MAV_STATE_ACTIVE and m.mavlink_version == 3


def test_component_id_is_configurable():
    r = CameraReporter(CameraIdentity(sysid=7, compid=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER))
    m = wire(r.heartbeat(), r.mav)
    assert (m.get_srcSystem(), m.get_srcComponent()) == (7, 191)


def test_camera_information_flags_names_resolution(rep):
    m = wire(rep.camera_information(1234), rep.mav)
    assert m.get_msgId() == 259
    assert m.flags == 512 | 1024 | 2048
    assert bytes(m.vendor_name).rstrip(b"\0") == b"dmtrack"
    assert bytes(m.model_name).rstrip(b"\0") == b"dmtrack-companion"
    assert (m.resolution_h, m.resolution_v, m.time_boot_ms) == (W, H, 1234)
    assert math.isnan(m.focal_length) and math.isnan(m.sensor_size_h)
    video = CameraReporter(CameraIdentity(capture_video=True, video_stream=True))
    assert video.camera_information().flags == 512 | 1024 | 2048 | 1 | 256   # + CAPTURE_VIDEO, HAS_VIDEO_STREAM


def test_image_status_idle_is_all_nan(rep):
    for report in (None, TargetReport(1, (0, 0, 1, 1), (W, H), "idle")):
        m = wire(rep.image_status(report), rep.mav)
        assert m.get_msgId() == 275
        assert (m.tracking_status, m.tracking_mode, m.target_data) == (0, 0, 0)
        assert all(math.isnan(getattr(m, f)) for f in ("point_x", "point_y", "radius", "rec_top_x", "rec_top_y", "rec_bottom_x", "rec_bottom_y"))


def test_image_status_tracking_rectangle_normalised(rep):
    m = wire(rep.image_status(TargetReport(5, (320, 180, 640, 540), (W, H), "tracking")), rep.mav)
    assert (m.tracking_status, m.tracking_mode, m.target_data) == (1, 2, 4)   # ACTIVE, RECTANGLE, IN_STATUS
    assert (m.rec_top_x, m.rec_top_y, m.rec_bottom_x, m.rec_bottom_y) == pytest.approx((0.25, 0.25, 0.5, 0.75))
    assert math.isnan(m.point_x) and math.isnan(m.point_y) and math.isnan(m.radius)


def test_image_status_coasting_is_active_plus_coasting_bit(rep):
    assert mavlink.CAMERA_TRACKING_STATUS_FLAGS_COASTING == 8   # pymavlink 2.4.50 common.xml (bitmask, wip)
    m = wire(rep.image_status(TargetReport(5, (0, 0, 10, 10), (W, H), "coasting")), rep.mav)
    assert m.tracking_status == 1 | 8 and m.tracking_mode == 2


def test_image_status_rect_clipped_to_unit_square(rep):
    m = rep.image_status(TargetReport(5, (-100, -50, W + 200, H / 2), (W, H), "tracking"))
    assert (m.rec_top_x, m.rec_top_y, m.rec_bottom_x, m.rec_bottom_y) == (0.0, 0.0, 1.0, 0.5)
    swapped = rep.image_status(TargetReport(5, (640, 540, 320, 180), (W, H), "tracking"))
    assert (swapped.rec_top_x, swapped.rec_bottom_x) == (0.25, 0.5)


def test_image_status_error(rep):
    m = rep.image_status(TargetReport(5, (0, 0, 1, 1), (W, H), "error"))
    assert m.tracking_status == 2 and m.tracking_mode == 0


def test_geo_status_fields(rep):
    geo = GeoFix(47.3977419, 8.5455938, 488.5, h_acc_m=3.0, v_acc_m=5.0, vel_ned=(1.5, -2.0, 0.25),
                 vel_acc=0.5, dist_m=42.0, hdg_rad=1.0, hdg_acc_rad=0.1)
    m = wire(rep.geo_status(TargetReport(5, (0, 0, 10, 10), (W, H), "tracking", geo)), rep.mav)
    assert m.get_msgId() == 276 and m.tracking_status == 1
    assert (m.lat, m.lon) == (473977419, 85455938)
    assert m.alt == pytest.approx(488.5)
    assert (m.h_acc, m.v_acc, m.vel_n, m.vel_e, m.vel_d, m.vel_acc, m.dist, m.hdg, m.hdg_acc) == pytest.approx(
        (3.0, 5.0, 1.5, -2.0, 0.25, 0.5, 42.0, 1.0, 0.1))


def test_geo_status_unknowns_nan_and_no_fix_idle(rep):
    m = rep.geo_status(TargetReport(5, (0, 0, 10, 10), (W, H), "coasting", GeoFix(-33.0, 151.0, 10.0)))
    assert m.tracking_status == 9 and (m.lat, m.lon) == (-330000000, 1510000000)
    assert all(math.isnan(getattr(m, f)) for f in ("h_acc", "v_acc", "vel_n", "vel_e", "vel_d", "vel_acc", "dist", "hdg", "hdg_acc"))
    for report in (None, TargetReport(5, (0, 0, 10, 10), (W, H), "tracking", None)):
        m = rep.geo_status(report)
        assert m.tracking_status == 0 and (m.lat, m.lon) == (0, 0) and math.isnan(m.alt)


def test_geofix_and_report_validation():
    with pytest.raises(ValueError, match="lat_deg"):
        GeoFix(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="state"):
        TargetReport(1, (0, 0, 1, 1), (W, H), "lost")


def test_track_list_round_trip_over_the_wire(rep):
    tracks = [TrackEntry(i, (10.0 * i, 20.0, 10.0 * i + 64, 92.0), 0.5 + i / 100, "coasting" if i % 3 == 0 else "tracking", i == 4)
              for i in range(1, 20)]
    msgs = rep.track_list(tracks, (W, H), frame=70000, time_usec=123456)
    assert len(msgs) == math.ceil(19 / TRACKS_PER_MESSAGE) == 3
    received = [wire(m, rep.mav) for m in msgs]
    for m in received:
        assert m.get_msgId() == TRACK_LIST_MSG_ID == 350
        assert m.name == TRACK_LIST_NAME and m.array_id == 70000 % 65536 and m.time_usec == 123456
    decoded = decode_track_list(received)[70000 % 65536]
    assert [t.track_id for t in decoded] == list(range(1, 20))
    t4 = decoded[3]
    assert t4.selected and not t4.coasting and t4.flags == 1 | FLAG_SELECTED
    assert (t4.cx, t4.cy, t4.w, t4.h) == pytest.approx(((40 + 104) / 2 / W, 56 / H, 64 / W, 72 / H), rel=1e-6)
    assert decoded[2].coasting and decoded[2].flags == 9
    assert math.isnan(received[-1].data[2 + 3 * 7])        # unused slot after the last track


def test_track_list_empty_frame_sends_one_message(rep):
    (m,) = rep.track_list([], (W, H), frame=3)
    assert m.data[0] == 0 and all(math.isnan(v) for v in m.data[2:])
    assert decode_track_list([m]) == {3: []}


def test_schedule_defaults_on_the_run_clock():
    s = MessageSchedule(ReportRates().intervals())
    counts = {}
    t = 0.0
    while t < 10.0 - 1e-9:                       # 10 s at a 100 Hz tick
        for mid in s.due(t):
            counts[mid] = counts.get(mid, 0) + 1
        t = round(t + 0.01, 6)
    assert counts[0] == 10                       # HEARTBEAT 1 Hz
    assert counts[275] == 100                    # 10 Hz
    assert counts[276] == 50 and counts[TRACK_LIST_MSG_ID] == 20     # 2 Hz: the radio budget


def test_schedule_set_interval_semantics_and_request():
    s = MessageSchedule()
    assert s.due(0.0) == [0, 275, 276, 350]
    assert s.set_interval(275, 50_000) and s.interval(275) == pytest.approx(0.05)
    assert s.set_interval(276, -1) and s.interval(276) is None
    assert s.set_interval(276, 0) and s.interval(276) == pytest.approx(0.2)
    assert not s.set_interval(259, 1000)          # not streamed
    assert not s.set_interval(275, -5) and not s.set_interval(275, float("nan"))
    s.set_interval(276, -1)
    ids = s.due(0.0)
    assert 276 not in ids and 275 in ids
    s.request(259)
    assert s.due(0.01) == [259]                   # one-shot, nothing else due yet
    assert s.due(0.02) == []


def test_schedule_is_deterministic_and_does_not_burst_after_a_pause():
    def run():
        s = MessageSchedule()
        return [tuple(s.due(t)) for t in (0.0, 0.05, 0.1, 0.15, 0.2, 5.0, 5.01, 5.1)]
    a, b = run(), run()
    assert a == b
    assert a[5] == (0, 275, 276, 350) and a[6] == ()   # one of each after the pause, not 49


def test_messages_for_builds_what_is_due(rep):
    report = TargetReport(2, (0, 0, 64, 64), (W, H), "tracking")
    msgs = rep.messages_for([0, 259, 275, 276, 350, 9999], report, [TrackEntry(2, (0, 0, 64, 64), 0.9)], frame=1)
    assert [m.get_msgId() for m in msgs] == [0, 259, 275, 276, 350]


def test_mavlogdump_decodes_a_tlog_of_outgoing_messages(rep, tmp_path):
    path = tmp_path / "companion.tlog"
    report = TargetReport(3, (100, 50, 300, 250), (W, H), "coasting", GeoFix(47.1, 8.5, 500.0))
    msgs = [rep.heartbeat(), rep.camera_information(), rep.image_status(report), rep.geo_status(report)]
    msgs += rep.track_list([TrackEntry(3, (100, 50, 300, 250), 0.8, "coasting", True)], (W, H), frame=9, time_usec=5)
    path.touch()                                              # pymavlink opens a log for writing only if it exists
    out = mavutil.mavlink_connection(str(path), write=True)    # pymavlink's tlog writer (mavlogfile)
    for k, m in enumerate(msgs):
        out.write(struct.pack(">Q", 1_700_000_000_000_000 + 1000 * k) + pack(m, rep.mav))
    out.close()
    proc = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--format", "json", str(path)],
        capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"},   # no MAVLINK20: the tool sets it
    )
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    types = [r["meta"]["type"] for r in rows]
    assert types == ["HEARTBEAT", "CAMERA_INFORMATION", "CAMERA_TRACKING_IMAGE_STATUS", "CAMERA_TRACKING_GEO_STATUS", "DEBUG_FLOAT_ARRAY"]
    img = rows[2]["data"]
    assert img["tracking_status"] == 9 and img["tracking_mode"] == 2
    assert img["rec_top_x"] == pytest.approx(100 / W)
    trk = rows[4]["data"]
    assert trk["name"] == TRACK_LIST_NAME and trk["array_id"] == 9
    assert trk["data"][:3] == [1.0, 0.0, 3.0] and trk["data"][8] == 9 + FLAG_SELECTED
    # and pymavlink's own reader sees the same
    back = mavutil.mavlink_connection(str(path))
    got = []
    while (m := back.recv_msg()) is not None:
        got.append(m)
    assert decode_track_list(got)[9][0].track_id == 3


def test_track_list_fits_a_57k6_radio_by_default():
    """40 tracks: the default list is one DEBUG_FLOAT_ARRAY (≤ 8 tracks, the selection kept even
    with the lowest score) at 2 Hz — under 10 % of a 57.6 kbit/s radio (8N1: 5760 B/s), where
    every track at 5 Hz took more than the whole radio."""
    from mav.camera_protocol import ReportRates

    rates = ReportRates()
    rep = CameraReporter(max_tracks=rates.track_list_max_tracks)
    tracks = [TrackEntry(k + 1, (10.0 * k, 10.0, 10.0 * k + 20, 40.0), score=0.9 - 0.01 * k, selected=(k == 39))
              for k in range(40)]
    msgs = rep.track_list(tracks, (W, H), frame=7)
    wire_bytes = sum(len(m.pack(rep.mav)) for m in msgs)
    assert len(msgs) == 1 and wire_bytes == 264
    per_s = wire_bytes * rates.track_list_hz
    assert per_s <= 0.10 * 57600 / 10, per_s
    everything = sum(len(m.pack(rep.mav)) for m in CameraReporter().track_list(tracks, (W, H), frame=7)) * 5.0
    assert everything > 57600 / 10                                   # the old default: beyond the radio
    decoded = decode_track_list([wire(m, rep.mav) for m in msgs])[7]
    assert [t.track_id for t in decoded][:1] == [40] and decoded[0].selected       # the selection first
    assert [t.track_id for t in decoded][1:] == list(range(1, 8))                   # then by score
