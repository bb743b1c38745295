"""Fixtures shared by tests/ and sitl_tests/; tests/ is put on sys.path so that sitl_tests can use
its helper modules (net_helpers) too."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent
SHARED_DATA = ROOT.parent / "shared" / "data"
if str(ROOT / "tests") not in sys.path:
    sys.path.insert(0, str(ROOT / "tests"))


@pytest.fixture
def shared_data() -> Path:
    """../shared/data (real logs and MOT15 files); skips with a clear reason where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"needs the shared data folder {SHARED_DATA} (present in CI, absent in a user's clone)")
    return SHARED_DATA
