"""The camera's conversation with the autopilot, replayed as the autopilot's source behaves.

Every message an autopilot sends here is built the way the quoted source builds it (same
command, same params, same source ids), packed and parsed as on the wire.
"""
from __future__ import annotations

import pytest

from mav._pymavlink import mavlink
from mav.camera_protocol import BUILDERS, REQUESTABLE, CameraIdentity, CameraReporter
from mav.commands import CommandConfig, CommandHandler, Reason, RequestMessage, Resolution, Stop

CAMERA = (1, mavlink.MAV_COMP_ID_CAMERA)
AUTOPILOT = (1, mavlink.MAV_COMP_ID_AUTOPILOT1)


def wire(msg, src):
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(enc)))


def ardupilot_command_long(command, p=(0, 0, 0, 0, 0, 0, 0), target=CAMERA):
    """A mavlink_command_long_t as ArduPilot fills it: {param1..7, command, target_system,
    target_component, confirmation 0}, sent by the autopilot's link (source 1/1)."""
    enc = mavlink.MAVLink(None)
    return wire(enc.command_long_encode(target[0], target[1], command, 0, *p), AUTOPILOT)


def heartbeat(src, mav_type=mavlink.MAV_TYPE_QUADROTOR, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA):
    return wire(mavlink.MAVLink(None).heartbeat_encode(mav_type, autopilot, 0, 0, mavlink.MAV_STATE_ACTIVE), src)


def only_ack(out):
    assert len(out) == 1 and out[0].get_type() == "COMMAND_ACK", out
    return out[0]


def test_ardupilot_camera_backend_request_from_the_autopilot_is_answered():
    """ArduPilot libraries/AP_Camera/AP_Camera_MAVLinkCamV2.cpp, request_camera_information():
    ``mavlink_command_long_t pkt {MAVLINK_MSG_ID_CAMERA_INFORMATION, 0, 0, 0, 0, 0, 0,
    MAV_CMD_REQUEST_MESSAGE, _sysid, _compid, 0}`` sent on the autopilot's own link (1/1), once a
    second until CAMERA_INFORMATION arrives (find_camera). It must be ACCEPTED and the message sent
    by the camera's own component (handle_message drops CAMERA_INFORMATION from other ids)."""
    h = CommandHandler(CommandConfig(allowed_senders=()))          # no sender list at all: discovery still works
    msg = ardupilot_command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, (259, 0, 0, 0, 0, 0, 0))
    ack = only_ack(h.handle(msg, 0.0))
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == AUTOPILOT
    assert h.events() == [RequestMessage(259, AUTOPILOT, (0.0,) * 6)]
    due = h.schedule.due(0.0)
    assert mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION in due
    info = wire(CameraReporter(CameraIdentity()).messages_for([259])[0], CAMERA)
    assert (info.get_srcSystem(), info.get_srcComponent()) == CAMERA
    assert info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_POINT and info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE


def test_any_sender_may_ask_what_the_camera_serves_but_not_steer_it():
    """MAVSDK's ground-station default is 245/190: discovery must not depend on the sender list."""
    h = CommandHandler(CommandConfig(allowed_senders=((255, None),)), resolver=lambda ev: Resolution.SELECTED)
    gcs = mavlink.MAVLink(None)
    req = wire(gcs.command_long_encode(1, 100, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 259, 0, 0, 0, 0, 0, 0), (245, 190))
    assert only_ack(h.handle(req, 0.0)).result == mavlink.MAV_RESULT_ACCEPTED
    point = wire(gcs.command_long_encode(1, 100, mavlink.MAV_CMD_CAMERA_TRACK_POINT, 0, 0.5, 0.5, 0, 0, 0, 0, 0), (245, 190))
    ack = only_ack(h.handle(point, 0.1))
    assert (ack.result, ack.result_param2) == (mavlink.MAV_RESULT_DENIED, Reason.SENDER_NOT_ALLOWED)


