"""One reader of the numeric tables in motion files: musclefit CSV, OpenSim .mot/.sto, .trc.

Each format's header block is parsed here in Python; the numeric block below it by
``pyarrow.csv.read_csv`` (explicit read, parse and convert options, every column float64).
Errors name the file, the line and the column::

    ABD01.trc: line 1093, column 'RSHO.X': 'abc' is not a number (digits, one '.', ...)

The input rules are those of :func:`parse_float` and of each format's row rule
(:class:`_Rows`), applied to the text as Python reads it (``str.splitlines``, ``str.strip``).
pyarrow is never laxer where it is used: a cell it converts to a finite float is one
:func:`parse_float` takes, with the same value (checked in ``tests/test_motion_table.py``);
what it makes null or non-finite (empty cells, ``nan``, ``inf``, ``infinity``, ``1e400``) is
checked again by the row rule, which gives the message or, for the gaps of
``read_table(..., gaps=True)``, the NaN. Where pyarrow refuses a cell or a row, its error
gives the row (``Row #n``, single-threaded reading); the rows before it are read again to
find any earlier error, so the error reported is the file's first, as a row-by-row reader
reports it. Where pyarrow is stricter than the rules (a cell padded with a non-ASCII space,
a quoted cell after spaces), the block is read row by row in Python: same result, slower.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from ..errors import MotionDataError

__all__ = [
    "FORMATS",
    "Head",
    "Table",
    "parse_float",
    "read_lines",
    "read_table",
    "read_text",
]

#: File extension -> table format.
FORMATS = {".csv": "csv", ".mot": "mot", ".sto": "mot", ".trc": "trc"}

#: A number cell: ASCII digits, an optional sign, one decimal point, an optional exponent
#: (and nan/inf, refused by :func:`parse_float` with their own message).
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|[+-]?(nan|inf)", re.IGNORECASE | re.ASCII)
#: Line breaks of str.splitlines that are not \n, \r or \r\n (pyarrow knows only those three).
_OTHER_BREAKS = re.compile("[\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029]")
_ROW_IN_ERROR = re.compile(r"Row #(\d+)")


# --------------------------------------------------------------------------- text
def read_text(path: Path) -> str:
    """The text of a motion file: UTF-8 (a BOM allowed). A MotionDataError naming the file
    when it cannot be read, is not text, or ends inside its last line (a file cut short,
    e.g. by a full disk or an interrupted copy: its last number may be cut too, so it is
    refused rather than read)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except IsADirectoryError:
        raise MotionDataError(f"{path}: is a folder; give a motion file") from None
    except OSError as exc:
        raise MotionDataError(f"{path}: cannot read the file ({exc.strerror})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise MotionDataError(f"{path}: line {line}: byte 0x{data[exc.start]:02x} is not UTF-8 text; save the file "
                              "as UTF-8 (plain text, not a spreadsheet or binary file)") from None
    if "\x00" in text:
        raise MotionDataError(f"{path}: the file holds NUL bytes: it is binary, not a text motion file")
    if text and not text.endswith(("\n", "\r")) and _last_number_cut(text):
        n = text.count("\n") + 1
        raise MotionDataError(f"{path}: line {n}: the file ends inside its last number (no line end, and fewer "
                              "decimals than the line before has there): it was cut short; re-export or copy it "
                              "again")
    return text


def _last_two_lines(text: str) -> list[str]:
    """``text.splitlines()[-2:]``, from the end of the text only (a long file is not split)."""
    size = 4096
    while True:
        tail = text[-size:]
        lines = tail.splitlines()
        if size >= len(text):
            return lines[-2:]
        if len(lines) >= 3:  # the first may be a partial line; the last two are whole
            return lines[-2:]
        size *= 4


