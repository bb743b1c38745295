"""The one error every reader raises for a malformed file."""
from __future__ import annotations


class FormatError(ValueError):
    """A malformed line in a tracking text file.

    The message names the file, the 1-based line number and, where one field is at fault, the
    1-based field number and its name, e.g. ``det.txt:17: field 3 (x) 'abc' is not a number``.

    Attributes: ``path`` (str), ``line`` (int, 1-based, counting blank lines), ``field`` (int,
    1-based, or None when the whole line is wrong, e.g. its column count), ``field_name`` (str or
    None), ``reason`` (the message without the location prefix).
    """

    def __init__(self, path: str, line: int, reason: str, field: int | None = None,
                 field_name: str | None = None) -> None:
        self.path = str(path)
        self.line = int(line)
        self.field = field
        self.field_name = field_name
        self.reason = reason
        super().__init__(f"{self.path}:{self.line}: {reason}")