@pytest.mark.parametrize("command, params, kind", [
    (mavlink.MAV_CMD_CAMERA_TRACK_POINT, (0.4, 0.6, 0, 0, 0, 0, 0), "point"),
    (mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE, (0.1, 0.2, 0.3, 0.4, 0, 0, 0), "rect"),
    (mavlink.MAV_CMD_CAMERA_STOP_TRACKING, (0, 0, 0, 0, 0, 0, 0), "stop"),
])
def test_ardupilot_forwarded_tracking_from_the_autopilot_is_obeyed(command, params, kind):
    """ArduPilot libraries/AP_Camera/AP_Camera_Tracking.cpp, AP_Camera_Tracking::set_tracking():
    ``pkt = {0, 0, 0, 0, 0, 0, 0, 0, tracking_device_sysid, tracking_device_compid, 0}``, then
    TRK_POINT: param1/2 = top_left (radius param3 stays 0), TRK_RECTANGLE: param1..4 = the corners,
    TRK_NONE: MAV_CMD_CAMERA_STOP_TRACKING; sent with ``_link->send_message`` (the autopilot, 1/1),
    even with no ground-station sender allowed."""
    h = CommandHandler(CommandConfig(allowed_senders=()), resolver=lambda ev: Resolution.SELECTED)
    ack = only_ack(h.handle(ardupilot_command_long(command, params), 0.0))
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == AUTOPILOT
    if kind == "stop":
        assert h.events() == [Stop(AUTOPILOT)]
    # another autopilot (another system's 1/1) is not ours to obey
    other = CommandHandler(CommandConfig(allowed_senders=()), resolver=lambda ev: Resolution.SELECTED)
    enc = mavlink.MAVLink(None)
    foreign = wire(enc.command_long_encode(1, 100, command, 0, *params), (2, 1))
    assert only_ack(other.handle(foreign, 0.0)).result == mavlink.MAV_RESULT_DENIED


def test_camera_information_pushed_when_the_autopilot_is_first_heard_and_after_a_reboot():
    """ArduPilot answers a forwarded track command UNSUPPORTED until it holds the camera's
    CAMERA_INFORMATION; MAVProxy modules/mavproxy_camtrack/onboard_controller.py,
    CameraTrackController._mavlink_task, calls _send_camera_information() unasked before anything
    else ("AP_Camera must receive camera information ... before it will accept tracking requests")."""
    h = CommandHandler(CommandConfig(autopilot_lost_s=5.0))
    assert h.schedule.due(0.0).count(259) == 0
    h.handle(heartbeat((255, 190), mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID), 0.5)   # a GCS: nothing
    assert 259 not in h.schedule.due(0.5)
    h.handle(heartbeat(AUTOPILOT), 1.0)
    assert 259 in h.schedule.due(1.0)
    for t in (2.0, 3.0, 4.0):                       # heartbeats at 1 Hz: no repeat
        h.handle(heartbeat(AUTOPILOT), t)
        assert 259 not in h.schedule.due(t)
    h.handle(heartbeat(AUTOPILOT), 12.0)            # 8 s of silence: rebooted, push again
    assert 259 in h.schedule.due(12.0)
    assert h.summary()["camera_information_pushed"] == 2 and h.summary()["received"] == 0


def test_broadcast_requests_for_other_components_are_ignored_not_denied():
    """A GCS discovering components broadcasts REQUEST_MESSAGE for messages other components
    serve (e.g. AUTOPILOT_VERSION 148, VIDEO_STREAM_INFORMATION of another camera): no answer."""
    h = CommandHandler()
    gcs = mavlink.MAVLink(None)
    for mid in (148, 30, 33):
        msg = wire(gcs.command_long_encode(0, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mid, 0, 0, 0, 0, 0, 0), (255, 190))
        assert h.handle(msg, 0.0) == []
    msg = wire(gcs.command_long_encode(0, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 259, 0, 0, 0, 0, 0, 0), (255, 190))
    assert only_ack(h.handle(msg, 0.0)).result == mavlink.MAV_RESULT_ACCEPTED
    assert h.summary()["ignored_broadcast"] == 3 and h.summary()["denied"] == 0


