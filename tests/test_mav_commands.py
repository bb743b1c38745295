"""mav.commands: COMMAND_ACK results for each rule (hand-enumerated), selection events and their
resolution, the rate limiter, and the handler behind a real UDP link on 127.0.0.1."""
from __future__ import annotations

import math
import time

import pytest

from mav._pymavlink import mavlink, mavutil
from mav.commands import (
    CommandConfig, CommandHandler, Reason, RequestMessage, Resolution, Select, SetInterval, Stop, TokenBucket,
)
from mav.connection import MavLink
from net_helpers import free_port  # noqa: E402

NAN, INF = float("nan"), float("inf")
ACC, TMP, DEN, UNS, FAIL = 0, 1, 2, 3, 4      # MAV_RESULT values (common.xml)
assert (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_DENIED,
        mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED) == (ACC, TMP, DEN, UNS, FAIL)
POINT, RECT, STOP, USER1, REQ, INTERVAL = 2004, 2005, 2010, 31010, 512, 511


def cmd_long(command, *params, target=(1, 100), src=(255, 190), signed_by=None):
    """A COMMAND_LONG as a receiver decodes it (packed by a GCS encoder, parsed from bytes)."""
    p = list(params) + [0.0] * (7 - len(params))
    gcs = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    msg = gcs.command_long_encode(target[0], target[1], command, 0, *p)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(gcs)))


def cmd_int(command, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, target=(1, 100), src=(255, 190)):
    gcs = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    msg = gcs.command_int_encode(target[0], target[1], 0, command, 0, 0, p1, p2, p3, p4, x, y, z)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(gcs)))


def resolve_all(res, reason=None):
    return lambda ev: res if reason is None else (res, reason)


def ack_of(out):
    assert len(out) == 1, out
    a = out[0]
    assert a.get_type() == "COMMAND_ACK" and a.get_msgId() == 77
    return a