def _last_number_cut(text: str) -> bool:
    """A file without a final line end whose last cell has fewer decimals than the same cell
    of the line before: cut inside its last number (a complete file without a final line end,
    as some exporters write, keeps the decimals of its column)."""
    lines = _last_two_lines(text)
    if len(lines) < 2:
        return False

    def last_cell(line):
        cells = re.split(r"[,\t ]+", line.strip())
        return cells[-1] if cells else ""
    a, b = last_cell(lines[-2]), last_cell(lines[-1])
    if not (_NUMBER.fullmatch(a) and _NUMBER.fullmatch(b)):
        return False
    dec = lambda x: len(x.split("e")[0].split("E")[0].partition(".")[2])  # noqa: E731
    return ("." in a and "." not in b) or dec(b) < dec(a)


def read_lines(path: Path, expected: str) -> list[str]:
    """The file's lines without trailing blank ones; a MotionDataError naming the file when
    it cannot be read or is empty (``expected`` says what its first line should be)."""
    lines = read_text(path).splitlines()
    while lines and lines[-1].strip() == "":
        lines.pop()
    if not lines:
        raise MotionDataError(f"{path}: the file is empty; expected {expected}")
    return lines


def _normalised(text: str) -> str:
    """The text with every line break of ``str.splitlines`` as ``\\n`` and its trailing blank
    lines (and final line end) dropped: its lines are ``text.split("\\n")``, numbered from 1."""
    if (any(c in text for c in "\x0b\x0c\x1c\x1d\x1e") if text.isascii() else _OTHER_BREAKS.search(text)):
        text = "\n".join(text.splitlines())
    elif "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    while text:
        j = text.rfind("\n")
        if text[j + 1:].strip() != "":
            break
        text = text[:max(j, 0)]
    return text


def _float_column(col, out: np.ndarray) -> None:
    """A float64 Arrow column into ``out``, nulls as NaN, from its buffers.

    (``to_numpy`` of an array with nulls goes through pyarrow's pandas conversion, which
    imports pandas: 0.35 s of every command's start-up.)"""
    o = 0
    for ch in col.chunks:
        m = len(ch)
        bufs = ch.buffers()
        v = np.frombuffer(bufs[1], dtype=np.float64, count=ch.offset + m)[ch.offset:]
        out[o:o + m] = v
        if ch.null_count:
            bits = np.unpackbits(np.frombuffer(bufs[0], dtype=np.uint8), bitorder="little")
            out[o:o + m][bits[ch.offset:ch.offset + m] == 0] = np.nan
        o += m


class _Cursor:
    """The lines of a normalised text, one at a time, with their 1-based numbers."""

    def __init__(self, text: str):
        self.text, self.pos, self.line = text, 0, 0

    def more(self) -> bool:
        return self.pos <= len(self.text) and bool(self.text)

    def next(self) -> str:
        j = self.text.find("\n", self.pos)
        j = len(self.text) if j < 0 else j
        s = self.text[self.pos:j]
        self.pos, self.line = j + 1, self.line + 1
        return s

    def peek(self) -> str:
        j = self.text.find("\n", self.pos)
        return self.text[self.pos:len(self.text) if j < 0 else j]

    def rest(self) -> str:
        return self.text[self.pos:] if self.pos <= len(self.text) else ""


# --------------------------------------------------------------------------- cells
def parse_float(cell: str, path: Path, line: int, column: str) -> float:
    """One numeric cell, or a MotionDataError naming the file, line and column."""
    text = cell.strip()
    if text == "":
        raise MotionDataError(
            f"{path}: line {line}, column {column!r}: empty cell; every frame needs a value "
            "in every column (fill the gap, or cut the frames out of the file)"
        )
    if not _NUMBER.fullmatch(text):  # float() also takes 1_0.5, full-width digits, "infinity"
        raise MotionDataError(
            f"{path}: line {line}, column {column!r}: {text!r} is not a number (digits, one '.', "
            "optional exponent, e.g. -12.5 or 1.2e-3)"
        )
    try:
        value = float(text)
    except ValueError:
        raise MotionDataError(
            f"{path}: line {line}, column {column!r}: {text!r} is not a number"
        ) from None
    if not math.isfinite(value):
        raise MotionDataError(
            f"{path}: line {line}, column {column!r}: {text!r} is not a finite number "
            "(gaps must be filled before musclefit reads the file)"
        )
    return value