def test_get_message_interval_answers_message_interval_from_the_camera():
    h = CommandHandler()
    gcs = mavlink.MAVLink(None)

    def get(mid):
        out = h.handle(wire(gcs.command_long_encode(1, 100, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mid, 0, 0, 0, 0, 0, 0),
                            (254, 1)), 0.0)                 # anyone may ask
        assert [m.get_type() for m in out] == ["COMMAND_ACK", "MESSAGE_INTERVAL"]
        assert out[0].result == mavlink.MAV_RESULT_ACCEPTED
        back = wire(out[1], CAMERA)
        assert back.message_id == mid
        return back.interval_us

    assert get(275) == 100_000                            # ReportRates default 10 Hz
    h.schedule.set_interval(350, -1)
    assert get(350) == -1                                  # off
    assert get(259) == 0                                   # requestable, not streamed: "not available"


def test_qgc_interval_after_track_and_stop_obeyed_within_bounds():
    """QGroundControl src/Camera/VehicleCameraControl.cc: startTracking() is followed by
    _requestTrackingStatus(), which sends MAV_CMD_SET_MESSAGE_INTERVAL(CAMERA_TRACKING_IMAGE_STATUS,
    interval µs) to the camera (500000, and −1 after STOP_TRACKING, as issue 15 observed).
    Intervals are clamped to 50 ms – 60 s; 0 restores the default."""
    h = CommandHandler()
    gcs = mavlink.MAVLink(None)

    def set_iv(mid, us):
        msg = wire(gcs.command_long_encode(1, 100, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, us, 0, 0, 0, 0, 0), (255, 190))
        return only_ack(h.handle(msg, 0.0)).result

    assert set_iv(275, 500_000) == 0 and h.schedule.interval(275) == pytest.approx(0.5)
    assert set_iv(275, -1) == 0 and h.schedule.interval(275) is None
    assert set_iv(275, 1_000) == 0 and h.schedule.interval(275) == pytest.approx(0.05)
    assert set_iv(276, 3_600e6) == 0 and h.schedule.interval(276) == pytest.approx(60.0)
    assert set_iv(276, 0) == 0 and h.schedule.interval(276) == pytest.approx(0.2)
    assert set_iv(276, -0.5) == mavlink.MAV_RESULT_DENIED


def test_requestable_is_the_builder_table():
    """One entry in camera_protocol.BUILDERS makes a message buildable and requestable (the video
    stream's two only while the app streams)."""
    from mav.camera_protocol import VIDEO_STREAM_MSG_IDS

    assert set(REQUESTABLE) == set(BUILDERS) - {0} - set(VIDEO_STREAM_MSG_IDS)
    assert 350 in REQUESTABLE and set(CommandConfig().requestable) == set(REQUESTABLE)


@pytest.mark.parametrize("name, mav_type", [("camera", mavlink.MAV_TYPE_CAMERA),
                                            ("onboard_controller", mavlink.MAV_TYPE_ONBOARD_CONTROLLER)])
def test_heartbeat_type_option(name, mav_type):
    """AP_Camera_MAVLinkCamV2::find_camera looks for MAV_TYPE_CAMERA; AP_Camera_Tracking::set_tracking
    for MAV_TYPE_ONBOARD_CONTROLLER (find_by_mavtype_and_compid)."""
    hb = wire(CameraReporter(CameraIdentity(heartbeat_type=name)).heartbeat(), CAMERA)
    assert hb.type == mav_type and hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    with pytest.raises(ValueError, match="heartbeat_type"):
        CameraIdentity(heartbeat_type="gimbal")
