"""Process-level fuzzing of every input file through the programs' real entry points (issue 18).

Used by ``tests/test_fuzz_inputs.py`` (CI profile) and ``bench/fuzz_inputs.py`` (bench profile).

A *reader* is one kind of input file (tlog, ULog, mp4, frames.csv, camera.yaml, ...) with a valid
seed file and the command lines that read it (``dmtrack-companion``, ``dmtrack track`` / ``eval`` /
``train``, ``dmtrack-sim``). Hypothesis draws a mutation of the seed (truncation at a record
boundary or inside a record, flipped bytes, duplicated / reordered / dropped records, random
bytes, and for YAML wrong types and units) and one of the reader's command lines; the program's
``main(argv)`` runs in-process (stderr and stdout captured, a fresh logging set-up each run as a
new process would have, SIGALRM bounding the time), and a few runs per reader are true
subprocesses (``python -m ...``).

The contract every run is checked against (:func:`violations`), i.e. what a user sees:

* exit status 0, or exit status 2 with exactly one ``error:`` line, naming the fuzzed file;
* never a traceback, never another exit status, never longer than ``timeout_s`` (a hang);
* exit 0: the run's outputs are there (summary.json, the results file, the weights, meta.json);
  exit 2: no output presented as complete is left behind (it is removed, or never written).

Records (the boundaries mutations cut at): tlog = 8-byte stamp + one MAVLink v1/v2 packet;
ULog = the 16-byte header, then (uint16 size, uint8 type, payload) messages; mp4 = top-level
boxes (and the boxes inside moov); mkv = EBML elements (top level and inside the Segment);
ONNX = top-level protobuf fields; weights (.pt = zip) = local file entries (``PK\\x03\\x04``);
text files = lines.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import logging
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import yaml
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "companion" / "data" / "demo"
SHARED = ROOT.parent / "shared" / "data"
SEED_FRAMES = 5  # frames in the seed recording: enough for every reader, cheap per run

PROGRAMS = {  # program -> (module whose main(argv) it runs, prefix of its error line)
    "dmtrack-companion": "companion.app_cli",
    "dmtrack": "companion.cli.main",
    "dmtrack-sim": "companion.sim.cli",
}


# --------------------------------------------------------------------------------------- records
def tlog_records(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of each tlog record: 8-byte stamp + MAVLink v1 (0xFE) / v2 (0xFD) packet."""
    out, i = [], 0
    while i + 10 <= len(data):
        magic, plen = data[i + 8], data[i + 9]
        if magic == 0xFE:
            n = 8 + plen + 8
        elif magic == 0xFD and i + 11 <= len(data):
            n = 8 + plen + 12 + (13 if data[i + 10] & 1 else 0)
        else:
            break
        out.append((i, min(i + n, len(data))))
        i += n
    return out


def ulog_records(data: bytes) -> list[tuple[int, int]]:
    out, i = [(0, 16)], 16
    while i + 3 <= len(data):
        n = 3 + struct.unpack_from("<H", data, i)[0]
        out.append((i, min(i + n, len(data))))
        i += n
    return out


def _boxes(data: bytes, start: int, end: int) -> list[tuple[int, int, bytes]]:
    out, i = [], start
    while i + 8 <= end:
        size, kind = struct.unpack_from(">I4s", data, i)
        if size == 1 and i + 16 <= end:
            size = struct.unpack_from(">Q", data, i + 8)[0]
        elif size == 0:
            size = end - i
        if size < 8:
            break
        out.append((i, min(i + size, end), kind))
        i += size
    return out


def mp4_records(data: bytes) -> list[tuple[int, int]]:
    top = _boxes(data, 0, len(data))
    out = [(a, b) for a, b, _ in top]
    for a, b, kind in top:
        if kind == b"moov":
            out += [(x, y) for x, y, _ in _boxes(data, a + 8, b)]
    return sorted(set(out))


def _vint(data: bytes, i: int, keep_marker: bool) -> tuple[int, int]:
    first = data[i]
    n = 1
    while n <= 8 and not first & (0x80 >> (n - 1)):
        n += 1
    if n > 8 or i + n > len(data):
        raise ValueError("bad vint")
    v = first if keep_marker else first & (0xFF >> n)
    for b in data[i + 1:i + n]:
        v = (v << 8) | b
    return v, n


def mkv_records(data: bytes) -> list[tuple[int, int]]:
    """EBML elements at the top level and inside the Segment (clusters, cues, tracks...)."""
    out = []

    def walk(i: int, end: int, depth: int) -> None:
        while i < end:
            try:
                eid, a = _vint(data, i, True)
                size, b = _vint(data, i + a, False)
            except (ValueError, IndexError):
                return
            body = i + a + b
            stop = end if size == (1 << (7 * b)) - 1 else min(body + size, end)  # unknown size: to the end
            out.append((i, stop))
            if depth == 0 and eid == 0x18538067:  # Segment
                walk(body, stop, 1)
            i = stop

    walk(0, len(data), 0)
    return out


