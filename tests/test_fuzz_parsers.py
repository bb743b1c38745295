"""Property-based tests (hypothesis) on every parser: random, near-valid and hostile input never
crashes them; they return a result or raise their documented error type, naming the file.

    MOT / VisDrone / UAVDT readers, frames.csv         dmtrack.formats.FormatError
    camera.yaml                                        dmtrack.geometry.camera.CameraConfigError
    tracker config / detector config (YAML)            dmtrack.config.ConfigError
    MAVLink connection strings                         mav.connection.LinkURLError
    MAVLink bytes (a tlog / a datagram)                nothing escapes the parser: BAD_DATA or messages
    motion weights files                               dmtrack.motion.weights_file.WeightsError
"""
from __future__ import annotations

import math
import string
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from companion.detectors.config import load_detector_config
from companion.sources.frames_csv import read_frames_csv
from dmtrack.config import ConfigError, load_tracker_config
from dmtrack.formats import FormatError
from dmtrack.formats.mot import read_mot_detections, read_mot_results
from dmtrack.formats.uavdt import read_uavdt
from dmtrack.formats.visdrone import read_visdrone
from dmtrack.geometry.camera import CameraConfigError, load_camera_yaml
from mav.connection import LinkURLError, parse_url

FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))

numbers = st.one_of(st.integers(-5, 2000).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.sampled_from(["", " ", "nan", "inf", "-inf", "1e400", "0x10", "1_000", "--1", "1,5", "٣", "NaN"]))
junk = st.text(alphabet=string.printable + "\x00\ufeff\u2028é", max_size=12)
field = st.one_of(numbers, junk)


@st.composite
def table_text(draw, columns: int) -> str:
    rows = []
    for _ in range(draw(st.integers(0, 6))):
        n = draw(st.sampled_from([columns, columns, columns - 1, columns + 1, 1, 7, 9, 10]))
        rows.append(",".join(draw(field) for _ in range(max(n, 1))))
    sep = draw(st.sampled_from(["\n", "\r\n", "\n\n", "\r"]))
    return sep.join(rows) + draw(st.sampled_from(["", "\n", ",", "\x00"]))


def _write(tmp: Path, name: str, text) -> Path:
    p = tmp / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text, encoding="utf-8", errors="surrogateescape")
    return p


READERS = [(read_mot_detections, 10), (read_mot_results, 10), (read_visdrone, 10), (read_uavdt, 9)]


@pytest.mark.parametrize("reader, columns", READERS, ids=lambda r: getattr(r, "__name__", str(r)))
@FUZZ
@given(data=st.data())
def test_table_readers_return_or_raise_format_error(tmp_path_factory, reader, columns, data):
    text = data.draw(st.one_of(table_text(columns), st.binary(max_size=64)))
    p = _write(tmp_path_factory.mktemp("f"), "x.txt", text)
    for skip in (False, True):
        try:
            t = reader(p, skip_bad_lines=skip)
        except FormatError as exc:
            assert str(p) in str(exc) and not skip or str(p) in str(exc)
            continue
        assert np.all(np.isfinite(t.xyxy)) if len(t) else True
        assert len(t.frame) == len(t)


@FUZZ
@given(text=st.one_of(table_text(2), st.binary(max_size=48),
                      st.lists(st.tuples(st.integers(-3, 5), st.floats(allow_nan=True, allow_infinity=True)), max_size=5)
                      .map(lambda rows: "frame,unix_time\n" + "".join(f"{a},{b!r}\n" for a, b in rows))))
def test_frames_csv_returns_or_raises_format_error(tmp_path_factory, text):
    p = _write(tmp_path_factory.mktemp("f"), "frames.csv", text)
    try:
        times = read_frames_csv(p)
    except FormatError as exc:
        assert str(p) in str(exc)
        return
    assert np.all(np.isfinite(times)) and len(times) >= 1


VALID_CAMERA = {"width": 1280, "height": 720, "fx": 1000.0, "fy": 1000.0, "cx": 640.0, "cy": 360.0,
                "mount": {"roll": 0.0, "pitch": -90.0, "yaw": 0.0}, "latency_s": 0.02, "dist": [0, 0, 0, 0, 0]}
yaml_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
              st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=6,
)


@st.composite
def mutated(draw, base: dict) -> dict:
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["set", "del", "add", "nested"]))
        key = draw(st.sampled_from(sorted(d) or ["x"]))
        if op == "set":
            d[key] = draw(yaml_values)
        elif op == "del":
            d.pop(key, None)
        elif op == "add":
            d[draw(st.text(max_size=6))] = draw(yaml_values)
        elif isinstance(d.get(key), dict) and d[key]:
            d[key][draw(st.sampled_from(sorted(d[key])))] = draw(yaml_values)
    return d


def _dump(obj) -> str:
    try:
        return yaml.safe_dump(obj)
    except yaml.YAMLError:
        return "x: ["


@FUZZ
@given(doc=st.one_of(mutated(VALID_CAMERA), yaml_values.map(_dump), junk, st.binary(max_size=40)))
def test_camera_yaml_returns_or_raises_camera_config_error(tmp_path_factory, doc):
    text = doc if isinstance(doc, (str, bytes)) else _dump(doc)
    p = _write(tmp_path_factory.mktemp("c"), "camera.yaml", text)
    try:
        cam = load_camera_yaml(p)
    except CameraConfigError as exc:
        assert str(p) in str(exc) or "camera" in str(exc).lower()
        return
    assert cam.width > 0 and cam.height > 0 and math.isfinite(cam.fx) and cam.fx > 0
    assert np.all(np.isfinite(cam.K))


