"""Package boundaries (ARCHITECTURE.md): mav/ never imports torch; dmtrack.geometry never pymavlink."""
from __future__ import annotations

import subprocess
import sys


def run(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def test_mav_does_not_import_torch_and_sets_mavlink20():
    out = run(
        "import os, sys, mav.connection, mav.telemetry, mav.timesync, mav.logs, mav.poses; "
        "from mav._pymavlink import mavlink; "
        "print('torch' in sys.modules, os.environ.get('MAVLINK20'), mavlink.WIRE_PROTOCOL_VERSION)"
    )
    assert out == "False 1 2.0"


def test_geometry_does_not_import_pymavlink():
    out = run(
        "import sys, dmtrack.geometry.cmc, dmtrack.geometry.homography, dmtrack.geometry.image_cmc, "
        "dmtrack.geometry.poses; print('pymavlink' in sys.modules, 'mav' in sys.modules, 'torch' in sys.modules)"
    )
    assert out == "False False False"
