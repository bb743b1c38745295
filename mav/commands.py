"""The companion's command handler: COMMAND_LONG / COMMAND_INT in, COMMAND_ACK and app events out.

Identity and permissions (who may do what)
------------------------------------------
Two routes reach the camera, and both work with the defaults:

* a ground station addresses the camera directly (QGroundControl, MAVProxy and Mission Planner
  use sysid 255; MAVSDK's default ground-station id is 245);
* the autopilot forwards: ArduPilot's camera backend (AP_Camera_MAVLinkCamV2::find_camera)
  finds the camera by its HEARTBEAT and sends REQUEST_MESSAGE(CAMERA_INFORMATION) from the
  autopilot itself, 1/1; AP_Camera_Tracking::set_tracking forwards a ground station's
  TRACK_POINT / TRACK_RECTANGLE / STOP_TRACKING, again from 1/1.

So commands fall in two classes:

* **read-only** — MAV_CMD_REQUEST_MESSAGE for a message the camera serves,
  MAV_CMD_REQUEST_CAMERA_INFORMATION (the older form), MAV_CMD_GET_MESSAGE_INTERVAL: answered for
  any sender (discovery must not depend on a sender list);
* **control** — tracking, STOP, select-by-id, MAV_CMD_SET_MESSAGE_INTERVAL: obeyed from the own
  system's autopilot (``CommandConfig.autopilot``, default 1/1) and from ``allowed_senders``
  (default sysid 255 and 245, any component); anyone else gets DENIED (SENDER_NOT_ALLOWED).

ArduPilot answers a forwarded track command UNSUPPORTED until its camera backend holds the
camera's CAMERA_INFORMATION (the capability flags); MAVProxy's camtrack onboard controller
(mavproxy_camtrack/onboard_controller.py, CameraTrackController._mavlink_task) therefore pushes
it unasked at start. ``handle`` does the same: the first HEARTBEAT from the autopilot (and the first
after ``autopilot_lost_s`` of silence: a reboot) queues one CAMERA_INFORMATION in the schedule.

Rules, in the order they are applied to each message (``handle(msg, now)``):

0. A HEARTBEAT from ``autopilot`` may queue CAMERA_INFORMATION (above); nothing else but
   COMMAND_LONG / COMMAND_INT is looked at. Every command counts in ``received``.
1. ``require_signed`` and the packet is not signed → dropped, ``unsigned_dropped``, no ACK.
   (With :class:`mav.signing.Signing` on the link, unsigned / wrongly signed / replayed packets
   never get this far: pymavlink turns them into BAD_DATA. This check is the fail-closed second
   line, e.g. for a link reopened before signing was re-applied.)
2. Addressed to another system or component (target not ours and not 0) → ignored, no ACK,
   ``ignored_other_target``. Our own packets echoed back are ignored the same way.
3. Broadcast (target_system 0 or target_component 0) of a command we do not handle, or of a
   request for a message we do not serve (REQUEST_MESSAGE / GET / SET_MESSAGE_INTERVAL of another
   component's message, a camera id that is not ours) → ignored, no ACK, ``ignored_broadcast``:
   it was meant for someone else.
4. Rate limit, a token bucket on the run's clock: beyond ``drop_factor × rate_limit_hz`` the
   command is dropped silently (``dropped``); beyond ``rate_limit_hz`` it is answered
   TEMPORARILY_REJECTED (``rate_limited``). Each trusted sender (the autopilot, an allowed
   sender) has its own buckets; every other sender shares one, so a flood from anyone in radio
   range never rate-limits the operator's commands (a STOP included).
5. Unknown command id → UNSUPPORTED.
6. A control command from a sender that is not trusted → DENIED (SENDER_NOT_ALLOWED).
7. Parameters NaN / ±inf / out of range → DENIED (reason PARAM_NOT_FINITE / PARAM_OUT_OF_RANGE).
8. The command is carried out:

   ===============================  ======================================  ==========================
   command                          params                                  ACK / event
   ===============================  ======================================  ==========================
   MAV_CMD_CAMERA_TRACK_POINT       1 x, 2 y, 3 radius (0..1), 4 camera id  deferred, Select('point')
   MAV_CMD_CAMERA_TRACK_RECTANGLE   1,2 top-left x,y; 3,4 bottom-right x,y  deferred, Select('rect')
                                    (0..1, corners sorted, area > 0), 5 cam
   MAV_CMD_CAMERA_STOP_TRACKING     1 camera id                             ACCEPTED, Stop
   MAV_CMD_USER_1 (31010)           1 track id (integer ≥ 1): this          deferred, Select('id')
                                    project's select-by-id
   MAV_CMD_REQUEST_MESSAGE          1 msg id (``requestable``: 259, 275,    ACCEPTED, RequestMessage;
                                    276, 350 …), 2.. passed on in the event queued in the schedule
   MAV_CMD_REQUEST_CAMERA_INFO.     1 (0/1)                                 as REQUEST_MESSAGE(259)
                                    (259 also queues VIDEO_STREAM_INFORMATION when 269 is requestable,
                                    i.e. with a stream: MAVSDK asks for it only every 20 s)
   MAV_CMD_GET_MESSAGE_INTERVAL     1 msg id                                ACCEPTED + MESSAGE_INTERVAL
   MAV_CMD_SET_MESSAGE_INTERVAL     1 msg id (275, 276, 350), 2 interval    ACCEPTED, SetInterval;
                                    µs (>0, 0 default, -1 disable)          applied to the schedule
   ===============================  ======================================  ==========================

   "camera id" (target camera): 0 or NaN = all cameras, else it must be our component id; a
   broadcast for another camera is ignored, a direct one DENIED (OTHER_CAMERA).

   SET_MESSAGE_INTERVAL: an interval > 0 is clamped to ``[min_interval_s, max_interval_s]``
   (50 ms – 60 s; logged) — QGroundControl (VehicleCameraControl) asks for 275 at 500000 µs after a
   track command and sends −1 after STOP. GET_MESSAGE_INTERVAL answers MESSAGE_INTERVAL with the
   interval in µs, −1 when the stream is off, 0 when the message is not streamed (the spec's
   "not available"), sent from the camera's ids like every other message.

Selections and the app (the event / ACK design)
-----------------------------------------------
The handler cannot know whether a point or rectangle hits a track; the app decides. Two ways:

* ``CommandHandler(config, resolver=fn)``: ``fn(select) -> Resolution`` (or ``(Resolution,
  Reason)``) is called inside ``handle``, which then returns the ACK at once. Best for an app
  that holds the current tracks when it reads the link.
* No resolver: ``handle`` returns no ACK for a selection; the event appears in ``events()``
  (drained each call); the app resolves it against the next frame and calls
  ``resolve(select, Resolution.SELECTED | NOTHING_THERE | FAILED, reason=None) -> [ACK]``. A
  selection still unresolved ``resolve_timeout_s`` later is answered FAILED (RESOLVE_TIMEOUT) by
  ``tick(now)`` — a GCS retries after ~1.5 s, so the default is 1 s.

Resolution → ACK: SELECTED → ACCEPTED; NOTHING_THERE → DENIED (reason NOTHING_THERE: no track at
the point / in the rectangle / with that id); FAILED → FAILED (default reason NOT_READY: e.g. no
frame yet, tracker not running). The reason goes in COMMAND_ACK.result_param2 (pymavlink 2.4.50's
COMMAND_ACK has no text field); values are :class:`Reason`.

Stop, RequestMessage and SetInterval are acknowledged at once and also reported in ``events()``
so that the app can release the selection / log the change.
"""
from __future__ import annotations

