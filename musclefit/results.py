"""The results of a motion: the table, its metadata, and its files.

One row a frame. Three file formats, chosen by the extension:

- ``.csv``: a plain CSV (one header row of column names, one row a frame, empty cells
  where a frame has no value), which ``pandas.read_csv``, R's ``read.csv`` and a
  spreadsheet open with their defaults. The run's metadata goes to a sidecar file
  ``NAME.csv.json`` beside it, which also records the CSV's row count and SHA-256, so a
  sidecar left from another run is recognised and not attached to the wrong data.
- ``.parquet``: the metadata inside the file (schema key ``musclefit``).
- ``.sto`` (OpenSim storage): only the solved frames, since OpenSim's ``Storage`` class (the
  GUI's plotter, the Analyze tool) misreads a ``NaN`` cell and drops a row after it
  (checked with OpenSim 4.6); the frames left out, with their time and status, are listed
  in the sidecar ``NAME.sto.json`` and counted in the header (``dropped_frames=K``).

Every file is written to a temporary file beside the target and moved into place, data
first, sidecar second; :func:`read_results` reads each format back into the same table and
metadata.
"""
from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import MusclefitError

RESULTS_FORMAT = "musclefit-results/2"
STATUS = ("optimal", "optimal_with_reserves", "infeasible", "failed")
SOLVED = ("optimal", "optimal_with_reserves")
FORMATS = (".csv", ".parquet", ".sto")
CSV_BLOCK = 8192  # rows written at a time (bounded copies for long motions)
DIGITS = 6  # significant digits of the numbers written to CSV and .sto (time: all of them)


