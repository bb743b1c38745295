"""MAVLink faults through the whole app (companion.app.Companion), as replays of synthetic tlogs
(sitl_tests/test_fault_kit.py): telemetry stopping for 5 s and 60 s, an autopilot reboot,
duplicated / reordered / corrupted packets, other systems on the link, a flood of 1,000
commands per second, MAVLink 2 signing end to end, a truncated and corrupt tlog.

Each run checks that the app finishes, that every frame is in the summary and in tracks.txt,
that the summary records the fault, and what the safety rules say (no following without
telemetry, the target reported ACTIVE / COASTING / IDLE as it should be)."""
from __future__ import annotations

import json
import logging
import random
import time

import numpy as np
import pytest

from dmtrack.formats.mot import read_mot_results
from test_fault_kit import (ACTIVE, IDLE, STOP, T0, TRACK_POINT, FakeDetector, FakeSource, SynthTlog,
                            frame_times, one_target, read_tlog_records, run_app, write_tlog)

FOLLOW_TYPES = ("FOLLOW_TARGET", "SET_POSITION_TARGET_LOCAL_NED")
# found while writing this file (fixed by the app's owner in 16bcfea): _follow gave the gate the bound method
# store.attitude.last_time instead of its value, so every --follow run raised TypeError on its first frame


def check_complete(run, n_frames: int) -> None:
    """Every frame in the summary and tracks.txt readable to its last line; tlog parsed to the end."""
    assert run.summary["frames"] == n_frames
    assert json.loads((run.out / "summary.json").read_text())["frames"] == n_frames
    text = (run.out / "tracks.txt").read_text()
    assert text == "" or text.endswith("\n")
    read_mot_results(run.out / "tracks.txt")
    assert run.sent and not any(m.get_type() == "BAD_DATA" for m in run.sent)


def select_and_stop(tl: SynthTlog, select_s: float, stop_s: float | None) -> SynthTlog:
    tl.command(select_s, TRACK_POINT, 0.5, 0.5, 0.05, 0)
    if stop_s is not None:
        tl.command(stop_s, STOP, 0)
    return tl


# -- telemetry stops ------------------------------------------------------------------------------
@pytest.mark.parametrize("gap_s, fps", [(5.0, 15.0), (60.0, 5.0)])
def test_telemetry_gap_cmc_falls_back_tracking_goes_on(tmp_path, gap_s, fps):
    seconds = gap_s + 8.0
    gap = (3.0, 3.0 + gap_s)
    tl = select_and_stop(SynthTlog(seconds, attitude_gaps=[gap]), 1.0, None)
    n = int(round(seconds * fps))
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target),
                  tl.write(tmp_path / "f.tlog"))
    check_complete(run, n)
    cmc = run.summary["cmc_sources"]
    no_pose = sum(v for k, v in cmc.items() if k != "telemetry")
    assert no_pose == pytest.approx(gap_s * fps, abs=0.6 * fps + 2)     # the gap is in the summary
    assert cmc["telemetry"] >= n - gap_s * fps - fps - 2                 # and telemetry is used again after it
    for t in (gap[0] + 1, gap[1] - 1, seconds - 1):                      # the target stays held (detections go on)
        assert run.status_at(t) == ACTIVE