import enum
import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from itertools import count

from mav._pymavlink import mavlink
from mav.camera_protocol import REQUESTABLE, TRACK_LIST_MSG_ID, MessageSchedule

log = logging.getLogger(__name__)

__all__ = [
    "Reason", "Resolution", "Select", "Stop", "RequestMessage", "SetInterval", "Event",
    "CommandConfig", "TokenBucket", "CommandHandler", "SUPPORTED_COMMANDS", "READ_ONLY_COMMANDS",
    "GROUND_STATION_SENDERS", "ACK_RESULTS", "COUNTERS",
]

NAN = float("nan")

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
#: every result this handler can put in a COMMAND_ACK
ACK_RESULTS = frozenset({ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED})

#: counter names in ``CommandHandler.counters`` / ``summary()``
COUNTERS = (
    "received", "accepted", "denied", "failed", "unsupported", "rate_limited", "dropped",
    "ignored_other_target", "ignored_broadcast", "unsigned_dropped", "camera_information_pushed",
)


class Reason(enum.IntEnum):
    """COMMAND_ACK.result_param2 for DENIED / FAILED / TEMPORARILY_REJECTED (this project's values)."""

    NONE = 0
    PARAM_NOT_FINITE = 1        # a used parameter is NaN or ±inf
    PARAM_OUT_OF_RANGE = 2      # outside the command's documented range
    SENDER_NOT_ALLOWED = 3      # (sysid, compid) not in allowed_senders
    NOTHING_THERE = 4           # no track at the point / in the rectangle / with that id
    NOT_READY = 5               # the app could not resolve the selection (no frame, no tracker)
    RESOLVE_TIMEOUT = 6         # the app did not resolve the selection in time
    MESSAGE_NOT_SUPPORTED = 7   # REQUEST_MESSAGE / SET_MESSAGE_INTERVAL for a message we do not send
    RATE_LIMITED = 8            # beyond rate_limit_hz
    OTHER_CAMERA = 9            # the target camera id is not ours


