"""Results files as a user meets them: plain CSV with a sidecar, Parquet, OpenSim .sto with
unsolved frames, the default output place, what the metadata records, refusals before solving."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pandas as pd
import pytest

from musclefit.errors import MusclefitError
from musclefit.motion import read_motion, write_motion_csv
from musclefit.results import Results, read_results, sidecar_path, write_results

from conftest import REPO

ABD01 = REPO / "datasets" / "motion" / "seth2019" / "ABD01.csv"
ABD21 = REPO / "datasets" / "motion" / "seth2019" / "ABD21.csv"


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "musclefit.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd)


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    p = tmp_path_factory.mktemp("motion") / "abd01_short.csv"
    write_motion_csv(read_motion(ABD01)[::60], p)  # 19 frames
    return p


@pytest.fixture(scope="module")
def unsolved_results(short):
    """19 frames solved with passive forces on seed 001's parameters: some are infeasible."""
    import musclefit

    res = musclefit.solve_motion(musclefit.load_model("das4_shoulder_barrientos2005"), read_motion(short),
                                 passive=True, conoid=False)
    assert 0 < res.n_solved < res.n_frames, "expected some infeasible and some solved frames"
    return res


# --------------------------------------------------------------------------- CSV
def test_csv_opens_with_every_reader_default(tmp_path, unsolved_results):
    out = write_results(unsolved_results, tmp_path / "r.csv")
    text = out.read_text()
    assert not text.startswith("#") and "\n#" not in text
    rows = list(csv.reader(text.splitlines()))  # the standard library's default dialect
    assert len({len(r) for r in rows}) == 1 and len(rows) == unsolved_results.n_frames + 1
    assert rows[0][:3] == ["time", "status", "objective"]
    assert "nan" not in text.lower()  # a frame without numbers has empty cells, which every tool reads as missing
    t = pd.read_csv(out)  # pandas with its defaults
    assert list(t.columns) == list(unsolved_results.table.columns)
    bad = t["status"] == "infeasible"
    assert bad.any() and t.loc[bad, "force.delt_scap_1"].isna().all()
    assert t.loc[~bad, "force.delt_scap_1"].notna().all()