def test_follow_stops_while_telemetry_is_missing_and_resumes(tmp_path):
    seconds, gap = 14.0, (4.0, 9.0)
    tl = select_and_stop(SynthTlog(seconds, attitude_gaps=[gap]), 1.0, 12.0)
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, fps=15), fps=15), FakeDetector(one_target),
                  tl.write(tmp_path / "f.tlog"), follow="vehicle")
    msgs = run.of("SET_POSITION_TARGET_LOCAL_NED")
    sp = np.array([m._timestamp - T0 for m in msgs if np.hypot(np.hypot(m.vx, m.vy), m.vz) > 0])
    zero = np.array([m._timestamp - T0 for m in msgs if np.hypot(np.hypot(m.vx, m.vy), m.vz) == 0])
    assert len(sp) and sp.min() >= 1.0 and sp.max() < 12.0                     # moving only while selected
    assert not np.any((sp > gap[0] + 0.6) & (sp < gap[1]))                      # telemetry_timeout_s 0.5
    assert np.any(sp > gap[1] + 0.5)                                            # resumes after the gap
    # each end is a zero-velocity setpoint within 1 s (ArduCopter flies the last guided velocity
    # for GUID_TIMEOUT: ArduPilot/ardupilot ArduCopter/mode_guided.cpp, ModeGuided::velocity_control_run)
    assert np.any((zero > gap[0]) & (zero <= gap[0] + 1.5)), zero                # stale after 0.5 s, then 1 s
    assert np.any((zero >= 12.0) & (zero <= 13.0)), zero
    assert run.summary["follow"]["TELEMETRY_STALE"] >= (gap[1] - gap[0] - 0.6) * 15 - 2


# -- reboot ---------------------------------------------------------------------------------------
def test_autopilot_reboot_is_counted_and_telemetry_used_after_it(tmp_path):
    seconds, fps = 12.0, 15.0
    tl = select_and_stop(SynthTlog(seconds, reboot_at=5.0, silent=[(4.5, 5.0)]), 1.0, 10.0)
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target),
                  tl.write(tmp_path / "f.tlog"))
    n = int(seconds * fps)
    check_complete(run, n)
    assert run.summary["telemetry"]["reboots"] == 1
    assert run.summary["cmc_sources"]["telemetry"] >= n - 2 * fps              # the new boot clock is mapped at once
    assert run.status_at(8.0) == ACTIVE and run.status_at(11.0) == IDLE
    assert run.acks() == [(TRACK_POINT, 0), (STOP, 0)]


# -- damaged packets ------------------------------------------------------------------------------
def damage(records, seed: int = 1):
    """Duplicate every 7th packet, swap every 11th pair, flip a payload byte in every 13th (bad CRC)."""
    rng = random.Random(seed)
    out, corrupted = [], 0
    for k, (t, buf) in enumerate(records):
        buf = bytearray(buf)
        if k % 13 == 5 and len(buf) > 12:
            buf[10 + rng.randrange(len(buf) - 12)] ^= 0x5A
            corrupted += 1
        out.append((t, bytes(buf)))
        if k % 7 == 3:
            out.append((t, bytes(buf)))
    for k in range(0, len(out) - 1, 11):
        (t1, b1), (t2, b2) = out[k], out[k + 1]
        out[k], out[k + 1] = (t1, b2), (t2, b1)   # reordered on the wire, record times kept increasing
    return out, corrupted


def test_duplicated_reordered_corrupted_packets(tmp_path):
    seconds, fps = 10.0, 15.0
    tl = select_and_stop(SynthTlog(seconds), 1.0, 8.0)
    clean = tl.packets()
    bad, corrupted = damage(clean)
    ref = run_app(tmp_path / "ref", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target),
                  tl.write(tmp_path / "clean.tlog"))
    run = run_app(tmp_path / "bad", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target),
                  tl.write(tmp_path / "bad.tlog", bad))
    check_complete(run, int(seconds * fps))
    s = run.summary
    assert s["link"]["bad_data"] >= corrupted * 0.9                            # CRC failures counted, skipped
    dropped = s["telemetry"]["dropped"]
    assert dropped.get("duplicate", 0) + dropped.get("out_of_order", 0) > 0    # duplicates / reordering counted
    assert s["cmc_sources"]["telemetry"] >= ref.summary["cmc_sources"]["telemetry"] - 2
    ref_tracks = read_mot_results(ref.out / "tracks.txt")
    bad_tracks = read_mot_results(run.out / "tracks.txt")
    assert bad_tracks.num_frames == ref_tracks.num_frames
    assert len(bad_tracks) == len(ref_tracks) and np.abs(bad_tracks.xyxy - ref_tracks.xyxy).max() < 1.0
    # a duplicated command is answered again at most: never a second selection from nothing
    assert {a for a in run.acks()} <= {(TRACK_POINT, 0), (STOP, 0)}