# --------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class Head:
    """What the header block of a file says, before its numbers are read.

    Attributes
    ----------
    path : Path
    format : {"csv", "mot", "trc"}
    columns : tuple of str
        Column names (``()`` for a CSV file with only comment lines). For a .trc:
        ``Frame#``, ``Time``, then ``<marker>.X``, ``.Y``, ``.Z`` of each marker.
    header_line : int
        1-based line of the column names (0 when there are none).
    header : mapping str -> str
        .mot/.sto: the ``key=value`` lines (and ``"name"``, the first line when it is not
        one); .trc: the keys of line 2 with the values of line 3.
    comments : tuple of (int, str)
        CSV: the ``#`` lines before the column names with their line numbers.
    markers : tuple of str
        .trc: the marker names of line 4.
    """

    path: Path
    format: str
    columns: tuple[str, ...]
    header_line: int
    header: Mapping[str, str] = field(default_factory=dict)
    comments: tuple[tuple[int, str], ...] = ()
    markers: tuple[str, ...] = ()


@dataclass(frozen=True)
class Table:
    """A file's numeric table: the :class:`Head` and the numbers as in the file.

    Attributes
    ----------
    head : Head
    data : ndarray (n, k) float64
        Units as in the file; NaN only for the gaps of ``gaps=True``.
    lines : ndarray (n,) of int
        1-based line number of each row.
    """

    head: Head
    data: np.ndarray
    lines: np.ndarray

    @property
    def path(self) -> Path:
        return self.head.path

    @property
    def columns(self) -> tuple[str, ...]:
        return self.head.columns

    def column(self, name: str) -> np.ndarray:
        """The values of one column (a view)."""
        return self.data[:, self.head.columns.index(name)]


def read_table(path: str | os.PathLike, format: str | None = None, *, gaps: bool = False,
               check: Callable[[Head], None] | None = None) -> Table:
    """Read the numeric table of a musclefit motion CSV, an OpenSim .mot/.sto or a .trc file.

    Parameters
    ----------
    path : path-like
    format : {"csv", "mot", "trc"}, optional
        By default from the extension (:data:`FORMATS`).
    gaps : bool
        .trc only: an empty or ``nan`` marker cell, and a row missing its trailing cells,
        is a gap (NaN) instead of an error; Frame# and Time must still be there.
    check : callable(Head), optional
        Called with the parsed header before the numbers are read, so that a caller's
        rules about the header (known columns, units...) are reported before any error in
        the numbers. For a CSV file of comment lines only it is called with ``columns=()``.

    Raises
    ------
    MotionDataError
        Naming the file, the line and the column: unreadable, binary or cut file; a header
        that is not the format's; an empty, NaN or non-numeric cell; a row with the wrong
        number of cells; a blank line between rows; no rows.
    """
    path = Path(path)
    fmt = format or FORMATS.get(path.suffix.lower())
    if fmt not in ("csv", "mot", "trc"):
        raise ValueError(f"unknown table format {format!r}; expected one of csv, mot, trc")
    if gaps and fmt != "trc":
        raise ValueError("gaps=True is for .trc files only")
    cur = _Cursor(_normalised(read_text(path)))
    head = {"csv": _csv_head, "mot": _mot_head, "trc": _trc_head}[fmt](path, cur, check)
    if check is not None:
        check(head)
    if not head.columns:
        raise MotionDataError(f"{path}: line {head.header_line}: no column names")
    first = cur.line + 1
    if fmt == "trc":
        while cur.more() and cur.peek().strip() == "":
            cur.next()  # some writers leave a blank line after the X/Y/Z row
        first = cur.line + 1
    block = cur.rest()
    if not block:
        raise MotionDataError({
            "csv": f"{path}: the file has a header (line {head.header_line}) but no frames",
            "mot": f"{path}: the file has column labels (line {head.header_line}) but no rows",
            "trc": f"{path}: the file has a header but no frames",
        }[fmt])
    rows = _Rows(head, gaps)
    data = rows.read(block, first)
    return Table(head, data, np.arange(first, first + data.shape[0]))


