"""kill -9 in the middle of a run: tracks.txt and companion.tlog written so far parse fully,
with no torn last record (each frame's rows and each tlog record are written whole and flushed)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from dmtrack.formats.mot import read_mot_results
from test_fault_kit import read_sent

ROOT = Path(__file__).resolve().parents[1]
REC = Path(__file__).parent / "recordings" / "orbit_track"


def test_kill_9_midway_leaves_complete_tracks_and_tlog(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "companion.app_cli", "--recording", str(REC), "--no-annotate", "--out", str(out),
           "--latency", "0.03", "--speed", "1.0"]                  # paced: 8 s of video in real time
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, MAVLINK20="1"))
    tracks = out / "tracks.txt"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if tracks.exists() and tracks.read_text().count("\n") > 200:   # a few seconds in
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    text = tracks.read_text()
    assert text.endswith("\n")                                       # no torn last line
    res = read_mot_results(tracks)                                   # every line parses
    assert 0 < res.num_frames < 240
    sent = read_sent(out / "companion.tlog")                         # every record parses
    assert sent and not any(m.get_type() == "BAD_DATA" for m in sent)
    size = (out / "companion.tlog").stat().st_size
    assert size == sum(8 + len(m.get_msgbuf()) for m in sent)       # and nothing is left over
    assert not (out / "summary.json").exists() or (out / "summary.json").read_text().strip().endswith("}")
