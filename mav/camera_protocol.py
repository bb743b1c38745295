"""What the companion sends as a MAVLink camera: identity, tracking status, the track list, and when.

Everything here builds pymavlink message *objects* from plain values (no tracker import); the
app sends them with ``MavLink.send(msg)`` (the link's source ids must be the camera's:
``CameraIdentity.sysid`` / ``compid``) or writes them to a tlog with :func:`pack`.

Messages (pymavlink 2.4.50 ``common.xml``, MAVLink 2)
-----------------------------------------------------
HEARTBEAT (0)
    ``type`` from ``CameraIdentity.heartbeat_type`` (:data:`HEARTBEAT_TYPES`): MAV_TYPE_CAMERA (30) by
    default, which ArduPilot's camera backend looks for (AP_Camera_MAVLinkCamV2::find_camera:
    ``find_by_mavtype_and_compid(MAV_TYPE_CAMERA, MAV_COMP_ID_CAMERA + instance, sysid)``), or
    MAV_TYPE_ONBOARD_CONTROLLER (18), which AP_Camera_Tracking::set_tracking looks for before it
    forwards a ground station's track commands to ``CAMx_TRK_SYSID`` / ``CAMx_TRK_COMPID``.
    ArduPilot's route table keeps the type of the first HEARTBEAT a component sends
    (MAVLink_routing::learn_route sets ``mavtype`` only while it is 0), so one component has one
    type: choose the one the autopilot's configuration looks for. ``autopilot``
    MAV_AUTOPILOT_INVALID (8), ``base_mode`` 0, ``system_status`` MAV_STATE_ACTIVE, 1 Hz by default.
CAMERA_INFORMATION (259)
    ``flags`` CAMERA_CAP_FLAGS_HAS_TRACKING_POINT (512) | HAS_TRACKING_RECTANGLE (1024) |
    HAS_TRACKING_GEO_STATUS (2048) (+ CAPTURE_VIDEO (1) / HAS_VIDEO_STREAM (256) when configured),
    vendor / model names (32 bytes, NUL-padded), resolution. Sent on MAV_CMD_REQUEST_MESSAGE.
CAMERA_TRACKING_IMAGE_STATUS (275)
    ``tracking_status``: IDLE 0 when nothing is selected; ACTIVE 1 while the selected track is
    matched; ACTIVE | COASTING = 1 | 8 = 9 while it is lost but still predicted. pymavlink
    2.4.50's CAMERA_TRACKING_STATUS_FLAGS is a *bitmask* enum defining IDLE 0, ACTIVE 1, ERROR 2,
    MTI 4 (wip) and COASTING 8 (wip: "target is obscured and is being predicted"), so COASTING is
    an extra bit on top of ACTIVE, not a value of its own. ERROR 2 when the tracker failed.
    Choice kept deliberately: MAVProxy's camtrack module (mavproxy_camtrack/__init__.py,
    CamTrackModule.handle_camera_tracking_image_status) moves its box only when
    ``tracking_status == CAMERA_TRACKING_STATUS_FLAGS_ACTIVE`` exactly, so while the target coasts
    (9) its box stays frozen where it was last matched — a visible "lost, predicting" cue; a
    client testing the ACTIVE bit (QGroundControl, this project's tests) keeps drawing it.
    ``tracking_mode`` RECTANGLE 2 (also when the operator selected by a point: we track a box),
    NONE 0 when idle. ``target_data`` IN_STATUS 4 when a rectangle is given, else 0.
    ``rec_*`` the selected box normalised by the image size and clipped to [0, 1];
    ``point_x``, ``point_y``, ``radius`` NaN (unused in rectangle mode); all NaN when idle.
CAMERA_TRACKING_GEO_STATUS (276)
    From :class:`GeoFix`: lat/lon degE7, ``alt`` m AMSL, accuracies, NED velocity, distance,
    heading; NaN where unknown (``invalid="NaN"`` fields). Without a fix: IDLE, lat/lon 0, alt NaN.
VIDEO_STREAM_INFORMATION (269), VIDEO_STREAM_STATUS (270)
    From :class:`VideoStreamInfo`, sent on MAV_CMD_REQUEST_MESSAGE while ``--stream`` runs (and
    CAMERA_INFORMATION then has HAS_VIDEO_STREAM). See VideoStreamInfo for how QGroundControl reads them.
Track list — DEBUG_FLOAT_ARRAY (350), chosen because ``mavlogdump.py`` and every MAVLink 2 tool
    decode it with the stock dialect (no custom XML, no MDEF). The spec marks the message
    "prototyping"; a vendor dialect would be the long-term form. Layout of one message:

    ==========  ===============================================================================
    name        ``"DMT_TRK"``
    array_id    frame counter modulo 65536 (all chunks of one frame share it)
    time_usec   the frame's time, µs (UNIX or boot, whatever the app passes)
    data[0]     number of tracks in this frame's list (all chunks): at most
                ``ReportRates.track_list_max_tracks``, the operator's selection first, then the
                others by score
    data[1]     index of this chunk's first track within the frame's list (0, 8, 16, ...)
    data[2+7k:] track k of this chunk, 7 floats each, up to 8 tracks per message:
                ``id, cx, cy, w, h, score, flags`` — centre and size normalised by the image
                width/height (not clipped), ``flags`` = CAMERA_TRACKING_STATUS_FLAGS bits
                (ACTIVE 1 matched this frame, ACTIVE|COASTING 9 predicted) + 128 if this
                track is the operator's selection. Unused slots are NaN.
    ==========  ===============================================================================

    Track ids travel as float32: exact up to 2**24. A frame with no tracks sends one message
    with ``data[0] = 0``.

    Radio budget: one DEBUG_FLOAT_ARRAY is 252 payload bytes + 10 header + 2 CRC = 264 bytes on an
    unsigned MAVLink 2 link (+13 signed; its unused NaN slots are not zero bytes, so payload
    truncation does not shorten it). The defaults — at most 8 tracks (one message) at 2 Hz — cost
    528 B/s ≈ 5.3 kbit/s with 8N1 framing, about 9 % of a 57.6 kbit/s telemetry radio; the old 40
    tracks at 5 Hz (5 messages × 5 Hz) needed 6.6 kB/s, more than the whole radio. A ground station raises the rate with
    MAV_CMD_SET_MESSAGE_INTERVAL(350, µs) or asks for one list with MAV_CMD_REQUEST_MESSAGE(350);
    ``--config``'s ``track_list_hz`` / ``track_list_max_tracks`` change the defaults for a faster link.
    Decode::

        mavlogdump.py --types DEBUG_FLOAT_ARRAY companion.tlog
        python -m pymavlink.tools.mavlogdump --types DEBUG_FLOAT_ARRAY --format json companion.tlog

    or in Python :func:`decode_track_list`.

Scheduling
----------
:class:`MessageSchedule` keeps one interval per streamed message id, driven by the run's clock
(``due(now)``) so that replays are deterministic; MAV_CMD_SET_MESSAGE_INTERVAL and
MAV_CMD_REQUEST_MESSAGE reach it through :class:`mav.commands.CommandHandler`.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from mav._pymavlink import mavlink

log = logging.getLogger(__name__)

__all__ = [
    "GeoFix", "TargetReport", "TrackEntry", "CameraIdentity", "ReportRates", "MessageSchedule",
    "CameraReporter", "decode_track_list", "pack", "TRACK_LIST_MSG_ID", "TRACK_LIST_NAME",
    "TRACK_FIELDS", "TRACKS_PER_MESSAGE", "FLAG_SELECTED", "TRACKING_STATES", "BUILDERS", "REQUESTABLE",
    "HEARTBEAT_TYPES", "VideoStreamInfo", "VIDEO_STREAM_MSG_IDS", "OperatorNotices",
]

NAN = float("nan")

#: message id carrying the track list (DEBUG_FLOAT_ARRAY)
TRACK_LIST_MSG_ID = mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY
#: DEBUG_FLOAT_ARRAY.name of the track list (≤ 10 characters)
TRACK_LIST_NAME = "DMT_TRK"
#: floats per track in the track list
TRACK_FIELDS = ("id", "cx", "cy", "w", "h", "score", "flags")
_HEADER = 2
_DATA_LEN = mavlink.MAVLink_debug_float_array_message.array_lengths[
    mavlink.MAVLink_debug_float_array_message.fieldnames.index("data")
]  # 58
#: tracks per DEBUG_FLOAT_ARRAY: (58 - 2) // 7 = 8
TRACKS_PER_MESSAGE = (_DATA_LEN - _HEADER) // len(TRACK_FIELDS)
#: track-list flag bit: this track is the operator's selection (above the CAMERA_TRACKING_STATUS_FLAGS bits)
FLAG_SELECTED = 128

ACTIVE = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
COASTING = mavlink.CAMERA_TRACKING_STATUS_FLAGS_COASTING
IDLE = mavlink.CAMERA_TRACKING_STATUS_FLAGS_IDLE
ERROR = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ERROR

#: CameraIdentity.heartbeat_type -> HEARTBEAT.type (module docstring: which one ArduPilot looks for)
HEARTBEAT_TYPES = {"camera": mavlink.MAV_TYPE_CAMERA, "onboard_controller": mavlink.MAV_TYPE_ONBOARD_CONTROLLER}

#: TargetReport.state -> CAMERA_TRACKING_STATUS_FLAGS value
TRACKING_STATES = {"idle": IDLE, "tracking": ACTIVE, "coasting": ACTIVE | COASTING, "error": ERROR}


def _finite_or_nan(v) -> float:
    if v is None:
        return NAN
    v = float(v)
    return v if math.isfinite(v) else NAN


@dataclass(frozen=True)
class GeoFix:
    """The selected target's geolocation (CAMERA_TRACKING_GEO_STATUS fields).

    lat_deg, lon_deg   float   WGS84 degrees
    alt_amsl_m         float   altitude AMSL (m)
    h_acc_m, v_acc_m   float   1-σ position accuracy (m), NaN = unknown
    vel_ned            (3,)    target velocity north/east/down (m/s), NaN = unknown
    vel_acc            float   velocity accuracy (m/s)
    dist_m             float   camera → target distance (m)
    hdg_rad, hdg_acc_rad float heading in NED (rad) and its accuracy
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    h_acc_m: float = NAN
    v_acc_m: float = NAN
    vel_ned: tuple[float, float, float] = (NAN, NAN, NAN)
    vel_acc: float = NAN
    dist_m: float = NAN
    hdg_rad: float = NAN
    hdg_acc_rad: float = NAN

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0):
            raise ValueError(f"GeoFix.lat_deg must be finite in [-90, 90], got {self.lat_deg!r}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"GeoFix.lon_deg must be finite in [-180, 180], got {self.lon_deg!r}")
        if len(self.vel_ned) != 3:
            raise ValueError(f"GeoFix.vel_ned must have 3 values (n, e, d), got {self.vel_ned!r}")


@dataclass(frozen=True)
class TargetReport:
    """The operator's selected target in one frame.

    track_id    int
    xyxy_px     (4,) float   box in the image's own pixels (x1, y1, x2, y2)
    image_size  (2,) int     (width, height) in pixels
    state       str          'tracking' (matched this frame) | 'coasting' (lost, predicted) |
                             'idle' (nothing selected) | 'error'
    geo         GeoFix|None
    """

    track_id: int
    xyxy_px: tuple[float, float, float, float]
    image_size: tuple[int, int]
    state: str = "tracking"
    geo: GeoFix | None = None

    def __post_init__(self) -> None:
        if self.state not in TRACKING_STATES:
            raise ValueError(f"TargetReport.state: {self.state!r} is not one of {', '.join(TRACKING_STATES)}")
        if len(self.xyxy_px) != 4:
            raise ValueError(f"TargetReport.xyxy_px must be (x1, y1, x2, y2), got {self.xyxy_px!r}")
        w, h = self.image_size
        if not (w > 0 and h > 0):
            raise ValueError(f"TargetReport.image_size must be positive (width, height), got {self.image_size!r}")

    def normalised_rect(self) -> tuple[float, float, float, float]:
        """(top_x, top_y, bottom_x, bottom_y) in 0..1 of the image, clipped; NaN for non-finite input."""
        w, h = self.image_size
        x1, y1, x2, y2 = (float(v) for v in self.xyxy_px)
        x1, x2 = min(x1, x2), max(x1, x2)
        y1, y2 = min(y1, y2), max(y1, y2)

        def clip(v: float, size: float) -> float:
            return min(1.0, max(0.0, v / size)) if math.isfinite(v) else NAN

        return clip(x1, w), clip(y1, h), clip(x2, w), clip(y2, h)


@dataclass(frozen=True)
class TrackEntry:
    """One track in the track list: id, box in pixels, score, state ('tracking' | 'coasting'), selected."""

    track_id: int
    xyxy_px: tuple[float, float, float, float]
    score: float = NAN
    state: str = "tracking"
    selected: bool = False


@dataclass(frozen=True)
class CameraIdentity:
    """Who the companion is on the MAVLink network, and what CAMERA_INFORMATION says.

    sysid, compid        int     our ids (default 1 / MAV_COMP_ID_CAMERA 100)
    vendor, model        str     ≤ 32 bytes each (UTF-8), NUL-padded on the wire
    firmware_version     int     uint32 (0xDDCCBBAA = AA.BB.CC.DD)
    resolution           (w, h)  image size in pixels
    focal_length_mm      float   NaN = unknown
    sensor_size_mm       (h, v)  NaN = unknown
    capture_video        bool    adds CAMERA_CAP_FLAGS_CAPTURE_VIDEO
    video_stream         bool    adds CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
    cam_definition_uri   str     ≤ 140 bytes, '' = none
    heartbeat_type       str     'camera' | 'onboard_controller' (HEARTBEAT_TYPES; module docstring)
    """

    sysid: int = 1
    compid: int = mavlink.MAV_COMP_ID_CAMERA
    vendor: str = "dmtrack"
    model: str = "dmtrack-companion"
    firmware_version: int = 0
    resolution: tuple[int, int] = (1280, 720)
    focal_length_mm: float = NAN
    sensor_size_mm: tuple[float, float] = (NAN, NAN)
    capture_video: bool = False
    video_stream: bool = False
    cam_definition_uri: str = ""
    heartbeat_type: str = "camera"

    def __post_init__(self) -> None:
        if self.heartbeat_type not in HEARTBEAT_TYPES:
            raise ValueError(f"CameraIdentity.heartbeat_type: {self.heartbeat_type!r} is not one of {', '.join(HEARTBEAT_TYPES)}")
        if not 1 <= int(self.sysid) <= 255:
            raise ValueError(f"CameraIdentity.sysid must be 1..255, got {self.sysid}")
        if not 1 <= int(self.compid) <= 255:
            raise ValueError(f"CameraIdentity.compid must be 1..255, got {self.compid}")
        for name, limit in (("vendor", 32), ("model", 32), ("cam_definition_uri", 140)):
            if len(getattr(self, name).encode()) > limit:
                raise ValueError(f"CameraIdentity.{name} is longer than {limit} bytes")
        if not 0 <= int(self.firmware_version) < 2**32:
            raise ValueError(f"CameraIdentity.firmware_version must be a uint32, got {self.firmware_version}")
        w, h = self.resolution
        if not (0 < w < 65536 and 0 < h < 65536):
            raise ValueError(f"CameraIdentity.resolution must be in 1..65535, got {self.resolution}")

    @property
    def flags(self) -> int:
        f = (
            mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_POINT
            | mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE
            | mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_GEO_STATUS
        )
        if self.capture_video:
            f |= mavlink.CAMERA_CAP_FLAGS_CAPTURE_VIDEO
        if self.video_stream:
            f |= mavlink.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
        return f


#: the video stream messages answered on MAV_CMD_REQUEST_MESSAGE while streaming
VIDEO_STREAM_MSG_IDS = (mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION, mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS)


@dataclass(frozen=True)
class VideoStreamInfo:
    """The live stream as VIDEO_STREAM_INFORMATION (269) / VIDEO_STREAM_STATUS (270) describe it.

    port          UDP port the ground station listens on; ``uri`` is this number as text. The
                  MAVLink spec: VIDEO_STREAM_TYPE_RTPUDP "URI gives the port number", the uri field
                  "... or port number (UDP port ground station should listen to)". QGroundControl
                  (src/VideoManager/VideoManager.cpp, ``VideoManager::_updateAutoStream``) turns it
                  into where it listens: for RTPUDP with encoding H264 ``url = uri.contains("udp://")
                  ? uri : "udp://0.0.0.0:%1".arg(uri)`` (H265: ``udp265://``), source
                  ``videoSourceUDPH264``; older QGC (``VideoManager::_updateSettings``) always built
                  ``"udp://0.0.0.0:%1".arg(uri)``, so a bare port number works with both
    resolution    (w, h) of the encoded pictures
    framerate     frames/s
    bitrate       bits/s
    hfov_deg      horizontal field of view (deg)
    name          ≤ 32 bytes
    stream_id     1 (the first and only stream; ``count`` 1)
    running       VIDEO_STREAM_STATUS_FLAGS_RUNNING

    type VIDEO_STREAM_TYPE_RTPUDP, encoding VIDEO_STREAM_ENCODING_H264, rotation 0. QGC asks for
    VIDEO_STREAM_INFORMATION with MAV_CMD_REQUEST_MESSAGE (param2 0 = all streams) once the
    camera's CAMERA_INFORMATION has CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM, and handles both messages
    in ``QGCCameraManager::_mavlinkMessageReceived`` (``_handleVideoStreamInfo``,
    ``_handleVideoStreamStatus``).
    """

    port: int
    resolution: tuple[int, int]
    framerate: float
    bitrate: int
    hfov_deg: float = NAN
    name: str = "dmtrack"
    stream_id: int = 1
    running: bool = True

    def __post_init__(self) -> None:
        if not 1 <= int(self.port) <= 65535:
            raise ValueError(f"VideoStreamInfo.port must be 1..65535, got {self.port}")
        w, h = self.resolution
        if not (0 < w < 65536 and 0 < h < 65536):
            raise ValueError(f"VideoStreamInfo.resolution must be in 1..65535, got {self.resolution}")
        if len(self.name.encode()) > 32:
            raise ValueError("VideoStreamInfo.name is longer than 32 bytes")

    @property
    def uri(self) -> str:
        return str(int(self.port))

    @property
    def flags(self) -> int:
        return mavlink.VIDEO_STREAM_STATUS_FLAGS_RUNNING if self.running else 0

    @property
    def hfov_field(self) -> int:
        """hfov as the uint16 degrees field (0 = unknown)."""
        return int(round(self.hfov_deg)) if math.isfinite(self.hfov_deg) and self.hfov_deg > 0 else 0


@dataclass(frozen=True)
class ReportRates:
    """Default stream rates (Hz); 0 disables a stream. MAV_CMD_SET_MESSAGE_INTERVAL overrides them.

    heartbeat_hz     HEARTBEAT (the MAVLink heartbeat protocol expects 1 Hz)
    image_status_hz  CAMERA_TRACKING_IMAGE_STATUS (275); ≥ 10 Hz for a smooth GCS overlay
    geo_status_hz    CAMERA_TRACKING_GEO_STATUS (276)
    track_list_hz    the DEBUG_FLOAT_ARRAY track list (2 Hz: the radio budget in the module docstring)
    track_list_max_tracks  tracks per list (8 = one message); the selection always included
    """

    heartbeat_hz: float = 1.0
    image_status_hz: float = 10.0
    geo_status_hz: float = 5.0
    track_list_hz: float = 2.0
    track_list_max_tracks: int = TRACKS_PER_MESSAGE

    def __post_init__(self) -> None:
        for name in ("heartbeat_hz", "image_status_hz", "geo_status_hz", "track_list_hz"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 1000):
                raise ValueError(f"ReportRates.{name} must be a number in 0..1000 Hz, got {v!r}")
        if not (isinstance(self.track_list_max_tracks, int) and 1 <= self.track_list_max_tracks <= 1024):
            raise ValueError(f"ReportRates.track_list_max_tracks must be an integer in 1..1024, got {self.track_list_max_tracks!r}")

    def intervals(self) -> dict[int, float | None]:
        """msg id -> default interval (s), None = disabled."""
        def iv(hz: float) -> float | None:
            return 1.0 / hz if hz > 0 else None

        return {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: iv(self.heartbeat_hz),
            mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_IMAGE_STATUS: iv(self.image_status_hz),
            mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS: iv(self.geo_status_hz),
            TRACK_LIST_MSG_ID: iv(self.track_list_hz),
        }


class MessageSchedule:
    """Per-message intervals on the run's clock: ``due(now)`` says which messages to send now.

    ``defaults``: msg id → default interval in seconds (None = off by default). Only these ids
    are streamable (``set_interval`` refuses others). ``request(msg_id)`` queues one extra
    instance for the next ``due`` (MAV_CMD_REQUEST_MESSAGE); requestable ids may include
    non-streamed ones (CAMERA_INFORMATION).

    A message is due when ``now ≥ next``; then ``next += interval``, or ``next = now + interval``
    when the clock jumped by more than one interval (no catch-up bursts after a pause).
    """

    #: SET_MESSAGE_INTERVAL param2 values with a special meaning
    DEFAULT_US = 0
    DISABLE_US = -1

    def __init__(self, defaults: Mapping[int, float | None] | None = None) -> None:
        self._defaults: dict[int, float | None] = dict(ReportRates().intervals() if defaults is None else defaults)
        for mid, iv in self._defaults.items():
            if iv is not None and not (math.isfinite(iv) and iv > 0):
                raise ValueError(f"MessageSchedule: default interval of message {mid} must be > 0 s or None, got {iv!r}")
        self._interval: dict[int, float | None] = dict(self._defaults)
        self._next: dict[int, float | None] = {mid: None for mid in self._defaults}
        self._requested: list[int] = []

    @property
    def streamable(self) -> frozenset[int]:
        return frozenset(self._defaults)

    def interval(self, msg_id: int) -> float | None:
        """Current interval (s) of a streamed message, None when disabled or not ours."""
        return self._interval.get(msg_id)

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: >0 µs, 0 = default, -1 = disable. False if refused."""
        if msg_id not in self._defaults or not math.isfinite(interval_us):
            return False
        if interval_us == self.DISABLE_US:
            iv = None
        elif interval_us == self.DEFAULT_US:
            iv = self._defaults[msg_id]
        elif interval_us > 0:
            iv = interval_us * 1e-6
        else:
            return False
        if iv != self._interval[msg_id]:
            log.info("message %d interval -> %s", msg_id, "off" if iv is None else f"{iv:.4f} s ({1.0 / iv:.2f} Hz)")
        self._interval[msg_id] = iv
        self._next[msg_id] = None  # restart: due at the next tick
        return True

    def request(self, msg_id: int) -> None:
        """Send one instance of ``msg_id`` at the next ``due`` (in addition to its stream)."""
        if msg_id not in self._requested:
            self._requested.append(msg_id)

    def due(self, now: float) -> list[int]:
        """Message ids to send at ``now`` (run clock, seconds), streamed ones in id order, then requests."""
        out: list[int] = []
        for mid in sorted(self._interval):
            iv = self._interval[mid]
            if iv is None:
                continue
            nxt = self._next[mid]
            if nxt is None or now >= nxt:
                out.append(mid)
                if nxt is None or now - nxt >= iv:
                    self._next[mid] = now + iv
                else:
                    self._next[mid] = nxt + iv
        for mid in self._requested:
            if mid not in out:
                out.append(mid)
        self._requested.clear()
        return out


def _str_bytes(text: str, size: int) -> bytes:
    """UTF-8, truncated and NUL-padded to exactly ``size`` bytes (uint8_t[size] fields)."""
    return text.encode()[:size].ljust(size, b"\x00")


class CameraReporter:
    """Builds the camera's outgoing messages (see the module docstring for every field).

    Messages are built with a MAVLink encoder owned by the reporter (no file); the link that sends
    them packs them with its own source ids, which must be ``identity.sysid`` / ``compid``.
    """

    def __init__(self, identity: CameraIdentity = CameraIdentity(), video_stream: VideoStreamInfo | None = None,
                 max_tracks: int | None = None) -> None:
        self.identity = identity
        self.video_stream = video_stream
        self.max_tracks = max_tracks          # None = every track (track_list); the app passes the budget
        self.mav = mavlink.MAVLink(None, srcSystem=identity.sysid, srcComponent=identity.compid)

    # -- identity ---------------------------------------------------------------------------------
    def heartbeat(self, system_status: int = mavlink.MAV_STATE_ACTIVE):
        return self.mav.heartbeat_encode(
            HEARTBEAT_TYPES[self.identity.heartbeat_type], mavlink.MAV_AUTOPILOT_INVALID, 0, 0, system_status,
        )

    def statustext(self, severity: int, text: str):
        """STATUSTEXT for the operator's screen: ``text`` UTF-8, cut to the field's 50 bytes."""
        raw = text.encode()[:50]
        while raw:                       # do not cut a multi-byte character in two
            try:
                raw.decode()
                break
            except UnicodeDecodeError:
                raw = raw[:-1]
        return self.mav.statustext_encode(int(severity), raw)

    def camera_information(self, time_boot_ms: int = 0):
        i = self.identity
        return self.mav.camera_information_encode(
            int(time_boot_ms) & 0xFFFFFFFF,
            _str_bytes(i.vendor, 32),
            _str_bytes(i.model, 32),
            int(i.firmware_version),
            _finite_or_nan(i.focal_length_mm),
            _finite_or_nan(i.sensor_size_mm[0]),
            _finite_or_nan(i.sensor_size_mm[1]),
            int(i.resolution[0]),
            int(i.resolution[1]),
            0,
            i.flags,
            0,
            _str_bytes(i.cam_definition_uri, 140),
        )

    # -- video stream -----------------------------------------------------------------------------
    def video_stream_information(self, info: VideoStreamInfo):
        """VIDEO_STREAM_INFORMATION (269) of ``info`` (RTP/UDP, H.264; see VideoStreamInfo)."""
        return self.mav.video_stream_information_encode(
            int(info.stream_id), 1, mavlink.VIDEO_STREAM_TYPE_RTPUDP, info.flags, float(info.framerate),
            int(info.resolution[0]), int(info.resolution[1]), int(info.bitrate), 0, info.hfov_field,
            _str_bytes(info.name, 32), _str_bytes(info.uri, 160), mavlink.VIDEO_STREAM_ENCODING_H264,
        )

    def video_stream_status(self, info: VideoStreamInfo):
        """VIDEO_STREAM_STATUS (270) of ``info``."""
        return self.mav.video_stream_status_encode(
            int(info.stream_id), info.flags, float(info.framerate), int(info.resolution[0]), int(info.resolution[1]),
            int(info.bitrate), 0, info.hfov_field,
        )

    # -- tracking status --------------------------------------------------------------------------
    def image_status(self, report: TargetReport | None):
        """CAMERA_TRACKING_IMAGE_STATUS for the selection (None or state 'idle' → IDLE, all NaN)."""
        if report is None or report.state == "idle":
            return self.mav.camera_tracking_image_status_encode(
                IDLE, mavlink.CAMERA_TRACKING_MODE_NONE, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN,
            )
        status = TRACKING_STATES[report.state]
        if report.state == "error":
            return self.mav.camera_tracking_image_status_encode(
                status, mavlink.CAMERA_TRACKING_MODE_NONE, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN,
            )
        tx, ty, bx, by = report.normalised_rect()
        has_rect = all(math.isfinite(v) for v in (tx, ty, bx, by))
        return self.mav.camera_tracking_image_status_encode(
            status,
            mavlink.CAMERA_TRACKING_MODE_RECTANGLE,
            mavlink.CAMERA_TRACKING_TARGET_DATA_IN_STATUS if has_rect else 0,
            NAN, NAN, NAN,   # point_x, point_y, radius: unused in rectangle mode
            tx, ty, bx, by,
        )

    def geo_status(self, report: TargetReport | None):
        """CAMERA_TRACKING_GEO_STATUS (276); IDLE with NaN fields when there is no fix."""
        geo = None if report is None or report.state in ("idle", "error") else report.geo
        if geo is None:
            status = ERROR if report is not None and report.state == "error" else IDLE
            return self.mav.camera_tracking_geo_status_encode(
                status, 0, 0, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN, NAN,
            )
        vn, ve, vd = (_finite_or_nan(v) for v in geo.vel_ned)
        return self.mav.camera_tracking_geo_status_encode(
            TRACKING_STATES[report.state],
            int(round(geo.lat_deg * 1e7)),
            int(round(geo.lon_deg * 1e7)),
            _finite_or_nan(geo.alt_amsl_m),
            _finite_or_nan(geo.h_acc_m), _finite_or_nan(geo.v_acc_m),
            vn, ve, vd, _finite_or_nan(geo.vel_acc),
            _finite_or_nan(geo.dist_m), _finite_or_nan(geo.hdg_rad), _finite_or_nan(geo.hdg_acc_rad),
        )

    # -- track list -------------------------------------------------------------------------------
    def track_list(self, tracks: Sequence[TrackEntry], image_size: tuple[int, int], frame: int, time_usec: int = 0) -> list:
        """DEBUG_FLOAT_ARRAY messages (⌈n/8⌉, at least one) carrying every track; layout in the module doc."""
        w, h = (float(v) for v in image_size)
        if not (w > 0 and h > 0):
            raise ValueError(f"track_list: image_size must be positive (width, height), got {image_size!r}")
        if self.max_tracks is not None and len(tracks) > self.max_tracks:
            def rank(t):
                return (not t.selected, -(t.score if math.isfinite(t.score) else -math.inf))

            tracks = sorted(tracks, key=rank)[:self.max_tracks]
        n = len(tracks)
        msgs = []
        for start in range(0, max(n, 1), TRACKS_PER_MESSAGE):
            data = [NAN] * _DATA_LEN
            data[0] = float(n)
            data[1] = float(start)
            for k, t in enumerate(tracks[start:start + TRACKS_PER_MESSAGE]):
                x1, y1, x2, y2 = (float(v) for v in t.xyxy_px)
                flags = TRACKING_STATES.get(t.state, ACTIVE) | (FLAG_SELECTED if t.selected else 0)
                off = _HEADER + k * len(TRACK_FIELDS)
                data[off:off + len(TRACK_FIELDS)] = [
                    float(t.track_id), (x1 + x2) / 2 / w, (y1 + y2) / 2 / h, (x2 - x1) / w, (y2 - y1) / h,
                    _finite_or_nan(t.score), float(flags),
                ]
            msgs.append(self.mav.debug_float_array_encode(
                max(0, int(time_usec)), TRACK_LIST_NAME.encode(), int(frame) & 0xFFFF, data,
            ))
        return msgs

    # -- per-tick convenience ---------------------------------------------------------------------
    def messages_for(
        self,
        msg_ids: Iterable[int],
        report: TargetReport | None = None,
        tracks: Sequence[TrackEntry] = (),
        frame: int = 0,
        time_usec: int = 0,
        time_boot_ms: int = 0,
    ) -> list:
        """Build the messages a :meth:`MessageSchedule.due` list asks for (unknown ids are logged, skipped).

        One entry of :data:`BUILDERS` per message: adding a message the camera serves is one entry
        (it then becomes requestable, :data:`REQUESTABLE`)."""
        out = []
        size = report.image_size if report is not None else self.identity.resolution
        ctx = _Context(report, tracks, size, frame, time_usec, time_boot_ms)
        for mid in msg_ids:
            build = BUILDERS.get(mid)
            built = build(self, ctx) if build is not None else None
            if built is None:
                log.debug("CameraReporter: no builder for message %d", mid)
                continue
            out.extend(built if isinstance(built, list) else [built])
        return out


@dataclass(frozen=True)
class _Context:
    """What the builders of one tick may use."""

    report: TargetReport | None
    tracks: Sequence[TrackEntry]
    image_size: tuple[int, int]
    frame: int
    time_usec: int
    time_boot_ms: int


#: message id -> builder(reporter, context) -> message or list of messages
BUILDERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: lambda r, c: r.heartbeat(),
    mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION: lambda r, c: r.camera_information(c.time_boot_ms),
    mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_IMAGE_STATUS: lambda r, c: r.image_status(c.report),
    mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS: lambda r, c: r.geo_status(c.report),
    TRACK_LIST_MSG_ID: lambda r, c: r.track_list(c.tracks, c.image_size, c.frame, c.time_usec),
    # served only while streaming (None otherwise: nothing is sent)
    mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION:
        lambda r, c: r.video_stream_information(r.video_stream) if r.video_stream is not None else None,
    mavlink.MAVLINK_MSG_ID_VIDEO_STREAM_STATUS:
        lambda r, c: r.video_stream_status(r.video_stream) if r.video_stream is not None else None,
}
#: message ids MAV_CMD_REQUEST_MESSAGE may ask for: every message with a builder but HEARTBEAT and
#: the video-stream ones, which the app adds while it streams (CommandConfig.requestable)
REQUESTABLE = tuple(mid for mid in BUILDERS
                    if mid != mavlink.MAVLINK_MSG_ID_HEARTBEAT and mid not in VIDEO_STREAM_MSG_IDS)


class OperatorNotices:
    """STATUSTEXT on state changes, not every tick: ``notify(key, text, now)`` sends once per
    ``key`` until ``clear(key)`` (the condition went away), and at most once per
    ``min_interval_s`` per key even when it flaps. ``send(severity, text)`` puts it on the link.

    Keys used by the app: 'target lost', 'telemetry stale', 'detector failing'
    (FollowSession sends its own "follow stopped: <reason>" on each stop).
    """

    def __init__(self, send, min_interval_s: float = 5.0) -> None:
        self._send = send
        self.min_interval_s = float(min_interval_s)
        self._active: set[str] = set()
        self._last: dict[str, float] = {}
        self.sent: list[tuple[float, str]] = []

    def notify(self, key: str, text: str, now: float, severity: int = mavlink.MAV_SEVERITY_WARNING) -> bool:
        if key in self._active:
            return False
        last = self._last.get(key)
        if last is not None and 0.0 <= now - last < self.min_interval_s:
            return False
        self._active.add(key)
        self._last[key] = now
        log.warning("operator: %s", text)
        self.sent.append((now, text))
        self._send(severity, text)
        return True

    def clear(self, key: str) -> None:
        self._active.discard(key)


def pack(msg, mav=None) -> bytes:
    """Wire bytes of ``msg`` packed by ``mav`` (a ``mavlink.MAVLink``; its source ids and signing)."""
    if mav is None:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=mavlink.MAV_COMP_ID_CAMERA)
    return bytes(msg.pack(mav))


@dataclass(frozen=True)
class DecodedTrack:
    track_id: int
    cx: float
    cy: float
    w: float
    h: float
    score: float
    flags: int

    @property
    def coasting(self) -> bool:
        return bool(self.flags & COASTING)

    @property
    def selected(self) -> bool:
        return bool(self.flags & FLAG_SELECTED)


@dataclass
class _Frame:
    total: int
    tracks: dict = field(default_factory=dict)


def decode_track_list(msgs: Iterable) -> dict[int, list[DecodedTrack]]:
    """DEBUG_FLOAT_ARRAY messages named ``TRACK_LIST_NAME`` → {array_id (frame mod 65536): tracks}.

    Other DEBUG_FLOAT_ARRAY names and other message types are skipped.
    """
    frames: dict[int, _Frame] = {}
    for m in msgs:
        if m.get_type() != "DEBUG_FLOAT_ARRAY":
            continue
        name = m.name.decode(errors="replace") if isinstance(m.name, bytes) else m.name
        if name.rstrip("\x00") != TRACK_LIST_NAME:
            continue
        d = list(m.data)
        fr = frames.setdefault(m.array_id, _Frame(int(d[0])))
        fr.total = int(d[0])
        start = int(d[1])
        for k in range(TRACKS_PER_MESSAGE):
            off = _HEADER + k * len(TRACK_FIELDS)
            vals = d[off:off + len(TRACK_FIELDS)]
            if start + k >= fr.total or math.isnan(vals[0]):
                break
            fr.tracks[start + k] = DecodedTrack(int(vals[0]), *vals[1:6], int(vals[6]))
    return {fid: [fr.tracks[i] for i in sorted(fr.tracks)] for fid, fr in frames.items()}
