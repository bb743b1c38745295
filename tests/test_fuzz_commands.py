"""Random COMMAND_LONG / COMMAND_INT through the app's own command path (extends
tests/test_mav_commands_property.py, which fuzzes the handler alone): the Companion's resolver,
selection and summary, with NaN / ±inf / out-of-range params, wrong targets and senders that are
not allowed. Properties: never an exception; a selection is only ever made by a trusted sender
addressing us (1/100 or broadcast) — a ground station (255/any) or the own autopilot (1/1), which
forwards a ground station's tracking commands (mav/commands.py, after ArduPilot's
AP_Camera_Tracking::set_tracking); nothing but a read-only request (READ_ONLY_COMMANDS) is accepted
from anyone else; at most one ACK per command; ACK results in the allowed set."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.app import AppConfig, Companion
from dmtrack.geometry.camera import CameraModel
from dmtrack.types import Detections
from mav._pymavlink import mavlink
from mav.commands import ACK_RESULTS, READ_ONLY_COMMANDS

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                   st.sampled_from([0.0, 0.5, 1.0, 1.0001, -0.0001, 1.0, 2.0, 3.0, 1e30, float("nan"), float("-inf")]))
SELECTING = (2004, 2005, 31010)


class Src:
    fps = 30.0


class Det:
    pixels = "image"
    errors = 0

    def detect(self, frame, camera_motion=None):
        return Detections.from_array(np.array([[150, 80, 170, 100, 0.9, 0], [10, 10, 30, 30, 0.8, 0]], float))


class Frame:
    def __init__(self, i):
        self.index, self.time, self.width, self.height, self.image, self.gray = i, 100.0 + i / 30, 320, 180, None, None


@st.composite
def command(draw):
    cmd = draw(st.sampled_from([2004, 2005, 2010, 31010, 512, 511, 400, 0, 65535]))
    tgt = draw(st.sampled_from([(1, 100), (0, 0), (1, 0), (0, 100), (1, 101), (2, 100), (1, 1)]))
    src = draw(st.sampled_from([(255, 190), (255, 1), (254, 190), (1, 1), (66, 66), (1, 100)]))
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    p = [draw(floats) for _ in range(7)]
    if draw(st.booleans()):
        msg = enc.command_long_encode(*tgt, cmd, 0, *p)
    else:
        msg = enc.command_int_encode(*tgt, 0, cmd, 0, 0, *p[:4], draw(st.integers(-2**31, 2**31 - 1)),
                                     draw(st.integers(-2**31, 2**31 - 1)), p[6])
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(enc)))


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(msgs=st.lists(command(), min_size=1, max_size=8))
def test_random_commands_through_the_app(msgs):
    cam = CameraModel(fx=250.0, fy=250.0, cx=160.0, cy=90.0, width=320, height=180)
    app = Companion(AppConfig(out=None, cmc="none", annotate=False), cam, Src(), Det())
    sent = []
    app._send = lambda m, now, as_ids=None: sent.append(m)
    app.tracker.update(Det().detect(None))
    for i in range(1, 4):
        app.process(Frame(i), now=100.0 + i / 30)
    for k, msg in enumerate(msgs):
        before = len(sent)
        selected_before = app.target.selected_id
        app._on_message(msg, 101.0 + k * 0.01)
        acks = [m for m in sent[before:] if m.get_type() == "COMMAND_ACK"]
        assert len(acks) <= 1 and all(a.result in ACK_RESULTS for a in acks)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        tgt = (msg.target_system, msg.target_component)
        ours = tgt[0] in (0, 1) and tgt[1] in (0, 100) and src != (1, 100)
        trusted = src[0] == 255 or src == (1, 1)   # a ground station, or the own autopilot
        if not (trusted and ours):
            assert app.target.selected_id == selected_before            # nobody else selects or releases
        if not ours or not (trusted or msg.command in READ_ONLY_COMMANDS):
            assert all(a.result != 0 for a in acks)
        if acks and acks[0].result == 0 and msg.command in SELECTING:
            assert app.target.selected_id is not None
    app.process(Frame(5), now=102.0)
    s = app.summary()["commands"]
    assert s["received"] == len(msgs)