def protobuf_records(data: bytes) -> list[tuple[int, int]]:
    out, i = [], 0

    def varint(j: int) -> tuple[int, int]:
        v = s = 0
        while True:
            b = data[j]
            v |= (b & 0x7F) << s
            j += 1
            s += 7
            if not b & 0x80:
                return v, j

    try:
        while i < len(data):
            tag, j = varint(i)
            wire = tag & 7
            if wire == 0:
                _, j = varint(j)
            elif wire == 2:
                n, j = varint(j)
                j += n
            elif wire == 1:
                j += 8
            elif wire == 5:
                j += 4
            else:
                break
            out.append((i, min(j, len(data))))
            i = j
    except IndexError:
        pass
    return out


def zip_records(data: bytes) -> list[tuple[int, int]]:
    marks = [i for i in range(len(data) - 3) if data[i:i + 4] in (b"PK\x03\x04", b"PK\x01\x02", b"PK\x05\x06")]
    return list(zip(marks, marks[1:] + [len(data)]))


def line_records(data: bytes) -> list[tuple[int, int]]:
    out, i = [], 0
    while i < len(data):
        j = data.find(b"\n", i)
        j = len(data) if j < 0 else j + 1
        out.append((i, j))
        i = j
    return out


RECORDS = {"tlog": tlog_records, "ulog": ulog_records, "mp4": mp4_records, "mkv": mkv_records,
           "onnx": protobuf_records, "zip": zip_records, "text": line_records, "yaml": line_records,
           "raw": lambda d: [(i, min(i + 4096, len(d))) for i in range(0, len(d), 4096)]}


# ------------------------------------------------------------------------------------- mutations
BYTE_OPS = ("truncate_boundary", "truncate_inside", "flip", "flip_header", "duplicate", "reorder", "drop",
            "insert_random", "random", "zeros", "empty", "splice_self")
TEXT_OPS = ("field_junk", "field_number", "delimiter", "bom_crlf", "non_utf8")
YAML_OPS = ("yaml_type", "yaml_unit", "yaml_delete", "yaml_unknown", "yaml_nested")

JUNK_FIELDS = ["", " ", "nan", "NaN", "inf", "-inf", "1e400", "-1", "0", "-0", "1e12", "-1e12", "0x10", "1_000",
               "--1", "1,5", "\u0663", "abc", "\x00", "\ufeff1", "1.5.2", "9" * 40, "true", "null", "'", "\"", "[]"]
YAML_WRONG = [None, True, False, "", "abc", "90 deg", "1e3 ms", "-5", [], [1, 2, 3], {}, {"a": 1}, -1, 0, -1e9, 1e9,
              10**30, float("nan"), float("inf"), float("-inf"), 0.5, 3, "auto", [[1]], "\x00", "é" * 3]
UNIT_SCALE = [1e-3, 1e3, 57.29577951308232, 0.017453292519943295, -1.0, 1e6, 0.0, 100.0]


@st.composite
def mutated_bytes(draw, seed: bytes, kind: str) -> tuple[str, bytes]:
    """(operation, mutated bytes) of the seed file; records from RECORDS[kind]."""
    ops = BYTE_OPS + (TEXT_OPS if kind in ("text", "yaml") else ()) + (YAML_OPS if kind == "yaml" else ())
    op = draw(st.sampled_from(ops))
    recs = RECORDS[kind](seed) or [(0, len(seed))]
    n = len(recs)
    if op == "truncate_boundary":
        return op, seed[:recs[draw(st.integers(0, n - 1))][0]]
    if op == "truncate_inside":
        a, b = recs[draw(st.integers(0, n - 1))]
        return op, seed[:draw(st.integers(a + 1, max(a + 1, b - 1)))] if b > a + 1 else seed[:a]
    if op in ("flip", "flip_header"):
        out = bytearray(seed)
        for _ in range(draw(st.integers(1, 8))):
            if op == "flip":
                i = draw(st.integers(0, max(len(out) - 1, 0)))
            else:
                a, b = recs[draw(st.integers(0, n - 1))]
                i = draw(st.integers(a, min(a + 19, max(a, b - 1))))
            if i < len(out):
                out[i] ^= draw(st.integers(1, 255))
        return op, bytes(out)
    if op == "duplicate":
        a, b = recs[draw(st.integers(0, n - 1))]
        return op, seed[:b] + seed[a:b] * draw(st.integers(1, 3)) + seed[b:]
    if op == "reorder":
        i, j = sorted((draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))))
        parts = [seed[a:b] for a, b in recs]
        parts[i], parts[j] = parts[j], parts[i]
        return op, seed[:recs[0][0]] + b"".join(parts) + seed[recs[-1][1]:]
    if op == "drop":
        a, b = recs[draw(st.integers(0, n - 1))]
        return op, seed[:a] + seed[b:]
    if op == "insert_random":
        at = recs[draw(st.integers(0, n - 1))][draw(st.integers(0, 1))]
        return op, seed[:at] + draw(st.binary(min_size=1, max_size=64)) + seed[at:]
    if op == "random":
        return op, draw(st.binary(min_size=1, max_size=256)) * draw(st.sampled_from([1, 1, 20]))
    if op == "zeros":
        return op, bytes(draw(st.sampled_from([1, 16, 100, len(seed)])))
    if op == "empty":
        return op, b""
    if op == "splice_self":  # the head of the file glued to a later part of itself
        cut, back = draw(st.integers(0, len(seed))), draw(st.integers(0, len(seed)))
        return op, seed[:cut] + seed[back:]
    if op in TEXT_OPS:
        return op, _text_op(draw, op, seed)
    return op, _yaml_op(draw, op, seed)