class Resolution(enum.Enum):
    """The app's answer to a :class:`Select`."""

    SELECTED = "selected"
    NOTHING_THERE = "nothing_there"
    FAILED = "failed"


@dataclass(frozen=True)
class Select:
    """Operator selection. kind 'point' (x, y, radius), 'rect' (x1, y1, x2, y2) in 0..1 of the
    image (x right, y down; radius in image widths), or 'id' (track_id).
    ``command`` and ``sender`` (sysid, compid) say what to acknowledge; ``token`` is unique per event."""

    kind: str
    x: float = NAN
    y: float = NAN
    radius: float = NAN
    x1: float = NAN
    y1: float = NAN
    x2: float = NAN
    y2: float = NAN
    track_id: int | None = None
    command: int = 0
    sender: tuple[int, int] = (0, 0)
    token: int = 0


@dataclass(frozen=True)
class Stop:
    """MAV_CMD_CAMERA_STOP_TRACKING: release the selection."""

    sender: tuple[int, int] = (0, 0)


@dataclass(frozen=True)
class RequestMessage:
    """MAV_CMD_REQUEST_MESSAGE: one ``msg_id`` is wanted (already queued in the schedule);
    ``params`` are the command's param2..param7 (e.g. a stream id), for the message's builder."""

    msg_id: int
    sender: tuple[int, int] = (0, 0)
    params: tuple[float, ...] = ()


@dataclass(frozen=True)
class SetInterval:
    """MAV_CMD_SET_MESSAGE_INTERVAL: ``msg_id`` at ``interval_us`` (0 default, -1 off; applied)."""

    msg_id: int
    interval_us: float
    sender: tuple[int, int] = (0, 0)


Event = Select | Stop | RequestMessage | SetInterval

#: commands anyone may send (they change nothing); every other supported command is a control command
READ_ONLY_COMMANDS = frozenset({
    mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
})
#: command ids this handler answers
SUPPORTED_COMMANDS = READ_ONLY_COMMANDS | frozenset({
    mavlink.MAV_CMD_CAMERA_TRACK_POINT,
    mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE,
    mavlink.MAV_CMD_CAMERA_STOP_TRACKING,
    mavlink.MAV_CMD_USER_1,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
})

#: the common ground stations' system ids: QGroundControl, MAVProxy and Mission Planner 255, MAVSDK 245
GROUND_STATION_SENDERS: tuple[tuple[int, None], ...] = ((255, None), (245, None))