def _tracker_doc():
    from dataclasses import fields

    from dmtrack.config import TrackerConfig

    return {f.name: getattr(TrackerConfig(), f.name) for f in fields(TrackerConfig)
            if isinstance(getattr(TrackerConfig(), f.name), (int, float, str, bool))}


@FUZZ
@given(data=st.data())
def test_tracker_config_returns_or_raises_config_error(tmp_path_factory, data):
    doc = data.draw(st.one_of(mutated(_tracker_doc()), yaml_values.map(_dump), junk))
    text = doc if isinstance(doc, str) else _dump(doc)
    p = _write(tmp_path_factory.mktemp("t"), "tracker.yaml", text)
    try:
        load_tracker_config(p)
    except ConfigError as exc:
        assert str(p) in str(exc) or "tracker" in str(exc).lower()


@FUZZ
@given(doc=st.one_of(yaml_values.map(lambda v: _dump({"motion": v})), yaml_values.map(lambda v: _dump({"onnx": v})),
                     yaml_values.map(_dump), junk))
def test_detector_config_returns_or_raises_config_error(tmp_path_factory, doc):
    p = _write(tmp_path_factory.mktemp("d"), "detector.yaml", doc)
    try:
        load_detector_config(p)
    except ConfigError:
        pass


url_parts = st.sampled_from(["udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin", "file", "serial", "/dev/ttyACM0",
                             "COM3", "", "x.tlog", "rtsp", "UDP", "/dev/", "\\\\.\\COM9"])


@FUZZ
@given(url=st.one_of(st.text(max_size=30), st.builds(lambda a, b, c: f"{a}:{b}{c}", url_parts, st.text(max_size=12),
                                                     st.sampled_from(["", ":14550", ":0", ":65536", ":-1", ",57600", ",", ",x", ",0"]))),
       baud=st.integers(1, 10**7))
def test_mavlink_url_parser_returns_or_raises_link_url_error(url, baud):
    try:
        spec = parse_url(url, baud)
    except LinkURLError as exc:
        assert repr(url.strip()) in str(exc) or repr(url) in str(exc)
        return
    assert spec.kind in ("udpin", "udpout", "udpbcast", "tcp", "tcpin", "serial", "tlog")
    if spec.kind == "serial":
        assert spec.baud and spec.baud > 0


@FUZZ
@given(blob=st.binary(max_size=300), seed=st.integers(0, 2**16))
def test_mavlink_bytes_never_escape_the_parser(blob, seed):
    """Random bytes, and valid packets with random bytes flipped, through the parser the link and
    the telemetry store use (robust parsing): messages or BAD_DATA, never an exception."""
    from mav._pymavlink import mavlink
    from mav.telemetry import TelemetryStore

    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = b"".join(bytes(m.pack(enc)) for m in (enc.heartbeat_encode(2, 3, 128, 4, 4, 3),
                                                  enc.attitude_encode(1000, 0.1, 0.2, 0.3, 0, 0, 0),
                                                  enc.system_time_encode(1767225600 * 10**6, 1000)))
    rng = np.random.default_rng(seed)
    flipped = bytearray(good)
    for i in rng.integers(0, len(flipped), 3):
        flipped[i] ^= int(rng.integers(1, 256))
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    store = TelemetryStore()
    for data in (blob, bytes(flipped), blob + good):
        for m in parser.parse_buffer(data) or []:
            store.handle(m, recv_unix=1767225600.0)
    store.pose_at(1767225600.0)
    store.summary()


@pytest.mark.parametrize("case", ["random_bytes", "other_version", "other_format", "truncated", "wrong_shapes"])
def test_weights_files_raise_weights_error(tmp_path, case):
    torch = pytest.importorskip("torch")
    from dmtrack.motion import weights_file as wf

    src = wf.shipped_weights("deform")
    p = tmp_path / "w.pt"
    if case == "random_bytes":
        p.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)))
    elif case == "truncated":
        p.write_bytes(src.read_bytes()[:2000])
    else:
        blob = torch.load(str(src), map_location="cpu", weights_only=True)
        if case == "other_version":
            blob["format_version"] = wf.FORMAT_VERSION + 1
        elif case == "other_format":
            blob["format"] = "someone-elses-model"
        else:
            k = next(iter(blob["state_dict"]))
            blob["state_dict"][k] = torch.zeros(3, 3, 3)
        torch.save(blob, str(p))
    with pytest.raises(wf.WeightsError, match=str(p).replace(".", r"\.")):
        wf.load_weights(p)


def test_tracker_config_binary_file_raises_config_error(tmp_path):
    p = _write(tmp_path, "tracker.yaml", b"\x80\xff tracker")
    with pytest.raises(ConfigError, match="tracker.yaml"):
        load_tracker_config(p)


def test_detector_config_binary_file_raises_config_error(tmp_path):
    p = _write(tmp_path, "detector.yaml", b"\x80\xff motion")
    with pytest.raises(ConfigError, match="detector.yaml"):
        load_detector_config(p)


def test_binary_camera_yaml_and_frames_csv_raise_their_errors(tmp_path):
    """Found by the fuzzing above (fixed): both raised a bare UnicodeDecodeError."""
    with pytest.raises(CameraConfigError, match="UTF-8"):
        load_camera_yaml(_write(tmp_path, "camera.yaml", b"width: 1\n\x80"))
    with pytest.raises(FormatError, match="frames.csv"):
        read_frames_csv(_write(tmp_path, "frames.csv", b"frame,unix_time\n1,\xff\n"))