def _text_op(draw, op: str, seed: bytes) -> bytes:
    text = seed.decode("utf-8", "replace")
    lines = text.split("\n")
    k = draw(st.integers(0, max(len(lines) - 1, 0)))
    if op in ("field_junk", "field_number"):
        sep = "," if "," in lines[k] else (":" if ":" in lines[k] else " ")
        cells = lines[k].split(sep)
        c = draw(st.integers(0, len(cells) - 1))
        if op == "field_junk":
            cells[c] = draw(st.sampled_from(JUNK_FIELDS))
        else:
            try:
                cells[c] = repr(float(cells[c]) * draw(st.sampled_from(UNIT_SCALE + [1e300])))
            except ValueError:
                cells[c] = draw(st.sampled_from(["1e308", "-1e308", "nan"]))
        lines[k] = sep.join(cells)
        return "\n".join(lines).encode("utf-8", "surrogateescape")
    if op == "delimiter":
        return text.replace(",", draw(st.sampled_from([";", "\t", " ", ",,", ""]))).encode()
    if op == "bom_crlf":
        return draw(st.sampled_from([b"\xef\xbb\xbf", b""])) + text.replace("\n", draw(st.sampled_from(["\r\n", "\r", "\n\n"]))).encode()
    out = bytearray(seed)  # non_utf8
    at = draw(st.integers(0, len(out)))
    out[at:at] = draw(st.sampled_from([b"\xff\xfe", b"\xc3", b"\x80\x80", b"\xed\xa0\x80"]))
    return bytes(out)


def _yaml_op(draw, op: str, seed: bytes) -> bytes:
    doc = yaml.safe_load(seed.decode())
    if not isinstance(doc, dict) or not doc:
        return seed
    d = _copy(doc)
    key = draw(st.sampled_from(sorted(d, key=str)))
    if op == "yaml_nested":
        subs = [k for k, v in d.items() if isinstance(v, dict) and v]
        if subs:
            key = draw(st.sampled_from(sorted(subs)))
            inner = d[key]
            sub = draw(st.sampled_from(sorted(inner, key=str)))
            inner[sub] = draw(st.sampled_from(YAML_WRONG))
        else:
            d[key] = {"x": d[key]}
    elif op == "yaml_type":
        d[key] = draw(st.sampled_from(YAML_WRONG))
    elif op == "yaml_unit":
        v = d[key]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            scale = draw(st.sampled_from(UNIT_SCALE))
            d[key] = draw(st.sampled_from([v * scale, f"{v} {draw(st.sampled_from(['deg', 'rad', 'ms', 's', 'px', 'Hz', '%']))}"]))
        elif isinstance(v, (list, dict)):
            d[key] = draw(st.sampled_from([v, [v], str(v), len(v)]))
        else:
            d[key] = draw(st.sampled_from(YAML_WRONG))
    elif op == "yaml_delete":
        for _ in range(draw(st.integers(1, 3))):
            if d:
                d.pop(draw(st.sampled_from(sorted(d, key=str))), None)
    else:
        d[draw(st.sampled_from(["typo_" + str(key), "", "1", "mount", "Width"]))] = draw(st.sampled_from(YAML_WRONG))
    try:
        return yaml.safe_dump(d, allow_unicode=True).encode("utf-8", "surrogatepass")
    except (yaml.YAMLError, UnicodeEncodeError):
        return seed[: len(seed) // 2]


def _copy(v):
    if isinstance(v, dict):
        return {k: _copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_copy(x) for x in v]
    return v


# ------------------------------------------------------------------------------------ the seeds
@dataclass
class Seeds:
    """The valid seed recording (SEED_FRAMES frames of the bundled demo) and the derived files."""

    root: Path
    files: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> Path:
        return self.files[name]

    @classmethod
    def load(cls, root: Path) -> "Seeds":
        """The seeds build_seeds wrote under root (for worker processes)."""
        return cls(Path(root), {p.name: p for p in Path(root).iterdir() if p.is_file()})


def _first_frames_text(src: Path, dst: Path, frames: int, header: bool = False) -> None:
    keep = []
    for i, line in enumerate(src.read_text().splitlines()):
        if header and i == 0:
            keep.append(line)
            continue
        if line.strip() and int(float(line.split(",")[0])) <= frames:
            keep.append(line)
    dst.write_text("\n".join(keep) + "\n")


def _video(src: Path, dst: Path, fmt: str, frames: int) -> None:
    import av

    with av.open(str(src)) as inp, av.open(str(dst), "w", format=fmt) as out:
        s_in = inp.streams.video[0]
        s = out.add_stream("libx264" if fmt != "mpeg4" else "mpeg4", rate=30)
        s.width, s.height, s.pix_fmt = s_in.codec_context.width, s_in.codec_context.height, "yuv420p"
        s.options = {"preset": "ultrafast", "g": "3"}
        for i, fr in enumerate(inp.decode(s_in)):
            if i >= frames:
                break
            for p in s.encode(fr.reformat(format="yuv420p")):
                out.mux(p)
        for p in s.encode():
            out.mux(p)


def _onnx_model(dst: Path) -> None:
    """A YOLOX-shaped model for the default onnx config: (1, 3, 640, 640) -> (1, 8400, 6), no box."""
    import numpy as np
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    n = sum((640 // s) ** 2 for s in (8, 16, 32))
    row = numpy_helper.from_array(np.array([[[0, 0, 0, 0, 0.01, 0.01]]], np.float32), "row")
    shape = numpy_helper.from_array(np.array([1, n, 6], np.int64), "shape")
    zero = numpy_helper.from_array(np.array(0.0, np.float32), "zero")
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("Add", ["row", "z"], ["r"]),
             helper.make_node("Expand", ["r", "shape"], ["output"])]
    graph = helper.make_graph(nodes, "fuzz", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 640, 640])],
                              [helper.make_tensor_value_info("output", TensorProto.FLOAT, [1, n, 6])], [row, shape, zero])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(dst))


