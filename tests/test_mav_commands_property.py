"""mav.commands under random COMMAND_LONG / COMMAND_INT (hypothesis): never an exception, ACK
results from the allowed set, one ACK at most per command, other targets never answered."""
from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mav._pymavlink import mavlink
from mav.commands import ACK_RESULTS, SUPPORTED_COMMANDS, CommandConfig, CommandHandler, Reason, Resolution

OWN = (1, 100)

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.0, 0.5, 1.0, -1.0, 259.0, 275.0, 276.0, 350.0, 100.0, 1e30, -1e30, float("nan"), float("inf")]),
)
int32 = st.integers(-(2**31), 2**31 - 1)
commands = st.one_of(st.sampled_from(sorted(SUPPORTED_COMMANDS)), st.integers(0, 65535))
targets = st.tuples(st.sampled_from([0, 1, 2, 255]), st.sampled_from([0, 1, 100, 101, 191]))
senders = st.tuples(st.sampled_from([1, 2, 254, 255]), st.sampled_from([1, 100, 190, 191]))


def decode(msg, src):
    gcs = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(gcs)))


@st.composite
def command_messages(draw):
    kind = draw(st.sampled_from(["long", "int"]))
    cmd = draw(commands)
    tgt = draw(targets)
    src = draw(senders)
    p = [draw(floats) for _ in range(4)]
    enc = mavlink.MAVLink(None)
    if kind == "long":
        msg = enc.command_long_encode(tgt[0], tgt[1], cmd, draw(st.integers(0, 255)), *p, *[draw(floats) for _ in range(3)])
    else:
        msg = enc.command_int_encode(tgt[0], tgt[1], draw(st.integers(0, 21)), cmd, 0, 0, *p, draw(int32), draw(int32), draw(floats))
    return decode(msg, src)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msgs=st.lists(command_messages(), min_size=1, max_size=6), resolution=st.sampled_from(list(Resolution) + [None]),
       dt=st.sampled_from([0.0, 0.001, 0.5]))
def test_random_commands_never_raise_and_ack_within_the_allowed_set(msgs, resolution, dt):
    h = CommandHandler(CommandConfig(), resolver=None if resolution is None else (lambda ev: resolution))
    now = 0.0
    for msg in msgs:
        out = h.handle(msg, now)
        now += dt
        tgt = (msg.target_system, msg.target_component)
        other = tgt[0] not in (0, OWN[0]) or tgt[1] not in (0, OWN[1])
        if other or (msg.get_srcSystem(), msg.get_srcComponent()) == OWN:
            assert out == []
            continue
        assert len(out) <= (2 if msg.command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL else 1)
        if len(out) == 2:                                     # GET_MESSAGE_INTERVAL: ACCEPTED, then the answer
            assert out[0].result == mavlink.MAV_RESULT_ACCEPTED and out[1].get_type() == "MESSAGE_INTERVAL"
            out[1].pack(h.mav)
            out = out[:1]
        for a in out:
            assert a.get_type() == "COMMAND_ACK" and a.command == msg.command
            assert a.result in ACK_RESULTS
            assert a.result_param2 in {int(r) for r in Reason}
            assert (a.target_system, a.target_component) == (msg.get_srcSystem(), msg.get_srcComponent())
            a.pack(h.mav)                                     # encodable on the wire
        if out and msg.command not in SUPPORTED_COMMANDS:
            assert out[0].result in (mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_DENIED,
                                     mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        if out and out[0].result == mavlink.MAV_RESULT_ACCEPTED and msg.command in (2004, 2005):
            n = 3 if msg.command == 2004 else 4
            assert all(math.isfinite(v) and 0 <= v <= 1 for v in (msg.param1, msg.param2, msg.param3, msg.param4)[:n])
    for ev in h.events():                                     # deferred selections: still resolvable
        assert all(math.isfinite(v) for v in (getattr(ev, "x", 0.0), getattr(ev, "y", 0.0)) if not math.isnan(v))
    h.tick(now + 10.0)
    s = h.summary()
    assert s["received"] == len(msgs)
    assert s["accepted"] + s["denied"] + s["failed"] + s["unsupported"] + s["rate_limited"] + s["dropped"] \
        + s["ignored_other_target"] + s["ignored_broadcast"] == len(msgs)
