"""Every input file fuzzed through the programs' real entry points (issue 18; tests/fuzz_kit.py).

For each reader (tlog, ULog, mp4 / mkv / raw H.264, frames.csv, camera.yaml, det.txt, gt.txt,
results, VisDrone, UAVDT, tracker / companion / train YAML, seqinfo.ini, ONNX model, weights,
signing key) hypothesis draws CI_EXAMPLES distinct mutations of a valid seed file and runs each
through the command lines that read it (``dmtrack-companion``, ``dmtrack track|eval|train``,
``dmtrack-sim``), in-process through ``main(argv)``, the first SUBPROCESS of them as
``python -m ...``. Every run must keep the contract: exit 0 with its outputs, or exit 2 with one
``error:`` line naming the file and no output left; no traceback, no other exit status, no hang.
The bench profile (10,000 per reader) is ``python bench/fuzz_inputs.py --profile bench``.

Plus the regressions found: pymavlink's memory-mapped tlog reader crashed on random bytes
(``AttributeError: 'NoneType' object has no attribute '_instance_field'`` in
``mavmmaplog.init_arrays``), and ``mavutil.mavlink_connection`` *executes* a file whose path holds
``/bin/`` (pymavlink mavutil.py ``mavlink_connection``: ``device.find("/bin/") != -1`` →
``mavchildexec``), so a tlog kept under a folder called ``bin`` was run, not replayed.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import random
import shutil
from concurrent.futures import ProcessPoolExecutor

import pytest

import fuzz_kit as fk

CI_EXAMPLES = int(os.environ.get("DMTRACK_FUZZ_EXAMPLES", "200"))
SUBPROCESS = 1      # true subprocess runs per reader (start-up ≈ 2-10 s each)
TIMEOUT_S = 120.0   # per run: a hang fails the test (a normal run takes 0.05-1 s, a first import a few s)
WORKERS = 2         # readers fuzzed at once, each in its own fresh (spawned) process: CI has 2 cores


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    return fk.build_seeds(tmp_path_factory.mktemp("fuzz_seeds"))


@pytest.fixture(scope="module")
def fuzzing(seeds, tmp_path_factory):
    """{reader: Future[Tally]}: every reader's fuzzing started at once on WORKERS processes."""
    work = tmp_path_factory.mktemp("fuzz_work")
    kwargs = dict(timeout_s=TIMEOUT_S, hypothesis_seed=18, raise_on_failure=True, subprocess_examples=SUBPROCESS)
    with ProcessPoolExecutor(WORKERS, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield {r.name: pool.submit(fk.fuzz_worker, r.name, str(seeds.root), str(work / r.name), CI_EXAMPLES, kwargs)
               for r in fk.READERS if r.available(seeds)}


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("reader", fk.READERS, ids=[r.name for r in fk.READERS])
def test_mutated_inputs_keep_the_contract(reader, seeds, fuzzing):
    if reader.name not in fuzzing:
        pytest.skip(f"no seed for {reader.name} (needs {fk.SHARED} or the onnx package)")
    tally = fuzzing[reader.name].result()  # re-raises the worker's AssertionError (shrunk input, stderr)
    assert tally.runs == tally.distinct >= CI_EXAMPLES, tally.as_dict()
    assert tally.subprocess_runs == SUBPROCESS
    assert tally.exit0 + tally.exit2 == tally.runs


def test_seed_files_pass_every_entry_point(seeds, tmp_path):
    """The unmutated seeds run clean (exit 0, outputs there) through every command line: the
    fuzzing starts from valid inputs, and a reader that rejected everything would pass the contract."""
    for reader in fk.READERS:
        if not reader.available(seeds):
            continue
        for _, entry in reader.entries:
            run = tmp_path / f"{reader.name}-{entry.program}"
            shutil.rmtree(run, ignore_errors=True)
            run.mkdir()
            p = run / reader.filename
            p.write_bytes(seeds[reader.seed].read_bytes())
            o = fk.run_inprocess(entry.program, entry.argv(p, seeds, run), TIMEOUT_S)
            assert o.rc == 0 and not fk.violations(o, p, entry.produces(run)), (reader.name, o.stderr[-2000:])


def _random_tlog_bytes() -> bytes:
    """5,000 random bytes on which pymavlink 2.4.x's mavmmaplog.init_arrays raises AttributeError
    (found by search; the issue's `head -c 5000 /dev/urandom > random.tlog`)."""
    r = random.Random(1)
    return bytes(r.getrandbits(8) for _ in range(5000))


def test_random_bytes_tlog_replays_with_corrupt_packets_counted(seeds, tmp_path):
    """The issue's case: dmtrack-companion --mav random.tlog ... ended in pymavlink's traceback.
    Now the tlog is read with the streaming parser: exit 0, the corrupt packets counted."""
    bad = tmp_path / "random.tlog"
    bad.write_bytes(_random_tlog_bytes())
    entry = fk.READERS_BY_NAME["tlog"].entries[0][1]
    o = fk.run_inprocess(entry.program, entry.argv(bad, seeds, tmp_path), TIMEOUT_S)
    assert o.rc == 0 and "Traceback" not in o.stderr, o.stderr[-2000:]
    assert "corrupt packet(s)" in o.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["frames"] == fk.SEED_FRAMES
    assert summary["link"]["bad_data"] > 100


def test_random_bytes_tlog_as_simulator_attitude_log(seeds, tmp_path):
    """dmtrack-sim --attitude-from random.tlog: one error line naming the file (no ATTITUDE in it)."""
    bad = tmp_path / "random.tlog"
    bad.write_bytes(_random_tlog_bytes())
    o = fk.run_inprocess("dmtrack-sim", ["--preset", "hover", "--frames", "5", "--no-video", "--out", str(tmp_path / "s"),
                                         "--attitude-from", str(bad)], TIMEOUT_S)
    assert o.rc == 2 and fk.error_lines(o.stderr) == [f"dmtrack-sim: error: {bad}: fewer than two ATTITUDE messages"], o.stderr


def test_tlog_under_a_bin_folder_is_replayed_not_executed(seeds, tmp_path):
    """pymavlink's mavlink_connection runs any path containing '/bin/' as a child process
    (mavutil.py: `if device.endswith(".elf") or device.find("/bin/") != -1: ... mavchildexec`);
    the replay now opens the file with mavutil.mavlogfile directly. Seen failing before the fix
    (PermissionError traceback: it tried to execute the tlog)."""
    tlog = tmp_path / "bin" / "flight.tlog"
    tlog.parent.mkdir()
    tlog.write_bytes(seeds["flight.tlog"].read_bytes())
    tlog.chmod(0o755)
    entry = fk.READERS_BY_NAME["tlog"].entries[0][1]
    o = fk.run_inprocess(entry.program, entry.argv(tlog, seeds, tmp_path), TIMEOUT_S)
    assert o.rc == 0, o.stderr[-2000:]
    assert "executing" not in o.stdout + o.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    cmc = summary["cmc_sources"]                   # the tlog's poses were used: telemetry, or fused with the image
    assert cmc.get("telemetry", 0) + cmc.get("fused", 0) >= fk.SEED_FRAMES - 1


def _companion_with_video(seeds, tmp_path, data: bytes):
    video = tmp_path / "fz-video.mp4"
    video.write_bytes(data)
    entry = fk.READERS_BY_NAME["video-mp4"].entries[0][1]
    return video, fk.run_inprocess(entry.program, entry.argv(video, seeds, tmp_path), TIMEOUT_S)


def test_mp4_with_undecodable_codec_is_one_error_line(seeds, tmp_path):
    """An mp4 whose sample entry names an unknown codec: PyAV gives the stream no codec context
    (AttributeError 'NoneType' object has no attribute 'width' before the fix), now exit 2."""
    data = seeds["video.mp4"].read_bytes()
    assert b"avc1" in data
    video, o = _companion_with_video(seeds, tmp_path, data.replace(b"avc1", b"zzzz"))
    assert o.rc == 2 and fk.error_lines(o.stderr) == [
        f"dmtrack-companion: error: {video}: the video stream has no decoder (unknown or corrupt codec)"], o.stderr


def test_mp4_with_non_utf8_metadata_plays(seeds, tmp_path):
    """Metadata bytes that are not UTF-8 (PyAV's av.open raised UnicodeDecodeError, printed as an
    error line naming no file) are replaced: the video plays, exit 0, every frame processed."""
    data = seeds["video.mp4"].read_bytes()
    assert b"Lavf" in data
    video, o = _companion_with_video(seeds, tmp_path, data.replace(b"Lavf", b"\xff\xfe\xfd\xfc"))
    assert o.rc == 0, o.stderr[-2000:]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["frames"] == fk.SEED_FRAMES


@pytest.mark.parametrize("reader, text, expect", [
    ("companion.yaml", "compid: 5729.6\n", "field 'compid': expected an integer in 0..255, got 5729.6"),
    ("companion.yaml", "sysid: 0\n", "field 'sysid': expected an integer in 1..255, got 0"),
    ("companion.yaml", "autopilot: ['1 1']\n", "field 'autopilot': expected [system, component]"),
    ("companion.yaml", "allowed_senders: 256\n", "field 'allowed_senders': allowed sender 256"),
    ("companion.yaml", "null: 1\n", "unknown option(s) None"),
    ("tracker.yaml", "w_iou: .nan\n", "field 'w_iou' must be a finite number, got nan"),
    ("tracker.yaml", "7: 1\n", "unknown field(s) 7"),
    ("train.yaml", "model: {predictor: lstm, d_model: x}\n", "MotionNetConfig.d_model must be int, got 'x'"),
])
def test_config_values_of_the_wrong_type_name_the_file_and_field(seeds, tmp_path, reader, text, expect):
    """Regressions of the config findings: each was a traceback (TypeError in parse_senders, in
    the unknown-key message, in MambaConfig; scipy's 'matrix contains invalid numeric entries')
    or an error naming --mav / no file. Now: exit 2, one error line with the file and the field."""
    r = fk.READERS_BY_NAME[reader]
    p = tmp_path / r.filename
    p.write_text(text)
    entry = r.entries[0][1]
    o = fk.run_inprocess(entry.program, entry.argv(p, seeds, tmp_path), TIMEOUT_S)
    errs = fk.error_lines(o.stderr)
    assert o.rc == 2 and len(errs) == 1 and str(p) in errs[0] and expect in errs[0], o.stderr[-1500:]


def test_ulog_with_corrupt_definitions_is_an_error_not_a_hang(seeds, tmp_path):
    """The fuzzer's one hang: seven flipped bytes in the seed ULog's definitions section made
    pyulog's corruption recovery (core.py _read_file_definitions, seeking back past what it read)
    loop for ever under dmtrack-sim --attitude-from. mav.logs.check_ulog_definitions walks the
    section first: exit 2 naming the file and the byte, at once."""
    if not seeds.files.get("flight.ulg"):
        pytest.skip(f"needs {fk.SHARED}")
    data = bytearray(seeds["flight.ulg"].read_bytes())
    for at, mask in {23422: 91, 24308: 241, 27687: 10, 32053: 151, 121293: 240, 131698: 235, 141070: 15}.items():
        data[at] ^= mask
    bad = tmp_path / "fz-flight.ulg"
    bad.write_bytes(bytes(data))
    o = fk.run_inprocess("dmtrack-sim", ["--preset", "hover", "--frames", "5", "--no-video", "--out", str(tmp_path / "s"),
                                         "--attitude-from", str(bad)], 30.0)
    assert not o.hung and o.rc == 2, o.stderr[-1500:]
    assert fk.error_lines(o.stderr) == [f"dmtrack-sim: error: ULog {bad}: corrupt definitions section: "
                                        f"message b'\\xf6' of 19968 bytes at byte 70735"]