def _cut_tlog(src: Path, dst: Path, until: float) -> None:
    data = src.read_bytes()
    end = 0
    for a, b in tlog_records(data):
        if struct.unpack_from(">Q", data, a)[0] * 1e-6 > until:
            break
        end = b
    dst.write_bytes(data[:end])


def _cut_ulog(src: Path, dst: Path, size: int) -> None:
    data = src.read_bytes()
    end = 16
    for a, b in ulog_records(data)[1:]:
        if b > size:
            break
        end = b
    dst.write_bytes(data[:end])


def build_seeds(root: Path) -> Seeds:
    """Write the seed files under root (a few seconds: the videos are re-encoded)."""
    root.mkdir(parents=True, exist_ok=True)
    s = Seeds(root)
    f = s.files
    for name in ("camera.yaml",):
        f[name] = root / name
        shutil.copyfile(DEMO / name, f[name])
    f["frames.csv"] = root / "frames.csv"
    _first_frames_text(DEMO / "frames.csv", f["frames.csv"], SEED_FRAMES, header=True)
    for name, src in (("det.txt", DEMO / "det.txt"), ("gt.txt", DEMO / "gt" / "gt.txt"),
                      ("visdrone.txt", DEMO / "gt_visdrone.txt")):
        f[name] = root / name
        _first_frames_text(src, f[name], SEED_FRAMES)
    f["uavdt_gt.txt"] = root / "uavdt_gt.txt"   # UAVDT layout from the MOT gt: frame,id,x,y,w,h,oov,occ,cat
    rows = [line.split(",") for line in f["gt.txt"].read_text().splitlines()]
    f["uavdt_gt.txt"].write_text("".join(f"{r[0]},{r[1]},{r[2]},{r[3]},{r[4]},{r[5]},1,1,1\n" for r in rows))
    last = float(f["frames.csv"].read_text().splitlines()[-1].split(",")[1])
    f["flight.tlog"] = root / "flight.tlog"
    _cut_tlog(DEMO / "flight.tlog", f["flight.tlog"], last + 0.2)
    f["video.mp4"] = root / "video.mp4"
    _video(DEMO / "video.mp4", f["video.mp4"], "mp4", SEED_FRAMES)
    f["video.mkv"] = root / "video.mkv"
    _video(DEMO / "video.mp4", f["video.mkv"], "matroska", SEED_FRAMES)
    f["video.h264"] = root / "video.h264"
    _video(DEMO / "video.mp4", f["video.h264"], "h264", SEED_FRAMES)
    f["kalman.yaml"] = root / "kalman.yaml"     # the light tracker the other readers run with
    f["kalman.yaml"].write_text("motion: kalman\nfusion: none\nassoc: iou\n")
    f["tracker.yaml"] = root / "tracker.yaml"
    shutil.copyfile(ROOT / "configs" / "tracker.yaml", f["tracker.yaml"])
    f["light.yaml"] = root / "light.yaml"         # the companion runs of the other readers: no smoothing
    f["light.yaml"].write_text("telemetry:\n" + "".join(f"  smooth_{k}: false\n" for k in ("attitude", "rates", "position", "gimbal")))
    f["companion.yaml"] = root / "companion.yaml"
    shutil.copyfile(ROOT / "configs" / "mavlink.yaml", f["companion.yaml"])
    f["train.yaml"] = root / "train.yaml"
    f["train.yaml"].write_text(
        # observed: false — the gt readers are fuzzed alone, without the det.txt the shipped recipe pairs
        (ROOT / "dmtrack" / "weights" / "train.yaml").read_text().replace("observed: true", "observed: false")
        + "model:\n  predictor: lstm\n  history_length: 4\n  d_model: 8\n  lstm_layers: 1\n")
    f["deform.pt"] = root / "deform.pt"
    shutil.copyfile(ROOT / "dmtrack" / "weights" / "deform.pt", f["deform.pt"])
    f["signing.key"] = root / "signing.key"
    f["signing.key"].write_text("0123456789abcdef" * 4 + "\n")
    f["seqinfo.ini"] = root / "seqinfo.ini"
    f["seqinfo.ini"].write_text(f"[Sequence]\nname=demo\nframeRate=30\nseqLength={SEED_FRAMES}\nimWidth=640\nimHeight=360\n")
    with contextlib.suppress(ImportError):
        f["model.onnx"] = root / "model.onnx"
        _onnx_model(f["model.onnx"])
    ulg = SHARED / "ulog" / "px4_cubeorange_real.ulg"
    if ulg.is_file():
        f["flight.ulg"] = root / "flight.ulg"
        _cut_ulog(ulg, f["flight.ulg"], 160_000)
    # valid results for eval (MOT and VisDrone layouts): the gt itself, as a tracker's output
    f["res.txt"] = root / "res.txt"
    shutil.copyfile(f["gt.txt"], f["res.txt"])
    f["res_visdrone.txt"] = root / "res_visdrone.txt"
    shutil.copyfile(f["visdrone.txt"], f["res_visdrone.txt"])
    return s


