"""The one table reader (musclefit.motion.table): pyarrow reads the numbers, the rules stay.

The reference is the row rule (each format's rows read one by one in Python, as musclefit
read them before pyarrow): for any block, the pyarrow reading gives the same numbers or
the same error message.
"""
from __future__ import annotations

import ast
import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from musclefit.errors import MotionDataError
from musclefit.motion import read_motion, read_table
from musclefit.motion.table import Head, _Rows

REPO = Path(__file__).resolve().parents[1]
SETH = REPO / "datasets" / "sources" / "seth2019"
HEAD = "time,humerus.y,humerus.x,humerus.yy"


def _outcome(f):
    try:
        return repr(np.asarray(f()).tolist())  # repr: nan == nan
    except MotionDataError as e:
        return str(e)


def _same_as_reference(fmt, columns, block, gaps=False):
    rows = _Rows(Head(Path("x"), fmt, tuple(columns), 1, markers=("a",) * ((len(columns) - 2) // 3)), gaps)
    fast = _outcome(lambda: rows.read(block, 2))
    slow = _outcome(lambda: rows._python(block, 2))
    assert fast == slow, (block, fast, slow)


def test_pyarrow_number_parsing_is_what_the_rules_need():
    """What pyarrow's float64 conversion takes (it is never laxer than the strict rule
    for a finite value; what it makes non-finite is checked again by the rule)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    def conv(cell):
        try:
            t = pacsv.read_csv(io.BytesIO(f"x\n{cell}\n".encode()), parse_options=pacsv.ParseOptions(ignore_empty_lines=False),
                               convert_options=pacsv.ConvertOptions(column_types={"x": pa.float64()}, null_values=[""]))
            return t.column(0)[0].as_py()
        except pa.ArrowInvalid:
            return "refused"

    assert conv("1_0.5") == conv("\uff11") == conv("0x1A") == conv("1d5") == "refused"
    assert conv("+1") == 1.0 and conv("1e5") == 1e5 and conv(" 1") == 1.0 and conv("1 ") == 1.0
    assert conv("inf") == conv("infinity") == np.inf and np.isnan(conv("nan")) and conv("1e400") == np.inf
    assert conv("") is None


_CELL = st.text(alphabet="0123456789+-.eEnaifINF _x\uff11\xa0\"", max_size=6)


@settings(max_examples=300, deadline=None)
@given(cells=st.lists(st.lists(_CELL, min_size=4, max_size=4), min_size=1, max_size=6))
def test_csv_block_reads_as_the_row_rule_reads_it(cells):
    _same_as_reference("csv", HEAD.split(","), "\n".join(",".join(r) for r in cells))


@settings(max_examples=300, deadline=None)
@given(cells=st.lists(st.lists(_CELL, min_size=3, max_size=6), min_size=1, max_size=6),
       sep=st.sampled_from(["\t", " ", "  ", "\t "]))
def test_mot_block_reads_as_the_row_rule_reads_it(cells, sep):
    _same_as_reference("mot", ["time", "a", "b", "c"], "\n".join(sep.join(r) for r in cells))


@settings(max_examples=300, deadline=None)
@given(cells=st.lists(st.lists(_CELL, min_size=4, max_size=7), min_size=1, max_size=6), gaps=st.booleans())
def test_trc_block_reads_as_the_row_rule_reads_it(cells, gaps):
    _same_as_reference("trc", ["Frame#", "Time", "a.X", "a.Y", "a.Z"], "\n".join("\t".join(r) for r in cells),
                       gaps=gaps)


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=4, max_size=40))
def test_every_finite_double_round_trips_exactly(values):
    block = "\n".join(",".join(repr(v) for v in values[i:i + 4]) for i in range(0, len(values) - 3, 4))
    rows = _Rows(Head(Path("x"), "csv", tuple(HEAD.split(",")), 1), False)
    got = rows.read(block, 2)
    want = np.array([float(v) for v in values[:4 * (len(values) // 4)]]).reshape(-1, 4)
    assert np.array_equal(got, want)


def test_trc_error_names_file_line_and_column(tmp_path):
    src = (SETH / "markers" / "ABD01.trc").read_text().splitlines()
    cells = src[1092].split("\t")
    cells[2] = "abc"  # gu.X
    src[1092] = "\t".join(cells)
    p = tmp_path / "ABD01.trc"
    p.write_text("\n".join(src) + "\n")
    with pytest.raises(MotionDataError, match=r"ABD01\.trc: line 1093, column 'gu\.X': 'abc' is not a number"):
        read_motion(p)


def test_the_first_error_of_the_file_is_reported(tmp_path):
    n = 60000  # more than one pyarrow block
    rows = [f"{i * 0.01:.2f},10.0,-30.0,20.0" for i in range(n)]
    rows[50000] = "500.00,10.0,-30.0,abc"  # a later column, an earlier line ...
    rows[50001] = "500.01,1_0,-30.0,20.0"
    rows[50002] = "500.02,10.0,,20.0"
    rows[50003] = "500.03,10.0"
    p = tmp_path / "m.csv"
    p.write_text("\n".join([HEAD] + rows) + "\n")
    with pytest.raises(MotionDataError, match=r"line 50002, column 'humerus.yy': 'abc' is not a number"):
        read_motion(p)
    rows[50000] = "500.00,10.0,-30.0,20.0"
    p.write_text("\n".join([HEAD] + rows) + "\n")
    with pytest.raises(MotionDataError, match=r"line 50003, column 'humerus.y': '1_0' is not a number"):
        read_motion(p)
    rows[50001] = "500.01,10.0,-30.0,20.0"
    p.write_text("\n".join([HEAD] + rows) + "\n")
    with pytest.raises(MotionDataError, match=r"line 50004, column 'humerus.x': empty cell"):
        read_motion(p)
    rows[50002] = "500.02,10.0,-30.0,20.0"
    p.write_text("\n".join([HEAD] + rows) + "\n")
    with pytest.raises(MotionDataError, match=r"line 50005: 2 cells, the header \(line 1\) has 4 columns"):
        read_motion(p)
    rows[50003] = "500.03,10.0,-30.0,20.0"
    rows[59999] = ""
    rows.append(f"{n * 0.01:.2f},10.0,-30.0,20.0")
    p.write_text("\n".join([HEAD] + rows) + "\n")
    with pytest.raises(MotionDataError, match=r"line 60001: blank line between frames"):
        read_motion(p)


def test_what_pyarrow_refuses_but_the_rules_take_is_read_the_same(tmp_path):
    """A cell padded with a no-break space, a quoted cell after spaces: the row rule reads them."""
    p = tmp_path / "m.csv"
    p.write_text(f'{HEAD}\n0, "10.5" ,-30\xa0,20\n0.01,11,-31,21\n', encoding="utf-8")
    m = read_motion(p, check_units=False)
    assert np.allclose(np.degrees(m.humerus[0]), [10.5, -30, 20]) and m.rows.tolist() == [2, 3]


def test_line_numbers_with_crlf_bom_comments_and_trailing_blank_lines(tmp_path):
    p = tmp_path / "m.csv"
    p.write_bytes(("\ufeff# musclefit motion v1\r\n# note\r\n" + HEAD + "\r\n0,10,-30,20\r\n0.01,x,-30,20\r\n\r\n")
                  .encode())
    with pytest.raises(MotionDataError, match=r"m\.csv: line 5, column 'humerus.y': 'x' is not a number"):
        read_motion(p)


def test_read_table_of_each_format():
    t = read_table(SETH / "ik" / "ABD01.mot")
    assert t.head.format == "mot" and t.columns[0] == "time" and t.data.shape == (1091, 18)
    assert t.lines[0] == 12 and t.head.header["inDegrees"] == "yes"
    t = read_table(SETH / "markers" / "FLX01.trc")
    assert t.head.markers[0] == "gu" and t.columns[:3] == ("Frame#", "Time", "gu.X") and t.lines[0] == 6
    assert t.column("Time")[1] == pytest.approx(0.01)
    t = read_table(REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv")
    assert t.head.comments[0] == (1, "# musclefit motion v1") and t.columns[0] == "time"
    with pytest.raises(ValueError, match="gaps=True is for .trc"):
        read_table(SETH / "ik" / "ABD01.mot", gaps=True)


def test_motion_and_csvio_do_not_import_each_other():
    for name, other in (("motion.py", "csvio"), ("csvio.py", None)):
        tree = ast.parse((REPO / "musclefit" / "motion" / name).read_text())
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        if other:
            assert not any(m and m.endswith(other) for m in imported), name
    # and no other module of musclefit.motion parses cells one by one besides table.py
    for f in ("csvio.py", "trc.py", "opensim_io.py"):
        src = (REPO / "musclefit" / "motion" / f).read_text()
        assert "parse_float" not in src and "read_lines" not in src, f


def test_float_column_nulls_and_chunk_offsets():
    """Arrow columns to numpy from their buffers (no pandas): nulls become NaN, sliced
    chunks keep their offsets."""
    import pyarrow as pa

    from musclefit.motion.table import _float_column

    col = pa.chunked_array([pa.array([1.0, None, 3.0, 4.0])[1:], pa.array([5.0, 6.0]),
                            pa.array([None, 8.0, None, None, 11.0, 12.0, 13.0, 14.0, None, 16.0])[2:]])
    out = np.empty(len(col))
    _float_column(col, out)
    np.testing.assert_array_equal(out, [np.nan, 3.0, 4.0, 5.0, 6.0, np.nan, np.nan, 11.0, 12.0, 13.0, 14.0,
                                        np.nan, 16.0])