@dataclass(frozen=True)
class CommandConfig:
    """Command handler settings.

    sysid, compid        int    our ids; commands for other targets are ignored
    autopilot            tuple  (sysid, compid) of the own system's autopilot: trusted like an
                                allowed sender (ArduPilot forwards tracking from 1/1), and its first
                                HEARTBEAT pushes CAMERA_INFORMATION. None = no autopilot.
    allowed_senders      tuple  (sysid, compid | None) pairs allowed to send control commands;
                                None = any component of that system. ``None`` instead of a tuple
                                allows all. Default GROUND_STATION_SENDERS: 255 (QGroundControl,
                                MAVProxy, Mission Planner) and 245 (MAVSDK), any component.
                                Read-only requests are answered for anyone.
    rate_limit_hz        float  commands/s answered normally (token bucket); more → TEMPORARILY_REJECTED
    rate_burst           float  bucket depth (commands accepted back to back before limiting)
    drop_factor          float  beyond drop_factor × rate_limit_hz commands are dropped unanswered
    require_signed       bool   drop commands whose packet is not MAVLink 2 signed
    resolve_timeout_s    float  a deferred selection not resolved by then is answered FAILED
    requestable          tuple  message ids MAV_CMD_REQUEST_MESSAGE may ask for
    interval_settable    tuple  message ids MAV_CMD_SET_MESSAGE_INTERVAL may change (not HEARTBEAT:
                                the heartbeat protocol fixes it at 1 Hz)
    min_interval_s       float  SET_MESSAGE_INTERVAL intervals > 0 are clamped to
    max_interval_s       float  [min_interval_s, max_interval_s] (50 ms – 60 s)
    autopilot_lost_s     float  an autopilot silent this long is "first heard" again (reboot):
                                CAMERA_INFORMATION is pushed once more
    max_track_id         int    largest id MAV_CMD_USER_1 accepts (float32 param: exact to 2**24)
    """

    sysid: int = 1
    compid: int = mavlink.MAV_COMP_ID_CAMERA
    autopilot: tuple[int, int] | None = (1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    allowed_senders: tuple[tuple[int, int | None], ...] | None = GROUND_STATION_SENDERS
    rate_limit_hz: float = 50.0
    rate_burst: float = 10.0
    drop_factor: float = 10.0
    require_signed: bool = False
    resolve_timeout_s: float = 1.0
    requestable: tuple[int, ...] = REQUESTABLE
    interval_settable: tuple[int, ...] = (
        mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_IMAGE_STATUS,
        mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS,
        TRACK_LIST_MSG_ID,
    )
    min_interval_s: float = 0.05
    max_interval_s: float = 60.0
    autopilot_lost_s: float = 5.0
    max_track_id: int = 2**24

    def __post_init__(self) -> None:
        if not (isinstance(self.sysid, int) and 1 <= self.sysid <= 255):
            raise ValueError(f"CommandConfig.sysid must be 1..255, got {self.sysid!r}")
        if not (isinstance(self.compid, int) and 1 <= self.compid <= 255):
            raise ValueError(f"CommandConfig.compid must be 1..255, got {self.compid!r}")
        if self.allowed_senders is not None:
            for pair in self.allowed_senders:
                ok = (
                    isinstance(pair, tuple) and len(pair) == 2 and isinstance(pair[0], int) and 1 <= pair[0] <= 255
                    and (pair[1] is None or (isinstance(pair[1], int) and 0 <= pair[1] <= 255))
                )
                if not ok:
                    raise ValueError(f"CommandConfig.allowed_senders: {pair!r} is not a (sysid 1..255, compid 0..255 | None) pair")
        if self.autopilot is not None and not (
                isinstance(self.autopilot, tuple) and len(self.autopilot) == 2
                and all(isinstance(v, int) and 1 <= v <= 255 for v in self.autopilot)):
            raise ValueError(f"CommandConfig.autopilot must be a (sysid 1..255, compid 1..255) pair or None, got {self.autopilot!r}")
        for name in ("rate_limit_hz", "rate_burst", "resolve_timeout_s", "min_interval_s", "max_interval_s", "autopilot_lost_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"CommandConfig.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.drop_factor, (int, float)) and math.isfinite(self.drop_factor) and self.drop_factor >= 1):
            raise ValueError(f"CommandConfig.drop_factor must be a finite number >= 1, got {self.drop_factor!r}")
        if self.min_interval_s > self.max_interval_s:
            raise ValueError(f"CommandConfig.min_interval_s ({self.min_interval_s}) exceeds max_interval_s ({self.max_interval_s})")
        if not (isinstance(self.max_track_id, int) and 1 <= self.max_track_id <= 2**24):
            raise ValueError(f"CommandConfig.max_track_id must be 1..2**24, got {self.max_track_id!r}")