# -- other systems on the link ----------------------------------------------------------------------
def test_messages_from_unknown_systems_change_nothing(tmp_path):
    seconds, fps = 8.0, 15.0
    tl = select_and_stop(SynthTlog(seconds), 1.0, 6.0)
    ref = run_app(tmp_path / "ref", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target),
                  tl.write(tmp_path / "clean.tlog"))
    stranger = (7, 1)
    for k in range(int(seconds * 10)):
        t = k / 10
        e = tl.enc(stranger)
        tl.add(t, e.heartbeat_encode(2, 3, 0, 0, 4, 3), stranger)             # a disarmed vehicle
        tl.add(t, e.attitude_encode(int(t * 1000), 1.0, -0.8, 2.0, 0.5, 0.5, 0.5), stranger)   # wild attitude
        tl.add(t, e.system_time_encode(int(1e15), int(t * 1000)), stranger)
    tl.command(2.0, TRACK_POINT, 0.2, 0.3, 0.05, 0, src=(66, 190))           # not an allowed sender
    tl.command(2.5, STOP, 0, src=(66, 190))
    tl.command(3.0, STOP, 0, target=(1, 101))                                 # for another camera
    tl.command(3.5, STOP, 0, target=(2, 100))                                 # for another vehicle
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target),
                  tl.write(tmp_path / "f.tlog"))
    check_complete(run, int(seconds * fps))
    c = run.summary["commands"]
    assert c["denied"] == 2 and c["ignored_other_target"] == 2 and c["accepted"] == 2
    assert run.acks() == [(TRACK_POINT, 0), (2004, 2), (2010, 2), (STOP, 0)]
    assert run.status_at(4.0) == ACTIVE                                       # the stranger's STOP did nothing
    assert run.summary["telemetry"]["accepted"] == ref.summary["telemetry"]["accepted"]
    assert run.summary["cmc_sources"] == ref.summary["cmc_sources"]
    assert (run.out / "tracks.txt").read_text() == (ref.out / "tracks.txt").read_text()


def test_flood_of_1000_commands_per_second(tmp_path, caplog):
    """A stranger floods TRACK_POINT at 1,000/s for 3 s; the operator's STOP in the middle still works."""
    seconds, fps = 8.0, 15.0
    tl = select_and_stop(SynthTlog(seconds), 1.0, None)
    for k in range(3000):
        tl.command(2.0 + k / 1000, TRACK_POINT, 0.1, 0.1, 0.05, 0, src=(66, 190))
    tl.command(3.5, STOP, 0)
    caplog.set_level(logging.INFO)
    t0 = time.perf_counter()
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target),
                  tl.write(tmp_path / "f.tlog"))
    check_complete(run, int(seconds * fps))
    c = run.summary["commands"]
    assert c["received"] == 3002 and c["accepted"] == 2
    assert c["dropped"] > 1000 and c["denied"] < 250                      # answers to the flood are bounded
    acks = run.acks()
    assert (STOP, 0) in acks and run.status_at(4.0) == IDLE
    assert len([r for r in caplog.records if r.name == "mav.commands"]) < 300   # no log flood either
    assert time.perf_counter() - t0 < 120