# ---- hand-enumerated ACK table ---------------------------------------------------------------------
# (case, message, expected result or None = no ACK, expected reason)
CASES = [
    ("point ok", lambda: cmd_long(POINT, 0.5, 0.5, 0.05), ACC, Reason.NONE),
    ("point edges ok", lambda: cmd_long(POINT, 0.0, 1.0, 1.0), ACC, Reason.NONE),
    ("point x > 1", lambda: cmd_long(POINT, 1.01, 0.5, 0.05), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("point y < 0", lambda: cmd_long(POINT, 0.5, -0.1, 0.05), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("point radius > 1", lambda: cmd_long(POINT, 0.5, 0.5, 2.0), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("point x NaN", lambda: cmd_long(POINT, NAN, 0.5, 0.05), DEN, Reason.PARAM_NOT_FINITE),
    ("point y inf", lambda: cmd_long(POINT, 0.5, INF, 0.05), DEN, Reason.PARAM_NOT_FINITE),
    ("point radius -inf", lambda: cmd_long(POINT, 0.5, 0.5, -INF), DEN, Reason.PARAM_NOT_FINITE),
    ("point camera id = ours", lambda: cmd_long(POINT, 0.5, 0.5, 0.1, 100), ACC, Reason.NONE),
    ("point camera id NaN = all", lambda: cmd_long(POINT, 0.5, 0.5, 0.1, NAN), ACC, Reason.NONE),
    ("point other camera, direct", lambda: cmd_long(POINT, 0.5, 0.5, 0.1, 101), DEN, Reason.OTHER_CAMERA),
    ("point other camera, broadcast", lambda: cmd_long(POINT, 0.5, 0.5, 0.1, 101, target=(1, 0)), None, None),
    ("rect ok", lambda: cmd_long(RECT, 0.1, 0.2, 0.3, 0.4), ACC, Reason.NONE),
    ("rect corners swapped ok", lambda: cmd_long(RECT, 0.3, 0.4, 0.1, 0.2), ACC, Reason.NONE),
    ("rect no area", lambda: cmd_long(RECT, 0.3, 0.2, 0.3, 0.4), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("rect out of range", lambda: cmd_long(RECT, 0.1, 0.2, 1.5, 0.4), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("rect NaN", lambda: cmd_long(RECT, 0.1, NAN, 0.3, 0.4), DEN, Reason.PARAM_NOT_FINITE),
    ("stop", lambda: cmd_long(STOP), ACC, Reason.NONE),
    ("stop other camera direct", lambda: cmd_long(STOP, 42), DEN, Reason.OTHER_CAMERA),
    ("select id", lambda: cmd_long(USER1, 7), ACC, Reason.NONE),
    ("select id 0", lambda: cmd_long(USER1, 0), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("select id fractional", lambda: cmd_long(USER1, 2.5), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("select id negative", lambda: cmd_long(USER1, -3), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("select id NaN", lambda: cmd_long(USER1, NAN), DEN, Reason.PARAM_NOT_FINITE),
    ("select id too big", lambda: cmd_long(USER1, 2.0**25), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("request 259", lambda: cmd_long(REQ, 259), ACC, Reason.NONE),
    ("request 275", lambda: cmd_long(REQ, 275), ACC, Reason.NONE),
    ("request 276", lambda: cmd_long(REQ, 276), ACC, Reason.NONE),
    ("request ATTITUDE", lambda: cmd_long(REQ, 30), DEN, Reason.MESSAGE_NOT_SUPPORTED),
    ("request NaN", lambda: cmd_long(REQ, NAN), DEN, Reason.PARAM_NOT_FINITE),
    ("interval 275 20 Hz", lambda: cmd_long(INTERVAL, 275, 50_000), ACC, Reason.NONE),
    ("interval 276 default", lambda: cmd_long(INTERVAL, 276, 0), ACC, Reason.NONE),
    ("interval 350 disable", lambda: cmd_long(INTERVAL, 350, -1), ACC, Reason.NONE),
    ("interval < -1", lambda: cmd_long(INTERVAL, 275, -2), DEN, Reason.PARAM_OUT_OF_RANGE),
    ("interval inf", lambda: cmd_long(INTERVAL, 275, INF), DEN, Reason.PARAM_NOT_FINITE),
    ("interval heartbeat", lambda: cmd_long(INTERVAL, 0, 100_000), DEN, Reason.MESSAGE_NOT_SUPPORTED),
    ("interval not ours", lambda: cmd_long(INTERVAL, 33, 100_000), DEN, Reason.MESSAGE_NOT_SUPPORTED),
    ("unknown command", lambda: cmd_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), UNS, Reason.NONE),
    ("unknown command broadcast", lambda: cmd_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(0, 0)), None, None),
    ("other system", lambda: cmd_long(POINT, 0.5, 0.5, 0.05, target=(2, 100)), None, None),
    ("other component", lambda: cmd_long(POINT, 0.5, 0.5, 0.05, target=(1, 1)), None, None),
    ("broadcast system", lambda: cmd_long(POINT, 0.5, 0.5, 0.05, target=(0, 100)), ACC, Reason.NONE),
    ("broadcast component", lambda: cmd_long(STOP, target=(1, 0)), ACC, Reason.NONE),
    ("broadcast all", lambda: cmd_long(REQ, 259, target=(0, 0)), ACC, Reason.NONE),
    ("sender not allowed", lambda: cmd_long(POINT, 0.5, 0.5, 0.05, src=(254, 190)), DEN, Reason.SENDER_NOT_ALLOWED),
    ("sender not allowed, unknown cmd", lambda: cmd_long(99, src=(254, 190)), UNS, Reason.NONE),
    ("sender not allowed, stop", lambda: cmd_long(STOP, src=(254, 190)), DEN, Reason.SENDER_NOT_ALLOWED),
    ("sender not allowed, interval", lambda: cmd_long(INTERVAL, 275, 50_000, src=(254, 190)), DEN, Reason.SENDER_NOT_ALLOWED),
    ("anyone may request 259", lambda: cmd_long(REQ, 259, src=(254, 190)), ACC, Reason.NONE),
    ("anyone: legacy REQUEST_CAMERA_INFORMATION", lambda: cmd_long(521, 1, src=(254, 190)), ACC, Reason.NONE),
    ("MAVSDK 245 may select", lambda: cmd_long(POINT, 0.5, 0.5, 0.05, src=(245, 190)), ACC, Reason.NONE),
    ("own autopilot 1/1 may forward a point", lambda: cmd_long(POINT, 0.5, 0.5, 0.0, src=(1, 1)), ACC, Reason.NONE),
    ("own autopilot 1/1 may stop", lambda: cmd_long(STOP, 0, src=(1, 1)), ACC, Reason.NONE),
    ("another component of our system may not", lambda: cmd_long(STOP, src=(1, 154)), DEN, Reason.SENDER_NOT_ALLOWED),
    ("request track list", lambda: cmd_long(REQ, 350), ACC, Reason.NONE),
    ("broadcast request of a message we do not serve", lambda: cmd_long(REQ, 30, target=(0, 0)), None, None),
    ("broadcast request of another camera's message", lambda: cmd_long(REQ, 269, target=(1, 0)), None, None),
    ("broadcast interval of a message we do not send", lambda: cmd_long(INTERVAL, 33, 100_000, target=(0, 0)), None, None),
    ("broadcast GET interval of a message we do not send", lambda: cmd_long(510, 33, target=(0, 0)), None, None),
    ("sender not allowed, broadcast unknown", lambda: cmd_long(99, src=(254, 190), target=(0, 0)), None, None),
    ("our own echo", lambda: cmd_long(STOP, src=(1, 100)), None, None),
    ("COMMAND_INT point", lambda: cmd_int(POINT, 0.25, 0.75, 0.1), ACC, Reason.NONE),
    ("COMMAND_INT rect NaN", lambda: cmd_int(RECT, 0.1, 0.1, NAN, 0.2), DEN, Reason.PARAM_NOT_FINITE),
    ("COMMAND_INT rect other camera (x)", lambda: cmd_int(RECT, 0.1, 0.1, 0.3, 0.2, x=7), DEN, Reason.OTHER_CAMERA),
    ("COMMAND_INT unknown", lambda: cmd_int(mavlink.MAV_CMD_DO_SET_MODE, 1), UNS, Reason.NONE),
    ("COMMAND_INT other target", lambda: cmd_int(STOP, target=(3, 100)), None, None),
]


@pytest.mark.parametrize("name, make, result, reason", CASES, ids=[c[0] for c in CASES])
def test_ack_table(name, make, result, reason):
    h = CommandHandler(CommandConfig(), resolver=resolve_all(Resolution.SELECTED))
    msg = make()
    out = h.handle(msg, now=1.0)
    if result is None:
        assert out == []
        return
    a = ack_of(out)
    assert a.command == msg.command and a.result == result and a.result_param2 == int(reason)
    assert (a.target_system, a.target_component) == (msg.get_srcSystem(), msg.get_srcComponent())
    assert a.progress == 0


def test_counters_after_the_table():
    h = CommandHandler(CommandConfig(), resolver=resolve_all(Resolution.SELECTED))
    for k, (_, make, _, _) in enumerate(CASES):
        h.handle(make(), now=1.0 + 0.1 * k)                   # slower than the rate limit
    s = h.summary()
    n_ack = {r: sum(1 for c in CASES if c[2] == r) for r in (ACC, DEN, UNS)}
    assert s["received"] == len(CASES)
    assert s["accepted"] == n_ack[ACC] and s["denied"] == n_ack[DEN] and s["unsupported"] == n_ack[UNS]
    assert s["ignored_other_target"] == 4          # other system, other component, own echo, COMMAND_INT other target
    assert s["ignored_broadcast"] == 7             # unknown broadcast ×2, other camera broadcast, 4 requests not ours
    assert s["rate_limited"] == s["dropped"] == s["unsigned_dropped"] == 0


def test_non_command_messages_are_not_looked_at():
    h = CommandHandler()
    hb = mavlink.MAVLink(None, 255, 190).heartbeat_encode(6, 8, 0, 0, 4)
    assert h.handle(hb, 0.0) == [] and h.summary()["received"] == 0


def test_allowed_senders_configurable():
    cfg = CommandConfig(allowed_senders=((255, 190), (42, None)))
    h = CommandHandler(cfg)
    assert ack_of(h.handle(cmd_long(STOP, src=(255, 190)), 0.0)).result == ACC
    assert ack_of(h.handle(cmd_long(STOP, src=(255, 1)), 0.0)).result == DEN
    assert ack_of(h.handle(cmd_long(STOP, src=(42, 7)), 0.0)).result == ACC
    anyone = CommandHandler(CommandConfig(allowed_senders=None))
    assert ack_of(anyone.handle(cmd_long(STOP, src=(9, 9)), 0.0)).result == ACC
    with pytest.raises(ValueError, match="allowed_senders"):
        CommandConfig(allowed_senders=((0, None),))


def test_own_ids_configurable():
    h = CommandHandler(CommandConfig(sysid=5, compid=191))
    assert h.handle(cmd_long(STOP, target=(1, 100)), 0.0) == []
    assert ack_of(h.handle(cmd_long(STOP, target=(5, 191)), 0.0)).result == ACC
    assert h.handle(cmd_long(POINT, 0.5, 0.5, 0.1, 191, target=(5, 191)), 0.0) == []   # deferred: camera id 191 is ours
    assert [type(e).__name__ for e in h.events()] == ["Stop", "Select"]


# ---- selections: events and the app's resolution ---------------------------------------------------
def test_deferred_selection_events_and_resolve():
    h = CommandHandler()
    assert h.handle(cmd_long(POINT, 0.5, 0.25, 0.05), 1.0) == []
    assert h.handle(cmd_long(RECT, 0.6, 0.6, 0.1, 0.2), 1.0) == []
    assert h.handle(cmd_int(USER1, 12), 1.0) == []
    assert h.pending == 3
    pt, rc, tid = h.events()
    assert isinstance(pt, Select) and pt.kind == "point" and (pt.x, pt.y) == (0.5, 0.25)
    assert pt.radius == pytest.approx(0.05) and pt.sender == (255, 190) and pt.command == POINT
    assert rc.kind == "rect" and (rc.x1, rc.y1, rc.x2, rc.y2) == pytest.approx((0.1, 0.2, 0.6, 0.6))
    assert math.isnan(rc.x) and tid.kind == "id" and tid.track_id == 12
    assert len({pt.token, rc.token, tid.token}) == 3
    assert h.events() == []                                    # drained
    a = ack_of(h.resolve(pt, Resolution.SELECTED))
    assert (a.command, a.result, a.result_param2) == (POINT, ACC, 0)
    a = ack_of(h.resolve(rc, Resolution.NOTHING_THERE))
    assert (a.command, a.result, a.result_param2) == (RECT, DEN, Reason.NOTHING_THERE)
    a = ack_of(h.resolve(tid, Resolution.FAILED))
    assert (a.command, a.result, a.result_param2) == (USER1, FAIL, Reason.NOT_READY)
    assert h.resolve(tid, Resolution.SELECTED) == []            # already answered
    s = h.summary()
    assert (s["accepted"], s["denied"], s["failed"]) == (1, 1, 1)


def test_unresolved_selection_times_out_failed():
    h = CommandHandler(CommandConfig(resolve_timeout_s=1.0))
    h.handle(cmd_long(USER1, 3), 10.0)
    (ev,) = h.events()
    assert h.tick(10.5) == []
    a = ack_of(h.tick(11.0))
    assert (a.command, a.result, a.result_param2) == (USER1, FAIL, Reason.RESOLVE_TIMEOUT)
    assert h.resolve(ev, Resolution.SELECTED) == [] and h.pending == 0


def test_resolver_answers_inside_handle():
    seen = []

    def resolver(ev):
        seen.append(ev)
        return Resolution.NOTHING_THERE if ev.kind == "rect" else Resolution.SELECTED

    h = CommandHandler(resolver=resolver)
    assert ack_of(h.handle(cmd_long(POINT, 0.1, 0.1, 0.0), 0.0)).result == ACC
    assert ack_of(h.handle(cmd_long(RECT, 0.1, 0.1, 0.2, 0.2), 0.0)).result == DEN
    assert [e.kind for e in seen] == ["point", "rect"] and h.events() == [] and h.pending == 0
    failing = CommandHandler(resolver=lambda ev: (Resolution.FAILED, Reason.NOT_READY))
    a = ack_of(failing.handle(cmd_long(USER1, 1), 0.0))
    assert (a.result, a.result_param2) == (FAIL, Reason.NOT_READY)


def test_resolver_exception_becomes_failed_ack():
    def broken(ev):
        raise RuntimeError("app bug")

    h = CommandHandler(resolver=broken)
    assert ack_of(h.handle(cmd_long(USER1, 1), 0.0)).result == FAIL


def test_stop_request_interval_events_and_schedule():
    h = CommandHandler()
    ack_of(h.handle(cmd_long(STOP), 0.0))
    ack_of(h.handle(cmd_long(REQ, 259), 0.0))
    ack_of(h.handle(cmd_long(INTERVAL, 275, 25_000), 0.0))
    ack_of(h.handle(cmd_long(INTERVAL, 276, -1), 0.0))
    ev = h.events()
    # 25 ms is below the 50 ms bound: clamped (CommandConfig.min_interval_s)
    assert ev == [Stop((255, 190)), RequestMessage(259, (255, 190), (0.0,) * 6), SetInterval(275, 50_000.0, (255, 190)),
                  SetInterval(276, -1.0, (255, 190))]
    assert h.schedule.interval(275) == pytest.approx(0.05) and h.schedule.interval(276) is None
    due = h.schedule.due(0.0)
    assert 259 in due and 275 in due and 276 not in due    # the requested CAMERA_INFORMATION goes out next


# ---- rate limiting -----------------------------------------------------------------------------------
def run_at(h, rate_hz, seconds, t0=0.0):
    results = []
    n = int(rate_hz * seconds)
    for k in range(n):
        out = h.handle(cmd_long(STOP), t0 + k / rate_hz)
        results.append(out[0].result if out else None)
    return results


def test_token_bucket_refills_on_the_run_clock():
    b = TokenBucket(rate=2.0, burst=2)
    assert [b.take(0.0) for _ in range(3)] == [True, True, False]
    assert b.take(0.4) is False and b.take(0.5) is True
    assert b.take(0.1) is False                      # clock went back: no refill


def test_fifty_per_second_is_all_accepted():
    h = CommandHandler()
    res = run_at(h, 50, 4.0)
    assert res.count(ACC) == 200 and h.summary()["rate_limited"] == 0


def test_beyond_the_limit_temporarily_rejected():
    h = CommandHandler()                                     # 50/s, burst 10
    res = run_at(h, 200, 2.0)                                # 400 commands in 2 s
    acc, tmp = res.count(ACC), res.count(TMP)
    assert acc == pytest.approx(10 + 50 * 2, abs=2) and acc + tmp == 400 and None not in res
    s = h.summary()
    assert s["rate_limited"] == tmp and s["dropped"] == 0 and s["received"] == 400
    a = h.handle(cmd_long(STOP), 2.0)[0]
    assert a.result_param2 in (0, Reason.RATE_LIMITED)


def test_beyond_ten_times_dropped_silently_and_counted():
    h = CommandHandler()                                     # drop beyond 500/s (burst 100)
    res = run_at(h, 2000, 1.0)                               # 2000 commands in 1 s
    dropped = res.count(None)
    assert dropped == pytest.approx(2000 - (100 + 500), abs=3)
    assert res.count(ACC) == pytest.approx(10 + 50, abs=2)
    s = h.summary()
    assert s["dropped"] == dropped and s["rate_limited"] == res.count(TMP)
    # once the flood stops, a normal command is accepted again
    assert ack_of(h.handle(cmd_long(STOP), 3.0)).result == ACC


def test_rate_limit_configurable():
    h = CommandHandler(CommandConfig(rate_limit_hz=5, rate_burst=1, drop_factor=2))
    res = run_at(h, 20, 1.0)
    assert res.count(ACC) == pytest.approx(6, abs=1) and res.count(None) > 0


# ---- a real link: GCS (udpout) -> companion (udpin) on 127.0.0.1 --------------------------------------


def pump(companion, handler, gcs, want, timeout=3.0, resolver_tracks=None):
    """Run the companion loop until ``want`` COMMAND_ACKs reached the GCS; return them."""
    acks = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and len(acks) < want:
        msg = companion.recv(0.01)
        if msg is not None:
            for out in handler.handle(msg, time.monotonic()):
                companion.send(out)
        while (m := gcs.recv_match(type="COMMAND_ACK", blocking=False)) is not None:
            acks.append(m)
    return acks


def test_handler_behind_a_udp_link():
    port = free_port()
    companion = MavLink(f"udpin:127.0.0.1:{port}", source_system=1, source_component=100)
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        tracks = {7}
        h = CommandHandler(resolver=lambda ev: Resolution.SELECTED if ev.kind != "id" or ev.track_id in tracks else Resolution.NOTHING_THERE)
        gcs.mav.command_long_send(1, 100, POINT, 0, 0.5, 0.5, 0.05, 0, 0, 0, 0)
        gcs.mav.command_long_send(1, 100, USER1, 0, 7, 0, 0, 0, 0, 0, 0)
        gcs.mav.command_long_send(1, 100, USER1, 0, 8, 0, 0, 0, 0, 0, 0)
        gcs.mav.command_int_send(1, 100, 0, RECT, 0, 0, 0.1, 0.1, NAN, 0.2, 0, 0, 0)
        gcs.mav.command_long_send(1, 1, POINT, 0, 0.5, 0.5, 0.05, 0, 0, 0, 0)        # the autopilot's: ignored
        gcs.mav.command_long_send(1, 100, 4242, 0, 0, 0, 0, 0, 0, 0, 0)
        acks = pump(companion, h, gcs, want=5)
        assert [(a.command, a.result) for a in acks] == [(POINT, ACC), (USER1, ACC), (USER1, DEN), (RECT, DEN), (4242, UNS)]
        for a in acks:
            assert (a.get_srcSystem(), a.get_srcComponent()) == (1, 100)
            assert (a.target_system, a.target_component) == (255, 190)
        assert acks[2].result_param2 == Reason.NOTHING_THERE and acks[3].result_param2 == Reason.PARAM_NOT_FINITE
        time.sleep(0.05)
        assert pump(companion, h, gcs, want=1, timeout=0.2) == []                  # nothing for the ignored one
        assert h.summary()["ignored_other_target"] == 1
    finally:
        gcs.close()
        companion.close()
