"""Reading the published logger's CSV text: line endings, ``Parameter,Value`` files, numeric tables.

Every error is an ``InputError`` naming the file and the line; a last line without a line ending is
accepted when it is complete and named as the likely cut-off point when it is not.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phypush_data.bounded import MIB, read_bytes_capped
from phypush_data.errors import InputError

_LINE_END = re.compile(r"\r\n|\r|\n")  # Windows, old Mac (CR only) and Unix line endings
MAX_CSV_BYTES = 64 * MIB  # a published push log is about 30 kB


@dataclass(frozen=True)
class CsvText:
    path: Path
    lines: list[str]  # without line endings
    unterminated: bool  # the file's last line has no line ending: it may have been cut off

    def bad_line(self, n: int, message: str) -> InputError:
        """The error for line ``n``, naming a cut-off file when that is the likely cause."""
        if self.unterminated and n == len(self.lines):
            return InputError(f"line {n}: the file ends mid-line, without a line ending (truncated?); {message}",
                              path=self.path)
        return InputError(f"line {n}: {message}", path=self.path)


def read_lines(path: Path) -> CsvText:
    """The text lines of a CSV file (see the module doc for the line endings accepted)."""
    data = read_bytes_capped(path, MAX_CSV_BYTES, what="file")
    if not data.strip():
        raise InputError("empty file", path=path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", path=path) from None
    lines = _LINE_END.split(text)
    unterminated = lines[-1] != ""
    if not unterminated:
        lines.pop()  # the empty string after the final line ending
    return CsvText(path, lines, unterminated)


def read_parameters(path: Path) -> dict[str, tuple[str, int]]:
    """``Parameter,Value`` rows → {name: (value, line number)}."""
    text = read_lines(path)
    lines = text.lines
    if lines[0].strip() != "Parameter,Value":
        raise text.bad_line(1, f"expected the header 'Parameter,Value', got {lines[0]!r}")
    out: dict[str, tuple[str, int]] = {}
    for n, line in enumerate(lines[1:], start=2):
        parts = line.split(",")
        cut = n == len(lines) and text.unterminated and not parts[-1].strip()  # "MU_GT," : value cut off
        if len(parts) != 2 or not parts[0].strip() or cut:
            raise text.bad_line(n, f"expected 'name,value', got {line!r}")
        name = parts[0].strip()
        if name in out:
            raise InputError(f"line {n}: {name} given twice (first on line {out[name][1]})", path=path)
        out[name] = (parts[1].strip(), n)
    return out


def parameter_number(path: Path, params: dict[str, tuple[str, int]], name: str, *, integer: bool = False):
    if name not in params:
        raise InputError(f"missing row {name}", path=path)
    text, n = params[name]
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"line {n}: {name} = {text!r} is not a number", path=path) from None
    if not math.isfinite(value) or (integer and value != int(value)):
        raise InputError(f"line {n}: {name} = {text!r} is not {'an integer' if integer else 'finite'}", path=path)
    return int(value) if integer else value


def read_table(path: Path, header: tuple[str, ...]) -> np.ndarray:
    """A numeric CSV with exactly ``header`` → (rows, columns) float64."""
    text = read_lines(path)
    lines = text.lines
    got = tuple(c.strip() for c in lines[0].split(","))
    if got != header:
        raise text.bad_line(1, f"expected columns {','.join(header)}, got {lines[0]!r}")
    rows = np.empty((len(lines) - 1, len(header)))
    for n, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(header):
            raise text.bad_line(n, f"expected {len(header)} values, got {len(cells)} ({line!r})")
        try:
            rows[n - 2] = [float(c) for c in cells]
        except ValueError:
            raise text.bad_line(n, f"not a number in {line!r}") from None
    if not len(rows):
        raise InputError("no data rows after the header", path=path)
    if not np.isfinite(rows).all():
        n = int(np.argmax(~np.isfinite(rows).all(axis=1))) + 2
        raise InputError(f"line {n}: NaN or infinite value", path=path)
    return rows