# ------------------------------------------------------------------------------- the entry points
@dataclass(frozen=True)
class Entry:
    """One command line that reads the fuzzed file.

    program   key of PROGRAMS
    argv      (fuzzed path, seeds, out dir) -> argv (without the program name)
    produces  (out dir) -> the files a successful run leaves (checked present on 0, absent on 2)
    marked    (out dir) -> True when the outputs a failed run left say that it failed
    """

    program: str
    argv: Callable
    produces: Callable
    marked: Callable = lambda out: False


def _summary_marked_failed(out: Path) -> bool:
    try:
        return json.loads((out / "run" / "summary.json").read_text()).get("completed") is False
    except (OSError, ValueError):
        return False


def _companion(**swap):
    """dmtrack-companion on the seed recording, one input replaced by the fuzzed file."""
    def argv(p, s, out):
        a = {"--mav": s["flight.tlog"], "--video": s["video.mp4"], "--frame-times": s["frames.csv"],
             "--camera": s["camera.yaml"], "--detector": f"dets:{s['det.txt']}", "--tracker-config": s["kalman.yaml"],
             "--config": None if "--mav" in swap else s["light.yaml"]}
        for k, v in swap.items():
            a[k] = v.format(p=p) if isinstance(v, str) else v(p, s)
        flat = [str(x) for k, v in a.items() if v is not None for x in (k, v)]
        return flat + ["--out", str(out / "run"), "--no-annotate", "--latency", "0", "--max-frames", str(SEED_FRAMES)]
    return Entry("dmtrack-companion", argv, lambda out: [out / "run" / "summary.json", out / "run" / "tracks.txt"],
                 _summary_marked_failed)


def _track(extra=lambda p, s: [], dets=lambda p, s: s["det.txt"], config=True):
    def argv(p, s, out):
        cfg = ["--config", str(s["kalman.yaml"])] if config else []
        return ["track", str(dets(p, s)), "--out", str(out / "res.txt")] + cfg + [str(x) for x in extra(p, s)]
    return Entry("dmtrack", argv, lambda out: [out / "res.txt"])


def _eval(gt=lambda p, s: s["gt.txt"], res=lambda p, s: s["res.txt"], fmt="mot"):
    return Entry("dmtrack", lambda p, s, out: ["eval", "--gt", str(gt(p, s)), "--res", str(res(p, s)), "--format", fmt],
                 lambda out: [])


def _train(data, extra=lambda p, s: []):
    def argv(p, s, out):
        return (["train", "--data", data(p, s), "--out", str(out / "w.pt"), "--epochs", "1", "--max-windows", "16",
                 "--batch-size", "8", "--no-progress", "--device", "cpu"]
                + (["--config", str(s["train.yaml"])] if not extra(p, s) else []) + [str(x) for x in extra(p, s)])
    return Entry("dmtrack", argv, lambda out: [out / "w.pt"])