def sidecar_path(path) -> Path:
    """The metadata file beside a CSV or .sto results file: ``NAME.EXT.json``."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def column_unit(column: str) -> str:
    """The unit of a results column (SI; angles in radians)."""
    if column == "time":
        return "s"
    if column in ("status", "note"):
        return ""
    head = column.split(".")[0]
    if head in ("force", "sc", "ac", "gh", "conoid", "passive") and column != "gh.stability":
        return "N"
    if head == "st" and not column.endswith(".gap"):
        return "N"
    if column.endswith(".gap"):
        return "m"
    if head in ("humerus", "clavicle", "scapula"):
        return "rad"
    if column in ("ik.rms", "ik.max") or column.startswith("ik.error."):
        return "m"
    if column == "ik.jump_deg":
        return "deg"
    if column == "residual.force":
        return "N"
    if column == "residual.moment":
        return "N m"
    if head == "reserve":
        return "N or N m (force or moment equation)"
    return "1"  # activation, stability ratio, objective


@dataclass(repr=False)
class Results:
    """Results of a motion: ``table`` (pandas, one row per frame) and ``metadata`` (dict).

    ``metadata`` records what the run used (model, criterion, backend, the girdle source,
    the hand load of the frames as min and max, ...) and, under ``requested``, what the
    caller asked for (``None`` where a default or the file's value was taken).
    """

    table: "object"
    metadata: dict
    frame_results: list = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return len(self.table)

    @property
    def n_solved(self) -> int:
        return int(self.table["status"].isin(SOLVED).sum())

    def counts(self) -> dict[str, int]:
        """Frames of each status."""
        s = self.table["status"]
        return {k: int((s == k).sum()) for k in STATUS}

    def __repr__(self) -> str:
        c = self.counts()
        m = self.metadata
        part = ", partial" if m.get("partial") else ""
        return (f"<Results {self.n_frames} frames{part}: {self.n_solved} solved ({c['optimal_with_reserves']} with "
                f"reserves), {c['infeasible']} infeasible, {c['failed']} failed; model {m.get('model')}, criterion "
                f"{m.get('criterion')}, backend {m.get('backend')}; {self.table.shape[1]} columns in .table>")

    def write(self, path, partial: bool = False, force: bool = False) -> Path:
        """Write the results to ``path`` (.csv, .parquet or .sto by its extension)."""
        return write_results(self, path, partial=partial, force=force)

    def _write_as(self, path, ext: str, force: bool = False) -> Path:
        if Path(path).suffix.lower() != ext:
            raise MusclefitError(f"{path}: to_{ext[1:]} writes a {ext} file; give a name ending in {ext} "
                                 "(or use Results.write, which takes the format from the extension)")
        return self.write(path, force=force)

    def to_csv(self, path, force: bool = False) -> Path:
        """Write a plain CSV and its ``.csv.json`` sidecar."""
        return self._write_as(path, ".csv", force)

    def to_parquet(self, path, force: bool = False) -> Path:
        """Write Parquet (metadata inside)."""
        return self._write_as(path, ".parquet", force)

    def to_sto(self, path, force: bool = False) -> Path:
        """Write an OpenSim storage of the solved frames and its ``.sto.json`` sidecar."""
        return self._write_as(path, ".sto", force)

    def summary(self, model) -> str:
        return summarise(self, model)

    def report(self, path, model=None):
        """Write the self-contained HTML report (see :func:`musclefit.report.write_report`)."""
        from .report import write_report

        return write_report(self, path, model=model)


# --------------------------------------------------------------------------- writing
def _is_results_file(path: Path) -> bool:
    """Whether an existing file is a musclefit results file of its extension's format."""
    from .filekinds import kind_of

    if path.suffix.lower() == ".parquet":
        try:

            return _parquet_metadata(path) is not None
        except Exception:  # noqa: BLE001  not a Parquet file at all
            return False
    if path.name.lower().endswith((".csv.json", ".sto.json")):
        try:
            return json.loads(path.read_text(encoding="utf-8")).get("format", "").startswith("musclefit-results/")
        except (OSError, ValueError, AttributeError):
            return False
    return kind_of(path) == "results"


def _parquet_metadata(path: Path) -> bytes | None:
    """The musclefit metadata of a Parquet file: in the file's footer (written last by the
    streaming writer) or, for files of earlier versions, in the Arrow schema."""
    import pyarrow.parquet as pq

    kv = pq.read_metadata(path).metadata or {}
    if b"musclefit" in kv:
        return kv[b"musclefit"]
    return (pq.read_schema(path).metadata or {}).get(b"musclefit")


def _remove_stale_temporaries(path: Path) -> None:
    """Temporaries of this output left by a process that died (SIGKILL, power loss): the
    writer names them ``.NAME.tmpPID`` (and ``.NAME.tmpPIDbody``, a .sto's rows before its
    header); those whose process is gone are removed."""
    import re

    from .model.cache import _pid_alive as _alive

    for t in path.parent.glob(f".{glob_escape(path.name)}.tmp*"):
        m = re.fullmatch(r"(\d+)(body)?", t.name.rsplit(".tmp", 1)[-1])
        pid = m.group(1) if m else ""
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            try:
                t.unlink()
            except OSError:
                pass


def glob_escape(name: str) -> str:
    import glob

    return glob.escape(name)


def check_output(path, inputs=(), force: bool = False) -> Path:
    """Refuse, before any work, an output path that cannot be written or would replace an
    input or a file that is not musclefit's.

    An existing file is replaced only when it is a musclefit results file of the same
    format (and its sidecar, when there is one), unless ``force``; never when it is an
    input of the run or write-protected. Temporaries of this output that a dead process
    left are removed.

    Raises
    ------
    MusclefitError
        Unknown extension, missing or read-only folder, a folder given as a file, a
        write-protected existing file, a file that is not musclefit results (without
        ``force``), or a path (or its sidecar) that is one of ``inputs``.
    """
    path = Path(path)
    if path.is_dir():  # (before the format: a folder has no suffix, or one that looks like a format)
        raise MusclefitError(f"{path}: is a folder; -o names the results file, e.g. {path / 'results.csv'}")
    if path.suffix.lower() not in FORMATS:
        raise MusclefitError(f"{path}: unknown results format {path.suffix!r}; use .csv, .parquet or .sto")
    d = path.parent if str(path.parent) else Path(".")
    if not d.is_dir():
        raise MusclefitError(f"{path}: the folder {d} does not exist; create it or choose another -o")
    if not os.access(d, os.W_OK):
        raise MusclefitError(f"{path}: the folder {d} is not writable; choose another -o")
    targets = [path] + ([sidecar_path(path)] if path.suffix.lower() != ".parquet" else [])
    for t in targets:
        for i in inputs:
            if t.exists() and Path(i).exists() and os.path.samefile(t, i):
                raise MusclefitError(f"{t}: is an input of this run ({i}); results never replace an input: "
                                     "choose another -o")
        # the mode bits, not only access(): root may write a read-only file, but a user who
        # protected a file meant it to stay
        if t.exists() and (not os.access(t, os.W_OK) or not t.stat().st_mode & 0o222):
            raise MusclefitError(f"{t}: exists and is write-protected; musclefit does not replace it: "
                                 "choose another -o or remove the file")
        if t.exists() and not force and not _is_results_file(t):
            raise MusclefitError(f"{t}: exists and is not a musclefit results file of this format; musclefit "
                                 "replaces only its own results: choose another -o (or pass --force)")
    _remove_stale_temporaries(path)
    if path.suffix.lower() != ".parquet":
        _remove_stale_temporaries(sidecar_path(path))
    return path


_POW10_MIN = -330
with np.errstate(over="ignore", under="ignore"):  # 1e-330 is 0 and 1e309 inf: never used
    _POW10 = np.power(10.0, np.arange(_POW10_MIN, -_POW10_MIN + 1, dtype=float))


def round_significant(a: np.ndarray, digits: int) -> np.ndarray:
    """``a`` rounded to ``digits`` significant digits (NaN, inf and 0 unchanged).

    ``round(a * f) / f`` with ``f = 10**(digits - 1 - floor(log10|a|))`` taken from a table
    of the same powers (``np.power``; 1.7x faster than computing them); where ``f`` is not
    a finite double (``|a|`` below about ``1e-303``) the number is rounded through its
    decimal text instead (it had come out NaN, an empty cell)."""
    a = np.asarray(a, dtype=float)
    shape, a = a.shape, a.reshape(-1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        k = np.log10(np.abs(a))
        np.floor(k, out=k)
        np.subtract(digits - 1, k, out=k)
        ok = np.isfinite(a) & (a != 0)
        i = np.where(ok, np.minimum(k, -_POW10_MIN), 0.0).astype(np.intp)  # (beyond the table: inf)
        i -= _POW10_MIN
        f = _POW10[i]
        r = a * f
        np.round(r, out=r)
        r /= f
        out = np.where(ok, r, a)
    tiny = ok & ~np.isfinite(f)
    if tiny.any():
        out[tiny] = [float(f"{x:.{digits}g}") for x in a[tiny]]
    return out.reshape(shape)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


TEXT_COLUMNS = ("status", "note")


def _float_array(x: np.ndarray):
    """A float64 Arrow array of ``x``, NaN as null (as ``Table.from_pandas`` makes it: an
    empty CSV cell), built from buffers: ``pa.array`` imports pandas."""
    import pyarrow as pa

    x = np.ascontiguousarray(x, dtype=float)
    nan = np.isnan(x)
    valid = pa.py_buffer(np.packbits(~nan, bitorder="little")) if nan.any() else None
    return pa.Array.from_buffers(pa.float64(), x.size, [valid, pa.py_buffer(x)], null_count=int(nan.sum()))


def _string_array(strings):
    """A UTF-8 Arrow array of ``strings``, from buffers (``pa.array`` imports pandas)."""
    import pyarrow as pa

    enc = [str(s).encode("utf-8") for s in strings]
    off = np.zeros(len(enc) + 1, dtype=np.int64)
    np.cumsum([len(e) for e in enc], out=off[1:])
    return pa.Array.from_buffers(pa.large_string(), len(enc), [None, pa.py_buffer(off), pa.py_buffer(b"".join(enc))])


class ResultRows:
    """A chunk of results rows as numpy arrays, in the column order of a results table:
    ``time``, ``status``, the numeric block (``names``, one column of ``block`` each),
    ``note``, ``implausible``, then ``extra`` (the IK fit's columns).

    What a streamed run hands its writer (:func:`musclefit.pipeline.solve_motion_to_file`):
    CSV is written from it and the summary counted from it without pandas, whose import is
    a third of a second of every command's start-up. :meth:`to_pandas` gives the table
    :func:`musclefit.solve_motion` returns (built the same way as before).
    """

    __slots__ = ("time", "status", "names", "block", "note", "implausible", "extra", "_index")

    def __init__(self, *, time, status, names, block, note, implausible, extra):
        self.time = np.asarray(time, dtype=float)
        self.status = list(status)
        self.names = list(names)
        self.block = block
        self.note = list(note)
        self.implausible = np.asarray(implausible, dtype=float)
        self.extra = dict(extra)
        self._index = {c: j for j, c in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.status)

    @property
    def columns(self) -> list[str]:
        return ["time", "status", *self.names, "note", "implausible", *self.extra]

    def column(self, name: str) -> np.ndarray:
        """One column as an array (text columns as object arrays)."""
        if name in self._index:
            return self.block[:, self._index[name]]
        if name in ("status", "note"):
            return np.array(getattr(self, name), dtype=object)
        if name in ("time", "implausible"):
            return getattr(self, name)
        return np.asarray(self.extra[name])

    def numbers(self, names) -> np.ndarray:
        """The columns ``names`` as one (rows, len(names)) float array."""
        idx = [self._index.get(c) for c in names]
        if all(j is not None for j in idx):
            return self.block[:, idx]
        return np.column_stack([self.column(c).astype(float) for c in names]) if names else \
            np.zeros((len(self), 0))

    def to_pandas(self):
        import pandas as pd

        t = pd.DataFrame(self.block, columns=self.names)
        t.insert(0, "status", self.status)
        t.insert(0, "time", self.time)
        t["note"] = self.note
        t["implausible"] = self.implausible
        for c, a in self.extra.items():
            t[c] = a
        return t


def _numeric_columns(table) -> list[str]:
    return [c for c in table.columns if c != "time" and c not in TEXT_COLUMNS]


class ResultsWriter:
    """Writes a results file chunk by chunk, so that memory does not grow with the frames.

    ``append(table)`` adds rows (the chunk's pandas table or :class:`ResultRows`, every
    chunk with the same columns; CSV is written from ResultRows without pandas); ``finish(metadata)`` completes the file at ``path`` (or, ``partial=True``, at
    the partial path given) with its sidecar or, for Parquet, its footer metadata; until
    then the rows are in a temporary file ``.NAME.tmpPID`` beside it (removed by
    :meth:`abandon`, by ``close`` without finishing, or by the next run if this process
    dies). The finished data file and its sidecar are moved into place, data first.

    Formats: CSV (rows appended as they come), Parquet (one row group a chunk, metadata
    written in the footer at the end), ``.sto`` (solved rows to a body file, the header,
    which counts them, written in front at the end; the unsolved frames' time, status and
    note kept for the sidecar).
    """

    def __init__(self, path, force: bool = False, check: bool = True):
        self.path = check_output(path, force=force) if check else Path(path)
        self.ext = self.path.suffix.lower()
        self.rows = 0
        self.columns: list | None = None
        self._tmp = self.path.with_name(f".{self.path.name}.tmp{os.getpid()}")
        self._fh = None
        self._pq = None
        self._schema = None
        self._dropped: list[dict] = []
        self._sto_cols: list | None = None
        self._closed = False
        self._template = None

    # -- rows
    def append(self, table) -> None:
        """Add the rows of ``table`` (a chunk of a results table: pandas, or
        :class:`ResultRows`, which CSV writes without pandas)."""
        import pyarrow as pa

        if isinstance(table, ResultRows) and (self.ext != ".csv" or len(table) == 0):
            table = table.to_pandas()
        if len(table) == 0:
            if self._template is None:
                self._template = table  # the columns and types of an empty table, for Parquet
            return
        if self.columns is None:
            self.columns = list(table.columns)
        elif list(table.columns) != self.columns:
            raise MusclefitError(f"{self.path}: a chunk has other columns than the first; nothing more was written")
        try:
            if self.ext == ".csv":
                if self._fh is None:
                    self._fh = open(self._tmp, "wb")
                num = _numeric_columns(table)
                if isinstance(table, ResultRows):
                    self._append_csv_rows(table, num)
                else:
                    self._append_csv_pandas(table, num)
            elif self.ext == ".parquet":
                import pyarrow.parquet as pq

                tbl = pa.Table.from_pandas(table, preserve_index=False, schema=self._schema)
                if self._pq is None:
                    self._schema = tbl.schema
                    self._pq = pq.ParquetWriter(self._tmp, self._schema)
                self._pq.write_table(tbl)
            else:
                self._append_sto(table)
        except OSError as e:
            self.abandon()
            raise MusclefitError(f"{self.path}: could not write the results ({e.strerror or e}); nothing was "
                                 "replaced") from None
        self.rows += len(table)

    def _append_csv_rows(self, rows: ResultRows, num: list) -> None:
        """CSV from :class:`ResultRows`: the same cells as through pandas (numbers rounded
        to DIGITS significant digits, text quoted where needed)."""
        import pyarrow as pa
        import pyarrow.csv as pacsv

        values = round_significant(rows.numbers(num), DIGITS)
        pos = {c: j for j, c in enumerate(num)}
        for start in range(0, len(rows), CSV_BLOCK):
            sl = slice(start, start + CSV_BLOCK)
            cols = [_float_array(rows.time[sl]) if c == "time" else _string_array(getattr(rows, c)[sl])
                    if c in TEXT_COLUMNS else _float_array(values[sl, pos[c]]) for c in rows.columns]
            pacsv.write_csv(pa.Table.from_arrays(cols, names=rows.columns), self._fh,
                            pacsv.WriteOptions(quoting_style="needed", include_header=self.rows == 0 and start == 0))

    def _append_csv_pandas(self, table, num: list) -> None:
        """CSV from a pandas table: the cells of ``Table.from_pandas`` of the rounded table
        (NaN and missing text as empty cells), the numbers of each block rounded together
        and handed to Arrow from their buffers (``from_pandas`` of the whole table, and
        setting the rounded columns back into a copy, were most of the time of writing a
        trial)."""
        import pyarrow as pa
        import pyarrow.csv as pacsv

        pos = {c: j for j, c in enumerate(num)}
        names = [str(c) for c in table.columns]
        for start in range(0, len(table), CSV_BLOCK):
            block = table.iloc[start:start + CSV_BLOCK]
            # a block at a time: the rounding's temporaries are several times the numbers
            values = round_significant(block[num].to_numpy(dtype=float), DIGITS)
            cols = [_float_array(values[:, pos[c]]) if c in pos else pa.Array.from_pandas(block[c])
                    for c in table.columns]
            pacsv.write_csv(pa.Table.from_arrays(cols, names=names), self._fh,
                            pacsv.WriteOptions(quoting_style="needed", include_header=self.rows == 0 and start == 0))

    def _append_sto(self, table) -> None:
        solved = table["status"].isin(SOLVED).to_numpy()
        notes = table["note"] if "note" in table.columns else None
        for i in np.flatnonzero(~solved):
            self._dropped.append(dict(row=self.rows + int(i), time=float(table["time"].iat[i]),
                                      status=str(table["status"].iat[i]),
                                      note="" if notes is None else str(notes.iat[i])))
        t = table.loc[solved]
        if self._sto_cols is None:
            self._sto_cols = ["time"] + _numeric_columns(table)
        if self._fh is None:
            self._fh = open(self._tmp.with_name(self._tmp.name + "body"), "w", encoding="utf-8", newline="\n")
        values = t[self._sto_cols].to_numpy(dtype=float)
        values[:, 1:] = round_significant(values[:, 1:], DIGITS)
        with_res = (t["status"] == "optimal_with_reserves").to_numpy(dtype=float)
        for row, r in zip(values, with_res):
            # NaN cannot occur in a solved frame's numbers except where a column does not
            # apply (reserves of a frame that did not need them): written as 0 there.
            cells = [repr(float(row[0])), f"{r:g}"] + [f"{x + 0.0:.{DIGITS}g}" if np.isfinite(x) else "0"
                                                       for x in row[1:]]
            self._fh.write("\t".join(cells) + "\n")

    # -- the end
    def finish(self, metadata: dict, partial: bool = False, path=None) -> Path:
        """Complete the file (at ``path`` if given: the partial file of an interrupted run)
        with ``metadata``; returns where it is."""
        import shutil

        target = Path(path) if path is not None else self.path
        meta = dict(metadata)
        if partial:
            meta["partial"] = True
        side = sidecar_path(target)
        side_tmp = side.with_name(f".{side.name}.tmp{os.getpid()}")
        try:
            extra: dict = {}
            if self.ext == ".csv":
                if self._fh is None:  # no rows: the header alone
                    self._fh = open(self._tmp, "wb")
                    if self.columns:
                        self._fh.write((",".join(self.columns) + "\n").encode())
                self._fh.close()
            elif self.ext == ".parquet":
                if self._pq is None:  # no rows: the schema alone
                    import pyarrow as pa
                    import pyarrow.parquet as pq

                    empty = pa.Table.from_pandas(self._template, preserve_index=False)
                    self._pq = pq.ParquetWriter(self._tmp, empty.schema)
                    self._pq.write_table(empty)
                self._pq.add_key_value_metadata({"musclefit": json.dumps(meta, default=str)})
                self._pq.close()
            else:
                body = self._tmp.with_name(self._tmp.name + "body")
                if self._fh is None:
                    self._fh = open(body, "w", encoding="utf-8")
                self._fh.close()
                cols = self._sto_cols or ["time"]
                n_solved = self.rows - len(self._dropped)
                header = [f"musclefit {meta.get('model')} {meta.get('criterion')}", "version=1", f"nRows={n_solved}",
                          f"nColumns={len(cols) + 1}", "inDegrees=no", f"dropped_frames={len(self._dropped)}",
                          "endheader", "\t".join(["time", "with_reserves"] + cols[1:])]
                with open(self._tmp, "w", encoding="utf-8", newline="\n") as out, open(body, encoding="utf-8") as src:
                    out.write("\n".join(header) + "\n")
                    shutil.copyfileobj(src, out, 1 << 20)
                body.unlink()
                extra["dropped_frames"] = self._dropped
            self._fh = self._pq = None
            if self.ext != ".parquet":
                rows = self.rows - len(extra.get("dropped_frames", []))
                side_doc = dict(format=RESULTS_FORMAT, data_file=target.name, rows=rows, sha256=_sha256(self._tmp),
                                metadata=meta, units={c: column_unit(c) for c in (self.columns or [])}, **extra)
                side_tmp.write_text(json.dumps(side_doc, indent=1, default=str) + "\n", encoding="utf-8")
            os.replace(self._tmp, target)
            if self.ext != ".parquet":
                os.replace(side_tmp, side)
        except OSError as e:
            raise MusclefitError(f"{target}: could not write the results ({e.strerror or e}); nothing was replaced"
                                 ) from None
        finally:
            self._closed = True
            self.abandon()
            if side_tmp.exists():
                side_tmp.unlink()
        return target

    def abandon(self) -> None:
        """Close and remove the temporary files (nothing at the target is touched)."""
        for h in (self._fh, self._pq):
            try:
                if h is not None:
                    h.close()
            except Exception:  # noqa: BLE001  closing a writer whose file is gone
                pass
        self._fh = self._pq = None
        for t in (self._tmp, self._tmp.with_name(self._tmp.name + "body")):
            if t.exists():
                t.unlink()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.abandon()
        return False


def write_results(res: Results, path, partial: bool = False, force: bool = False) -> Path:
    """Write results to ``path`` (.csv, .parquet or .sto by extension), atomically.

    The data go to a temporary file beside ``path``, then the sidecar (.csv, .sto) with
    the metadata and the data file's checksum; both are moved into place, data first. On
    any failure nothing is left but what was there before, and the error names ``path``.
    (The same :class:`ResultsWriter` that ``musclefit solve`` streams chunks through.)
    """
    with ResultsWriter(path, force=force) as w:
        for start in range(0, max(len(res.table), 1), 65536):
            w.append(res.table.iloc[start:start + 65536])
        if w.columns is None:
            w.columns = list(res.table.columns)
        return w.finish(res.metadata, partial=partial)


# --------------------------------------------------------------------------- reading
def _read_sidecar(path: Path) -> dict | None:
    """The sidecar of ``path`` if it exists and belongs to this very file, else None (warned)."""
    side = sidecar_path(path)
    if not side.exists():
        return None
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
        ok = isinstance(doc, dict) and doc.get("sha256") == _sha256(path)
    except (OSError, ValueError):
        doc, ok = None, False
    if not ok:
        warnings.warn(f"{side}: does not belong to {path.name} (its checksum differs, or it is not a musclefit "
                      "sidecar); the results are read without metadata", stacklevel=3)
        return None
    return doc


def _not_results(path: Path, what: str) -> MusclefitError:
    return MusclefitError(f"{path}: {what}; is this a musclefit results file? (a motion file is solved with "
                          "'musclefit solve', not read as results)")


def read_results(path) -> Results:
    """Read a results file written by musclefit (.csv with or without its sidecar, .parquet, .sto).

    Returns the same table and metadata as were written (numbers to six significant
    digits for CSV and .sto; a .sto read with its sidecar gets its dropped frames back as
    rows without numbers).
    """
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise MusclefitError(f"{path}: no such results file")
    ext = path.suffix.lower()
    if ext == ".parquet":
        import pyarrow.parquet as pq

        try:
            t = pq.read_table(path)
        except Exception as e:  # noqa: BLE001  pyarrow raises several kinds for a damaged file
            raise MusclefitError(f"{path}: cannot be read as musclefit results (not a readable Parquet file: {e})"
                                 ) from None
        meta = json.loads(_parquet_metadata(path) or b"{}")
        table = t.to_pandas()
    elif ext == ".csv":
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            first = fh.readline()
            second = fh.readline()
        if first.startswith("# musclefit results v1"):  # files of musclefit 0.1's first release
            meta = json.loads(second[1:].strip())
            table = pd.read_csv(path, skiprows=2)
        else:
            try:
                table = pd.read_csv(path, encoding="utf-8-sig", comment="#" if first.startswith("#") else None)
            except (ValueError, pd.errors.ParserError) as e:
                raise MusclefitError(f"{path}: cannot be read as musclefit results (not a readable CSV: {e})") from None
            doc = _read_sidecar(path)
            meta = doc["metadata"] if doc else {}
    elif ext == ".sto":
        from .errors import MotionDataError
        from .motion.table import read_table

        try:
            st = read_table(path, "mot")
        except MotionDataError as e:
            raise _not_results(path, f"not a readable OpenSim storage ({e})") from None
        table = pd.DataFrame(st.data, columns=list(st.columns))
        if "with_reserves" not in table.columns:
            raise _not_results(path, "no 'with_reserves' column")
        status = np.where(table["with_reserves"] > 0, "optimal_with_reserves", "optimal")
        rest = table.drop(columns=["time", "with_reserves"])
        table = pd.concat([table[["time"]], pd.DataFrame({"status": status}), rest], axis=1)
        doc = _read_sidecar(path)
        meta = doc["metadata"] if doc else {}
        if doc and doc.get("dropped_frames"):
            gone = pd.DataFrame({"time": [d["time"] for d in doc["dropped_frames"]],
                                 "status": [d["status"] for d in doc["dropped_frames"]],
                                 "note": [d.get("note", "") for d in doc["dropped_frames"]]})
            table = pd.concat([table, gone], ignore_index=True).sort_values("time", kind="stable")
            table = table.reset_index(drop=True)
        reserve_cols = [c for c in table.columns if c.startswith("reserve.")]
        if reserve_cols:  # written as 0 for the frames that needed none; they have none
            table.loc[table["status"] == "optimal", reserve_cols] = np.nan
    else:
        raise MusclefitError(f"{path}: results are read from .csv, .parquet or .sto files")
    if "status" not in table.columns and "humerus.y" in table.columns:
        raise MusclefitError(f"{path}: is a motion file (it has humerus.y and no status column), not results: "
                             "solve it with 'musclefit solve'")
    for need in ("time", "status"):
        if need not in table.columns:
            raise _not_results(path, f"no {need!r} column")
    # an empty note is an empty cell in CSV and absent from a .sto's solved rows
    table = table.copy()  # one block (the .sto reader built it column by column)
    table["note"] = table["note"].astype(object).fillna("").astype(str) if "note" in table.columns else ""
    return Results(table, meta)


# --------------------------------------------------------------------------- summary
_SUMMARY_MAX = {"gh": "gh.magnitude", "stab": "gh.stability", "res_f": "residual.force", "res_m": "residual.moment"}


class SummaryStats:
    """What the summary of a run says, accumulated chunk by chunk (:meth:`update`), so a
    streamed run needs no table in memory: counts, each group's peak force, the passive
    share, the peak GH force, the worst stability ratio, the largest residuals and the
    first unsolved frames."""

    def __init__(self, model):
        self.groups = {g: [f"force.{e}" for e in els] for g, els in model.groups.items()}
        self.n = 0
        self.counts = {k: 0 for k in STATUS}
        self.peak = {g: -np.inf for g in self.groups}
        self.total = {g: 0.0 for g in self.groups}
        self.passive = {g: 0.0 for g in self.groups}
        self.has_passive = False
        self.gh = self.stab = self.res_f = self.res_m = -np.inf
        self.bad_times: list[float] = []

    def update(self, t) -> "SummaryStats":
        """Count the rows of ``t`` (a pandas results table or :class:`ResultRows`)."""
        if isinstance(t, ResultRows):
            col, cols = t.column, set(t.columns)
        else:
            col, cols = (lambda c: t[c].to_numpy()), set(t.columns)
        self.n += len(t)
        s = np.asarray(col("status"), dtype=object)
        for k in STATUS:
            self.counts[k] += int((s == k).sum())
        ok = np.isin(s, list(SOLVED))
        if ok.any():
            for g, names in self.groups.items():
                f = np.column_stack([np.asarray(col(c), dtype=float)[ok] for c in names])
                self.peak[g] = max(self.peak[g], float(f.sum(axis=1).max()))
                self.total[g] += float(f.sum())
                if f"passive.{g}" in cols:
                    self.has_passive = True
                    self.passive[g] += float(np.nansum(np.asarray(col(f"passive.{g}"), dtype=float)[ok]))
            # (as pandas' max: NaN skipped, NaN if all are)
            for a in ("gh", "stab", "res_f", "res_m"):
                v = np.asarray(col(_SUMMARY_MAX[a]), dtype=float)[ok]
                v = v[~np.isnan(v)]
                setattr(self, a, max(getattr(self, a), float(v.max()) if v.size else float("nan")))
        if len(self.bad_times) < 10:
            self.bad_times += [float(x) for x in np.asarray(col("time"), dtype=float)[~ok][:10 - len(self.bad_times)]]
        return self

    @property
    def solved(self) -> int:
        return self.counts["optimal"] + self.counts["optimal_with_reserves"]

    def lines(self, m: dict) -> str:
        """The lines ``musclefit solve`` prints, with the run's metadata ``m``."""
        n = self.n
        counts = self.counts
        lines = [f"frames: {n}  solved: {self.solved} (with reserves {counts['optimal_with_reserves']})  "
                 f"infeasible: {counts['infeasible']}  failed: {counts['failed']}"]
        wall = m.get("wall_time_s", float("nan"))
        lines.append(f"criterion {m.get('criterion')}, backend {m.get('backend')} "
                     f"(used: {', '.join(m.get('backends_used', []))}), mode {m.get('mode')}, girdle {m.get('girdle')}")
        lines.append(f"solve time: {wall:.2f} s ({n / wall:.0f} frames/s; building the frames and solving them, "
                     "not reading, model loading or start-up)")
        ik = m.get("ik")
        if isinstance(ik, dict):
            pl = ik.get("placement")
            fitted = f"markers placed on {pl['source']}" if isinstance(pl, dict) else str(ik.get("markers"))
            lines.append(f"landmark IK: {fitted}; marker RMS per frame median {ik.get('rms_median_mm', float('nan')):.1f}"
                         f" mm, max {ik.get('rms_max_mm', float('nan')):.1f} mm; {ik.get('flagged', 0)} frame(s) above "
                         f"{ik.get('threshold_mm', float('nan')):g} mm flagged (column ik.flagged)")
        cut = m.get("cutoff")
        if isinstance(cut, dict) and cut.get("cutoff_hz") is not None:
            how = ("residual analysis" + (f"; data pre-filtered, analysed at {cut['effective_rate_hz']:.0f} Hz"
                                          if cut.get("coloured_noise") else "")) if cut.get("chosen") == "auto" else "given"
            lines.append(f"dynamic terms: low-pass cut-off {cut['cutoff_hz']:.2f} Hz ({how})")
        if self.solved:
            lines.append("peak force of each muscle group [N]:")
            lines.append("  " + ", ".join(f"{g} {p:.0f}" for g, p in self.peak.items()))
            if self.has_passive:
                share = [f"{g} {100 * self.passive[g] / self.total[g]:.0f}%" if self.total[g] > 0 else f"{g} -"
                         for g in self.groups]
                lines.append("passive share of each group's force (all solved frames): " + ", ".join(share))
            lines.append(f"peak GH force: {self.gh:.1f} N; worst stability ratio: "
                         f"{self.stab:.3f} (<= 1 inside the glenoid limits)")
            lines.append(f"largest equilibrium residual: {self.res_f:.2e} N, {self.res_m:.2e} N m")
        if self.bad_times:
            lines.append(f"frames not solved (first 10, time s): {', '.join(f'{x:.3f}' for x in self.bad_times)}")
        lines.extend(m.get("diagnosis") or [])
        return "\n".join(lines)


def summarise(res: Results, model) -> str:
    """The lines ``musclefit solve`` prints: counts, time, peak forces, residuals."""
    return SummaryStats(model).update(res.table).lines(res.metadata)