# -- signing end to end -------------------------------------------------------------------------------
def test_signing_end_to_end_through_the_app(tmp_path, caplog, capsys):
    """Everything on the link signed with the key (file given by path); an unsigned, a wrongly signed
    and a replayed TRACK_POINT are dropped and counted; only the genuine one is answered; the key
    appears in no log, no summary, no output file."""
    from mav.signing import signing_timestamp

    key = bytes(range(11, 43))
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(key.hex().encode())
    start = time.time() - 30        # signing timestamps must be recent (pymavlink's one-minute window)
    seconds, fps = 8.0, 15.0
    tl = SynthTlog(seconds, start=start)
    tl.command(1.0, TRACK_POINT, 0.5, 0.5, 0.05, 0)                          # genuine
    tl.command(2.0, TRACK_POINT, 0.5, 0.5, 0.05, 0, src=(255, 191))          # unsigned
    tl.command(3.0, STOP, 0, src=(255, 192))                                  # wrong key
    signed = []
    last_ts = 0
    for t, buf in tl.packets():
        m = _parse(buf)
        src = (m.get_srcSystem(), m.get_srcComponent())
        k = bytes(32) if src == (255, 192) else key
        if src == (255, 191):
            signed.append((t, buf))
            continue
        last_ts = max(last_ts + 1, signing_timestamp(t))          # strictly increasing, as a signer's clock
        signed.append((t, _sign(m, k, last_ts)))
    genuine = [(t, b) for t, b in signed if _parse(b).get_type() == "COMMAND_LONG" and _parse(b).get_srcComponent() == 190]
    signed.append((start + 4.0, genuine[0][1]))                               # replayed byte for byte
    signed.sort(key=lambda r: r[0])
    tlog = tmp_path / "signed.tlog"
    write_tlog(tlog, signed)
    caplog.set_level(logging.DEBUG)
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, start=start, fps=fps), fps=fps),
                  FakeDetector(one_target), tlog, signing_key=str(key_file), require_signing=True)
    check_complete(run, int(seconds * fps))
    c = run.summary["commands"]
    assert run.acks() == [(TRACK_POINT, 0)]
    assert c["accepted"] == 1 and c["unsigned_dropped"] >= 1 and c["bad_signature_dropped"] >= 2
    assert c["bad_signature_dropped"] <= 10                                  # genuine packets are not rejected
    assert run.summary["cmc_sources"]["telemetry"] >= seconds * fps - 2      # signed telemetry is used
    captured = capsys.readouterr()
    text = caplog.text + captured.out + captured.err + (run.out / "summary.json").read_text()
    for secret in (key.hex(), key.hex().upper(), repr(key)):
        assert secret not in text
    for f in run.out.iterdir():
        assert key not in f.read_bytes() and key.hex().encode() not in f.read_bytes()


def _parse(buf: bytes):
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    return mavlink.MAVLink(None).decode(bytearray(buf))


def _sign(msg, key: bytes, timestamp: int) -> bytes:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    enc = mavlink.MAVLink(None, srcSystem=msg.get_srcSystem(), srcComponent=msg.get_srcComponent())
    enc.signing.secret_key = key
    enc.signing.sign_outgoing = True
    enc.signing.timestamp = timestamp
    enc.seq = msg.get_seq()
    return bytes(msg.pack(enc, force_mavlink1=False))


# -- truncated / corrupt tlog ---------------------------------------------------------------------------
def test_truncated_and_corrupt_tlog_replays_to_the_end(tmp_path):
    seconds, fps = 8.0, 15.0
    tl = select_and_stop(SynthTlog(seconds), 1.0, 4.0)
    path = tl.write(tmp_path / "f.tlog")
    data = bytearray(path.read_bytes())
    a = len(data) // 3
    data[a:a + 40] = bytes(random.Random(3).randrange(256) for _ in range(40))       # garbage at 1/3
    cut = int(len(data) * 0.8)                                                       # the log ends before the video,
    path.write_bytes(bytes(data[:cut]))                                              # its last record cut short
    run = run_app(tmp_path / "out", FakeSource(frame_times(seconds, fps=fps), fps=fps), FakeDetector(one_target), path)
    check_complete(run, int(seconds * fps))
    link = run.summary["link"]
    assert link.get("truncated_bytes", 0) > 0 and link["bad_data"] >= 1
    assert run.summary["cmc_sources"]["telemetry"] >= 0.6 * seconds * fps
    assert run.acks() == [(TRACK_POINT, 0), (STOP, 0)]
    assert read_tlog_records(run.out / "companion.tlog")