def _sim(log_arg):
    def argv(p, s, out):
        return ["--preset", "hover", "--frames", "5", "--no-video", "--out", str(out / "sim"),
                "--attitude-from", str(log_arg(p, s))]
    return Entry("dmtrack-sim", argv, lambda out: [out / "sim" / "meta.json"])


def _seqinfo_dets(p, s):
    """seqinfo.ini is read beside the detections: put a copy of det.txt next to the fuzzed file."""
    d = p.parent / "det.txt"
    if not d.exists():
        shutil.copyfile(s["det.txt"], d)
    return d


@dataclass(frozen=True)
class Reader:
    """One kind of input file: its seed, how its records are cut, the command lines reading it.

    entries   [(weight, Entry)]: the share of the runs each command line gets
    filename  the fuzzed file's name (the error line must name it)
    """

    name: str
    seed: str
    kind: str
    filename: str
    entries: tuple

    def available(self, seeds: Seeds) -> bool:
        return self.seed in seeds.files


READERS = (
    Reader("tlog", "flight.tlog", "tlog", "fz-flight.tlog", (
        (6, _companion(**{"--mav": "{p}"})),
        (2, _track(lambda p, s: ["--tlog", p, "--camera", s["camera.yaml"], "--frame-times", s["frames.csv"],
                                 "--latency", "0", "--cmc", "telemetry"])),
        (2, _sim(lambda p, s: p)))),
    Reader("ulog", "flight.ulg", "ulog", "fz-flight.ulg", ((1, _sim(lambda p, s: p)),)),
    Reader("video-mp4", "video.mp4", "mp4", "fz-video.mp4", (
        (4, _companion(**{"--video": "{p}"})),
        (1, _track(lambda p, s: ["--video", p, "--frame-times", s["frames.csv"], "--cmc", "image", "--latency", "0"])))),
    Reader("video-mkv", "video.mkv", "mkv", "fz-video.mkv", ((1, _companion(**{"--video": "{p}"})),)),
    Reader("video-raw", "video.h264", "raw", "fz-video.h264", ((1, _companion(**{"--video": "{p}"})),)),
    Reader("frames.csv", "frames.csv", "text", "fz-frames.csv", (
        (3, _companion(**{"--frame-times": "{p}"})),
        (1, _track(lambda p, s: ["--frame-times", p, "--tlog", s["flight.tlog"], "--camera", s["camera.yaml"],
                                 "--latency", "0", "--cmc", "telemetry"])))),
    Reader("camera.yaml", "camera.yaml", "yaml", "fz-camera.yaml", (
        (3, _companion(**{"--camera": "{p}"})),
        (1, _track(lambda p, s: ["--camera", p, "--cmc", "none", "--frame-times", s["frames.csv"]])))),
    Reader("det.txt", "det.txt", "text", "fz-det.txt", (
        (3, _track(dets=lambda p, s: p)),
        (1, _track(lambda p, s: ["--skip-bad-lines"], dets=lambda p, s: p)),
        (1, _companion(**{"--detector": "dets:{p}"})))),
    Reader("gt.txt", "gt.txt", "text", "fz-gt.txt", ((4, _eval(gt=lambda p, s: p)), (1, _train(lambda p, s: f"mot:{p}")))),
    Reader("results.txt", "res.txt", "text", "fz-res.txt", ((1, _eval(res=lambda p, s: p)),)),
    Reader("visdrone", "visdrone.txt", "text", "fz-visdrone.txt", (
        (3, _eval(gt=lambda p, s: p, res=lambda p, s: s["res_visdrone.txt"], fmt="visdrone")),
        (1, _eval(gt=lambda p, s: s["visdrone.txt"], res=lambda p, s: p, fmt="visdrone")),
        (1, _train(lambda p, s: f"visdrone:{p}")))),
    Reader("uavdt", "uavdt_gt.txt", "text", "fz-uavdt_gt.txt", ((1, _train(lambda p, s: f"uavdt:{p}")),)),
    Reader("tracker.yaml", "tracker.yaml", "yaml", "fz-tracker.yaml", (
        (3, _track(lambda p, s: ["--config", p], config=False)),
        (1, _companion(**{"--tracker-config": "{p}"})))),
    Reader("companion.yaml", "companion.yaml", "yaml", "fz-companion.yaml", ((1, _companion(**{"--config": "{p}"})),)),
    Reader("train.yaml", "train.yaml", "yaml", "fz-train.yaml", (
        (1, _train(lambda p, s: f"mot:{s['gt.txt']}", lambda p, s: ["--config", p])),)),
    Reader("seqinfo.ini", "seqinfo.ini", "text", "seqinfo.ini", ((1, _track(dets=_seqinfo_dets)),)),
    Reader("onnx", "model.onnx", "onnx", "fz-model.onnx", ((1, _companion(**{"--detector": "onnx:{p}"})),)),
    Reader("weights", "deform.pt", "zip", "fz-deform.pt", (
        (1, _track(lambda p, s: ["--weights", p, "--motion", "deform", "--fusion", "gate"], config=False)),)),
    Reader("signing-key", "signing.key", "text", "fz-signing.key", ((1, _companion(**{"--signing-key": "{p}"})),)),
)
READERS_BY_NAME = {r.name: r for r in READERS}


