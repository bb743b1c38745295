"""`EvalResult`: per-sequence and combined scores, as a dict, JSON or a text table."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from dmtrack.eval.metrics import PERCENT_FIELDS

Scores = dict[str, float | int]  # summary name (HOTA, MOTA, IDF1, IDSW, ...) -> value; % for rates

TABLE_COLUMNS = ("HOTA", "DetA", "AssA", "MOTA", "MOTP", "IDF1", "IDP", "IDR", "Rcll", "Prcn",
                 "IDSW", "FP", "FN", "Frag", "MT", "ML", "GT_IDs", "IDs")


@dataclass(frozen=True)
class EvalResult:
    """Scores of one evaluation run.

    protocol   "mot" or "visdrone"
    sequences  sequence name -> Scores (VisDrone: combined over that sequence's classes)
    combined   Scores over all sequences (VisDrone: over every sequence x class piece)
    per_class  VisDrone only: class name -> Scores combined over sequences
    info       sequence name -> {"gt": path, "res": path or None, "num_frames": T, ...}
    Rates (HOTA, DetA, AssA, MOTA, MOTP, IDF1, IDP, IDR, Rcll, Prcn, ...) are percentages;
    counts (IDSW, FP, FN, Frag, MT, PT, ML, IDTP, IDFP, IDFN, GT_IDs, IDs, ...) are ints.
    """

    protocol: str
    sequences: dict[str, Scores]
    combined: Scores
    per_class: dict[str, Scores] = field(default_factory=dict)
    info: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"protocol": self.protocol, "sequences": self.sequences, "combined": self.combined}
        if self.per_class:
            out["per_class"] = self.per_class
        out["info"] = self.info
        return out

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, default=str)

    def table(self, columns: tuple[str, ...] = TABLE_COLUMNS) -> str:
        """A fixed-width text table: one row per sequence, then per class (VisDrone), then COMBINED."""
        rows = list(self.sequences.items())
        rows += [(f"[{name}]", scores) for name, scores in self.per_class.items()]
        rows.append(("COMBINED", self.combined))
        name_w = max(len("Sequence"), *(len(n) for n, _ in rows))
        cells = [[_cell(scores.get(c), c) for c in columns] for _, scores in rows]
        widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
        lines = ["  ".join(["Sequence".ljust(name_w)] + [c.rjust(w) for c, w in zip(columns, widths)])]
        for (name, _), r in zip(rows, cells):
            if name == "COMBINED" or (name.startswith("[") and not lines[-1].startswith("[")):
                lines.append("-" * len(lines[0]))
            lines.append("  ".join([name.ljust(name_w)] + [v.rjust(w) for v, w in zip(r, widths)]))
        return "\n".join(lines)


def _cell(value, column: str) -> str:
    if value is None:
        return "-"
    return f"{value:.2f}" if column in PERCENT_FIELDS else str(int(value))