class TokenBucket:
    """``rate`` tokens/s up to ``burst``; ``take(now)`` spends one if there is one. Run clock: a clock
    going backwards refills nothing (and restarts from there)."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate = float(rate)
        self.burst = float(burst)
        self.tokens = float(burst)
        self._last: float | None = None

    def take(self, now: float) -> bool:
        if self._last is not None and now > self._last:
            self.tokens = min(self.burst, self.tokens + (now - self._last) * self.rate)
        self._last = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class _Ignore(Exception):
    """Internal: this command is not for us after all (broadcast to another camera)."""


class _Deny(Exception):
    def __init__(self, reason: Reason, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


@dataclass
class _Pending:
    event: Select
    deadline: float


@dataclass
class _Outcome:
    result: int | None                     # None = deferred (a Select waiting for resolve)
    reason: Reason = Reason.NONE
    event: Event | None = None
    reply: list = field(default_factory=list)   # messages sent after the ACK (MESSAGE_INTERVAL)


def _finite(name: str, v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        raise _Deny(Reason.PARAM_NOT_FINITE, f"{name} is {v}")
    return v


def _unit(name: str, v: float) -> float:
    v = _finite(name, v)
    if not 0.0 <= v <= 1.0:
        raise _Deny(Reason.PARAM_OUT_OF_RANGE, f"{name} = {v} is outside 0..1")
    return v


def _integer(name: str, v: float, lo: int, hi: int) -> int:
    v = _finite(name, v)
    if v != math.floor(v) or not lo <= v <= hi:
        raise _Deny(Reason.PARAM_OUT_OF_RANGE, f"{name} = {v} is not an integer in {lo}..{hi}")
    return int(v)


class CommandHandler:
    """Answers commands addressed to the camera (module docstring: rules, events, ACKs).

    Parameters
    ----------
    config : CommandConfig
    schedule : MessageSchedule | None
        receives SET_MESSAGE_INTERVAL and REQUEST_MESSAGE; a default one is made when None
        (``handler.schedule``).
    resolver : callable(Select) -> Resolution | (Resolution, Reason), optional
        resolves selections synchronously (see the module docstring).
    signing : mav.signing.Signing | None
        only to merge its drop counters into ``summary()``.
    """

    def __init__(self, config: CommandConfig = CommandConfig(), *, schedule: MessageSchedule | None = None,
                 resolver: Callable[[Select], Resolution | tuple[Resolution, Reason]] | None = None,
                 signing=None) -> None:
        self.config = config
        self.schedule = schedule if schedule is not None else MessageSchedule()
        self.resolver = resolver
        self.signing = signing
        self.mav = mavlink.MAVLink(None, srcSystem=config.sysid, srcComponent=config.compid)
        self.counters: Counter = Counter({k: 0 for k in COUNTERS})
        self._buckets: dict[tuple[int, int] | None, tuple[TokenBucket, TokenBucket]] = {}
        self._events: list[Event] = []
        self._pending: dict[int, _Pending] = {}
        self._tokens = count(1)
        self._autopilot_heard: float | None = None
        self._dispatch = {
            mavlink.MAV_CMD_CAMERA_TRACK_POINT: self._track_point,
            mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE: self._track_rectangle,
            mavlink.MAV_CMD_CAMERA_STOP_TRACKING: self._stop_tracking,
            mavlink.MAV_CMD_USER_1: self._select_id,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION: self._request_camera_information,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
        }
        assert set(self._dispatch) == SUPPORTED_COMMANDS

    # -- public interface -------------------------------------------------------------------------
    def handle(self, msg, now: float) -> list:
        """Process one received message at run time ``now`` (s); returns the messages to send."""
        mtype = msg.get_type()
        c = self.config
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if mtype == "HEARTBEAT":
            if src == c.autopilot:
                self._heard_autopilot(now)
            return []
        if mtype not in ("COMMAND_LONG", "COMMAND_INT"):
            return []
        self.counters["received"] += 1
        if c.require_signed and not msg.get_signed():
            self.counters["unsigned_dropped"] += 1
            log.debug("command %s from %d/%d dropped: not signed", msg.command, *src)
            return []
        ts, tc = int(msg.target_system), int(msg.target_component)
        if ts not in (0, c.sysid) or tc not in (mavlink.MAV_COMP_ID_ALL, c.compid) or src == (c.sysid, c.compid):
            self.counters["ignored_other_target"] += 1
            return []
        cmd = int(msg.command)
        broadcast = ts == 0 or tc == mavlink.MAV_COMP_ID_ALL
        params = [msg.param1, msg.param2, msg.param3, msg.param4]
        params += [msg.param5, msg.param6, msg.param7] if mtype == "COMMAND_LONG" else [msg.x, msg.y, msg.z]
        if broadcast and (cmd not in self._dispatch or not self._broadcast_is_ours(cmd, params)):
            self.counters["ignored_broadcast"] += 1
            return []
        allowed = self.trusted(src)
        bucket, drop_bucket = self._buckets_for(src if allowed else None)
        if not drop_bucket.take(now):
            self.counters["dropped"] += 1
            n = self.counters["dropped"]
            if n in (1, 100) or n % 10000 == 0:
                log.warning("commands: %d dropped unanswered (beyond %.0f/s)", n, c.rate_limit_hz * c.drop_factor)
            return []
        if not bucket.take(now):
            self.counters["rate_limited"] += 1
            return [self._ack(cmd, TEMPORARILY_REJECTED, src, Reason.RATE_LIMITED)]
        handler = self._dispatch.get(cmd)
        if handler is None:
            self.counters["unsupported"] += 1
            log.debug("command %d from %d/%d unsupported", cmd, *src)
            return [self._ack(cmd, UNSUPPORTED, src)]
        if not allowed and cmd not in READ_ONLY_COMMANDS:
            self.counters["denied"] += 1
            log.info("command %d from %d/%d denied: sender not allowed (allowed: the autopilot %s and %s)", cmd, *src,
                     c.autopilot, "anyone" if c.allowed_senders is None else list(c.allowed_senders))
            return [self._ack(cmd, DENIED, src, Reason.SENDER_NOT_ALLOWED)]
        try:
            outcome = handler(params, src, broadcast)
        except _Ignore:
            self.counters["ignored_broadcast"] += 1
            return []
        except _Deny as d:
            self.counters["denied"] += 1
            log.info("command %d from %d/%d denied: %s", cmd, *src, d)
            return [self._ack(cmd, DENIED, src, d.reason)]
        if outcome.result is None:                       # a selection
            return self._select(outcome.event, now)
        if outcome.event is not None:
            self._events.append(outcome.event)
        return [self._count_ack(cmd, outcome.result, src, outcome.reason)] + outcome.reply

    def trusted(self, src: tuple[int, int]) -> bool:
        """May ``src`` (sysid, compid) send control commands: the own autopilot or an allowed sender."""
        c = self.config
        if src == c.autopilot or c.allowed_senders is None:
            return True
        return any(s == src[0] and (k is None or k == src[1]) for s, k in c.allowed_senders)

    def _heard_autopilot(self, now: float) -> None:
        """Push CAMERA_INFORMATION when the autopilot is first heard, or heard again after a silence."""
        last, self._autopilot_heard = self._autopilot_heard, now
        if last is not None and 0.0 <= now - last <= self.config.autopilot_lost_s:
            return
        self.schedule.request(mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION)
        self.counters["camera_information_pushed"] += 1
        log.info("autopilot %d/%d %s: sending it CAMERA_INFORMATION", *self.config.autopilot,
                 "heard" if last is None else f"heard again after {now - last:.1f} s")

    def _broadcast_is_ours(self, cmd: int, p: list) -> bool:
        """A broadcast request is ours only for a message this camera serves."""
        if cmd in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL):
            wanted = self.config.requestable if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE else self.schedule.streamable
            return math.isfinite(p[0]) and int(p[0]) == p[0] and int(p[0]) in wanted
        return True

    _MAX_BUCKETS = 256    # allowed_senders=None (anyone): beyond this many senders they share one

    def _buckets_for(self, key: tuple[int, int] | None) -> tuple[TokenBucket, TokenBucket]:
        """(answer bucket, drop bucket) of a sender; ``None`` = the one shared by senders not allowed."""
        if key not in self._buckets and len(self._buckets) >= self._MAX_BUCKETS:
            key = None
        b = self._buckets.get(key)
        if b is None:
            c = self.config
            b = self._buckets[key] = (TokenBucket(c.rate_limit_hz, c.rate_burst),
                                      TokenBucket(c.rate_limit_hz * c.drop_factor, c.rate_burst * c.drop_factor))
        return b

    def events(self) -> list[Event]:
        """Events since the last call (Select only when there is no resolver), oldest first."""
        ev, self._events = self._events, []
        return ev

    def resolve(self, event: Select, resolution: Resolution, reason: Reason | None = None) -> list:
        """The app's answer to a deferred Select → the COMMAND_ACK to send ([] if already timed out)."""
        if self._pending.pop(event.token, None) is None:
            log.info("selection %d resolved after its ACK was sent (timeout); ignored", event.token)
            return []
        return [self._resolution_ack(event, resolution, reason)]

    def tick(self, now: float) -> list:
        """FAILED (RESOLVE_TIMEOUT) ACKs for selections unresolved past their deadline."""
        out = []
        for token, p in list(self._pending.items()):
            if now >= p.deadline:
                del self._pending[token]
                log.warning("selection %d (%s) not resolved within %.2f s", token, p.event.kind, self.config.resolve_timeout_s)
                out.append(self._count_ack(p.event.command, FAILED, p.event.sender, Reason.RESOLVE_TIMEOUT))
        return out

    @property
    def pending(self) -> int:
        return len(self._pending)

    def summary(self) -> dict[str, int]:
        """Counters for the run summary (signing drops merged in when a Signing was given)."""
        out = {k: int(self.counters[k]) for k in COUNTERS}
        if self.signing is not None:
            s = self.signing.stats()
            out["unsigned_dropped"] += s["unsigned_dropped"]
            out["bad_signature_dropped"] = s["bad_signature_dropped"]
        return out

    # -- ACKs -------------------------------------------------------------------------------------
    def _ack(self, cmd: int, result: int, src: tuple[int, int], reason: Reason = Reason.NONE):
        return self.mav.command_ack_encode(
            cmd, result, 0, int(reason), target_system=src[0], target_component=src[1],
        )

    def _count_ack(self, cmd: int, result: int, src: tuple[int, int], reason: Reason = Reason.NONE):
        self.counters[{ACCEPTED: "accepted", DENIED: "denied", FAILED: "failed"}[result]] += 1
        return self._ack(cmd, result, src, reason)

    def _resolution_ack(self, ev: Select, resolution: Resolution, reason: Reason | None):
        if resolution is Resolution.SELECTED:
            return self._count_ack(ev.command, ACCEPTED, ev.sender)
        if resolution is Resolution.NOTHING_THERE:
            return self._count_ack(ev.command, DENIED, ev.sender, reason or Reason.NOTHING_THERE)
        if resolution is Resolution.FAILED:
            return self._count_ack(ev.command, FAILED, ev.sender, reason or Reason.NOT_READY)
        raise ValueError(f"resolve: {resolution!r} is not a Resolution ({', '.join(r.name for r in Resolution)})")

    def _select(self, ev: Select, now: float) -> list:
        ev = replace(ev, token=next(self._tokens))
        if self.resolver is None:
            self._pending[ev.token] = _Pending(ev, now + self.config.resolve_timeout_s)
            self._events.append(ev)
            return []
        try:
            answer = self.resolver(ev)
        except Exception:  # noqa: BLE001 - an app bug must still produce an ACK, not kill the link loop
            log.exception("selection resolver failed on %s", ev)
            answer = (Resolution.FAILED, Reason.NOT_READY)
        res, reason = answer if isinstance(answer, tuple) else (answer, None)
        return [self._resolution_ack(ev, res, reason)]

    # -- commands (params: p1..p7; COMMAND_INT's x, y, z in p5..p7) --------------------------------
    def _camera_target(self, v: float, broadcast: bool) -> None:
        """Target camera id param: 0 / NaN = all cameras; otherwise it must be our component id."""
        if math.isnan(v) or v == 0 or v == self.config.compid:
            return
        if broadcast:
            raise _Ignore()
        raise _Deny(Reason.OTHER_CAMERA, f"target camera id {v} is not ours ({self.config.compid})")

    def _track_point(self, p, src, broadcast) -> _Outcome:
        x, y, r = _unit("x", p[0]), _unit("y", p[1]), _unit("radius", p[2])
        self._camera_target(float(p[3]), broadcast)
        return _Outcome(None, event=Select("point", x=x, y=y, radius=r, command=mavlink.MAV_CMD_CAMERA_TRACK_POINT, sender=src))

    def _track_rectangle(self, p, src, broadcast) -> _Outcome:
        ax, ay, bx, by = (_unit(n, v) for n, v in zip(("top_left_x", "top_left_y", "bottom_right_x", "bottom_right_y"), p[:4]))
        x1, x2, y1, y2 = min(ax, bx), max(ax, bx), min(ay, by), max(ay, by)
        if x2 <= x1 or y2 <= y1:
            raise _Deny(Reason.PARAM_OUT_OF_RANGE, f"rectangle ({ax}, {ay})-({bx}, {by}) has no area")
        self._camera_target(float(p[4]), broadcast)
        return _Outcome(None, event=Select("rect", x1=x1, y1=y1, x2=x2, y2=y2, command=mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE, sender=src))

    def _stop_tracking(self, p, src, broadcast) -> _Outcome:
        self._camera_target(float(p[0]), broadcast)
        return _Outcome(ACCEPTED, event=Stop(sender=src))

    def _select_id(self, p, src, broadcast) -> _Outcome:
        tid = _integer("track_id", p[0], 1, self.config.max_track_id)
        return _Outcome(None, event=Select("id", track_id=tid, command=mavlink.MAV_CMD_USER_1, sender=src))

    def _request_message(self, p, src, broadcast) -> _Outcome:
        mid = _integer("message_id", p[0], 0, 2**24 - 1)
        if mid not in self.config.requestable:
            raise _Deny(Reason.MESSAGE_NOT_SUPPORTED, f"message {mid} cannot be requested (only {self.config.requestable})")
        self.schedule.request(mid)
        if mid == mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION and mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION in self.config.requestable:
            # a camera with a stream sends its VIDEO_STREAM_INFORMATION right after: MAVSDK's Camera
            # plugin only asks for it every 20 s (camera_impl.cpp, CameraImpl::request_slower)
            self.schedule.request(mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION)
        return _Outcome(ACCEPTED, event=RequestMessage(mid, sender=src, params=tuple(float(v) for v in p[1:])))

    def _request_camera_information(self, p, src, broadcast) -> _Outcome:
        """MAV_CMD_REQUEST_CAMERA_INFORMATION (521), the form before REQUEST_MESSAGE: param1 1 = send it."""
        if _finite("capabilities", p[0]) == 0:
            return _Outcome(ACCEPTED)
        return self._request_message([float(mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION), 0, 0, 0, 0, 0, 0], src, broadcast)

    def _get_message_interval(self, p, src, broadcast) -> _Outcome:
        mid = _integer("message_id", p[0], 0, 2**16 - 1)     # MESSAGE_INTERVAL.message_id is a uint16
        if mid in self.schedule.streamable:
            iv = self.schedule.interval(mid)
            us = MessageSchedule.DISABLE_US if iv is None else int(round(iv * 1e6))
        else:
            us = 0                                   # MESSAGE_INTERVAL: 0 = not available
        return _Outcome(ACCEPTED, reply=[self.mav.message_interval_encode(mid, us)])

    def _set_message_interval(self, p, src, broadcast) -> _Outcome:
        c = self.config
        mid = _integer("message_id", p[0], 0, 2**24 - 1)
        interval = _finite("interval_us", p[1])
        if interval < MessageSchedule.DISABLE_US or -1 < interval < 0:
            raise _Deny(Reason.PARAM_OUT_OF_RANGE, f"interval {interval} µs is not -1, 0 or > 0")
        if mid not in c.interval_settable or mid not in self.schedule.streamable:
            raise _Deny(Reason.MESSAGE_NOT_SUPPORTED, f"the interval of message {mid} cannot be set (only {c.interval_settable})")
        if interval > 0:
            bounded = min(c.max_interval_s * 1e6, max(c.min_interval_s * 1e6, interval))
            if bounded != interval:
                log.info("message %d: interval %.0f µs from %d/%d clamped to %.0f µs", mid, interval, *src, bounded)
            interval = bounded
        if not self.schedule.set_interval(mid, interval):
            raise _Deny(Reason.PARAM_OUT_OF_RANGE, f"interval {interval} µs refused for message {mid}")
        return _Outcome(ACCEPTED, event=SetInterval(mid, interval, sender=src))