# ------------------------------------------------------------------------------------ running
@dataclass
class Outcome:
    rc: int | None
    stderr: str
    stdout: str
    wall_s: float
    hung: bool = False


class _Hang(BaseException):
    """Raised by SIGALRM in an in-process run that overran its time (never caught by the programs)."""


def _main_of(program: str):
    import importlib

    return importlib.import_module(PROGRAMS[program]).main


def run_inprocess(program: str, argv: list[str], timeout_s: float) -> Outcome:
    """main(argv) as a fresh process would run it: own logging set-up, stderr/stdout captured."""
    main = _main_of(program)
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    root.handlers = []
    err, out = io.StringIO(), io.StringIO()

    def _alarm(*_):
        raise _Hang()

    old_alarm = signal.signal(signal.SIGALRM, _alarm)
    old_term = signal.getsignal(signal.SIGTERM)
    t0 = time.perf_counter()
    rc, hung = None, False
    try:
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                rc = main(argv)
                rc = 0 if rc is None else rc
            except SystemExit as exc:
                rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except _Hang:
                hung = True
            except BaseException:  # noqa: BLE001 - what the interpreter would print
                err.write(traceback.format_exc())
                rc = 1
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_alarm)
        signal.signal(signal.SIGTERM, old_term)
        for h in root.handlers:
            with contextlib.suppress(Exception):
                h.close()
        root.handlers, root.level = saved[0], saved[1]
    return Outcome(rc, err.getvalue(), out.getvalue(), time.perf_counter() - t0, hung)


def run_subprocess(program: str, argv: list[str], timeout_s: float) -> Outcome:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", PROGRAMS[program], *argv], capture_output=True, text=True,
                           errors="replace", timeout=timeout_s, cwd=ROOT, env=env, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        text = [x.decode(errors="replace") if isinstance(x, bytes) else (x or "") for x in (exc.stderr, exc.stdout)]
        return Outcome(None, text[0], text[1], time.perf_counter() - t0, True)
    return Outcome(p.returncode, p.stderr, p.stdout, time.perf_counter() - t0)


def error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ": error: " in ln or ln.startswith(("ERROR ", "CRITICAL "))]


def violations(o: Outcome, fuzzed: Path, produced: list[Path], marked: bool = False) -> list[str]:
    """What in this run breaks the contract (module docstring); [] = it holds. ``marked``: the
    outputs a failed run left say that it failed (summary.json "completed": false)."""
    if o.hung:
        return [f"hang (> {o.wall_s:.1f} s)"]
    bad = []
    if "Traceback (most recent call last)" in o.stderr:
        bad.append("traceback")
    if o.rc not in (0, 2):
        bad.append(f"exit status {o.rc}")
    errs = error_lines(o.stderr)
    if o.rc == 2:
        if len(errs) != 1:
            bad.append(f"{len(errs)} error lines")
        elif fuzzed.name not in errs[0]:
            bad.append("the error line does not name the file")
        left = [str(p.name) for p in produced if p.exists()]
        if left and not marked:
            bad.append(f"failed run left {left}")
    elif o.rc == 0:
        if errs:
            bad.append("exit 0 with an error line")
        missing = [str(p.name) for p in produced if not p.exists()]
        if missing:
            bad.append(f"exit 0 without {missing}")
    return bad


@dataclass
class Tally:
    """Counts for one reader."""

    reader: str
    runs: int = 0
    distinct: int = 0
    subprocess_runs: int = 0
    exit0: int = 0
    exit2: int = 0
    slowest_s: float = 0.0
    wall_s: float = 0.0
    cpu_s: float = 0.0                             # process CPU time of the whole loop (this process)
    stopped: bool = False                          # the time budget ended the loop before `examples`
    by_op: dict = field(default_factory=dict)
    failures: list = field(default_factory=list)   # (op, entry, [violations], last stderr lines, saved file)
    _seen: set = field(default_factory=set, repr=False)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("_seen")
        d["failures"] = [f[:3] + (f[3][-600:], f[4]) for f in self.failures[:20]]
        d["failure_count"] = len(self.failures)
        return d


class _OutOfTime(BaseException):
    """fuzz_reader's time budget is spent: the loop stops, the counts so far stand."""


