"""What a companion run leaves behind: tracks.txt, companion.tlog, annotated video, run summary."""
from __future__ import annotations

import numpy as np


def json_default(o):
    """json.dumps(default=...) for numpy scalars and arrays, paths and enums (as text)."""
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