def _csv_head(path: Path, cur: _Cursor, check) -> Head:
    if not cur.more():
        raise MotionDataError(f"{path}: the file is empty; expected a header row starting with 'time'")
    comments = []
    while cur.more() and cur.peek().lstrip().startswith("#"):
        comments.append((cur.line + 1, cur.next()))
    if not cur.more():
        if check is not None:
            check(Head(path, "csv", (), 0, comments=tuple(comments)))
        raise MotionDataError(f"{path}: only comment lines; expected a header row starting with 'time'")
    line = cur.next()
    try:
        cells = next(csv.reader([line], skipinitialspace=True), [])
    except csv.Error as exc:
        raise MotionDataError(f"{path}: line {cur.line}: the column names cannot be read as CSV ({exc})") from None
    return Head(path, "csv", tuple(c.strip() for c in cells), cur.line, comments=tuple(comments))


def _mot_head(path: Path, cur: _Cursor, check) -> Head:
    if not cur.more():
        raise MotionDataError(f"{path}: the file is empty; expected an OpenSim header ending in 'endheader'")
    lines = []
    while True:
        if not cur.more():
            raise MotionDataError(f"{path}: no 'endheader' line; is this an OpenSim .mot/.sto file?")
        ln = cur.next()
        if ln.strip().lower() == "endheader":
            break
        lines.append(ln)
    header: dict[str, str] = {}
    for i, ln in enumerate(lines):
        if "=" in ln:
            k, v = ln.split("=", 1)
            header[k.strip()] = v.strip()
        elif i == 0 and ln.strip():
            header["name"] = ln.strip()
    if not cur.more():
        raise MotionDataError(f"{path}: no column labels after 'endheader' (line {cur.line})")
    ln = cur.next()
    labels = tuple(s.strip() for s in ln.split("\t")) if "\t" in ln else tuple(ln.split())
    if not labels or labels[0].lower() != "time":
        raise MotionDataError(
            f"{path}: line {cur.line}: the first column must be 'time', got {labels[0] if labels else ''!r}"
        )
    if len(set(labels)) != len(labels):
        dup = next(x for x in labels if labels.count(x) > 1)
        raise MotionDataError(f"{path}: line {cur.line}: column {dup!r} appears twice")
    return Head(path, "mot", labels, cur.line, header=MappingProxyType(header))


#: .trc length units and their metres.
TRC_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


def _trc_head(path: Path, cur: _Cursor, check) -> Head:
    if not cur.more():
        raise MotionDataError(f"{path}: the file is empty; expected a .trc header (PathFileType ...)")
    lines = []
    while cur.more() and len(lines) < 5:
        lines.append(cur.next())
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise MotionDataError(
            f"{path}: not a .trc file: expected 'PathFileType' on line 1 and five header lines"
        )
    head = {k.strip(): v.strip() for k, v in zip(lines[1].split("\t"), lines[2].split("\t")) if k.strip()}
    for k in ("DataRate", "NumFrames", "NumMarkers", "Units"):
        if k not in head:
            raise MotionDataError(f"{path}: line 2-3: header key {k!r} is missing")
    if head["Units"] not in TRC_UNITS:
        raise MotionDataError(
            f"{path}: line 3: unit {head['Units']!r} not understood; expected one of {', '.join(TRC_UNITS)}"
        )
    try:
        n_markers = int(head["NumMarkers"])
        int(head["NumFrames"]), float(head["DataRate"])
    except ValueError:
        raise MotionDataError(f"{path}: line 3: NumMarkers/NumFrames/DataRate are not numbers") from None
    cells = lines[3].split("\t")
    if len(cells) < 2 or cells[0].strip() != "Frame#" or cells[1].strip() != "Time":
        raise MotionDataError(f"{path}: line 4: expected 'Frame#', 'Time', then marker names")
    names = [c.strip() for c in cells[2:] if c.strip()]
    if len(names) != n_markers:
        raise MotionDataError(
            f"{path}: line 4 names {len(names)} markers, the header says NumMarkers={n_markers}"
        )
    if len(set(names)) != len(names):
        dup = next(x for x in names if names.count(x) > 1)
        raise MotionDataError(f"{path}: line 4: marker {dup!r} appears twice")
    columns = ("Frame#", "Time") + tuple(f"{m}.{ax}" for m in names for ax in "XYZ")
    return Head(path, "trc", columns, 4, header=MappingProxyType(head), markers=tuple(names))