def test_a_long_table_is_written_in_bounded_memory(tmp_path, unsolved_results):
    """A table in memory (``solve_motion`` of a long motion) is rounded and written a block
    at a time: the writer's peak allocation stays near one block's rounding, not a few
    copies of the whole table (which took a 100,000-frame run from 0.7 to 1.2 GB)."""
    import tracemalloc

    from musclefit import results

    t = unsolved_results.table
    big = pd.concat([t] * (6 * results.CSV_BLOCK // len(t) + 1), ignore_index=True)  # 6 blocks
    numeric = big.select_dtypes("number").to_numpy().nbytes
    tracemalloc.start()
    try:
        Results(big, unsolved_results.metadata, []).to_csv(tmp_path / "long.csv")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2.0 * numeric, (peak, numeric)  # whole-table rounding: 5x
    back = pd.read_csv(tmp_path / "long.csv")
    assert len(back) == len(big) and list(back.columns) == list(big.columns)


def test_csv_sidecar_has_the_metadata_and_the_checksum(tmp_path, unsolved_results):
    import hashlib

    out = write_results(unsolved_results, tmp_path / "r.csv")
    side = sidecar_path(out)
    assert side.name == "r.csv.json"
    doc = json.loads(side.read_text())
    assert doc["format"] == "musclefit-results/2" and doc["data_file"] == "r.csv"
    assert doc["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    assert doc["rows"] == unsolved_results.n_frames
    assert doc["units"]["force.delt_scap_1"] == "N" and doc["units"]["humerus.elevation"] == "rad"
    assert doc["units"]["time"] == "s" and doc["units"]["residual.moment"] == "N m"
    back = read_results(out)
    assert back.metadata == json.loads(json.dumps(unsolved_results.metadata, default=str))
    assert list(back.table["status"]) == list(unsolved_results.table["status"])
    num = [c for c in back.table.columns if c not in ("time", "status", "note")]
    assert list(back.table["note"]) == list(unsolved_results.table["note"])
    a, b = back.table[num].to_numpy(float), unsolved_results.table[num].to_numpy(float)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.allclose(a[~np.isnan(a)], b[~np.isnan(b)], rtol=1e-5, atol=1e-12)  # six significant digits


def test_csv_without_or_with_a_stale_sidecar(tmp_path, unsolved_results):
    out = write_results(unsolved_results, tmp_path / "r.csv")
    side = sidecar_path(out)
    stale = side.read_text()
    side.unlink()
    res = read_results(out)  # no sidecar: the table, no metadata
    assert res.metadata == {} and len(res.table) == unsolved_results.n_frames
    side.write_text(stale)
    out.write_text(out.read_text().replace("infeasible", "failed", 1))  # the CSV changed after its sidecar
    with pytest.warns(UserWarning, match=r"r\.csv\.json: does not belong to r\.csv"):
        res = read_results(out)
    assert res.metadata == {}


def test_time_keeps_every_digit(tmp_path, unsolved_results):
    t = unsolved_results.table.copy()
    t["time"] = 1734370000.0 + np.arange(len(t)) * 0.01  # Unix epoch time at 100 Hz
    res = Results(t, unsolved_results.metadata)
    for ext in ("csv", "sto", "parquet"):
        back = read_results(write_results(res, tmp_path / f"epoch.{ext}"))
        # (.sto: the solved frames' times from the file, the others' from the sidecar)
        assert np.array_equal(back.table["time"].to_numpy(), t["time"].to_numpy()), ext
        assert np.all(np.diff(back.table["time"].to_numpy()) > 0)


def _rounded_by_the_formula(a, digits):
    """``round(a * f) / f``, ``f = 10**(digits - 1 - floor(log10|a|))``: what the files hold."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        f = 10.0 ** (digits - 1 - np.floor(np.log10(np.abs(a))))
        return np.where(np.isfinite(a) & (a != 0), np.round(a * f) / f, a)


@pytest.mark.parametrize("digits", [1, 3, 6, 9, 15])
def test_numbers_are_rounded_to_their_significant_digits(digits):
    from musclefit.results import round_significant

    rng = np.random.default_rng(digits)
    a = rng.normal(size=20000) * 10.0 ** rng.integers(-290, 300, 20000)  # (below: the next test)
    a[:6] = [0.0, -0.0, np.inf, -np.inf, np.nan, 123.456789012345]
    r = round_significant(a.reshape(100, 200), digits)
    assert r.shape == (100, 200)
    # bit for bit the formula (the power of ten from a table, not computed again)
    assert np.array_equal(r.ravel(), _rounded_by_the_formula(a, digits), equal_nan=True)
    assert np.array_equal(r.ravel()[:5], a[:5], equal_nan=True) and np.signbit(r.ravel()[1])
    # and what decimal rounding gives, to a unit in the last digit
    x = a[6:]
    exact = np.array([float(f"{v:.{digits - 1}e}") for v in x])
    assert np.all(np.abs(r.ravel()[6:] - exact) <= np.abs(exact) * 10.0 ** (1 - digits) * (1 + 1e-12))
    assert round_significant(np.float64(2.0 / 3.0), digits) == _rounded_by_the_formula(np.float64(2.0 / 3.0), digits)


def test_numbers_below_about_1e_minus_303_are_rounded_not_lost(tmp_path, unsolved_results):
    """``10**(digits - 1 - log10|a|)`` is not a finite double below about 1e-303: such a
    number came out NaN, an empty cell, as if the frame had no value there."""
    from musclefit.results import round_significant

    tiny = np.array([1e-303, -2.123456789e-306, 1e-310, 5e-324, 7.654321e-320])
    r = round_significant(tiny, 6)
    assert np.all(np.isfinite(r)) and np.array_equal(r, [float(f"{v:.5e}") for v in tiny])
    t = unsolved_results.table.copy()
    ok = np.flatnonzero(t["status"] == "optimal")[0]
    col = [c for c in t.columns if c.startswith("force.")][0]
    t.loc[ok, col] = -2.123456789e-306
    back = read_results(write_results(Results(t, unsolved_results.metadata), tmp_path / "tiny.csv")).table
    assert back.loc[ok, col] == -2.12346e-306


# --------------------------------------------------------------------------- .sto
def test_sto_holds_the_solved_frames_and_records_the_rest(tmp_path, unsolved_results):
    out = write_results(unsolved_results, tmp_path / "r.sto")
    lines = out.read_text().splitlines()
    end = lines.index("endheader")
    header = dict(ln.split("=", 1) for ln in lines[:end] if "=" in ln)
    n_solved, n_all = unsolved_results.n_solved, unsolved_results.n_frames
    assert int(header["nRows"]) == n_solved == len(lines) - end - 2
    assert int(header["dropped_frames"]) == n_all - n_solved
    assert int(header["nColumns"]) == len(lines[end + 1].split("\t"))
    assert "nan" not in out.read_text().lower()
    doc = json.loads(sidecar_path(out).read_text())
    dropped = doc["dropped_frames"]
    t = unsolved_results.table
    assert [d["row"] for d in dropped] == list(np.flatnonzero(~t["status"].isin(["optimal"]).to_numpy()))
    assert {d["status"] for d in dropped} == {"infeasible"}
    back = read_results(out)  # the dropped frames come back as rows without numbers
    assert list(back.table["status"]) == list(t["status"])
    assert np.allclose(back.table["time"], t["time"])
    assert back.table.loc[back.table["status"] == "infeasible", "gh.magnitude"].isna().all()
    ok = t["status"] == "optimal"
    assert np.allclose(back.table.loc[ok, "gh.magnitude"], t.loc[ok, "gh.magnitude"], rtol=1e-5)
    assert back.metadata["criterion"] == "activation2"


@pytest.mark.slow
@pytest.mark.opensim
def test_opensim_reads_the_sto_with_unsolved_frames(tmp_path, unsolved_results):
    """Both of OpenSim's readers (TimeSeriesTable and the GUI's Storage) read every row."""
    from musclefit.crosscheck import opensim_available

    if not opensim_available():  # a test dependency (installed in CI): its absence is a failure
        pytest.fail("`import opensim` fails in a subprocess; install musclefit's 'test' extra")
    out = write_results(unsolved_results, tmp_path / "r.sto")
    code = ("import sys, opensim as o; t = o.TimeSeriesTable(sys.argv[1]); s = o.Storage(sys.argv[1]); "
            "print(t.getNumRows(), s.getSize(), t.getDependentColumn('gh.magnitude')[0])")
    r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows, size, gh0 = r.stdout.split()[-3:]
    assert int(rows) == int(size) == unsolved_results.n_solved
    first = unsolved_results.table.loc[unsolved_results.table["status"] == "optimal", "gh.magnitude"].iloc[0]
    assert float(gh0) == pytest.approx(first, rel=1e-5)


def test_solve_to_sto_with_unsolved_frames_exits_cleanly(tmp_path, short):
    out = tmp_path / "r.sto"
    r = run("solve", short, "--passive", "--accept-unsolved", "-o", out, "-q")
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == "" and out.exists() and sidecar_path(out).exists()
    assert not list(tmp_path.glob(".*tmp*"))


# --------------------------------------------------------------------------- where and what
def test_default_output_is_the_current_folder(tmp_path, short):
    work = tmp_path / "work"
    work.mkdir()
    before = sorted(p.name for p in short.parent.iterdir())
    r = run("solve", short, "-q", cwd=work)
    assert r.returncode == 0, r.stderr
    assert (work / "abd01_short_results.csv").exists() and (work / "abd01_short_results.csv.json").exists()
    assert sorted(p.name for p in short.parent.iterdir()) == before  # nothing beside the input
    assert "abd01_short_results.csv" in r.stdout
    h = " ".join(run("solve", "--help").stdout.split())
    assert "default: <motion stem>_results.csv in the current folder" in h


def test_output_never_replaces_the_input(tmp_path, short):
    motion = tmp_path / "m.csv"
    motion.write_bytes(short.read_bytes())
    r = run("solve", motion, "-o", motion, "-q")
    assert r.returncode == 2 and "is an input of this run" in r.stderr and r.stderr.count("error:") == 1
    assert motion.read_bytes() == short.read_bytes()
    link = tmp_path / "link.csv"
    os.link(motion, link)  # another name of the same file
    r = run("solve", motion, "-o", link, "-q")
    assert r.returncode == 2 and "is an input of this run" in r.stderr
    assert motion.read_bytes() == short.read_bytes()


def test_write_protected_result_is_not_replaced(tmp_path, short):
    """Refused by its mode bits, also for root (whom the file system would let replace it)."""
    out = tmp_path / "r.csv"
    out.write_text("keep me\n")
    out.chmod(0o444)
    r = run("solve", short, "-o", out, "-q")
    assert r.returncode == 2 and "write-protected" in r.stderr and r.stderr.count("error:") == 1
    assert out.read_text() == "keep me\n"


def test_metadata_records_the_load_used_and_what_was_asked(tmp_path, model):
    import musclefit

    mo = read_motion(ABD21)[::100]  # the file carries 2 kg in every frame
    res = musclefit.solve_motion(model, mo)
    m = res.metadata
    assert m["hand_load_kg"] == {"min": 2.0, "max": 2.0} and m["hand_load_source"].startswith("motion file")
    assert m["requested"]["hand_load_kg"] is None and m["requested"]["girdle"] is None
    assert m["girdle"] == "measured" and m["requested"]["backend"] == "auto" and m["backend"].startswith("auto (")
    res = musclefit.solve_motion(model, mo, hand_load_kg=0.5)
    assert res.metadata["hand_load_kg"] == {"min": 0.5, "max": 0.5}
    assert res.metadata["requested"]["hand_load_kg"] == 0.5 and res.metadata["hand_load_source"] == "override"
    back = read_results(write_results(res, tmp_path / "r.csv")).metadata
    assert back["hand_load_kg"] == {"min": 0.5, "max": 0.5}


def test_results_repr_is_short(unsolved_results, model):
    r = repr(unsolved_results)
    assert len(r) < 300 and "19 frames" in r and "infeasible" in r
    assert len(repr(model)) < 300 and "103 muscle elements" in repr(model)
    assert len(repr(model.spec)) < 400


def test_read_results_refuses_what_is_not_results(tmp_path):
    with pytest.raises(MusclefitError, match=r"ABD01\.csv: is a motion file"):
        read_results(ABD01)
    p = tmp_path / "x.txt"
    p.write_text("a")
    with pytest.raises(MusclefitError, match=r"x\.txt: results are read from \.csv, \.parquet or \.sto"):
        read_results(p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MusclefitError, match=r"nothing\.sto: no such results file"):
            read_results(tmp_path / "nothing.sto")


def test_results_carry_the_girdle_and_rebuild_the_posture(model):
    """The girdle angles used are in every row, and the rotations rebuilt from the table are the
    frames' own (to rounding of the Euler decomposition)."""
    import musclefit
    from musclefit.kinematics import frames_from_motion, rotations_from_results

    mo = read_motion(ABD01)[::150]
    res = musclefit.solve_motion(model, mo)
    t = res.table
    for c in ("clavicle.y", "clavicle.x", "clavicle.z", "scapula.y", "scapula.x", "scapula.z"):
        assert c in t.columns and t[c].notna().all()
    assert np.allclose(t["scapula.x"], mo.scapula[:, 1], atol=1e-9)  # measured girdle: the file's angles
    R = frames_from_motion(model, mo)[0].R
    assert np.allclose(rotations_from_results(model, t), R, atol=1e-12)
    rh = musclefit.solve_motion(model, mo.with_bones(clavicle=None, scapula=None), girdle="rhythm").table
    assert not np.allclose(rh["scapula.x"], t["scapula.x"])  # the rhythm's own girdle is recorded
    with pytest.raises(MusclefitError, match="no clavicle.y"):
        rotations_from_results(model, t.drop(columns=["clavicle.y"]))


def test_the_passive_columns_are_each_groups_passive_force(unsolved_results):
    """``passive.<group>``: the sum of the group's elements' passive forces, on every solved
    frame (and empty on the unsolved ones)."""
    import musclefit

    model = musclefit.load_model("das4_shoulder_barrientos2005")
    t = unsolved_results.table
    index = {e: i for i, e in enumerate(model.element_names)}
    n = 0
    for i, fr in enumerate(unsolved_results.frame_results):
        for g, els in model.groups.items():
            want = float(np.sum(fr.passive_forces[[index[e] for e in els]])) if fr.tensions is not None else np.nan
            got = t[f"passive.{g}"].iloc[i]
            if np.isnan(want):
                assert np.isnan(got)
            else:
                assert got == pytest.approx(want, rel=1e-12, abs=1e-12)
                n += want > 0
    assert n > 0