def fuzz_reader(reader: Reader, seeds: Seeds, work: Path, examples: int, *, timeout_s: float = 30.0,
                hypothesis_seed: int | None = 0, keep_failures: Path | None = None, raise_on_failure: bool = False,
                subprocess_examples: int = 0, budget_s: float | None = None) -> Tally:
    """Run `examples` distinct hypothesis-drawn mutations of the reader's seed through its entry points.

    ``hypothesis_seed`` None: hypothesis' own randomness, otherwise drawn from that seed (the same
    seed draws the same inputs). ``raise_on_failure``: assert the contract (hypothesis then shrinks
    to a minimal input) instead of only counting; ``subprocess_examples``: the first that many run
    as subprocesses; ``budget_s``: stop after this long (``Tally.stopped`` True). Each entry point
    first runs the unmutated seed once, not counted: imports (torch, onnxruntime) are not hangs.
    """
    seed_bytes = seeds[reader.seed].read_bytes()
    tally = Tally(reader.name)
    for i, (_, entry) in enumerate(reader.entries):
        warm = work / f"{reader.name}-warm{i}"
        warm.mkdir(parents=True, exist_ok=True)
        (warm / reader.filename).write_bytes(seed_bytes)
        run_inprocess(entry.program, entry.argv(warm / reader.filename, seeds, warm), 10 * timeout_s)
        shutil.rmtree(warm, ignore_errors=True)
    deadline = None if budget_s is None else time.perf_counter() + budget_s
    weights = [w for w, _ in reader.entries]
    entry_ids = [i for i, w in enumerate(weights) for _ in range(w)]
    t_start, c_start = time.perf_counter(), time.process_time()
    counter = [0]
    failed: set = set()

    @settings(max_examples=examples, deadline=None, database=None, suppress_health_check=list(HealthCheck),
              derandomize=False, print_blob=False)
    @given(mut=mutated_bytes(seed_bytes, reader.kind), which=st.sampled_from(entry_ids))
    def prop(mut, which):
        op, data = mut
        digest = hashlib.sha1(data).hexdigest()
        if digest in tally._seen and digest not in failed:  # a repeat: not run, not counted (another is drawn);
            reject()                                          # a failing input is run again (shrinking replays it)
        if digest in tally._seen:
            return _check(op, data, which, digest)
        tally._seen.add(digest)
        tally.distinct += 1
        _check(op, data, which, digest)

    def _check(op, data, which, digest):
        if deadline is not None and time.perf_counter() > deadline:
            raise _OutOfTime()
        counter[0] += 1
        entry = reader.entries[which][1]
        run_dir = work / f"{reader.name}-{counter[0]}"
        shutil.rmtree(run_dir, ignore_errors=True)
        run_dir.mkdir(parents=True)
        try:
            fuzzed = run_dir / reader.filename
            fuzzed.write_bytes(data)
            argv = entry.argv(fuzzed, seeds, run_dir)
            as_sub = counter[0] <= subprocess_examples
            o = run_subprocess(entry.program, argv, 3 * timeout_s) if as_sub else run_inprocess(entry.program, argv, timeout_s)
            tally.runs += 1
            tally.subprocess_runs += as_sub
            tally.by_op[op] = tally.by_op.get(op, 0) + 1
            tally.exit0 += o.rc == 0
            tally.exit2 += o.rc == 2
            tally.slowest_s = max(tally.slowest_s, o.wall_s)
            bad = violations(o, fuzzed, entry.produces(run_dir), entry.marked(run_dir))
            if bad:
                saved = None
                if keep_failures is not None:
                    keep_failures.mkdir(parents=True, exist_ok=True)
                    saved = keep_failures / f"{reader.name}-{len(tally.failures)}-{reader.filename}"
                    saved.write_bytes(data)
                    saved = str(saved)
                failed.add(digest)
                tally.failures.append((op, f"{entry.program} {' '.join(argv[:2])}", bad, o.stderr, saved))
                if raise_on_failure:
                    raise AssertionError(f"{reader.name} ({op}, {entry.program} {' '.join(argv)}): {bad}\n"
                                         f"--- stderr (end) ---\n{o.stderr[-3000:]}")
        finally:
            shutil.rmtree(run_dir, ignore_errors=True)

    if hypothesis_seed is not None:
        from hypothesis import seed as hseed

        prop = hseed(hypothesis_seed)(prop)
    try:
        prop()
    except _OutOfTime:
        tally.stopped = True
    tally.wall_s = time.perf_counter() - t_start
    tally.cpu_s = time.process_time() - c_start
    return tally


def fuzz_worker(reader_name: str, seeds_root: str, work: str, examples: int, kwargs: dict) -> Tally:
    """fuzz_reader in a worker process (tests/test_fuzz_inputs.py runs two at once)."""
    return fuzz_reader(READERS_BY_NAME[reader_name], Seeds.load(Path(seeds_root)), Path(work), examples, **kwargs)