# --------------------------------------------------------------------------- rows
class _PythonPath(Exception):
    """pyarrow refused what the row rules take: read the block row by row."""


class _Rows:
    """The row rule of a format (the reference: what a row-by-row reader takes) and the
    pyarrow reading of a whole block that gives the same numbers, faster."""

    def __init__(self, head: Head, gaps: bool):
        self.head, self.path, self.k = head, head.path, len(head.columns)
        self.gaps = gaps
        self.row = {"csv": self._csv_row, "mot": self._mot_row, "trc": self._trc_row}[head.format]
        # columns where NaN is a gap, not an error (.trc markers with gaps=True)
        self.gap_cols = np.arange(self.k) >= 2 if gaps else np.zeros(self.k, bool)

    # -- the rules, one row at a time ---------------------------------------------------
    def _cells(self, cells: list[str], no: int) -> list[float]:
        cols = self.head.columns
        return [parse_float(c, self.path, no, cols[j]) for j, c in enumerate(cells)]

    def _csv_row(self, line: str, no: int) -> list[float]:
        if line.strip() == "":
            raise MotionDataError(f"{self.path}: line {no}: blank line between frames; remove it")
        try:
            cells = next(csv.reader([line], skipinitialspace=True), [])
        except csv.Error as exc:
            raise MotionDataError(f"{self.path}: line {no}: not a CSV row ({exc})") from None
        if len(cells) != self.k:
            raise MotionDataError(
                f"{self.path}: line {no}: {len(cells)} cells, the header (line "
                f"{self.head.header_line}) has {self.k} columns"
            )
        return self._cells(cells, no)

    def _mot_row(self, line: str, no: int) -> list[float]:
        cells = line.split("\t") if "\t" in line else line.split()
        # OpenSim pads rows with spaces inside tab-separated cells; a trailing tab is allowed
        if len(cells) == self.k + 1 and cells[-1].strip() == "":
            cells = cells[:-1]
        if len(cells) != self.k:
            raise MotionDataError(
                f"{self.path}: line {no}: {len(cells)} values, the labels (line "
                f"{self.head.header_line}) name {self.k} columns"
            )
        return self._cells(cells, no)

    def _trc_row(self, line: str, no: int) -> list[float]:
        k, c = self.k, line.split("\t")
        while len(c) > k and c[-1].strip() == "":
            c.pop()
        if self.gaps and 2 <= len(c) < k:
            c = c + [""] * (k - len(c))  # the markers the capture lost at the end of this row
        if len(c) != k:
            raise MotionDataError(
                f"{self.path}: line {no}: {len(c)} values, expected {k} (Frame#, Time and "
                f"X/Y/Z of {len(self.head.markers)} markers); a marker may be missing in this frame"
            )
        if not self.gaps:
            return self._cells(c, no)
        cols = self.head.columns
        return [np.nan if j >= 2 and cell.strip().lower() in ("", "nan") else parse_float(cell, self.path, no, cols[j])
                for j, cell in enumerate(c)]

    # -- a block ------------------------------------------------------------------------
    def read(self, block: str, first: int) -> np.ndarray:
        """The rows of ``block`` (lines separated by ``\\n``, the first being line ``first``)."""
        try:
            return self._fast(block, first)
        except _PythonPath:
            return self._python(block, first)

    def _python(self, block: str, first: int) -> np.ndarray:
        rows = [self.row(ln, first + i) for i, ln in enumerate(block.split("\n"))]
        return np.array(rows, dtype=float).reshape(len(rows), self.k)

    def _line(self, block: str, index: int) -> tuple[int, str]:
        """Offset and text of the 0-based line ``index`` of the block."""
        pos = 0
        for _ in range(index):
            pos = block.index("\n", pos) + 1
        end = block.find("\n", pos)
        return pos, block[pos:len(block) if end < 0 else end]

    def _first_error(self, block: str, first: int, index: int, *, before_read: bool = False) -> None:
        """Raise the first error of the block, knowing that its line ``index`` (0-based) is
        refused by pyarrow or holds a cell to check: the lines before it are read again (any
        error there comes first), then that line by the row rule. Returns when the row rule
        takes the line (pyarrow stricter than the rules there). ``before_read``: the lines
        before it are known to be good."""
        pos, line = self._line(block, index)
        if pos > 0 and not before_read:
            self._fast(block[:pos - 1], first)
        self.row(line, first + index)

    def _prepared(self, block: str) -> tuple[str, str]:
        """The block as pyarrow reads it under the format's rule, and the delimiter."""
        fmt = self.head.format
        if fmt == "csv":
            if '"' in block:  # a cleanly quoted cell (as pandas or a spreadsheet writes) unquoted
                block = re.sub(r'(^|,) *"([^"\n,]*)" *(?=,|$)', r"\1\2", block, flags=re.MULTILINE)
            return block, ","
        if fmt == "trc":  # trailing empty cells (beyond the last marker) are not cells
            if "\t\n" in block or " \n" in block or block.endswith(("\t", " ")):
                block = re.sub(r"[\t ]+$", "", block, flags=re.MULTILINE)
            return block, "\t"
        if "\t" in block:  # .mot/.sto: one trailing tab allowed
            if "\t\n" in block or " \n" in block or block.endswith(("\t", " ")):
                block = re.sub(r"\t *$", "", block, flags=re.MULTILINE)
            return block, "\t"
        block = re.sub(r" {2,}", " ", block)  # cells separated by runs of spaces
        return re.sub(r"^ | $", "", block, flags=re.MULTILINE), " "

    def _fast(self, block: str, first: int) -> np.ndarray:
        import pyarrow as pa
        import pyarrow.csv as pacsv

        n = block.count("\n") + 1
        text, delimiter = self._prepared(block)
        names = [f"c{j}" for j in range(self.k)]
        try:
            table = pacsv.read_csv(
                io.BytesIO(text.encode("utf-8")),
                read_options=pacsv.ReadOptions(column_names=names, use_threads=False, block_size=1 << 22),
                parse_options=pacsv.ParseOptions(delimiter=delimiter, quote_char=False, double_quote=False,
                                                 escape_char=False, newlines_in_values=False,
                                                 ignore_empty_lines=False),
                convert_options=pacsv.ConvertOptions(column_types={c: pa.float64() for c in names},
                                                     null_values=[""], true_values=[], false_values=[],
                                                     strings_can_be_null=False, quoted_strings_can_be_null=False,
                                                     decimal_point="."),
            )
        except (pa.ArrowException, ValueError) as exc:
            r = _ROW_IN_ERROR.search(str(exc))
            if r is None or not 1 <= int(r.group(1)) <= n:
                raise _PythonPath from None
            self._first_error(block, first, int(r.group(1)) - 1)
            raise _PythonPath from None
        if table.num_rows != n:
            raise _PythonPath
        data = np.empty((n, self.k))
        for j, col in enumerate(table.columns):
            _float_column(col, data[:, j])  # nulls (empty cells, and every cell of an empty line): NaN
        finite = np.isfinite(data)
        bad = np.flatnonzero(~finite[:, ~self.gap_cols].all(axis=1))
        stop = int(bad[0]) if bad.size else n
        gappy = np.flatnonzero(~finite[:stop].all(axis=1)) if self.gaps else ()
        if len(gappy):
            lines = block.split("\n")
            for i in gappy:  # a gap, or -nan/inf: the row rule decides
                data[i] = self.row(lines[i], first + int(i))
        if bad.size:  # empty, nan, inf, infinity, 1e400, a blank line: the row rule says which and how
            self._first_error(block, first, stop, before_read=True)
            raise _PythonPath
        return data
